"""The robot as it is built, as one co-simulation: robots/paper_elastic.toml's elastic-cable plant, one drive and
one winch per cable (cdpr_cosim.system.drivetrain), closed by the paper's or the sway-damping law: the system
it describes, a hold that stays put, the paper's move through the drives, both engines alike, and the energy
budget of the whole loop (motor work against friction, the platform's energy, the cables' strain and
damping), whose residual is the coupling's and shrinks with the exchange step."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis.energy_budget import budget
from cdpr_cosim.model.dynamics import cable_lengths
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="module")
def damped():
    return load_scenario(SCENARIOS / "winch_damped.toml")


def _completed(sc):
    results = simulate(sc)
    assert results.status == "completed", results.reason
    return results


def _last(results, names: list[str]) -> np.ndarray:
    return np.array([results[name][-1] for name in names])


def test_the_system_of_an_elastic_robot(damped) -> None:
    system = robot_loop.resolve(damped)
    desc = robot_loop.describe(damped, system)
    assert desc.order == ["plant", "trajectory", "controller", "drive1", "drive2", "drive3", "drive4", "winch1",
                          "winch2", "winch3", "winch4"]
    assert desc.instance("plant").fmu.name.startswith("cdpr_plant_elastic")
    eq, geometry = system.equilibrium, system.plant_geometry
    L = cable_lengths(geometry, np.asarray(eq.pose))
    plant = desc.instance("plant").parameters
    for i in range(4):
        ea = damped.robot.drivetrain.stiffness[i]
        l0 = plant[f"rest_length[{i + 1}]"]
        # the rest length pulls T_i (L - l0 is 1e-4 of L: rounding grows by that much)
        assert ea * (L[i] - l0) / l0 == pytest.approx(eq.tensions[i], rel=1e-10)
        winch = desc.instance(f"winch{i + 1}").parameters
        assert winch["rest_length_start"] == l0 and winch["tension"] == eq.tensions[i]
        assert winch["motor_torque"] == pytest.approx(0.05 * eq.tensions[i] / 10.0, rel=1e-15)
        assert desc.instance(f"drive{i + 1}").parameters["inertia"] == pytest.approx(0.011, rel=1e-15)
    assert len(desc.links) == 8 * 4


def test_a_scenario_connection_replaces_a_drivetrain_link(tmp_path: Path) -> None:
    text = (SCENARIOS / "winch_damped.toml").read_text().replace("../robots/", f"{ROOT}/robots/")
    text += '\n[[connection]]\nfrom = "drive2.motor_torque"\nto = "winch1.motor_torque"\n'
    (tmp_path / "s.toml").write_text(text)
    desc = robot_loop.describe(load_scenario(tmp_path / "s.toml"))
    feeding = [(link.src, link.src_var) for link in desc.links
               if (link.dst, link.dst_var) == ("winch1", "motor_torque")]
    assert feeding == [("drive2", "motor_torque")]


def test_drivetrain_instance_names_are_taken_and_known(tmp_path: Path) -> None:
    base = (SCENARIOS / "winch_damped.toml").read_text().replace("../robots/", f"{ROOT}/robots/")
    (tmp_path / "a.toml").write_text(base + '\n[[instance]]\nname = "winch1"\nkind = "winch"\n')
    with pytest.raises(ScenarioError, match=r"instance\[0\]\.name: the instance name 'winch1' is taken"):
        load_scenario(tmp_path / "a.toml")
    (tmp_path / "b.toml").write_text(base + '\n[[noise]]\ninputs = "drive9.tension"\npower = 1.0\n'
                                     'sample_time = 0.001\n')
    with pytest.raises(ScenarioError, match=r"noise\[0\]\.inputs\[0\]: 'drive9.tension' is not"):
        load_scenario(tmp_path / "b.toml")


def test_the_elastic_robot_holds_still_where_it_starts(damped) -> None:
    """Every start value follows from the start equilibrium: holding the start point, nothing moves."""
    sc = replace(damped, end=damped.start, stop_time=1.0)
    results = _completed(sc)
    drift = np.abs(results.stack(["plant.x", "plant.y", "plant.z"]) - np.array(sc.start[:3])).max()
    assert drift < 1e-9  # m
    speeds = np.abs(results.stack([f"winch{i}.drum_speed" for i in range(1, 5)])).max()
    assert speeds < 1e-6  # rad/s


@pytest.mark.parametrize("name", ["winch_damped", "winch_paper"])
def test_the_papers_move_through_winches_and_elastic_cables(name: str) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    results = _completed(sc)
    error = np.linalg.norm(_last(results, ["plant.x", "plant.y", "plant.z"]) - np.array(sc.end[:3]))
    assert error < 1e-3  # m
    tensions = results.stack([f"plant.tension[{i}]" for i in range(1, 5)])
    assert tensions.min() >= 1.0 and tensions.max() <= 500.0
    torques = results.stack([f"winch{i}.applied_torque" for i in range(1, 5)])
    assert np.abs(torques).max() < 3.8 and not results.stack([f"winch{i}.saturated" for i in range(1, 5)]).any()
    if name == "winch_damped":  # the sway over the last 5 s of the hold
        hold = results.time >= sc.stop_time - 5.0
        sway = max(np.ptp(results["plant.alpha"][hold]), np.ptp(results["plant.beta"][hold])) / 2
        assert np.degrees(sway) < 0.05


def test_both_engines_run_the_drivetrain_alike(damped) -> None:
    native = _completed(replace(damped, stop_time=0.5, engine="native"))
    python = _completed(replace(damped, stop_time=0.5, engine="python"))
    assert native.info.engine == "native" and python.info.engine == "python"
    assert native.columns == python.columns and native.data.tobytes() == python.data.tobytes()


def test_the_energy_budget_closes_to_the_couplings_first_order_residual(damped) -> None:
    """Motor work - friction = the platform's, drums' and cables' energy change + the cables' damping; what is
    left is the coupling's (each winch sees its tension held over a step): it halves with the step."""
    geometry = robot_loop.plant_geometry(damped)
    d = damped.robot.drivetrain
    residuals = []
    for step in (1e-3, 5e-4):
        results = _completed(replace(damped, step=step, stop_time=10.0))
        b = budget(results, geometry, np.array(d.stiffness), np.array(d.damping), np.full(4, 0.011))
        assert b.platform_energy_change == pytest.approx(geometry.mass * geometry.g * 0.5, rel=1e-4)
        assert b.motor_work > 150.0 and b.friction_loss > 0.0
        residuals.append(b.residual / b.motor_work)
    assert 0 < residuals[0] < 5e-4
    assert residuals[1] == pytest.approx(residuals[0] / 2, rel=0.2)  # first order in the exchange step


def test_an_elastic_robot_with_other_than_four_cables_gets_its_generated_plant(tmp_path: Path) -> None:
    """A 6-cable robot with elastic cables (refused before the plant was generated per n): the 6-cable elastic
    plant, the generated controller and 6 winches and drives, wired per cable."""
    from fmpy import read_model_description

    from cdpr_cosim.system.robot_loop import describe

    robot = (ROOT / "robots" / "robocrane_6.toml").read_text() + '\n[cables]\nmodel = "elastic"\n'
    (tmp_path / "r.toml").write_text(robot)
    (tmp_path / "s.toml").write_text('[robot]\nfile = "r.toml"\n[plant]\nstart = [3.5, 3.5, 2.0, 0.0]\n'
                                     '[trajectory]\nend = [3.5, 3.5, 2.0, 0.0]\n')
    desc = describe(load_scenario(tmp_path / "s.toml"))
    names = [i.name for i in desc.instances]
    assert names[3:] == [f"drive{i}" for i in range(1, 7)] + [f"winch{i}" for i in range(1, 7)]
    plant = next(i for i in desc.instances if i.name == "plant")
    md = read_model_description(str(plant.fmu))
    assert md.coSimulation.modelIdentifier == "cdpr_plant_elastic" and "rest_length[6]" in {
        v.name for v in md.modelVariables}
    assert ("winch6", "rest_length", "plant", "rest_length[6]") in {(k.src, k.src_var, k.dst, k.dst_var)
                                                                    for k in desc.links}


def test_the_exported_elastic_plant_and_winch_run_in_fmpy_and_libcosim(tmp_path: Path) -> None:
    """`export plant --robot robots/paper_elastic.toml` is the elastic-cable plant with the robot's cables
    baked in, resting where it starts, in FMPy and in OSP libcosim; `export winch` holds its drum still at its
    defaults there too."""
    import fmpy
    from fmpy.validation import validate_fmu
    from test_importers import run_libcosim

    from cdpr_cosim.cli import main

    plant, winch = tmp_path / "plant.fmu", tmp_path / "winch.fmu"
    assert main(["export", "plant", "--robot", str(ROOT / "robots" / "paper_elastic.toml"), "--out", str(plant)]) == 0
    assert main(["export", "winch", "--out", str(winch)]) == 0
    for fmu in (plant, winch):
        assert validate_fmu(str(fmu)) == []
    assert fmpy.read_model_description(str(plant)).coSimulation.modelIdentifier == "cdpr_plant_elastic"
    rows = fmpy.simulate_fmu(str(plant), stop_time=2.0, output=["x", "y", "z", "tension[1]"])
    assert np.abs(np.array([list(r)[1:4] for r in rows]) - 1.0).max() < 1e-12
    values = run_libcosim({"plant": plant, "winch": winch}, 1.0,
                          {"plant": ("x", "y", "z"), "winch": ("drum_angle", "rest_length")}, connect=False)
    for name in ("plant.x", "plant.y", "plant.z"):
        assert np.abs(values[name] - 1.0).max() < 1e-12
    assert np.abs(values["winch.drum_angle"]).max() == 0.0 and values["winch.rest_length"][-1] == 2.0
