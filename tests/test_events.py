"""Scenario events (cdpr_cosim.cosim.events): exact times and the same rows in both engines, the row of a
condition, the semantics of each action against what the consumer got, stop, events.csv / run.json / replay,
and a bad event refused with one line naming it (exit 2)."""

from __future__ import annotations

import copy
import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import parse_scenario, scenario_to_dict
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

ROOT = Path(__file__).resolve().parents[1]
STOP = 3.0
H = 0.001


def _data(events: list[dict], stop_time: float = STOP, **run) -> dict:
    data = tomllib.loads((ROOT / "scenarios" / "paper_nominal.toml").read_text())
    data["run"].update({"stop_time": stop_time, **run})
    data["trajectory"]["duration"] = 2.0
    if events:
        data["event"] = copy.deepcopy(events)
    return data


def _scenario(events: list[dict], **run):
    sc = parse_scenario(_data(events, **run), "ev.toml")
    sc.source = Path("ev.toml")
    return sc


def _run(events: list[dict], engine: str = "native", **run):
    return simulate(_scenario(events, engine=engine, **run))


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64)


ALL_ACTIONS = [
    {"at": 0.5, "set": {"plant.mass": 40.0}},
    {"at": 0.8, "freeze": "plant.x", "duration": 0.25},
    {"at": 1.0, "bias": {"plant.y": 0.002}},
    {"at": 1.2, "drift": {"plant.z": -0.01}},
    {"when": "plant.vx > 0.4", "break_cable": 2},
    {"when": "plant.tension[3] > 1e9", "stop": True},  # never holds: armed to the end
]


@pytest.fixture(scope="module")
def both_engines():
    return {engine: _run(ALL_ACTIONS, engine) for engine in ("native", "python")}


def test_every_action_gives_the_same_rows_and_events_in_both_engines(both_engines):
    native, python = both_engines["native"], both_engines["python"]
    assert native.info.engine == "native" and python.info.engine == "python"
    assert native.status == python.status == "completed"
    assert native.columns == python.columns
    assert np.array_equal(_bits(native.data), _bits(python.data))
    assert native.info.events == python.info.events
    steps = {e["index"]: e["step"] for e in native.info.events}
    assert sorted(steps) == [1, 2, 3, 4, 5]  # 6 never holds
    assert [steps[i] for i in (1, 2, 3, 4)] == [500, 800, 1000, 1200]
    assert [e["step"] for e in native.info.events] == sorted(steps.values())  # logged as they fired
    assert all(e["time"] == e["step"] * H for e in native.info.events)


def test_conditions_on_outputs_are_checked_in_c_by_the_native_engine_with_the_same_result(monkeypatch):
    """The native engine checks conditions on Real outputs in C after recording each row and stops at the step
    where one holds; the Python engine steps one by one: the same rows and events."""
    from cdpr_cosim.cosim.native import NativeEngine

    calls = []
    run = NativeEngine.run
    monkeypatch.setattr(NativeEngine, "run", lambda self, k0, k1: (calls.append((k0, k1)), run(self, k0, k1))[1])
    events = [{"when": "plant.vx > 0.4", "break_cable": 2}, {"when": "plant.vz > 0.05", "set": {"plant.mass": 33.0}},
              {"when": "plant.z < 0.5", "stop": True}]
    native, python = _run(events, "native"), _run(events, "python")
    assert np.array_equal(_bits(native.data), _bits(python.data)) and native.info.events == python.info.events
    assert len(native.info.events) == 2 and native.status == "completed"
    assert len(calls) <= 3000 // 30 + 2  # chunks of 30 steps (split where a condition held), not single steps
    assert [k for _, k in calls if k in {e["step"] for e in native.info.events}]  # it stopped at the events


def test_a_time_event_at_step_k_leaves_rows_0_to_k_as_the_run_without_it():
    k = 1234
    plain = _run([])
    broken = _run([{"at": k * H, "break_cable": 3}])
    heavier = _run([{"at": k * H, "set": {"plant.mass": 50.0}}])
    for res in (broken, heavier):
        assert res.info.events[0]["step"] == k
        assert np.array_equal(_bits(res.data[:k + 1]), _bits(plain.data[:k + 1]))  # row k: before the action
        assert not np.array_equal(res.data[k + 1], plain.data[k + 1])  # it acts over the step from t_k


def test_a_condition_fires_once_at_the_first_row_where_it_holds(both_engines):
    res = both_engines["native"]
    event = next(e for e in res.info.events if e["index"] == 5)
    k = event["step"]
    vx = res["plant.vx"]
    assert vx[k] > 0.4 and not (vx[:k] > 0.4).any()
    assert event["time"] == res.time[k]
    assert len([e for e in res.info.events if e["index"] == 5]) == 1  # once, though it holds on after


def test_freeze_bias_and_drift_are_what_the_consumer_got(both_engines):
    res = both_engines["python"]
    k0, k1 = 800, 1050  # freeze at 0.8 s for 0.25 s
    seen, source = res["controller.x"], res["plant.x"]
    assert np.all(seen[k0:k1] == source[k0]) and np.ptp(source[k0:k1]) > 0
    assert np.array_equal(seen[k1:], source[k1:]) and np.array_equal(seen[:k0], source[:k0])
    y_seen, y = res["controller.y"], res["plant.y"]
    assert np.array_equal(y_seen[1000:], y[1000:] + 0.002) and np.array_equal(y_seen[:1000], y[:1000])
    z_seen, z = res["controller.z"], res["plant.z"]
    ramp = -0.01 * (np.arange(len(z) - 1200) * H)
    assert np.array_equal(z_seen[1200:], z[1200:] + ramp)
    earlier = [ALL_ACTIONS[e["index"] - 1] for e in res.info.events if e["step"] < k0]
    before = _run(earlier, "python")  # the events that fired before the freeze, without it
    # the controller acted on the frozen x: the platform's path differs from the step after the freeze
    assert np.array_equal(res["plant.x"][:k0 + 1], before["plant.x"][:k0 + 1])
    assert res["plant.x"][k0 + 2] != before["plant.x"][k0 + 2]


def test_the_first_rows_keep_a_frozen_input(both_engines):
    """Results.head (a failed run's summary stops at its last meaningful row with it) keeps what a frozen
    connection held: its columns are the whole table's first rows."""
    for res in both_engines.values():
        head = res.head(1000)
        assert np.array_equal(head["controller.x"], res["controller.x"][:1000])
        assert np.array_equal(head.data, res.data[:1000], equal_nan=True)


def test_two_cables_broken_one_after_the_other_in_an_fmi3_plant_as_in_fmi2():
    """FMI 3.0 sets the array cable_broken whole: the second break must keep the first (the event reads the
    other elements first); the FMI 3.0 plant gives the FMI 2.0 plant's rows."""
    from cdpr_cosim.fmu.build import fmu_path

    events = [{"at": 1.0, "break_cable": 2}, {"at": 1.2, "break_cable": 4}]
    fmi2 = _run(events)
    data = _data(events)
    data["fmus"] = {"plant": str(fmu_path("cdpr_plant", fmi_version="3.0"))}
    sc = parse_scenario(data, "ev.toml")
    fmi3 = simulate(sc)
    assert fmi2.columns == fmi3.columns and np.array_equal(_bits(fmi2.data), _bits(fmi3.data))
    assert not np.array_equal(fmi2.data, _run(events[1:]).data)  # the first break still acts after the second


def test_a_census_session_with_events_runs_each_seed_as_a_fresh_run():
    """A census keeps its compiled plan and reseeds it; a plan with events is rebuilt instead (its
    overrides write its arrays), and a second run of one co-simulation starts without the first one's events."""
    from cdpr_cosim.scenario.parse import with_overrides
    from cdpr_cosim.studies.census_runner import CensusSession

    data = tomllib.loads((ROOT / "scenarios" / "paper_noise.toml").read_text())
    data["run"]["stop_time"] = 1.5
    data["event"] = [{"at": 0.3, "freeze": "plant.x"}, {"at": 0.5, "bias": {"plant.y": 0.001}},
                     {"when": "plant.vx > 0.01", "break_cable": 2}]
    sc = parse_scenario(data, "ev.toml")
    session = CensusSession(sc)
    try:
        for seed in (3, 0, 3):
            reused = session.run(seed)
            fresh = simulate(with_overrides(sc, seed=seed))
            assert reused.info.events == fresh.info.events and len(fresh.info.events) == 3
            assert np.array_equal(_bits(reused.data), _bits(fresh.data)), seed
    finally:
        session.close()


def test_the_summary_counts_a_broken_cable_as_applying_nothing():
    from cdpr_cosim.runs.metrics import summarize

    sc = _scenario([{"at": 1.0, "break_cable": 3}])
    res = simulate(sc)
    assert res["plant.tension[3]"][1000:].min() >= 1.0  # still commanded
    assert summarize(res, sc)["tension_applied_min_N"] == 0.0
    assert summarize(_run([]), _scenario([]))["tension_applied_min_N"] >= 1.0  # the command's floor


def test_an_ssp_export_of_a_scenario_with_events_is_refused(tmp_path: Path):
    from cdpr_cosim.fmu.export import ExportError
    from cdpr_cosim.ssp.write import export_ssp

    with pytest.raises(ExportError, match=r"ev.toml: \[\[event\]\] 1: an SSP package cannot carry"):
        export_ssp(_scenario([{"at": 1.0, "break_cable": 3}]), tmp_path / "x.ssp")


def test_stop_ends_the_run_at_its_step_with_the_rows_kept():
    res = _run([{"when": "plant.x > 1.1", "stop": True}])
    k = res.info.events[0]["step"]
    assert res.status == "completed" and "stopped by [[event]] 1" in res.reason
    assert len(res.time) == k + 1 and res["plant.x"][k] > 1.1 >= res["plant.x"][k - 1]
    assert res.info.steps_done == k
    x0, x1 = res["plant.x"][k - 1], res["plant.x"][k]
    crossing = res.info.events[0]["crossing"]  # the straight line through rows k-1 and k, at 1.1
    assert res.time[k - 1] < crossing <= res.time[k]
    assert crossing == pytest.approx(res.time[k - 1] + H * (1.1 - x0) / (x1 - x0), abs=1e-15)
    assert _run([{"at": 1.0, "stop": True}]).info.events[0]["crossing"] is None  # a time event has none


def _scenario_file(path: Path, events: str) -> Path:
    """paper_nominal.toml, 3 s with a 2 s move, and the given [[event]] tables (TOML text)."""
    text = (ROOT / "scenarios" / "paper_nominal.toml").read_text()
    text = text.replace("stop_time = 20.0", f"stop_time = {STOP}").replace("duration = 10.0", "duration = 2.0")
    path.write_text(text + "\n" + events)
    return path


def test_events_csv_run_json_and_a_bit_identical_replay(tmp_path: Path):
    path = _scenario_file(tmp_path / "ev.toml", '[[event]]\nname = "snap"\nat = 1.0\nbreak_cable = 3\n\n'
                          '[[event]]\nwhen = "plant.beta > 0.35"\nstop = true\n')
    assert main(["run", str(path), "--out", str(tmp_path / "run"), "--quiet", "--no-plots"]) == 0
    rows = list(csv.DictReader((tmp_path / "run" / "events.csv").open()))
    assert [(r["time"], r["step"], r["index"], r["name"], r["crossing"]) for r in rows][0] == (
        "1.0", "1000", "1", "snap", "")
    assert float(rows[1]["time"]) - H < float(rows[1]["crossing"]) <= float(rows[1]["time"])
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["events"][0]["action"] == "break_cable 3"
    assert record["scenario"]["effective"]["event"][0] == {"name": "snap", "at": 1.0, "break_cable": 3}
    assert main(["replay", str(tmp_path / "run" / "run.json"), "--out", str(tmp_path / "replay")]) == 0


def test_the_scenario_round_trips_with_its_events():
    sc = parse_scenario(_data(ALL_ACTIONS), "ev.toml")
    again = parse_scenario(scenario_to_dict(sc), "ev.toml")
    assert again.events == sc.events


@pytest.mark.parametrize(("event", "message"), [
    ({"at": 1.0, "set": {"plant.nonsense": 1.0}}, r"\[\[event\]\] 1: plant.nonsense: plant .* has no variable"),
    ({"at": 1.0, "set": {"robot.mass": 1.0}}, r"\[\[event\]\] 1: set: 'robot.mass': no instance 'robot'"),
    ({"when": "plant.z << 1", "stop": True}, r"\[\[event\]\] 1: when: condition .* is not"),
    ({"when": "plant.z < one", "stop": True}, r"\[\[event\]\] 1: when: .* is not a number"),
    ({"when": "plant.zz < 1", "stop": True}, r"\[\[event\]\] 1: plant.zz: plant .* has no variable 'zz'"),
    ({"at": 3.0, "stop": True}, r"\[\[event\]\] 1: at = 3.0 s is not within the run"),
    ({"at": -1.0, "stop": True}, r"\[\[event\]\] 1: at = -1.0 s is not within the run"),
    ({"at": 1.0005, "stop": True}, r"\[\[event\]\] 1: at = 1.0005 s is not a whole multiple of the step"),
    ({"at": 1.0, "break_cable": 5}, r"\[\[event\]\] 1: break_cable: 5 is not a cable of the robot: .* 1..4"),
    ({"at": 1.0, "break_cable": 0}, r"\[\[event\]\] 1: break_cable: 0 is not a cable"),
    ({"at": 1.0, "set": {"plant.anchor[1].x": 0.5}}, r"\[\[event\]\] 1: set plant.anchor\[1\].x: a fixed parameter"),
    ({"at": 1.0, "set": {"plant.tension[1]": 5.0}}, r"\[\[event\]\] 1: set plant.tension\[1\]: that input is fed"),
    ({"at": 1.0, "set": {"plant.mass": -1.0}}, r"\[\[event\]\] 1: set plant.mass = -1.0: outside its range \[0"),
    ({"at": 1.0, "freeze": "controller.x"}, r"\[\[event\]\] 1: controller.x is not an output that feeds"),
    ({"at": 1.0, "freeze": "plant.x", "duration": 0.0005}, r"\[\[event\]\] 1: duration: 0.0005 s is not a whole"),
    ({"at": 1.0}, r"\[\[event\]\] 1: no action"),
    ({"at": 1.0, "when": "plant.z < 1", "stop": True}, r"\[\[event\]\] 1: give exactly one trigger"),
    ({"at": 1.0, "kick": True}, r"\[\[event\]\] 1: unknown key 'kick'"),
])
def test_a_bad_event_is_one_line_naming_it(event, message):
    with pytest.raises(ScenarioError, match=r"^ev.toml: " + message) as info:
        robot_loop.build(_scenario([event])).close()
    assert "\n" not in str(info.value)


def test_a_parameter_set_on_a_model_exchange_plant_is_refused():
    data = _data([{"at": 1.0, "break_cable": 1}])
    data["plant"]["interface"] = "model-exchange"
    data["run"]["engine"] = "python"
    sc = parse_scenario(data, "ev.toml")
    sc.source = Path("ev.toml")
    with pytest.raises(ScenarioError, match=r"^ev.toml: \[\[event\]\] 1: set plant.cable_broken\[1\]: a Model "
                                            "Exchange instance"):
        robot_loop.build(sc).close()


def test_events_are_numbered_from_1_in_file_order():
    good = {"at": 0.5, "set": {"plant.mass": 36.0}}
    with pytest.raises(ScenarioError, match=r"^ev.toml: \[\[event\]\] 3: plant.nonsense"):
        robot_loop.build(_scenario([good, good, {"at": 1.0, "set": {"plant.nonsense": 1}}])).close()


def test_a_bad_event_is_exit_2_on_the_command_line(tmp_path: Path, capsys):
    path = _scenario_file(tmp_path / "bad.toml", '[[event]]\nat = 1.0\nset = { "plant.g" = 9.0 }\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[[event]] 1: set plant.g: a fixed parameter" in err[0]
