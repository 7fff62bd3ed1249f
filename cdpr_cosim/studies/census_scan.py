"""A census row's metrics from one pass over the recorder's rows (cdpr_cosim/cosim/kernels/census_scan.c).

:func:`~cdpr_cosim.studies.census_metrics.census_metrics` reads 18 columns of a run's rows: NumPy gathers them
in one pass and takes each metric in one or more passes more, every one of them from memory once the 5 MB of
rows of a 20 s run have left the cache. The kernel reads every row once and takes every metric on the way
(see the C file); what depends on the order of a floating-point sum (the tracking error's mean, the time at
the tension limits) is summed here by NumPy from the kernel's per-row values, as ``summarize`` sums them.
:func:`scan_metrics` gives the same numbers as ``census_metrics``'s NumPy path, bit for bit
(``tests/test_census_overhead.py``), or None where it does not apply (no kernel, no recorded rows, a column of
another kind, an extreme that is a zero, whose sign NumPy's order decides): the caller then takes that path.
"""

from __future__ import annotations

import ctypes
import functools
import math
import threading

import numpy as np

from cdpr_cosim.cosim.kernel_build import load_kernel
from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.runs.metrics import DIVERGED_TILT_DEG, LIMIT_GRACE_S, LIMIT_TOLERANCE_N, POSITION, row_intervals
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.trajectory import move_end_time

NAN = math.nan
#: census_scan.c's scalar results, in its order
OUT = ("app_min", "app_max", "cmd_min", "cmd_max", "tilt_a", "tilt_b", "cond_max", "sw_a_max", "sw_a_min",
       "sw_b_max", "sw_b_min", "sw_a_n", "sw_b_n", "win_a_max", "win_a_min", "win_b_max", "win_b_min", "rows",
       "zero")
_LONG = np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32
_LOCK = threading.Lock()
#: False: never the kernel (NumPy's path; for tests and comparisons)
USE_KERNEL = True


@functools.cache
def _library() -> ctypes.CDLL | None:
    lib = load_kernel("census_scan")
    if lib is None:
        return None
    p = ctypes.c_void_p
    lib.cdpr_census_scan.argtypes = [p, ctypes.c_long, ctypes.c_long, ctypes.c_long, p, ctypes.c_long, ctypes.c_long,
                                     p, p, ctypes.c_long, ctypes.c_long, ctypes.c_int, p, p, p]
    lib.cdpr_census_scan.restype = ctypes.c_int
    return lib


def kernel_available() -> bool:
    """Is the scan's kernel built and loaded in this process?"""
    with _LOCK:
        return _library() is not None


#: the last scenario asked about and its move_end_time (a census asks about one scenario, run after run)
_MOVE_END: tuple = (None, math.nan)


def _move_end(sc: Scenario) -> float:
    global _MOVE_END
    cached = _MOVE_END  # one read: another thread may replace it meanwhile
    if cached[0] is not sc:
        cached = _MOVE_END = (sc, move_end_time(sc))
    return cached[1]


def _rows_of(array: np.ndarray) -> int | None:
    """The row stride [values] of a float64 table whose rows are contiguous (None otherwise)."""
    if array.dtype != np.float64 or array.ndim != 2 or array.strides[1] != 8 or array.strides[0] % 8:
        return None
    return array.strides[0] // 8


def scan_metrics(results: Results, sc: Scenario, time: np.ndarray, columns: tuple[str, ...],
                 head: dict[str, float | str], window_s: float) -> dict[str, float | str] | None:
    """The metrics of :func:`~cdpr_cosim.studies.census_metrics.census_metrics` for a plain run (``columns``: its
    COLUMNS and then the condition number's column; ``head``: the row's status keys, the other keys nan) and
    ``sway_final_window_deg`` over the last ``window_s`` [s]; None where the kernel does not apply."""
    lib = _library() if USE_KERNEL and kernel_available() else None
    raw = results.recorded_rows() if lib is not None else None
    if raw is None:
        return None
    real, noise, where, extras = raw
    stride_r = _rows_of(real)
    stride_n = _rows_of(noise) if noise is not None else 0
    if stride_r is None or stride_n is None:
        return None
    cols = np.full(2 * len(columns), -1, dtype=_LONG)
    for c, name in enumerate(columns):
        if name in where:
            cols[2 * c:2 * c + 2] = where[name]
        elif c < len(columns) - 1 or name in results:  # only the condition number may be missing
            return None
    n = len(time)
    completed = results.status == "completed" and n > 0
    failed = results.status == "failed" and n > 0
    n_scan = n
    if failed:  # diverged_row looks at every recorded value: the extra columns' first non-finite row too
        for extra in extras:
            bad = np.flatnonzero(~np.isfinite(extra[:n_scan]))
            n_scan = int(bad[0]) if bad.size else n_scan
    first_sway = int(np.searchsorted(time, _move_end(sc), side="right"))
    first_window = int(np.searchsorted(time, time[-1] - window_s, side="right")) if completed else n
    par = np.array([sc.tension_min, sc.tension_max, LIMIT_TOLERANCE_N, math.radians(DIVERGED_TILT_DEG)])
    err, at_limit, out = np.empty(n_scan), np.empty(n_scan, dtype=np.uint8), np.empty(len(OUT))
    status = lib.cdpr_census_scan(real.ctypes.data, n_scan, stride_r, real.shape[1],
                                  None if noise is None else noise.ctypes.data, stride_n,
                                  0 if noise is None else noise.shape[1], cols.ctypes.data, par.ctypes.data,
                                  first_sway, first_window, int(failed), err.ctypes.data, at_limit.ctypes.data,
                                  out.ctypes.data)
    o = dict(zip(OUT, out, strict=True))
    if status != 0 or o["zero"]:
        return None
    metrics = dict(head)
    metrics["sway_final_window_deg"] = NAN
    rows = int(o["rows"])
    if rows == 0:  # no row, or not one meaningful row: no metric
        return metrics
    _fill(metrics, results, sc, time[:rows], err[:rows], at_limit[:rows].view(bool), o, completed)
    if completed:
        metrics["sway_final_window_deg"] = NAN if n - first_window < 2 else max(
            float(np.degrees(o[f"win_{a}_max"]) - np.degrees(o[f"win_{a}_min"])) / 2.0 for a in "ab")
    return metrics


def _fill(metrics: dict, results: Results, sc: Scenario, time: np.ndarray, err: np.ndarray, at_limit: np.ndarray,
          o: dict[str, np.float64], completed: bool) -> None:
    """The metrics of the rows used from the kernel's results ``o``, the tracking errors ``err`` [m] and the rows
    at a tension limit, with NumPy's sums (as census_metrics' NumPy path takes them)."""
    intervals = None if not at_limit.any() else row_intervals(time, sc.step * sc.record_every)
    if completed:
        end = np.asarray(sc.end, dtype=float)
        metrics["final_position_error_m"] = float(np.linalg.norm(np.array([results[c][-1] for c in POSITION])
                                                                 - end[:3]))
        metrics["final_gamma_error_rad"] = float(abs(results["plant.gamma"][-1] - end[3]))
    finite = err if err.size and not math.isnan(err.max()) else err[~np.isnan(err)]
    metrics["max_tracking_error_m"] = float(finite.max()) if finite.size else NAN
    metrics["rms_tracking_error_m"] = float(np.sqrt(np.mean(finite**2))) if finite.size else NAN
    for key, name in (("applied", "app"), ("commanded", "cmd")):
        metrics[f"tension_{key}_min_N"] = float(o[f"{name}_min"])
        metrics[f"tension_{key}_max_N"] = float(o[f"{name}_max"])
    if intervals is None:  # no row at a limit: the sums of no intervals
        metrics["time_at_tension_limit_s"] = metrics["time_at_tension_limit_after_1s_s"] = 0.0
    else:
        metrics["time_at_tension_limit_s"] = float(intervals[at_limit].sum())
        late = time > time[0] + LIMIT_GRACE_S
        metrics["time_at_tension_limit_after_1s_s"] = float(intervals[at_limit & late].sum())
    tilts = [t for t in (o["tilt_a"], o["tilt_b"]) if not math.isnan(t)]
    metrics["max_tilt_deg"] = float(np.degrees(max(tilts))) if tilts else NAN
    sways = [float(np.degrees(o[f"sw_{a}_max"]) - np.degrees(o[f"sw_{a}_min"])) / 2.0 for a in "ab"
             if o[f"sw_{a}_n"] >= 2]
    sways = [s for s in sways if not math.isnan(s)]
    metrics["residual_sway_deg"] = max(sways) if sways else NAN
    if "controller.saturated" in results:
        saturated = results["controller.saturated"][:len(time)] > 0.5
        metrics["saturation_time_s"] = 0.0 if not saturated.any() else float(
            row_intervals(time, sc.step * sc.record_every)[saturated].sum())
    if "controller.condition_number" in results:
        metrics["max_condition_number"] = float(o["cond_max"])
