"""The winch can brake: cdpr_winch's brake (input brake, parameter brake_torque; fmus/winch/cdpr_winch.c,
docs/recovery.md) against its closed forms (a spinning drum stopped at the constant deceleration (B - r T) / J and
then held; a load beyond the brake's torque slipping at (r T - B) / J), held exactly under a varying load within
its limit, the energy balance through an engagement, and a refused brake value."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FMI2_DISCARD, extracted_fmu

from cdpr_cosim.model.winch import WinchParams

H = 1e-3
SUB = 1e-4  # the winch's default integrator_step
OUT = ("drum_angle", "drum_speed", "motor_work", "friction_loss")


@pytest.fixture
def make(tmp_path_factory: pytest.TempPathFactory, instances):  # noqa: ANN001
    """Instances of cdpr_winch (one archive extracted per test)."""
    fmu = extracted_fmu("cdpr_winch", tmp_path_factory)
    return lambda name="winch": instances(fmu, name=name)


def _run(inst, tension: np.ndarray, brake: np.ndarray, t0: float = 0.0) -> np.ndarray:  # noqa: ANN001
    rows, t = [], t0
    for T, b in zip(tension, brake, strict=True):
        inst.set({"tension": float(T), "brake": float(b), "motor_torque": 0.0})
        inst.step(t, H)
        t += H
        rows.append(inst.get(OUT))
    return np.array(rows)


def test_a_spinning_drum_is_stopped_at_the_closed_form_deceleration_and_held(make) -> None:
    p = WinchParams()
    T, B = 100.0, 50.0
    inst = make().initialize({"viscous_friction": 0.0, "coulomb_friction": 0.0, "brake_torque": B})
    n_free, n_brake = 200, 100
    rows = _run(inst, np.full(n_free + n_brake, T), np.r_[np.zeros(n_free), np.ones(n_brake)])
    a, d = p.drum_radius * T / p.inertia, (B - p.drum_radius * T) / p.inertia
    w_b, theta_b = a * n_free * H, 0.5 * a * (n_free * H) ** 2
    np.testing.assert_allclose(rows[n_free - 1, :2], [theta_b, w_b], rtol=1e-12)
    t = H * np.arange(1, n_brake + 1)
    t_stop = w_b / d  # 22.2 ms after the brake is applied
    braking = t < t_stop - H
    np.testing.assert_allclose(rows[n_free:, 1][braking], w_b - d * t[braking], rtol=1e-10)
    np.testing.assert_allclose(rows[n_free:, 0][braking], theta_b + w_b * t[braking] - 0.5 * d * t[braking] ** 2,
                               rtol=1e-10)
    held = t > t_stop + H
    assert np.all(rows[n_free:, 1][held] == 0.0)
    assert np.all(rows[n_free:, 0][held] == rows[n_free:, 0][held][0])  # bit for bit: the drum does not creep
    # the stop falls within one substep of the closed form: the angle within d SUB^2 / 2 of theta_b + w_b^2 / 2d
    assert abs(rows[-1, 0] - (theta_b + w_b**2 / (2 * d))) < d * SUB**2
    # the brake dissipated the drum's kinetic energy: friction_loss = the cable's work (no other friction)
    cable_work = p.drum_radius * T * rows[-1, 0]
    assert rows[-1, 3] == pytest.approx(cable_work, rel=1e-9)


def test_a_load_beyond_the_brake_torque_slips_at_the_closed_form_acceleration(make) -> None:
    p = WinchParams()
    T, B = 100.0, 2.0  # r T = 5 N m > B
    inst = make().initialize({"viscous_friction": 0.0, "coulomb_friction": 0.0, "brake_torque": B})
    rows = _run(inst, np.full(300, T), np.ones(300))
    t = H * np.arange(1, 301)
    a = (p.drum_radius * T - B) / p.inertia
    np.testing.assert_allclose(rows[:, 1], a * t, rtol=1e-10)
    np.testing.assert_allclose(rows[:, 0], 0.5 * a * t**2, rtol=1e-10)
    np.testing.assert_allclose(rows[:, 3], B * rows[:, 0], rtol=1e-10)  # the brake's loss B |theta|


def test_the_applied_brake_holds_the_drum_under_any_load_within_its_torque(make) -> None:
    p = WinchParams()
    B = 50.0
    inst = make().initialize({"brake_torque": B})
    tension = 500.0 + 480.0 * np.sin(np.linspace(0.0, 20.0, 500))  # r T up to 49 N m < B
    rows = _run(inst, tension, np.ones(500))
    assert np.all(rows[:, :2] == 0.0) and np.all(rows[:, 3] == 0.0)
    over = _run(inst, np.full(50, 1.1 * B / p.drum_radius), np.ones(50), t0=0.5)  # beyond: it slips
    assert over[-1, 1] > 0.0 and over[-1, 0] > 0.0


def test_energy_balance_through_an_engagement_with_coulomb_friction(make) -> None:
    """The cable's work = kinetic energy + friction_loss (the brake's dissipation and the kinetic energy it
    took at the stop included), with the default Coulomb friction, a varying tension and the brake applied,
    released and applied again."""
    p = WinchParams()
    inst = make().initialize({"brake_torque": 20.0})
    n = 1500
    tension = 150.0 + 100.0 * np.sin(np.linspace(0.0, 9.0, n))
    brake = np.zeros(n)
    brake[300:700] = 1.0
    brake[1000:] = 0.6
    rows = _run(inst, tension, brake)
    theta = np.concatenate([[0.0], rows[:, 0]])
    cable_work = np.cumsum(p.drum_radius * tension * np.diff(theta))
    residual = rows[:, 2] + cable_work - 0.5 * p.inertia * rows[:, 1] ** 2 - rows[:, 3]
    scale = np.sum(np.abs(p.drum_radius * tension * np.diff(theta)))
    assert np.any(rows[300:700, 1] == 0.0) and rows[999, 1] > 0.0  # held, then released (a non-vacuous run)
    assert np.all(np.diff(rows[:, 3]) >= 0.0)
    assert np.max(np.abs(residual)) < 1e-9 * scale


def test_a_brake_outside_0_1_is_not_taken_with_a_message(make) -> None:
    inst = make().initialize()
    inst.set({"brake": 1.5, "tension": 100.0})
    assert inst.do_step_status(0.0, H) == FMI2_DISCARD
    assert any("input 'brake' = 1.5 must be in [0, 1]" in m for m in inst.messages())
    assert np.all(inst.get(OUT) == 0.0)  # the state unchanged
