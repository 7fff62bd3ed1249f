"""The plant FMU's C model against the independent NumPy reference (cdpr_cosim.model): default parameters,
accelerations and cable lengths through the Model Exchange interface on random states and random
geometries, and the Co-Simulation RK4 against NumPy's rk4_step with the same substeps."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from conftest import random_geometry_overrides

from cdpr_cosim.model.dynamics import cable_lengths, rk4_step, state_derivative, wrench_matrix
from cdpr_cosim.model.equilibrium import static_equilibrium
from cdpr_cosim.model.geometry import FMU_PARAMETER_NAMES, Geometry, preset

STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
TENSIONS = tuple(f"tension[{i}]" for i in range(1, 5))
LENGTHS = tuple(f"cable_length[{i}]" for i in range(1, 5))
POSE0 = ("x0", "y0", "z0", "alpha0", "beta0", "gamma0")
REL_TOL = 1e-9


@pytest.fixture(scope="module")
def geom() -> Geometry:
    return preset("crossed")


def test_fmu_defaults_are_the_reference_geometry_and_equilibrium(plant, geom):
    for name, value in geom.fmu_parameters().items():
        assert plant.starts[name] == value, name  # the same numbers, not merely close ones
    assert set(geom.fmu_parameters()) == set(FMU_PARAMETER_NAMES)
    eq = static_equilibrium(geom, 1.0, 1.0, 1.0, 0.0)
    assert eq.feasible
    np.testing.assert_allclose(plant.start(POSE0), eq.pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.start(TENSIONS), eq.tensions, rtol=1e-12, atol=0)
    # and it really is an equilibrium: the cables carry the weight and exert no moment about the CoM
    wrench = wrench_matrix(geom, plant.start(POSE0)) @ plant.start(TENSIONS)
    np.testing.assert_allclose(wrench, [0, 0, geom.mass * geom.g, 0, 0, 0], rtol=0, atol=1e-9)


def _random_state(rng: np.random.Generator) -> np.ndarray:
    """Position inside the room (away from the anchors), angles within +-30 deg, rates and velocities +-2."""
    pos = np.r_[rng.uniform(0.5, 4.5, 2), rng.uniform(0.3, 2.0)]
    angles = rng.uniform(-math.radians(30.0), math.radians(30.0), 3)
    return np.r_[pos, angles, rng.uniform(-2.0, 2.0, 3), rng.uniform(-2.0, 2.0, 3)]


def _random_tensions(rng: np.random.Generator) -> np.ndarray:
    tau = rng.uniform(0.0, 500.0, 4)
    flip = rng.random(4) < 0.15  # some negative (they act as 0 on both sides)
    tau[flip] = -rng.uniform(0.0, 100.0, int(flip.sum()))
    return tau


class _MEProbe:
    """An ME instance in continuous-time mode: derivatives and cable lengths at any state and tensions."""

    def __init__(self, make_instance, parameters: dict[str, float] | None = None) -> None:
        self.inst = make_instance("ME").initialize(parameters or {})
        self.inst.fmu.enterContinuousTimeMode()
        self.dx = (ctypes.c_double * 12)()

    def __call__(self, state: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.inst.fmu.setContinuousStates((ctypes.c_double * 12)(*state), 12)
        self.inst.set(dict(zip(TENSIONS, tau, strict=True)))
        self.inst.fmu.getDerivatives(self.dx, 12)
        return np.array(self.dx[:]), self.inst.get(LENGTHS)


def _compare(probe: _MEProbe, geom: Geometry, state: np.ndarray, tau: np.ndarray) -> float:
    assert cable_lengths(geom, state[:6]).min() > 0.05  # sampling precondition: no degenerate cable
    d_c, lengths_c = probe(state, tau)
    d_np = state_derivative(geom, state, tau)  # clamps negative tensions to zero
    assert np.array_equal(d_c[:6], state[6:])  # der(pose) is the rate state itself
    a_c, a_np = d_c[6:], d_np[6:]
    err = float(np.linalg.norm(a_c - a_np) / max(1.0, float(np.linalg.norm(a_np))))
    assert err <= REL_TOL, (state, tau, a_c, a_np)
    np.testing.assert_allclose(lengths_c, cable_lengths(geom, state[:6]), rtol=1e-13, atol=1e-13)
    # the state read back through the outputs is the one that was set
    np.testing.assert_array_equal(probe.inst.get(STATES), state)
    return err


def test_me_accelerations_match_numpy_default_geometry(make_instance, geom):
    rng = np.random.default_rng(20190613)
    probe = _MEProbe(make_instance)
    worst = 0.0
    for _ in range(250):
        worst = max(worst, _compare(probe, geom, _random_state(rng), _random_tensions(rng)))
    print(f"C vs NumPy accelerations, default geometry, 250 states: max relative error {worst:.2e}")


def test_me_accelerations_match_numpy_random_geometries(make_instance, geom):
    rng = np.random.default_rng(4)
    worst = 0.0
    n = 0
    for _ in range(25):
        overrides = random_geometry_overrides(rng, geom)
        g2 = geom.with_parameters(overrides)
        probe = _MEProbe(make_instance, overrides)
        np.testing.assert_array_equal(probe.inst.get(list(overrides)), list(overrides.values()))
        for _ in range(12):
            worst = max(worst, _compare(probe, g2, _random_state(rng), _random_tensions(rng)))
            n += 1
        probe.inst.free()
    print(f"C vs NumPy accelerations, 25 random geometries, {n} states: max relative error {worst:.2e}")


def test_negative_tension_acts_as_zero_in_derivatives(make_instance, geom):
    probe = _MEProbe(make_instance)
    state = np.r_[1.2, 0.9, 1.1, 0.1, -0.2, 0.3, 0.5, -0.4, 0.2, 1.0, -1.5, 0.7]
    d_neg, _ = probe(state, np.array([-50.0, 120.0, -1e-3, 80.0]))
    d_zero, _ = probe(state, np.array([0.0, 120.0, 0.0, 80.0]))
    assert np.array_equal(d_neg, d_zero)
    d_pos, _ = probe(state, np.array([50.0, 120.0, 1e-3, 80.0]))
    assert not np.allclose(d_pos, d_zero)  # the tensions do matter


def _cs_vs_numpy(make_instance, geom: Geometry, start: dict[str, float], tau: np.ndarray, h: float,
                 substeps: int, n: int) -> float:
    """Worst |CS state - NumPy RK4 state| over n doSteps of h, NumPy taking `substeps` RK4 steps of h/substeps."""
    inst = make_instance().initialize({**start, **dict(zip(TENSIONS, tau, strict=True))})
    s = np.r_[[start.get(p, inst.fmu_dir.starts[p]) for p in POSE0], np.zeros(6)]
    np.testing.assert_array_equal(inst.states(), s)
    worst = 0.0
    t = 0.0
    for _ in range(n):
        inst.step(t, h)
        t += h
        for _ in range(substeps):
            s = rk4_step(geom, s, tau, h / substeps)
        worst = max(worst, float(np.abs(inst.states() - s).max()))
    inst.free()
    return worst


@pytest.mark.parametrize(("integrator_step", "h"), [(1e-3, 0.0025), (1e-2, 0.025)])
def test_cs_step_not_a_multiple_uses_equal_substeps(make_instance, plant, geom, integrator_step, h):
    """doStep(h) with h / integrator_step = 2.5 takes 3 RK4 substeps of h / 3, not 2 or 4, not unequal ones."""
    tau = plant.start(TENSIONS) * np.array([1.3, 0.7, 1.2, 0.9])  # far from equilibrium: it accelerates and spins
    start = {"integrator_step": integrator_step}
    err3 = _cs_vs_numpy(make_instance, geom, start, tau, h, 3, 40)
    err2 = _cs_vs_numpy(make_instance, geom, start, tau, h, 2, 40)
    err4 = _cs_vs_numpy(make_instance, geom, start, tau, h, 4, 40)
    print(f"integrator_step {integrator_step:g}, doStep {h:g}: |CS - NumPy RK4| with 3 substeps {err3:.2e} "
          f"(2 substeps: {err2:.2e}, 4 substeps: {err4:.2e})")
    assert err3 <= 1e-12
    assert min(err2, err4) > 1e-12  # the comparison can tell the substep count


def test_single_step_of_0_0025_equals_three_numpy_substeps(make_instance, plant, geom):
    tau = plant.start(TENSIONS) * np.array([0.5, 1.4, 1.1, 0.6])
    inst = make_instance().initialize(dict(zip(TENSIONS, tau, strict=True)))
    s = np.r_[plant.start(POSE0), np.zeros(6)]
    inst.step(0.0, 0.0025)
    assert inst.last_successful_time() == 0.0025
    for _ in range(3):
        s = rk4_step(geom, s, tau, 0.0025 / 3)
    np.testing.assert_allclose(inst.states(), s, rtol=0, atol=1e-12)


def test_cs_matches_numpy_rk4_with_random_geometry(make_instance, geom):
    rng = np.random.default_rng(77)
    overrides = random_geometry_overrides(rng, geom)
    g2 = geom.with_parameters(overrides)
    start = {**overrides, "x0": 2.2, "y0": 2.6, "z0": 1.4, "alpha0": 0.1, "beta0": -0.15, "gamma0": 0.4,
             "integrator_step": 1e-3}
    tau = np.array([180.0, 90.0, 140.0, 60.0])
    err = _cs_vs_numpy(make_instance, g2, start, tau, 1e-3, 1, 300)
    print(f"CS vs NumPy RK4, random geometry, 300 steps: max |difference| {err:.2e}")
    assert err <= 1e-10
