"""The generalized controller (fmus/robot_controller/, docs/robots.md) closing the loop on each library robot
with n != 4 cables: scenarios/robot_*.toml move it between its set points; the 8-cable robot's commanded
tensions stay inside their limits and it tracks the full pose; an infeasible tension distribution is reported."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim import cli
from cdpr_cosim.fmu.robot_controller import controller_outputs
from cdpr_cosim.runs.results_io import read_run
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.robot import load_robot

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ["robot_suspended_3", "robot_robocrane_6", "robot_cogiro_8"]
POSE = ("x", "y", "z", "alpha", "beta", "gamma")


def _run(tmp_path: Path, scenario: Path, *extra: str) -> tuple[dict, object]:
    out = tmp_path / scenario.stem
    code = cli.main(["run", str(scenario), "--out", str(out), "--quiet", "--no-plots", "--no-report", *extra])
    record, results = read_run(out)
    return {"code": code, "record": record}, results


@pytest.mark.parametrize("name", SCENARIOS)
def test_each_library_robot_moves_between_its_set_points(tmp_path: Path, name: str) -> None:
    scenario = ROOT / "scenarios" / f"{name}.toml"
    sc = load_scenario(scenario)
    robot = load_robot(sc.robot_file)
    assert robot.ncables != 4 and tuple(sc.start) != tuple(sc.end)
    info, results = _run(tmp_path, scenario)
    assert info["code"] == 0 and results.status == "completed"
    n = robot.ncables
    commanded = results.stack([f"controller.tension[{i}]" for i in range(1, n + 1)])
    assert commanded.shape[1] == n and f"controller.tension[{n + 1}]" not in results
    assert np.all(commanded >= robot.geometry.tension_min) and np.all(commanded <= robot.geometry.tension_max)
    assert not np.any(results["controller.saturated"])
    # the tracked outputs reach the end set point (x, y, z, gamma; alpha = beta = 0 held for 6+ cables)
    target = {"x": sc.end[0], "y": sc.end[1], "z": sc.end[2], "alpha": 0.0, "beta": 0.0, "gamma": sc.end[3]}
    for out in controller_outputs(n):
        assert abs(results[f"plant.{out}"][-1] - target[out]) < 1e-6, out
    moved = np.linalg.norm(results.stack(["plant.x", "plant.y", "plant.z"])[-1] - np.array(sc.start[:3]))
    assert moved > 0.3


def test_the_eight_cable_robot_tracks_the_full_pose_within_its_tension_limits(tmp_path: Path) -> None:
    scenario = ROOT / "scenarios" / "robot_cogiro_8.toml"
    _, results = _run(tmp_path, scenario)
    assert not np.any(results["controller.infeasible"])
    for out in POSE:  # every coordinate tracked along the whole path, not only at the end
        if out in ("alpha", "beta"):
            error = np.abs(results[f"plant.{out}"])
        else:
            error = np.abs(results[f"plant.{out}"] - results[f"trajectory.{out}_des"])
        assert np.max(error) < 1e-4, out
    tensions = results.stack([f"controller.tension[{i}]" for i in range(1, 9)])
    assert np.ptp(tensions, axis=0).max() > 50.0  # the distribution changes along the path (not a vacuous test)


def test_an_infeasible_tension_distribution_is_reported(tmp_path: Path) -> None:
    text = (ROOT / "scenarios" / "robot_cogiro_8.toml").read_text().replace('"../robots/', f'"{ROOT}/robots/')
    scenario = tmp_path / "tight.toml"
    scenario.write_text(text + "\n[controller]\ntension_max = 420.0\n")  # the end needs about 500 N
    info, results = _run(tmp_path, scenario)
    assert info["code"] == 0
    infeasible = np.asarray(results["controller.infeasible"], dtype=bool)
    assert infeasible.any() and not infeasible[0]
    tensions = results.stack([f"controller.tension[{i}]" for i in range(1, 9)])
    assert tensions.max() <= 420.0 and np.all(np.asarray(results["controller.saturated"])[infeasible])
    log = " ".join(str(entry) for entry in info["record"].get("log", []))
    assert "no tension distribution" in log


def test_a_step_sweep_runs_for_a_robot_file_and_refuses_the_four_cable_reference(tmp_path: Path) -> None:
    from cdpr_cosim.studies.study import StudyError, load_study
    from cdpr_cosim.studies.sweep import run_sweep

    study = tmp_path / "sweep.toml"
    body = (f'[study]\nname = "robot_sweep"\nscenario = "{ROOT}/scenarios/robot_robocrane_6.toml"\n'
            'reference = "{ref}"\n[steps]\nvalues = [0.001, 0.005]\nalgorithms = ["gauss-seidel"]\n'
            '[stability]\nboundary = false\n[plots]\nenabled = false\n')
    study.write_text(body.replace("{ref}", "continuous"))
    with pytest.raises(StudyError, match="4-cable robot"):
        load_study(study)
    study.write_text(body.replace("{ref}", "finest"))
    run_sweep(load_study(study), tmp_path / "out", progress=False)
    with open(tmp_path / "out" / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(float(r["step"]) for r in rows) == [0.001, 0.005]
    assert all(r["status"] == "completed" for r in rows), rows
