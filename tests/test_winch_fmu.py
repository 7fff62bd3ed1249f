"""The winch drive FMU cdpr_winch (fmus/winch, docs/winch.md): the spin-up against its closed form, the energy
balance with Coulomb friction, the C code against the NumPy reference (cdpr_cosim.model.winch), torque clipping,
refused parameters, FMI 3.0 against FMI 2.0, FMU states, validation and the export command."""

from __future__ import annotations

import ctypes
import math
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import FMI2_ERROR, FMI2_OK, Instance, PlantFMU, extracted_fmu
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cdpr_cosim import cli
from cdpr_cosim.fmu.build import build_fmu, fmu_path
from cdpr_cosim.fmu.catalog import EXPORT_TARGETS, FMU_NAMES, INSTANCES, SOURCE_DIRS
from cdpr_cosim.model.winch import WinchParams, simulate

H = 1e-3
STATE = ("drum_angle", "drum_speed", "motor_work", "friction_loss")
OUTPUTS = STATE + ("rest_length", "rest_length_rate", "applied_torque")


@pytest.fixture(scope="module")
def winch(tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    return extracted_fmu("cdpr_winch", tmp_path_factory)


@pytest.fixture
def make(winch: PlantFMU, instances):  # noqa: ANN001
    return lambda name="winch": instances(winch, name=name)


def _saturated(inst: Instance) -> bool:
    buf = (ctypes.c_int * 1)()
    assert inst.raw("fmi2GetBoolean", inst.vrs(["saturated"]), 1, buf) == FMI2_OK
    return bool(buf[0])


def _inputs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Time-varying inputs (a new value every step): a tension around a 30 kg platform's share and a torque
    around the one holding it (r T / n) that reverses the drum every half second or so, with two 5 ms pulses of
    +-5 N m that clip (torque_max 3.8 N m); the drum stays below 35 rad/s (1.7 m/s of cable)."""
    p = WinchParams()
    t = H * np.arange(n)
    tension = 75.0 + 20.0 * np.sin(3.1 * t + 0.4)
    torque = p.drum_radius * tension / p.gear_ratio + 0.14 * np.sin(2 * np.pi * t) + 0.02 * np.sin(13.0 * t)
    torque[400:405] = 5.0
    torque[1400:1405] = -5.0
    return torque, tension


def _run(inst: Instance, torque: np.ndarray, tension: np.ndarray, t0: float = 0.0) -> np.ndarray:
    """Rows of OUTPUTS after each step (inputs set before it)."""
    rows = []
    t = t0
    for k in range(len(torque)):
        inst.set({"motor_torque": float(torque[k]), "tension": float(tension[k])})
        inst.step(t, H)
        t += H
        rows.append(inst.get(OUTPUTS))
    return np.array(rows)


# ---------------------------------------------------------------------------------------- registration

def test_registered_beside_the_closed_loop_not_in_it() -> None:
    assert SOURCE_DIRS["cdpr_winch"] == "winch" and EXPORT_TARGETS["winch"] == "cdpr_winch"
    assert INSTANCES == ("plant", "controller", "trajectory") and "cdpr_winch" not in FMU_NAMES.values()


def test_build_fmu_and_validation(winch: PlantFMU, tmp_path: Path) -> None:
    out = build_fmu("cdpr_winch", tmp_path / "w.fmu")
    for path in (winch.archive, out, fmu_path("cdpr_winch", fmi_version="3.0")):
        assert validate_fmu(str(path)) == [], path
    md = read_model_description(str(out))
    assert md.coSimulation.modelIdentifier == "cdpr_winch"
    assert {v.name: v.unit for v in md.modelVariables if v.type == "Real"}["motor_work"] == "J"


# ---------------------------------------------------------------------------------------- 1. spin-up

@pytest.mark.parametrize("viscous", [0.02, 0.0])
def test_constant_torque_spin_up_matches_the_closed_form(make, viscous: float) -> None:
    """Coulomb friction off, constant T and tau: J theta'' = r T - n tau - c theta', theta(0) = theta'(0) = 0, so
    with a = (r T - n tau) / J, b = c / J: theta' = a / b (1 - e^{-b t}), theta = a / b^2 (e^{-b t} - 1) + a t / b
    (c = 0: theta' = a t, theta = a t^2 / 2). RK4 at 1e-4 s over 2 s."""
    p = WinchParams(viscous_friction=viscous, coulomb_friction=0.0)
    T, tau = 100.0, 0.2
    inst = make().initialize({"viscous_friction": viscous, "coulomb_friction": 0.0})
    rows = _run(inst, np.full(2000, tau), np.full(2000, T))
    t = H * np.arange(1, 2001)
    a = (p.drum_radius * T - p.gear_ratio * tau) / p.inertia
    if viscous > 0:
        b = viscous / p.inertia
        theta = a / b**2 * (np.expm1(-b * t) + b * t)  # = a/b^2 (e^{-bt} - 1) + a t / b, without cancellation
        speed = -a / b * np.expm1(-b * t)
    else:
        theta, speed = a * t**2 / 2, a * t
    err_theta = np.max(np.abs(rows[:, 0] - theta) / np.abs(theta))
    err_speed = np.max(np.abs(rows[:, 1] - speed) / np.abs(speed))
    print(f"spin-up c = {viscous}: max relative error theta {err_theta:.3g}, speed {err_speed:.3g}, "
          f"theta(2 s) = {theta[-1]:.6g} rad")
    assert err_theta < 1e-9 and err_speed < 1e-9
    np.testing.assert_allclose(rows[:, 4], p.rest_length_start + p.drum_radius * theta, rtol=1e-9)
    np.testing.assert_allclose(rows[:, 5], p.drum_radius * speed, rtol=1e-9)
    assert rows[-1, 1] > 100.0  # it did spin up: a / b = 150 rad/s terminal speed with c = 0.02


# ---------------------------------------------------------------------------------------- 2. energy

def test_energy_balance_with_coulomb_friction(make) -> None:
    """motor_work + the cable's work on the drum = kinetic energy change + friction_loss, with the default
    (Coulomb) friction, a torque that reverses the drum and clips. The tension is held over each step, so the
    cable's work over step k is r T_k (theta_{k+1} - theta_k) exactly; the FMU's two integrals come from RK4."""
    p = WinchParams()
    torque, tension = _inputs(3000)
    inst = make().initialize()
    rows = _run(inst, torque, tension)
    theta = np.concatenate([[0.0], rows[:, 0]])
    cable_work = np.cumsum(p.drum_radius * tension * np.diff(theta))
    kinetic = 0.5 * p.inertia * rows[:, 1] ** 2
    residual = rows[:, 2] + cable_work - kinetic - rows[:, 3]
    scale = np.sum(np.abs(p.drum_radius * tension * np.diff(theta))) + rows[-1, 3]  # energy throughput
    reversals = np.count_nonzero(np.diff(np.sign(rows[:, 1])))
    print(f"energy: max |residual| {np.max(np.abs(residual)):.3g} J of a throughput {scale:.4g} J "
          f"(relative {np.max(np.abs(residual)) / scale:.3g}); friction_loss {rows[-1, 3]:.4g} J, "
          f"{reversals} reversals of the drum")
    assert reversals >= 4 and rows[-1, 3] > 1.0  # the test exercises Coulomb friction through w = 0
    assert np.all(np.diff(rows[:, 3]) >= 0.0)  # friction only dissipates
    assert np.max(np.abs(residual)) < 1e-9 * scale


# ---------------------------------------------------------------------------------------- 3. reference

def test_c_matches_the_numpy_reference(make) -> None:
    params = {"drum_radius": 0.04, "gear_ratio": 7.0, "motor_inertia": 2e-4, "drum_inertia": 3e-3,
              "viscous_friction": 0.05, "coulomb_friction": 0.5, "coulomb_speed": 0.1, "torque_max": 3.0,
              "rest_length_start": 1.7, "integrator_step": 3e-4}  # 4 substeps of 2.5e-4 s per step
    p = WinchParams(**params)
    torque, tension = _inputs(2500)
    inst = make().initialize(params)
    rows = _run(inst, torque, tension)
    ref = simulate(p, H, torque, tension)
    expected = np.column_stack([ref.state[1:], ref.rest_length[1:], ref.rest_length_rate[1:], ref.applied[:-1]])
    scale = np.max(np.abs(expected), axis=0)
    err = np.max(np.abs(rows - expected), axis=0) / scale
    print(f"C vs NumPy: max error / max |value| per output {dict(zip(OUTPUTS, err.round(20), strict=True))}, "
          f"bit for bit: {rows.tobytes() == expected.tobytes()}")
    assert np.all(err <= 1e-12)
    assert np.any(ref.saturated) and not np.all(ref.saturated)


# ---------------------------------------------------------------------------------------- 4. clipping, refusals

def test_torque_is_clipped_and_flagged(make) -> None:
    limit = WinchParams().torque_max
    runs = {}
    for torque in (10.0, limit, -10.0, -limit, 3.7):
        inst = make(f"tau{torque}").initialize({"tension": 80.0})
        inst.set({"motor_torque": torque})
        assert _saturated(inst) == (abs(torque) > limit)
        assert inst.get(["applied_torque"])[0] == max(-limit, min(limit, torque))
        runs[torque] = _run(inst, np.full(200, torque), np.full(200, 80.0))
        assert _saturated(inst) == (abs(torque) > limit)
    np.testing.assert_array_equal(runs[10.0], runs[limit])
    np.testing.assert_array_equal(runs[-10.0], runs[-limit])
    assert runs[10.0][-1, 1] < runs[3.7][-1, 1] < 0  # reeling in, faster with more torque
    inst = make("switch").initialize()
    inst.set({"motor_torque": 5.0})
    assert _saturated(inst)
    inst.set({"motor_torque": 1.0})
    assert not _saturated(inst)


BAD = [("drum_radius", 0.0), ("drum_radius", -1.0), ("gear_ratio", 0.0), ("motor_inertia", -1e-5),
       ("drum_inertia", -1e-3), ("viscous_friction", -0.01), ("coulomb_friction", -0.1), ("coulomb_speed", 0.0),
       ("torque_max", 0.0), ("rest_length_start", 0.0), ("integrator_step", 0.0), ("integrator_step", -1e-3)]


@pytest.mark.parametrize(("name", "value"), BAD)
def test_bad_parameter_is_refused_naming_it(make, name: str, value: float) -> None:
    inst = make()
    assert inst.exit_initialization_status({name: value}) == FMI2_ERROR
    errors = inst.errors()
    assert len(errors) == 1 and f"'{name}'" in errors[0].message, inst.messages()
    inst.set({name: getattr(WinchParams(), name)})  # corrected, the same instance initializes
    assert inst.raw("fmi2ExitInitializationMode") == FMI2_OK
    inst.step(0.0, H)


def test_zero_inertia_and_non_finite_values_are_refused(make) -> None:
    inst = make()
    assert inst.exit_initialization_status({"motor_inertia": 0.0, "drum_inertia": 0.0}) == FMI2_ERROR
    assert len(inst.errors()) == 1 and "'drum_inertia'" in inst.errors()[0].message
    for value in (math.inf, math.nan):  # never stored: the wrapper refuses a non-finite Real
        assert inst.set_real_status({"drum_radius": value}) == FMI2_ERROR
        assert "'drum_radius'" in inst.errors()[-1].message


def test_the_defaults_hold_the_cable_at_rest(make) -> None:
    """The default inputs balance: gear_ratio * motor_torque = drum_radius * tension (10 * 0.375 = 0.05 * 75)."""
    inst = make().initialize()
    for k in range(100):
        inst.step(k * H, H)
    assert inst.get(STATE).tolist() == [0.0, 0.0, 0.0, 0.0] and inst.get(["rest_length"])[0] == 2.0


def test_a_step_too_long_for_the_friction_smoothing_is_warned_about(make) -> None:
    inst = make().initialize({"coulomb_speed": 1e-4, "integrator_step": 1e-3})  # (0.02 + 3000) / 0.011 * 1e-3
    assert any("RK4 may be unstable" in w.message for w in inst.warnings()), inst.messages()
    assert not make("defaults").initialize().warnings()


def test_huge_inputs_are_discarded_with_the_state_kept(make) -> None:
    inst = make().initialize()
    rows = _run(inst, np.full(10, 1.0), np.full(10, 50.0))
    inst.set({"tension": 1e300})
    assert inst.do_step_status(10 * H, H) == 2  # fmi2Discard
    np.testing.assert_array_equal(inst.get(OUTPUTS), rows[-1])


# ---------------------------------------------------------------------------------------- 5. FMI 3.0, states

def test_fmi3_gives_the_fmi2_trajectory_bit_for_bit(make, tmp_path: Path) -> None:
    from fmpy.fmi3 import FMU3Slave

    torque, tension = _inputs(1500)
    fmi2 = _run(make().initialize(), torque, tension)
    path = fmu_path("cdpr_winch", fmi_version="3.0")
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0"
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path), str(tmp_path / "u")),
                    modelIdentifier="cdpr_winch", instanceName="winch3")
    fmu.instantiate()
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        rows, t = [], 0.0
        for k in range(len(torque)):
            fmu.setFloat64([vr["motor_torque"], vr["tension"]], [float(torque[k]), float(tension[k])])
            fmu.doStep(t, H)
            t += H
            rows.append(fmu.getFloat64([vr[n] for n in OUTPUTS]))
        assert fmu.getBoolean([vr["saturated"]]) == [abs(torque[-1]) > WinchParams().torque_max]
        state = fmu.getFMUState()
        again = []
        for _ in range(2):
            fmu.setFMUState(state)
            fmu.doStep(t, H)
            again.append(fmu.getFloat64([vr[n] for n in OUTPUTS]))
        fmu.freeFMUState(state)
        assert again[0] == again[1]
    finally:
        fmu.terminate()
        fmu.freeInstance()
    assert np.array(rows).tobytes() == fmi2.tobytes()


def test_fmu_state_round_trip_continues_bit_for_bit(make) -> None:
    torque, tension = _inputs(1000)
    straight = _run(make("straight").initialize(), torque, tension)
    inst = make("saved").initialize()
    _run(inst, torque[:500], tension[:500])
    blob = inst.serialized_state()
    first = _run(inst, torque[500:], tension[500:], 500 * H)
    inst.restore(blob)
    second = _run(inst, torque[500:], tension[500:], 500 * H)
    other = make("other").initialize()
    other.restore(blob)
    third = _run(other, torque[500:], tension[500:], 500 * H)
    assert first.tobytes() == straight[500:].tobytes() == second.tobytes() == third.tobytes()


# ---------------------------------------------------------------------------------------- 6. export

def test_export_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for version in ("2.0", "3.0"):
        out = tmp_path / f"winch{version[0]}.fmu"
        assert cli.main(["export", "winch", "--out", str(out), "--fmi", version, "--param", "drum_radius=0.06"]) == 0
        assert validate_fmu(str(out)) == []
        md = read_model_description(str(out))
        assert md.fmiVersion == version
        assert {v.name: v.start for v in md.modelVariables}["drum_radius"] in ("0.06", 0.06)
        page = zipfile.ZipFile(out).read("documentation/index.html").decode()
        assert "paying cable out" in page and "anchor" not in page  # the winch's conventions, not the CDPR's
    capsys.readouterr()
    bad = tmp_path / "bad.fmu"
    assert cli.main(["export", "winch", "--out", str(bad), "--param", "drum_radius=-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drum_radius" in err[0], err
    assert not bad.exists()
    # a value the table's bounds allow but the FMU refuses: caught by the trial initialization, nothing written
    assert cli.main(["export", "winch", "--out", str(bad), "--param", "drum_radius=0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drum_radius" in err[0], err
    assert not bad.exists()
