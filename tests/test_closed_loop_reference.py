"""Tests of the monolithic closed-loop reference (cdpr_cosim.model.closed_loop)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_cosim.model import (
    EquilibriumError,
    decoupling,
    forward_dynamics,
    preset,
    require_equilibrium,
    rk4_step,
    state_derivative,
)
from cdpr_cosim.model.closed_loop import initial_equilibrium_state, simulate_continuous, simulate_sampled
from cdpr_cosim.model.closed_loop_result import ClosedLoopResult
from cdpr_cosim.model.control_law import CONDITION_NUMBER_CAP, control_law, gains_from_poles
from cdpr_cosim.model.fused_kernels import fused_rk4_step as _rk4
from cdpr_cosim.model.fused_kernels import make_decoupling as _make_decoupling
from cdpr_cosim.model.fused_kernels import make_plant_rhs as _make_plant_rhs
from cdpr_cosim.model.references import DEFAULT_END, DEFAULT_START, quintic_reference

OUT = [0, 1, 2, 5]
GEOM = preset()
S0 = initial_equilibrium_state(GEOM)


def _random_states(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        p = rng.uniform([1.0, 1.0, 0.5], [4.0, 4.0, 2.0])
        out.append(np.concatenate((p, rng.uniform(-0.5, 0.5, 3), rng.uniform(-1.0, 1.0, 6))))
    return out


# ----------------------------------------------------------------------------------------------------------------
# Reference trajectory
# ----------------------------------------------------------------------------------------------------------------


def test_quintic_reference_ends_and_holds() -> None:
    q0, q1 = np.array(DEFAULT_START), np.array(DEFAULT_END)
    for t, q in ((-1.0, q0), (2.0, q0), (12.0, q1), (50.0, q1)):
        pos, vel, acc = quintic_reference(t, q0, q1, 2.0, 10.0)
        assert pos.shape == vel.shape == acc.shape == (4,)
        np.testing.assert_array_equal(pos, q)
        np.testing.assert_array_equal(vel, 0.0)
        np.testing.assert_array_equal(acc, 0.0)
    pos, vel, acc = quintic_reference(7.0, q0, q1, 2.0, 10.0)  # midpoint: s = 1/2, s' = 15/8, s'' = 0
    np.testing.assert_allclose(pos, 0.5 * (q0 + q1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(vel, (q1 - q0) * 1.875 / 10.0, rtol=1e-15)
    np.testing.assert_allclose(acc, 0.0, atol=1e-16)


def test_quintic_reference_derivatives_match_finite_differences() -> None:
    q0, q1 = np.array([0.3, -1.0, 2.0, 0.5]), np.array([1.0, 2.0, -0.5, -0.2])
    t = np.linspace(0.7, 4.3, 37)  # inside the move [0.5, 4.5] and at its ends
    h = 1e-5
    pos, vel, acc = quintic_reference(t, q0, q1, 0.5, 4.0)
    assert pos.shape == (37, 4)
    pp, vp, _ = quintic_reference(t + h, q0, q1, 0.5, 4.0)
    pm, vm, _ = quintic_reference(t - h, q0, q1, 0.5, 4.0)
    np.testing.assert_allclose((pp - pm) / (2 * h), vel, rtol=0, atol=1e-8)
    np.testing.assert_allclose((vp - vm) / (2 * h), acc, rtol=0, atol=1e-8)
    # velocity and acceleration vanish continuously at both ends
    _, v, a = quintic_reference(np.array([0.5, 4.5]), q0, q1, 0.5, 4.0)
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(a, 0.0)


def test_quintic_reference_rejects_bad_duration() -> None:
    with pytest.raises(ValueError, match="duration"):
        quintic_reference(0.0, DEFAULT_START, DEFAULT_END, 0.0, 0.0)


# ----------------------------------------------------------------------------------------------------------------
# Controller and kernels
# ----------------------------------------------------------------------------------------------------------------


def test_gains_from_poles() -> None:
    kp, kd = gains_from_poles()
    np.testing.assert_array_equal(kp, 100.0)
    np.testing.assert_array_equal(kd, 20.0)
    kp, kd = gains_from_poles([(-10, -10), (-2, -5), (-3 + 4j, -3 - 4j), (-1, -1)])
    np.testing.assert_allclose(kp, [100.0, 10.0, 25.0, 1.0])
    np.testing.assert_allclose(kd, [20.0, 7.0, 6.0, 2.0])
    with pytest.raises(ValueError, match="conjugate"):
        gains_from_poles([(-1 + 1j, -2)] * 4)


@pytest.mark.parametrize("name", ["crossed", "radial"])
def test_fused_kernels_match_the_model(name: str) -> None:
    geom = preset(name)
    rhs, dec = _make_plant_rhs(geom), _make_decoupling(geom)
    rng = np.random.default_rng(1)
    for s in _random_states(rng, 20):
        tau = rng.uniform(0.0, 400.0, 4)
        ref = state_derivative(geom, s, tau)
        np.testing.assert_allclose(rhs(s.tolist(), tau.tolist()), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        ref = rk4_step(geom, s, tau, 2e-3)
        np.testing.assert_allclose(_rk4(rhs, s.tolist(), tau.tolist(), 2e-3), ref, rtol=0, atol=1e-13)
        A_ref, f_ref = decoupling(geom, s[:6], s[6:])
        A, f = dec(s.tolist())
        np.testing.assert_allclose(A, A_ref, rtol=0, atol=1e-13 * np.abs(A_ref).max())
        np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(f_ref).max()))


def test_control_law_linearizes_the_outputs() -> None:
    """Unsaturated, y'' = v exactly: the plant's accelerations of (x, y, z, gamma) are the PD law."""
    rng = np.random.default_rng(2)
    poles = [(-10, -10), (-3, -7), (-2 + 1j, -2 - 1j), (-20, -5)]
    kp, kd = gains_from_poles(poles)
    for s in _random_states(rng, 10):
        X, Xd = s[:6], s[6:]
        pos, vel, acc = rng.normal(size=4) + X[OUT], rng.normal(size=4), rng.normal(size=4)
        tau, cond, sat, sing = control_law(GEOM, X, Xd, pos, vel, acc, poles, -1e9, 1e9)
        assert not sat and not sing
        assert cond == pytest.approx(np.linalg.cond(decoupling(GEOM, X, Xd)[0]), rel=1e-12)
        v = acc + kd * (vel - Xd[OUT]) + kp * (pos - X[OUT])
        np.testing.assert_allclose(forward_dynamics(GEOM, X, Xd, tau)[OUT], v, rtol=0, atol=1e-9)


def test_control_law_saturates() -> None:
    X, Xd = S0[:6], S0[6:]
    pos = X[OUT] + np.array([0.05, 0.0, 0.0, 0.0])  # 5 cm step: cables 2 and 4 would have to push
    tau, _, sat, sing = control_law(GEOM, X, Xd, pos, np.zeros(4), np.zeros(4))
    assert sat and not sing
    assert tau.min() >= 1.0 and tau.max() <= 500.0
    assert np.any(tau == 1.0)
    tau, _, sat, _ = control_law(GEOM, X, Xd, X[OUT], np.zeros(4), np.zeros(4), tension_min=200.0)
    assert sat and tau.min() == 200.0


def test_control_law_singular_decoupling_uses_the_pseudo_inverse() -> None:
    """radial preset, level platform, gamma = 0: the cable lines meet in one point, the yaw row vanishes."""
    geom = preset("radial")
    X, Xd = np.array([2.0, 2.0, 1.5, 0.0, 0.0, 0.0]), np.zeros(6)
    tau, cond, sat, sing = control_law(geom, X, Xd, X[OUT], np.zeros(4), np.zeros(4))
    assert sing and sat
    assert cond > 1e6 and cond <= CONDITION_NUMBER_CAP
    assert np.all(np.isfinite(tau)) and tau.min() >= 1.0 and tau.max() <= 500.0
    # the minimum-norm tensions still hold the weight (tensions are well inside the limits here)
    A, f = decoupling(geom, X, Xd)
    np.testing.assert_allclose((A @ tau + f)[:3], 0.0, atol=1e-9)


# ----------------------------------------------------------------------------------------------------------------
# Sampled loop: bookkeeping
# ----------------------------------------------------------------------------------------------------------------


def _manual_sampled(H: float, n: int, substeps: int, delay: int, noise: np.ndarray | None) -> np.ndarray:
    """The sampled loop, written with the model's own functions (control_law, rk4_step)."""
    s = S0.copy()
    states, cmds = [s], []
    t_grid = np.arange(n + 1) * H
    pos, vel, acc = quintic_reference(t_grid, DEFAULT_START, DEFAULT_END, 0.0, 10.0)
    for k in range(n):
        cmds.append(control_law(GEOM, s[:6], s[6:], pos[k], vel[k], acc[k])[0])
        tau = cmds[max(k - delay, 0)] + (noise[k] if noise is not None else 0.0)
        for _ in range(substeps):
            s = rk4_step(GEOM, s, tau, H / substeps)
        states.append(s)
    return np.array(states)


@pytest.mark.parametrize("delay", [0, 1])
def test_sampled_loop_matches_a_loop_of_model_functions(delay: int) -> None:
    H, n = 0.01, 30
    noise = np.random.default_rng(3).normal(0.0, 5.0, (n, 4))
    r = simulate_sampled(
        stop_time=H * n, exchange_step=H, integrator_step=0.004, delay_steps=delay, tension_noise=noise
    )
    np.testing.assert_allclose(r.state, _manual_sampled(H, n, 3, delay, noise), rtol=0, atol=1e-12)
    assert isinstance(r, ClosedLoopResult) and r.mode == "sampled" and r.step == H
    assert r.time.shape == (n + 1,) and r.state.shape == (n + 1, 12)
    assert r.tension_cmd.shape == (n + 1, 4) and r.tension_applied.shape == (n, 4)
    assert r.condition_number.shape == r.saturated.shape == r.singular.shape == (n + 1,)
    np.testing.assert_allclose(r.time, np.arange(n + 1) * H, rtol=0, atol=0)
    held = r.tension_cmd[np.maximum(np.arange(n) - delay, 0)]
    np.testing.assert_array_equal(r.tension_applied, held + noise)
    # the recorded command at t_k is the control law at the recorded state and reference at t_k
    for k in (0, 7, n):
        tau, cond, sat, sing = control_law(
            GEOM, r.state[k, :6], r.state[k, 6:], r.reference_pos[k], r.reference_vel[k], r.reference_acc[k]
        )
        np.testing.assert_allclose(r.tension_cmd[k], tau, rtol=1e-12)
        assert r.condition_number[k] == pytest.approx(cond, rel=1e-12)
        assert (r.saturated[k], r.singular[k]) == (sat, sing)


def test_sampled_loop_argument_checks() -> None:
    with pytest.raises(ValueError, match="multiple"):
        simulate_sampled(stop_time=0.015, exchange_step=0.01)
    with pytest.raises(ValueError, match="delay_steps"):
        simulate_sampled(stop_time=0.02, exchange_step=0.01, delay_steps=-1)
    with pytest.raises(ValueError, match="tension_noise"):
        simulate_sampled(stop_time=0.02, exchange_step=0.01, tension_noise=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="initial_state"):
        simulate_sampled(stop_time=0.02, exchange_step=0.01, initial_state=np.zeros(6))
    with pytest.raises(EquilibriumError):  # radial preset: cables 2 and 4 go slack at the paper's start
        simulate_sampled(preset("radial"), stop_time=0.02, exchange_step=0.01)


# ----------------------------------------------------------------------------------------------------------------
# Closed-loop behaviour
# ----------------------------------------------------------------------------------------------------------------


def test_hold_at_start_stays_at_equilibrium() -> None:
    r = simulate_sampled(t_start=100.0, stop_time=5.0, exchange_step=0.01)
    assert np.abs(r.state - S0).max() < 1e-9
    eq = require_equilibrium(GEOM, *DEFAULT_START)
    np.testing.assert_allclose(r.tension_cmd, np.broadcast_to(eq.tensions, (501, 4)), rtol=0, atol=1e-8)
    c = simulate_continuous(t_start=100.0, stop_time=2.0, output_step=0.01)
    assert np.abs(c.state - S0).max() < 1e-9


@pytest.fixture(scope="module")
def paper_run() -> ClosedLoopResult:
    """The paper's move (1,1,1,0) -> (2,2,1.5,0) in 10 s, 20 s at H = 1 ms (about 2-3 s)."""
    return simulate_sampled(stop_time=20.0, exchange_step=1e-3)


def test_paper_move_tracks_within_limits(paper_run: ClosedLoopResult) -> None:
    r = paper_run
    assert r.tension_cmd.min() >= 1.0 and r.tension_cmd.max() <= 500.0
    assert 40.0 < r.tension_cmd.min() and r.tension_cmd.max() < 360.0  # docs/model.md: roughly 55..340 N
    assert not r.saturated.any() and not r.singular.any()
    assert np.abs(r.state[:, 3:5]).max() <= math.radians(30.0)
    assert np.abs(r.state[:, 3:5]).max() <= math.radians(15.0)  # docs/model.md: within about 12 deg
    assert np.linalg.norm(r.tracking_error[-1, :3]) < 1e-3  # required: < 1 mm
    assert np.abs(r.tracking_error[-1]).max() < 1e-6  # measured ~3e-8
    assert np.abs(r.tracking_error).max() < 2e-5  # measured ~4.5e-6 m / rad over the whole run
    np.testing.assert_allclose(r.state[-1, OUT], DEFAULT_END, atol=1e-6)


def test_zero_dynamics_keep_swaying_after_the_move(paper_run: ClosedLoopResult) -> None:
    """alpha and beta are not controlled: their sway after the move does not die out (undamped)."""
    r = paper_run
    early = (r.time >= 10.0) & (r.time <= 15.0)
    late = r.time >= 15.0
    for j in (3, 4):
        sway_early, sway_late = np.ptp(r.state[early, j]), np.ptp(r.state[late, j])
        assert sway_early > math.radians(0.01)  # measured ~0.033 deg (alpha), 0.037 deg (beta) peak to peak
        assert sway_late > 0.9 * sway_early
    # while the outputs sit still
    assert np.abs(r.tracking_error[r.time >= 12.0]).max() < 1e-6


def test_output_error_obeys_the_linear_error_dynamics_continuous() -> None:
    """Feedback linearization: e'' + kd e' + kp e = 0 for each output, decoupled, whatever alpha, beta do.

    A 1 mm offset in x (a 1 cm offset saturates at t = 0: cables 2 and 4 would have to push).
    """
    s = S0.copy()
    s[0] += 1e-3
    r = simulate_continuous(t_start=100.0, stop_time=2.0, output_step=0.01, initial_state=s)
    assert not r.saturated.any()
    t = r.time
    np.testing.assert_allclose(r.tracking_error[:, 0], -1e-3 * (1.0 + 10.0 * t) * np.exp(-10.0 * t), atol=1e-11)
    assert np.abs(r.tracking_error[:, 1:]).max() < 1e-12
    assert np.ptp(r.state[:, 3:5], axis=0).min() > math.radians(0.1)  # the tilt does move: zero dynamics


def test_output_error_dynamics_with_distinct_poles_per_output() -> None:
    poles = [(-10.0, -10.0), (-5.0, -8.0), (-4.0 + 3.0j, -4.0 - 3.0j), (-6.0, -12.0)]
    e0 = np.array([1e-3, -1e-3, 5e-4, 2e-3])
    s = S0.copy()
    s[OUT] -= e0
    r = simulate_continuous(t_start=100.0, stop_time=2.0, output_step=0.01, initial_state=s, poles=poles)
    assert not r.saturated.any()
    t = r.time
    for i, (p1, p2) in enumerate(poles):
        p1, p2 = complex(p1), complex(p2)
        if p1 == p2:
            expect = e0[i] * (1.0 - p1.real * t) * np.exp(p1.real * t)
        else:
            expect = (e0[i] * (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p2 - p1)).real
        np.testing.assert_allclose(r.tracking_error[:, i], expect, rtol=0, atol=1e-11)


def test_output_error_dynamics_sampled_is_first_order_in_H() -> None:
    s = S0.copy()
    s[0] += 1e-3
    dev = []
    for H in (2e-3, 4e-3):
        r = simulate_sampled(t_start=100.0, stop_time=1.0, exchange_step=H, initial_state=s)
        assert not r.saturated.any()
        expect = -1e-3 * (1.0 + 10.0 * r.time) * np.exp(-10.0 * r.time)
        dev.append(np.abs(r.tracking_error[:, 0] - expect).max())
    assert dev[0] < 5e-6  # measured 3.1e-6 at H = 2 ms
    assert 1.7 < dev[1] / dev[0] < 2.3


def test_controller_mass_mismatch_gives_the_predicted_offset() -> None:
    """A controller that believes m_c = 1.1 m: z settles at e_z = g (m / m_c - 1) / kp, x, y, gamma exact."""
    gc = GEOM.with_parameters({"mass": 1.1 * GEOM.mass})
    r = simulate_continuous(t_start=100.0, stop_time=3.0, output_step=0.01, controller_geometry=gc)
    assert not r.saturated.any()
    assert r.tracking_error[-1, 2] == pytest.approx(GEOM.g * (1.0 / 1.1 - 1.0) / 100.0, rel=1e-8)
    assert np.abs(r.tracking_error[:, [0, 1, 3]]).max() < 1e-12


@pytest.fixture(scope="module")
def continuous_4s() -> ClosedLoopResult:
    return simulate_continuous(stop_time=4.0, output_step=5e-3)


def test_sampled_converges_to_continuous(continuous_4s: ClosedLoopResult) -> None:
    c = continuous_4s
    assert c.mode == "continuous"
    assert np.abs(c.tracking_error).max() < 1e-9  # exact model, exact feedforward: the continuous loop is exact
    err = []
    for H, every in ((5e-3, 1), (10e-3, 2)):
        r = simulate_sampled(stop_time=4.0, exchange_step=H)
        err.append(np.abs(r.state[:, :3] - c.state[::every, :3]).max())
    assert err[0] < 5e-5  # measured ~1.6e-5 m
    assert 1.8 < err[1] / err[0] < 2.2


def test_delay_differs_by_order_H(continuous_4s: ClosedLoopResult) -> None:
    diff = []
    for H in (5e-3, 10e-3):
        r0 = simulate_sampled(stop_time=4.0, exchange_step=H)
        r1 = simulate_sampled(stop_time=4.0, exchange_step=H, delay_steps=1)
        diff.append(np.abs(r1.state[:, :3] - r0.state[:, :3]).max())
        np.testing.assert_array_equal(r1.tension_applied[0], r1.tension_cmd[0])
        np.testing.assert_array_equal(r1.tension_applied[1], r1.tension_cmd[0])
        np.testing.assert_array_equal(r1.tension_applied[1:], r1.tension_cmd[:-2])
    assert 0.0 < diff[0] < 1e-4
    assert 1.7 < diff[1] / diff[0] < 2.3


def test_continuous_noise_path() -> None:
    n = 20
    zero = simulate_continuous(stop_time=0.2, output_step=0.01, tension_noise=np.zeros((n, 4)))
    plain = simulate_continuous(stop_time=0.2, output_step=0.01)
    np.testing.assert_allclose(zero.state, plain.state, rtol=0, atol=1e-9)  # restarts vs one run: ~rtol
    w = np.random.default_rng(4).normal(0.0, 1.0, (n, 4))
    noisy = simulate_continuous(stop_time=0.2, output_step=0.01, tension_noise=w)
    np.testing.assert_allclose(noisy.tension_applied, noisy.tension_cmd[:-1] + w)
    assert 1e-9 < np.abs(noisy.state[:, :3] - plain.state[:, :3]).max() < 1e-4


@pytest.mark.slow
def test_step_size_study_against_continuous() -> None:
    """The full 20 s scenario: sampled-vs-continuous error at H = 1, 2, 5, 10 ms is first order."""
    c = simulate_continuous(stop_time=20.0, output_step=1e-3)
    err = []
    for H in (1e-3, 2e-3, 5e-3, 10e-3):
        every = round(H / 1e-3)
        r = simulate_sampled(stop_time=20.0, exchange_step=H)
        err.append(np.abs(r.state[:, :3] - c.state[::every, :3]).max())
    err_arr = np.array(err)
    assert err_arr[0] < 1e-5  # measured 4.5e-6 m
    np.testing.assert_allclose(err_arr / np.array([1.0, 2.0, 5.0, 10.0]), err_arr[0], rtol=0.1)
