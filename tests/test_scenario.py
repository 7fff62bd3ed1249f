"""Scenario files: the shipped ones load, and every kind of bad input is refused with a one-line message
naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, with_overrides
from cdpr_cosim.scenario.validation import ScenarioError

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.mark.parametrize("name", ["paper_nominal", "paper_noise", "radial_degenerate"])
def test_shipped_scenarios_load(name: str) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    assert sc.name == name
    assert sc.stop_time > 0 and sc.step > 0


def test_paper_scenarios_match_the_paper() -> None:
    nominal = load_scenario(SCENARIOS / "paper_nominal.toml")
    assert nominal.start == (1.0, 1.0, 1.0, 0.0) and nominal.end == (2.0, 2.0, 1.5, 0.0)
    assert nominal.duration == 10.0 and nominal.stop_time == 20.0 and nominal.step == 0.001
    assert all(p == (-10.0, -10.0) for p in nominal.poles.values())
    assert (nominal.tension_min, nominal.tension_max) == (1.0, 500.0)
    assert nominal.noise == []
    noisy = load_scenario(SCENARIOS / "paper_noise.toml")
    assert len(noisy.noise) == 1
    assert noisy.noise[0].power == 0.001 and noisy.noise[0].sample_time == 0.001


BAD = [
    ({"runn": {}}, "runn: unknown section"),
    ({"run": {"stpe": 0.001}}, "run.stpe: unknown key"),
    ({"run": {"step": "fast"}}, "run.step: expected a number"),
    ({"run": {"step": 0.0}}, "run.step: must be > 0"),
    ({"run": {"step": -1e-3}}, "run.step: must be > 0"),
    ({"run": {"stop_time": 1.0005, "step": 0.001}}, "not a whole multiple of the step"),
    ({"run": {"algorithm": "newton"}}, "run.algorithm: 'newton' is not one of"),
    ({"run": {"record_every": 0}}, "run.record_every: must be >= 1"),
    ({"run": {"seed": 1.5}}, "run.seed: expected an integer"),
    ({"geometry": {"preset": "triangle"}}, "geometry.preset: 'triangle' is not one of"),
    ({"geometry": {"parameters": {"mas": 3.0}}}, "geometry.parameters.mas: unknown model parameter"),
    ({"geometry": {"parameters": {"mass": -3.0}}}, "geometry.parameters.mass: must be > 0"),
    ({"plant": {"start": [1.0, 1.0]}}, "plant.start: expected a list of 4 numbers"),
    ({"plant": {"start": [7.0, 1.0, 1.0, 0.0]}}, "plant.start: x = 7 m is outside the room"),
    ({"trajectory": {"end": [2.0, 2.0, -1.0, 0.0]}}, "trajectory.end: z = -1 m is outside the room"),
    ({"trajectory": {"duration": 0}}, "trajectory.duration: must be > 0"),
    ({"controller": {"tension_min": 500.0, "tension_max": 1.0}}, "controller.tension_min: 500 N must be below"),
    ({"controller": {"poles": {"x": [-10, -10]}}}, "controller.poles: missing output(s) y, z, gamma"),
    ({"controller": {"poles": [-10.0]}}, "controller.poles: expected a list of 2 numbers"),
    ({"controller": {"model": {"g": "earth"}}}, "controller.model.g: expected a number"),
    ({"fmus": {"plant": "/nonexistent/plant.fmu"}}, "fmus.plant: FMU file /nonexistent/plant.fmu does not exist"),
    ({"fmus": {"observer": "x.fmu"}}, "fmus.observer: unknown key"),
    ({"noise": [{"inputs": "plant.tension", "power": 0.001}]}, "noise[0].sample_time: required"),
    ({"noise": [{"inputs": "plant.tension", "power": 0.001, "sample_time": 0.0015}]}, "whole multiple"),
    ({"noise": [{"inputs": "plant.tension", "power": 0.001, "sample_time": 0.0005}]}, "whole multiple (>= 1)"),
    ({"noise": [{"inputs": "plant.tension", "power": -1.0, "sample_time": 0.001}]}, "noise[0].power: must be >= 0"),
    ({"noise": [{"inputs": "observer.x", "power": 1.0, "sample_time": 0.001}]}, "noise[0].inputs[0]"),
    ({"connection": [{"from": "plant.x"}]}, "connection[0].to: required"),
]


@pytest.mark.parametrize(("data", "expected"), BAD, ids=[b[1][:40] for b in BAD])
def test_bad_scenarios_are_refused_with_file_and_key(data: dict, expected: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "my.toml")
    message = str(info.value)
    assert message.startswith("my.toml: "), message
    assert expected in message, message
    assert "\n" not in message


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="missing.toml: cannot read"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nstep = 1")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load_scenario(bad)


def test_command_line_overrides_are_validated() -> None:
    sc = load_scenario(SCENARIOS / "paper_noise.toml")
    assert with_overrides(sc, step=0.0005).step == 0.0005  # noise Ts = 2 H: fine
    with pytest.raises(ScenarioError, match="--step"):
        with_overrides(sc, step=0.0007)  # 20 s is not a whole multiple of 0.7 ms
    with pytest.raises(ScenarioError, match=r"noise\[0\].sample_time"):
        with_overrides(sc, step=0.002)  # Ts = 1 ms is smaller than H = 2 ms
    with pytest.raises(ScenarioError, match="--seed"):
        with_overrides(sc, seed=-1)


def test_run_stop_time_overrides_a_scenarios_and_replays(tmp_path: Path, capsys) -> None:
    """`run --stop-time T` shortens a scenario without copying it (checked like run.stop_time: a stop time that
    the step does not divide is refused naming the option); the run replays bit for bit."""
    from cdpr_cosim.cli import main

    out = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "paper_noise.toml"), "--stop-time", "0.25", "--out", str(out), "--quiet",
                 "--no-plots"]) == 0
    assert (out / "results.csv").read_text().splitlines()[-1].startswith("0.25,")
    assert main(["replay", str(out / "run.json"), "--out", str(tmp_path / "again")]) == 0
    assert main(["run", str(SCENARIOS / "paper_noise.toml"), "--stop-time", "0.2505", "--out", str(tmp_path / "x"),
                 "--quiet"]) == 2
    assert "(with --stop-time)" in capsys.readouterr().err
