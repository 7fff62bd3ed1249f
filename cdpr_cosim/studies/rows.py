"""The rows of a step-size sweep: sweep.csv's columns, reading and writing them, and :class:`SweepResult`.

One row per run (a dict keyed by :data:`COLUMNS`); floats are written ``repr``-exact, so that a sweep.csv
read back with :func:`read_rows` gives the same numbers bit for bit.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_cosim.cosim.recorder import Results, atomic_write_text
from cdpr_cosim.studies.study import Study

#: The phases of a run, in the order of sweep.csv: the sweep over the steps, the bisection for the boundary.
PHASES = ("sweep", "boundary")
#: Columns of sweep.csv, in order (units in the names; ``step`` in s).
COLUMNS = (
    "phase", "algorithm", "seed", "step", "n_steps", "stable", "reason", "status", "failure_time_s", "end_time_s",
    "max_err_x_m", "rms_err_x_m", "max_err_y_m", "rms_err_y_m", "max_err_z_m", "rms_err_z_m",
    "max_err_gamma_rad", "rms_err_gamma_rad", "max_tracking_error_m", "rms_tracking_error_m",
    "max_reference_deviation_m", "final_position_error_m", "final_gamma_error_rad", "settle_position_error_m",
    "settle_gamma_error_rad", "settle_saturated_rows", "tension_applied_min_N", "tension_applied_max_N",
    "tension_commanded_min_N", "tension_commanded_max_N", "time_at_tension_limit_s",
    "time_at_tension_limit_after_1s_s", "saturation_time_s", "alpha_min_deg", "alpha_max_deg", "beta_min_deg",
    "beta_max_deg", "max_tilt_deg", "residual_sway_deg",
    "sway_growth", "predicted_growth_per_s", "predicted_growth_note", "max_condition_number", "fmus_sha256",
    "wall_time_s",
)
#: Columns that legitimately differ between two executions of the same sweep.
TIMING_COLUMNS = ("wall_time_s",)


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (np.floating, np.integer)):
        return repr(value.item())
    return str(value)


def sort_rows(rows: list[dict], algorithms: list[str] | None = None) -> list[dict]:
    order = {a: i for i, a in enumerate(algorithms or [])}
    return sorted(rows, key=lambda r: (PHASES.index(r["phase"]) if r["phase"] in PHASES else 9,
                                       order.get(r["algorithm"], 99), r["algorithm"], r["seed"], r["step"]))


def write_rows(rows: list[dict], path: Path) -> None:
    """sweep.csv: a header of :data:`COLUMNS`, one row per run, floats ``repr``-exact; written atomically."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_cell(row.get(c, math.nan)) for c in COLUMNS])
    atomic_write_text(Path(path), buf.getvalue())


def read_rows(path: Path) -> list[dict]:
    """Read sweep.csv back (numbers as float, ``stable`` as bool, n_steps and seed as int)."""
    rows = []
    with open(path, newline="") as fh:
        for raw in csv.DictReader(fh):
            row: dict = {}
            for key, value in raw.items():
                if key in ("phase", "algorithm", "reason", "status", "fmus_sha256", "predicted_growth_note"):
                    row[key] = value
                elif key == "stable":
                    row[key] = value == "True"
                elif key in ("n_steps", "seed"):
                    row[key] = int(value)
                else:
                    row[key] = float(value)
            rows.append(row)
    return rows


@dataclass
class SweepResult:
    """Everything :func:`~cdpr_cosim.studies.sweep.run_sweep` found; ``rows`` sorted as in sweep.csv."""

    study: Study
    rows: list[dict]
    fits: list[dict]
    boundaries: list[dict]
    reference: dict
    timings: dict
    executor: str
    out_dir: Path | None = None
    files: list[Path] = field(default_factory=list)
    trajectories: dict[str, Results] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: per coupling order, the largest step whose linearized loop is asymptotically stable
    #: (:meth:`~cdpr_cosim.studies.linear.LinearPredictions.boundary`; empty when the boundary was not searched)
    asymptotic_boundaries: list[dict] = field(default_factory=list)
    #: how ``predicted_growth_per_s`` was computed
    linearization: dict = field(default_factory=dict)

    @property
    def errors(self) -> list[dict]:
        """Rows of jobs that produced no results (status ``error``)."""
        return [r for r in self.rows if r["status"] == "error"]
