"""Singularity, feasibility and cable interference along a recorded run.

For every recorded row of a run (``results.csv`` + ``run.json``): the decoupling matrix's condition number
(recorded by the controller, or recomputed from the plant's model when absent), the tension margins
(distance of the applied and of the commanded tensions to the nearest limit [N]; negative outside the
limits), the tilt, and the **minimum cable-to-cable distance**: every cable is the straight segment from
its anchor a_i to its attachment point p + R b_i (massless straight cables, as the model assumes), and the
distance of every pair of segments is computed exactly (closest points of two segments). In the default
``crossed`` geometry cables 2 and 4 cross under the plate's diagonal: their distance near the platform is a
few millimetres or less, and the report says how close, when, and where along the cables.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.model.geometry import Geometry
from cdpr_cosim.runs.output_dir import prepare_directory

__all__ = ["PAIRS", "RunAnalysis", "analyze_dir", "analyze_run", "cable_segments", "segment_distance"]

PAIRS: tuple[tuple[int, int], ...] = tuple(itertools.combinations(range(4), 2))


def _rotations(alpha: np.ndarray, beta: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    sa, ca, sb, cb, sc, cc = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta), np.sin(gamma), np.cos(gamma)
    R = np.empty(alpha.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cb * cc, cc * sa * sb - ca * sc, ca * cc * sb + sa * sc
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = cb * sc, ca * cc + sa * sb * sc, -cc * sa + ca * sb * sc
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sb, cb * sa, ca * cb
    return R


def cable_segments(geom: Geometry, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(anchors (4, 3), attachment points (n, 4, 3)) [m, base frame] of the cables at the poses (n, 6)."""
    pose = np.atleast_2d(np.asarray(pose, dtype=float))
    R = _rotations(pose[:, 3], pose[:, 4], pose[:, 5])
    attach = pose[:, None, :3] + np.einsum("nij,kj->nki", R, geom.attach)
    return np.array(geom.anchors), attach


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance between the segments [p1, q1] and [p2, q2] (arrays (..., 3)), vectorized.

    Returns (distance (...), s (...), t (...)): the closest points are p1 + s (q1 - p1) and p2 + t (q2 - p2),
    s, t in [0, 1] (Ericson, Real-Time Collision Detection, 5.1.9).
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    denom = a * e - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(denom > 1e-14 * a * e, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = (b * s + f) / e
        s = np.where(t < 0.0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a, 0.0, 1.0), s))
        t = np.clip(t, 0.0, 1.0)
    c1 = p1 + s[..., None] * d1
    c2 = p2 + t[..., None] * d2
    return np.linalg.norm(c1 - c2, axis=-1), s, t


@dataclass
class RunAnalysis:
    """Per-row diagnostics of a run and their extremes.

    Arrays (n,): ``time`` [s], ``condition_number``, ``margin_applied`` / ``margin_commanded`` [N] (min over
    the cables of the distance to the nearest tension limit), ``tilt_deg`` (max |alpha|, |beta|),
    ``min_distance`` [m] (over all cable pairs), ``pair_distance`` (n, p) [m] in the order of :data:`PAIRS`
    (4 cables; for n cables all p = n (n - 1) / 2 pairs in the order of itertools.combinations).
    ``closest``: the row, time, pair (1-based cable numbers), distance, closest points [m] and their
    distances from the platform's attachment points [m] at the overall minimum. ``warnings``: sentences.
    """

    time: np.ndarray
    condition_number: np.ndarray
    margin_applied: np.ndarray
    margin_commanded: np.ndarray
    tilt_deg: np.ndarray
    min_distance: np.ndarray
    pair_distance: np.ndarray
    closest: dict
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        """Scalar extremes (JSON-ready)."""
        def ext(values: np.ndarray, fn) -> float:  # noqa: ANN001
            values = values[np.isfinite(values)]
            return float(fn(values)) if values.size else math.nan

        return {"max_condition_number": ext(self.condition_number, np.max),
                "min_margin_applied_N": ext(self.margin_applied, np.min),
                "min_margin_commanded_N": ext(self.margin_commanded, np.min),
                "max_tilt_deg": ext(self.tilt_deg, np.max),
                "min_cable_distance_m": self.closest.get("distance", math.nan),
                "closest": self.closest, "warnings": self.warnings}


def _first_time(time: np.ndarray, mask: np.ndarray) -> str:
    idx = np.nonzero(mask)[0]
    return f"{time[idx[0]]:.3f} s" if idx.size else "-"


def analyze_run(results: Results, geom: Geometry, tension_min: float, tension_max: float, *,
                clearance: float = 0.01, margin_warning: float = 5.0, condition_warning: float = 1e3
                ) -> RunAnalysis:
    """Diagnostics of a recorded run with the plant geometry ``geom`` and the tension limits [N].

    Warnings are raised where the applied or commanded tensions leave [tension_min, tension_max] or come
    within ``margin_warning`` [N] of them, where two cables come closer than ``clearance`` [m] (a cable
    diameter: below it real cables would touch), where the condition number exceeds ``condition_warning``
    and where the tilt exceeds the geometry's tilt_max.
    """
    t = results.time
    pose = results.stack([f"plant.{v}" for v in ("x", "y", "z", "alpha", "beta", "gamma")])
    ok = np.all(np.isfinite(pose), axis=1) & (np.abs(pose[:, 3:5]) < 1.5).all(axis=1)
    anchors, attach = cable_segments(geom, np.where(ok[:, None], pose, 0.0))
    pairs = PAIRS if geom.ncables == 4 else tuple(itertools.combinations(range(geom.ncables), 2))  # n cables
    pair_d = np.full((t.size, len(pairs)), np.nan)
    pair_s = np.full((t.size, len(pairs)), np.nan)
    pair_t = np.full((t.size, len(pairs)), np.nan)
    crossings: list[tuple[int, int]] = []  # (row, pair): the two cables passed through each other
    for k, (i, j) in enumerate(pairs):
        if np.array_equal(geom.anchors[i], geom.anchors[j]) or np.array_equal(geom.attach[i], geom.attach[j]):
            continue  # two cables from one winch point, or to one attachment point: they meet there by design
        d, s, u = segment_distance(anchors[i][None], attach[:, i], anchors[j][None], attach[:, j])
        pair_d[:, k], pair_s[:, k], pair_t[:, k] = np.where(ok, d, np.nan), s, u
        # side of cable j relative to cable i: sign of (d_i x d_j) . (a_i - a_j); it flips when they cross
        side = np.sign(np.einsum("ni,i->n", np.cross(attach[:, i] - anchors[i], attach[:, j] - anchors[j]),
                                 anchors[i] - anchors[j]))
        interior = (s > 0.0) & (s < 1.0) & (u > 0.0) & (u < 1.0) & ok
        flips = np.nonzero((side[1:] * side[:-1] < 0) & interior[1:] & interior[:-1])[0]
        crossings += [(int(n + 1), k) for n in flips]
    min_d = np.nanmin(np.where(np.isfinite(pair_d), pair_d, np.inf), axis=1)
    min_d[~ok] = np.nan

    def margin(prefix: str) -> np.ndarray:
        cols = [f"{prefix}.tension[{i}]" for i in range(1, geom.ncables + 1)]
        if not all(c in results for c in cols):
            return np.full(t.size, np.nan)
        T = results.stack(cols)
        return np.minimum(T - tension_min, tension_max - T).min(axis=1)

    m_app, m_cmd = margin("plant"), margin("controller")
    if "controller.condition_number" in results:
        cond = np.array(results["controller.condition_number"], dtype=float)
    else:
        from cdpr_cosim.model.dynamics import decoupling

        cond = np.full(t.size, np.nan)
        rates = results.stack([f"plant.{v}" for v in ("vx", "vy", "vz", "dalpha", "dbeta", "dgamma")])
        for n in np.nonzero(ok)[0]:
            sv = np.linalg.svd(decoupling(geom, pose[n], rates[n])[0], compute_uv=False)
            cond[n] = sv[0] / sv[-1] if sv[-1] > 0 else np.inf
    tilt = np.degrees(np.abs(pose[:, 3:5]).max(axis=1))

    closest: dict = {}
    if np.isfinite(pair_d).any():
        n, k = np.unravel_index(np.nanargmin(pair_d), pair_d.shape)
        i, j = pairs[k]
        s, u = pair_s[n, k], pair_t[n, k]
        pi = anchors[i] + s * (attach[n, i] - anchors[i])
        pj = anchors[j] + u * (attach[n, j] - anchors[j])
        closest = {"row": int(n), "time": float(t[n]), "cables": [i + 1, j + 1], "distance": float(pair_d[n, k]),
                   "point_on_cable_a": pi.tolist(), "point_on_cable_b": pj.tolist(),
                   "from_attachment_a": float(np.linalg.norm(attach[n, i] - pi)),
                   "from_attachment_b": float(np.linalg.norm(attach[n, j] - pj)),
                   "pair_min": {f"{a + 1}-{b + 1}": float(np.nanmin(pair_d[:, q])) for q, (a, b) in enumerate(pairs)}}
    warnings = []
    for n, k in crossings:
        i, j = pairs[k]
        warnings.append(f"cables {i + 1} and {j + 1} pass through each other between t = {t[n - 1]:.3f} s and "
                        f"{t[n]:.3f} s (real cables would collide there; ideal cables in the model do not)")
    if closest:
        closest["crossings"] = [{"time": float(t[n]), "cables": [pairs[k][0] + 1, pairs[k][1] + 1]}
                                for n, k in crossings]
        closest["start_distance"] = {f"{a + 1}-{b + 1}": float(pair_d[0, q]) for q, (a, b) in enumerate(pairs)}
    for what, m in (("applied", m_app), ("commanded", m_cmd)):
        if np.nanmin(m, initial=np.inf) < 0.0:
            warnings.append(f"{what} tensions leave [{tension_min:g}, {tension_max:g}] N (first at "
                            f"{_first_time(t, m < 0.0)}, worst margin {np.nanmin(m):.3g} N)")
        elif np.nanmin(m, initial=np.inf) < margin_warning:
            warnings.append(f"{what} tensions come within {np.nanmin(m):.3g} N of a limit (first below "
                            f"{margin_warning:g} N at {_first_time(t, m < margin_warning)})")
    if closest and closest["distance"] < clearance:
        c = closest
        warnings.append(f"cables {c['cables'][0]} and {c['cables'][1]} come within {1000 * c['distance']:.3g} mm "
                        f"of each other (clearance {1000 * clearance:g} mm) at t = {c['time']:.3f} s, "
                        f"{c['from_attachment_a']:.3f} m and {c['from_attachment_b']:.3f} m from their "
                        f"attachment points, at ({', '.join(f'{v:.3f}' for v in c['point_on_cable_a'])}) m")
    if np.nanmax(cond, initial=0.0) > condition_warning:
        warnings.append(f"the decoupling matrix's condition number exceeds {condition_warning:g} (max "
                        f"{np.nanmax(cond):.3g}, first at {_first_time(t, cond > condition_warning)})")
    if np.nanmax(tilt, initial=0.0) > math.degrees(geom.tilt_max) or not ok.all():
        warnings.append(f"the tilt exceeds {math.degrees(geom.tilt_max):g} deg (first at "
                        f"{_first_time(t, (tilt > math.degrees(geom.tilt_max)) | ~ok)})")
    return RunAnalysis(t, cond, m_app, m_cmd, tilt, min_d, pair_d, closest, warnings)


def analyze_dir(run_dir: Path, out_dir: Path | None = None, **kwargs: float) -> tuple[RunAnalysis, list[Path]]:
    """Analyze the results (csv, mat or parquet) with the scenario of ``run_dir/run.json``; write ``analysis.csv``,
    ``analysis.json`` and ``analysis.png`` into ``out_dir`` (default ``run_dir``). Raises ``ValueError``
    (message naming the file) for a directory that is not a run of cdpr-cosim."""
    from cdpr_cosim.runs.record import scenario_from_record
    from cdpr_cosim.runs.results_io import read_run, results_file
    from cdpr_cosim.system import robot_loop

    run_dir = Path(run_dir)
    record, results = read_run(run_dir)  # results.csv, .mat or .parquet; ResultsFormatError is a ValueError
    try:
        sc = scenario_from_record(record)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{run_dir}: not a run directory of cdpr-cosim (run.json: {exc})") from None
    if "plant.x" not in results:
        raise ValueError(f"{results_file(record, run_dir)}: no plant pose columns (plant.x ...) recorded")
    analysis = analyze_run(results, robot_loop.plant_geometry(sc), sc.tension_min, sc.tension_max, **kwargs)
    out_dir = prepare_directory(Path(out_dir) if out_dir is not None else run_dir)
    files = [_write_csv(analysis, out_dir / "analysis.csv"), out_dir / "analysis.json",
             _plot(analysis, out_dir / "analysis.png", sc.name, sc.tension_min, sc.tension_max)]
    (out_dir / "analysis.json").write_text(json.dumps(analysis.summary(), indent=2) + "\n")
    return analysis, files


def _pairs(a: RunAnalysis) -> tuple[tuple[int, int], ...]:
    """The cable pairs of ``a.pair_distance``'s columns: :data:`PAIRS` for 4 cables, in general all pairs of n."""
    count = a.pair_distance.shape[1]
    n = round((1 + math.sqrt(1 + 8 * count)) / 2)
    return PAIRS if n == 4 else tuple(itertools.combinations(range(n), 2))


def _write_csv(a: RunAnalysis, path: Path) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "condition_number", "margin_applied_N", "margin_commanded_N", "tilt_deg",
                    "min_cable_distance_m", *(f"distance_{i + 1}_{j + 1}_m" for i, j in _pairs(a))])
        for n in range(a.time.size):
            w.writerow([repr(float(a.time[n])), f"{a.condition_number[n]:.9g}", f"{a.margin_applied[n]:.9g}",
                        f"{a.margin_commanded[n]:.9g}", f"{a.tilt_deg[n]:.9g}", f"{a.min_distance[n]:.9g}",
                        *(f"{v:.9g}" for v in a.pair_distance[n])])
    return path


def _plot(a: RunAnalysis, path: Path, title: str, tmin: float, tmax: float) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True, constrained_layout=True)
    axes[0].semilogy(a.time, a.condition_number, lw=1.0)
    axes[0].set_ylabel("condition number")
    axes[1].plot(a.time, a.margin_applied, lw=1.0, label="applied")
    axes[1].plot(a.time, a.margin_commanded, lw=1.0, ls="--", label="commanded")
    axes[1].axhline(0.0, color="r", lw=0.8)
    axes[1].set_ylabel(f"tension margin [N]\n(to {tmin:g} / {tmax:g} N)")
    axes[1].legend(fontsize=8)
    for k, (i, j) in enumerate(_pairs(a)):
        axes[2].semilogy(a.time, np.maximum(a.pair_distance[:, k], 1e-6), lw=1.0, label=f"cables {i + 1}-{j + 1}")
    if a.closest:
        axes[2].plot([a.closest["time"]], [max(a.closest["distance"], 1e-6)], "rv")
    axes[2].set_ylabel("cable-cable distance [m]")
    axes[2].legend(fontsize=7, ncol=3)
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"{title}: singularity, feasibility and interference" +
                 (f" ({len(a.warnings)} warning(s))" if a.warnings else ""), fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
