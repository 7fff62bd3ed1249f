"""Every static equilibrium at a set point, with its feasibility and the stability of the zero dynamics there.

At a set point (x, y, z, gamma) the static equations J^T(X) tau = [0, 0, m g, 0, 0, 0] (6 equations in
alpha, beta, tau_1..tau_4; conventions of :mod:`cdpr_cosim.model.equilibrium`) have several isolated
solutions. :func:`equilibria` finds those a solver reaches: the Levenberg-Marquardt + Newton root finder of
:mod:`cdpr_cosim.model.equilibrium` from a grid of starting tilts over the whole torus (alpha, beta) in
(-pi, pi]^2 and the module's near-level starts, roots deduplicated by their tilt (wrapped). For each:

* feasibility: tensions within the geometry's [tension_min, tension_max] (so positive), tilt within
  tilt_max (:func:`cdpr_cosim.model.equilibrium.static_equilibrium`'s rule);
* the linearized zero dynamics under the paper's law: the outputs (x, y, z, gamma) held at the set point by
  the unsaturated linearizing control (:func:`~cdpr_cosim.model.control_law.control_law` without limits),
  the plant's forward dynamics (tensions as commanded, also negative ones: at an infeasible equilibrium
  with a pushing cable this is the model's linearization, not the real robot's) restricted to
  zeta = (alpha, beta, dalpha, dbeta), central differences; its eigenvalues [1/s] and their type
  (:func:`stability_type`: centre, saddle, saddle-centre, focus-focus, stable/unstable node or focus).

The hold point is the least tilted feasible root (the one the scenarios start from and end at:
:func:`~cdpr_cosim.model.equilibrium.static_equilibrium`'s choice); the result gives the tilt distance
[deg] from it to the nearest equilibrium whose zero dynamics are unstable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cdpr_cosim.model.control_law import control_law, require_regular_decoupling
from cdpr_cosim.model.dynamics import decoupling, forward_dynamics, wrench_matrix
from cdpr_cosim.model.equilibrium import NEAR_STARTS, find_root, tensions_unique, violations
from cdpr_cosim.model.geometry import Geometry

__all__ = ["Equilibria", "EquilibriumPoint", "equilibria", "stability_type", "tilt_distance_deg",
           "zero_dynamics_eigenvalues"]

GRID = 8  # starting tilts per axis of the (alpha, beta) torus
_SAME = 1e-6  # [rad] roots whose tilts differ by less are one equilibrium
_REL_TOL = 1e-6  # |Re lambda| below this times max |lambda| counts as zero


@dataclass(frozen=True, eq=False)
class EquilibriumPoint:
    """One static equilibrium.

    Attributes:
        alpha, beta: tilt [rad], wrapped to (-pi, pi]. tensions: (4,) [N] (minimum-norm if not unique).
        residual: max |J^T tau - [0, 0, m g, 0, 0, 0]| [N, N m]. feasible / reason: as
            :class:`~cdpr_cosim.model.equilibrium.Equilibrium`. unique: the tensions are unique.
        eigenvalues: (4,) complex [1/s] of the linearized zero dynamics (NaN if undefined there).
        stability: :func:`stability_type` of them. stable: no eigenvalue with a positive real part.
        condition_number: of the decoupling matrix there (inf if singular).
    """

    alpha: float
    beta: float
    tensions: np.ndarray
    residual: float
    feasible: bool
    reason: str
    unique: bool
    eigenvalues: np.ndarray
    stability: str
    stable: bool
    condition_number: float

    @property
    def max_tilt_deg(self) -> float:
        """max(|alpha|, |beta|) [deg]."""
        return math.degrees(max(abs(self.alpha), abs(self.beta)))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"alpha_deg": math.degrees(self.alpha), "beta_deg": math.degrees(self.beta),
                "tensions_N": self.tensions.tolist(), "residual": self.residual, "feasible": self.feasible,
                "reason": self.reason, "unique_tensions": self.unique,
                "eigenvalues": [[float(w.real), float(w.imag)] for w in self.eigenvalues],
                "stability": self.stability, "stable": self.stable,
                "condition_number": self.condition_number if math.isfinite(self.condition_number) else None}


@dataclass(frozen=True, eq=False)
class Equilibria:
    """All equilibria found at ``point`` (x, y, z, gamma) [m, rad], sorted by max tilt.

    ``hold``: index of the least tilted feasible one (None if none is feasible); ``nearest_unstable``: index
    of the unstable one nearest to it in tilt, ``distance_deg`` that tilt distance (None without either).
    """

    point: tuple[float, float, float, float]
    geometry: str
    points: list[EquilibriumPoint]
    hold: int | None
    nearest_unstable: int | None
    distance_deg: float | None

    def to_dict(self) -> dict:
        """JSON-ready dict (equilibria.json)."""
        return {"point": list(self.point), "geometry": self.geometry, "hold": self.hold,
                "nearest_unstable": self.nearest_unstable, "tilt_distance_deg": self.distance_deg,
                "equilibria": [p.to_dict() for p in self.points]}


def tilt_distance_deg(a: EquilibriumPoint, b: EquilibriumPoint) -> float:
    """Euclidean distance of two tilts (alpha, beta), angles wrapped, [deg]."""
    d = [math.remainder(a.alpha - b.alpha, 2.0 * math.pi), math.remainder(a.beta - b.beta, 2.0 * math.pi)]
    return math.degrees(math.hypot(*d))


def stability_type(eigenvalues: np.ndarray, rel_tol: float = _REL_TOL) -> tuple[str, bool]:
    """(type, stable) of a linear system with these eigenvalues [1/s].

    Real parts within rel_tol * max |lambda| count as zero. All zero: ``centre`` (``degenerate`` if an
    eigenvalue is itself zero); all negative: ``stable node`` / ``stable focus`` (some complex); all
    positive: ``unstable node`` / ``unstable focus``; mixed: the parts joined by '-' - ``saddle`` (real
    eigenvalues of both signs, or real ones beside the others), ``focus-focus`` (complex ones off the axis),
    ``centre`` (imaginary ones): e.g. ``saddle-centre``. ``stable``: no real part above the tolerance
    (linearly stable: neutral or asymptotic).
    """
    w = np.asarray(eigenvalues, dtype=complex)
    if not np.all(np.isfinite(w)):
        return "undefined", False
    tol = rel_tol * max(float(np.abs(w).max()), 1e-300)
    re, im = w.real, w.imag
    pos, neg, zero = re > tol, re < -tol, np.abs(re) <= tol
    real = np.abs(im) <= tol
    stable = not pos.any()
    if zero.all():
        return ("degenerate" if (real & zero).any() else "centre"), True
    if not zero.any() and (pos.all() or neg.all()):
        return ("stable " if neg.all() else "unstable ") + ("node" if real.all() else "focus"), stable
    parts = []
    if (real & ~zero).any():
        parts.append("saddle")
    if (~real & ~zero).any():
        parts.append("focus-focus")
    if zero.any():
        parts.append("centre" if not (real & zero).any() else "degenerate")
    return "-".join(parts), stable


def zero_dynamics_eigenvalues(geom: Geometry, pose: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """(4,) eigenvalues [1/s] of the zero dynamics linearized at the static equilibrium ``pose`` (6,).

    zeta = (alpha, beta, dalpha, dbeta); the outputs held at the pose's x, y, z, gamma by the unsaturated
    control law of ``geom``, tensions applied as commanded; central differences of step ``step``.
    Raises ValueError or numpy.linalg.LinAlgError where the law or the dynamics are undefined (among them
    :class:`~cdpr_cosim.model.control_law.SingularDecouplingError` where the decoupling matrix is singular).
    """
    require_regular_decoupling(geom, pose)
    base = np.concatenate((np.asarray(pose, dtype=float), np.zeros(6)))
    ref = base[[0, 1, 2, 5]]
    zero4 = np.zeros(4)
    idx = [3, 4, 9, 10]

    def rhs(zeta: np.ndarray) -> np.ndarray:
        s = base.copy()
        s[idx] = zeta
        tau = control_law(geom, s[:6], s[6:], ref, zero4, zero4, tension_min=-1e12, tension_max=1e12,
                          max_condition_number=1e15)[0]
        return np.concatenate((s[9:11], forward_dynamics(geom, s[:6], s[6:], tau)[3:5]))

    z0 = base[idx]
    J = np.empty((4, 4))
    for k in range(4):
        e = np.zeros(4)
        e[k] = step
        J[:, k] = (rhs(z0 + e) - rhs(z0 - e)) / (2.0 * step)
    return np.linalg.eigvals(J)


def _point(geom: Geometry, p: np.ndarray, gamma: float, u: np.ndarray) -> EquilibriumPoint:
    mg = geom.mass * geom.g
    pose = np.array([p[0], p[1], p[2], u[0], u[1], gamma])
    tensions = u[2:] * mg
    wrench = wrench_matrix(geom, pose) @ tensions
    wrench[2] -= mg
    reasons = violations(geom, u)
    try:
        w = zero_dynamics_eigenvalues(geom, pose)
    except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
        w = np.full(4, np.nan + 0j)
    kind, stable = stability_type(w)
    try:
        sv = np.linalg.svd(decoupling(geom, pose, np.zeros(6))[0], compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    except (ValueError, np.linalg.LinAlgError):
        cond = math.inf
    return EquilibriumPoint(alpha=float(u[0]), beta=float(u[1]), tensions=tensions,
                            residual=float(np.max(np.abs(wrench))), feasible=not reasons, reason="; ".join(reasons),
                            unique=tensions_unique(geom, p, gamma, u), eigenvalues=w, stability=kind,
                            stable=stable, condition_number=cond)


def equilibria(geom: Geometry, x: float, y: float, z: float, gamma: float = 0.0, *, grid: int = GRID) -> Equilibria:
    """Every static equilibrium the solver finds at (x, y, z) [m], yaw gamma [rad] (see the module docstring).

    ``grid`` starting tilts per axis over (-pi, pi]^2 (offset by 0.01 rad from the grid lines, so that no
    start sits on a symmetry), after the near-level starts. ValueError for a non-finite point.
    """
    p = np.array([x, y, z], dtype=float)
    gamma = float(gamma)
    if not (np.all(np.isfinite(p)) and math.isfinite(gamma)):
        raise ValueError(f"the set point must be finite, got ({x}, {y}, {z}, {gamma})")
    ticks = np.linspace(-math.pi, math.pi, int(grid), endpoint=False) + 0.01
    starts = [*NEAR_STARTS, *((float(a), float(b)) for a in ticks for b in ticks)]
    roots: list[np.ndarray] = []
    for start in starts:
        u = find_root(geom, p, gamma, start)
        if u is None:
            continue
        if not any(max(abs(math.remainder(u[k] - v[k], 2.0 * math.pi)) for k in (0, 1)) < _SAME for v in roots):
            roots.append(u)
    points = sorted((_point(geom, p, gamma, u) for u in roots), key=lambda q: (q.max_tilt_deg, q.alpha, q.beta))
    feasible = [i for i, q in enumerate(points) if q.feasible]
    hold = feasible[0] if feasible else None
    near = dist = None
    if hold is not None:
        unstable = [i for i, q in enumerate(points) if not q.stable]
        if unstable:
            near = min(unstable, key=lambda i: tilt_distance_deg(points[hold], points[i]))
            dist = tilt_distance_deg(points[hold], points[near])
    return Equilibria((float(x), float(y), float(z), gamma), geom.name, points, hold, near, dist)
