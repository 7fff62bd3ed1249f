"""Per-run metrics of a step-size study, on top of :func:`cdpr_cosim.runs.metrics.summarize`.

What this module adds: the tracking error of each output (x, y, z, gamma) separately, the settle check on
the end point, the growth of the residual sway over the hold, the stability verdict with its reason, and
the deviation of a run from a reference solution. Conventions as in :mod:`cdpr_cosim.runs.metrics`: SI units,
unit in the key name, ``nan`` where a metric cannot be computed (``inf`` samples of a diverged run
propagate into maxima). Tracking errors are ``plant.<q> - trajectory.<q>_des`` at every recorded row.
"""

from __future__ import annotations

import math

import numpy as np

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.runs.metrics import POSITION, desired_signal, summarize
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.studies.study import Criteria

NAN = math.nan
OUTPUTS = ("x", "y", "z", "gamma")
#: keys of :func:`summarize` a study row keeps
SUMMARY_KEYS = ("status", "end_time_s", "failure_time_s", "final_position_error_m", "final_gamma_error_rad",
                "max_tracking_error_m", "rms_tracking_error_m", "tension_applied_min_N", "tension_applied_max_N",
                "tension_commanded_min_N", "tension_commanded_max_N", "time_at_tension_limit_s",
                "time_at_tension_limit_after_1s_s", "saturation_time_s",
                "alpha_min_deg", "alpha_max_deg", "beta_min_deg", "beta_max_deg", "max_tilt_deg", "residual_sway_deg",
                "max_condition_number")


def _max_abs(values: np.ndarray) -> float:
    values = np.abs(values[~np.isnan(values)])
    return float(values.max()) if values.size else NAN


def _rms(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return float(np.sqrt(np.mean(values**2))) if values.size else NAN


def tracking_errors(results: Results) -> dict[str, float]:
    """``max_err_<q>`` and ``rms_err_<q>`` for q in x, y, z [m] and gamma [rad] (keys end in _m / _rad)."""
    out = {}
    for q in OUTPUTS:
        unit = "rad" if q == "gamma" else "m"
        desired = desired_signal(results, f"{q}_des")
        column = f"plant.{q}"
        if desired is None or column not in results or not len(results.time):
            out[f"max_err_{q}_{unit}"] = out[f"rms_err_{q}_{unit}"] = NAN
            continue
        e = results[column] - desired
        out[f"max_err_{q}_{unit}"] = _max_abs(e)
        out[f"rms_err_{q}_{unit}"] = _rms(e)
    return out


def _settle_rows(results: Results, scenario: Scenario, window: float) -> np.ndarray:
    """(n,) bool: the rows with t >= stop_time - window (a relative 1e-9 below it counts: the grid's rounding)."""
    t = np.asarray(results.time, dtype=float)
    return t >= scenario.stop_time - window - 1e-9 * max(1.0, scenario.stop_time)


def settle_errors(results: Results, scenario: Scenario, window: float) -> tuple[float, float, float]:
    """(position error [m], |gamma error| [rad], rows saturated) over the rows with t >= stop_time - window.

    The errors are maxima over the window, from the scenario's end point; ``nan`` when the run did not
    reach the window's start or the columns are missing.
    """
    rows = _settle_rows(results, scenario, window)
    if not rows.any() or not all(c in results for c in POSITION):
        return NAN, NAN, NAN
    p = results.stack(list(POSITION))[rows]
    err = np.linalg.norm(p - np.asarray(scenario.end[:3], dtype=float), axis=1)
    pos = float(err.max()) if not np.isnan(err).any() else math.inf
    gam = NAN
    if "plant.gamma" in results:
        g = np.abs(results["plant.gamma"][rows] - scenario.end[3])
        gam = float(g.max()) if not np.isnan(g).any() else math.inf
    sat = float(np.sum(results["controller.saturated"][rows] > 0.5)) if "controller.saturated" in results else NAN
    return pos, gam, sat


def settle_min_tension(results: Results, scenario: Scenario, window: float) -> float:
    """The smallest tension [N] the plant reports (its ``tension[i]`` outputs: an elastic-cable plant's) over the
    rows with t >= stop_time - window; nan without such outputs or rows."""
    columns = [c for c in results.columns if c.startswith("plant.tension[")]
    rows = _settle_rows(results, scenario, window)
    if not columns or not rows.any():
        return NAN
    return float(np.min(results.stack(columns)[rows]))


def sway_growth(results: Results, scenario: Scenario) -> float:
    """Residual sway amplitude in the last quarter of the hold over the one in its first quarter [-].

    The hold is (t_start + duration, stop_time]; the amplitude is max over alpha and beta of
    (peak-to-peak) / 2. Above 1 the undamped zero dynamics are gaining energy. ``nan`` when the run did not
    reach the end of the hold or a quarter has fewer than 4 rows.
    """
    t = np.asarray(results.time, dtype=float)
    t_hold = scenario.t_start + scenario.duration
    T = scenario.stop_time
    if t_hold >= T or not len(t) or t[-1] < T - 1e-9 * T:
        return NAN
    quarter = (T - t_hold) / 4.0
    first = (t > t_hold) & (t <= t_hold + quarter)
    last = t >= T - quarter
    if first.sum() < 4 or last.sum() < 4:
        return NAN
    amps = []
    for rows in (first, last):
        amp = 0.0
        for name in ("alpha", "beta"):
            column = f"plant.{name}"
            if column in results:
                amp = max(amp, float(np.ptp(results[column][rows])) / 2.0)
        amps.append(amp)
    return amps[1] / amps[0] if amps[0] > 0 else (1.0 if amps[1] == 0 else math.inf)


def classify(row: dict, criteria: Criteria, finite: bool) -> tuple[bool, str]:
    """(stable, reason): every criterion of :class:`~cdpr_cosim.studies.study.Criteria` the run broke, in
    order, joined by '; ' (empty when stable). ``row`` holds the run's metrics (:func:`run_metrics`)."""
    reasons = []
    if row["status"] == "failed":
        reasons.append(f"failed at t = {row['failure_time_s']:.6g} s: {row['run_reason']}")
    elif row["status"] != "completed":
        reasons.append(f"{row['status']}: {row['run_reason']}")
    if not finite:
        reasons.append("non-finite values recorded")
    tilt = row["max_tilt_deg"]
    if not tilt <= criteria.tilt_limit_deg:  # also nan
        reasons.append(f"tilt {tilt:.4g} deg beyond the {criteria.tilt_limit_deg:g} deg limit")
    if row["status"] == "completed":
        if row["settle_saturated_rows"] > 0:
            reasons.append(f"not settled: the tension commands saturated in the last {criteria.settle_window:g} s "
                           f"({row['settle_saturated_rows']:.0f} rows)")
        pos, gam = row["settle_position_error_m"], row["settle_gamma_error_rad"]
        if not pos <= criteria.settle_tolerance:
            reasons.append(f"not settled: {pos * 1e3:.4g} mm from the end point in the last "
                           f"{criteria.settle_window:g} s (tolerance {criteria.settle_tolerance * 1e3:g} mm)")
        if not gam <= criteria.gamma_tolerance:
            reasons.append(f"gamma not settled: {gam:.4g} rad off (tolerance {criteria.gamma_tolerance:g} rad)")
        late = row["time_at_tension_limit_after_1s_s"]
        if late > criteria.limit_time:  # nan (no tension command recorded) passes
            reasons.append(f"{late:.4g} s at a tension limit after the first second (limit {criteria.limit_time:g} s)")
        slack = row.get("settle_min_tension_N", NAN)
        if criteria.taut and not slack > 0.0:  # nan: no tension output recorded
            reasons.append(f"not settled: a cable went slack in the last {criteria.settle_window:g} s (its tension "
                           f"down to {slack:.4g} N)")
        growth = row["sway_growth"]
        if criteria.max_sway_growth is not None and not growth <= criteria.max_sway_growth:
            reasons.append(f"sway growing: x{growth:.3g} over the hold (limit x{criteria.max_sway_growth:g})")
    return not reasons, "; ".join(reasons)


def run_metrics(results: Results, scenario: Scenario, criteria: Criteria) -> dict:
    """The metrics of one run as a flat dict: the :data:`SUMMARY_KEYS` of :func:`summarize`, the per-output
    tracking errors, the settle errors, the sway growth, and ``stable`` / ``reason``."""
    summary = summarize(results, scenario)
    row: dict = {key: summary[key] for key in SUMMARY_KEYS}
    row["run_reason"] = summary["reason"]
    row.update(tracking_errors(results))
    pos, gam, sat = settle_errors(results, scenario, criteria.settle_window)
    row["settle_position_error_m"], row["settle_gamma_error_rad"], row["settle_saturated_rows"] = pos, gam, sat
    row["sway_growth"] = sway_growth(results, scenario)
    if criteria.taut:
        row["settle_min_tension_N"] = settle_min_tension(results, scenario, criteria.settle_window)
    finite = results.all_finite() if len(results.time) and results.columns else results.status == "completed"
    row["stable"], row["reason"] = classify(row, criteria, finite)
    return row


def reference_deviation(time: np.ndarray, position: np.ndarray, ref_time: np.ndarray,
                        ref_position: np.ndarray) -> float:
    """Max over the run's rows of |p(t_k) - p_ref(t_k)| [m].

    ``position`` (n, 3) at ``time`` (n,); ``ref_position`` (m, 3) at ``ref_time`` (m,). Where t_k is on the
    reference grid (within 1e-9 of a grid time) the reference value is used as is; elsewhere it is
    interpolated with a cubic spline (the reference grid is the sweep's finest step, so the interpolation
    error is far below the deviations measured). Rows beyond the reference's last time are ignored; a
    non-finite position gives ``inf``.
    """
    time = np.asarray(time, dtype=float)
    if time.size == 0:
        return NAN
    position = np.asarray(position, dtype=float)
    if not np.isfinite(position).all():
        return math.inf
    keep = time <= ref_time[-1] * (1 + 1e-12)
    time, position = time[keep], position[keep]
    idx = np.clip(np.searchsorted(ref_time, time), 0, len(ref_time) - 1)
    left = np.clip(idx - 1, 0, len(ref_time) - 1)
    nearest = np.where(np.abs(ref_time[left] - time) < np.abs(ref_time[idx] - time), left, idx)
    ref = ref_position[nearest].copy()
    off = np.abs(ref_time[nearest] - time) > 1e-9 * max(1.0, float(ref_time[-1]))
    if off.any():
        from scipy.interpolate import CubicSpline

        ref[off] = CubicSpline(ref_time, ref_position, axis=0)(time[off])
    return float(np.linalg.norm(position - ref, axis=1).max())
