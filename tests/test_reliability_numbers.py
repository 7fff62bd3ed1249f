"""Tiny and huge numbers on the newer verbs: one set of bounds where the number enters, and no overflow
where a growth per second is computed. Each was a traceback before."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from cdpr_cosim.analysis.modes import growth_per_second
from cdpr_cosim.cli import main
from cdpr_cosim.runs.run import run_scenario
from cdpr_cosim.scenario.parse import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def test_growth_per_second_is_inf_where_it_overflows() -> None:
    assert growth_per_second(1.0 + 1e-6, 1e-9) == math.inf
    assert growth_per_second(0.5, 1e-9) == 0.0
    assert growth_per_second(1.01, 0.01) == pytest.approx(1.01 ** 100)


@pytest.mark.parametrize("argv", [
    ["stability", str(SCENARIOS / "paper_nominal.toml"), "--step", "1e-300"],
    ["closed-loop-modes", "2", "2", "1.5", "0", "--step", "1e-300"],
])
def test_a_step_below_the_scenarios_bound_is_refused(argv: list[str], capsys: pytest.CaptureFixture) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--step: must be >= 1e-09" in err and "Traceback" not in err


def test_an_animation_of_too_many_frames_is_refused_before_any_is_laid_out(tmp_path: Path,
                                                                            capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "run"
    run_scenario(replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=0.2), run, plots=False)
    assert main(["animate", str(run), "--speed", "1e-300", "--out", str(tmp_path / "a.gif")]) == 2
    err = capsys.readouterr().err
    assert "frames would be drawn (more than 20000)" in err and "Traceback" not in err
    assert not (tmp_path / "a.gif").exists()
