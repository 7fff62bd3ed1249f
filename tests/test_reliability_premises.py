"""The identification family: one rule for the couplings the on-line identification accepts, checked
where every co-simulation is assembled (cdpr_cosim.cosim.premises), whichever way the run was described."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

ROOT = Path(__file__).resolve().parent.parent
IDENTIFY = ROOT / "scenarios" / "identify_wrong_model.toml"


def _one_line_refusal(capsys, argv: list[str], *words: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0], err[0]
    return err[0]


def test_identification_under_input_extrapolation_is_refused(tmp_path, capsys):
    text = IDENTIFY.read_text().replace('algorithm = "gauss-seidel"', 'algorithm = "gauss-seidel"\n'
                                        'extrapolation = "linear"')
    path = tmp_path / "identify_linear.toml"
    path.write_text(text)
    _one_line_refusal(capsys, ["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"],
                      str(path), "controller.identify_count = 4", "is extrapolated")
    assert not (tmp_path / "out").exists()


def test_identification_under_jacobi_is_refused_however_the_scenario_was_changed():
    """The scenario file's own check is not the only one: a scenario changed after it was read (as the API
    allows) meets the same rule when its co-simulation is built."""
    sc = dataclasses.replace(load_scenario(IDENTIFY), algorithm="jacobi")
    with pytest.raises(ScenarioError, match=r"identify_count = 4 \(on-line identification\) needs algorithm "
                                            r"\"gauss-seidel\""):
        robot_loop.build(sc)


def test_identification_in_an_ssp_package_is_refused_under_jacobi_and_runs_under_gauss_seidel(tmp_path, capsys):
    """`export ssp` of an identifying scenario says what the package needs; `run PACKAGE.ssp` (jacobi by
    default) refuses it in one line, and runs it with --algorithm gauss-seidel."""
    package = tmp_path / "identify.ssp"
    assert main(["export", "ssp", "--scenario", str(IDENTIFY), "--out", str(package)]) == 0
    assert "the on-line identification needs Gauss-Seidel coupling" in capsys.readouterr().err
    _one_line_refusal(capsys, ["run", str(package), "--out", str(tmp_path / "jacobi"), "--quiet", "--no-plots"],
                      str(package), "identify_count = 4", "needs algorithm \"gauss-seidel\"")
    assert not (tmp_path / "jacobi").exists()
    assert main(["run", str(package), "--algorithm", "gauss-seidel", "--stop-time", "0.05",
                 "--out", str(tmp_path / "gs"), "--quiet", "--no-plots"]) == 0


def test_the_identifying_scenario_still_runs_as_it_did(tmp_path):
    """Gauss-Seidel with held inputs: accepted, as before."""
    sc = dataclasses.replace(load_scenario(IDENTIFY), stop_time=0.01)
    cosim = robot_loop.build(sc)
    cosim.close()
