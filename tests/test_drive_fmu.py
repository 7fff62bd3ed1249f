"""The drive FMU cdpr_drive (fmus/drive, docs/drive.md): its law against the NumPy reference, the winch's static
balance, the co-simulated drive-winch-cable loop against its exact linear map (cdpr_cosim.model.drive), a
tension command settling with the winch's Coulomb friction on, refused parameters, validation, export."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import FMI2_ERROR, FMI2_OK, PlantFMU, extracted_fmu
from fmpy.validation import validate_fmu

from cdpr_cosim import cli
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.model.drive import (
    DriveParams,
    coupled_loop,
    coupled_loop_matrix,
    delayed_loop_matrix,
    motor_torque,
    sampled_loop,
)
from cdpr_cosim.model.winch import WinchParams

INPUTS = ("tension_command", "tension", "drum_speed", "cable_length_rate")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, PlantFMU]:
    return {name: extracted_fmu(name, tmp_path_factory) for name in ("cdpr_drive", "cdpr_winch")}


@pytest.fixture
def make(fmus: dict[str, PlantFMU], instances):  # noqa: ANN001
    return lambda name: instances(fmus[name], name=name)


def test_the_law_matches_the_numpy_reference(make) -> None:
    drive = make("cdpr_drive").initialize()
    p = DriveParams()
    rng = np.random.default_rng(4)
    for _ in range(50):
        values = dict(zip(INPUTS, (rng.uniform(1, 500), rng.uniform(1, 500), rng.uniform(-30, 30),
                                   rng.uniform(-2, 2)), strict=True))
        drive.set(values)
        expected = motor_torque(p, *values.values(), integral=0.0)
        assert drive.get(["motor_torque"])[0] == pytest.approx(expected, rel=1e-14, abs=1e-14)


def test_the_inertia_feed_forward_follows_the_chords_acceleration(make) -> None:
    drive = make("cdpr_drive").initialize()
    p = DriveParams()
    drive.set({"cable_length_rate": 0.10})
    drive.step(0.0, 1e-3)
    drive.set({"cable_length_rate": 0.11})  # 10 m/s^2 over the step
    expected = motor_torque(p, 75.0, 75.0, 0.0, 0.11, integral=0.0, chord_acceleration=10.0)
    assert drive.get(["chord_acceleration"])[0] == pytest.approx(10.0, rel=1e-12)
    assert drive.get(["motor_torque"])[0] == pytest.approx(expected, rel=1e-13)
    assert expected < motor_torque(p, 75.0, 75.0, 0.0, 0.11, integral=0.0)  # pays out: less reel-in torque


def test_at_rest_it_is_the_winchs_static_balance(make) -> None:
    drive = make("cdpr_drive").initialize({"tension_command": 120.0, "tension": 120.0})
    w = WinchParams()
    assert drive.get(["motor_torque"])[0] == pytest.approx(w.drum_radius * 120.0 / w.gear_ratio, rel=1e-15)


def _coupled_run(make, stiffness: float, h: float, steps: int, coulomb: float, command: float, start: float,
                 drive_values: dict | None = None, jacobi: bool = False) -> np.ndarray:
    """Drive and winch FMUs closed through a cable of axial stiffness ``stiffness`` [N/m] to a fixed point (in
    Python: T = start + k (l0_start - l0)), exchanging every ``h`` with everything held over the step, as the
    master does (``jacobi``: the drive's torque read before its inputs are set, one exchange late); rows
    [e, w, I] at each exchange point (e = T - command)."""
    friction = {"coulomb_friction": coulomb}
    drive = make("cdpr_drive").initialize({**friction, **(drive_values or {})})
    winch = make("cdpr_winch").initialize({**friction, "integrator_step": h / 20})
    l0_start = winch.get(["rest_length"])[0]
    rows, t = [], 0.0
    for _ in range(steps + 1):
        l0, w = winch.get(["rest_length", "drum_speed"])
        tension = start + stiffness * (l0_start - l0)
        late = drive.get(["motor_torque"])[0]
        drive.set({"tension_command": command, "tension": tension, "drum_speed": w, "cable_length_rate": 0.0})
        rows.append((tension - command, w, drive.get(["tension_error_integral"])[0]))
        winch.set({"motor_torque": late if jacobi else drive.get(["motor_torque"])[0], "tension": tension})
        drive.step(t, h)
        winch.step(t, h)
        t += h
    return np.array(rows)


@pytest.mark.parametrize(("stiffness", "h", "steps", "error"), [(5e5, 1e-3, 300, 10.0), (2e6, 1e-3, 300, 10.0),
                                                               (2e6, 3e-3, 10, 1e-3)])
def test_the_cosimulated_loop_is_its_exact_linear_map(make, stiffness: float, h: float, steps: int,
                                                      error: float) -> None:
    """Without Coulomb friction the loop is linear: the FMUs' exchange points follow Phi^k x0 of
    coupled_loop_matrix to the winch's RK4 accuracy, stable or not (2e6 N/m at 3 ms grows: a small error, so
    that the torque stays below the winch's limit, where the loop is no longer linear)."""
    rows = _coupled_run(make, stiffness, h, steps, coulomb=0.0, command=100.0 + error, start=100.0)
    drive, winch = DriveParams(coulomb_friction=0.0), WinchParams(coulomb_friction=0.0)
    phi = coupled_loop_matrix(drive, winch, stiffness, h)
    x, predicted = rows[0].copy(), [rows[0]]
    for _ in range(len(rows) - 1):
        x = phi @ x
        predicted.append(x)
    predicted = np.array(predicted)
    scale = np.abs(predicted).max(axis=0)
    assert np.abs(rows - predicted).max(axis=0) / scale == pytest.approx(0.0, abs=1e-6)  # RK4 at h / 20
    radius = np.abs(coupled_loop(drive, winch, stiffness, h)).max()
    assert (np.abs(rows[-1, 0]) > 10 * error) == (radius > 1.0)


@pytest.mark.parametrize(("h", "steps"), [(1e-3, 40), (3e-3, 10)])  # stable; unstable (few steps: no saturation)
def test_the_jacobi_loop_is_its_delayed_linear_map(make, h: float, steps: int) -> None:
    """With the drive's torque one exchange late (Jacobi), the FMUs' exchange points follow
    delayed_loop_matrix. The drive starts with the first exchange's inputs as its start values, so the torque
    before the first exchange is the one of that state (x_-1 = x_0)."""
    rows = _coupled_run(make, 5e5, h, steps, coulomb=0.0, command=100.001, start=100.0, jacobi=True,
                        drive_values={"tension_command": 100.001, "tension": 100.0})
    phi = delayed_loop_matrix(DriveParams(coulomb_friction=0.0), WinchParams(coulomb_friction=0.0), 5e5, h)
    T = np.array([[-5e5 * 0.05, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # [s, w, I] -> [e, w, I]
    x = np.zeros(6)
    x[:3] = x[3:] = np.linalg.solve(T, rows[0])
    predicted = []
    for _ in range(len(rows)):
        predicted.append(T @ x[:3])
        x = phi @ x
    predicted = np.array(predicted)
    scale = np.abs(predicted).max(axis=0)
    assert np.abs(rows - predicted).max(axis=0) / scale == pytest.approx(0.0, abs=1e-6)


def test_cosimulation_destabilizes_the_loop_the_monolithic_sampling_keeps() -> None:
    """The same drive on a stiff cable (2e6 N/m) at H = 2 ms: sampled with the cable inside its plant it is
    stable; with the winch seeing the tension held (co-simulation) it is not."""
    drive, winch = DriveParams(), WinchParams()
    assert np.abs(sampled_loop(drive, winch, 2e6, 2e-3)).max() < 1.0
    assert np.abs(coupled_loop(drive, winch, 2e6, 2e-3)).max() > 1.0
    assert np.abs(coupled_loop(drive, winch, 2e6, 1e-3)).max() < 1.0


def test_a_tension_command_settles_with_coulomb_friction(make) -> None:
    """A 50 N step of the command: the fast modes settle within 0.1 s; what the held friction compensation
    leaves (the winch's friction varies within a step, its compensation is held) the integral removes at its
    own slow rate (the loop's real pole near -Ki / (1 + Kp))."""
    rows = _coupled_run(make, 5e5, 1e-3, 2000, coulomb=0.3, command=150.0, start=100.0)
    assert np.abs(rows[:, 0]).max() <= 50.0 + 1e-9  # no overshoot beyond the first error
    assert np.abs(rows[100:, 0]).max() < 0.5  # N, after 0.1 s
    assert abs(rows[-1, 0]) < 0.01 and abs(rows[-1, 0]) < 0.2 * abs(rows[1000, 0])  # after 2 s, and decaying


BAD = [("drum_radius", 0.0), ("gear_ratio", -1.0), ("viscous_friction", -0.1), ("coulomb_friction", -1.0),
       ("coulomb_speed", 0.0), ("tension_gain", -0.5), ("integral_gain", -1.0), ("stretch_damping", -1.0),
       ("inertia", -0.01)]


@pytest.mark.parametrize(("name", "value"), BAD)
def test_bad_parameter_is_refused_naming_it(make, name: str, value: float) -> None:
    inst = make("cdpr_drive")
    assert inst.exit_initialization_status({name: value}) == FMI2_ERROR
    errors = inst.errors()
    assert len(errors) == 1 and f"'{name}'" in errors[0].message, inst.messages()
    inst.set({name: getattr(DriveParams(), name)})
    assert inst.raw("fmi2ExitInitializationMode") == FMI2_OK


def test_validation_and_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for version in ("2.0", "3.0"):
        assert validate_fmu(str(fmu_path("cdpr_drive", fmi_version=version))) == []
        out = tmp_path / f"drive{version}.fmu"
        assert cli.main(["export", "drive", "--out", str(out), "--fmi", version, "--param", "tension_gain=2"]) == 0
        assert validate_fmu(str(out)) == []
    assert cli.main(["export", "drive", "--out", str(tmp_path / "bad.fmu"), "--param", "drum_radius=-1"]) == 2
    assert "drum_radius" in capsys.readouterr().err
    assert not (tmp_path / "bad.fmu").exists()
