"""The sensors and estimator FMUs generated for n-cable robots (cdpr_cosim.fmu.robot_sensing, ``[sensing]`` with a
robot file of n != 4 cables): the C sensors against their NumPy reference sample for sample, the C filter against
its NumPy reference step for step (cdpr_cosim.model.estimator: 15 + 3 n states) on the readings of a swinging
platform of the 3-, 6- and 8-cable library robots and a 12-cable one (their forward kinematics: the
static-equilibrium pose, the square root-finding, the least squares), the limit of perfect sensors (the filter's
model is the plant's: it tracks the truth to rounding), each FMU's modelDescription per robot, the 6- and 8-cable
sensed scenarios' first 2 s end to end, and the private_reals polynomial."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import STATE_NAMES, Instance, PlantFMU

from cdpr_cosim.fmu.robot_sensing import robot_sensing_path, sensing_spec
from cdpr_cosim.model.dynamics import rk4_step
from cdpr_cosim.model.equilibrium import Equilibrium
from cdpr_cosim.model.estimator import Ekf, EstimatorParams
from cdpr_cosim.model.geometry import Geometry
from cdpr_cosim.model.sensors import SensorParams, Sensors
from cdpr_cosim.scenario.robot import load_robot

ROOT = Path(__file__).resolve().parent.parent
#: the library robots, and for the largest n the project supports, 12, CoGiRo with 4 more cables (copies of its
#: cables 1 to 4, anchors 0.58 m away, attachment points 10 % nearer the CoM; tension_min 10 N)
ROBOTS = {3: "suspended_3", 6: "robocrane_6", 8: "cogiro_8", 12: "cogiro_8"}
H = 1e-3
ESTIMATE = list(STATE_NAMES) + ["gyro_bias_x", "gyro_bias_y", "gyro_bias_z"]
PERFECT = SensorParams(gyro_noise_psd=0, gyro_bias_sigma=0, gyro_bias_walk_psd=0, accel_noise_psd=0,
                       accel_bias_sigma=0, accel_bias_walk_psd=0, load_cell_noise=0, load_cell_offset_sigma=0,
                       encoder_counts_per_turn=0, encoder_latency=0, imu_latency=0, load_cell_latency=0)


@dataclasses.dataclass
class Robot:
    geom: Geometry
    eq: Equilibrium
    sensors: PlantFMU
    estimator: PlantFMU


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def robot(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Robot:
    from cdpr_cosim.fmu.robot_plant import plant_equilibrium, plant_setpoint
    from cdpr_cosim.model.equilibrium_n import require_equilibrium_at

    r = load_robot(ROOT / "robots" / f"{ROBOTS[request.param]}.toml")
    geom, eq = r.geometry, plant_equilibrium(r)
    if request.param == 12:
        g = r.geometry
        geom = dataclasses.replace(g, name="cogiro_12", anchors=np.vstack([g.anchors, g.anchors[:4] + [0.5, 0.3, 0.0]]),
                                   attach=np.vstack([g.attach, 0.9 * g.attach[:4]]), tension_min=10.0)
        eq = require_equilibrium_at(geom, plant_setpoint(r)[1])
    fmus = []
    for model in ("cdpr_sensors", "cdpr_estimator"):
        archive = robot_sensing_path(model, geom, eq)
        fmus.append(PlantFMU(archive, Path(fmpy.extract(str(archive), str(tmp_path_factory.mktemp(model))))))
    return Robot(geom, eq, *fmus)


def _names(n: int) -> dict[str, list[str]]:
    return {"lengths": [f"encoder_length[{i}]" for i in range(1, n + 1)],
            "tensions": [f"tension[{i}]" for i in range(1, n + 1)],
            "load_cells": [f"load_cell[{i}]" for i in range(1, n + 1)]}


def _scenario(r: Robot, steps: int, sensors: SensorParams, force_noise: float, seed: int = 0,  # noqa: ANN202
              push: float = 1.0):
    """The truth (steps + 1, 12) of the platform pushed off its equilibrium (the rates times ``push``), driven by
    tensions varying around the equilibrium's plus white force noise (the NumPy plant, RK4 at H), the commands,
    the applied tensions, and the NumPy sensors' readings of it (steps + 1 dicts)."""
    n = r.geom.ncables
    rng = np.random.default_rng(seed)
    s = np.concatenate([r.eq.pose, push * np.array([0.004, -0.003, 0.002, 0.002, -0.003, 0.001])])
    t = H * np.arange(steps)
    cmd = r.eq.tensions[None, :] * (1.0 + 0.02 * np.sin(3.0 * t[:, None] + np.arange(n)[None, :]))
    sens = Sensors(r.geom, sensors)
    sens.sample(s, cmd[0], 1.0, noisy=False)
    truth, applied, readings = [s], [], [sens.outputs()]
    for k in range(steps):
        tau = cmd[k] + rng.normal(0.0, force_noise, n)
        s = rk4_step(r.geom, s, tau, H)
        sens.sample(s, tau, H)
        truth.append(s)
        applied.append(tau)
        readings.append(sens.outputs())
    return np.array(truth), cmd, np.array(applied), readings


def _sensor_row(o: dict[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([o["encoder_length"], o["gyro"], o["accel"], o["load_cell"]])


@pytest.mark.parametrize("seed", [0, 5])
def test_sensors_match_reference(robot: Robot, instances, seed: int) -> None:  # noqa: ANN001
    n = robot.geom.ncables
    names = _names(n)
    out = names["lengths"] + ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"] + names["load_cells"]
    p = SensorParams(seed=seed, encoder_latency=2, imu_latency=1, load_cell_latency=3)
    truth, cmd, applied, readings = _scenario(robot, 200, p, 1.0, seed)
    inst = Instance(robot.sensors, name=f"s{seed}")
    try:
        inst.initialize({**p.fmu_parameters(), **dict(zip(STATE_NAMES, truth[0], strict=True)),
                         **dict(zip(names["tensions"], cmd[0], strict=True))})
        rows = [inst.get(out)]
        for k in range(len(applied)):
            inst.set({**dict(zip(STATE_NAMES, truth[k + 1], strict=True)),
                      **dict(zip(names["tensions"], applied[k], strict=True))})
            inst.step(k * H, H)
            rows.append(inst.get(out))
    finally:
        inst.free()
    got, want = np.array(rows), np.array([_sensor_row(o) for o in readings])
    np.testing.assert_allclose(got[:, :n], want[:, :n], rtol=0, atol=1e-12)  # the same counts
    np.testing.assert_allclose(got[:, n:], want[:, n:], rtol=1e-9, atol=1e-9)


def _fmu_run(r: Robot, readings: list, cmd: np.ndarray, params: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    names = _names(r.geom.ncables)

    def inputs(o: dict[str, np.ndarray], tau: np.ndarray) -> dict[str, float]:
        values = np.concatenate([o["encoder_length"], o["gyro"], o["accel"], tau])
        keys = names["lengths"] + ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"] + names["tensions"]
        return dict(zip(keys, values, strict=True))

    inst = Instance(r.estimator, name="est")
    try:
        start = dict(zip([f"{k}0" for k in STATE_NAMES[:6]], r.eq.pose, strict=True))
        inst.initialize({**params, **start, **inputs(readings[0], cmd[0])})
        rows, nis = [inst.get(ESTIMATE)], [0.0]
        for k in range(1, len(readings)):
            inst.set(inputs(readings[k], cmd[k - 1]))
            inst.step((k - 1) * H, H)
            rows.append(inst.get(ESTIMATE))
            nis.append(float(inst.get(["nis"])[0]))
    finally:
        inst.free()
    return np.array(rows), np.array(nis)


def _ref_run(r: Robot, readings: list, cmd: np.ndarray, p: EstimatorParams) -> tuple[np.ndarray, np.ndarray]:
    ekf = Ekf(r.geom, p)
    ekf.initialize(readings[0]["encoder_length"], r.eq.pose, cmd[0])
    rows, nis = [ekf.s[:15].copy()], [0.0]
    for k, o in enumerate(readings[1:]):
        ekf.step(H, cmd[k], o["encoder_length"], o["gyro"], o["accel"])
        rows.append(ekf.s[:15].copy())
        nis.append(ekf.nis)
    return np.array(rows), np.array(nis)


@pytest.mark.parametrize("use_accel", [0, 1])
def test_estimator_matches_reference(robot: Robot, use_accel: int) -> None:
    """The C filter of 15 + 3 n states and its NumPy reference on the same readings (default sensors: quantized
    encoders, latencies, IMU noise and bias; the paper's force noise): the same estimate to rounding, within the
    4-cable test's 2e-4 of each state's range (tests/test_estimator.py::test_c_matches_numpy: rounding amplified
    by the forward-difference Jacobians and by the first steps from rest, where the pose and the quantization
    errors are nearly indistinguishable; the peak is near the 5th step and decays), or 10 times the NumPy filter's
    own change on readings one ulp larger where that is more (3 cables: 1.2e-4, measured)"""
    sp = SensorParams(seed=3)
    truth, cmd, _, readings = _scenario(robot, 200, sp, 1.0)
    p = EstimatorParams(use_accel=use_accel, encoder_quantum=sp.quantum)
    got, nis = _fmu_run(robot, readings, cmd, p.fmu_parameters())
    want, nis_ref = _ref_run(robot, readings, cmd, p)
    ulp = [{**o, **{k: np.nextafter(o[k], np.inf) for k in ("encoder_length", "gyro", "accel")}} for o in readings]
    moved, nis_moved = _ref_run(robot, ulp, cmd, p)
    scale = np.max(np.abs(want - want[0]), axis=0) + 1e-6
    rounding = np.max(np.abs(moved - want) / scale)
    assert 0.0 < rounding < 1e-3  # (the readings do reach the filter; it is not chaotic)
    assert np.max(np.abs(got - want) / scale) < max(2e-4, 10.0 * rounding)
    assert np.max(np.abs(got[:, :6] - want[:, :6])) < 2e-6  # 2 um, 2 urad (the estimate's error: 0.02 mm)
    # the innovations' nis to rounding as well: 1e-4, or 10 times the NumPy filter's own relative change on readings
    # one ulp larger where that is more (12 cables, 4 of them copies: 8.1e-4 measured, the C filter 7.7e-4 off)
    nis_rounding = np.max(np.abs(nis_moved[1:] - nis_ref[1:]) / np.maximum(np.abs(nis_ref[1:]), 1e-6))
    np.testing.assert_allclose(nis[1:], nis_ref[1:], rtol=max(1e-4, 10.0 * nis_rounding), atol=1e-6)
    assert np.max(np.abs(got[:, :3] - truth[:, :3])) < 2e-3  # and it estimates: within 2 mm of the truth


def test_perfect_sensors_track_the_truth(robot: Robot) -> None:
    """No noise, bias, quantization, latency nor force noise, the platform starting at rest (as the filter does),
    the filter's model driven by the applied tensions: its prediction is the plant's own model, so the estimate
    stays on the truth to rounding."""
    truth, _, applied, readings = _scenario(robot, 300, PERFECT, 0.0, push=0.0)
    p = EstimatorParams(encoder_quantum=0.0, encoder_latency=0, imu_latency=0)
    tau = np.vstack([applied, applied[-1:]])
    got, _ = _fmu_run(robot, readings, tau, p.fmu_parameters())
    assert np.max(np.abs(got[:, :6] - truth[:, :6])) < 1e-8
    assert np.max(np.abs(got[:, 6:12] - truth[:, 6:12])) < 1e-6


def test_model_description_per_robot(robot: Robot) -> None:
    """Each generated FMU declares the robot's n cables' inputs and outputs, and its description names n."""
    n = robot.geom.ncables
    names = _names(n)
    sv, ev = robot.sensors.variables, robot.estimator.variables
    assert [v for v in names["lengths"] + names["load_cells"] if sv[v].causality == "output"] == \
        names["lengths"] + names["load_cells"]
    assert f"encoder_length[{n + 1}]" not in sv and f"tension[{n + 1}]" not in ev
    assert all(ev[v].causality == "input" for v in names["lengths"] + names["tensions"])
    for model, fmu in (("cdpr_sensors", robot.sensors), ("cdpr_estimator", robot.estimator)):
        assert fmu.md.description == sensing_spec(model, n).description
        assert f"{n}-cable" in fmu.md.description


@pytest.mark.parametrize("scenario", ["sensed_robocrane.toml", "sensed_cogiro.toml"])
def test_sensed_scenario_runs(scenario: str) -> None:
    """The first 2 s of the 6- and 8-cable sensed scenarios: the generated FMUs wired in (n encoders, n load
    cells), the controller reading the estimate, which stays within 0.1 mm and 0.01 deg of the plant's true pose
    after the first 0.2 s; the forward kinematics converged, the innovation within nis_max in at least 97 % of the
    steps (nis > 100 in 1.3 and 1.5 % of the steps of the whole 15 s runs: counts that flip while a cable barely
    moves, as for 4 cables in 0.2 %, README)."""
    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import load_scenario

    class Never:
        stop = False
        signal_name = None

    sc = dataclasses.replace(load_scenario(ROOT / "scenarios" / scenario), stop_time=2.0)
    n = sc.robot.ncables
    res = simulate(sc, stop_flag=Never())
    assert f"sensors.load_cell[{n}]" in res.columns and f"estimator.tension[{n + 1}]" not in res.columns
    t = np.asarray(res.time)
    keep = t >= 0.2
    pos = np.column_stack([np.asarray(res[f"estimator.{c}"]) - np.asarray(res[f"plant.{c}"]) for c in "xyz"])
    ang = np.column_stack([np.asarray(res[f"estimator.{c}"]) - np.asarray(res[f"plant.{c}"])
                           for c in ("alpha", "beta", "gamma")])
    assert np.max(np.linalg.norm(pos[keep], axis=1)) < 1e-4
    assert np.degrees(np.max(np.abs(ang[keep]))) < 0.01
    assert np.all(np.asarray(res["estimator.fk_converged"]) == 1)
    assert np.mean(np.asarray(res["estimator.innovation_ok"]) == 1) > 0.97


def test_private_reals_table_refused_when_malformed(tmp_path: Path) -> None:
    """A variable table's ``private_reals`` polynomial: evaluated per number of cables, a bad term named."""
    from cdpr_cosim.fmu.variables import VariableTableError, load_table

    base = (ROOT / "fmus" / "estimator" / "variables.toml").read_text()
    assert load_table(ROOT / "fmus" / "estimator" / "variables.toml", 8).private_reals == 261 + 114 * 8 + 9 * 64
    table = tmp_path / "variables.toml"
    table.write_text(base.replace("per_cable_squared = 9", "per_cable_cubed = 9").replace(
        '"../common/model_parameters.toml"', f'"{ROOT / "fmus" / "common" / "model_parameters.toml"}"'))
    with pytest.raises(VariableTableError, match="private_reals"):
        load_table(table, 6)


def test_per_cable_parameters_follow_the_robots_cables() -> None:
    """``[sensing] estimator`` / ``sensors`` overrides are checked against the FMUs as generated for the robot's n
    cables: stiffness[6] is a parameter of the 6-cable estimator, stiffness[7] is not (and the refusal lists the
    robot's own names, not the 4-cable FMU's nor the geometry's)."""
    import tomllib

    from cdpr_cosim.scenario.parse import parse_scenario
    from cdpr_cosim.scenario.validation import ScenarioError

    path = ROOT / "scenarios" / "sensed_robocrane.toml"
    data = tomllib.loads(path.read_text())
    data["sensing"]["estimator"] = {"stiffness[6]": 0.0}
    sc = parse_scenario(data, str(path), path.parent)
    assert sc.sensing.estimator == {"stiffness[6]": 0.0}
    data["sensing"]["estimator"] = {"stiffness[7]": 0.0}
    with pytest.raises(ScenarioError, match=r"sensing\.estimator\.stiffness\[7\]: not a parameter") as err:
        parse_scenario(data, str(path), path.parent)
    assert "stiffness[6]" in str(err.value) and "anchor[" not in str(err.value)
