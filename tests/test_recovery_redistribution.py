"""Recovery for the 8-cable CoGiRo robot: the generalized controller told that a cable is lost
(input cable_lost[i], on_cable_loss = 1) distributes the tensions over the remaining cables. The C controller
against its NumPy reference (cdpr_cosim.model.redistribution) at random states, the ignored input (on_cable_loss
= 0) changing nothing, the detection delay, the flag against a linear program, and the scenario (docs/recovery.md)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from cdpr_cosim import cli
from cdpr_cosim.fmu.robot_controller import robot_controller_path
from cdpr_cosim.model.dynamics import forward_dynamics
from cdpr_cosim.model.equilibrium_n import require_equilibrium_at
from cdpr_cosim.model.redistribution import controller_tensions, wrench_feasible
from cdpr_cosim.runs.results_io import read_run
from cdpr_cosim.scenario.robot import load_robot

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_robot(ROOT / "robots" / "cogiro_8.toml")
POSE = ("x", "y", "z", "alpha", "beta", "gamma")
RATES = ("vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
LOST = 2  # cable 3


class _Controller:
    """One instance of CoGiRo's generated controller FMU (FMI 2.0 Co-Simulation)."""

    def __init__(self, **parameters: float) -> None:
        eq = require_equilibrium_at(ROBOT.geometry, (7.6, 5.6, 2.0, 0.0, 0.0, 0.0))
        archive = robot_controller_path(ROBOT, eq)
        self.dir = tempfile.mkdtemp()
        fmpy.extract(str(archive), self.dir)
        md = fmpy.read_model_description(self.dir)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="c")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.set(parameters)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, values: dict[str, float]) -> None:
        if values:
            self.fmu.setReal([self.vr[k] for k in values], [float(v) for v in values.values()])

    def get(self, names: list[str]) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def infeasible(self) -> bool:
        return bool(self.fmu.getBoolean([self.vr["infeasible"]])[0])

    def tensions(self) -> np.ndarray:
        return self.get([f"tension[{i}]" for i in range(1, ROBOT.ncables + 1)])

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def _inputs(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """A random state near CoGiRo's path (tilt within +-25 deg, rates within +-0.3) and reference."""
    X = np.array([rng.uniform(7.6, 9.1), rng.uniform(5.6, 6.6), rng.uniform(2.0, 2.5),
                  *np.radians(rng.uniform(-25, 25, 2)), rng.uniform(-0.2, 0.4)])
    state = np.concatenate([X, rng.uniform(-0.3, 0.3, 6)])
    ref = np.zeros((6, 3))
    for k in (0, 1, 2, 5):
        ref[k] = [X[k] + rng.uniform(-0.05, 0.05), rng.uniform(-0.2, 0.2), rng.uniform(-0.5, 0.5)]
    values = dict(zip(POSE + RATES, state, strict=True))
    for k, c in ((0, "x"), (1, "y"), (2, "z")):
        values.update({f"{c}_des": ref[k, 0], f"v{c}_des": ref[k, 1], f"a{c}_des": ref[k, 2]})
    values.update({"gamma_des": ref[5, 0], "dgamma_des": ref[5, 1], "ddgamma_des": ref[5, 2]})
    return state, ref, values


@pytest.fixture
def told():
    c = _Controller(on_cable_loss=1.0)
    yield c
    c.close()


def test_the_c_redistribution_equals_the_numpy_reference_at_random_states(told: _Controller) -> None:
    rng = np.random.default_rng(27)
    g = ROBOT.geometry
    lost = np.zeros(ROBOT.ncables, dtype=bool)
    lost[LOST] = True
    poles = np.full((6, 2), -10.0)
    flags = []
    told.set({f"cable_lost[{LOST + 1}]": 1.0})
    for _ in range(40):
        state, ref, values = _inputs(rng)
        told.set(values)
        tau_c = told.tensions()
        tau_np, infeasible = controller_tensions(g, state, ref, poles, lost, g.tension_min, g.tension_max)
        assert tau_c[LOST] == 0.0 and tau_np[LOST] == 0.0
        np.testing.assert_allclose(tau_c, tau_np, rtol=1e-9, atol=1e-7 * g.tension_max)
        assert told.infeasible() == infeasible
        flags.append(infeasible)
        if not infeasible:  # the 7 tensions realize the commanded accelerations exactly
            v = ref[:, 2] - (-20.0) * (ref[:, 1] - state[6:]) + 100.0 * (ref[:, 0] - state[:6])
            np.testing.assert_allclose(forward_dynamics(g, state[:6], state[6:], tau_c), v, rtol=1e-8, atol=1e-8)
            assert np.all(tau_c[~lost] >= g.tension_min) and np.all(tau_c[~lost] <= g.tension_max)
    assert 0 < sum(flags) < len(flags)  # both outcomes met (not a vacuous comparison)


def test_an_ignored_loss_changes_nothing_and_the_delay_holds_it_back() -> None:
    rng = np.random.default_rng(5)
    plain, ignoring = _Controller(), _Controller(on_cable_loss=0.0)
    delayed = _Controller(on_cable_loss=1.0, cable_loss_delay=0.005)
    try:
        ignoring.set({f"cable_lost[{LOST + 1}]": 1.0})
        delayed.set({f"cable_lost[{LOST + 1}]": 1.0})
        _, _, values = _inputs(rng)
        for c in (plain, ignoring, delayed):
            c.set(values)
        assert np.array_equal(plain.tensions(), ignoring.tensions())  # bit for bit
        assert np.array_equal(plain.tensions(), delayed.tensions())  # not yet: read at t = 0, acts at 0.005 s
        t = 0.0
        for _ in range(5):
            for c in (plain, ignoring, delayed):
                c.fmu.doStep(t, 0.001)
                c.set(values)
            t += 0.001
        assert np.array_equal(plain.tensions(), ignoring.tensions())
        assert delayed.tensions()[LOST] == 0.0 and plain.tensions()[LOST] > 0.0  # acted at t = 0.005 s
    finally:
        for c in (plain, ignoring, delayed):
            c.close()


def test_a_bad_cable_lost_value_fails_the_step_with_a_message(told: _Controller) -> None:
    told.set({"cable_lost[2]": 0.5})
    with pytest.raises(FMICallException):
        told.tensions()


def test_the_flag_agrees_with_the_wrench_feasible_set_at_rest(told: _Controller) -> None:
    """At rest at a pose, feasible (the C tensions are a certificate) implies the linear program finds the pose
    in the 7-cable wrench-feasible set; the level poses of the path are outside it (why the scenario flags)."""
    g = ROBOT.geometry
    lost = np.zeros(ROBOT.ncables, dtype=bool)
    lost[LOST] = True
    told.set({f"cable_lost[{LOST + 1}]": 1.0})
    for s in np.linspace(0.0, 1.0, 5):
        X = np.array([7.6 + 1.5 * s, 5.6 + 1.0 * s, 2.0 + 0.5 * s, 0.0, 0.0, 0.2 * s])
        values = dict(zip(POSE + RATES, np.concatenate([X, np.zeros(6)]), strict=True))
        values.update({"x_des": X[0], "y_des": X[1], "z_des": X[2], "gamma_des": X[5]})
        told.set(values)
        assert not wrench_feasible(g, X, lost, g.tension_min, g.tension_max)
        assert wrench_feasible(g, X, np.zeros(ROBOT.ncables, dtype=bool), g.tension_min, g.tension_max)
        assert told.infeasible()
    X = np.array([8.35, 6.1, 2.25, np.radians(-30.0), np.radians(-30.0), 0.1])  # a tilted pose the LP accepts
    assert wrench_feasible(g, X, lost, g.tension_min, g.tension_max)


def _short(tmp_path: Path, strategy: str, stop: float) -> object:
    text = (ROOT / "scenarios" / "cogiro_cable_break_redistribute.toml").read_text()
    text = text.replace('file = "../robots/', f'file = "{ROOT}/robots/').replace("stop_time = 15.0",
                                                                                 f"stop_time = {stop}")
    text = text.replace('on_cable_loss = "redistribute"', f'on_cable_loss = "{strategy}"')
    path = tmp_path / f"{strategy}.toml"
    path.write_text(text)
    out = tmp_path / strategy
    assert cli.main(["run", str(path), "--out", str(out), "--quiet", "--no-plots", "--no-report"]) == 0
    return read_run(out)[1]


def test_the_scenario_tells_the_controller_and_it_stops_commanding_the_cable(tmp_path: Path) -> None:
    told, ignored = _short(tmp_path, "redistribute", 5.3), _short(tmp_path, "ignore", 5.3)
    t = told.time
    after = t > 5.0
    assert np.all(told["controller.tension[3]"][after] == 0.0) and np.all(ignored["controller.tension[3]"] > 0.0)
    before = t <= 5.0
    for c in ("plant.x", "plant.alpha", "controller.tension[1]"):  # identical up to the break
        assert np.array_equal(told[c][before], ignored[c][before])
    assert np.all(told["controller.infeasible"][after])  # outside the 7-cable wrench-feasible set, said so
    assert not np.any(told["controller.infeasible"][before])


@pytest.mark.slow
def test_redistribution_keeps_cogiro_from_tilting_past_30_deg(tmp_path: Path) -> None:
    """The whole 15 s scenario: without redistribution it tilts past 30 deg (the stop event); with it, it does
    not and completes, the commanded tensions of the 7 within the limits."""
    for name, tumbles in (("cogiro_cable_break", True), ("cogiro_cable_break_redistribute", False)):
        out = tmp_path / name
        assert cli.main(["run", str(ROOT / "scenarios" / f"{name}.toml"), "--out", str(out), "--quiet",
                         "--no-plots", "--no-report"]) == 0
        record, results = read_run(out)
        assert (results.time[-1] < 15.0) == tumbles
        tilt = np.maximum(np.abs(results["plant.alpha"]), np.abs(results["plant.beta"]))
        assert (tilt.max() > np.radians(30.0)) == tumbles
