"""What a branching study reports: branch.csv (one row per branch time), study.json, branch.png.

- ``branch.csv``: ``index``, ``time_s`` (the branch time, an exchange point), ``survives`` (1: the branch ran to
  the scenario's stop time, 0: it did not), ``outcome`` (the census's class) and the census's metrics of the
  run (:data:`~cdpr_cosim.studies.census_rows.COLUMNS`); sorted by time, floats ``repr``-exact, its bytes
  independent of the workers and of interruptions.
- ``study.json``: the inputs (the journal's arguments, the criteria in words), the summary (per outcome class
  and for *survives*: count, fraction, 95 % Wilson interval; the earliest and latest branch time that
  survives), how the branches ran (from the trunk's restored states or as fresh runs), the timing, the errors.
- ``branch.png``: against the branch time t, (a) the outcome (survives / ends well / completes badly / fails),
  (b) how long the branch ran after t [s] (to its stop event, its failure or the end), (c) the largest tilt
  [deg], (d) the largest deviation from the path [mm].
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from cdpr_cosim.cosim.recorder import atomic_write_text
from cdpr_cosim.studies.census_report import scenario_summary, wilson_interval
from cdpr_cosim.studies.census_rows import COLUMNS, cell
from cdpr_cosim.studies.census_runner import OUTCOMES, CensusCriteria

#: the columns of branch.csv
BRANCH_COLUMNS = ("index", "time_s", "survives", "outcome",
                  *(c for c in COLUMNS if c not in ("scenario", "seed", "outcome")))


def survives(row: dict, stop_time: float, step: float) -> bool:
    """Did the branch run to the stop time (completed, its last row at stop_time within half a step)?"""
    return row["status"] == "completed" and abs(row["end_time_s"] - stop_time) < 0.5 * step


def branch_summary(rows: list[dict], times: list[float], stop_time: float, step: float) -> dict:
    """The fractions (see the module docstring) of the rows (``seed`` = branch index into ``times``)."""
    n = len(rows)
    census = scenario_summary(rows)
    kept = [r for r in rows if survives(r, stop_time, step)]
    low, high = wilson_interval(len(kept), n)
    alive = sorted(times[r["seed"]] for r in kept)
    return {"branches": n,
            "survives": {"count": len(kept), "fraction": len(kept) / n if n else math.nan, "interval95": [low, high],
                         "earliest_s": alive[0] if alive else None, "latest_s": alive[-1] if alive else None},
            "outcomes": {o: {k: v for k, v in census["classes"][o].items() if k != "seeds"} for o in OUTCOMES},
            "failure_time_s": census["failure_time_s"]}


def branch_table(rows: list[dict], times: list[float], stop_time: float, step: float) -> str:
    """branch.csv's text."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(BRANCH_COLUMNS)
    for r in sorted(rows, key=lambda r: r["seed"]):
        extra = {"index": r["seed"], "time_s": times[r["seed"]], "survives": int(survives(r, stop_time, step))}
        writer.writerow([cell(extra[c] if c in extra else r[c]) for c in BRANCH_COLUMNS])
    return buf.getvalue()


def write_report(result, study, arguments: dict, criteria: CensusCriteria, journal,  # noqa: ANN001
                 plots: bool) -> None:
    """Write branch.csv, study.json and (with ``plots`` and rows) branch.png; fills ``result.summary`` and
    ``result.files``."""
    out = result.out_dir
    sc = study.scenario
    times = study.times
    result.summary = branch_summary(result.rows, times, sc.stop_time, sc.step)
    atomic_write_text(out / "branch.csv", branch_table(result.rows, times, sc.stop_time, sc.step))
    per_branch = result.wall_time_s / result.ran if result.ran else math.nan
    data = {"inputs": arguments, "criteria": criteria.describe(),
            "events": [e.action for e in study.events], "summary": result.summary,
            "mode": result.modes,
            "timing": {"branches_run": result.ran, "from_journal": len(result.rows) - result.ran,
                       "wall_time_s": result.wall_time_s, "per_branch_ms": per_branch * 1e3,
                       "worker_cpu_s": result.cpu_s,
                       "executor": result.executor},
            "errors": [{"index": i, "time_s": times[i], "error": e} for i, e in sorted(result.errors.items())]}
    atomic_write_text(out / "study.json", json.dumps(data, indent=2, default=str) + "\n")
    result.files = [journal.path, out / "branch.csv", out / "study.json"]
    if plots and result.rows:
        result.files.append(plot_branches(result.rows, times, sc, study.events, out))


def plot_branches(rows: list[dict], times: list[float], sc, events, out: Path) -> Path:  # noqa: ANN001
    """branch.png (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = sorted(rows, key=lambda r: r["seed"])
    t = np.array([times[r["seed"]] for r in rows])
    alive = np.array([survives(r, sc.stop_time, sc.step) for r in rows])
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    levels = {"fails": 0, "completes badly": 1, "ends well": 2}
    colors = {"fails": "tab:red", "completes badly": "tab:orange", "ends well": "tab:green"}
    ax = axes[0]
    for name, y in levels.items():
        mask = np.array([r["outcome"] == name for r in rows])
        if mask.any():
            ax.scatter(t[mask], np.full(mask.sum(), y), s=6, color=colors[name], label=name)
    ax.scatter(t[alive], np.full(alive.sum(), 3), s=6, color="tab:blue", label="survives (runs to the end)")
    ax.scatter(t[~alive], np.full((~alive).sum(), 3), s=6, color="lightgray", label="ended early")
    ax.set_yticks([0, 1, 2, 3], ["fails", "completes badly", "ends well", "survives"])
    ax.set_ylim(-0.5, 3.5)
    n = len(rows)
    low, high = wilson_interval(int(alive.sum()), n)
    what = "; ".join(e.action for e in events)
    ax.set_title(f"{sc.name}: {what} at t (branch time); survives {alive.sum()}/{n} "
                 f"= {alive.mean():.3f} [{low:.3f}, {high:.3f}] (95 %)", fontsize=9)
    ax.legend(fontsize=7, loc="center right")
    axes[1].plot(t, [r["end_time_s"] - ti for r, ti in zip(rows, t, strict=True)], ".", ms=3, color="tab:gray")
    axes[1].set_ylabel("ran after t [s]")
    axes[2].plot(t, [r["max_tilt_deg"] for r in rows], ".", ms=3)
    axes[2].set_ylabel("max tilt [deg]")
    axes[3].plot(t, [r["max_tracking_error_m"] * 1e3 for r in rows], ".", ms=3, color="tab:purple")
    axes[3].set_ylabel("max deviation\nfrom the path [mm]")
    axes[3].set_xlabel("branch time t [s]")
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "branch.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
