"""Zero dynamics of the CDPR under the input-output linearizing control: their linearization at a set point.

The controller linearizes and holds the outputs y = (x, y, z, gamma); what remains are the internal dynamics
of the tilt: the 4 states zeta = (alpha, beta, dalpha, dbeta) [rad, rad/s]. With the outputs at a set point
(y = y_des, dy = 0) the ideal linearizing control (:func:`~cdpr_cosim.model.control_law.control_law`, no
saturation) commands tensions that give y'' = 0 exactly, and the state derivative of the plant
(:func:`~cdpr_cosim.model.dynamics.state_derivative`) restricted to zeta is the zero dynamics
zeta' = F(zeta). :func:`zero_dynamics` linearizes F at the static equilibrium by central finite differences:
its eigenvalues come in two pairs, one per sway mode (the paper's model: purely imaginary, undamped).
:mod:`cdpr_cosim.analysis.zero_dynamics` checks the prediction by simulating the free sway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cdpr_cosim.model.control_law import control_law, require_regular_decoupling
from cdpr_cosim.model.dynamics import state_derivative
from cdpr_cosim.model.equilibrium import Equilibrium, require_equilibrium
from cdpr_cosim.model.geometry import Geometry

__all__ = ["ZETA_INDICES", "ZeroDynamics", "zero_dynamics", "zero_dynamics_rhs"]

#: indices of zeta = (alpha, beta, dalpha, dbeta) in the state [X, Xd] (12,)
ZETA_INDICES = (3, 4, 9, 10)


def zero_dynamics_rhs(geom: Geometry, eq: Equilibrium):  # noqa: ANN201
    """F(zeta) -> zeta' (4,) of the zero dynamics about the set point of ``eq`` (outputs at eq's x, y, z,
    gamma with zero rates), under the unsaturated linearizing control of the same ``geom``."""
    base = np.concatenate((np.array(eq.pose, dtype=float), np.zeros(6)))
    ref = base[[0, 1, 2, 5]]
    zero4 = np.zeros(4)

    def rhs(zeta: ArrayLike) -> np.ndarray:
        s = base.copy()
        s[list(ZETA_INDICES)] = np.asarray(zeta, dtype=float)
        tau = control_law(geom, s[:6], s[6:], ref, zero4, zero4, tension_min=-1e12, tension_max=1e12,
                          max_condition_number=1e15)[0]
        return state_derivative(geom, s, tau)[list(ZETA_INDICES)]

    return rhs


@dataclass(frozen=True, eq=False)
class ZeroDynamics:
    """The linearized zero dynamics at one set point.

    Attributes:
        point: (4,) set point (x, y, z, gamma) [m, m, m, rad].
        equilibrium: the static equilibrium there (alpha, beta, tensions).
        jacobian: (4, 4) dF/dzeta at the equilibrium, zeta = (alpha, beta, dalpha, dbeta).
        eigenvalues: (4,) complex [1/s], ordered by increasing |Im|.
        eigenvectors: (4, 4) complex, column k belongs to eigenvalues[k].
        frequencies_hz: (2,) natural frequency |lambda| / (2 pi) of the two modes, ascending [Hz].
        damped_frequencies_hz: (2,) |Im lambda| / (2 pi) [Hz].
        damping_ratios: (2,) -Re lambda / |lambda| (0: undamped; < 0: unstable).
        mode_shapes: (2, 2) real (alpha, beta) direction of each mode, unit norm.
        condition_number: 2-norm condition number of the decoupling matrix at the equilibrium.
    """

    point: np.ndarray
    equilibrium: Equilibrium
    jacobian: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    frequencies_hz: np.ndarray
    damped_frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    mode_shapes: np.ndarray
    condition_number: float

    def mode_state(self, mode: int, amplitude: float) -> np.ndarray:
        """(4,) zeta offset (alpha, beta, dalpha, dbeta) starting a free oscillation of mode 0 or 1 whose
        largest tilt component is ``amplitude`` [rad] (the real part of the eigenvector)."""
        v = self.eigenvectors[:, 2 * mode]
        k = int(np.argmax(np.abs(v[:2])))
        v = v / v[k]  # the larger tilt component real and 1; Re(v e^{i w t}) at t = 0 is the mode's start
        return amplitude * v.real


def zero_dynamics(geom: Geometry, x: float, y: float, z: float, gamma: float = 0.0, *,
                  step: float = 1e-6) -> ZeroDynamics:
    """Linearize the zero dynamics at the static equilibrium of (x, y, z, gamma) [m, rad].

    Central differences of :func:`zero_dynamics_rhs` with the step ``step`` (rad, rad/s). Raises
    :class:`~cdpr_cosim.model.equilibrium.EquilibriumError` where no feasible equilibrium exists and
    :class:`~cdpr_cosim.model.control_law.SingularDecouplingError` where the decoupling matrix is singular at it.
    """
    eq = require_equilibrium(geom, x, y, z, gamma)
    cond = require_regular_decoupling(geom, eq.pose)
    rhs = zero_dynamics_rhs(geom, eq)
    z0 = np.array([eq.pose[3], eq.pose[4], 0.0, 0.0])
    J = np.empty((4, 4))
    for k in range(4):
        e = np.zeros(4)
        e[k] = step
        J[:, k] = (rhs(z0 + e) - rhs(z0 - e)) / (2.0 * step)
    w, V = np.linalg.eig(J)
    order = np.lexsort((-w.imag, np.abs(w.imag)))  # by |Im|, the +Im member of a pair first
    w, V = w[order], V[:, order]
    pairs = w[[0, 2]]
    wn = np.abs(pairs)
    shapes = np.empty((2, 2))
    for m in range(2):
        v = V[:2, 2 * m]
        v = v / v[int(np.argmax(np.abs(v)))]
        shapes[m] = v.real / np.linalg.norm(v.real)
    return ZeroDynamics(
        point=np.array([x, y, z, gamma], dtype=float),
        equilibrium=eq,
        jacobian=J,
        eigenvalues=w,
        eigenvectors=V,
        frequencies_hz=wn / (2.0 * math.pi),
        damped_frequencies_hz=np.abs(pairs.imag) / (2.0 * math.pi),
        damping_ratios=np.where(wn > 0.0, -pairs.real / np.where(wn > 0.0, wn, 1.0), 0.0),
        mode_shapes=shapes,
        condition_number=cond,
    )
