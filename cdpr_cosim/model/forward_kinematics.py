"""Forward kinematics of the n-cable CDPR (NumPy/SciPy reference): the pose from the measured cable lengths.

Conventions of :mod:`cdpr_cosim.model.dynamics` (pose X = [x, y, z, alpha, beta, gamma] [m, rad], R = Rz Ry Rx).

* n >= 6 (fully constrained in the length sense: as many length equations as degrees of freedom, or more):
  Levenberg-Marquardt on the n equations L_i(X) = L_i,measured, least squares when n > 6 (quantized lengths
  leave a residual of the order of the quantum). Jacobian dL_i/dX = -[u_i^T, ((R b_i) x u_i)^T E(theta)].
* n < 6 (under-constrained, e.g. the paper's 4-cable robot): n lengths leave 6 - n degrees of freedom free, and
  gravity chooses them. The platform at rest hangs in its static equilibrium, so the pose is the root of the
  n + 6 equations in the pose and the tensions tau = m g s (s >= 0):
      L_i(X) = L_i,measured            (n)
      J^T(X) s = [0, 0, 1, 0, 0, 0]    (6)
  solved by Levenberg-Marquardt (6 + n unknowns, a square system). A swinging platform is not at rest: its
  pose differs from this one by its sway (the estimator, :mod:`cdpr_cosim.model.estimator`, fuses the
  dynamics for that).

Several starts find every solution (a solution is kept once: poses within 1e-6 of each other are the same); with
``near`` the search starts there and the solutions are sorted by their distance from it. The same algorithm in
C is fmus/common/cdpr_fk.c (the estimator FMU's initialization), tested against this one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from .dynamics import cable_lengths, cable_vectors, euler_rate_matrix, rotation, wrench_from_cables
from .geometry import Geometry

__all__ = ["FkSolution", "canonical_angles", "encoder_quantum", "fk_residual", "forward_kinematics", "quantize"]

#: a root of the square systems (n = 6, n < 6) has every residual below this [m, or 1 for the statics rows]
ROOT_TOL = 1e-9
#: two solutions whose poses differ by less than this (max abs, m and rad) are the same
SAME_SOLUTION = 1e-6


@dataclass(frozen=True)
class FkSolution:
    """One forward-kinematics solution.

    Attributes:
        pose: (6,) X [m, rad], angles wrapped to (-pi, pi].
        residual: max |L_i(X) - L_i,measured| over the cables [m] (for n < 6 the statics rows too, in units of
            m g).
        tensions: (n,) the tensions holding the platform there [N] (n < 6; None for n >= 6).
        taut: every tension is >= 0 (n < 6: a solution with a pushing cable is no physical pose; True for
            n >= 6).
    """

    pose: np.ndarray
    residual: float
    tensions: np.ndarray | None
    taut: bool


def encoder_quantum(counts_per_turn: float, drum_radius: float) -> float:
    """The cable length of one encoder count [m]: 2 pi drum_radius / counts_per_turn (drum_radius [m])."""
    if not counts_per_turn > 0 or not drum_radius > 0:
        raise ValueError(f"counts_per_turn = {counts_per_turn} and drum_radius = {drum_radius} must be > 0")
    return 2.0 * math.pi * drum_radius / counts_per_turn


def quantize(lengths: ArrayLike, quantum: float) -> np.ndarray:
    """Lengths (n,) [m] as an encoder reads them: rounded to the nearest multiple of ``quantum`` [m] (0: exact)."""
    L = np.asarray(lengths, dtype=float)
    return L.copy() if quantum == 0.0 else np.round(L / quantum) * quantum


def canonical_angles(theta: ArrayLike) -> np.ndarray:
    """The Euler angles (3,) [rad] of the same rotation with |beta| <= pi/2 and each angle in (-pi, pi]: R(a, b, g)
    = R(a + pi, pi - b, g + pi), so that one orientation has one representation."""
    a, b, g = (float(v) for v in np.asarray(theta, dtype=float))
    b = math.remainder(b, 2.0 * math.pi)
    if abs(b) > 0.5 * math.pi:
        a, b, g = a + math.pi, math.copysign(math.pi, b) - b, g + math.pi
    out = [math.remainder(v, 2.0 * math.pi) for v in (a, b, g)]
    return np.array([math.pi if v == -math.pi else v for v in out])


def _length_jacobian(geom: Geometry, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lengths (n,) and dL/dX (n, 6) at X."""
    R = rotation(X[3:])
    r, L, u = cable_vectors(geom, X, R)
    JT = wrench_from_cables(r, L, u)
    D = np.empty((L.shape[0], 6))
    D[:, :3] = -JT[:3].T
    D[:, 3:] = -JT[3:].T @ euler_rate_matrix(X[3:])
    return L, D


def fk_residual(geom: Geometry, lengths: ArrayLike, z: ArrayLike) -> np.ndarray:
    """The residual of the forward kinematics at the unknowns z: (n,) L(X) - lengths for n >= 6 (z = X, (6,));
    (n + 6,) [L(X) - lengths, J^T(X) s - e_z] for n < 6 (z = [X, s], (6 + n,), s = tau / (m g))."""
    z = np.asarray(z, dtype=float)
    Lm = np.asarray(lengths, dtype=float)
    n = geom.ncables
    X = z[:6]
    R = rotation(X[3:])
    r, L, u = cable_vectors(geom, X, R)
    if n >= 6:
        return L - Lm
    w = wrench_from_cables(r, L, u) @ z[6:]
    w[2] -= 1.0
    return np.concatenate([L - Lm, w])


def _starts(geom: Geometry, near: np.ndarray | None) -> list[np.ndarray]:
    """Starting poses: ``near`` first, then a 3 x 3 x 3 grid of level poses spanning the anchors' box below their
    lowest point (a suspended robot hangs there) and the room's middle."""
    out = [] if near is None else [near]
    lo = geom.anchors.min(axis=0)
    hi = geom.anchors.max(axis=0)
    ztop = min(float(lo[2]), float(geom.room[2]))
    for fx in (0.25, 0.5, 0.75):
        for fy in (0.25, 0.5, 0.75):
            for fz in (0.25, 0.5, 0.75):
                out.append(np.array([lo[0] + fx * (hi[0] - lo[0]), lo[1] + fy * (hi[1] - lo[1]), fz * ztop,
                                     0.0, 0.0, 0.0]))
    return out


def _solve_from(geom: Geometry, Lm: np.ndarray, X0: np.ndarray) -> FkSolution | None:
    n = geom.ncables
    mg = geom.mass * geom.g
    if n >= 6:
        def fun(z: np.ndarray) -> np.ndarray:
            return _length_jacobian(geom, z)[0] - Lm

        def jac(z: np.ndarray) -> np.ndarray:
            return _length_jacobian(geom, z)[1]

        z0 = X0
    else:
        def fun(z: np.ndarray) -> np.ndarray:
            return fk_residual(geom, Lm, z)

        jac = "2-point"  # type: ignore[assignment]
        z0 = np.concatenate([X0, np.full(n, 1.0 / n)])
    try:
        sol = least_squares(fun, z0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=4000)
    except (ValueError, np.linalg.LinAlgError):
        return None
    z = sol.x
    if not np.all(np.isfinite(z)):
        return None
    res = fun(z)
    resid = float(np.max(np.abs(res)))
    if n <= 6 and not resid < ROOT_TOL:
        return None
    if n > 6 and not sol.success:
        return None
    X = z[:6].copy()
    X[3:] = canonical_angles(X[3:])
    if abs(math.cos(X[4])) < 1e-6:
        return None
    if n >= 6:
        return FkSolution(X, resid, None, True)
    tau = z[6:] * mg
    return FkSolution(X, resid, tau, bool(np.all(tau >= 0.0)))


def forward_kinematics(geom: Geometry, lengths: ArrayLike, near: ArrayLike | None = None,
                       taut_only: bool = True) -> list[FkSolution]:
    """Every forward-kinematics solution found for the measured ``lengths`` (n,) [m] (module docstring), each
    once (one orientation, :func:`canonical_angles`); sorted by the distance from ``near`` (6,) [m, rad] when given,
    else the roots first, those within the robot's tilt_max first, then by tilt. For n < 6,
    solutions with a pushing cable are dropped unless ``taut_only`` is False. For n > 6 (least squares) the
    solutions are the local minima found. An empty list when none is found. ValueError for lengths of the wrong
    shape or not finite and positive."""
    Lm = np.asarray(lengths, dtype=float)
    n = geom.ncables
    if Lm.shape != (n,) or not np.all(np.isfinite(Lm)) or not np.all(Lm > 0.0):
        raise ValueError(f"the lengths of a {n}-cable robot are {n} finite numbers > 0 m, got {Lm.tolist()}")
    X0 = None if near is None else np.asarray(near, dtype=float)
    if X0 is not None and (X0.shape != (6,) or not np.all(np.isfinite(X0))):
        raise ValueError(f"near is a pose of 6 finite numbers [x, y, z, alpha, beta, gamma], got {X0.tolist()}")
    found: list[FkSolution] = []
    for start in _starts(geom, X0):
        s = _solve_from(geom, Lm, start)
        if s is None or (taut_only and not s.taut):
            continue
        if any(np.max(np.abs(s.pose - f.pose)) < SAME_SOLUTION for f in found):
            continue
        found.append(s)
    if n > 6 and found:  # least squares: keep the global minima (within rounding of the best residual)
        best = min(f.residual for f in found)
        found = [f for f in found if f.residual <= best + 1e-9 + 1e-6 * best]
    if X0 is not None:
        found.sort(key=lambda f: float(np.max(np.abs(f.pose - X0))))
    else:
        found.sort(key=lambda f: (f.residual > ROOT_TOL, float(max(abs(f.pose[3]), abs(f.pose[4]))) > geom.tilt_max,
                                  float(max(abs(f.pose[3]), abs(f.pose[4])))))
    return found


def fk_error_grid(geom: Geometry, poses: Sequence[np.ndarray], quantum: float) -> np.ndarray:
    """The forward kinematics' error at each true pose (k, 6) [m, rad] from its lengths quantized to ``quantum``
    [m]: pose of the solution nearest the truth minus the truth, NaN rows where none is found; shape (k, 6)."""
    out = np.full((len(poses), 6), np.nan)
    for k, X in enumerate(poses):
        sols = forward_kinematics(geom, quantize(cable_lengths(geom, X), quantum), near=X)
        if sols:
            out[k] = sols[0].pose - X
    return out
