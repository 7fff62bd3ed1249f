"""What the FMUs compute lazily or cache stays correct: the plant's der(...) variables are evaluated only
when read (also through fmi2GetReal in Co-Simulation), and the parameter-derived values a model caches in
its instance (ModelData.cache) follow every change of the parameters: a set in Initialization Mode after
the cache was filled, and an FMU state (with other parameters) restored into an instance."""

from __future__ import annotations

import numpy as np

from cdpr_cosim.model.dynamics import cable_lengths, state_derivative
from cdpr_cosim.model.geometry import preset

STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
DERIVATIVES = tuple(f"der({s})" for s in STATES)
TENSIONS = tuple(f"tension[{i}]" for i in range(1, 5))
LENGTHS = tuple(f"cable_length[{i}]" for i in range(1, 5))


def _drive(inst, k0: int, k1: int, tau: np.ndarray, h: float = 1e-3) -> np.ndarray:
    rows = []
    for k in range(k0, k1):
        inst.set(dict(zip(TENSIONS, tau, strict=True)))
        inst.step(k * h, h)
        rows.append(inst.get(STATES))
    return np.array(rows)


def test_cs_derivatives_read_through_get_real_are_those_of_the_current_state_and_input(make_instance, plant):
    geom = preset("crossed")
    tau = plant.start(TENSIONS) * np.array([1.3, 0.7, 1.2, 0.9])  # off equilibrium: everything moves
    inst = make_instance().initialize(dict(zip(TENSIONS, tau, strict=True)))
    for k in range(5):
        inst.step(k * 1e-3, 1e-3)
    state = inst.get(STATES)
    der = inst.get(DERIVATIVES)
    expected = state_derivative(geom, state, tau)
    np.testing.assert_array_equal(der[:6], state[6:])
    np.testing.assert_allclose(der[6:], expected[6:], rtol=1e-9, atol=1e-9)
    # a new input without a step: the derivatives follow it (no stale value), the outputs read alone too
    tau2 = tau * np.array([0.5, 1.5, 1.0, 1.1])
    inst.set(dict(zip(TENSIONS, tau2, strict=True)))
    np.testing.assert_allclose(inst.get(LENGTHS), cable_lengths(geom, state[:6]), rtol=1e-13, atol=1e-13)
    der2 = inst.get(DERIVATIVES[6:])
    np.testing.assert_allclose(der2, state_derivative(geom, state, tau2)[6:], rtol=1e-9, atol=1e-9)
    assert not np.allclose(der2, der[6:])
    # and after a step, mixed with other variables in one call
    inst.step(5e-3, 1e-3)
    mixed = inst.get(["x", "der(vz)", "cable_length[2]"])
    state3 = inst.get(STATES)
    assert mixed[0] == state3[0]
    np.testing.assert_allclose(mixed[1], state_derivative(geom, state3, tau2)[8], rtol=1e-9, atol=1e-9)


def test_parameter_set_after_the_cache_was_filled_takes_effect(make_instance, plant):
    """In Initialization Mode, reading an output fills the model's parameter cache; a parameter set after
    that must still be what the outputs and the steps use."""
    geom = preset("crossed")
    inst = make_instance()
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    before = inst.get(LENGTHS)  # evaluates the model with the default parameters: the cache is filled
    pose = inst.get(STATES)[:6]
    np.testing.assert_allclose(before, cable_lengths(geom, pose), rtol=1e-13)
    moved = {"anchor[1].x": float(geom.anchors[0, 0]) + 0.25, "mass": 31.0}
    inst.set(moved)
    after = inst.get(LENGTHS)
    g2 = geom.with_parameters(moved)
    np.testing.assert_allclose(after, cable_lengths(g2, pose), rtol=1e-13)
    assert after[0] != before[0] and np.array_equal(after[1:], before[1:])
    inst.fmu.exitInitializationMode()
    tau = plant.start(TENSIONS)
    inst.set(dict(zip(TENSIONS, tau, strict=True)))
    state = inst.get(STATES)
    np.testing.assert_allclose(inst.get(DERIVATIVES)[6:], state_derivative(g2, state, tau)[6:], rtol=1e-9,
                               atol=1e-9)


def test_restored_state_brings_its_own_parameters(make_instance, plant):
    """An FMU state taken from an instance with another mass and anchor continues, in an instance whose cache
    holds the defaults, exactly as in its origin."""
    tau = plant.start(TENSIONS)
    other = {"mass": 27.5, "anchor[3].y": 0.1}
    origin = make_instance(name="origin").initialize(other)
    _drive(origin, 0, 50, tau)
    blob = origin.serialized_state()
    expected = _drive(origin, 50, 120, tau)

    fresh = make_instance(name="fresh").initialize()
    default_run = _drive(fresh, 0, 50, tau)  # the fresh instance's cache now holds the default parameters
    assert not np.array_equal(default_run[-1], expected[0])
    fresh.restore(blob)
    np.testing.assert_array_equal(fresh.get(list(other)), list(other.values()))
    assert np.array_equal(_drive(fresh, 50, 120, tau), expected)


def test_restored_state_never_trusts_a_cache_from_outside(make_instance, plant):
    """A serialized state whose parameter was altered (its cached derived values were not): the restored
    instance computes with the parameter it reports, not with the stale cache in the bytes."""
    import struct

    geom = preset("crossed")
    tau = plant.start(TENSIONS) * np.array([1.1, 0.9, 1.0, 1.05])
    origin = make_instance(name="origin").initialize({"mass": 27.5})
    _drive(origin, 0, 20, tau)  # the cache in origin's data is filled (with mass 27.5)
    blob = bytearray(origin.serialized_state())
    packed = struct.pack("<d", 27.5)
    first = blob.find(packed)  # the parameter itself (ModelData.r comes first); the cache holds a copy later
    assert first >= 0 and blob.find(packed, first + 8) > first
    blob[first:first + 8] = struct.pack("<d", 40.0)

    fresh = make_instance(name="fresh").initialize()
    fresh.restore(bytes(blob))
    assert fresh.get(["mass"])[0] == 40.0
    fresh.set(dict(zip(TENSIONS, tau, strict=True)))
    s = fresh.get(STATES)
    np.testing.assert_allclose(fresh.get(DERIVATIVES)[6:], state_derivative(geom.with_parameters({"mass": 40.0}),
                                                                            s, tau)[6:], rtol=1e-9, atol=1e-9)
