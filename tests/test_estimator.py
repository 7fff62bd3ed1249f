"""The state estimator FMU cdpr_estimator (fmus/estimator, docs/sensing.md): the C filter against its NumPy
reference (cdpr_cosim.model.estimator) step for step on the sensors' readings of a swinging platform; the limit of
perfect sensors (the filter's model is the plant's: it tracks the truth to rounding); the health flags (forward
kinematics that cannot converge, an innovation too large); the outlier gate (nis_gate) on an encoder glitch;
refused parameters; consistency on a short run (the 50-seed NEES study is in tests/test_sensed_loop.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import FMI2_ERROR, STATE_NAMES, Instance, PlantFMU, extracted_fmu

from cdpr_cosim.model.dynamics import rk4_step
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.estimator import Ekf, EstimatorParams
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.model.sensors import SensorParams, Sensors

H = 1e-3
N = 4
INPUTS = ([f"encoder_length[{i}]" for i in range(1, N + 1)] + ["gyro_x", "gyro_y", "gyro_z"]
          + ["accel_x", "accel_y", "accel_z"] + [f"tension[{i}]" for i in range(1, N + 1)])
ESTIMATE = list(STATE_NAMES) + ["gyro_bias_x", "gyro_bias_y", "gyro_bias_z"]
PERFECT = SensorParams(gyro_noise_psd=0, gyro_bias_sigma=0, gyro_bias_walk_psd=0, accel_noise_psd=0,
                       accel_bias_sigma=0, accel_bias_walk_psd=0, load_cell_noise=0, load_cell_offset_sigma=0,
                       encoder_counts_per_turn=0)


@pytest.fixture(scope="module")
def estimator(tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    return extracted_fmu("cdpr_estimator", tmp_path_factory)


def _readings(o: dict[str, np.ndarray]) -> dict[str, float]:
    return dict(zip(INPUTS, np.concatenate([o["encoder_length"], o["gyro"], o["accel"], o["command"]]), strict=True))


def _scenario(n: int, sensors: SensorParams, force_noise: float, seed: int = 0):  # noqa: ANN202
    """The truth (n + 1, 12) of the platform driven from rest at its equilibrium by tensions varying around the
    equilibrium's with white force noise, and the sensors' readings of it (n + 1 dicts), each with the "command"
    of the step before it: the filter's model is driven by the commanded tensions (the scenarios' default
    model_input), whose error is the force noise, one value per cable held over each step."""
    geom = preset()
    eq = require_equilibrium(geom, 1.0, 1.0, 1.0, 0.0)
    rng = np.random.default_rng(seed)
    s = np.concatenate([eq.pose, np.zeros(6)])
    t = H * np.arange(n)
    cmd = eq.tensions[None, :] * (1.0 + 0.05 * np.sin(2.0 * t[:, None] + np.arange(N)[None, :]))
    sens = Sensors(geom, sensors)
    sens.sample(s, cmd[0], 1.0, noisy=False)
    truth, readings = [s], [{**sens.outputs(), "command": cmd[0]}]
    for k in range(n):
        tau = cmd[k] + rng.normal(0.0, force_noise, N)
        s = rk4_step(geom, s, tau, H)
        sens.sample(s, tau, H)
        truth.append(s)
        readings.append({**sens.outputs(), "command": cmd[k]})
    return np.array(truth), readings, eq


def _fmu_run(inst: Instance, readings: list, params: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    inst.initialize({**params, **_readings(readings[0])})
    rows, nis = [inst.get(ESTIMATE)], [0.0]
    for k in range(1, len(readings)):
        inst.set(_readings(readings[k]))
        inst.step((k - 1) * H, H)
        rows.append(inst.get(ESTIMATE))
        nis.append(float(inst.get(["nis"])[0]))
    return np.array(rows), np.array(nis)


def _ref_run(readings: list, eq, p: EstimatorParams) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    ekf = Ekf(preset(), p)
    o = readings[0]
    ekf.initialize(o["encoder_length"], eq.pose, o["command"])
    rows, nis = [ekf.s[:15].copy()], [0.0]
    for o in readings[1:]:
        ekf.step(H, o["command"], o["encoder_length"], o["gyro"], o["accel"])
        rows.append(ekf.s[:15].copy())  # the FMU outputs pose, rates, bias (not the quantization errors)
        nis.append(ekf.nis)
    return np.array(rows), np.array(nis)


@pytest.mark.parametrize("use_accel", [0, 1])
def test_c_matches_numpy(estimator: PlantFMU, instances, use_accel: int) -> None:  # noqa: ANN001
    truth, readings, eq = _scenario(200, SensorParams(seed=3), 1.0)
    p = EstimatorParams(use_accel=use_accel)
    got, nis = _fmu_run(instances(estimator), readings, p.fmu_parameters())
    want, nis_ref = _ref_run(readings, eq, p)
    scale = np.max(np.abs(want - want[0]), axis=0) + 1e-6
    # rounding (C and NumPy's dynamics differ in the last bits) amplified by the forward-difference Jacobians
    # (eps / 1e-7 = 2e-9 relative in F and H) and by the first steps from rest, where the quantization errors and
    # the pose are nearly indistinguishable: readings changed by 4e-16 m (an ulp of the lengths) move the NumPy
    # filter itself by 6.5e-5 of the range after 5 steps (measured), the C filter differs from it by as much
    assert np.max(np.abs(got - want) / scale) < 2e-4
    assert np.max(np.abs(got[:, :6] - want[:, :6])) < 2e-6  # 2 um, 2 urad (the estimate's error: 0.1 mm)
    np.testing.assert_allclose(nis[1:], nis_ref[1:], rtol=1e-4, atol=1e-6)
    assert np.max(np.abs(got[:, :3] - truth[:, :3])) < 2e-3  # and it estimates: within 2 mm of the truth


def test_perfect_sensors_track_the_truth(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    """No noise, no bias, no quantization, no latency and no force noise: the filter's prediction is the plant's
    own model under the true tensions, so the estimate stays on the truth to rounding."""
    zero = dataclasses.replace(PERFECT, encoder_latency=0, imu_latency=0, load_cell_latency=0)
    truth, readings, _ = _scenario(300, zero, 0.0)
    got, _ = _fmu_run(instances(estimator), readings, {"encoder_latency": 0.0, "imu_latency": 0.0})
    assert np.max(np.abs(got[:, :6] - truth[:, :6])) < 1e-8
    assert np.max(np.abs(got[:, 6:12] - truth[:, 6:12])) < 1e-6


def test_perfect_late_sensors_track_the_truth(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    """As above with the default latencies (encoders 1, IMU 2 samples): the readings are of the states 1 and 2 steps
    back, which the filter gets by running its model backward from the current one; it stays on the truth."""
    late = dataclasses.replace(PERFECT, encoder_latency=1, imu_latency=2)
    truth, readings, _ = _scenario(300, late, 0.0)
    got, _ = _fmu_run(instances(estimator), readings, {"encoder_latency": 1.0, "imu_latency": 2.0})
    assert np.max(np.abs(got[:, :6] - truth[:, :6])) < 1e-8
    assert np.max(np.abs(got[:, 6:12] - truth[:, 6:12])) < 1e-6


@pytest.mark.parametrize("latencies", [(1, 2), (3, 0), (0, 5)])
def test_a_late_reading_is_of_the_state_back(latencies: tuple[int, int]) -> None:
    """The reference's readings of a state now (Ekf.readings_of: the model run backward over the steps since,
    under each step's tensions) are the noise-free readings of the true states encoder_latency and imu_latency
    steps back, the accelerometer's under the tensions of the step that ended there, to the backward RK4's
    truncation (the forward and backward RK4 steps are inverse to O(h^5)); in the first steps the ages are the
    steps taken. A filter that compared a late reading with the current state would be off by the motion since,
    here 1e-5 .. 1e-4 m per sample."""
    le, li = latencies
    truth, readings, eq = _scenario(40, PERFECT, 0.0)
    ekf = Ekf(preset(), EstimatorParams(use_accel=1, encoder_latency=le, imu_latency=li))
    ekf.initialize(readings[0]["encoder_length"], eq.pose, readings[0]["command"])
    ones = np.ones(N)
    worst = 0.0
    for k in range(1, len(readings)):
        ekf.history.append((readings[k]["command"], H))  # the step to k, under the command of the step before it
        got = ekf.readings_of(np.concatenate([truth[k], np.zeros(ekf.ns - 12)]), ones)
        de, di = min(le, k), min(li, k)
        want_e = ekf.measure(np.concatenate([truth[k - de], np.zeros(ekf.ns - 12)]), readings[k - de]["command"])
        want_i = ekf.measure(np.concatenate([truth[k - di], np.zeros(ekf.ns - 12)]), readings[k - di]["command"])
        np.testing.assert_allclose(got[:N], want_e[:N], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[N:], want_i[N:], rtol=0, atol=1e-9)
        moved = np.max(np.abs(ekf.measure(np.concatenate([truth[k], np.zeros(ekf.ns - 12)]), readings[k]["command"])[:N]
                              - want_e[:N]))
        worst = max(worst, moved if de > 0 else 0.0)
    assert worst > 1e-6 or le == 0  # the lengths did move over the latency: the test can tell


def test_health_flags(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    _, readings, eq = _scenario(20, SensorParams(seed=1), 1.0)
    inst = instances(estimator)
    _fmu_run(inst, readings, {})
    assert inst.fmu.getBoolean([inst.vr["healthy"], inst.vr["fk_converged"], inst.vr["innovation_ok"]]) == [True] * 3
    # a cable reading 5 cm long: no pose has these lengths; the filter starts at x0 .. gamma0, flagged
    bad = dict(readings[0])
    bad["encoder_length"] = bad["encoder_length"].copy()
    bad["encoder_length"][0] = 0.05
    inst2 = instances(estimator, name="bad")
    inst2.initialize(_readings(bad))
    assert inst2.fmu.getBoolean([inst2.vr["fk_converged"], inst2.vr["healthy"]]) == [False, False]
    np.testing.assert_allclose(inst2.get(["x", "y", "z"]), eq.pose[:3], atol=1e-12)
    assert inst2.get(["fk_residual"])[0] > 1e-3
    # a 2 cm jump of one encoder: an innovation far beyond nis_max
    jump = _readings(readings[-1])
    jump["encoder_length[2]"] += 0.02
    inst.set(jump)
    inst.step(20 * H, H)
    assert inst.get(["nis"])[0] > 1e3
    assert inst.fmu.getBoolean([inst.vr["innovation_ok"], inst.vr["healthy"]]) == [False, False]


GLITCH_STEP = 150


def _glitched(readings: list, size: float) -> list:
    """The readings with encoder 1 reading ``size`` [m] long for the one step GLITCH_STEP (a sensor glitch)."""
    out = [dict(o) for o in readings]
    out[GLITCH_STEP]["encoder_length"] = out[GLITCH_STEP]["encoder_length"] + size * np.eye(N)[0]
    return out


def _ref_glitch_run(readings: list, eq, gate: float, harmonics: int = 1) -> tuple[np.ndarray, list[bool], Ekf]:  # noqa: ANN001
    """The NumPy filter (default parameters but nis_gate and quantization_harmonics) on the readings: its estimates
    (steps + 1, ns), its health flag of every step and the filter."""
    ekf = Ekf(preset(), EstimatorParams(nis_gate=gate, quantization_harmonics=harmonics))
    ekf.initialize(readings[0]["encoder_length"], eq.pose, readings[0]["command"])
    rows, health = [ekf.s.copy()], [True]
    for o in readings[1:]:
        ekf.step(H, o["command"], o["encoder_length"], o["gyro"], o["accel"])
        rows.append(ekf.s.copy())
        health.append(ekf.healthy)
    return np.array(rows), health, ekf


def test_gate_rejects_an_encoder_glitch() -> None:
    """One encoder reading 5 cm long for one step (nis ~1e8): with the default gate the update is rejected, the
    estimate of that step is the prediction, healthy is false for that step only, and the position stays within
    1 mm of the truth throughout (as without the glitch: 0.58 mm here); without a gate (nis_gate = inf) the
    update throws the estimate off by more than 5 cm and it is still more than 1 cm off 150 steps later."""
    truth, readings, eq = _scenario(300, SensorParams(seed=1), 1.0)
    glitch = _glitched(readings, 0.05)
    clean, _, _ = _ref_glitch_run(readings, eq, EstimatorParams().nis_gate)
    gated, health, ekf = _ref_glitch_run(glitch, eq, EstimatorParams().nis_gate)
    err = np.max(np.abs(gated[:, :3] - truth[:, :3]), axis=1)
    assert ekf.rejected_updates == 1 and ekf.nis < EstimatorParams().nis_max
    assert [k for k, ok in enumerate(health) if not ok] == [GLITCH_STEP]
    assert np.max(err) < 1e-3
    # the rejected step is the prediction from the step before: the clean run differs from it by one update only
    assert np.max(np.abs(gated[:GLITCH_STEP] - clean[:GLITCH_STEP])) == 0.0
    ref = Ekf(preset(), EstimatorParams())
    ref.initialize(readings[0]["encoder_length"], eq.pose, readings[0]["command"])
    assert np.max(np.abs(gated[GLITCH_STEP, :12] - ref.predict_state(gated[GLITCH_STEP - 1], np.maximum(
        glitch[GLITCH_STEP]["command"], 0.0), H)[:12])) == 0.0
    ungated, health_u, ekf_u = _ref_glitch_run(glitch, eq, math.inf)
    err_u = np.max(np.abs(ungated[:, :3] - truth[:, :3]), axis=1)
    assert ekf_u.rejected_updates == 0 and not health_u[GLITCH_STEP]
    assert err_u[GLITCH_STEP] > 0.05 and err_u[-1] > 0.01


def _offset_from_glitch(readings: list, size: float) -> list:
    """The readings with encoder 1 reading ``size`` [m] long from GLITCH_STEP on (a lasting disagreement)."""
    out = [dict(o) for o in readings]
    for o in out[GLITCH_STEP:]:
        o["encoder_length"] = o["encoder_length"] + size * np.eye(N)[0]
    return out


def test_gate_admits_a_lasting_disagreement() -> None:
    """Encoder 1 reading 5 cm long from GLITCH_STEP on: the gate rejects nis_gate_steps (5) updates in a row, then
    applies the next ones whatever their nis, as the filter without a gate does, until one is within the gate (and
    rejects no more here): it does not lock itself out of its sensors
    (the estimate's cable-1 length then follows the reading to within 1 mm); with nis_gate_steps = 0 nothing is
    rejected and the run is the ungated one, bit for bit."""
    from cdpr_cosim.model.dynamics import cable_lengths

    _, readings, eq = _scenario(300, SensorParams(seed=1), 1.0)
    offset = _offset_from_glitch(readings, 0.05)
    rows, health, ekf = _ref_glitch_run(offset, eq, EstimatorParams().nis_gate)
    assert ekf.rejected_updates == EstimatorParams().nis_gate_steps == 5
    assert [k for k, ok in enumerate(health) if not ok][:5] == list(range(GLITCH_STEP, GLITCH_STEP + 5))
    np.testing.assert_array_equal(rows[GLITCH_STEP + 4, :12], ekf.predict_state(rows[GLITCH_STEP + 3], np.maximum(
        offset[GLITCH_STEP + 4]["command"], 0.0), H)[:12])
    assert not np.array_equal(rows[GLITCH_STEP + 5, :12], ekf.predict_state(rows[GLITCH_STEP + 4], np.maximum(
        offset[GLITCH_STEP + 5]["command"], 0.0), H)[:12])  # the sixth applied
    geom = preset()
    assert abs(cable_lengths(geom, rows[-1, :6])[0] - offset[-1]["encoder_length"][0]) < 1e-3
    never = Ekf(preset(), EstimatorParams(nis_gate_steps=0))
    ungated, _, _ = _ref_glitch_run(offset, eq, math.inf)
    never.initialize(offset[0]["encoder_length"], eq.pose, offset[0]["command"])
    for o in offset[1:]:
        never.step(H, o["command"], o["encoder_length"], o["gyro"], o["accel"])
    assert never.rejected_updates == 0 and np.array_equal(never.s, ungated[-1])


@pytest.mark.parametrize("lasting", [False, True])
def test_c_matches_numpy_on_a_gated_step(estimator: PlantFMU, instances, lasting: bool) -> None:  # noqa: ANN001
    """The C filter on the glitched readings (one step; or lasting: 5 rejected in a row, then applied): the same
    rejected steps (innovation_ok false there, rejected_updates counting them) and the same estimates as the NumPy
    reference, to the rounding of test_c_matches_numpy. The lasting disagreement without the quantization error's
    phasor (quantization_harmonics = 0): with it, the re-admitted 5 cm innovation throws the estimate by centimetres
    per step, the phasor turns by thousands of radians per step, and the transient is chaotic (in the NumPy filter
    alone a 1e-13 m change of one reading 50 steps before is 8e-2 of the range 10 steps after the re-admission):
    the two agree to rounding up to it, then part (both recover: test_gate_admits_a_lasting_disagreement)."""
    _, readings, eq = _scenario(GLITCH_STEP + 20, SensorParams(seed=1), 1.0)
    glitch = (_offset_from_glitch if lasting else _glitched)(readings, 0.05)
    harmonics = 0 if lasting else 1
    inst = instances(estimator)
    inst.initialize({"quantization_harmonics": float(harmonics), **_readings(glitch[0])})
    rows, rejected, ok = [inst.get(ESTIMATE)], [0.0], [True]
    for k in range(1, len(glitch)):
        inst.set(_readings(glitch[k]))
        inst.step((k - 1) * H, H)
        rows.append(inst.get(ESTIMATE))
        rejected.append(float(inst.get(["rejected_updates"])[0]))
        ok.append(inst.fmu.getBoolean([inst.vr["innovation_ok"]])[0])
    want, health, ref = _ref_glitch_run(glitch, eq, EstimatorParams().nis_gate, harmonics)
    if lasting:
        assert rejected == [0.0] * GLITCH_STEP + [1.0, 2.0, 3.0, 4.0] + [5.0] * (len(glitch) - GLITCH_STEP - 4)
        assert ref.rejected_updates == 5
        assert [k for k, good in enumerate(ok) if not good] == [k for k, h in enumerate(health) if not h]
    else:
        assert rejected == [0.0] * GLITCH_STEP + [1.0] * (len(glitch) - GLITCH_STEP)
        assert [k for k, good in enumerate(ok) if not good] == [GLITCH_STEP] == [k for k, h in enumerate(health)
                                                                                  if not h]
    got, want = np.array(rows), want[:, :15]
    scale = np.max(np.abs(want - want[0]), axis=0) + 1e-6
    assert np.max(np.abs(got - want) / scale) < 2e-4
    assert np.max(np.abs(got[:, :6] - want[:, :6])) < 2e-6


@pytest.mark.parametrize("name, value", [("encoder_sigma", 0.0), ("nis_max", -1.0), ("nis_gate", 0.0),
                                         ("nis_gate", -1.0), ("nis_gate_steps", 2.5), ("nis_gate_steps", -1.0),
                                         ("use_accel", 0.5), ("quantization_harmonics", 0.5),
                                         ("quantization_harmonics", 2.0), ("phase_diffusion", -1.0),
                                         ("imu_latency", 21.0), ("tension_sigma", -1.0), ("beta0", 1.5707963267948966)])
def test_refused_parameters(estimator: PlantFMU, instances, name: str, value: float) -> None:  # noqa: ANN001
    inst = instances(estimator)
    assert inst.exit_initialization_status({name: value}) == FMI2_ERROR
    assert any(name in m for m in inst.messages(FMI2_ERROR)), inst.messages()


def test_consistent_on_a_short_run(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    """With the default sensors and the paper's force noise (1 N per cable per ms), over the last second of six
    1.5 s runs (six seeds: one run's errors are correlated over a second): the mean nis is that of chi-square with
    7 degrees of freedom within 20 % (the innovations are as large as the filter says), the errors squared over
    the variances the filter reports average between 0.25 and 2 for every coordinate (a filter that is neither
    blind to its errors nor uselessly pessimistic), and nis_max is exceeded in under 1 % of the steps."""
    err2, nis = [], []
    var_names = [f"var_{n}" for n in STATE_NAMES]
    for seed in range(6):
        truth, readings, _ = _scenario(1500, SensorParams(seed=seed), 1.0, seed=seed)
        inst = instances(estimator, name=f"seed{seed}")
        inst.initialize(_readings(readings[0]))
        for k in range(1, len(readings)):
            inst.set(_readings(readings[k]))
            inst.step((k - 1) * H, H)
            if k > 500:
                err2.append((inst.get(STATE_NAMES) - truth[k]) ** 2 / inst.get(var_names))
                nis.append(float(inst.get(["nis"])[0]))
    ratio = np.mean(err2, axis=0)
    assert np.all((ratio > 0.25) & (ratio < 2.0)), ratio.round(2)
    assert 7.0 / 1.2 < np.mean(nis) < 7.0 * 1.2, np.mean(nis)
    assert np.mean(np.array(nis) > EstimatorParams().nis_max) < 0.01


def _white_encoder_nees(estimator: PlantFMU, instances, params: dict[str, float], seeds: range,  # noqa: ANN001
                        n: int = 1500, latency: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The NEES (12 states) of the filter after its first 0.5 s, each run's row mean over ``seeds`` (rows,), on
    readings ``latency`` (encoders, IMU) samples old (default none) whose encoder lengths carry a white Gaussian
    error of exactly the encoder_sigma the filter is given (no quantization): the filter's noise model is the
    truth's."""
    zero = dataclasses.replace(PERFECT, gyro_noise_psd=SensorParams().gyro_noise_psd, encoder_latency=latency[0],
                               imu_latency=latency[1], load_cell_latency=0)
    sigma = params["encoder_sigma"]
    rows = []
    for seed in seeds:
        truth, readings, _ = _scenario(n, dataclasses.replace(zero, seed=seed), 1.0, seed=seed)
        rng = np.random.default_rng(100 + seed)
        inst = instances(estimator, name=f"white{seed}")
        inst.initialize({**params, **_readings(readings[0])})
        nees = []
        for k in range(1, len(readings)):
            o = dict(readings[k])
            o["encoder_length"] = o["encoder_length"] + rng.normal(0.0, sigma, N)
            inst.set({**_readings(o), **{f"true_{v}": x for v, x in zip(STATE_NAMES, truth[k], strict=True)}})
            inst.step((k - 1) * H, H)
            if k > 500:
                nees.append(float(inst.get(["nees"])[0]))
        rows.append(nees)
    return np.mean(rows, axis=0)


@pytest.mark.slow
def test_consistent_with_the_noise_it_assumes(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    """Encoder errors white of exactly encoder_sigma (5.5 um: q / sqrt(12) of the 16384-count encoder), the gyro's
    white noise, the tension error of tension_sigma, no latency: the filter's model is the truth's, and the NEES of
    its 12 pose and rate states, averaged over 8 seeds and the last second of 1.5 s, is that of chi-square with 12
    degrees of freedom within 10 % (measured: 11.62). With the former default accel_process_sigma = 1e-4, a white
    acceleration of every coordinate that puts process noise into the directions no cable tension reaches, it is
    more than 10 % too low, conservative (measured: 10.39). Slow: 16 runs of 1.5 s, about 25 s."""
    params = {"encoder_quantum": 0.0, "encoder_sigma": 2 * np.pi * 0.05 / 16384 / np.sqrt(12.0),
              "encoder_latency": 0.0, "imu_latency": 0.0}
    mean = float(np.mean(_white_encoder_nees(estimator, instances, params, range(8))))
    assert abs(mean / 12.0 - 1.0) < 0.1, mean
    former = float(np.mean(_white_encoder_nees(estimator, instances, {**params, "accel_process_sigma": 1e-4},
                                               range(8))))
    assert former < 0.9 * 12.0, former


@pytest.mark.slow
def test_consistent_with_late_readings(estimator: PlantFMU, instances) -> None:  # noqa: ANN001
    """As test_consistent_with_the_noise_it_assumes, with the default latencies (encoders 1, IMU 2 samples) in the
    sensors and the filter, 24 seeds: the NEES is that of chi-square with 12 degrees of freedom within 7 %. A length
    read a sample late also depends on the rates (by -h dL/dX): the filter's model of it is h(f^-d(s)), the model
    run backward from the current state, and its Jacobian; the former one, h at the kept estimate of that step
    with the current state's Jacobian, was optimistic here by more than 7 % (measured: 13.14 against 11.73 now).
    Slow: 24 runs of 1.5 s, about 15 s."""
    params = {"encoder_quantum": 0.0, "encoder_sigma": 2 * np.pi * 0.05 / 16384 / np.sqrt(12.0),
              "encoder_latency": 1.0, "imu_latency": 2.0}
    mean = float(np.mean(_white_encoder_nees(estimator, instances, params, range(24), latency=(1, 2))))
    assert abs(mean / 12.0 - 1.0) < 0.07, mean
