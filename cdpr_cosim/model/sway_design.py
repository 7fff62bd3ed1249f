"""The sway-damping law's gains: today's continuous LQR (:func:`lqr_gain`) and the sampled design
(:func:`lqr_gain_sampled`), the discrete LQR for the exchange step the co-simulation closes.

NumPy reference of the controller FMU's ``design = 0`` and ``design = 1`` (``fmus/controller/sway_gains.c``).
The sampled design: the plant's linearization discretized with zero-order hold over the step H (matrix
exponential), for Jacobi coupling the command held over the step as an extra state, the discrete algebraic
Riccati equation solved by SciPy (or by the structured doubling of the C code where SciPy's reordering fails).
Both are used by :func:`cdpr_cosim.model.sway_damping.compute_schedule`.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

__all__ = ["DesignSettings", "ScheduleError", "dare_doubling", "lqr_gain", "lqr_gain_sampled"]


class ScheduleError(ValueError):
    """No gains at this set point: no static equilibrium found near the guess, or the LQR has no
    stabilizing solution there; the message says which."""


class DesignSettings(Protocol):
    """What the sampled design reads of :class:`~cdpr_cosim.model.sway_damping.SwayDampingSettings`."""

    design_step: float
    state_scales: np.ndarray
    tension_scale: float
    internal_penalty: float
    decay: float
    delayed: bool


def lqr_gain(A: np.ndarray, B: np.ndarray, settings: DesignSettings) -> np.ndarray:
    """(4, 12) the LQR gain K for dx/dt = A x + B u, u = -K x, designed on A + decay I.

    Cost: sum_i (x_i / scale_i)^2 + (|u|^2 + kappa (v . u)^2) / tension_scale^2, v the weakest input direction
    (eigenvector of the smallest eigenvalue of B_r^T B_r, B_r = B[6:]: the cables' internal force), kappa =
    ``internal_penalty``. Solved on the scaled problem x = T x~, u = tension_scale L u~ with L = V D^-1/2
    (V the eigenvectors, ascending, D = diag(1 + kappa, 1, 1, 1)), which has unit weights, by
    :func:`scipy.linalg.solve_continuous_are`. Raises :class:`ScheduleError` when there is no stabilizing
    solution."""
    import scipy.linalg  # here: the scenario schema imports sway_damping (and so this module) for LAWS alone

    T = settings.state_scales
    ts = settings.tension_scale
    _, V = np.linalg.eigh(B[6:].T @ B[6:])
    d = np.ones(4)
    d[0] += settings.internal_penalty
    L = V / np.sqrt(d)[None, :]
    As = (A + settings.decay * np.eye(12)) * T[None, :] / T[:, None]
    Bs = (B @ L) * ts / T[:, None]
    try:
        Xs = scipy.linalg.solve_continuous_are(As, Bs, np.eye(12), np.eye(4))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ScheduleError(f"the LQR has no stabilizing solution: {exc}") from None
    if not np.all(np.isfinite(Xs)):
        raise ScheduleError("the LQR has no stabilizing solution")
    return ts * (L @ (Bs.T @ Xs)) / T[None, :]


def _scaled_input(B: np.ndarray, settings: DesignSettings) -> tuple[np.ndarray, np.ndarray]:
    """(L (4, 4), L^-1) of :func:`lqr_gain`: dtau = tension_scale L u~."""
    _, V = np.linalg.eigh(B[6:].T @ B[6:])
    d = np.ones(4)
    d[0] += settings.internal_penalty
    return V / np.sqrt(d)[None, :], np.sqrt(d)[:, None] * V.T


def _dare_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, r: float, X: np.ndarray) -> float:
    """Frobenius norm of A^T X A - A^T X B (r I + B^T X B)^-1 B^T X A + Q - X."""
    BtXA = B.T @ X @ A
    res = A.T @ X @ A - BtXA.T @ np.linalg.solve(r * np.eye(B.shape[1]) + B.T @ X @ B, BtXA) + Q - X
    return float(np.linalg.norm(res))


def dare_doubling(A: np.ndarray, B: np.ndarray, Q: np.ndarray, r: float, *, iterations: int = 60,
                  tol: float = 1e-13) -> np.ndarray:
    """The stabilizing solution X (n, n) of X = A^T X A - A^T X B (r I + B^T X B)^-1 B^T X A + Q by the
    structured doubling algorithm (the C code's ``sway_dare``): A_0 = A, G_0 = B B^T / r, H_0 = Q,
    W = (I + G_k H_k)^-1, A_k+1 = A_k W A_k, G_k+1 = G_k + A_k W G_k A_k^T, H_k+1 = H_k + A_k^T H_k W A_k,
    until |H_k+1 - H_k|_1 <= tol |H_k+1|_1 (quadratic convergence; A need not be invertible). Raises
    :class:`ScheduleError` without convergence."""
    n = A.shape[0]
    Ak, Gk, Hk = A.copy(), B @ B.T / r, Q.copy()
    for _ in range(iterations):
        W = np.linalg.inv(np.eye(n) + Gk @ Hk)
        WA, WG = W @ Ak, W @ Gk
        dH = Ak.T @ (Hk @ WA)
        Hk = Hk + dH
        Gk = Gk + (Ak @ WG) @ Ak.T
        Ak = Ak @ WA
        size = np.abs(Hk).sum(axis=0).max()
        if not np.isfinite(size):
            break
        if np.abs(dH).sum(axis=0).max() <= tol * size:
            return 0.5 * (Hk + Hk.T)
    raise ScheduleError("the sampled LQR has no stabilizing solution (the doubling did not converge)")


def lqr_gain_sampled(A: np.ndarray, B: np.ndarray, settings: DesignSettings) -> tuple[np.ndarray, np.ndarray]:
    """(K (4, 12), K_u (4, 4)): the sampled design for the exchange step H = ``settings.design_step`` [s].

    On the scaled plant of :func:`lqr_gain` (x = T x~, dtau = tension_scale L u~; no decay shift):
    [Phi Gam] = the first 12 rows of expm([[A~ B~], [0 0]] H) (zero-order hold). Gauss-Seidel:
    x_k+1 = Phi x_k + Gam u_k. Jacobi (``design_coupling``): z = [x; u_h] (u_h the command held over the step,
    computed one step earlier), z_k+1 = [[Phi Gam], [0 0]] z_k + [0; I] u_k. Cost sum_k H (|x_k|^2 + |u_k|^2)
    (the continuous cost's integrand, scaled, times H: its rectangle rule; the held command is not weighted
    again); the decay sigma by designing on e^(sigma H) (Phi_a, Gam_a), so that every eigenvalue mu of the
    design's closed loop has |mu| < e^(-sigma H). Solved by :func:`scipy.linalg.solve_discrete_are`, gain
    K~ = (H I + Gam_a^T X Gam_a)^-1 Gam_a^T X Phi_a, then K = tension_scale L K~_x T^-1, K_u = L K~_u L^-1
    (zeros for Gauss-Seidel). As H -> 0, K tends to :func:`lqr_gain`'s. Raises :class:`ScheduleError`."""
    import scipy.linalg

    H = float(settings.design_step)
    T = settings.state_scales
    ts = settings.tension_scale
    L, Li = _scaled_input(B, settings)
    M = np.zeros((16, 16))
    M[:12, :12] = A * T[None, :] / T[:, None]
    M[:12, 12:] = (B @ L) * ts / T[:, None]
    E = scipy.linalg.expm(M * H)
    alpha = math.exp(settings.decay * H)
    if settings.delayed:
        Ad = np.zeros((16, 16))
        Ad[:12] = alpha * E[:12]
        Bd = np.zeros((16, 4))
        Bd[12:] = alpha * np.eye(4)
        Q = np.zeros((16, 16))
        Q[:12, :12] = H * np.eye(12)
    else:
        Ad, Bd, Q = alpha * E[:12, :12], alpha * E[:12, 12:], H * np.eye(12)
    R = H * np.eye(4)
    try:
        X = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    except (ValueError, np.linalg.LinAlgError):
        # SciPy's generalized Schur reordering can fail on the delayed design's singular Ad (its held-command
        # block has eigenvalue 0); the structured doubling of the C code does not need Ad invertible
        X = dare_doubling(Ad, Bd, Q, H)
    if not np.all(np.isfinite(X)) or _dare_residual(Ad, Bd, Q, H, X) > 1e-6 * (1.0 + np.linalg.norm(X)):
        raise ScheduleError("the sampled LQR has no stabilizing solution (the discrete Riccati residual is too large)")
    Kt = np.linalg.solve(R + Bd.T @ X @ Bd, Bd.T @ X @ Ad)
    K = ts * (L @ Kt[:, :12]) / T[None, :]
    Ku = L @ Kt[:, 12:] @ Li if settings.delayed else np.zeros((4, 4))
    return K, Ku
