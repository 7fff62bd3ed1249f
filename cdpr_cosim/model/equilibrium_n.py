"""Static equilibrium of an n-cable CDPR (3 <= n <= 12), NumPy/SciPy reference.

A set point fixes as many pose coordinates as the robot has cables, at most six (:func:`setpoint_indices`):
3 cables x, y, z; 4 cables x, y, z, gamma (the paper's outputs); 5 cables x, y, z, beta, gamma; 6 and more the
full pose. The equilibrium is the rest of the pose and the tensions tau (n,) [N] that solve

    J^T(X) tau = [0, 0, m g, 0, 0, 0]

(conventions of :mod:`cdpr_cosim.model.dynamics`):

* n = 4: :func:`cdpr_cosim.model.equilibrium.static_equilibrium`, unchanged (alpha, beta and 4 tensions).
* n = 3 or 5: the 6 - n free angles and the n tensions, six equations in six unknowns, solved by
  Levenberg-Marquardt from several starts; the feasible root with the smallest tilt is reported.
* n = 6: the pose is given, J^T is square: tau = (J^T)^-1 w.
* n > 6: the pose is given and the tensions are redundant: the closed-form tension distribution
  tau = tau_m + pinv(J^T) (w - J^T tau_m), tau_m the middle of the tension range (Pott's closed-form method),
  the member of the (n - 6)-parameter family of balancing tensions nearest to tau_m.

Feasibility as in the 4-cable solver: every tension within [tension_min, tension_max], |alpha|, |beta| <=
tilt_max, the position inside the room.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .dynamics import wrench_matrix
from .equilibrium import Equilibrium, EquilibriumError, static_equilibrium
from .geometry import Geometry

__all__ = ["equilibrium_at", "require_equilibrium_at", "setpoint_indices"]

_ROOT_TOL = 1e-11  # a root's scaled residual |F| / (m g) must be below this
_SAME_ROOT = 1e-6
_STARTS = (0.0, 0.3, -0.3)


def setpoint_indices(n: int) -> tuple[int, ...]:
    """The indices in X = [x, y, z, alpha, beta, gamma] of the coordinates a set point of an n-cable robot
    gives (the others are free and found by the equilibrium)."""
    return {3: (0, 1, 2), 4: (0, 1, 2, 5), 5: (0, 1, 2, 4, 5)}.get(n, (0, 1, 2, 3, 4, 5))


def _pose(n: int, setpoint: Sequence[float], angles: Sequence[float]) -> np.ndarray:
    X = np.zeros(6)
    given = setpoint_indices(n)
    X[list(given)] = setpoint
    free = [k for k in range(6) if k not in given]
    X[free] = angles
    return X


def _violations(geom: Geometry, X: np.ndarray, tau: np.ndarray) -> list[str]:
    out = []
    for i, t in enumerate(tau):
        if t < geom.tension_min:
            out.append(f"cable {i + 1} tension {t:.2f} N is below tension_min = {geom.tension_min:g} N (slack)")
        elif t > geom.tension_max:
            out.append(f"cable {i + 1} tension {t:.2f} N is above tension_max = {geom.tension_max:g} N")
    for name, ang in (("alpha", X[3]), ("beta", X[4])):
        if abs(ang) > geom.tilt_max:
            out.append(f"tilt {name} = {math.degrees(ang):.2f} deg exceeds tilt_max = "
                       f"{math.degrees(geom.tilt_max):g} deg")
    if np.any(X[:3] < 0.0) or np.any(X[:3] > geom.room):
        out.append(f"position ({X[0]:g}, {X[1]:g}, {X[2]:g}) m is outside the room")
    return out


def _result(geom: Geometry, X: np.ndarray, tau: np.ndarray, unique: bool = True) -> Equilibrium:
    w = wrench_matrix(geom, X) @ tau
    w[2] -= geom.mass * geom.g
    reasons = _violations(geom, X, tau)
    return Equilibrium(pose=X, tensions=tau, residual=float(np.max(np.abs(w))), feasible=not reasons,
                       reason="; ".join(reasons), unique=unique)


def _underconstrained(geom: Geometry, setpoint: Sequence[float]) -> Equilibrium:
    """n = 3 or 5: the free angles and the tensions from six equations."""
    n = geom.ncables
    k = 6 - n
    mg = geom.mass * geom.g
    e3 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])

    def fun(u: np.ndarray) -> np.ndarray:
        return wrench_matrix(geom, _pose(n, setpoint, u[:k])) @ u[k:] - e3

    roots: list[np.ndarray] = []
    starts = [np.array(a) for a in np.array(np.meshgrid(*([_STARTS] * k))).reshape(k, -1).T]
    from scipy.optimize import least_squares  # here: a census worker handed its start never imports SciPy

    for start in starts:
        u0 = np.concatenate([start, np.full(n, 1.0 / n)])
        try:
            sol = least_squares(fun, u0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
        except (ValueError, np.linalg.LinAlgError):
            continue
        u = sol.x.copy()
        u[:k] = [math.remainder(a, 2.0 * math.pi) for a in u[:k]]
        if np.all(np.isfinite(u)) and np.max(np.abs(fun(u))) < _ROOT_TOL and \
                not any(np.max(np.abs(u - v)) < _SAME_ROOT for v in roots):
            roots.append(u)
    if not roots:
        X = _pose(n, setpoint, [math.nan] * k)
        return Equilibrium(pose=X, tensions=np.full(n, math.nan), residual=math.inf, feasible=False,
                           reason="no equilibrium found (the solver converged from none of its starting guesses)")

    def rank(u: np.ndarray) -> tuple[bool, float]:
        X = _pose(n, setpoint, u[:k])
        return (bool(_violations(geom, X, u[k:] * mg)), float(max(abs(X[3]), abs(X[4]))))

    best = min(roots, key=rank)
    return _result(geom, _pose(n, setpoint, best[:k]), best[k:] * mg)


def equilibrium_at(geom: Geometry, setpoint: Sequence[float]) -> Equilibrium:
    """The static equilibrium at a set point (:func:`setpoint_indices` of ``geom.ncables`` coordinates [m, rad]);
    infeasibility is reported in ``feasible`` / ``reason``, never raised. A wrong number of coordinates or a
    non-finite one raises ValueError."""
    n = geom.ncables
    setpoint = [float(v) for v in setpoint]
    if len(setpoint) != len(setpoint_indices(n)) or not all(math.isfinite(v) for v in setpoint):
        raise ValueError(f"a set point of a {n}-cable robot is {len(setpoint_indices(n))} finite numbers, "
                         f"got {setpoint}")
    if n == 4:
        return static_equilibrium(geom, *setpoint)
    if n < 6:
        return _underconstrained(geom, setpoint)
    X = np.array(setpoint)
    W = wrench_matrix(geom, X)
    w = np.array([0.0, 0.0, geom.mass * geom.g, 0.0, 0.0, 0.0])
    sv = np.linalg.svd(W, compute_uv=False)
    if not sv[-1] > 1e-9 * sv[0]:
        return Equilibrium(pose=X, tensions=np.full(n, math.nan), residual=math.inf, feasible=False,
                           reason="the wrench matrix is singular at this pose (no tensions balance the weight)",
                           unique=False)
    if n == 6:
        tau = np.linalg.solve(W, w)
    else:
        mid = np.full(n, 0.5 * (geom.tension_min + geom.tension_max))
        tau = mid + np.linalg.pinv(W) @ (w - W @ mid)
    return _result(geom, X, tau, unique=n == 6)


def require_equilibrium_at(geom: Geometry, setpoint: Sequence[float]) -> Equilibrium:
    """:func:`equilibrium_at`, raising :class:`~cdpr_cosim.model.equilibrium.EquilibriumError` (with the
    reason) when it is infeasible."""
    eq = equilibrium_at(geom, setpoint)
    if not eq.feasible:
        shown = ", ".join(f"{v:g}" for v in setpoint)
        raise EquilibriumError(f"no feasible static equilibrium at the set point ({shown}) for geometry "
                               f"{geom.name!r}: {eq.reason}")
    return eq
