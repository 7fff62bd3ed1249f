"""Input shaping against the residual sway, and the tools to measure it.

The zero dynamics (:mod:`cdpr_cosim.analysis.zero_dynamics`) are undamped: after a move the platform keeps
swaying in two modes (alpha, beta coupled; at the paper's end point about 1.23 Hz and 2.76 Hz). Shaping the
reference with a ZV/ZVD shaper per mode (convolved; :func:`~cdpr_cosim.model.references.shaper_impulses`)
removes the excitation at those frequencies: the trajectory FMU outputs sum_j A_j q(t - t_j), switched on
by the scenario keys ``[trajectory] shaper_frequency``, ``shaper_damping``, ``shaper_type`` (``"auto"``
takes the frequencies from the zero dynamics at the end point).

This module gives the NumPy counterpart of a scenario's reference (:func:`reference_function`, for
co-simulation vs NumPy checks), the end of the (shaped) move (:func:`move_end_time`), the residual sway of a
run (:func:`residual_sway`) and a comparison of several scenarios (:func:`compare_sway`).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.model.references import ReferenceFunction, shaped_reference
from cdpr_cosim.runs.output_dir import prepare_directory
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.trajectory import impulses, move_end_time

__all__ = ["SwayResult", "compare_sway", "impulses", "move_end_time", "reference_function", "residual_sway"]


def reference_function(sc: Scenario) -> tuple[ReferenceFunction, list[float]]:
    """The NumPy reference equal to the scenario's trajectory FMU output, and its kinks [s].

    Returns (f, breakpoints): f(t) -> (pos, vel, acc) as :func:`~cdpr_cosim.model.references.shaped_reference`
    (t scalar or (n,)); breakpoints the times where the acceleration has a kink (start, via points and end of
    every shifted copy), for :func:`~cdpr_cosim.model.closed_loop.simulate_continuous`.
    """
    imp = impulses(sc)
    kwargs: dict = {"path": sc.path}
    knots = [0.0, sc.duration]
    if sc.path == "via":
        kwargs["via"] = np.array(sc.via, dtype=float)
        knots += [row[4] for row in sc.via]
    elif sc.path == "circle":
        kwargs.update(circle_center=sc.circle_center, circle_turns=sc.circle_turns, circle_axis=sc.circle_axis)

    def f(t):  # noqa: ANN001, ANN202
        return shaped_reference(t, sc.start, sc.end, sc.t_start, sc.duration, imp, **kwargs)

    breaks = sorted({sc.t_start + k + d for k in knots for d in imp[1].tolist()})
    return f, breaks


@dataclass(frozen=True)
class SwayResult:
    """Residual sway of one run after ``t_from`` [s]: half the peak-to-peak of alpha and beta [deg] in the
    window [t_from, t_from + window] and over every row after t_from (NaN where no row), whether the run
    completed, its applied tension range [N] and failure time (NaN if none)."""

    name: str
    t_from: float
    window: float
    alpha_window_deg: float
    beta_window_deg: float
    alpha_after_deg: float
    beta_after_deg: float
    status: str
    failure_time: float
    tension_min: float
    tension_max: float
    max_tracking_error_m: float

    @property
    def window_deg(self) -> float:
        return max(self.alpha_window_deg, self.beta_window_deg)


def _half_ptp(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(np.ptp(values)) / 2.0 if values.size >= 2 else math.nan


def residual_sway(results: Results, t_from: float, window: float = 2.0, name: str = "") -> SwayResult:
    """Residual sway of a run (``plant.alpha``, ``plant.beta``) after ``t_from`` [s]; see :class:`SwayResult`."""
    t = results.time
    a, b = np.degrees(results["plant.alpha"]), np.degrees(results["plant.beta"])
    win = (t >= t_from) & (t <= t_from + window)
    after = t >= t_from
    tensions = results.stack([f"plant.tension[{i}]" for i in range(1, 5)])
    err = np.full(t.size, math.nan)
    if "trajectory.x_des" in results:
        des = results.stack([f"trajectory.{c}_des" for c in "xyz"])
        err = np.linalg.norm(results.stack([f"plant.{c}" for c in "xyz"]) - des, axis=1)
    return SwayResult(
        name=name, t_from=float(t_from), window=float(window),
        alpha_window_deg=_half_ptp(a[win]), beta_window_deg=_half_ptp(b[win]),
        alpha_after_deg=_half_ptp(a[after]), beta_after_deg=_half_ptp(b[after]),
        status=results.status,
        failure_time=float(results.failure_time) if results.failure_time is not None else math.nan,
        tension_min=float(np.nanmin(tensions)) if tensions.size else math.nan,
        tension_max=float(np.nanmax(tensions)) if tensions.size else math.nan,
        max_tracking_error_m=float(np.nanmax(err)) if np.isfinite(err).any() else math.nan,
    )


_COLUMNS = ("name", "status", "failure_time_s", "t_from_s", "alpha_window_deg", "beta_window_deg",
            "alpha_after_deg", "beta_after_deg", "tension_min_N", "tension_max_N", "max_tracking_error_m")


def _row(r: SwayResult) -> list:
    return [r.name, r.status, r.failure_time, r.t_from, r.alpha_window_deg, r.beta_window_deg, r.alpha_after_deg,
            r.beta_after_deg, r.tension_min, r.tension_max, r.max_tracking_error_m]


def compare_sway(scenarios: Sequence[Scenario], out_dir: Path | None = None, window: float = 2.0
                 ) -> tuple[list[SwayResult], list[Path]]:
    """Run the scenarios (co-simulations) and compare their residual sway after the same time: the latest
    :func:`move_end_time` among them, so that a shaped move (which ends later) is not favoured.

    Writes ``sway.csv``, ``sway.md`` and ``sway.png`` (alpha, beta over time) into ``out_dir`` if given.
    Returns the :class:`SwayResult` per scenario and the files written.
    """
    from cdpr_cosim.runs.run import StopFlag, simulate_series

    if out_dir is not None:
        out_dir = prepare_directory(Path(out_dir))  # before the runs: a bad --out is refused at once
    t_from = max(move_end_time(sc) for sc in scenarios)
    runs = {}
    out = []
    with StopFlag() as flag:  # one for all the runs: a signal ends the comparison, not only the run it hits
        for sc, results in zip(scenarios, simulate_series(scenarios, flag), strict=False):  # stops with the runs
            runs[sc.name] = results
            out.append(residual_sway(results, t_from, window, sc.name))
    if len(out) < len(scenarios):
        raise KeyboardInterrupt(f"({flag.signal_name}) in run {len(out) + 1} of {len(scenarios)}; nothing written")
    files: list[Path] = []
    if out_dir is not None:
        files += _write_table(out, out_dir / "sway")
        files.append(_plot_sway(runs, t_from, window, out_dir / "sway.png"))
    return out, files


def _write_table(rows: list[SwayResult], stem: Path) -> list[Path]:
    with open(stem.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(_COLUMNS)
        for r in rows:
            w.writerow(_row(r))
    lines = ["| scenario | status | sway alpha / beta in window [deg] | sway after [deg] | tensions [N] |",
             "|---|---|---|---|---|"]
    for r in rows:
        status = r.status + (f" at {r.failure_time:.2f} s" if math.isfinite(r.failure_time) else "")
        lines.append(f"| {r.name} | {status} | {r.alpha_window_deg:.4f} / {r.beta_window_deg:.4f} | "
                     f"{max(r.alpha_after_deg, r.beta_after_deg):.4g} | {r.tension_min:.1f} .. {r.tension_max:.1f} |")
    lines.append("")
    lines.append(f"Window: [{rows[0].t_from:.3f}, {rows[0].t_from + rows[0].window:.3f}] s (after the latest end of "
                 "the moves); sway = half the peak-to-peak of the angle.")
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    return [stem.with_suffix(".csv"), stem.with_suffix(".md")]


def _plot_sway(runs: dict[str, Results], t_from: float, window: float, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, constrained_layout=True)
    for name, res in runs.items():
        for ax, var in zip(axes, ("alpha", "beta"), strict=True):
            values = np.degrees(res[f"plant.{var}"])
            ok = np.abs(values) < 45.0
            ax.plot(res.time[ok], values[ok], lw=0.9, label=name)
    for ax, var in zip(axes, ("alpha", "beta"), strict=True):
        ax.axvspan(t_from, t_from + window, color="0.9", zorder=0)
        ax.set_ylabel(f"{var} [deg]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Residual sway (grey: the comparison window)", fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
