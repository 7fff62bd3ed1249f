"""The C model core's RK4 step (cdpr_rk4_step, what the plant's doStep runs) against NumPy's rk4_step on
states the FMU interfaces cannot start from: random poses with fast rates, so that the stages' Euler-angle
increments fall on both sides of the angle-addition shortcut's limit (|delta| <= 1/64 rad), and the
Euler-angle singularity."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from cdpr_cosim.model.dynamics import cable_lengths, rk4_step
from cdpr_cosim.model.geometry import preset

_D = ctypes.POINTER(ctypes.c_double)


class CdprParams(ctypes.Structure):
    """fmus/common/cdpr_model.h's CdprParams, field for field."""

    _fields_ = [("anchor", ctypes.c_double * 12), ("attach", ctypes.c_double * 12), ("mass", ctypes.c_double),
                ("inertia", ctypes.c_double * 9), ("g", ctypes.c_double), ("inertia_inv", ctypes.c_double * 9),
                ("inertia_singular", ctypes.c_int)]


@pytest.fixture(scope="module")
def core(model_core):
    geom = preset("crossed")
    p = CdprParams()
    p.anchor[:] = geom.anchors.ravel().tolist()
    p.attach[:] = geom.attach.ravel().tolist()
    p.mass, p.g = geom.mass, geom.g
    p.inertia[:] = geom.inertia.ravel().tolist()
    assert model_core.cdpr_params_prepare(ctypes.byref(p)) == 0
    f = model_core.cdpr_rk4_step
    f.argtypes = [ctypes.POINTER(CdprParams), _D, _D, ctypes.c_double, _D]
    f.restype = ctypes.c_int

    def step(state: np.ndarray, tau: np.ndarray, dt: float) -> tuple[int, np.ndarray]:
        s = np.ascontiguousarray(state, dtype=float)
        t = np.ascontiguousarray(tau, dtype=float)
        out = np.zeros(12)
        status = f(ctypes.byref(p), s.ctypes.data_as(_D), t.ctypes.data_as(_D), dt, out.ctypes.data_as(_D))
        return status, out

    return geom, step


def test_rk4_step_matches_numpy_with_slow_and_fast_rotation(core):
    geom, step = core
    rng = np.random.default_rng(64)
    worst = {"shifted": 0.0, "library": 0.0}
    n = 0
    while n < 400:
        pose = np.r_[rng.uniform([0.8, 0.8, 0.6], [4.2, 4.2, 2.4]), rng.uniform(-0.6, 0.6, 3)]
        if cable_lengths(geom, pose).min() < 0.1:
            continue
        rates = rng.normal(0.0, 1.0, 6) * np.r_[1.0, 1.0, 1.0, 10.0, 10.0, 10.0]
        state = np.r_[pose, rates]
        tau = rng.uniform(0.0, 400.0, 4)
        dt = float(rng.choice([1e-4, 1e-3, 4e-3]))
        status, c = step(state, tau, dt)
        assert status == 0
        ref = rk4_step(geom, state, tau, dt)
        err = float(np.max(np.abs(c - ref) / np.maximum(1.0, np.abs(ref))))
        # the largest stage increment of an Euler angle: dt times the rate at a stage
        kind = "shifted" if np.max(np.abs(rates[3:])) * dt < 1 / 128 else "library"
        worst[kind] = max(worst[kind], err)
        n += 1
    print(f"C RK4 vs NumPy rk4_step, 400 steps: max relative difference {worst}")
    assert worst["shifted"] > 0.0 and worst["library"] > 0.0  # both branches were exercised
    assert max(worst.values()) <= 1e-13


def test_rk4_step_refuses_the_euler_singularity(core):
    geom, step = core
    state = np.r_[2.0, 2.0, 1.5, 0.0, np.pi / 2, 0.0, np.zeros(6)]
    status, _ = step(state, np.full(4, 100.0), 1e-3)
    assert status == -1
