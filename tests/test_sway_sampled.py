"""The sway-damping law's sampled design (controller FMU design = 1; NumPy reference
cdpr_cosim.model.sway_damping.lqr_gain_sampled): C against NumPy, the design's own guarantee on the exact
zero-order-hold loop, its limit H -> 0, co-simulation against the NumPy loop, the scenario key, the
identification with it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from conftest import trajectory_reference
from test_sway_damping import GAIN_NAMES, GEOM, STATE_NAMES, _controller

from cdpr_cosim.cosim.component import IOBlock
from cdpr_cosim.model import sway_damping as sd
from cdpr_cosim.model.closed_loop import simulate_sampled
from cdpr_cosim.model.equilibrium import static_equilibrium
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, with_overrides
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
HELD_NAMES = [f"held_gain[{i}].u{j}" for i in range(1, 5) for j in range(1, 5)]
POINTS = ((2.0, 2.0, 1.5, 0.0), (1.0, 1.0, 1.0, 0.0), (1.5, 1.3, 1.2, 0.0))


def _settings(step: float, coupling: str = "gauss-seidel") -> sd.SwayDampingSettings:
    return sd.SwayDampingSettings(design="sampled", design_step=step, design_coupling=coupling)


def _zoh(schedule: sd.Schedule, step: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gam) of the schedule's plant linearization, exact zero-order hold over ``step``."""
    M = np.zeros((16, 16))
    M[:12, :12], M[:12, 12:] = schedule.plant_a, schedule.plant_b
    E = scipy.linalg.expm(M * step)
    return E[:12, :12], E[:12, 12:]


def _loop_matrix(schedule: sd.Schedule, step: float, coupling: str, K: np.ndarray, Ku: np.ndarray) -> np.ndarray:
    """The one-step map of the linearized sampled loop: Phi - Gam K (Gauss-Seidel) or, Jacobi, z = [s, u_h]:
    [[Phi, Gam], [-K, -K_u]] (deviations from the set point)."""
    Phi, Gam = _zoh(schedule, step)
    if coupling == "gauss-seidel":
        return Phi - Gam @ K
    return np.block([[Phi, Gam], [-K, -Ku]])


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_fmu_gains_equal_the_numpy_sampled_design(coupling: str) -> None:
    """C (SDA, Pade expm) against SciPy (solve_discrete_are, expm) at several points and steps, and the C gains
    on the exact sampled loop keep the design's decay: spectral radius below exp(-decay H)."""
    decay = sd.SwayDampingSettings().decay
    for point in POINTS:
        for step in (0.001, 0.01, 0.025):
            c, eq = _controller(point, {"design": 1.0, "design_step": step,
                                        "design_coupling": float(coupling == "jacobi")})
            try:
                gains, held = IOBlock(c, GAIN_NAMES), IOBlock(c, HELD_NAMES)
                gains.get()
                held.get()
            finally:
                c.close()
            ref = sd.compute_schedule(GEOM, point, eq.pose[3:5], _settings(step, coupling))
            K, Ku = gains.values.reshape(4, 12), held.values.reshape(4, 4)
            # the same finite-difference linearization tolerance as the continuous design's test
            np.testing.assert_allclose(K, ref.gain, rtol=0, atol=1e-7 * np.abs(ref.gain).max())
            if coupling == "jacobi":
                assert np.abs(ref.held_gain).max() > 0.05
                np.testing.assert_allclose(Ku, ref.held_gain, rtol=0, atol=1e-7 * np.abs(ref.held_gain).max())
            else:
                assert not Ku.any() and not ref.held_gain.any()
            rho = np.abs(np.linalg.eigvals(_loop_matrix(ref, step, coupling, K, Ku))).max()
            assert rho < np.exp(-decay * step)


def test_sampled_design_tends_to_the_continuous_one() -> None:
    """The rectangle-rule cost: the discrete Riccati equation tends to the continuous one, the gain K
    converges at first order in H."""
    eq = static_equilibrium(GEOM, 1.0, 1.0, 1.0, 0.0)
    cont = sd.compute_schedule(GEOM, (1.0, 1.0, 1.0, 0.0), eq.pose[3:5], sd.SwayDampingSettings()).gain
    errors = []
    for step in (1e-4, 1e-5, 1e-6):
        K = sd.compute_schedule(GEOM, (1.0, 1.0, 1.0, 0.0), eq.pose[3:5], _settings(step)).gain
        errors.append(np.abs(K - cont).max() / np.abs(cont).max())
    assert errors[-1] < 1e-3
    for a, b in zip(errors, errors[1:], strict=False):
        assert 8.0 < a / b < 12.0


def test_the_continuous_design_is_unstable_where_the_sampled_one_holds() -> None:
    """At (1, 1, 1) and H = 10 ms the continuous design's sampled loop has spectral radius > 1 (its boundary
    there is about 3.9 ms), the sampled design's < 1, both couplings."""
    point = (1.0, 1.0, 1.0, 0.0)
    eq = static_equilibrium(GEOM, *point)
    cont = sd.compute_schedule(GEOM, point, eq.pose[3:5], sd.SwayDampingSettings())
    for coupling in ("gauss-seidel", "jacobi"):
        rho = np.abs(np.linalg.eigvals(_loop_matrix(cont, 0.01, coupling, cont.gain, np.zeros((4, 4))))).max()
        assert rho > 1.0
        s = sd.compute_schedule(GEOM, point, eq.pose[3:5], _settings(0.01, coupling))
        assert np.abs(np.linalg.eigvals(_loop_matrix(s, 0.01, coupling, s.gain, s.held_gain))).max() < 1.0


@pytest.mark.parametrize("name", ["damped_sampled.toml", "damped_sampled_jacobi.toml"])
def test_cosimulation_equals_the_numpy_sampled_loop(name: str) -> None:
    """The sampled design in co-simulation (the FMU's delayed outputs for Jacobi) and in the NumPy loop
    (the law's held command, delay_steps = 1 for Jacobi), fed the same reference values: they agree to
    rounding amplified by the gains' finite differences."""
    sc = dataclasses.replace(load_scenario(SCENARIOS / name), stop_time=3.0, noise=[])
    res = simulate(sc)
    assert res.status == "completed"
    jacobi = sc.algorithm == "jacobi"
    loop = simulate_sampled(start=sc.start, end=sc.end, duration=sc.duration, stop_time=sc.stop_time,
                            exchange_step=sc.step, law="sway-damping", reference=trajectory_reference(res, sc.step),
                            law_settings=robot_loop.sway_settings(sc), delay_steps=1 if jacobi else 0)
    X = res.stack([f"plant.{n}" for n in STATE_NAMES])
    T = res.stack([f"controller.tension[{i}]" for i in range(1, 5)])
    # the FMU's outputs at t_k are the command applied over [t_k, t_k+1): the NumPy loop's applied one
    applied = loop.tension_applied if jacobi else loop.tension_cmd[:-1]
    assert np.abs(X - loop.state[:, :6]).max() < 1e-9
    assert np.abs(T[:-1] - applied).max() < 1e-6 * np.abs(T).max()


def test_design_parameters_are_checked_at_initialization() -> None:
    for extra, text in (({"design": 2.0}, "'design' = 2"), ({"design": 1.0}, "'design_step' = 0"),
                        ({"design": 1.0, "design_step": 0.01, "design_coupling": 0.5}, "'design_coupling' = 0.5"),
                        ({"design": 1.0, "design_step": 0.01, "design_coupling": 1.0, "identify_count": 2.0},
                         "identify_count")):
        with pytest.raises(Exception, match="fmi2ExitInitializationMode") as info:
            _controller((1.0, 1.0, 1.0, 0.0), extra)
        assert text in str(info.value)


def test_a_step_other_than_the_design_step_logs_a_warning() -> None:
    c, _ = _controller((1.0, 1.0, 1.0, 0.0), {"design": 1.0, "design_step": 0.01})
    try:
        assert c.do_step(0.0, 0.01) == 0
        assert c.do_step(0.01, 0.005) == 0
        assert c.do_step(0.015, 0.005) == 0
        text = "\n".join(r.message for r in c.log)
    finally:
        c.close()
    assert text.count("designed for design_step = 0.01 s") == 1


def test_scenario_design_key() -> None:
    base = {"run": {"name": "d", "stop_time": 1.0, "step": 0.004, "algorithm": "jacobi"},
            "controller": {"law": "sway-damping", "design": "sampled"}}
    sc = parse_scenario(base, "d.toml")
    params = robot_loop.component_parameters(sc, robot_loop.start_equilibrium(sc))["controller"]
    assert (params["design"], params["design_step"], params["design_coupling"]) == (1.0, 0.004, 1.0)
    over = with_overrides(sc, step=0.002, algorithm="gauss-seidel")  # the design follows the run
    params = robot_loop.component_parameters(over, robot_loop.start_equilibrium(over))["controller"]
    assert (params["design"], params["design_step"], params["design_coupling"]) == (1.0, 0.002, 0.0)
    plain = parse_scenario({**base, "controller": {"law": "sway-damping"}}, "d.toml")
    assert "design" not in robot_loop.component_parameters(plain, robot_loop.start_equilibrium(plain))["controller"]
    with pytest.raises(ScenarioError, match="controller.design"):
        parse_scenario({**base, "controller": {"design": "sampled"}}, "d.toml")
    with pytest.raises(ScenarioError, match="controller.design"):
        parse_scenario({**base, "controller": {"law": "sway-damping", "design": "discrete"}}, "d.toml")


def test_identification_works_with_the_sampled_design() -> None:
    """identify_wrong_model.toml with design = "sampled" at H = 10 ms (where the continuous design is unstable):
    the fits are used and the platform ends on the target."""
    sc = load_scenario(SCENARIOS / "identify_wrong_model.toml")
    sc = with_overrides(dataclasses.replace(sc, design="sampled"), step=0.01)
    cosim = robot_loop.build(sc)
    try:
        cosim.initialize()
        res = cosim.run()
        counts = IOBlock(cosim.components["controller"], ["identify_fits", "identify_accepted"])
        counts.get()
    finally:
        cosim.close()
    assert res.status == "completed"
    assert counts.values[0] == 4.0 and counts.values[1] >= 1.0
    p = res.stack([f"plant.{c}" for c in "xyz"])
    assert np.linalg.norm(p[-1] - np.array([2.0, 2.0, 1.5])) < 1e-3


def test_doubling_equals_scipy_where_scipy_solves() -> None:
    """The NumPy structured doubling (the C algorithm, the fallback where SciPy's Schur reordering fails)
    against scipy.linalg.solve_discrete_are on the design's own matrices."""
    eq = static_equilibrium(GEOM, 1.0, 1.0, 1.0, 0.0)
    A, B = sd.plant_linearization(GEOM, eq.pose, eq.tensions)
    M = np.zeros((16, 16))
    M[:12, :12], M[:12, 12:] = A, B
    for step in (0.002, 0.02):
        E = scipy.linalg.expm(M * step)
        Ad, Bd = E[:12, :12], E[:12, 12:] * 1e-2  # tensions in units of 100 N: a better-conditioned input
        Q = np.diag(np.r_[np.full(6, 1e4), np.ones(6)]) * step
        X = sd.dare_doubling(Ad, Bd, Q, step)
        ref = scipy.linalg.solve_discrete_are(Ad, Bd, Q, step * np.eye(4))
        np.testing.assert_allclose(X, ref, rtol=0, atol=1e-8 * np.abs(ref).max())


def test_scenario_design_step_key_fixes_the_design() -> None:
    base = {"run": {"name": "d", "stop_time": 1.0, "step": 0.004},
            "controller": {"law": "sway-damping", "design": "sampled", "design_step": 0.01}}
    sc = parse_scenario(base, "d.toml")
    assert robot_loop.sway_settings(sc).design_step == 0.01
    params = robot_loop.component_parameters(sc, robot_loop.start_equilibrium(sc))["controller"]
    assert params["design_step"] == 0.01
    with pytest.raises(ScenarioError, match="controller.design_step"):
        parse_scenario({**base, "controller": {"law": "sway-damping", "design_step": 0.01}}, "d.toml")


def test_the_fmus_loop_identified_equals_the_exact_linearization() -> None:
    """The co-simulated FMUs with the Jacobi sampled design (delayed outputs), identified from impulse
    responses through the master (ERA), have the growth per second of the NumPy reference's exact
    linearization at the hold point."""
    from cdpr_cosim.analysis import exact, identify

    sc = load_scenario(SCENARIOS / "damped_sampled_jacobi.toml")
    ident = identify.analyze(sc, sc.step, "jacobi", None, experiment="master").to_dict()
    ref = exact.analyze(sc, sc.step, "jacobi")
    assert ident["growth_per_second"] == pytest.approx(ref.growth_per_second, abs=1e-4)
