"""A census row's metrics, computed from only the columns the row needs: the numbers of
:func:`cdpr_cosim.runs.metrics.summarize`, bit for bit, at a fraction of its cost.

A census keeps 18 of a summary's keys (:data:`SUMMARY_KEYS`) and the sway over the criteria's last window.
:func:`census_metrics` computes exactly those, with the same array operations as ``summarize`` where the order
of a floating-point reduction matters (norms, sums, means), and otherwise from the extremes: the tilt and the
sways are maxima and minima of the angles, taken in radians and converted to degrees once (``np.degrees`` is
a correctly rounded multiplication, so it is monotone and odd: the degrees of the extreme are the extreme of
the degrees, bit for bit), and a time window ``t > T`` of the increasing time axis is a slice found by
bisection instead of a mask. Nothing here assembles the results table or converts whole columns to degrees.

Where a run is not of the plain shape these shortcuts assume (scenario events fired, a missing column, fewer
than 4 cables), the row comes from ``summarize`` itself. ``tests/test_census_fast.py`` checks the row
against ``summarize`` key by key, bit for bit, over completed, failed and diverged runs.
"""

from __future__ import annotations

import math

import numpy as np

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.runs.metrics import (
    APPLIED_TENSIONS,
    COMMANDED_TENSIONS,
    DIVERGED_TILT_DEG,
    LIMIT_GRACE_S,
    LIMIT_TOLERANCE_N,
    POSITION,
    row_intervals,
    summarize,
    tension_columns,
)
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.trajectory import move_end_time
from cdpr_cosim.studies.census_scan import scan_metrics

#: the keys of :func:`cdpr_cosim.runs.metrics.summarize` a census row keeps (the same numbers as a run's summary)
SUMMARY_KEYS = ("status", "reason", "end_time_s", "failure_time_s", "final_position_error_m", "final_gamma_error_rad",
                "max_tracking_error_m", "rms_tracking_error_m", "tension_applied_min_N", "tension_applied_max_N",
                "tension_commanded_min_N", "tension_commanded_max_N", "max_tilt_deg", "residual_sway_deg",
                "saturation_time_s", "time_at_tension_limit_s", "time_at_tension_limit_after_1s_s",
                "max_condition_number")
NAN = math.nan
ANGLES = ("plant.alpha", "plant.beta")


def _finite(values: np.ndarray) -> np.ndarray:
    """``values`` without its nan samples (the array itself when it has none: no copy)."""
    nan = np.isnan(values)
    return values[~nan] if nan.any() else values


def _extreme(values: np.ndarray, reduce: str) -> float:
    """``values.max()`` or ``.min()`` over the non-nan samples, nan when there are none (as summarize's): one
    pass where there is no nan (``np.max`` and ``np.min`` propagate nan, so a number means there was none and
    it is the extreme of them all), the nan samples left out otherwise."""
    if values.size:
        value = getattr(values, reduce)()
        if not math.isnan(value):
            return float(value)
    values = _finite(values)
    return float(getattr(values, reduce)()) if values.size else NAN


def _columns_extreme(block: np.ndarray, reduce: str) -> float:
    """:func:`_extreme` of ``np.column_stack(block)`` for the columns that are the rows of ``block`` (k, n),
    bit for bit, without the stacked copy: the extreme of a set of floats is one number whatever the order,
    except a zero, whose sign may depend on which zero came first: then the stacked order decides."""
    value = _extreme(block, reduce)
    return _extreme(np.column_stack(list(block)), reduce) if value == 0.0 else value


def _range(values: np.ndarray) -> tuple[float, float]:
    """(min, max) of the non-nan ``values`` ((inf, -inf) when there are none)."""
    if values.size:
        low, high = values.min(), values.max()
        if not math.isnan(low):
            return float(low), float(high)
    values = _finite(values)
    return float(values.min(initial=np.inf)), float(values.max(initial=-np.inf))


def _tail(time: np.ndarray, after: float) -> int:
    """The first row with ``time > after`` (time increasing): the rows of ``time > after`` are ``[i:]``."""
    return int(np.searchsorted(time, after, side="right"))


def sway_deg(angles: list[np.ndarray], first: int) -> float:
    """Half the peak-to-peak [deg] of each angle [rad] (alpha and beta, (n,) each), the larger, over the rows
    ``first:``, nan samples left out (nan for an angle with fewer than two): summarize's residual sway."""
    sways = []
    for angle in angles:
        angle = angle[first:]
        high = angle.max() if angle.size else NAN
        if math.isnan(high):  # nan samples (or none): leave them out
            angle = _finite(angle)
            high = angle.max() if angle.size else NAN
        if angle.size >= 2:
            sways.append(float(np.degrees(high) - np.degrees(angle.min())) / 2.0)
    sways = [s for s in sways if not math.isnan(s)]
    return max(sways) if sways else NAN


def window_sway_deg(angles: list[np.ndarray], first: int) -> float:
    """:func:`cdpr_cosim.studies.census_runner.final_window_sway_deg` over the rows ``first:`` of a completed
    run, bit for bit: half the peak-to-peak [deg] of each angle [rad] (nan samples kept), the larger; nan with
    fewer than two rows."""
    if not len(angles) or len(angles[0]) - first < 2:
        return NAN
    sways = [float(np.degrees(a[first:].max()) - np.degrees(a[first:].min())) / 2.0 for a in angles]
    return max(sways)


def _distance(p: list[np.ndarray], q: list[np.ndarray]) -> np.ndarray:
    """|p - q| per row [m] for the coordinates ``p``, ``q`` ((n,) each, 3 of each): ``np.linalg.norm(P - Q,
    axis=1)`` of the stacked (n, 3) arrays bit for bit (that reduction over a C-contiguous array's rows adds the
    squares left to right: (dx^2 + dy^2) + dz^2), without its (n, 3) temporaries."""
    d = p[0] - q[0]
    total = d * d
    for a, b in zip(p[1:], q[1:], strict=True):
        d = a - b
        total += d * d
    return np.sqrt(total)


def _at_limit(tensions: list[np.ndarray], limits: tuple[float, float]) -> np.ndarray:
    """(n,) bool: is any of ``tensions`` [N] ((n,) each) within LIMIT_TOLERANCE_N of a limit (as summarize's
    ``|T - limit| <= tol``)? A cable whose whole range stays clear of both limits (by far more than the
    tolerance) is skipped."""
    at = np.zeros(len(tensions[0]), dtype=bool)
    margin = 2.0 * LIMIT_TOLERANCE_N + 1e-12 * max(1.0, *(abs(x) for x in limits))
    for tension in tensions:
        low, high = _range(tension)
        for limit in limits:
            if low - margin <= limit <= high + margin:  # may touch it: the exact test
                at |= np.abs(tension - limit) <= LIMIT_TOLERANCE_N
    return at


DESIRED = ("trajectory.x_des", "trajectory.y_des", "trajectory.z_des")
#: the columns a plain run's metrics read, gathered in one pass (:meth:`~cdpr_cosim.cosim.recorder.Results.gather`)
COLUMNS = (*POSITION, *DESIRED, "plant.gamma", *ANGLES, *APPLIED_TENSIONS, *COMMANDED_TENSIONS)
#: a column the metrics read where it was recorded, gathered with :data:`COLUMNS` (a row of the table after them)
CONDITION = "controller.condition_number"
#: the rows of the applied and of the commanded tensions in a :data:`COLUMNS` table
_APPLIED = slice(COLUMNS.index(APPLIED_TENSIONS[0]), COLUMNS.index(APPLIED_TENSIONS[-1]) + 1)
_ANGLES = slice(COLUMNS.index(ANGLES[0]), COLUMNS.index(ANGLES[-1]) + 1)
_COMMANDED = slice(COLUMNS.index(COMMANDED_TENSIONS[0]), COLUMNS.index(COMMANDED_TENSIONS[-1]) + 1)


def plain(results: Results) -> bool:
    """Does the run have the shape :func:`census_metrics` computes directly? No scenario event fired; the
    loop's trajectory feeds the controller's reference; the position, the angles and the paper's 4 applied and
    commanded tensions are recorded, and no further cable."""
    sources = results.info.sources
    return (not results.info.events and all(c in results for c in COLUMNS)
            and all(sources.get(f"controller.{n}") == f"trajectory.{n}" for n in ("x_des", "y_des", "z_des",
                                                                                 "gamma_des"))
            and tension_columns(results, APPLIED_TENSIONS) == APPLIED_TENSIONS
            and tension_columns(results, COMMANDED_TENSIONS) == COMMANDED_TENSIONS)


def census_metrics(results: Results, sc: Scenario, window_s: float) -> dict[str, float | str]:
    """:data:`SUMMARY_KEYS` of ``summarize(results, sc)`` (bit for bit) and ``sway_final_window_deg``: the
    sway over the rows with t > t_end - ``window_s`` [s] of a completed run (:func:`window_sway_deg`; nan
    otherwise)."""
    time = np.asarray(results.time, dtype=float)
    if not plain(results):
        summary = summarize(results, sc)
        out = {key: summary[key] for key in SUMMARY_KEYS}
        angles = None
    else:
        scanned = scan_metrics(results, sc, time, (*COLUMNS, CONDITION), _head(results, time), window_s)
        if scanned is not None:  # the same numbers from one pass over the rows (census_scan)
            return scanned
        table = results.gather([*COLUMNS, *([CONDITION] if CONDITION in results else [])])
        out = _plain_metrics(results, sc, time, table)
        angles = table[_ANGLES]
    completed = results.status == "completed" and time.size
    if completed and angles is None:
        angles = [results[c] for c in ANGLES if c in results]
    out["sway_final_window_deg"] = window_sway_deg(angles, _tail(time, time[-1] - window_s)) if completed else NAN
    return out


def _diverged_row(results: Results, angles: np.ndarray) -> int | None:
    """:func:`cdpr_cosim.runs.metrics.diverged_row` of a :func:`plain` run, bit for bit, with its angles [rad]
    (alpha and beta, (2, n)) from the gathered table instead of two more passes over the recorded rows: the
    first row with a non-finite value or a tilt of ``DIVERGED_TILT_DEG`` or more, None when there is none."""
    bad = np.zeros(len(results.time), dtype=bool)
    if not results.all_finite():
        bad |= ~results.finite_rows()
    with np.errstate(invalid="ignore"):
        for angle in angles:
            bad |= np.abs(angle) >= math.radians(DIVERGED_TILT_DEG)
    rows = np.flatnonzero(bad)
    return int(rows[0]) if rows.size else None


def _head(results: Results, time: np.ndarray) -> dict[str, float | str]:
    """:data:`SUMMARY_KEYS` with the run's status, reason, end and failure time [s], the others nan."""
    out: dict[str, float | str] = dict.fromkeys(SUMMARY_KEYS, NAN)
    out.update(status=str(results.status), reason=str(results.reason or ""),
               end_time_s=float(time[-1]) if time.size else NAN,
               failure_time_s=NAN if results.failure_time is None else float(results.failure_time))
    return out


def _plain_metrics(results: Results, sc: Scenario, time: np.ndarray, table: np.ndarray) -> dict[str, float | str]:
    """:data:`SUMMARY_KEYS` of ``summarize`` for a :func:`plain` run, from its :data:`COLUMNS` ``table``
    (len(COLUMNS), n)."""
    out = _head(results, time)
    cut = _diverged_row(results, table[_ANGLES]) if results.status == "failed" and time.size else None
    if not time.size or cut == 0:  # no row, or not one meaningful row: no metric
        return out
    if cut is not None:  # a failed run's metrics stop at its last meaningful row
        results, time, table = results.head(cut), time[:cut], table[:, :cut]
    col = dict(zip(COLUMNS, table[:len(COLUMNS)], strict=True))
    blocks = {"applied": table[_APPLIED], "commanded": table[_COMMANDED]}
    intervals = row_intervals(time, sc.step * sc.record_every)
    if results.status == "completed":
        end = np.asarray(sc.end, dtype=float)
        out["final_position_error_m"] = float(np.linalg.norm(np.array([col[c][-1] for c in POSITION]) - end[:3]))
        out["final_gamma_error_rad"] = float(abs(col["plant.gamma"][-1] - end[3]))
    err = _distance([col[c] for c in POSITION], [col[c] for c in DESIRED])
    finite = err if err.size and not math.isnan(err.max()) else err[~np.isnan(err)]
    out["max_tracking_error_m"] = float(finite.max()) if finite.size else NAN
    out["rms_tracking_error_m"] = float(np.sqrt(np.mean(finite**2))) if finite.size else NAN
    applied, commanded = blocks["applied"], blocks["commanded"]
    out["tension_applied_min_N"] = _columns_extreme(applied, "min")
    out["tension_applied_max_N"] = _columns_extreme(applied, "max")
    out["tension_commanded_min_N"] = _columns_extreme(commanded, "min")
    out["tension_commanded_max_N"] = _columns_extreme(commanded, "max")
    at_limit = _at_limit([col[c] for c in COMMANDED_TENSIONS], (sc.tension_min, sc.tension_max))
    out["time_at_tension_limit_s"] = float(intervals[at_limit].sum())
    late = time > time[0] + LIMIT_GRACE_S
    out["time_at_tension_limit_after_1s_s"] = float(intervals[at_limit & late].sum())
    tilts = [_extreme(np.abs(col[c]), "max") for c in ANGLES]
    tilts = [t for t in tilts if not math.isnan(t)]
    out["max_tilt_deg"] = float(np.degrees(max(tilts))) if tilts else NAN
    out["residual_sway_deg"] = sway_deg([col[c] for c in ANGLES], _tail(time, move_end_time(sc)))
    if "controller.saturated" in results:
        out["saturation_time_s"] = float(intervals[results["controller.saturated"] > 0.5].sum())
    if CONDITION in results:
        out["max_condition_number"] = _extreme(table[len(COLUMNS)], "max")
    return out
