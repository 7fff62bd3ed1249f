"""The ``bonds`` and ``energy`` verbs: the power bonds the FMUs' units give (the winch system's eight, the rigid
loop's none), and a run's energy budget as a user reads it (a table, JSON, one-line refusals)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.runs.run import run_scenario
from cdpr_cosim.scenario.parse import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def test_the_bonds_of_the_winch_system_and_of_the_rigid_loop(capsys: pytest.CaptureFixture) -> None:
    assert main(["bonds", str(SCENARIOS / "winch_damped.toml")]) == 0
    out = capsys.readouterr().out
    assert "8 power bond(s)" in out
    for i in range(1, 5):
        assert (f"plant.tension[{i}] -> winch{i}.tension [N]  <->  winch{i}.rest_length_rate -> "
                f"plant.rest_length_rate[{i}] [m/s]") in out
        assert f"drive{i}.motor_torque -> winch{i}.motor_torque [N.m]" in out
    assert "plant.tension[1] -> drive1.tension" not in out  # a load cell's reading goes one way only
    assert main(["bonds", str(SCENARIOS / "paper_nominal.toml")]) == 0
    assert "0 power bond(s)" in capsys.readouterr().out


@pytest.fixture(scope="module")
def winch_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("winch") / "run"
    run_scenario(replace(load_scenario(SCENARIOS / "winch_damped.toml"), stop_time=10.0), out, plots=False)
    return out


def test_the_energy_budget_of_a_run(winch_run: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["energy", str(winch_run), "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert b["end_s"] == 10.0 and b["motor_work"] > 150.0
    assert b["platform_energy_change"] == pytest.approx(30.0 * 9.81 * 0.5, rel=1e-4)
    assert 0.0 < b["residual_relative"] < 5e-4
    assert main(["energy", str(winch_run)]) == 0
    text = capsys.readouterr().out
    assert "motor work (the winches' motors)" in text and "residual / motor work" in text


def test_energy_refuses_what_has_no_budget(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rigid = tmp_path / "rigid"
    run_scenario(replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=0.1), rigid, plots=False)
    for target in (rigid, tmp_path / "nowhere"):
        assert main(["energy", str(target)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("cdpr-cosim: error: ") and "\n" not in err and "Traceback" not in err
