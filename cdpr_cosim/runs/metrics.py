"""Scalar metrics of one run: tracking, tensions, tilt, saturation, residual sway.

:func:`summarize` turns a :class:`~cdpr_cosim.cosim.recorder.Results` into a flat ``dict`` of floats (and a
few strings), :func:`format_summary` prints it as an aligned table. Both work on partial runs (``failed`` or
``interrupted``, few rows, missing columns): a metric that cannot be computed is ``nan``, nothing raises.

Conventions:

- Units are SI and in the key names (``_m``, ``_rad``, ``_N``, ``_deg``, ``_s``); angles in degrees only where
  the key says ``_deg``.
- Position tracking error: the Euclidean norm of ``(plant.x, plant.y, plant.z) - (x_des, y_des, z_des)`` at
  every recorded row (desired values from ``trajectory.*_des``, else from the controller's inputs).
- Durations (``saturation_time_s``, ``time_at_tension_limit_s``): every row counts as one recording interval,
  the time to the next row (the last row counts as long as the one before it), because row k holds the inputs
  applied from ``time[k]`` to ``time[k + 1]``.
- "Final" errors are taken at the last row of a ``completed`` run only; they are ``nan`` otherwise (a run that
  stopped early never reached its final time).
- ``nan`` samples (never recorded) are ignored; ``inf`` samples (a diverged run) propagate into max/min.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.trajectory import move_end_time

CABLES = (1, 2, 3, 4)
APPLIED_TENSIONS = tuple(f"plant.tension[{i}]" for i in CABLES)
COMMANDED_TENSIONS = tuple(f"controller.tension[{i}]" for i in CABLES)
NOISE_TENSIONS = tuple(f"noise.plant.tension[{i}]" for i in CABLES)
POSITION = ("plant.x", "plant.y", "plant.z")
#: Tolerance [N] for "a commanded tension is at a limit".
LIMIT_TOLERANCE_N = 1e-9
#: Tilt [deg] from which a failed run's rows are left out of its summary (:func:`diverged_row`).
DIVERGED_TILT_DEG = 90.0
#: Start transient [s] the time at a tension limit after it (``time_at_tension_limit_after_1s_s``) leaves out.
LIMIT_GRACE_S = 1.0

#: Every key of :func:`summarize`, in display order: (key, label, unit shown, scale from the stored unit).
FIELDS: tuple[tuple[str, str, str, float], ...] = (
    ("status", "status", "", 1.0),
    ("reason", "reason", "", 1.0),
    ("end_time_s", "last recorded time", "s", 1.0),
    ("failure_time_s", "failure time", "s", 1.0),
    ("diverged_after_s", "diverged after (metrics up to)", "s", 1.0),
    ("final_position_error_m", "final position error", "mm", 1e3),
    ("final_gamma_error_rad", "final gamma error", "deg", 180.0 / math.pi),
    ("max_tracking_error_m", "max tracking error", "mm", 1e3),
    ("rms_tracking_error_m", "rms tracking error", "mm", 1e3),
    ("max_gamma_tracking_error_rad", "max gamma tracking error", "deg", 180.0 / math.pi),
    ("tension_applied_min_N", "applied tension min", "N", 1.0),
    ("tension_applied_max_N", "applied tension max", "N", 1.0),
    ("tension_commanded_min_N", "commanded tension min", "N", 1.0),
    ("tension_commanded_max_N", "commanded tension max", "N", 1.0),
    ("alpha_min_deg", "alpha min", "deg", 1.0),
    ("alpha_max_deg", "alpha max", "deg", 1.0),
    ("beta_min_deg", "beta min", "deg", 1.0),
    ("beta_max_deg", "beta max", "deg", 1.0),
    ("max_tilt_deg", "max tilt |alpha|,|beta|", "deg", 1.0),
    ("residual_sway_deg", "residual sway (after move)", "deg", 1.0),
    ("max_condition_number", "max condition number", "", 1.0),
    ("saturation_time_s", "time saturated", "s", 1.0),
    ("time_at_tension_limit_s", "time at a tension limit", "s", 1.0),
    ("time_at_tension_limit_after_1s_s", "time at a tension limit after the first second", "s", 1.0),
)

NAN = float("nan")


def _present(results: Results, columns) -> list[str]:
    return [c for c in columns if c in results]


def tension_columns(results: Results, columns: tuple[str, ...]) -> tuple[str, ...]:
    """A family of tension columns (``columns``: the paper's 4, e.g. :data:`APPLIED_TENSIONS`) as the run has
    them: those 4 names, or cables 1..n when an n-cable robot recorded more."""
    prefix = columns[0].removesuffix("[1]")
    n = len(columns)
    while f"{prefix}[{n + 1}]" in results:
        n += 1
    return columns if n == len(columns) else tuple(f"{prefix}[{i}]" for i in range(1, n + 1))


def _cables(results: Results, columns: tuple[str, ...]) -> list[str]:
    """The recorded tension columns of a family, cables 1..n of any robot."""
    return _present(results, tension_columns(results, columns))


def _nan_reduce(values, reduce: Callable[[np.ndarray], float]) -> float:
    """``reduce`` over the non-nan samples; nan when there are none (no warning)."""
    values = np.asarray(values, dtype=float)
    values = values[~np.isnan(values)]
    return float(reduce(values)) if values.size else NAN


def _nanmax(values) -> float:
    """Max over non-nan samples; nan when there are none (no warning)."""
    return _nan_reduce(values, np.max)


def _nanmin(values) -> float:
    """Min over non-nan samples; nan when there are none (no warning)."""
    return _nan_reduce(values, np.min)


def desired_signal(results: Results, name: str) -> np.ndarray | None:
    """Desired signal ``name`` (e.g. ``x_des``): the output that fed the controller's input of that name
    (``results.info.sources``: the loop's trajectory, or a further instance the scenario wired in its place),
    else the trajectory's output, else the controller's input."""
    source = results.info.sources.get(f"controller.{name}")
    for column in (source, f"trajectory.{name}", f"controller.{name}"):
        if column is not None and column in results:
            return results[column]
    return None


def _end_point(results: Results, scenario: Scenario) -> np.ndarray:
    """Where the run was to end (x, y, z, gamma): ``[trajectory] end``, unless the controller's reference came
    from another instance than the loop's trajectory; then that reference's last values."""
    names = ("x_des", "y_des", "z_des", "gamma_des")
    sources = [results.info.sources.get(f"controller.{n}") for n in names]
    if all(s is not None and s in results for s in sources) and \
            any(s != f"trajectory.{n}" for s, n in zip(sources, names, strict=True)):
        return np.array([results[s][-1] for s in sources], dtype=float)
    return np.asarray(scenario.end, dtype=float)


def position_error(results: Results) -> np.ndarray | None:
    """Norm of the position tracking error per row [m], or None when a column is missing."""
    desired = [desired_signal(results, f"{axis}_des") for axis in "xyz"]
    if len(_present(results, POSITION)) < 3 or any(d is None for d in desired):
        return None
    return np.linalg.norm(results.stack(list(POSITION)) - np.column_stack(desired), axis=1)


def row_intervals(time: np.ndarray, fallback: float) -> np.ndarray:
    """Duration [s] each row stands for: the time to the next row; the last row repeats the previous interval
    (``fallback`` when there is a single row)."""
    time = np.asarray(time, dtype=float)
    if time.size == 0:
        return np.zeros(0)
    if time.size == 1:
        return np.array([fallback])
    dt = np.diff(time)
    return np.append(dt, dt[-1])


def _sway(angle: np.ndarray) -> float:
    angle = angle[~np.isnan(angle)]
    return float(np.ptp(angle)) / 2.0 if angle.size >= 2 else NAN


def diverged_row(results: Results) -> int | None:
    """The first row of a run that means nothing physically any more, or None: a non-finite recorded value,
    or a tilt |alpha| or |beta| of :data:`DIVERGED_TILT_DEG` or more (the Euler angles' singularity: beyond it
    the angles grow without bound while the platform tumbles)."""
    bad = np.zeros(len(results.time), dtype=bool)
    if not results.all_finite():
        bad |= ~results.finite_rows()
    for name in ("alpha", "beta"):
        column = f"plant.{name}"
        if column in results:
            with np.errstate(invalid="ignore"):
                bad |= np.abs(results[column]) >= math.radians(DIVERGED_TILT_DEG)
    rows = np.flatnonzero(bad)
    return int(rows[0]) if rows.size else None


def summarize(results: Results, scenario: Scenario) -> dict[str, float | str]:
    """Scalar metrics of a run (see the module docstring for conventions).

    Keys: ``status``, ``reason`` (str); ``end_time_s`` (last recorded time), ``failure_time_s`` (nan unless
    the run failed); ``diverged_after_s``: for a failed run whose rows stop meaning anything before it ended
    (:func:`diverged_row`), the time of the last meaningful row: every metric below is computed up to it
    (nan otherwise: every row counts); ``final_position_error_m`` = |p(t_end) - end[:3]|, ``final_gamma_error_rad`` =
    |gamma(t_end) - end[3]| (not wrapped), with end ``scenario.end`` or, where a further instance fed the
    controller's reference (``results.info.sources``), that reference's last values; ``max_tracking_error_m``,
    ``rms_tracking_error_m`` (norm of the position error over all rows), ``max_gamma_tracking_error_rad``;
    ``tension_applied_min_N`` / ``_max_N`` (``plant.tension[i]``, after noise, before the plant clips
    negatives to zero; 0 for a cable from the row where a scenario event broke it), ``tension_commanded_min_N`` /
    ``_max_N`` (``controller.tension[i]``); ``alpha_min_deg``,
    ``alpha_max_deg``, ``beta_min_deg``, ``beta_max_deg``, ``max_tilt_deg`` = max(|alpha|, |beta|);
    ``saturation_time_s`` (rows with ``controller.saturated`` = 1); ``max_condition_number``;
    ``residual_sway_deg`` = max over alpha and beta of (peak-to-peak)/2 over the rows strictly after
    the end of the move (``t_start + duration`` plus the input shaper's last delay; nan with fewer than two
    such rows); ``time_at_tension_limit_s`` (rows where any
    commanded tension is within 1e-9 N of ``tension_min`` or ``tension_max``) and
    ``time_at_tension_limit_after_1s_s`` (the same over the rows more than :data:`LIMIT_GRACE_S` after the first
    row: the start transient excluded, what the census's and the sweep's ``limit_time`` criterion reads).
    """
    out: dict[str, float | str] = {key: NAN for key, *_ in FIELDS}
    out["status"] = str(results.status)
    out["reason"] = str(results.reason or "")
    time = np.asarray(results.time, dtype=float)
    n = time.size
    out["end_time_s"] = float(time[-1]) if n else NAN
    out["failure_time_s"] = float(results.failure_time) if results.failure_time is not None else NAN
    if n == 0:
        return out
    if results.status == "failed":
        cut = diverged_row(results)
        if cut is not None:  # the metrics stop at the last meaningful row
            out["diverged_after_s"] = float(time[max(cut - 1, 0)])
            if cut == 0:  # not one meaningful row: no metric
                return out
            results = results.head(cut)
            time, n = time[:cut], cut
    intervals = row_intervals(time, scenario.step * scenario.record_every)

    # final errors: only when the run got to its end
    if results.status == "completed":
        end = _end_point(results, scenario)
        if len(_present(results, POSITION)) == 3:
            p_end = results.stack(list(POSITION))[-1]
            out["final_position_error_m"] = float(np.linalg.norm(p_end - end[:3]))
        if "plant.gamma" in results:
            out["final_gamma_error_rad"] = float(abs(results["plant.gamma"][-1] - end[3]))

    # tracking
    err = position_error(results)
    if err is not None:
        finite = err[~np.isnan(err)]
        out["max_tracking_error_m"] = _nanmax(err)
        out["rms_tracking_error_m"] = float(np.sqrt(np.mean(finite**2))) if finite.size else NAN
    gamma_des = desired_signal(results, "gamma_des")
    if "plant.gamma" in results and gamma_des is not None:
        out["max_gamma_tracking_error_rad"] = _nanmax(np.abs(results["plant.gamma"] - gamma_des))

    # tensions
    applied = _cables(results, APPLIED_TENSIONS)
    if applied:
        values = results.stack(applied)
        for fired in results.info.events:  # a cable broken by a scenario event applies 0 N from its row on
            cable = scenario.events[fired["index"] - 1].break_cable if fired["index"] <= len(scenario.events) else None
            if cable is not None and f"plant.tension[{cable}]" in applied:
                rows = np.arange(n) * scenario.record_every >= fired["step"]
                values[rows, applied.index(f"plant.tension[{cable}]")] = 0.0
        out["tension_applied_min_N"], out["tension_applied_max_N"] = _nanmin(values), _nanmax(values)
    commanded = _cables(results, COMMANDED_TENSIONS)
    if commanded:
        values = results.stack(commanded)
        out["tension_commanded_min_N"], out["tension_commanded_max_N"] = _nanmin(values), _nanmax(values)
        at_limit = ((np.abs(values - scenario.tension_min) <= LIMIT_TOLERANCE_N)
                    | (np.abs(values - scenario.tension_max) <= LIMIT_TOLERANCE_N)).any(axis=1)
        out["time_at_tension_limit_s"] = float(intervals[at_limit].sum())
        late = time > time[0] + LIMIT_GRACE_S
        out["time_at_tension_limit_after_1s_s"] = float(intervals[at_limit & late].sum())

    # tilt
    tilt = []
    for name in ("alpha", "beta"):
        column = f"plant.{name}"
        if column not in results:
            continue
        deg = np.degrees(results[column])
        out[f"{name}_min_deg"], out[f"{name}_max_deg"] = _nanmin(deg), _nanmax(deg)
        tilt.append(_nanmax(np.abs(deg)))
    if tilt:
        out["max_tilt_deg"] = _nanmax(tilt)

    # residual sway after the move (a shaped move ends after its shaper's last delay)
    after = time > move_end_time(scenario)
    sways = [_sway(np.degrees(results[f"plant.{name}"][after])) for name in ("alpha", "beta")
             if f"plant.{name}" in results]
    if sways:
        out["residual_sway_deg"] = _nanmax(sways)

    # controller diagnostics
    if "controller.saturated" in results:
        out["saturation_time_s"] = float(intervals[results["controller.saturated"] > 0.5].sum())
    if "controller.condition_number" in results:
        out["max_condition_number"] = _nanmax(results["controller.condition_number"])
    return out


def scaled_or_text(value: Any, scale: float = 1.0) -> float | str:
    """``float(value) * scale`` when that is a finite number, else the text shown in its place in a table:
    ``str(value)`` when it is not a number, ``"n/a"`` for nan (never computed), ``"inf"`` or ``"-inf"``."""
    try:
        number = float(value) * scale
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(number):
        return "n/a"
    if math.isinf(number):
        return "inf" if number > 0 else "-inf"
    return number


def _format_value(value, scale: float, digits: int = 4) -> str:
    if isinstance(value, str):
        return value
    if value is None:
        return "n/a"
    value = scaled_or_text(value, scale)
    if isinstance(value, str):
        return value
    if value == 0 or 1e-3 <= abs(value) < 1e6:
        return f"{value:.{digits}g}" if abs(value) < 10**digits else f"{value:.0f}"
    return f"{value:.3e}"


def format_summary(summary: dict) -> str:
    """An aligned, human-readable table of a :func:`summarize` dict (errors in mm, angles in deg, N, s).

    Unknown keys are listed after the known ones, as given; missing keys are skipped; an empty ``reason`` or
    an undefined failure time of a completed run is left out.
    """
    rows: list[tuple[str, str, str]] = []
    known = set()
    for key, label, unit, scale in FIELDS:
        known.add(key)
        if key not in summary:
            continue
        value = summary[key]
        if key == "reason" and not value:
            continue
        if key in ("failure_time_s", "diverged_after_s") and _format_value(value, 1.0) == "n/a":
            continue
        text = _format_value(value, scale, 6 if key in ("end_time_s", "failure_time_s", "diverged_after_s") else 4)
        rows.append((label, text, "" if text == "n/a" else unit))
    for key, value in summary.items():
        if key not in known:
            rows.append((key, _format_value(value, 1.0), ""))
    if not rows:
        return ""
    label_width = max(len(r[0]) for r in rows)
    value_width = max((len(r[1]) for r in rows if r[0] not in ("status", "reason")), default=0)
    lines = []
    for label, value, unit in rows:
        if label in ("status", "reason"):
            lines.append(f"{label:<{label_width}}  {value}")
        else:
            lines.append(f"{label:<{label_width}}  {value:>{value_width}} {unit}".rstrip())
    return "\n".join(lines)
