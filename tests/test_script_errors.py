"""The scripts a user runs with ``python -m`` or ``python benchmarks/...`` refuse a bad input as the command line
does: one line naming the file, status 2, no traceback (cdpr_cosim.errors.run_command)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cdpr_cosim.errors import UserError, run_command

ROOT = Path(__file__).resolve().parent.parent


def test_run_command_turns_a_user_error_into_one_line(capsys: pytest.CaptureFixture) -> None:
    def bad() -> int:
        raise UserError("f.toml: run.step: not a number\n  (second line)")

    assert run_command(bad, "prog") == 2
    assert capsys.readouterr().err == "prog: error: f.toml: run.step: not a number (second line)\n"
    assert run_command(lambda: 3, "prog") == 3 and run_command(lambda: None, "prog") == 0

    def interrupted() -> None:
        raise KeyboardInterrupt

    assert run_command(interrupted, "prog") == 130
    assert capsys.readouterr().err == "prog: interrupted\n"

    def defect() -> None:
        raise ZeroDivisionError("a defect is not hidden")

    with pytest.raises(ZeroDivisionError):
        run_command(defect, "prog")


@pytest.mark.parametrize("argv", [
    ["-m", "cdpr_cosim.studies.step_control_study", "{missing}", "--out", "{tmp}/out"],
    ["-m", "benchmarks.sensing_study", "{missing}"],
    ["-m", "cdpr_cosim.studies.multirate", "{missing}"],
    ["-m", "cdpr_cosim.analysis.recovery", "{missing}", "{tmp}"],
    ["benchmarks/census.py", "--scenario", "{missing}", "--seeds", "2", "--small", "2", "--old-runs", "1"],
])
def test_a_missing_scenario_is_one_line_and_status_2(tmp_path: Path, argv: list[str]) -> None:
    missing = tmp_path / "no_such_scenario.toml"
    args = [a.format(missing=missing, tmp=tmp_path) for a in argv]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(missing) in err and "cannot read the scenario file" in err, err


@pytest.mark.parametrize("override, says", [("estimator.bogus=1", "not a parameter of cdpr_estimator"),
                                             ("estimator.encoder_latency=21", "estimator.encoder_latency"),
                                             ("estimator.latency", "expected sensors.KEY=NUMBER")])
def test_sensing_study_refuses_a_bad_override(override: str, says: str) -> None:
    """``--set`` is checked as the scenario's own [sensing] would be, before anything runs."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "benchmarks.sensing_study", "--seeds", "1", "--set", override],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err and says in err, err
