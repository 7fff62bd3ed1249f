"""Physics of the n-cable plant generated for each library robot (robots/*.toml): the C plant against the
n-cable NumPy reference at random states and tensions, free fall, rest at a static equilibrium, and the energy
balance under held tensions."""

from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Model, FMU2Slave

from cdpr_cosim.fmu.robot_plant import plant_equilibrium, robot_plant_path
from cdpr_cosim.model.dynamics import cable_lengths, kinetic_energy, potential_energy, state_derivative
from cdpr_cosim.scenario.robot import library_robots, load_robot

ROBOTS_DIR = Path(__file__).resolve().parents[1] / "robots"
ROBOTS = [p.stem for p in library_robots() if p.stem != "paper_radial"]  # radial: the same code as crossed
STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
#: largest relative difference of the C and NumPy accelerations (measured: at most 3e-15 over the library)
REL_TOL = 1e-14


class _Plant:
    """One instance of a robot's plant FMU (FMI 2.0), Model Exchange or Co-Simulation."""

    def __init__(self, name: str, kind: str) -> None:
        self.robot = load_robot(ROBOTS_DIR / f"{name}.toml")
        self.n = self.robot.ncables
        archive = robot_plant_path(self.robot)
        self.dir = tempfile.mkdtemp()
        fmpy.extract(str(archive), self.dir)
        md = fmpy.read_model_description(self.dir)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        cls = FMU2Model if kind == "ME" else FMU2Slave
        ident = (md.modelExchange if kind == "ME" else md.coSimulation).modelIdentifier
        self.fmu = cls(guid=md.guid, unzipDirectory=self.dir, modelIdentifier=ident, instanceName="p")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        if kind == "ME":
            self.fmu.enterContinuousTimeMode()

    def get(self, names: list[str] | tuple[str, ...]) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def set(self, values: dict[str, float]) -> None:
        self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def tensions(self, tau: np.ndarray) -> None:
        self.set({f"tension[{i + 1}]": float(t) for i, t in enumerate(tau)})

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(params=ROBOTS)
def me(request):
    plant = _Plant(request.param, "ME")
    yield plant
    plant.close()


@pytest.fixture(params=ROBOTS)
def cs(request):
    plant = _Plant(request.param, "CS")
    yield plant
    plant.close()


def _random_state(rng: np.random.Generator, plant: _Plant) -> np.ndarray:
    """A pose inside the room's inner half below the anchors, angles within +-30 deg, rates within +-2."""
    geom = plant.robot.geometry
    low = np.r_[0.25 * geom.room[:2], 0.1 * geom.anchors[:, 2].min()]
    high = np.r_[0.75 * geom.room[:2], 0.6 * geom.anchors[:, 2].min()]
    pos = rng.uniform(low, high)
    angles = rng.uniform(-math.radians(30.0), math.radians(30.0), 3)
    return np.r_[pos, angles, rng.uniform(-2.0, 2.0, 6)]


def test_c_plant_matches_the_numpy_reference_at_random_states(me):
    geom = me.robot.geometry
    rng = np.random.default_rng(16 + me.n)
    worst = 0.0
    for _ in range(200):
        state = _random_state(rng, me)
        tau = rng.uniform(0.0, geom.tension_max, me.n)
        tau[rng.random(me.n) < 0.15] *= -0.2  # some negative: they act as 0 in both
        me.fmu.setContinuousStates((ctypes.c_double * 12)(*state), 12)
        me.tensions(tau)
        dx = (ctypes.c_double * 12)()
        me.fmu.getDerivatives(dx, 12)
        d_c = np.array(dx[:])
        d_np = state_derivative(geom, state, tau)
        assert np.array_equal(d_c[:6], state[6:])
        err = float(np.linalg.norm(d_c[6:] - d_np[6:]) / max(1.0, float(np.linalg.norm(d_np[6:]))))
        worst = max(worst, err)
        lengths = me.get([f"cable_length[{i + 1}]" for i in range(me.n)])
        np.testing.assert_allclose(lengths, cable_lengths(geom, state[:6]), rtol=1e-14, atol=0)
    assert worst <= REL_TOL, worst


def test_free_fall_with_zero_tensions(cs):
    g = cs.robot.geometry.g
    start = cs.get(STATES)
    cs.tensions(np.zeros(cs.n))
    t = 0.0
    for _ in range(50):
        cs.fmu.doStep(t, 0.01)
        t += 0.01
    end = cs.get(STATES)
    np.testing.assert_allclose(end[:2], start[:2], rtol=0, atol=1e-12)
    assert end[2] == pytest.approx(start[2] - 0.5 * g * t * t, abs=1e-10)
    assert end[8] == pytest.approx(-g * t, abs=1e-10)
    np.testing.assert_allclose(end[3:6], start[3:6], rtol=0, atol=1e-12)  # no moment: orientation kept
    np.testing.assert_allclose(end[9:], 0.0, atol=1e-12)


def test_rest_at_the_static_equilibrium(cs):
    eq = plant_equilibrium(cs.robot)
    assert eq.feasible and eq.residual < 1e-9
    start = cs.get(STATES)
    np.testing.assert_allclose(start[:6], eq.pose, rtol=0, atol=0)  # the FMU's start is that equilibrium
    np.testing.assert_allclose(cs.get([f"tension[{i + 1}]" for i in range(cs.n)]), eq.tensions, rtol=0, atol=0)
    t = 0.0
    for _ in range(200):
        cs.fmu.doStep(t, 0.01)
        t += 0.01
    end = cs.get(STATES)
    np.testing.assert_allclose(end[:6], start[:6], rtol=0, atol=1e-9)  # 2 s later: still there
    np.testing.assert_allclose(end[6:], 0.0, atol=1e-9)


def test_energy_balance_under_held_tensions(cs):
    """With constant tensions the cable forces have the potential sum_i tau_i L_i: kinetic + gravitational +
    that potential is conserved (RK4 with 1 ms steps: to about 1e-9 of the energy exchanged)."""
    geom = cs.robot.geometry
    eq = plant_equilibrium(cs.robot)
    tau = eq.tensions * np.linspace(0.8, 1.2, cs.n)  # off balance: the platform moves
    cs.tensions(tau)
    lengths = [f"cable_length[{i + 1}]" for i in range(cs.n)]

    def energy() -> tuple[float, float]:
        s = cs.get(STATES)
        kin = kinetic_energy(geom, s[:6], s[6:])
        return kin + potential_energy(geom, s[:6]) + float(tau @ cs.get(lengths)), kin

    e0, _ = energy()
    t, moved = 0.0, 0.0
    for _ in range(100):
        cs.fmu.doStep(t, 0.01)
        t += 0.01
        e, kin = energy()
        moved = max(moved, kin)
        assert abs(e - e0) <= 1e-8 * max(1.0, abs(e0)), (t, e - e0)
    assert moved > 1e-3  # the test is not vacuous: energy was exchanged


@pytest.mark.parametrize("name", [n for n in ROBOTS if n != "paper_crossed"])
def test_libcosim_holds_each_robots_plant_at_its_equilibrium(name: str) -> None:
    """The generated n-cable plant in OSP libcosim (another importer): 0.5 s at rest at its start equilibrium."""
    from test_importers import run_libcosim

    robot = load_robot(ROBOTS_DIR / f"{name}.toml")
    values = run_libcosim({"plant": robot_plant_path(robot)}, 0.5, {"plant": STATES}, connect=False)
    eq = plant_equilibrium(robot)
    for k, state in enumerate(STATES):
        target = eq.pose[k] if k < 6 else 0.0
        assert len(values[f"plant.{state}"]) == 501
        assert np.max(np.abs(values[f"plant.{state}"] - target)) < 1e-9, state
