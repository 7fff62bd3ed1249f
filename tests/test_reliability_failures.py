"""Component failures during a run: an FMU answering fmi2Discard, fmi2Error or fmi2Fatal, a NaN or infinite
output, a plant that leaves the room or tilts too far, a singular decoupling matrix, a saturated command.

The master stops (or retries the step, where the scenario's policy says so), records the reason and the time,
keeps every row up to then, writes the files and exits with a distinct status; both engines stop at the same
row with bit-identical data. The failing FMU is tests/fmus/faulty, built by the project's build machinery.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from reliability_cases import faulty_fmu

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.recorder import read_csv
from cdpr_cosim.runs.run import run_scenario, simulate
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.schema import NoiseEntry, Scenario

H = 1e-3
T_FAULT = 0.25
SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
TENSIONS = [f"plant.tension[{i}]" for i in range(1, 5)]


def _both_engines(sc: Scenario):
    """Results of the native and Python engines, which must agree bit for bit."""
    out = {}
    for engine in ("native", "python"):
        res = simulate(replace(sc, engine=engine))
        assert res.info.engine == engine
        out[engine] = res
    native, python = out["native"], out["python"]
    assert (native.status, native.reason, native.failure_time) == (python.status, python.reason, python.failure_time)
    assert native.columns == python.columns
    np.testing.assert_array_equal(native.data, python.data)
    return native


def _rows_end_at_failure(res) -> None:
    assert res.failure_time is not None
    assert res.time[-1] == pytest.approx(res.failure_time, abs=1e-12)
    np.testing.assert_allclose(np.diff(res.time), H, rtol=1e-9)


@pytest.mark.parametrize(("mode", "expected", "t_fail"), [
    ("discard", "trajectory: fmi2DoStep returned fmi2Discard: t = 0.25: injected fault", T_FAULT),
    ("error", "trajectory: fmi2DoStep returned fmi2Error: t = 0.25: injected fault: fmi2Error", T_FAULT),
    ("fatal", "trajectory: fmi2DoStep returned fmi2Fatal: t = 0.25: injected fault: fmi2Fatal", T_FAULT),
    ("get_error", "trajectory: fmi2GetReal returned fmi2Error: t = 0.25: injected fault", T_FAULT - H),
    ("nan", "non-finite output(s) trajectory.x_des, refused downstream: controller: fmi2SetReal", T_FAULT - H),
    ("inf", "non-finite output(s) trajectory.x_des, refused downstream", T_FAULT - H),
])
def test_a_failing_fmu_stops_the_run_with_reason_time_and_rows(mode: str, expected: str, t_fail: float) -> None:
    sc = Scenario(stop_time=0.5, fmus={"trajectory": faulty_fmu(mode, T_FAULT)})
    res = _both_engines(sc)
    assert res.status == "failed" and res.info.stopped_by == "component"
    assert res.reason.startswith(expected), res.reason
    assert res.failure_time == pytest.approx(t_fail, abs=1e-12)
    _rows_end_at_failure(res)
    assert len(res.time) == round(t_fail / H) + 1
    assert np.isfinite(res.data).all()  # the non-finite output itself is never recorded
    healthy = simulate(replace(sc, fmus={}))  # up to the fault the run is the undisturbed one
    np.testing.assert_array_equal(res.data, healthy.data[: len(res.time)])


def test_failed_run_writes_every_file_and_exits_3(tmp_path: Path) -> None:
    scenario = tmp_path / "faulty.toml"
    scenario.write_text(f"[run]\nstop_time = 0.5\n[fmus]\ntrajectory = '{faulty_fmu('error', T_FAULT)}'\n")
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-plots"]) == 3
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "failed" and record["stopped_by"] == "component"
    assert record["failure_time"] == pytest.approx(T_FAULT)
    assert "injected fault: fmi2Error" in record["reason"]
    csv = read_csv(out / "results.csv")
    assert record["rows"] == len(csv.time) == round(T_FAULT / H) + 1
    assert csv.time[-1] == pytest.approx(record["failure_time"])
    assert (out / "summary.txt").read_text().strip()
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name]


# ------------------------------------------------------------------------------------------------ monitors

def _check_monitor_stop(res, key: str) -> None:
    assert res.status == "failed" and res.info.stopped_by == "monitor"
    assert res.reason.startswith(f"{key}: "), res.reason
    _rows_end_at_failure(res)


def test_tilt_monitor_stops_at_the_first_row_past_the_bound() -> None:
    sc = Scenario(stop_time=2.0, tilt_max_deg=20.0, noise=[NoiseEntry(("plant.tension",), 10.0, 0.001, 3)])
    res = _both_engines(sc)
    _check_monitor_stop(res, "limits.tilt_max_deg")
    tilt = np.degrees(np.abs(res.stack(["plant.alpha", "plant.beta"]))).max(axis=1)
    assert tilt[-1] > 20.0 and (tilt[:-1] <= 20.0).all()
    assert 0.0 < res.failure_time < 2.0
    assert f"{tilt[-1]:.6g} deg exceeds 20 deg" in res.reason


def test_room_monitor_stops_a_plant_that_leaves_the_room() -> None:
    """The faulty reference jumps 5 m in x at 0.25 s: the plant follows it through the wall at x = 5 m."""
    sc = Scenario(stop_time=3.0, room_limit=True, fmus={"trajectory": faulty_fmu("offset", T_FAULT, value=5.0)})
    res = _both_engines(sc)
    _check_monitor_stop(res, "limits.room")
    x = res["plant.x"]
    assert x[-1] >= 5.0 and (x[:-1] < 5.0).all()
    assert "plant.x" in res.reason and "outside the room (0..5 m)" in res.reason
    unmonitored = simulate(replace(sc, room_limit=False))  # without the monitor it runs on, outside
    assert unmonitored.status == "completed" and unmonitored["plant.x"].max() > 5.0
    np.testing.assert_array_equal(res.data, unmonitored.data[: len(res.time)])


def test_singular_decoupling_matrix_stops_the_radial_scenario(tmp_path: Path) -> None:
    sc = replace(load_scenario(SCENARIOS / "radial_degenerate.toml"), stop_on_singular=True)
    res = _both_engines(sc)
    _check_monitor_stop(res, "limits.stop_on_singular")
    assert res["controller.singular"][-1] == 1.0 and (res["controller.singular"][:-1] == 0.0).all()
    outcome = run_scenario(sc, tmp_path / "radial", plots=False)
    assert outcome.exit_code == 4
    assert json.loads((tmp_path / "radial" / "run.json").read_text())["stopped_by"] == "monitor"


def test_saturation_monitor_and_the_cli_exit_status_4(tmp_path: Path) -> None:
    scenario = tmp_path / "saturating.toml"
    scenario.write_text("[run]\nstop_time = 6.0\n[controller]\ntension_max = 255.0\n"
                        "[limits]\nstop_on_saturation = true\n")
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-plots"]) == 4
    csv = read_csv(out / "results.csv")
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "failed" and record["reason"].startswith("limits.stop_on_saturation")
    assert csv["controller.saturated"][-1] == 1.0 and (csv["controller.saturated"][:-1] == 0.0).all()
    assert 0.0 < record["failure_time"] < 6.0 and csv.time[-1] == pytest.approx(record["failure_time"])
    assert csv.stack([c.replace("plant", "controller") for c in TENSIONS]).max() == 255.0


def test_monitors_that_never_fire_change_nothing() -> None:
    plain = Scenario(stop_time=1.0, noise=[NoiseEntry(("plant.tension",), 0.001, 0.001, None)])
    watched = replace(plain, tilt_max_deg=45.0, room_limit=True, stop_on_singular=True)
    a = simulate(plain)
    b = _both_engines(watched)
    assert b.status == "completed"
    np.testing.assert_array_equal(a.data, b.data)


# ------------------------------------------------------------------------------------------------ retry

def test_retry_redoes_discarded_steps_with_substeps_from_saved_states() -> None:
    """From 0.25 s the faulty FMU discards every step longer than 0.3 ms: each exchange step is redone from the
    saved states as 4 substeps of 0.25 ms (2 of 0.5 ms are discarded too), recorded on the exchange grid."""
    sc = Scenario(stop_time=0.5, on_discard="retry", min_step=1e-4,
                  fmus={"trajectory": faulty_fmu("discard_large", T_FAULT, max_step=3e-4)})
    res = simulate(sc)
    assert res.status == "completed", res.reason
    assert res.info.engine == "python"  # retrying needs FMU states: the Python engine runs it
    retries = res.info.retries
    assert len(retries) == round((0.5 - T_FAULT) / H)
    assert {r.substeps for r in retries} == {4} and {r.instance for r in retries} == {"trajectory"}
    assert retries[0].time == pytest.approx(T_FAULT)
    np.testing.assert_allclose(res.time, np.arange(501) * H, rtol=0, atol=1e-12)
    healthy = simulate(Scenario(stop_time=0.5, engine="python"))
    k = round(T_FAULT / H)
    np.testing.assert_array_equal(res.data[: k + 1], healthy.data[: k + 1])  # identical up to the first retry
    ref = [c for c in res.columns if c.startswith("trajectory.")]
    np.testing.assert_allclose(res.stack(ref), healthy.stack(ref), rtol=0, atol=1e-12)  # same reference
    # the controller ran at H/4 during the retried steps: the platform's path moves, but by micrometres only
    pos = ["plant.x", "plant.y", "plant.z"]
    deviation = np.abs(res.stack(pos) - healthy.stack(pos)).max()
    assert 0.0 < deviation < 1e-5


def test_retry_gives_up_at_min_step_and_fails_like_stop() -> None:
    sc = Scenario(stop_time=0.5, on_discard="retry", min_step=2.5e-4,
                  fmus={"trajectory": faulty_fmu("discard", T_FAULT)})
    res = simulate(sc)
    assert res.status == "failed" and res.info.stopped_by == "component"
    assert "still discarded with substeps of 0.00025 s; run.min_step = 0.00025 s" in res.reason
    assert res.failure_time == pytest.approx(T_FAULT)
    _rows_end_at_failure(res)
    stop = simulate(replace(sc, on_discard="stop", engine="python"))
    np.testing.assert_array_equal(res.data, stop.data)


def test_retry_policy_without_discards_is_bit_identical_to_the_plain_run() -> None:
    sc = Scenario(stop_time=0.3, algorithm="jacobi", noise=[NoiseEntry(("plant.tension",), 0.001, 0.002, 1)])
    plain = simulate(replace(sc, engine="native"))
    retry = simulate(replace(sc, on_discard="retry"))
    assert retry.info.retries == [] and retry.status == "completed"
    np.testing.assert_array_equal(plain.data, retry.data)


def test_retry_depth_is_bounded_whatever_min_step_says() -> None:
    """min_step = 1e-300 would halve forever: at most 2**20 substeps of an exchange step are tried."""
    sc = Scenario(stop_time=0.3, on_discard="retry", min_step=1e-300,
                  fmus={"trajectory": faulty_fmu("discard", 0.2)})
    res = simulate(sc)
    assert res.status == "failed" and "at most 2**20 substeps" in res.reason
    assert res.failure_time == pytest.approx(0.2)


def test_a_stop_request_is_honoured_while_a_step_is_redone() -> None:
    from cdpr_cosim.system import robot_loop

    sc = Scenario(stop_time=0.3, on_discard="retry", min_step=1e-300,
                  fmus={"trajectory": faulty_fmu("discard", 0.2)})
    cosim = robot_loop.build(sc)
    polls = []
    try:
        cosim.initialize()
        res = cosim.run(progress_every=1000, should_stop=lambda: polls.append(1) or len(polls) > 3)
    finally:
        cosim.close()
    assert res.status == "interrupted" and "while redoing the step at t = 0.2" in res.reason
    assert len(polls) == 4  # polled between substeps, not only between chunks
