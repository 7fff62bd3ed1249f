"""Metrics and plots on synthetic results whose every metric has a known answer (no FMUs needed)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.runs.metrics import FIELDS, format_summary, row_intervals, summarize
from cdpr_cosim.runs.plots import plot_comparison, plot_run
from cdpr_cosim.scenario.schema import Scenario

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DT = 0.01
N = 201  # 0 .. 2 s
SCENARIO = Scenario(name="synthetic", stop_time=2.0, step=DT, t_start=0.0, duration=1.0,
                    end=(2.0, 2.0, 1.5, 0.0), tension_min=1.0, tension_max=500.0)

# rows (0.01 s each) where something is switched on
CABLE4_AT_MAX = slice(50, 80)  # 0.30 s
CABLE2_AT_MIN = slice(120, 130)  # 0.10 s
SATURATED = slice(100, 125)  # 0.25 s


def synthetic(noise: bool = True) -> Results:
    """A 2 s run, move 0..1 s, hold 1..2 s, with known errors, tensions, flags and sway.

    - position error: (0.003 sin(2 pi t), 0, 0.002) m; gamma = 0.005 t rad, gamma_des = 0
    - alpha = -12 + 9 t deg, beta = 5 t deg during the move; after it alpha = -3 + 2 sin(2 pi (t - 1)),
      beta = 5 + cos(2 pi (t - 1)) deg (sway amplitudes 2 and 1 deg)
    - commanded tensions 100, 200, 300, 400 N; cable 4 at 500 N for 0.3 s, cable 2 at 1 N for 0.1 s;
      noise +3 N on cable 4 while at 500 N, -2 N on cable 2 while at 1 N (else zero)
    - saturated for 0.25 s; condition number 300 + 100 sin(2 pi t) with one spike of 1234.5
    """
    t = np.arange(N) * DT
    s = np.sin(2 * np.pi * t)
    cols: dict[str, np.ndarray] = {}
    des = {"x": 1 + 0.5 * t, "y": 1 + 0.5 * t, "z": 1 + 0.25 * t}
    cols["plant.x"] = des["x"] + 0.003 * s
    cols["plant.y"] = des["y"].copy()
    cols["plant.z"] = des["z"] + 0.002
    cols["plant.gamma"] = 0.005 * t
    after = t > 1.0
    alpha = np.where(after, -3 + 2 * np.sin(2 * np.pi * (t - 1)), -12 + 9 * t)
    beta = np.where(after, 5 + np.cos(2 * np.pi * (t - 1)), 5 * t)
    cols["plant.alpha"], cols["plant.beta"] = np.radians(alpha), np.radians(beta)
    for k, axis in enumerate("xyz"):
        cols[f"trajectory.{axis}_des"] = des[axis]
        cols[f"controller.{axis}_des"] = des[axis]
        cols[f"trajectory.v{axis}_des"] = np.zeros(N) + k
    cols["trajectory.gamma_des"] = np.zeros(N)
    commanded = np.tile([100.0, 200.0, 300.0, 400.0], (N, 1))
    commanded[CABLE4_AT_MAX, 3] = 500.0
    commanded[CABLE2_AT_MIN, 1] = 1.0
    injected = np.zeros((N, 4))
    injected[60, 3] = 3.0
    injected[125, 1] = -2.0
    for i in range(4):
        cols[f"controller.tension[{i + 1}]"] = commanded[:, i]
        cols[f"plant.tension[{i + 1}]"] = commanded[:, i] + injected[:, i]
        if noise:
            cols[f"noise.plant.tension[{i + 1}]"] = injected[:, i]
    saturated = np.zeros(N)
    saturated[SATURATED] = 1.0
    cols["controller.saturated"] = saturated
    cols["controller.singular"] = np.zeros(N)
    cond = 300 + 100 * s
    cond[150] = 1234.5
    cols["controller.condition_number"] = cond
    names = list(cols)
    return Results(t, names, np.column_stack([cols[c] for c in names]))


def partial(results: Results, rows: int, status: str = "failed") -> Results:
    return Results(results.time[:rows].copy(), list(results.columns), results.data[:rows].copy(), status=status,
                   reason="plant: fmi2DoStep returned fmi2Discard", failure_time=float(results.time[rows - 1]) + DT)


def only(results: Results, columns: list[str]) -> Results:
    data = results.stack(columns) if columns else np.empty((len(results.time), 0))
    return Results(results.time.copy(), columns, data)


# ------------------------------------------------------------------------------------------------ metrics

def test_summary_known_values():
    m = summarize(synthetic(), SCENARIO)
    assert m["status"] == "completed"
    assert m["end_time_s"] == pytest.approx(2.0)
    assert math.isnan(m["failure_time_s"])
    assert m["final_position_error_m"] == pytest.approx(0.002, rel=1e-9)
    assert m["final_gamma_error_rad"] == pytest.approx(0.01, rel=1e-12)
    assert m["max_tracking_error_m"] == pytest.approx(math.sqrt(0.003**2 + 0.002**2), rel=1e-9)
    # sum over k = 0..200 of sin^2(2 pi k / 100) is exactly 100
    assert m["rms_tracking_error_m"] == pytest.approx(math.sqrt(0.003**2 * 100 / 201 + 0.002**2), rel=1e-9)
    assert m["max_gamma_tracking_error_rad"] == pytest.approx(0.01, rel=1e-12)
    assert m["tension_applied_min_N"] == pytest.approx(-1.0)
    assert m["tension_applied_max_N"] == pytest.approx(503.0)
    assert m["tension_commanded_min_N"] == pytest.approx(1.0)
    assert m["tension_commanded_max_N"] == pytest.approx(500.0)
    assert m["alpha_min_deg"] == pytest.approx(-12.0, abs=1e-9)
    assert m["alpha_max_deg"] == pytest.approx(-1.0, abs=1e-9)
    assert m["beta_min_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["beta_max_deg"] == pytest.approx(6.0, abs=1e-9)
    assert m["max_tilt_deg"] == pytest.approx(12.0, abs=1e-9)
    assert m["residual_sway_deg"] == pytest.approx(2.0, abs=1e-9)
    assert m["saturation_time_s"] == pytest.approx(0.25, abs=1e-9)
    assert m["max_condition_number"] == pytest.approx(1234.5)
    assert m["time_at_tension_limit_s"] == pytest.approx(0.4, abs=1e-9)
    # cable 4 at its maximum 0.50 .. 0.79 s is the start transient; cable 2 at its minimum 1.20 .. 1.29 s is not
    assert m["time_at_tension_limit_after_1s_s"] == pytest.approx(0.1, abs=1e-9)
    assert set(m) == {key for key, *_ in FIELDS}


def test_tension_limit_tolerance():
    """A tension within 1e-9 N of a limit counts; one 1e-6 N away does not."""
    r = synthetic()
    r.data[CABLE2_AT_MIN, r.columns.index("controller.tension[2]")] = 1.0 + 1e-6
    m = summarize(r, SCENARIO)
    assert m["time_at_tension_limit_s"] == pytest.approx(0.3, abs=1e-9)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("status", ["failed", "interrupted"])
def test_partial_run_summarizes(status):
    """Half the rows, stopped during the move: final errors and the residual sway are undefined, the rest is
    computed over what was recorded; no exception, no warning."""
    m = summarize(partial(synthetic(), N // 2, status), SCENARIO)
    assert m["status"] == status
    assert m["reason"] == "plant: fmi2DoStep returned fmi2Discard"
    assert m["end_time_s"] == pytest.approx(0.99)
    assert m["failure_time_s"] == pytest.approx(1.0)
    assert math.isnan(m["final_position_error_m"]) and math.isnan(m["final_gamma_error_rad"])
    assert math.isnan(m["residual_sway_deg"])
    assert m["max_tracking_error_m"] == pytest.approx(math.sqrt(0.003**2 + 0.002**2), rel=1e-9)
    assert m["saturation_time_s"] == 0.0  # the saturated rows (1.00 .. 1.24 s) were never reached
    assert m["time_at_tension_limit_s"] == pytest.approx(0.3, abs=1e-9)
    text = format_summary(m)
    assert status in text and "n/a" in text


@pytest.mark.filterwarnings("error")
def test_degenerate_runs_summarize():
    r = synthetic()
    empty = Results(np.zeros(0), list(r.columns), np.zeros((0, len(r.columns))), status="failed", reason="boom")
    m = summarize(empty, SCENARIO)
    assert m["status"] == "failed" and all(math.isnan(v) for k, v in m.items() if k not in ("status", "reason"))
    one_row = partial(r, 1)
    m = summarize(one_row, SCENARIO)
    assert m["saturation_time_s"] == 0.0 and math.isnan(m["residual_sway_deg"])
    no_columns = summarize(only(r, []), SCENARIO)
    assert all(math.isnan(no_columns[k]) for k in ("final_position_error_m", "max_tracking_error_m",
                                                    "tension_applied_min_N", "max_tilt_deg", "saturation_time_s"))
    some = summarize(only(r, ["plant.x", "plant.alpha"]), SCENARIO)
    assert math.isnan(some["final_position_error_m"]) and math.isnan(some["beta_min_deg"])
    assert some["alpha_min_deg"] == pytest.approx(-12.0)
    for summary in (m, no_columns, some):
        assert format_summary(summary)


def test_diverged_values_propagate():
    r = synthetic()
    r.data[-5:, r.columns.index("plant.alpha")] = np.inf
    r.data[-3:, r.columns.index("plant.x")] = np.nan
    m = summarize(r, SCENARIO)
    assert m["max_tilt_deg"] == math.inf and m["alpha_max_deg"] == math.inf
    assert math.isnan(m["final_position_error_m"])  # last row not recorded
    assert m["max_tracking_error_m"] == pytest.approx(math.sqrt(0.003**2 + 0.002**2), rel=1e-9)
    assert "inf" in format_summary(m)


def test_row_intervals():
    assert row_intervals(np.array([0.0, 0.1, 0.3]), 9.0) == pytest.approx([0.1, 0.2, 0.2])
    assert row_intervals(np.array([5.0]), 0.25) == pytest.approx([0.25])
    assert row_intervals(np.zeros(0), 1.0).size == 0


def test_format_summary_units_and_alignment():
    text = format_summary(summarize(synthetic(), SCENARIO))
    lines = text.splitlines()
    by_label = {line.split("  ")[0]: line for line in lines}
    assert by_label["final position error"].split()[-2:] == ["2", "mm"]
    assert by_label["rms tracking error"].endswith(" mm")
    assert by_label["applied tension max"].split()[-2:] == ["503", "N"]
    assert by_label["time saturated"].split()[-2:] == ["0.25", "s"]
    assert by_label["residual sway (after move)"].split()[-2:] == ["2", "deg"]
    assert by_label["final gamma error"].split()[-2] == f"{math.degrees(0.01):.4g}"
    assert "failure time" not in text and "reason" not in text  # not shown for a completed run
    # numbers right-aligned in one column: the unit starts at the same place on every line that has one
    ends = {line.rindex(" ") for line in lines if line.split()[-1] in ("mm", "N", "deg", "s")}
    assert len(ends) == 1


# -------------------------------------------------------------------------------------------------- plots

def assert_png(path: Path) -> None:
    assert path.is_file() and path.stat().st_size > 1000
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = matplotlib.image.imread(path)
    assert image.shape[:2] == (540, 960)  # 8 x 4.5 in at 120 dpi
    assert float(np.var(image)) > 0


@pytest.mark.parametrize("noise", [True, False])
def test_plot_run(tmp_path, noise):
    paths = plot_run(synthetic(noise), tmp_path, "synthetic", SCENARIO)
    assert [p.name for p in paths] == ["forces.png", "position.png", "orientation.png", "diagnostics.png"]
    for path in paths:
        assert path.parent == tmp_path
        assert_png(path)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_plot_run_partial_and_degenerate(tmp_path):
    r = synthetic()
    diverged = partial(r, 150)
    diverged.data[-10:, diverged.columns.index("plant.alpha")] = 1e9
    diverged.data[-2:, diverged.columns.index("plant.beta")] = np.inf
    cases = {
        "failed": diverged,
        "empty": Results(np.zeros(0), list(r.columns), np.zeros((0, len(r.columns))), status="failed"),
        "few_columns": only(r, ["plant.x", "plant.alpha", "controller.tension[1]"]),
    }
    for name, results in cases.items():
        paths = plot_run(results, tmp_path / name, name, SCENARIO if name != "few_columns" else None)
        assert len(paths) == 4
        for path in paths:
            assert_png(path)
    # the failure is marked by a pure red vertical line (nothing else in the force plot is pure red)
    assert red_columns(tmp_path / "failed" / "forces.png") >= 1


def red_columns(path: Path) -> int:
    """How many pixel columns are pure red over at least half the image height."""
    image = matplotlib.image.imread(path)
    red = (image[..., 0] > 0.9) & (image[..., 1] < 0.35) & (image[..., 2] < 0.35)
    return int((red.mean(axis=0) > 0.5).sum())


def test_completed_run_has_no_failure_mark(tmp_path):
    (forces, *_) = plot_run(synthetic(), tmp_path, "synthetic", SCENARIO)
    assert red_columns(forces) == 0


def test_plots_module_renders_off_screen():
    """Importing the module selects Agg and does not import pyplot (even with an interactive MPLBACKEND)."""
    code = ("import sys, matplotlib, cdpr_cosim.runs.plots; "
            "assert matplotlib.get_backend().lower() == 'agg', matplotlib.get_backend(); "
            "assert 'matplotlib.pyplot' not in sys.modules")
    env = {**os.environ, "MPLBACKEND": "TkAgg", "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=60)


def test_plot_comparison(tmp_path):
    r = synthetic()
    runs = {"nominal": synthetic(noise=False), "noise": r, "failed": partial(r, 150),
            "interrupted": partial(r, N // 2, "interrupted")}
    paths = plot_comparison(runs, tmp_path / "cmp", stem="cmp")
    assert [p.name for p in paths] == ["cmp_position_error.png", "cmp_tilt.png", "cmp_tensions.png"]
    for path in paths:
        assert_png(path)
    empty = Results(np.zeros(0), [], np.zeros((0, 0)), status="interrupted")
    for path in plot_comparison({"empty": empty, "partial": partial(r, 10)}, tmp_path / "odd"):
        assert_png(path)


@pytest.mark.filterwarnings("error")
def test_a_failed_run_is_summarized_up_to_its_last_meaningful_row():
    """A failed run whose platform tumbled past the Euler angles' singularity (|alpha| >= 90 deg) and then
    blew up: the summary says when it diverged and computes every metric over the rows before, never the
    blown-up values; the end and failure times stay the run's own."""
    r = partial(synthetic(), 180)
    alpha = r.columns.index("plant.alpha")
    r.data[170:, alpha] = np.radians(np.linspace(95.0, 3e145, 10))
    r.data[175, r.columns.index("plant.x")] = np.inf
    m = summarize(r, SCENARIO)
    assert m["diverged_after_s"] == pytest.approx(1.69, abs=1e-12)
    assert m["end_time_s"] == pytest.approx(1.79) and m["failure_time_s"] == pytest.approx(1.80)
    clean = summarize(partial(synthetic(), 170), SCENARIO)
    for key in ("max_tilt_deg", "alpha_max_deg", "max_tracking_error_m", "residual_sway_deg", "saturation_time_s"):
        assert m[key] == clean[key], key
    assert m["max_tilt_deg"] == pytest.approx(12.0, abs=1e-9)
    assert "diverged after (metrics up to)" in format_summary(m)
    # a completed run keeps every row, and its summary has no such line
    done = summarize(synthetic(), SCENARIO)
    assert math.isnan(done["diverged_after_s"]) and "diverged" not in format_summary(done)


def test_a_failed_run_diverged_from_its_first_row_has_no_metrics():
    r = partial(synthetic(), 20)
    r.data[:, r.columns.index("plant.beta")] = np.nan
    m = summarize(r, SCENARIO)
    assert m["diverged_after_s"] == 0.0  # the first row's time, and no metric at all
    assert math.isnan(m["max_tilt_deg"]) and math.isnan(m["max_tracking_error_m"])
    assert m["status"] == "failed" and m["end_time_s"] == pytest.approx(0.19)
