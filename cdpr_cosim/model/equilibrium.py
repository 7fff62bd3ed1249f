"""Static equilibrium of the 4-cable CDPR (NumPy/SciPy reference).

For a given position p = (x, y, z) of the combined centre of mass [m] and yaw gamma [rad], the static
equilibrium is the tilt (alpha, beta) [rad] and the cable tensions tau (4,) [N] that solve the six
equations

    J^T(X) tau = [0, 0, m g, 0, 0, 0],   X = [x, y, z, alpha, beta, gamma],

i.e. the cable forces carry the weight and exert no moment about the combined CoM (conventions of
:mod:`cdpr_cosim.model.dynamics`). Six equations, six unknowns: the solutions are generically isolated
points, and there are usually several of them (the platform turned upside down, but also distinct nearby
tilts: at (2, 2, 1.5) with the crossed preset two feasible roots lie about 0.5 deg apart). Where the
wrench matrix loses rank at the root (the level platform at the room centre) the tensions form a
one-parameter family and the minimum-norm member is reported (``Equilibrium.unique`` is False).

The solver runs a Levenberg-Marquardt least-squares fit from several starting guesses, then polishes every
root with Newton iterations until the wrench residual stops decreasing (machine precision, ~1e-13 N for the
default geometry). Among the roots it reports a feasible one (every tension within [tension_min,
tension_max], |alpha|, |beta| <= tilt_max) with the smallest tilt max(|alpha|, |beta|); if none is
feasible, the root with the smallest tilt, together with the reason it is infeasible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cdpr_cosim.errors import UserError

from .dynamics import cable_vectors, rotation, wrench_from_cables, wrench_matrix
from .geometry import Geometry

__all__ = ["Equilibrium", "EquilibriumError", "require_equilibrium", "static_equilibrium"]

# Starting tilts (alpha, beta) [rad]: level and a ring around it first; a wider grid only when those give
# no feasible root.
NEAR_STARTS = (
    (0.0, 0.0),
    *((0.3 * math.cos(k * math.pi / 4), 0.3 * math.sin(k * math.pi / 4)) for k in range(8)),
)
# The wide grid, in units of tilt_max: it covers the admissible tilt box (and a little beyond) densely.
_WIDE_STARTS = tuple((a, b) for a in (-1.2, -0.6, 0.0, 0.6, 1.2) for b in (-1.2, -0.6, 0.0, 0.6, 1.2))
_CANDIDATE_TOL = 1e-6  # polish a least-squares solution whose scaled residual |F| / (m g) is below this
_ROOT_TOL = 1e-12  # and accept it as a root if the polished scaled residual is below this
_RANK_TOL = 1e-9  # W is rank-deficient if its smallest singular value is below this times its largest
_SAME_ROOT = 1e-6  # roots closer than this (scaled unknowns) are the same root


class EquilibriumError(UserError, ValueError):
    """No feasible static equilibrium at the requested pose; the message gives the reason."""


@dataclass(frozen=True, eq=False)
class Equilibrium:
    """A static equilibrium (or the best infeasible candidate) of the CDPR.

    Attributes:
        pose: (6,) X = [x, y, z, alpha, beta, gamma] [m, rad]; alpha, beta wrapped to (-pi, pi].
            NaN for alpha and beta when no equilibrium was found.
        tensions: (4,) cable tensions [N] solving J^T(X) tau = [0, 0, m g, 0, 0, 0] (NaN if none found).
        residual: max abs of J^T(X) tau - [0, 0, m g, 0, 0, 0] [N or N m] (inf if none found).
        feasible: all tensions within [tension_min, tension_max], |alpha| and |beta| <= tilt_max, the
            position inside the room, and an equilibrium found.
        reason: empty when feasible; otherwise sentences, joined by '; ', saying why not.
        unique: False when the tensions are not unique at this pose (the wrench matrix has rank < 4, e.g.
            the level platform at the centre of the room): a one-parameter family of tensions balances the
            weight, and the minimum-norm member is reported.
    """

    pose: np.ndarray
    tensions: np.ndarray
    residual: float
    feasible: bool
    reason: str
    unique: bool = True

    def __post_init__(self) -> None:
        for attr in ("pose", "tensions"):
            arr = np.array(getattr(self, attr), dtype=float, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)


def _wrap(angle: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    a = math.remainder(angle, 2.0 * math.pi)
    return math.pi if a == -math.pi else a


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of two (n, 3) arrays (np.cross is slow on small arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _residual_and_jacobian(
    geom: Geometry, p: np.ndarray, gamma: float, u: np.ndarray, need_jac: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Scaled residual F = (J^T(X) tau - w) / (m g), tau = m g u[2:], and its Jacobian dF/du (6, 6).

    u = [alpha, beta, tau_1 / (m g), ..., tau_4 / (m g)].
    """
    X = np.array([p[0], p[1], p[2], u[0], u[1], gamma])
    R = rotation(X[3:])
    r, L, e = cable_vectors(geom, X, R)
    W = wrench_from_cables(r, L, e)
    s = u[2:]
    F = W @ s
    F[2] -= 1.0
    if not need_jac:
        return F, None
    a, b, c = u[0], u[1], gamma
    sa, ca, sb, cb, sc, cc = math.sin(a), math.cos(a), math.sin(b), math.cos(b), math.sin(c), math.cos(c)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    Ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    Rz = np.array([[cc, -sc, 0.0], [sc, cc, 0.0], [0.0, 0.0, 1.0]])
    dRx = np.array([[0.0, 0.0, 0.0], [0.0, -sa, -ca], [0.0, ca, -sa]])
    dRy = np.array([[-sb, 0.0, cb], [0.0, 0.0, 0.0], [-cb, 0.0, -sb]])
    Jac = np.empty((6, 6))
    Jac[:, 2:] = W
    for k, dR in enumerate((Rz @ Ry @ dRx, Rz @ dRy @ Rx)):
        dr = geom.attach @ dR.T  # (4, 3) d(R b_i)
        # d e_i = -(I - e_i e_i^T) d r_i / L_i
        de = -(dr - e * np.einsum("ij,ij->i", e, dr)[:, None]) / L[:, None]
        dm = _cross_rows(dr, e) + _cross_rows(r, de)
        Jac[:3, k] = de.T @ s
        Jac[3:, k] = dm.T @ s
    return F, Jac


def find_root(geom: Geometry, p: np.ndarray, gamma: float, start: tuple[float, float]) -> np.ndarray | None:
    """Levenberg-Marquardt from one start, then Newton polish; the scaled unknowns u of a root, or None."""
    u0 = np.array([start[0], start[1], 0.25, 0.25, 0.25, 0.25])

    def fun(u: np.ndarray) -> np.ndarray:
        return _residual_and_jacobian(geom, p, gamma, u, False)[0]

    def jac(u: np.ndarray) -> np.ndarray:
        return _residual_and_jacobian(geom, p, gamma, u, True)[1]  # type: ignore[return-value]

    from scipy.optimize import least_squares  # here: a census worker handed its start never imports SciPy

    try:
        sol = least_squares(fun, u0, jac=jac, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=50)
        if not np.all(np.isfinite(sol.x)) or np.max(np.abs(sol.fun)) > _CANDIDATE_TOL:
            return None
        u, r = _polish(geom, p, gamma, sol.x)
    except (ValueError, np.linalg.LinAlgError):
        return None
    return u if r <= _ROOT_TOL else None


def _polish(geom: Geometry, p: np.ndarray, gamma: float, u: np.ndarray) -> tuple[np.ndarray, float]:
    """Newton iterations until the residual stops decreasing: the best iterate and its scaled residual.

    Where the tensions are not unique (W rank-deficient at the root, e.g. the level platform at the room
    centre) the minimum-norm tensions for the root's tilt are taken instead of Newton's arbitrary ones.
    """
    u = u.copy()
    u[0], u[1] = _wrap(float(u[0])), _wrap(float(u[1]))
    F, J = _residual_and_jacobian(geom, p, gamma, u, True)
    best_u, best_r = u, float(np.max(np.abs(F)))
    stalled = 0
    for _ in range(10):
        try:
            step = np.linalg.solve(J, F)  # type: ignore[arg-type]
        except np.linalg.LinAlgError:
            break
        u = u - step
        F, J = _residual_and_jacobian(geom, p, gamma, u, True)
        r = float(np.max(np.abs(F)))
        if r < best_r:
            best_u, best_r, stalled = u, r, 0
            if r == 0.0:
                break
        else:
            stalled += 1
            if stalled >= 2 or r > 4.0 * best_r:
                break
    if not tensions_unique(geom, p, gamma, best_u):
        W = wrench_matrix(geom, np.array([p[0], p[1], p[2], best_u[0], best_u[1], gamma]))
        best_u = best_u.copy()
        best_u[2:] = np.linalg.lstsq(W, np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), rcond=None)[0]
        best_r = float(np.max(np.abs(_residual_and_jacobian(geom, p, gamma, best_u, False)[0])))
    return best_u, best_r


def tensions_unique(geom: Geometry, p: np.ndarray, gamma: float, u: np.ndarray) -> bool:
    """Whether W(X) has full column rank 4, i.e. the tensions at this tilt are unique."""
    W = wrench_matrix(geom, np.array([p[0], p[1], p[2], u[0], u[1], gamma]))
    sv = np.linalg.svd(W, compute_uv=False)
    return bool(sv[-1] > _RANK_TOL * sv[0])


def violations(geom: Geometry, u: np.ndarray) -> list[str]:
    mg = geom.mass * geom.g
    out = []
    tmin, tmax, tilt_deg = geom.tension_min, geom.tension_max, math.degrees(geom.tilt_max)
    for i, t in enumerate(u[2:] * mg):
        if t < tmin:
            out.append(f"cable {i + 1} tension {t:.2f} N is below tension_min = {tmin:g} N (slack)")
        elif t > tmax:
            out.append(f"cable {i + 1} tension {t:.2f} N is above tension_max = {tmax:g} N")
    for name, ang in (("alpha", u[0]), ("beta", u[1])):
        if abs(ang) > geom.tilt_max:
            out.append(f"tilt {name} = {math.degrees(ang):.2f} deg exceeds tilt_max = {tilt_deg:g} deg")
    return out


def static_equilibrium(
    geom: Geometry,
    x: float,
    y: float,
    z: float,
    gamma: float = 0.0,
    *,
    guess: tuple[float, float] | None = None,
) -> Equilibrium:
    """Static equilibrium of the platform with its combined CoM at (x, y, z) [m] and yaw gamma [rad].

    Solves J^T(X) tau = [0, 0, m g, 0, 0, 0] for alpha, beta [rad] and tau (4,) [N] (X = [x, y, z, alpha,
    beta, gamma]). The equations have several isolated solutions; see the module docstring for which one
    is reported. ``guess`` = (alpha, beta) [rad] is an extra starting guess, tried first; it does not
    change which root is reported.

    Returns an :class:`Equilibrium`; infeasibility (a tension outside [tension_min, tension_max], a tilt
    beyond tilt_max, a position outside the room, no solution) is reported in ``feasible``/``reason``,
    never raised (see :func:`require_equilibrium`). Non-finite inputs raise ``ValueError``.
    """
    p = np.array([x, y, z], dtype=float)
    gamma = float(gamma)
    if not (np.all(np.isfinite(p)) and math.isfinite(gamma)):
        raise ValueError(f"pose must be finite, got x={x}, y={y}, z={z}, gamma={gamma}")
    reasons = []
    if np.any(p < 0.0) or np.any(p > geom.room):
        rx, ry, rz = (f"{v:g}" for v in geom.room)
        reasons.append(
            f"position ({x:g}, {y:g}, {z:g}) m is outside the room [0, {rx}] x [0, {ry}] x [0, {rz}] m"
        )

    roots: list[np.ndarray] = []

    def search(starts: tuple[tuple[float, float], ...]) -> None:
        for start in starts:
            u = find_root(geom, p, gamma, start)
            if u is not None and not any(np.max(np.abs(u - v)) < _SAME_ROOT for v in roots):
                roots.append(u)

    search(((float(guess[0]), float(guess[1])),) if guess is not None else ())
    search(NEAR_STARTS)
    if not any(not violations(geom, u) for u in roots):
        search(tuple((a * geom.tilt_max, b * geom.tilt_max) for a, b in _WIDE_STARTS))

    if not roots:
        reasons.append("no equilibrium found (the solver converged from none of its starting guesses)")
        return Equilibrium(
            pose=np.array([x, y, z, np.nan, np.nan, gamma]),
            tensions=np.full(4, np.nan),
            residual=math.inf,
            feasible=False,
            reason="; ".join(reasons),
        )

    def rank(u: np.ndarray) -> tuple[bool, float]:
        return (bool(violations(geom, u)), max(abs(u[0]), abs(u[1])))

    best = min(roots, key=rank)
    pose = np.array([x, y, z, best[0], best[1], gamma])
    tensions = best[2:] * (geom.mass * geom.g)
    wrench = wrench_matrix(geom, pose) @ tensions
    wrench[2] -= geom.mass * geom.g
    reasons.extend(violations(geom, best))
    return Equilibrium(
        pose=pose,
        tensions=tensions,
        residual=float(np.max(np.abs(wrench))),
        feasible=not reasons,
        reason="; ".join(reasons),
        unique=tensions_unique(geom, p, gamma, best),
    )


def require_equilibrium(geom: Geometry, x: float, y: float, z: float, gamma: float = 0.0) -> Equilibrium:
    """Like :func:`static_equilibrium`, but raise :class:`EquilibriumError` (with the reason) if infeasible.

    Returns the feasible :class:`Equilibrium` otherwise.
    """
    eq = static_equilibrium(geom, x, y, z, gamma)
    if not eq.feasible:
        raise EquilibriumError(
            f"no feasible static equilibrium at (x, y, z, gamma) = ({x:g}, {y:g}, {z:g}, {gamma:g}) "
            f"for geometry {geom.name!r}: {eq.reason}"
        )
    return eq
