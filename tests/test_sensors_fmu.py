"""The sensors FMU cdpr_sensors (fmus/sensors, docs/sensing.md) against its NumPy reference
(cdpr_cosim.model.sensors) sample for sample with the same seed; the physics of its noise-free readings (the
gyro is the body rate, the accelerometer reads R^T g e_z at rest, the encoder is within half a count of the
length); the noise's statistics against the densities; latencies; refused parameters; FMU-state round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import FMI2_ERROR, STATE_NAMES, PlantFMU, extracted_fmu

from cdpr_cosim.model.dynamics import cable_lengths, rk4_step, rotation
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.model.sensors import SensorParams, Sensors, true_imu

H = 1e-3
N = 4
TENSIONS = tuple(f"tension[{i}]" for i in range(1, N + 1))
OUT = (tuple(f"encoder_length[{i}]" for i in range(1, N + 1)) + ("gyro_x", "gyro_y", "gyro_z")
       + ("accel_x", "accel_y", "accel_z") + tuple(f"load_cell[{i}]" for i in range(1, N + 1)))


@pytest.fixture(scope="module")
def sensors(tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    return extracted_fmu("cdpr_sensors", tmp_path_factory)


def _motion(n: int) -> tuple[np.ndarray, np.ndarray]:
    """States (n + 1, 12) of the platform swinging from a push off its equilibrium under tensions (n, 4) that
    vary around the equilibrium's (the NumPy plant, RK4 at H)."""
    geom = preset()
    eq = require_equilibrium(geom, 1.0, 1.0, 1.0, 0.0)
    s = np.concatenate([eq.pose, [0.05, -0.03, 0.02, 0.1, -0.05, 0.02]])
    t = H * np.arange(n)
    tau = eq.tensions[None, :] * (1.0 + 0.05 * np.sin(7.0 * t[:, None] + np.arange(4)[None, :]))
    states = [s]
    for k in range(n):
        s = rk4_step(geom, s, tau[k], H)
        states.append(s)
    return np.array(states), tau


def _run(inst, states: np.ndarray, tau: np.ndarray, params: dict[str, float]) -> np.ndarray:  # noqa: ANN001
    """The FMU's readings: the initial one (inputs states[0], tau[0]) and one per step (inputs states[k + 1],
    tau[k], as the plant-first Gauss-Seidel order sets them)."""
    inst.initialize({**params, **dict(zip(STATE_NAMES, states[0], strict=True)),
                     **dict(zip(TENSIONS, tau[0], strict=True))})
    rows = [inst.get(OUT)]
    for k in range(len(tau)):
        inst.set({**dict(zip(STATE_NAMES, states[k + 1], strict=True)), **dict(zip(TENSIONS, tau[k], strict=True))})
        inst.step(k * H, H)
        rows.append(inst.get(OUT))
    return np.array(rows)


def _reference(states: np.ndarray, tau: np.ndarray, p: SensorParams) -> np.ndarray:
    ref = Sensors(preset(), p)
    ref.sample(states[0], tau[0], 1.0, noisy=False)
    rows = []

    def row() -> np.ndarray:
        o = ref.outputs()
        return np.concatenate([o["encoder_length"], o["gyro"], o["accel"], o["load_cell"]])

    rows.append(row())
    for k in range(len(tau)):
        ref.sample(states[k + 1], tau[k], H)
        rows.append(row())
    return np.array(rows)


@pytest.mark.parametrize("seed", [0, 7])
def test_fmu_matches_reference(sensors: PlantFMU, instances, seed: int) -> None:  # noqa: ANN001
    states, tau = _motion(300)
    p = SensorParams(seed=seed, encoder_latency=3, imu_latency=0, load_cell_latency=5)
    got = _run(instances(sensors), states, tau, p.fmu_parameters())
    want = _reference(states, tau, p)
    np.testing.assert_allclose(got[:, :N], want[:, :N], rtol=0, atol=1e-12)  # encoders: the same counts
    np.testing.assert_allclose(got[:, N:], want[:, N:], rtol=1e-9, atol=1e-9)


def test_noise_free_readings_are_the_physics(sensors: PlantFMU, instances) -> None:  # noqa: ANN001
    """No noise, no bias, no latency: the encoder within half a count of the length, the gyro R^T E theta_dot
    (computed independently from the rotation's derivative), the accelerometer R^T (p'' + g e_z); at rest g
    along the body's vertical."""
    states, tau = _motion(50)
    zero = {k: 0.0 for k in ("gyro_noise_psd", "gyro_bias_sigma", "gyro_bias_walk_psd", "accel_noise_psd",
                             "accel_bias_sigma", "accel_bias_walk_psd", "load_cell_noise", "load_cell_offset_sigma",
                             "encoder_latency", "imu_latency", "load_cell_latency")}
    got = _run(instances(sensors), states, tau, zero)
    geom = preset()
    q = SensorParams().quantum
    for k in (10, 30, 49):
        s = states[k]
        L = cable_lengths(geom, s[:6])
        assert np.all(np.abs(got[k, :N] - L) <= q / 2 * (1 + 1e-9))
        # body rate from dR/dt: [w]x = R^T dR/dt, by central differences of R along the motion (O(H^2))
        dR = (rotation(states[k + 1][3:6]) - rotation(states[k - 1][3:6])) / (2 * H)
        W = rotation(s[3:6]).T @ dR
        np.testing.assert_allclose(got[k, N:N + 3], [W[2, 1], W[0, 2], W[1, 0]], rtol=0, atol=1e-5)
        w, f = true_imu(geom, s, tau[k - 1])
        np.testing.assert_allclose(got[k, N + 3:N + 6], f, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(got[k, N + 6:], tau[k - 1], rtol=0, atol=1e-12)
    # at rest in the equilibrium: the specific force is g along the body's z seen from a tilted body
    eq = require_equilibrium(geom, 1.0, 1.0, 1.0, 0.0)
    _, f = true_imu(geom, np.concatenate([eq.pose, np.zeros(6)]), eq.tensions)
    np.testing.assert_allclose(f, rotation(eq.pose[3:]).T @ [0, 0, geom.g], atol=1e-9)


def test_noise_statistics(sensors: PlantFMU, instances) -> None:  # noqa: ANN001
    """At rest, no bias: the per-sample standard deviations are sqrt(noise_psd / h) (gyro, accelerometer) and
    load_cell_noise, within the sampling error of 2000 samples (5 %)."""
    geom = preset()
    eq = require_equilibrium(geom, 1.0, 1.0, 1.0, 0.0)
    n = 2000
    states = np.tile(np.concatenate([eq.pose, np.zeros(6)]), (n + 1, 1))
    tau = np.tile(eq.tensions, (n, 1))
    p = {"gyro_bias_sigma": 0.0, "gyro_bias_walk_psd": 0.0, "accel_bias_sigma": 0.0, "accel_bias_walk_psd": 0.0,
         "load_cell_offset_sigma": 0.0, "seed": 3.0}
    got = _run(instances(sensors), states, tau, p)[1:]
    d = SensorParams()
    _, f = true_imu(geom, states[0], tau[0])
    assert np.all(np.abs(np.std(got[:, N:N + 3], axis=0) / math.sqrt(d.gyro_noise_psd / H) - 1) < 0.05)
    assert np.all(np.abs(np.std(got[:, N + 3:N + 6] - f, axis=0) / math.sqrt(d.accel_noise_psd / H) - 1) < 0.05)
    assert np.all(np.abs(np.std(got[:, N + 6:], axis=0) / d.load_cell_noise - 1) < 0.05)
    assert np.all(np.abs(np.mean(got[:, N:N + 3], axis=0)) < 4 * math.sqrt(d.gyro_noise_psd / H / n))
    # different seeds, different noise; the same seed, the same bits
    again = _run(instances(sensors), states[:11], tau[:10], p)[1:]
    np.testing.assert_array_equal(again, got[:10])
    other = _run(instances(sensors), states[:11], tau[:10], {**p, "seed": 4.0})[1:]
    assert not np.any(other[3:, N:] == got[3:10, N:])  # (the first rows: the noise-free initial sample, latency)


@pytest.mark.parametrize("name, value", [("seed", -1.0), ("seed", 0.5), ("encoder_latency", 21.0),
                                         ("imu_latency", 1.5), ("drum_radius", 0.0), ("gyro_noise_psd", -1e-3),
                                         ("length_source", 3.0), ("mass", 0.0)])
def test_refused_parameters(sensors: PlantFMU, instances, name: str, value: float) -> None:  # noqa: ANN001
    inst = instances(sensors)
    assert inst.exit_initialization_status({name: value}) == FMI2_ERROR
    assert any(name in m for m in inst.messages(FMI2_ERROR)), inst.messages()


def test_fmu_state_round_trip(sensors: PlantFMU, instances) -> None:  # noqa: ANN001
    """An FMU state restores the noise stream and the latency buffers: the continuation is the same bits."""
    states, tau = _motion(40)
    inst = instances(sensors)
    inst.initialize(dict(zip(STATE_NAMES, states[0], strict=True)))
    for k in range(20):
        inst.set(dict(zip(STATE_NAMES, states[k + 1], strict=True)))
        inst.step(k * H, H)
    blob = inst.serialized_state()

    def tail() -> np.ndarray:
        rows = []
        for k in range(20, 40):
            inst.set(dict(zip(STATE_NAMES, states[k + 1], strict=True)))
            inst.step(k * H, H)
            rows.append(inst.get(OUT))
        return np.array(rows)

    first = tail()
    inst.restore(blob)
    np.testing.assert_array_equal(tail(), first)
