"""The exchange-step Jacobian composed from the plant's and the control law's derivatives at a rest point.

:mod:`cdpr_cosim.analysis.exact` differentiates the whole exchange-step map (the plant integrated over H,
the law sampled and held) by central differences: the reference, with its error stated, but 2 x 12 or
2 x 16 map evaluations of H / integrator_step RK4 substeps each, per step H. At the loop's fixed point the
plant is at rest, so the same Jacobian follows from H-independent derivatives by the chain rule
(:class:`LoopDerivatives`): computed once, it gives the Jacobian at every H for the price of a few small
matrix products. The step-size sweep (:mod:`cdpr_cosim.studies.linear`) uses it for its predicted growth.

It is also the more accurate of the two where the loop is nearly neutral: the growth per second
rho**(1/H) magnifies an error of rho by 1/H. On the paper's hold point at H = 1 ms (Gauss-Seidel) the two
differ by 8e-7 in growth per second (exact states 9e-8 for itself), and +-1e-6 along the dominant mode
through the nonlinear map for 20 s grows at the composed value within 3e-7; on tests/data/short_move.toml at
H = 10 ms by 1.3e-6 (exact states 1.2e-6), the nonlinear map within 1e-8 of the composed value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_cosim.analysis.exact import ExchangeMap
from cdpr_cosim.model.closed_loop import rk4_substeps

__all__ = ["LoopDerivatives", "loop_derivatives"]


@dataclass(frozen=True, eq=False)
class LoopDerivatives:
    """The loop's derivatives at a rest point (s*, u*) of the plant, which do not depend on the step H.

    Attributes:
        A: (12, 12) df/ds and B: (12, 4) df/du of the plant's ODE ds/dt = f(s, u) at (s*, u*) [1/s, per N];
        K: (4, 12) d kappa / ds of the control law at s* [N per state unit]; integrator_step: the plant's
        RK4 step [s] (its substep rule, as :class:`ExchangeMap`).

    At a rest point f(s*, u*) = 0 every RK4 stage is evaluated at s*, so the derivative of one RK4 substep of
    length h is exactly RK4 applied to the linear system (A, B): P = I + Z + Z^2/2 + Z^3/6 + Z^4/24 with
    Z = h A, and h (I + Z/2 + Z^2/6 + Z^3/24) B for the held command. :meth:`jacobian` composes n substeps
    and the sampled law: the exchange-step map's Jacobian at z* for any H, without differencing the map
    itself (central differences of f and kappa only, step 1e-6); it agrees with
    :func:`~cdpr_cosim.analysis.exact.jacobian` within the latter's stated error (tested), at a fraction of
    the cost (what the sweep uses).
    """

    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    integrator_step: float
    #: (4, 4) d kappa / d u_held of a law that reads the command held over the step (the Jacobi sampled design
    #: of the sway-damping law); None: the law reads the state only
    K_held: np.ndarray | None = None

    def jacobian(self, step: float, algorithm: str) -> np.ndarray:
        """(12, 12) (Gauss-Seidel) or (16, 16) (Jacobi) Jacobian of the exchange step H = ``step`` [s]."""
        Phi, Gam = self.plant_map(step)
        if algorithm == "gauss-seidel":
            return Phi + Gam @ self.K
        return np.block([[Phi, Gam], [self.K, np.zeros((4, 4)) if self.K_held is None else self.K_held]])

    def plant_map(self, step: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi (12, 12), Gam (12, 4)): the plant's exchange step H = ``step`` [s] linearized, the RK4 substeps
        composed, s_k+1 = Phi s_k + Gam u_k."""
        n = rk4_substeps(step, self.integrator_step)
        Z = (step / n) * self.A
        eye = np.eye(12)
        Z2 = Z @ Z
        Z3 = Z2 @ Z
        P = eye + Z + Z2 / 2.0 + Z3 / 6.0 + Z3 @ Z / 24.0
        G1 = (step / n) * (eye + Z / 2.0 + Z2 / 6.0 + Z3 / 24.0) @ self.B
        Phi, Gam = eye, np.zeros((12, 4))
        for _ in range(n):  # s_j+1 = P s_j + G1 u
            Phi, Gam = P @ Phi, P @ Gam + G1
        return Phi, Gam

    def delayed_jacobian(self, step: float, algorithm: str, delay: int) -> np.ndarray:
        """The exchange-step Jacobian with the law reading the plant state ``delay`` >= 0 exchange steps late
        (a measurement delay, on top of the coupling's own): z = [s_k, s_k-1, ..., s_k-delay] (Gauss-Seidel,
        u_k = K s_k-delay) or [s_k, ..., s_k-delay, u_k] (Jacobi, u_k+1 = K s_k-delay + K_held u_k); delay = 0
        is :meth:`jacobian`."""
        if delay == 0:
            return self.jacobian(step, algorithm)
        Phi, Gam = self.plant_map(step)
        n = 12 * (delay + 1)
        jac = algorithm != "gauss-seidel"
        J = np.zeros((n + 4 * jac, n + 4 * jac))
        J[:12, :12] = Phi
        J[12:n, :n - 12] = np.eye(n - 12)  # the shift register of past states
        if jac:
            J[:12, n:] = Gam
            J[n:, n - 12:n] = self.K
            if self.K_held is not None:
                J[n:, n:] = self.K_held
        else:
            J[:12, n - 12:n] = Gam @ self.K
        return J


def loop_derivatives(emap: ExchangeMap, z: np.ndarray, integrator_step: float,
                     delta: float = 1e-6) -> LoopDerivatives:
    """:class:`LoopDerivatives` of ``emap``'s plant and control law at its fixed point z (12,) or (16,)
    (:func:`~cdpr_cosim.analysis.exact.fixed_point`), the plant's RK4 step ``integrator_step`` [s] (the
    scenario's ``[plant] integrator_step``: the substeps of every H follow from it): central differences of
    step delta (states) and delta * max(1, |u|) (commands). Nothing here depends on ``emap``'s own step."""
    s0 = np.asarray(z, dtype=float)[:12]
    u0 = np.asarray(emap.command(s0.tolist())[0], dtype=float)
    u0c = np.maximum(u0, 0.0)
    held = u0.tolist() if emap.held_input else None

    def f(s: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.array(emap.rhs(s.tolist(), np.maximum(u, 0.0).tolist()))

    A, B, K = np.empty((12, 12)), np.empty((12, 4)), np.empty((4, 12))
    for j in range(12):
        e = np.zeros(12)
        e[j] = delta
        A[:, j] = (f(s0 + e, u0c) - f(s0 - e, u0c)) / (2.0 * delta)
        K[:, j] = (emap.command((s0 + e).tolist(), held)[0] - emap.command((s0 - e).tolist(), held)[0]) / (2.0 * delta)
    K_held = None
    if held is not None:
        K_held = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = delta * max(1.0, abs(u0[j]))
        B[:, j] = (f(s0, u0 + e) - f(s0, u0 - e)) / (2.0 * e[j])
        if K_held is not None:
            K_held[:, j] = (emap.command(s0.tolist(), (u0 + e).tolist())[0]
                            - emap.command(s0.tolist(), (u0 - e).tolist())[0]) / (2.0 * e[j])
    return LoopDerivatives(A, B, K, float(integrator_step), K_held)
