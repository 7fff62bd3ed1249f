"""Zero dynamics of the CDPR under the input-output linearizing control (NumPy reference model).

The controller linearizes and holds the outputs y = (x, y, z, gamma); what remains are the internal dynamics
of the tilt: the 4 states zeta = (alpha, beta, dalpha, dbeta) [rad, rad/s]. With the outputs at a set point
(y = y_des, dy = 0) the ideal linearizing control (:func:`~cdpr_cosim.model.control_law.control_law`, no
saturation) commands tensions that give y'' = 0 exactly, and the state derivative of the plant
(:func:`~cdpr_cosim.model.dynamics.state_derivative`) restricted to zeta is the zero dynamics
zeta' = F(zeta). :func:`zero_dynamics` linearizes F at the static equilibrium by central finite differences:
its eigenvalues come in two pairs, one per sway mode (the paper's model: purely imaginary, undamped).

:func:`free_sway` checks the prediction: it runs the closed loop (continuous control,
:func:`~cdpr_cosim.model.closed_loop.simulate_continuous`) from the equilibrium displaced along one mode and
measures the sway frequency by zero crossings (:func:`zero_crossing_frequency`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cdpr_cosim.model.closed_loop import simulate_continuous
from cdpr_cosim.model.control_law import control_law
from cdpr_cosim.model.dynamics import state_derivative
from cdpr_cosim.model.equilibrium import Equilibrium, require_equilibrium
from cdpr_cosim.model.geometry import Geometry

__all__ = ["FreeSway", "ZeroDynamics", "free_sway", "zero_crossing_frequency", "zero_dynamics",
           "zero_dynamics_rhs"]

_ZD = (3, 4, 9, 10)  # indices of (alpha, beta, dalpha, dbeta) in the state [X, Xd]


def zero_dynamics_rhs(geom: Geometry, eq: Equilibrium):  # noqa: ANN201
    """F(zeta) -> zeta' (4,) of the zero dynamics about the set point of ``eq`` (outputs at eq's x, y, z,
    gamma with zero rates), under the unsaturated linearizing control of the same ``geom``."""
    base = np.concatenate((np.array(eq.pose, dtype=float), np.zeros(6)))
    ref = base[[0, 1, 2, 5]]
    zero4 = np.zeros(4)

    def rhs(zeta: ArrayLike) -> np.ndarray:
        s = base.copy()
        s[list(_ZD)] = np.asarray(zeta, dtype=float)
        tau = control_law(geom, s[:6], s[6:], ref, zero4, zero4, tension_min=-1e12, tension_max=1e12,
                          max_condition_number=1e15)[0]
        return state_derivative(geom, s, tau)[list(_ZD)]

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
    :class:`~cdpr_cosim.model.equilibrium.EquilibriumError` where no feasible equilibrium exists.
    """
    from cdpr_cosim.model.dynamics import decoupling

    eq = require_equilibrium(geom, x, y, z, gamma)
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
    A, _ = decoupling(geom, eq.pose, np.zeros(6))
    sv = np.linalg.svd(A, compute_uv=False)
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
        condition_number=float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf,
    )


def zero_crossing_frequency(t: ArrayLike, signal: ArrayLike) -> float:
    """Frequency [Hz] of an oscillating signal from its zero crossings (about its mean), linearly
    interpolated: (number of crossings - 1) / 2 over the time between the first and the last crossing.
    NaN with fewer than 3 crossings."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(signal, dtype=float)
    s = s - 0.5 * (s.max() + s.min())
    idx = np.nonzero(np.signbit(s[:-1]) != np.signbit(s[1:]))[0]
    if idx.size < 3:
        return math.nan
    tc = t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])
    return (tc.size - 1) / (2.0 * (tc[-1] - tc[0]))


def fft_peaks(t: ArrayLike, signal: ArrayLike, n: int = 2) -> np.ndarray:
    """The ``n`` strongest spectral peaks [Hz] of a uniformly sampled signal (Hann window, zero padded 16x,
    parabolic interpolation), strongest first."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(signal, dtype=float)
    s = (s - s.mean()) * np.hanning(s.size)
    dt = float(t[1] - t[0])
    nfft = 16 * s.size
    spec = np.abs(np.fft.rfft(s, nfft))
    freqs = np.fft.rfftfreq(nfft, dt)
    peaks = [i for i in range(1, spec.size - 1) if spec[i] >= spec[i - 1] and spec[i] > spec[i + 1]]
    peaks.sort(key=lambda i: -spec[i])
    out = []
    for i in peaks[:n]:
        a, b, c = np.log(spec[i - 1:i + 2] + 1e-300)
        shift = 0.5 * (a - c) / (a - 2.0 * b + c) if (a - 2.0 * b + c) != 0.0 else 0.0
        out.append(freqs[i] + shift * (freqs[1] - freqs[0]))
    return np.array(out)


@dataclass(frozen=True, eq=False)
class FreeSway:
    """A simulated free sway: ``time`` (n,) [s], ``alpha``, ``beta`` (n,) [rad] offsets from the
    equilibrium, the measured frequency [Hz] and amplitude ratio (last / first peak of the larger tilt)."""

    time: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    frequency_hz: float
    decay_ratio: float
    max_output_error: float


def free_sway(geom: Geometry, zd: ZeroDynamics, mode: int, amplitude: float = math.radians(0.05),
              duration: float = 6.0, output_step: float = 1e-3, rtol: float = 1e-9) -> FreeSway:
    """Run the continuous closed loop at the set point of ``zd`` from the equilibrium displaced along
    ``mode`` (0 or 1, :meth:`ZeroDynamics.mode_state`, largest tilt ``amplitude`` [rad]) and measure the sway.

    The controller is the paper's (poles -10, tension limits 1..500 N, :func:`simulate_continuous`); its
    outputs start at their set point, so the motion is the zero dynamics. Keep the amplitude small: the
    linearization is only neutrally stable, and near the room centre (e.g. the paper's end point) the
    nonlinear zero dynamics diverge from a 0.5 deg sway within seconds. ``max_output_error`` [m] is the
    largest deviation of (x, y, z) from the set point.
    """
    eq = zd.equilibrium
    s0 = np.concatenate((np.array(eq.pose, dtype=float), np.zeros(6)))
    s0[list(_ZD)] += zd.mode_state(mode, amplitude)
    point = zd.point
    res = simulate_continuous(geom, start=point, end=point, duration=1.0, stop_time=duration,
                              output_step=output_step, initial_state=s0, rtol=rtol, atol=1e-12)
    a = res.state[:, 3] - eq.pose[3]
    b = res.state[:, 4] - eq.pose[4]
    main = a if np.ptp(a) >= np.ptp(b) else b
    f = zero_crossing_frequency(res.time, main)
    n_per = max(1, int(round(1.0 / (f * output_step)))) if math.isfinite(f) else main.size
    first, last = np.abs(main[:n_per]).max(), np.abs(main[-n_per:]).max()
    err = float(np.abs(res.state[:, :3] - point[:3]).max())
    return FreeSway(res.time, a, b, f, float(last / first) if first > 0 else math.nan, err)
