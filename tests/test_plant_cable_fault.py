"""The plant's faults and payload changes while it runs: cable_broken[i] (a broken cable pulls nothing whatever
it is commanded) and the tunable mass and inertia, each against the NumPy reference with the same change (the
tension zeroed, the new mass), for the paper's plant and a generated 8-cable plant; a bad value fails the next
step with a message naming the parameter, never a crash."""

from __future__ import annotations

import ctypes
import shutil
import tempfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from cdpr_cosim.fmu.robot_plant import plant_equilibrium, robot_plant_path
from cdpr_cosim.model.dynamics import rk4_step, state_derivative
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.scenario.robot import load_robot

STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
TENSIONS = tuple(f"tension[{i}]" for i in range(1, 5))
POSE0 = ("x0", "y0", "z0", "alpha0", "beta0", "gamma0")
ROBOTS_DIR = Path(__file__).resolve().parents[1] / "robots"


def _numpy_run(geom, s: np.ndarray, tau: np.ndarray, h: float, n: int) -> np.ndarray:
    for _ in range(n):
        s = rk4_step(geom, s, tau, h)
    return s


def test_a_cable_broken_while_running_pulls_nothing_like_the_numpy_reference(make_instance, plant):
    """Break cable 3 after 0.2 s of a 0.5 s run with tensions off balance; cable 3 is then commanded 400 N. The
    C plant follows NumPy's RK4 with tension 3 zeroed from the break on (and not the one without the fault)."""
    geom = preset("crossed")
    tau = plant.start(TENSIONS) * np.array([1.1, 0.9, 1.05, 0.95])
    inst = make_instance().initialize(dict(zip(TENSIONS, tau, strict=True)))
    s = np.r_[plant.start(POSE0), np.zeros(6)]
    h, t = 1e-3, 0.0
    for _ in range(200):
        inst.step(t, h)
        t += h
    s = _numpy_run(geom, s, tau, h, 200)
    np.testing.assert_allclose(inst.states(), s, rtol=0, atol=1e-12)
    commanded = tau.copy()
    commanded[2] = 400.0
    inst.set({"cable_broken[3]": 1.0, "tension[3]": 400.0})  # FMI: a tunable parameter in step mode
    for _ in range(300):
        inst.step(t, h)
        t += h
    broken = tau.copy()
    broken[2] = 0.0
    ref = _numpy_run(geom, s, broken, h, 300)
    intact = _numpy_run(geom, s, commanded, h, 300)
    err = float(np.abs(inst.states() - ref).max())
    assert err <= 1e-10, err
    assert np.abs(inst.states() - intact).max() > 1e-3  # the comparison can tell the fault


def test_a_broken_cable_in_the_derivatives_is_the_tension_zeroed(make_instance, plant):
    geom = preset("crossed")
    inst = make_instance("ME").initialize({"cable_broken[2]": 1.0})
    inst.fmu.enterContinuousTimeMode()
    state = np.r_[1.2, 0.9, 1.1, 0.1, -0.2, 0.3, 0.5, -0.4, 0.2, 1.0, -1.5, 0.7]
    dx = (ctypes.c_double * 12)()
    inst.fmu.setContinuousStates((ctypes.c_double * 12)(*state), 12)
    inst.set(dict(zip(TENSIONS, (120.0, 300.0, 90.0, 80.0), strict=True)))
    inst.fmu.getDerivatives(dx, 12)
    d_c = np.array(dx[:])
    d_np = state_derivative(geom, state, np.array([120.0, 0.0, 90.0, 80.0]))
    np.testing.assert_allclose(d_c, d_np, rtol=1e-12, atol=1e-12)
    assert not np.allclose(d_np, state_derivative(geom, state, np.array([120.0, 300.0, 90.0, 80.0])))


def test_the_mass_set_while_running_is_the_model_with_the_new_mass(make_instance, plant):
    """A payload dropped: mass halved at 0.1 s of a 0.3 s run; the plant recomputes its cached model."""
    geom = preset("crossed")
    tau = plant.start(TENSIONS)
    inst = make_instance().initialize()
    s = np.r_[plant.start(POSE0), np.zeros(6)]
    h, t = 1e-3, 0.0
    for _ in range(100):
        inst.step(t, h)
        t += h
    s = _numpy_run(geom, s, tau, h, 100)
    np.testing.assert_allclose(inst.states(), s, rtol=0, atol=1e-12)  # at rest at the equilibrium
    inst.set({"mass": geom.mass / 2})
    for _ in range(200):
        inst.step(t, h)
        t += h
    light = geom.with_parameters({"mass": geom.mass / 2})
    ref = _numpy_run(light, s, tau, h, 200)
    np.testing.assert_allclose(inst.states(), ref, rtol=0, atol=1e-10)
    assert inst.states()[8] > 0.1  # the tensions that held the full mass lift the half


@pytest.mark.parametrize(("values", "pattern"), [
    ({"cable_broken[1]": 0.5}, r"cable_broken\[1\]' = 0.5 must be 0 or 1"),
    ({"cable_broken[4]": -1.0}, r"cable_broken\[4\]' = -1 must be 0 or 1"),
    ({"mass": 0.0}, r"'mass' = 0 must be > 0"),
    ({"inertia.xx": -3.0}, r"inertia tensor must be positive definite"),
])
def test_a_bad_value_set_while_running_fails_the_next_step_with_a_message(make_instance, values, pattern):
    import re

    inst = make_instance(logging_on=True).initialize()
    inst.step(0.0, 1e-3)
    status = inst.set_real_status(values)
    if status <= 1:  # accepted as a value; the model refuses to step with it
        status = inst.do_step_status(1e-3, 1e-3)
    assert status >= 3
    assert any(re.search(pattern, m) for m in inst.messages()), inst.messages()


class _RobotPlant:
    """A generated n-cable plant (FMI 2.0 Co-Simulation) through FMPy."""

    def __init__(self, name: str) -> None:
        self.robot = load_robot(ROBOTS_DIR / f"{name}.toml")
        self.n = self.robot.ncables
        self.dir = tempfile.mkdtemp()
        fmpy.extract(str(robot_plant_path(self.robot)), self.dir)
        md = fmpy.read_model_description(self.dir)
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="p")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def get(self, names) -> np.ndarray:  # noqa: ANN001
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def set(self, values: dict[str, float]) -> None:
        self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def test_the_generated_8_cable_plant_loses_a_cable_like_the_numpy_reference():
    plant = _RobotPlant("cogiro_8")
    try:
        broken_vars = [v for v in plant.md.modelVariables if v.name.startswith("cable_broken[")]
        assert [v.name for v in broken_vars] == [f"cable_broken[{i}]" for i in range(1, 9)]
        assert all(v.causality == "parameter" and v.variability == "tunable" and float(v.start) == 0.0
                   for v in broken_vars)
        geom = plant.robot.geometry
        eq = plant_equilibrium(plant.robot)
        s = plant.get(STATES)
        tau = np.asarray(eq.tensions, dtype=float)
        h, t = 0.01, 0.0
        plant.set({"cable_broken[3]": 1.0})
        for _ in range(50):
            plant.fmu.doStep(t, h)
            t += h
        broken = tau.copy()
        broken[2] = 0.0
        ref = s.copy()
        for _ in range(50):
            ref = _numpy_run(geom, ref, broken, h / 10, 10)  # the plant's integrator_step 1 ms: 10 substeps
        err = float(np.abs(plant.get(STATES) - ref).max())
        assert err <= 1e-10, err
        assert np.abs(plant.get(STATES) - s).max() > 1e-3  # it moved: at rest it would not
    finally:
        plant.close()
