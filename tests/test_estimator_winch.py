"""Encoders on the winch drums of elastic cables (docs/sensing.md "Encoders on the winch drums"): the
sensors FMU counting drum angles against its NumPy reference; the estimator FMU whose encoder readings are rest
lengths, stretched to chords by the load cells' tension (L = l0 (1 + T / EA)), against its NumPy reference
step for step; the limit of a very stiff cable, in which it equals the rigid estimator on the same lengths; and
the stretch itself: an estimator that ignores it is off by about the stretch, one that models it is not.

The truth is the platform's rigid-body model driven by tensions varying around the equilibrium's (the elastic
plant's platform dynamics under its cable tensions); the rest lengths are those at which straight elastic cables
pull those tensions at that pose, l0 = EA L / (EA + T) (the elastic plant's law with no damping), paid out by
drums of radius r from the start's: drum angle (l0 - l0(0)) / r."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import FMI2_ERROR, STATE_NAMES, Instance, PlantFMU, extracted_fmu

from cdpr_cosim.model.dynamics import cable_lengths, rk4_step
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.estimator import Ekf, EstimatorParams
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.model.sensors import SensorParams, Sensors

H = 1e-3
N = 4
EA = 1.0e6
RADIUS = 0.05
ESTIMATE = list(STATE_NAMES) + ["gyro_bias_x", "gyro_bias_y", "gyro_bias_z"]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, PlantFMU]:
    return {name: extracted_fmu(f"cdpr_{name}", tmp_path_factory) for name in ("estimator", "sensors")}


@pytest.fixture(scope="module")
def estimator(fmus: dict[str, PlantFMU]) -> PlantFMU:
    return fmus["estimator"]


def _truth(n: int, ea: float, force_noise: float, seed: int = 0):  # noqa: ANN202
    """The states (n + 1, 12), applied tensions (n + 1, 4), commands (n + 1, 4), drum angles (n + 1, 4) [rad] and
    the rest lengths at drum angle 0 (4,) [m] of cables of stiffness ``ea`` (inf: inextensible)."""
    geom = preset()
    eq = require_equilibrium(geom, 1.0, 1.0, 1.0, 0.0)
    rng = np.random.default_rng(seed)
    s = np.concatenate([eq.pose, np.zeros(6)])
    t = H * np.arange(n + 1)
    cmd = eq.tensions[None, :] * (1.0 + 0.05 * np.sin(2.0 * t[:, None] + np.arange(N)[None, :]))
    states, applied = [s], [eq.tensions.copy()]
    for k in range(n):
        tau = cmd[k] + rng.normal(0.0, force_noise, N)
        s = rk4_step(geom, s, tau, H)
        states.append(s)
        applied.append(tau)
    states, applied = np.array(states), np.array(applied)
    chords = np.array([cable_lengths(geom, x[:6]) for x in states])
    rest = chords if np.isinf(ea) else ea * chords / (ea + np.maximum(applied, 0.0))
    return states, applied, cmd, (rest - rest[0]) / RADIUS, rest[0], eq


def _readings(sensor_params: SensorParams, states, applied, cmd, angles) -> list[dict]:  # noqa: ANN001
    """The drum encoders', gyro's, accelerometer's and load cells' readings of every step (NumPy sensors), each with
    the command of the step before it."""
    sens = Sensors(preset(), sensor_params)
    sens.sample(states[0], applied[0], 1.0, noisy=False, drum_angle=angles[0])
    out = [{**sens.outputs(), "command": cmd[0]}]
    for k in range(1, len(states)):
        sens.sample(states[k], applied[k], H, drum_angle=angles[k])
        out.append({**sens.outputs(), "command": cmd[k - 1]})
    return out


def _inputs(o: dict) -> dict[str, float]:
    names = ([f"encoder_length[{i}]" for i in range(1, N + 1)] + ["gyro_x", "gyro_y", "gyro_z"]
             + ["accel_x", "accel_y", "accel_z"] + [f"tension[{i}]" for i in range(1, N + 1)]
             + [f"stretch_tension[{i}]" for i in range(1, N + 1)])
    values = np.concatenate([o["encoder_length"], o["gyro"], o["accel"], o["command"], o["load_cell"]])
    return dict(zip(names, values, strict=True))


def _fmu_run(inst: Instance, readings: list, params: dict[str, float]) -> np.ndarray:
    inst.initialize({**params, **_inputs(readings[0])})
    rows = [inst.get(ESTIMATE)]
    for k in range(1, len(readings)):
        inst.set(_inputs(readings[k]))
        inst.step((k - 1) * H, H)
        rows.append(inst.get(ESTIMATE))
    return np.array(rows)


def _ref_run(readings: list, eq, p: EstimatorParams) -> np.ndarray:  # noqa: ANN001
    ekf = Ekf(preset(), p)
    o = readings[0]
    ekf.initialize(o["encoder_length"], eq.pose, o["command"], o["load_cell"])
    rows = [ekf.s[:15].copy()]
    for o in readings[1:]:
        ekf.step(H, o["command"], o["encoder_length"], o["gyro"], o["accel"], o["load_cell"])
        rows.append(ekf.s[:15].copy())
    return np.array(rows)


def _drum_sensors(rest0: np.ndarray, **kw: float) -> SensorParams:
    return SensorParams(seed=3, length_source=2, drum_radius=RADIUS, rest_length_start=tuple(rest0), **kw)


def _elastic(**kw: float) -> EstimatorParams:
    # the load cell's error: its noise and offset (the sensors' defaults, 0.25 N and 1 N); no phasor of the
    # quantization error, as the [sensing] wiring of drum encoders (robot_loop._drum_encoders)
    return EstimatorParams(stiffness=(EA,) * N, stretch_tension_sigma=float(np.hypot(0.25, 1.0)), encoder_latency=1,
                           **{"quantization_harmonics": 0, **kw})


def test_drum_encoder_matches_numpy(fmus: dict[str, PlantFMU], instances) -> None:  # noqa: ANN001
    """The FMU's drum encoder (length_source 2) reads rest_length_start + r times the counted angle, as the NumPy
    sensors do, and its quantum in length is 2 pi r / counts."""
    states, applied, _, angles, rest0, _ = _truth(50, EA, 1.0)
    p = _drum_sensors(rest0, encoder_latency=0)
    sens = Sensors(preset(), p)
    inst = instances(fmus["sensors"])
    names = [f"encoder_length[{i}]" for i in range(1, N + 1)]

    def inputs(k: int) -> dict[str, float]:
        return {**dict(zip(STATE_NAMES, states[k], strict=True)),
                **{f"tension[{i + 1}]": float(applied[k][i]) for i in range(N)},
                **{f"drum_angle[{i + 1}]": float(angles[k][i]) for i in range(N)}}

    inst.initialize({**p.fmu_parameters(), **inputs(0)})
    sens.sample(states[0], applied[0], 1.0, noisy=False, drum_angle=angles[0])
    np.testing.assert_array_equal(inst.get(names), sens.outputs()["encoder_length"])
    q = 2.0 * np.pi * RADIUS / p.encoder_counts_per_turn
    for k in range(1, len(states)):
        inst.set(inputs(k))
        inst.step((k - 1) * H, H)
        sens.sample(states[k], applied[k], H, drum_angle=angles[k])
        got = inst.get(names)
        np.testing.assert_allclose(got, sens.outputs()["encoder_length"], rtol=0.0, atol=1e-15)
        rest = rest0 + RADIUS * angles[k]
        assert np.all(np.abs(got - rest) <= 0.5 * q * (1.0 + 1e-9))  # within half a count of the rest length
        counts = (got - rest0) / q
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # a whole number of counts from the start


def test_refused_rest_length_start(fmus: dict[str, PlantFMU], instances) -> None:  # noqa: ANN001
    inst = instances(fmus["sensors"])
    assert inst.exit_initialization_status({"length_source": 2.0, "rest_length_start[3]": 0.0}) == FMI2_ERROR
    assert any("rest_length_start[3]" in m for m in inst.messages(FMI2_ERROR)), inst.messages()


def test_refused_stiffness(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    inst = instances(estimator)
    assert inst.exit_initialization_status({"stiffness[2]": -1.0}) == FMI2_ERROR
    assert any("stiffness[2]" in m for m in inst.messages(FMI2_ERROR)), inst.messages()


@pytest.mark.parametrize("use_accel", [0, 1])
def test_c_matches_numpy_on_drum_encoders(estimator: PlantFMU, instances, use_accel: int) -> None:  # noqa: ANN001
    states, applied, cmd, angles, rest0, eq = _truth(200, EA, 1.0)
    readings = _readings(_drum_sensors(rest0), states, applied, cmd, angles)
    p = _elastic(use_accel=use_accel)
    got = _fmu_run(instances(estimator), readings, p.fmu_parameters())
    want = _ref_run(readings, eq, p)
    scale = np.max(np.abs(want - want[0]), axis=0) + 1e-6
    # the tolerances of tests/test_estimator.py::test_c_matches_numpy (rounding through forward differences)
    assert np.max(np.abs(got - want) / scale) < 2e-4
    assert np.max(np.abs(got[:, :6] - want[:, :6])) < 2e-6
    assert np.max(np.abs(got[:, :3] - states[:, :3])) < 2e-3


def test_stiff_limit_is_the_rigid_estimator(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    """The estimate tends to the rigid estimator's (stiffness 0) on the same encoder lengths as EA grows: EA = 1e12
    and 1e14 N (a stretch of 3e-10 and 3e-12 m) within 1e-7 m and rad of it (the filter's own rounding floor: the
    first steps from rest amplify an ulp of the readings to some 1e-8, tests/test_estimator.py::test_c_matches_numpy,
    so the two do not differ by more at 1e12 than at 1e14), and bit for bit once T / EA is below the rounding of 1
    (EA = 1e20 N). The NumPy reference the same."""
    states, applied, cmd, angles, rest0, eq = _truth(200, np.inf, 1.0)
    readings = _readings(_drum_sensors(rest0), states, applied, cmd, angles)
    rigid = dataclasses.replace(_elastic(), stiffness=())
    b = _fmu_run(instances(estimator, name="rigid"), readings, rigid.fmu_parameters())
    diff = {}
    for ea in (1e12, 1e14, 1e20):
        stiff = dataclasses.replace(_elastic(), stiffness=(ea,) * N)
        a = _fmu_run(instances(estimator, name=f"stiff{ea:g}"), readings, stiff.fmu_parameters())
        diff[ea] = float(np.max(np.abs(a[:, :6] - b[:, :6])))
    assert 0.0 < diff[1e12] < 1e-7 and 0.0 < diff[1e14] < 1e-7, diff
    assert diff[1e20] == 0.0, diff
    ra = _ref_run(readings, eq, dataclasses.replace(_elastic(), stiffness=(1e12,) * N))
    rb = _ref_run(readings, eq, rigid)
    assert 0.0 < np.max(np.abs(ra[:, :6] - rb[:, :6])) < 1e-7


def test_the_stretch_is_measured(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    """EA = 1e6 N, tensions about 100 N on 3 m cables: the rest lengths are 0.3 mm shorter than the chords. With
    perfect load cells the estimator that stretches them (stiffness = EA) tracks the truth as closely as the rigid
    estimator tracks inextensible cables under the same noise (within 30 %; both under 0.1 mm on average); with the
    default load cells (1 N offset: 3 um of stretch per cable) within twice that; the one that takes the rest
    lengths as chords (stiffness 0) is off by more than ten times that (measured 3.5 mm: the 4-cable robot's pose is
    sensitive to its lengths), the platform estimated too high (the rest lengths say it hangs higher than it
    does)."""
    states, applied, cmd, angles, rest0, _ = _truth(600, EA, 1.0)
    readings = _readings(_drum_sensors(rest0), states, applied, cmd, angles)
    perfect = _readings(_drum_sensors(rest0, load_cell_noise=0.0, load_cell_offset_sigma=0.0), states, applied, cmd,
                        angles)
    rigid_params = dataclasses.replace(_elastic(), stiffness=()).fmu_parameters()
    elastic = _fmu_run(instances(estimator, name="elastic"), readings, _elastic().fmu_parameters())
    exact = _fmu_run(instances(estimator, name="exact"), perfect, _elastic().fmu_parameters())
    rigid = _fmu_run(instances(estimator, name="rigid"), readings, rigid_params)
    s0, a0, c0, g0, r0, _ = _truth(600, np.inf, 1.0)
    base = _fmu_run(instances(estimator, name="base"), _readings(_drum_sensors(r0), s0, a0, c0, g0), rigid_params)
    late = slice(100, None)

    def error(est: np.ndarray, truth: np.ndarray) -> float:
        return float(np.mean(np.linalg.norm(est[late, :3] - truth[late, :3], axis=1)))

    e_el, e_ex, e_rg, e_base = error(elastic, states), error(exact, states), error(rigid, states), error(base, s0)
    assert e_base < 1e-4 and abs(e_ex / e_base - 1.0) < 0.3, (e_ex, e_base)
    assert e_el < 2.0 * e_base and e_rg > 10.0 * e_el, (e_el, e_rg, e_base)
    assert np.mean(rigid[late, 2] - states[late, 2]) > 1e-4
