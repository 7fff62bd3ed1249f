"""Recovery for the paper's 4-cable robot: the controller told that a cable is lost (cable_lost[i],
on_cable_loss = 1) lowers the platform on the remaining three (fmus/controller/cable_descent.c). The C descent
against its NumPy reference at random states, the reference it follows in a run (x, y held, z down at
descent_speed), the recovery figures, and the scenario keys' errors (docs/recovery.md)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from cdpr_cosim import cli
from cdpr_cosim.analysis.recovery import recovery_figures, run_figures, tilt_angle
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.model.dynamics import kinetic_energy
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.model.redistribution import descent_tensions
from cdpr_cosim.runs.results_io import read_run
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.validation import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_cable_break_descent.toml"
STATE = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")


@pytest.fixture
def controller():
    archive = fmu_path("cdpr_controller")
    d = tempfile.mkdtemp()
    fmpy.extract(str(archive), d)
    md = fmpy.read_model_description(d)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([vr["on_cable_loss"], vr["descent_speed"], vr["descent_z"]], [1.0, 0.2, 0.3])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    yield fmu, vr
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(d, ignore_errors=True)


def test_the_c_descent_equals_the_numpy_reference_at_random_states(controller) -> None:
    fmu, vr = controller
    g = preset("crossed")
    rng = np.random.default_rng(3)
    fmu.setReal([vr["cable_lost[3]"]], [1.0])
    lost = np.array([False, False, True, False])
    poles = np.full((3, 2), -10.0)
    first = None
    for k in range(30):
        X = np.array([rng.uniform(1.0, 2.0), rng.uniform(1.0, 2.0), rng.uniform(1.0, 1.5),
                      *np.radians(rng.uniform(-20, 20, 3))])
        state = np.concatenate([X, rng.uniform(-0.3, 0.3, 6)])
        fmu.setReal([vr[n] for n in STATE], list(state))
        tau_c = np.array(fmu.getReal([vr[f"tension[{i}]"] for i in range(1, 5)]))
        if first is None:  # the reference is captured at the first update: x, y, z of this state, t = 0
            first = state[:3].copy()
        ref = np.array([[first[0], 0.0, 0.0], [first[1], 0.0, 0.0], [first[2], -0.2, 0.0]])
        tau_np = descent_tensions(g, state, ref, poles, lost, 1.0, 500.0)
        assert tau_c[2] == 0.0
        np.testing.assert_allclose(tau_c, tau_np, rtol=1e-9, atol=1e-7, err_msg=f"state {k}")


def test_the_descent_run_follows_its_reference_and_the_figures_add_up(tmp_path: Path) -> None:
    text = SCENARIO.read_text().replace("stop_time = 20.0", "stop_time = 6.0")
    path = tmp_path / "d.toml"
    path.write_text(text)
    out = tmp_path / "d"
    assert cli.main(["run", str(path), "--out", str(out), "--quiet", "--no-plots", "--no-report"]) == 0
    _, res = read_run(out)
    t = res.time
    after = t > 5.0
    assert np.all(res["controller.tension[3]"][after] == 0.0) and np.all(res["plant.tension[3]"][after] == 0.0)
    k0 = int(np.flatnonzero(after)[0])  # the controller reads cable_lost[3] at 5.0 and acts from that update on
    z_ref = np.maximum(0.3, res["plant.z"][k0 - 1] - 0.2 * (t - t[k0 - 1]))
    late = t > 5.5  # after the transient of the kick (poles -10, -10)
    assert np.max(np.abs(res["plant.z"][late] - z_ref[late])) < 2e-3
    assert np.max(np.abs(res["plant.x"][late] - res["plant.x"][k0 - 1])) < 2e-3
    fig = run_figures(path, out, height=1.0)
    assert fig.break_time == 5.0 and fig.end_time == 6.0
    assert fig.height_time is None  # 1.25 m at the break, 0.2 m/s: 1.0 m not before 6.0 s
    g = preset("crossed")
    columns = {c: res[c] for c in res.columns if c.startswith(("plant.", "trajectory."))}
    again = recovery_figures(g, t, columns, 5.0, 3, height=1.2)
    k = int(np.flatnonzero(after & (res["plant.z"] <= 1.2))[0])
    X = np.array([res[f"plant.{n}"][k] for n in STATE])
    assert again.height_time == t[k] and again.height_kinetic_energy == kinetic_energy(g, X[:6], X[6:])
    assert again.peak_tilt == pytest.approx(np.degrees(tilt_angle(np.column_stack(
        [res[f"plant.{n}"] for n in STATE[:6]])[t >= 5.0]).max()))


def test_tilt_angle_is_the_angle_of_the_platform_axis_to_the_vertical() -> None:
    assert tilt_angle(np.array([[0, 0, 0, 0.3, 0.0, 1.0]]))[0] == pytest.approx(0.3)
    assert tilt_angle(np.array([[0, 0, 0, 2 * np.pi + 0.3, 0.0, 0.0]]))[0] == pytest.approx(0.3)  # wraps


@pytest.mark.parametrize("extra, message", [
    ('on_cable_loss = "redistribute"', r"controller.on_cable_loss: \"redistribute\" needs a robot"),
    ('on_cable_loss = "drop"', r"controller.on_cable_loss"),
    ('on_cable_loss = "descend"\nlaw = "sway-damping"', r"\"descend\" is a strategy of the 4-cable robot's"),
    ("cable_loss_delay = 0.1", r"controller.cable_loss_delay: a setting of on_cable_loss"),
    ('on_cable_loss = "descend"\ncable_loss_delay = -1.0', r"controller.cable_loss_delay"),
    ("descent_z = 0.5", r"controller.descent_z: a setting of on_cable_loss = \"descend\""),
    ('on_cable_loss = "descend"\ndescent_hold = "tilt"', r"controller.descent_hold"),
])
def test_bad_recovery_keys_are_one_line_errors(tmp_path: Path, extra: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(f"[run]\nstop_time = 1.0\n\n[controller]\n{extra}\n")
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_a_robot_scenario_refuses_the_descent(tmp_path: Path) -> None:
    text = (ROOT / "scenarios" / "cogiro_cable_break_redistribute.toml").read_text()
    path = tmp_path / "c.toml"
    path.write_text(text.replace('file = "../robots/', f'file = "{ROOT}/robots/').replace(
        '"redistribute"', '"descend"'))
    with pytest.raises(ScenarioError, match=r"\"descend\" is a strategy of the 4-cable robot's controller"):
        load_scenario(path)
