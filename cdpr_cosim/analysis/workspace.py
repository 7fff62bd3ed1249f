"""Static equilibrium workspace of the CDPR on an (x, y) grid at a given height z and yaw gamma.

A point is **feasible** where a static equilibrium exists (J^T(X) tau = [0, 0, m g, 0, 0, 0], see
:mod:`cdpr_cosim.model.equilibrium`) with every tension in [tension_min, tension_max] and |alpha|, |beta| <=
tilt_max. For speed the equilibria of the whole grid are solved together: a vectorized damped Newton
iteration from several starting tilts, then sweeps in which every point that is not yet feasible restarts
from the solutions of its feasible neighbours (warm starts), until nothing changes. Among the feasible roots
of a point the one with the smallest tilt is kept (the rule of
:func:`~cdpr_cosim.model.equilibrium.static_equilibrium`).

Reported per point: the tilt, the tensions, the **tension margin** min_i min(tau_i - tension_min,
tension_max - tau_i) [N] (the distance to the nearest tension limit; for infeasible points of a solved
equilibrium it is negative) and the 2-norm condition number of the decoupling matrix A = S M^-1 J^T at the
equilibrium (rest), which the controller inverts.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdpr_cosim.model.dynamics import decoupling
from cdpr_cosim.model.geometry import Geometry

__all__ = ["WorkspaceMap", "equilibria", "plot_workspace", "workspace", "write_csv"]

_STARTS = ((0.0, 0.0), *((0.3 * math.cos(k * math.pi / 4), 0.3 * math.sin(k * math.pi / 4)) for k in range(8)))
_ROOT_TOL = 1e-10  # scaled residual |F| / (m g) of an accepted root
DISTANCE_SCALE_DEG = (0.05, 100.0)  # [deg] the map's (logarithmic) colour scale of the unstable-equilibrium layer


def _rotations(alpha: np.ndarray, beta: np.ndarray, gamma: float) -> np.ndarray:
    """(N, 3, 3) R = Rz(gamma) Ry(beta) Rx(alpha)."""
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    sc, cc = math.sin(gamma), math.cos(gamma)
    R = np.empty(alpha.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cb * cc, cc * sa * sb - ca * sc, ca * cc * sb + sa * sc
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = cb * sc, ca * cc + sa * sb * sc, -cc * sa + ca * sb * sc
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sb, cb * sa, ca * cb
    return R


def _wrench(geom: Geometry, p: np.ndarray, alpha: np.ndarray, beta: np.ndarray, gamma: float) -> np.ndarray:
    """(N, 6, 4) wrench matrices J^T at positions p (N, 3) and tilts alpha, beta (N,)."""
    R = _rotations(alpha, beta, gamma)
    r = np.einsum("nij,kj->nki", R, geom.attach)  # (N, 4, 3) R b_i
    d = geom.anchors[None] - p[:, None, :] - r
    e = d / np.linalg.norm(d, axis=2, keepdims=True)
    W = np.empty((p.shape[0], 6, 4))
    W[:, :3, :] = np.transpose(e, (0, 2, 1))
    W[:, 3:, :] = np.transpose(np.cross(r, e), (0, 2, 1))
    return W


def _residual(geom: Geometry, p: np.ndarray, u: np.ndarray, gamma: float) -> np.ndarray:
    W = _wrench(geom, p, u[:, 0], u[:, 1], gamma)
    F = np.einsum("nij,nj->ni", W, u[:, 2:])
    F[:, 2] -= 1.0
    return F


def _newton(geom: Geometry, p: np.ndarray, u: np.ndarray, gamma: float, iterations: int = 40) -> tuple:
    """Damped Newton on the scaled unknowns u = (alpha, beta, tau / (m g)) (N, 6); returns (u, |F|max)."""
    u = u.copy()
    h = 1e-7
    lam = 1e-12
    for _ in range(iterations):
        W = _wrench(geom, p, u[:, 0], u[:, 1], gamma)
        F = np.einsum("nij,nj->ni", W, u[:, 2:])
        F[:, 2] -= 1.0
        J = np.empty((p.shape[0], 6, 6))
        J[:, :, 2:] = W
        for k in range(2):
            up = u.copy()
            up[:, k] += h
            J[:, :, k] = (_residual(geom, p, up, gamma) - F) / h
        JT = np.transpose(J, (0, 2, 1))
        step = np.linalg.solve(JT @ J + lam * np.eye(6), np.einsum("nij,nj->ni", JT, F)[..., None])[..., 0]
        step[:, :2] = np.clip(step[:, :2], -0.2, 0.2)
        u -= step
        u[:, :2] = np.remainder(u[:, :2] + np.pi, 2.0 * np.pi) - np.pi
    res = np.abs(_residual(geom, p, u, gamma)).max(axis=1)
    res[~np.isfinite(res)] = np.inf
    return u, res


def _score(geom: Geometry, u: np.ndarray, res: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(found, feasible, tilt) of candidate roots."""
    mg = geom.mass * geom.g
    found = res <= _ROOT_TOL
    tau = u[:, 2:] * mg
    tilt = np.abs(u[:, :2]).max(axis=1)
    feasible = found & np.all(tau >= geom.tension_min, axis=1) & np.all(tau <= geom.tension_max, axis=1) \
        & (tilt <= geom.tilt_max)
    return found, feasible, tilt


@dataclass(frozen=True, eq=False)
class Equilibria:
    """Equilibria at N points: ``pose`` (N, 6), ``tensions`` (N, 4) [N] (NaN where none was found),
    ``found`` and ``feasible`` (N,), ``tension_margin`` (N,) [N], ``condition_number`` (N,)."""

    pose: np.ndarray
    tensions: np.ndarray
    found: np.ndarray
    feasible: np.ndarray
    tension_margin: np.ndarray
    condition_number: np.ndarray


def equilibria(geom: Geometry, points: np.ndarray, gamma: float = 0.0,
               neighbours: Sequence[Sequence[int]] | None = None) -> Equilibria:
    """Static equilibria at the positions ``points`` (N, 3) [m] with yaw ``gamma`` [rad].

    ``neighbours[i]`` lists the indices whose solutions warm-start point i in the sweeps (default: the
    previous and next point). See the module docstring for the method.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    n = p.shape[0]
    if neighbours is None:
        neighbours = [[j for j in (i - 1, i + 1) if 0 <= j < n] for i in range(n)]
    best = np.full((n, 6), np.nan)
    best_found = np.zeros(n, dtype=bool)
    best_feas = np.zeros(n, dtype=bool)
    best_tilt = np.full(n, np.inf)

    def consider(idx: np.ndarray, u0: np.ndarray) -> None:
        u, res = _newton(geom, p[idx], u0, gamma)
        found, feas, tilt = _score(geom, u, res)
        for k, i in enumerate(idx):
            better = (feas[k] and (not best_feas[i] or tilt[k] < best_tilt[i] - 1e-9)) or \
                (found[k] and not best_feas[i] and (not best_found[i] or tilt[k] < best_tilt[i] - 1e-9))
            if better:
                best[i], best_found[i], best_feas[i], best_tilt[i] = u[k], found[k], feas[k], tilt[k]

    everyone = np.arange(n)
    for a, b in _STARTS:
        u0 = np.zeros((n, 6))
        u0[:, 0], u0[:, 1], u0[:, 2:] = a, b, 0.25
        consider(everyone, u0)
    for _ in range(max(4, int(math.sqrt(n)) + 2)):  # warm-start sweeps from feasible neighbours
        idx, starts = [], []
        for i in range(n):
            if best_feas[i]:
                continue
            for j in neighbours[i]:
                if best_feas[j]:
                    idx.append(i)
                    starts.append(best[j])
        if not idx:
            break
        before = best_feas.sum()
        consider(np.array(idx), np.array(starts))
        if best_feas.sum() == before:
            break
    mg = geom.mass * geom.g
    tensions = np.where(best_found[:, None], best[:, 2:] * mg, np.nan)
    pose = np.column_stack((p, np.where(best_found, best[:, 0], np.nan), np.where(best_found, best[:, 1], np.nan),
                            np.full(n, gamma)))
    margin = np.where(best_found, np.minimum(tensions - geom.tension_min, geom.tension_max - tensions).min(axis=1)
                      if n else np.zeros(0), np.nan)
    cond = np.full(n, np.nan)
    for i in np.nonzero(best_found)[0]:
        A, _ = decoupling(geom, pose[i], np.zeros(6))
        sv = np.linalg.svd(A, compute_uv=False)
        cond[i] = sv[0] / sv[-1] if sv[-1] > 0 else np.inf
    return Equilibria(pose, tensions, best_found, best_feas, margin, cond)


def unstable_distance(geom: Geometry, points: np.ndarray, gamma: float = 0.0, grid: int = 8) -> np.ndarray:
    """(N,) tilt distance [deg] at each position of ``points`` (N, 3) [m], yaw ``gamma`` [rad], from the hold
    point (the least tilted feasible static equilibrium) to the nearest equilibrium whose zero dynamics under
    the paper's law are unstable or undefined (a singular decoupling matrix there, as at a symmetric centre: 0
    when it is the hold point); NaN where there is no feasible equilibrium or no such one was found.

    The layer of :func:`workspace` (what :func:`cdpr_cosim.analysis.equilibria.equilibria` computes at one
    set point, for many at once): the vectorized Newton iteration of this module from the near-level starts
    and a ``grid`` x ``grid`` grid of starting tilts over the torus (-pi, pi]^2 (offset 0.01 rad), roots
    deduplicated by their wrapped tilt; then, per position, the roots in increasing tilt distance from the
    hold point are classified (:func:`~cdpr_cosim.analysis.equilibria.zero_dynamics_eigenvalues`,
    :func:`~cdpr_cosim.analysis.equilibria.stability_type`) until the first unstable one. Distances as
    :func:`~cdpr_cosim.analysis.equilibria.tilt_distance_deg` (Euclidean in (alpha, beta), wrapped).
    """
    from cdpr_cosim.analysis.equilibria import stability_type, zero_dynamics_eigenvalues

    p = np.asarray(points, dtype=float).reshape(-1, 3)
    n = p.shape[0]
    ticks = np.linspace(-math.pi, math.pi, int(grid), endpoint=False) + 0.01
    starts = [*_STARTS, *((float(a), float(b)) for a in ticks for b in ticks)]
    u0 = np.zeros((n * len(starts), 6))
    u0[:, :2] = np.repeat(np.array(starts)[None], n, axis=0).reshape(-1, 2)
    u0[:, 2:] = 0.25
    u, res = _newton(geom, np.repeat(p, len(starts), axis=0), u0, gamma)
    found, feasible, tilt = _score(geom, u, res)
    out = np.full(n, np.nan)
    for i in range(n):
        rows = slice(i * len(starts), (i + 1) * len(starts))
        roots: list[tuple[float, bool, np.ndarray]] = []
        for uk, fk, feas, tk in zip(u[rows], found[rows], feasible[rows], tilt[rows], strict=True):
            if fk and not any(max(abs(math.remainder(uk[j] - r[2][j], 2.0 * math.pi)) for j in (0, 1)) < 1e-6
                              for r in roots):
                roots.append((float(tk), bool(feas), uk))
        hold = min((r for r in roots if r[1]), key=lambda r: r[0], default=None)
        if hold is None:
            continue

        def distance(r: tuple, h: np.ndarray = hold[2]) -> float:
            return math.degrees(math.hypot(*(math.remainder(r[2][j] - h[j], 2.0 * math.pi) for j in (0, 1))))

        for r in sorted(roots, key=distance):
            pose = np.array([*p[i], r[2][0], r[2][1], gamma])
            try:
                w = zero_dynamics_eigenvalues(geom, pose)
            except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
                w = np.full(4, np.nan + 0j)  # undefined there (e.g. a singular decoupling): not stable, as equilibria
            if not stability_type(w)[1]:
                out[i] = distance(r)
                break
    return out


@dataclass(frozen=True, eq=False)
class WorkspaceMap:
    """The workspace on a grid: ``xs`` (nx,), ``ys`` (ny,) [m]; ``z`` [m]; ``gamma`` [rad]; per point
    (shape (ny, nx), row j = ys[j]): ``feasible``, ``found``, ``alpha``, ``beta`` [rad], ``tension_margin``
    [N], ``condition_number``; ``tensions`` (ny, nx, 4) [N]; ``geometry`` the geometry's name;
    ``unstable_distance_deg`` (ny, nx): the layer of :func:`unstable_distance` on every ``stability_stride``-th
    point in x and y (from the first), NaN elsewhere (None when the layer was not computed); ``stability_grid``
    (ny, nx) marks the points where it was."""

    geometry: str
    xs: np.ndarray
    ys: np.ndarray
    z: float
    gamma: float
    feasible: np.ndarray
    found: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    tensions: np.ndarray
    tension_margin: np.ndarray
    condition_number: np.ndarray
    unstable_distance_deg: np.ndarray | None = None
    stability_stride: int = 0

    @property
    def feasible_fraction(self) -> float:
        return float(self.feasible.mean())

    @property
    def stability_grid(self) -> np.ndarray:
        """(ny, nx) True where the unstable-equilibrium layer was computed."""
        mask = np.zeros(self.feasible.shape, dtype=bool)
        if self.unstable_distance_deg is not None:
            mask[::self.stability_stride, ::self.stability_stride] = True
        return mask


def workspace(geom: Geometry, z: float = 1.25, gamma: float = 0.0, spacing: float = 0.125,
              margin: float = 0.125, stability_spacing: float | None = None) -> WorkspaceMap:
    """The static equilibrium workspace at height ``z`` [m], yaw ``gamma`` [rad] on the grid of spacing
    ``spacing`` [m] covering the room's floor plan less ``margin`` [m] at each wall; with
    ``stability_spacing`` [m] also the tilt distance to the nearest unstable equilibrium
    (:func:`unstable_distance`) on every k-th grid point, k = max(1, round(stability_spacing / spacing)), where
    the map has a feasible equilibrium (NaN at the others)."""
    room = geom.room
    xs = np.arange(margin, room[0] - margin + 1e-9, spacing)
    ys = np.arange(margin, room[1] - margin + 1e-9, spacing)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack((X.ravel(), Y.ravel(), np.full(X.size, float(z))))
    ny, nx = X.shape
    neigh = []
    for j in range(ny):
        for i in range(nx):
            neigh.append([jj * nx + ii for jj, ii in ((j - 1, i), (j + 1, i), (j, i - 1), (j, i + 1))
                          if 0 <= jj < ny and 0 <= ii < nx])
    eq = equilibria(geom, pts, gamma, neigh)
    shape = (ny, nx)
    layer, stride = None, 0
    if stability_spacing is not None:
        stride = max(1, round(stability_spacing / spacing))
        layer = np.full(shape, np.nan)
        sub = np.zeros(shape, dtype=bool)
        sub[::stride, ::stride] = True
        todo = sub & eq.feasible.reshape(shape)  # elsewhere there is no hold point
        layer[todo] = unstable_distance(geom, pts.reshape(ny, nx, 3)[todo], gamma)
    return WorkspaceMap(geom.name, xs, ys, float(z), float(gamma), eq.feasible.reshape(shape),
                        eq.found.reshape(shape), eq.pose[:, 3].reshape(shape), eq.pose[:, 4].reshape(shape),
                        eq.tensions.reshape(ny, nx, 4), eq.tension_margin.reshape(shape),
                        eq.condition_number.reshape(shape), layer, stride)


def write_csv(ws: WorkspaceMap, path: Path) -> Path:
    """One row per grid point: x, y, z [m], gamma [rad], feasible, found, alpha, beta [deg], tension[1..4],
    tension_margin [N], condition_number, and with the layer ``unstable_distance_deg`` (:func:`unstable_distance`:
    empty where it was not computed, ``nan`` where there is no hold point or no unstable equilibrium)."""
    grid = ws.stability_grid
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["x", "y", "z", "gamma", "feasible", "found", "alpha_deg", "beta_deg",
                    *(f"tension[{i}]" for i in range(1, 5)), "tension_margin_N", "condition_number",
                    *(["unstable_distance_deg"] if ws.unstable_distance_deg is not None else [])])
        for j, y in enumerate(ws.ys):
            for i, x in enumerate(ws.xs):
                layer = []
                if ws.unstable_distance_deg is not None:
                    layer = [f"{ws.unstable_distance_deg[j, i]:.6g}" if grid[j, i] else ""]
                w.writerow([f"{x:.6g}", f"{y:.6g}", ws.z, ws.gamma, int(ws.feasible[j, i]), int(ws.found[j, i]),
                            f"{math.degrees(ws.alpha[j, i]):.6g}", f"{math.degrees(ws.beta[j, i]):.6g}",
                            *(f"{t:.6g}" for t in ws.tensions[j, i]), f"{ws.tension_margin[j, i]:.6g}",
                            f"{ws.condition_number[j, i]:.6g}", *layer])
    return Path(path)


def _extent(xs: np.ndarray, ys: np.ndarray) -> tuple[float, float, float, float]:
    dx = xs[1] - xs[0] if len(xs) > 1 else 1.0
    dy = ys[1] - ys[0] if len(ys) > 1 else 1.0
    return (xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2)


def plot_workspace(maps: Sequence[WorkspaceMap], path: Path, path_xy: np.ndarray | None = None) -> Path:
    """PNG: per map a column with the tension margin (feasible points) and log10 of the condition number, and,
    where a map has it, the tilt distance to the nearest unstable equilibrium (its coarser grid); infeasible
    points grey. ``path_xy`` (n, 2) draws a path (e.g. the paper's) on every panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    layered = any(m.unstable_distance_deg is not None for m in maps)
    nrows = 3 if layered else 2
    fig, axes = plt.subplots(nrows, len(maps), figsize=(4.2 * len(maps), 3.7 * nrows), squeeze=False,
                             constrained_layout=True)
    vmax = max(float(np.nanmax(np.where(m.feasible, m.tension_margin, np.nan), initial=1.0)) for m in maps)
    for col, m in enumerate(maps):
        extent = _extent(m.xs, m.ys)
        panels = [("tension margin [N]", np.where(m.feasible, m.tension_margin, np.nan), "viridis", 0.0, vmax,
                   extent, m.feasible),
                  ("log10 condition number", np.where(m.feasible, np.log10(m.condition_number), np.nan), "magma_r",
                   0.0, 4.0, extent, m.feasible)]
        if m.unstable_distance_deg is not None:
            k = m.stability_stride
            panels.append(("tilt to the nearest unstable equilibrium [deg]", m.unstable_distance_deg[::k, ::k],
                           "cividis", *DISTANCE_SCALE_DEG, _extent(m.xs[::k], m.ys[::k]), m.feasible[::k, ::k]))
        for row, (label, data, cmap, lo, hi, ext, feasible) in enumerate(panels):
            ax = axes[row, col]
            ax.imshow(np.where(feasible, 1.0, np.nan), origin="lower", extent=ext, cmap="Greys", vmin=0, vmax=4)
            ax.set_facecolor("0.75")
            if row < 2:
                im = ax.imshow(data, origin="lower", extent=ext, cmap=cmap, vmin=lo, vmax=hi)
            else:  # log scale; zero (the hold point itself unstable) in red
                im = ax.imshow(np.where(data > 0.0, data, np.nan), origin="lower", extent=ext, cmap=cmap,
                               norm=LogNorm(lo, hi))
                ax.imshow(np.where(data == 0.0, 1.0, np.nan), origin="lower", extent=ext, cmap="Reds", vmin=0, vmax=1)
            fig.colorbar(im, ax=ax, shrink=0.8, label=label)
            ax.plot([0, 5], [0, 5], color="w", lw=1.0, ls=(0, (1, 2)))  # dotted: x = y
            if path_xy is not None:  # not the red of the unstable cells
                ax.plot(path_xy[:, 0], path_xy[:, 1], color="cyan", lw=2.0, label="paper's path")
            ax.set_xlim(0, 5)
            ax.set_ylim(0, 5)
            ax.set_aspect("equal")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            title = f"{m.geometry}, z = {m.z:g} m: {100 * m.feasible_fraction:.0f}% feasible"
            if row == 2:
                title = f"{m.geometry}, every {m.stability_stride * (m.xs[1] - m.xs[0]):g} m (red: the hold point " \
                        "itself is unstable)"
            ax.set_title(title, fontsize=9)
        for row in range(len(panels), nrows):
            axes[row, col].set_axis_off()
    fig.suptitle("Static equilibrium workspace (grey: no feasible equilibrium; dotted: x = y)", fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return Path(path)
