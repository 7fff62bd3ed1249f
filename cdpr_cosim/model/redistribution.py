"""NumPy reference of the generalized robot controller's tension distribution with lost cables
(``fmus/robot_controller/cdpr_robot_controller.c``, ``on_cable_loss = 1``), and the wrench-feasibility check it
is judged by (docs/recovery.md).

The controller linearizes the outputs ``sel`` (the full pose for 6 and more cables) of
Xdd = f + A tau, A (m x n) and f (m) from the forward dynamics under tensions 0 and T e_i (T = m g, the FMU's
finite difference of a linear map), and solves A tau = b, b = v - f, by the improved closed-form distribution
(Pott 2009): from the middle tau_m of [lo, hi], tau = tau_m + A_F^T (A_F A_F^T)^+ (b - A tau_fixed - A_F tau_m)
over the free cables F; the cable furthest outside its limits is fixed at that limit and the rest recomputed,
until all are inside (feasible) or no more than m cables are free. A lost cable is fixed at 0 N from the
start (its column removed); with fewer free cables than outputs the wrench is not realized (infeasible).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cdpr_cosim.model.dynamics import bias_vector, forward_dynamics, wrench_matrix
from cdpr_cosim.model.geometry import Geometry

#: the C side's cap of a condition number (CDPR_COND_CAP)
COND_CAP = 1e16


@dataclass(frozen=True)
class Distribution:
    """Tensions ``tau`` [N] (n; a lost cable 0, not yet clipped), ``feasible`` (inside [lo, hi] and A tau = b
    realized), ``cond`` the condition number of A over the remaining columns."""

    tau: np.ndarray
    feasible: bool
    cond: float


def decoupling_rows(geom: Geometry, X: ArrayLike, Xd: ArrayLike, sel: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """A (len(sel) x n, [1/kg-ish: output acceleration per N]) and f (len(sel), [m/s^2, rad/s^2]) of the outputs
    ``sel`` (indices into x, y, z, alpha, beta, gamma) at the pose X (6) and rate Xd (6), as the C controller
    computes them: f = Xdd(tau = 0), A[:, i] = (Xdd(T e_i) - f) / T with T = m g."""
    n = geom.ncables
    T = geom.mass * (geom.g if geom.g > 0.0 else 1.0)
    x0 = forward_dynamics(geom, X, Xd, np.zeros(n))
    A = np.empty((len(sel), n))
    for i in range(n):
        tau = np.zeros(n)
        tau[i] = T
        A[:, i] = (forward_dynamics(geom, X, Xd, tau) - x0)[list(sel)] / T
    return A, x0[list(sel)]


def _min_norm(A: np.ndarray, free: np.ndarray, b: np.ndarray, cond_max: float) -> np.ndarray:
    """A_F^T (A_F A_F^T)^+ b over the free columns (eigenvalues below w_max / cond_max^2 dropped)."""
    Af = A[:, free]
    w, V = np.linalg.eigh(Af @ Af.T)
    keep = (w > w[-1] / cond_max**2) & (w > 0.0)
    y = V[:, keep] @ ((V[:, keep].T @ b) / w[keep])
    return Af.T @ y


def distribute(A: np.ndarray, b: np.ndarray, lo: float, hi: float, lost: ArrayLike,
               cond_max: float = 1e6) -> Distribution:
    """The C controller's distribution of A tau = b (A m x n with n > m, or a lost cable) within [lo, hi] [N]
    over the cables not ``lost`` (n booleans)."""
    A = np.asarray(A, dtype=float)
    m, n = A.shape
    lost = np.asarray(lost, dtype=bool)
    free = ~lost
    mid = 0.5 * (lo + hi)
    tau = np.where(lost, 0.0, mid)
    cond = condition(A, lost)
    while True:
        rhs = b - A @ np.where(free, mid, tau)
        dx = _min_norm(A, free, rhs, cond_max)
        tau[free] = mid + dx
        v = tau[free]
        excess = np.where(~(v >= lo), lo - v, np.where(v > hi, v - hi, 0.0))
        excess[~np.isfinite(v)] = np.inf
        if not np.any(excess > 0.0):
            return Distribution(tau, bool(free.sum() >= m), cond)
        if free.sum() <= m:
            return Distribution(tau, False, cond)
        bad = np.flatnonzero(free)[int(np.argmax(excess))]
        tau[bad] = lo if (tau[bad] < lo or not np.isfinite(tau[bad])) else hi
        free[bad] = False


def condition(A: np.ndarray, lost: ArrayLike) -> float:
    """2-norm condition number of A over the columns not ``lost`` (capped at :data:`COND_CAP`)."""
    Af = np.asarray(A, dtype=float)[:, ~np.asarray(lost, dtype=bool)]
    w = np.linalg.eigvalsh(Af @ Af.T)
    if not w[0] > 0.0 or not np.isfinite(w[-1]):
        return COND_CAP
    return float(min(np.sqrt(w[-1] / w[0]), COND_CAP))


def controller_tensions(geom: Geometry, state: ArrayLike, ref: ArrayLike, poles: ArrayLike, lost: ArrayLike,
                        lo: float, hi: float, cond_max: float = 1e6) -> tuple[np.ndarray, bool]:
    """The commanded tensions [N] (n: clipped to [lo, hi], a lost cable 0) and ``infeasible`` of the generalized
    controller of a robot with 6 or more cables at ``state`` (12: pose, rates) for the reference ``ref``
    (6 x 3: value, rate, acceleration of x, y, z, alpha, beta, gamma) and the poles (6 x 2)."""
    s = np.asarray(state, dtype=float)
    ref = np.asarray(ref, dtype=float)
    poles = np.asarray(poles, dtype=float)
    A, f = decoupling_rows(geom, s[:6], s[6:], range(6))
    p1, p2 = poles[:, 0], poles[:, 1]
    b = ref[:, 2] - (p1 + p2) * (ref[:, 1] - s[6:]) + p1 * p2 * (ref[:, 0] - s[:6]) - f
    d = distribute(A, b, lo, hi, lost, cond_max)
    lost = np.asarray(lost, dtype=bool)
    tau = np.where(lost, 0.0, np.clip(np.nan_to_num(d.tau, nan=lo), lo, hi))
    return tau, not d.feasible


def wrench_feasible(geom: Geometry, X: ArrayLike, lost: ArrayLike, lo: float, hi: float) -> bool:
    """Can the cables not ``lost`` hold the platform at rest at the pose X (6) with tensions in [lo, hi] [N]?
    (A linear program: W tau = N(X, 0), the static wrench balance, with the lost columns removed.)"""
    from scipy.optimize import linprog

    keep = ~np.asarray(lost, dtype=bool)
    W = wrench_matrix(geom, X)[:, keep]
    res = linprog(np.zeros(int(keep.sum())), A_eq=W, b_eq=bias_vector(geom, X, np.zeros(6)),
                  bounds=[(lo, hi)] * int(keep.sum()), method="highs")
    return bool(res.status == 0)


def descent_tensions(geom: Geometry, state: ArrayLike, ref: ArrayLike, poles: ArrayLike, lost: ArrayLike,
                     lo: float, hi: float, rows: Sequence[int] = (0, 1, 2)) -> np.ndarray:
    """NumPy reference of the 4-cable controller's controlled descent (``fmus/controller/cable_descent.c``): the
    tensions [N] (4; a lost cable 0) that give the coordinates ``rows`` (x, y, z by default; 2, 3, 4 for
    "level") the accelerations of the outer loop, ``ref`` (3 x 3: value, rate, acceleration of each) with the
    poles (3 x 2), solved over the remaining cables by least squares (exactly for three), clipped to [lo, hi]."""
    s = np.asarray(state, dtype=float)
    ref = np.asarray(ref, dtype=float)
    poles = np.asarray(poles, dtype=float)
    A, f = decoupling_rows(geom, s[:6], s[6:], rows)
    q = list(rows)
    p1, p2 = poles[:, 0], poles[:, 1]
    b = ref[:, 2] - (p1 + p2) * (ref[:, 1] - s[6:][q]) + p1 * p2 * (ref[:, 0] - s[:6][q]) - f
    keep = ~np.asarray(lost, dtype=bool)
    x = np.linalg.lstsq(A[:, keep], b, rcond=None)[0]
    tau = np.zeros(4)
    tau[keep] = np.clip(x, lo, hi)
    return tau
