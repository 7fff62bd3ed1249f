"""Misuse of the plant FMU's FMI 2.0 API: every wrong call returns fmi2Error (or a NULL component), logs one
error message that names the problem, leaves the instance unchanged (all its variables bit-identical) and the
instance keeps working (it continues bit-identically to a twin that never saw the misuse).

Also: negative tensions (a warning once per cable, applied as 0), freeInstance without terminate, reset,
and corrupt or foreign FMU states.
"""

from __future__ import annotations

import ctypes
import json
import math
import pathlib
import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CoSimulation,
    fmi2Error,
    fmi2EventInfo,
    fmi2ModelExchange,
    fmi2OK,
    fmi2Warning,
)

TENSIONS = tuple(f"tension[{i}]" for i in range(1, 5))
H = 1e-3
N_WARMUP = 5


def _inputs(plant, k: int) -> dict[str, float]:
    tau = plant.start(TENSIONS) * (1.0 + 0.01 * np.sin(0.3 * k + np.arange(4)))
    return dict(zip(TENSIONS, tau, strict=True))


def _all_reals(inst) -> np.ndarray:
    """Every Real variable of the instance, by value reference (inputs, outputs, parameters, derivatives)."""
    status, values = inst.get_real_status(list(inst.vr))
    assert status == fmi2OK, inst.messages()
    return values


def _warm_up(inst, plant) -> float:
    """Initialize and take N_WARMUP steps with varying inputs; return the FMU's time."""
    inst.initialize()
    t = 0.0
    for k in range(N_WARMUP):
        inst.set(_inputs(plant, k))
        inst.step(t, H)
        t = k * H + H
    return t


def _continue(inst, plant, t: float, n: int = 20) -> np.ndarray:
    """First a step with the inputs as they are (an input changed by a misuse would show), then n more."""
    rows = []
    inst.step(t, H)
    t += H
    rows.append(inst.outputs())
    for k in range(n):
        inst.set(_inputs(plant, 100 + k))
        inst.step(t, H)
        t += H
        rows.append(inst.outputs())
    return np.array(rows)


def _expect_one_error(inst, n_before: int, pattern: str) -> None:
    new = inst.log[n_before:]
    errors = [r for r in new if r.status >= fmi2Error]
    assert len(errors) == 1, f"expected one error message, got {[(r.status, r.message) for r in new]}"
    assert errors[0].category == "logStatusError"
    assert re.search(pattern, errors[0].message), f"{errors[0].message!r} does not match {pattern!r}"
    assert errors[0].instance == inst.fmu.instanceName


# ------------------------------------------------------------------------------------------------ cases

def _vr(inst, *names):
    return inst.vrs(names)


@dataclass(frozen=True)
class Case:
    id: str
    call: Callable  # (inst, t) -> status
    pattern: str  # regex the logged error message must match


CS_RUNNING_CASES = [
    Case("setReal-output", lambda i, t: i.set_real_status({"x": 2.0}),
         r"fmi2SetReal: variable 'x' cannot be set in state StepComplete"),
    Case("setReal-state-rate-output", lambda i, t: i.set_real_status({"dgamma": 1.0}), r"'dgamma' cannot be set"),
    Case("setReal-local-derivative", lambda i, t: i.set_real_status({"der(vz)": 1.0}), r"'der\(vz\)' cannot be set"),
    Case("setReal-cable-length", lambda i, t: i.set_real_status({"cable_length[2]": 1.0}),
         r"'cable_length\[2\]' cannot be set"),
    Case("setReal-fixed-g-after-init", lambda i, t: i.set_real_status({"g": 9.0}),
         r"'g' cannot be set in state StepComplete"),
    Case("setReal-fixed-x0-after-init", lambda i, t: i.set_real_status({"x0": 2.0}), r"'x0' cannot be set"),
    Case("setReal-fixed-integrator_step-after-init", lambda i, t: i.set_real_status({"integrator_step": 1e-4}),
         r"'integrator_step' cannot be set"),
    Case("setReal-valid-then-invalid-changes-nothing",
         lambda i, t: i.set_real_status({"tension[1]": 1.0, "tension[2]": 2.0, "anchor[1].x": 0.5}),
         r"'anchor\[1\]\.x' cannot be set"),
    Case("getReal-unknown-vr", lambda i, t: i.raw("fmi2GetReal", (ctypes.c_uint * 2)(0, 171), 2,
                                                  (ctypes.c_double * 2)()), r"unknown Real value reference 171"),
    Case("getReal-huge-vr", lambda i, t: i.raw("fmi2GetReal", (ctypes.c_uint * 1)(2**32 - 1), 1,
                                               (ctypes.c_double * 1)()), r"unknown .*4294967295"),
    Case("setReal-unknown-vr", lambda i, t: i.raw("fmi2SetReal", (ctypes.c_uint * 2)(0, 171), 2,
                                                  (ctypes.c_double * 2)(1.0, 2.0)), r"unknown value reference 171"),
    Case("getInteger-unknown-vr", lambda i, t: i.raw("fmi2GetInteger", (ctypes.c_uint * 1)(0), 1,
                                                     (ctypes.c_int * 1)()), r"unknown Integer value reference 0"),
    Case("setBoolean-unknown-vr", lambda i, t: i.raw("fmi2SetBoolean", (ctypes.c_uint * 1)(0), 1,
                                                     (ctypes.c_int * 1)(1)), r"unknown value reference 0"),
    Case("getReal-NULL-vr", lambda i, t: i.raw("fmi2GetReal", None, 2, (ctypes.c_double * 2)()),
         r"fmi2GetReal: argument 'vr' is NULL"),
    Case("setReal-NULL-vr", lambda i, t: i.raw("fmi2SetReal", None, 2, (ctypes.c_double * 2)(1.0, 2.0)),
         r"fmi2SetReal: argument 'vr' is NULL"),
    Case("getReal-NULL-value", lambda i, t: i.raw("fmi2GetReal", _vr(i, "x", "y"), 2, None),
         r"fmi2GetReal: argument 'value' is NULL"),
    Case("setReal-NULL-value", lambda i, t: i.raw("fmi2SetReal", _vr(i, "tension[1]"), 1, None),
         r"fmi2SetReal: argument 'value' is NULL"),
    Case("tension-nan", lambda i, t: i.set_real_status({"tension[1]": math.nan}),
         r"not finite.*'tension\[1\]'|'tension\[1\]'.*not finite"),
    Case("tension-plus-inf", lambda i, t: i.set_real_status({"tension[2]": math.inf}),
         r"not finite.*'tension\[2\]'|'tension\[2\]'.*not finite"),
    Case("tension-minus-inf", lambda i, t: i.set_real_status({"tension[4]": -math.inf}),
         r"not finite.*'tension\[4\]'|'tension\[4\]'.*not finite"),
    Case("tension-nan-after-valid", lambda i, t: i.set_real_status({"tension[1]": 10.0, "tension[3]": math.nan}),
         r"'tension\[3\]'"),
    Case("doStep-h-zero", lambda i, t: i.do_step_status(t, 0.0), r"communicationStepSize .* must be > 0"),
    Case("doStep-h-negative", lambda i, t: i.do_step_status(t, -1e-3), r"communicationStepSize .* must be > 0"),
    Case("doStep-h-nan", lambda i, t: i.do_step_status(t, math.nan), r"communicationStepSize"),
    Case("doStep-h-inf", lambda i, t: i.do_step_status(t, math.inf), r"communicationStepSize"),
    Case("doStep-point-ahead", lambda i, t: i.do_step_status(t + H, H),
         r"currentCommunicationPoint .* is not the FMU's time"),
    Case("doStep-point-behind", lambda i, t: i.do_step_status(0.0, H), r"currentCommunicationPoint"),
    Case("doStep-point-nan", lambda i, t: i.do_step_status(math.nan, H), r"currentCommunicationPoint"),
    Case("enterInitializationMode-again", lambda i, t: i.raw("fmi2EnterInitializationMode"),
         r"fmi2EnterInitializationMode: not allowed in state StepComplete"),
    Case("exitInitializationMode-again", lambda i, t: i.raw("fmi2ExitInitializationMode"),
         r"fmi2ExitInitializationMode: not allowed in state StepComplete"),
    Case("setupExperiment-after-init", lambda i, t: i.raw("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0),
         r"fmi2SetupExperiment: not allowed in state StepComplete"),
    Case("setRealInputDerivatives", lambda i, t: i.raw("fmi2SetRealInputDerivatives", _vr(i, "tension[1]"), 1,
                                                       (ctypes.c_int * 1)(1), (ctypes.c_double * 1)(1.0)),
         r"fmi2SetRealInputDerivatives"),
    Case("getRealOutputDerivatives", lambda i, t: i.raw("fmi2GetRealOutputDerivatives", _vr(i, "x"), 1,
                                                        (ctypes.c_int * 1)(1), (ctypes.c_double * 1)()),
         r"fmi2GetRealOutputDerivatives"),
    Case("getDirectionalDerivative", lambda i, t: i.raw("fmi2GetDirectionalDerivative", _vr(i, "x"), 1,
                                                        _vr(i, "tension[1]"), 1, (ctypes.c_double * 1)(1.0),
                                                        (ctypes.c_double * 1)()),
         r"fmi2GetDirectionalDerivative: not provided"),
    Case("setFMUstate-NULL", lambda i, t: i.raw("fmi2SetFMUstate", None), r"'FMUstate' is NULL"),
    Case("getRealStatus-NULL", lambda i, t: i.raw("fmi2GetRealStatus", 2, None), r"'value' is NULL"),
]

# Model Exchange functions called on a Co-Simulation instance. The wrapper checks the state first, then the
# interface type: either reason is a correct answer, but the message must name the function.
_ME_ONLY = r"(not available for a Co-Simulation instance|not allowed in state StepComplete)"
CS_RUNNING_CASES += [
    Case("ME-getDerivatives-on-CS", lambda i, t: i.raw("fmi2GetDerivatives", (ctypes.c_double * 12)(), 12),
         r"fmi2GetDerivatives: " + _ME_ONLY),
    Case("ME-getContinuousStates-on-CS", lambda i, t: i.raw("fmi2GetContinuousStates", (ctypes.c_double * 12)(),
                                                            12), r"fmi2GetContinuousStates: " + _ME_ONLY),
    Case("ME-setContinuousStates-on-CS", lambda i, t: i.raw("fmi2SetContinuousStates", (ctypes.c_double * 12)(),
                                                            12), r"fmi2SetContinuousStates: " + _ME_ONLY),
    Case("ME-setTime-on-CS", lambda i, t: i.raw("fmi2SetTime", 1.0), r"fmi2SetTime: " + _ME_ONLY),
    Case("ME-enterEventMode-on-CS", lambda i, t: i.raw("fmi2EnterEventMode"), r"fmi2EnterEventMode: " + _ME_ONLY),
    Case("ME-enterContinuousTimeMode-on-CS", lambda i, t: i.raw("fmi2EnterContinuousTimeMode"),
         r"fmi2EnterContinuousTimeMode: " + _ME_ONLY),
    Case("ME-newDiscreteStates-on-CS", lambda i, t: i.raw("fmi2NewDiscreteStates", ctypes.byref(fmi2EventInfo())),
         r"fmi2NewDiscreteStates: " + _ME_ONLY),
    Case("ME-completedIntegratorStep-on-CS",
         lambda i, t: i.raw("fmi2CompletedIntegratorStep", 1, ctypes.byref(ctypes.c_int()),
                            ctypes.byref(ctypes.c_int())), r"fmi2CompletedIntegratorStep: " + _ME_ONLY),
    Case("ME-getNominals-on-CS", lambda i, t: i.raw("fmi2GetNominalsOfContinuousStates",
                                                    (ctypes.c_double * 12)(), 12),
         r"fmi2GetNominalsOfContinuousStates: " + _ME_ONLY),
]


@pytest.mark.parametrize("case", CS_RUNNING_CASES, ids=[c.id for c in CS_RUNNING_CASES])
def test_misuse_of_running_cs_instance(make_instance, plant, case):
    inst = make_instance(name="victim")
    twin = make_instance(name="twin")
    t = _warm_up(inst, plant)
    t_twin = _warm_up(twin, plant)
    before = _all_reals(inst)
    n_log = len(inst.log)
    assert case.call(inst, t) == fmi2Error
    _expect_one_error(inst, n_log, case.pattern)
    assert inst.last_successful_time() == t
    assert np.array_equal(_all_reals(inst), before), "the refused call changed the instance"
    assert np.array_equal(_continue(inst, plant, t), _continue(twin, plant, t_twin))
    assert len(inst.errors()) == 1  # nothing else went wrong afterwards


BEFORE_INIT_CASES = [
    Case("doStep-before-init", lambda i, t: i.do_step_status(0.0, H), r"fmi2DoStep: not allowed in state Instantiated"),
    Case("getReal-before-enterInitializationMode",
         lambda i, t: i.raw("fmi2GetReal", _vr(i, "x"), 1, (ctypes.c_double * 1)()),
         r"fmi2GetReal: not allowed in state Instantiated"),
    Case("exitInitializationMode-before-enter", lambda i, t: i.raw("fmi2ExitInitializationMode"),
         r"fmi2ExitInitializationMode: not allowed in state Instantiated"),
    Case("terminate-before-init", lambda i, t: i.raw("fmi2Terminate"), r"fmi2Terminate: not allowed in state"),
    Case("setReal-output-before-init", lambda i, t: i.set_real_status({"z": 0.0}),
         r"'z' cannot be set in state Instantiated"),
    Case("parameter-nan-before-init", lambda i, t: i.set_real_status({"mass": math.nan}), r"'mass'"),
]


BEFORE_INIT_CASES += [
    Case("setupExperiment-stop-before-start", lambda i, t: i.raw("fmi2SetupExperiment", 0, 0.0, 0.0, 1, -1.0),
         r"fmi2SetupExperiment: invalid start time"),
    Case("setupExperiment-start-nan", lambda i, t: i.raw("fmi2SetupExperiment", 0, 0.0, math.nan, 0, 0.0),
         r"fmi2SetupExperiment: invalid start time nan"),
    Case("setDebugLogging-NULL-categories", lambda i, t: i.raw("fmi2SetDebugLogging", 1, 2, None),
         r"fmi2SetDebugLogging: argument 'categories' is NULL"),
    Case("getDerivatives-on-CS-instantiated", lambda i, t: i.raw("fmi2GetDerivatives", (ctypes.c_double * 12)(),
                                                                 12), r"fmi2GetDerivatives"),
]


@pytest.mark.parametrize("case", BEFORE_INIT_CASES, ids=[c.id for c in BEFORE_INIT_CASES])
def test_misuse_before_initialization(make_instance, plant, case):
    inst = make_instance(name="early")
    twin = make_instance(name="twin")
    inst.fmu.setupExperiment(startTime=0.0)
    n_log = len(inst.log)
    assert case.call(inst, 0.0) == fmi2Error
    _expect_one_error(inst, n_log, case.pattern)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    twin.initialize()
    assert np.array_equal(_all_reals(inst), _all_reals(twin))
    assert np.array_equal(_continue(inst, plant, 0.0), _continue(twin, plant, 0.0))


INIT_MODE_CASES = [
    Case("doStep-in-initialization-mode", lambda i, t: i.do_step_status(0.0, H),
         r"fmi2DoStep: not allowed in state InitializationMode"),
    Case("setReal-output-in-initialization-mode", lambda i, t: i.set_real_status({"vx": 1.0}),
         r"'vx' cannot be set in state InitializationMode"),
    Case("enterInitializationMode-twice", lambda i, t: i.raw("fmi2EnterInitializationMode"),
         r"not allowed in state InitializationMode"),
]


@pytest.mark.parametrize("case", INIT_MODE_CASES, ids=[c.id for c in INIT_MODE_CASES])
def test_misuse_in_initialization_mode(make_instance, plant, case):
    inst = make_instance(name="initializing")
    twin = make_instance(name="twin")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    n_log = len(inst.log)
    assert case.call(inst, 0.0) == fmi2Error
    _expect_one_error(inst, n_log, case.pattern)
    inst.fmu.exitInitializationMode()
    twin.initialize()
    assert np.array_equal(_all_reals(inst), _all_reals(twin))
    assert np.array_equal(_continue(inst, plant, 0.0), _continue(twin, plant, 0.0))


# ------------------------------------------------------------------------------------------------ ME

ME_STATE = np.r_[1.2, 0.9, 1.1, 0.1, -0.2, 0.3, 0.5, -0.4, 0.2, 1.0, -1.5, 0.7]


def _me_ready(make_instance, name):
    inst = make_instance("ME", name=name).initialize()
    inst.fmu.enterContinuousTimeMode()
    assert inst.raw("fmi2SetContinuousStates", (ctypes.c_double * 12)(*ME_STATE), 12) == fmi2OK
    inst.set({"tension[1]": 150.0, "tension[2]": 90.0})
    return inst


def _derivatives(inst) -> np.ndarray:
    dx = (ctypes.c_double * 12)()
    assert inst.raw("fmi2GetDerivatives", dx, 12) == fmi2OK, inst.messages()
    return np.array(dx[:])


_bad_states = ME_STATE.copy()
_bad_states[4] = math.nan
ME_CASES = [
    Case("CS-doStep-on-ME", lambda i, t: i.do_step_status(0.0, H), r"fmi2DoStep: (not available for a Model "
                                                                    r"Exchange instance|not allowed in state)"),
    Case("setContinuousStates-nan", lambda i, t: i.raw("fmi2SetContinuousStates",
                                                       (ctypes.c_double * 12)(*_bad_states), 12),
         r"fmi2SetContinuousStates: x\[4\] = nan is not finite"),
    Case("setContinuousStates-wrong-nx", lambda i, t: i.raw("fmi2SetContinuousStates",
                                                            (ctypes.c_double * 11)(*ME_STATE[:11]), 11),
         r"nx = 11, the FMU has 12 states"),
    Case("setContinuousStates-NULL", lambda i, t: i.raw("fmi2SetContinuousStates", None, 12), r"is NULL"),
    Case("getDerivatives-NULL", lambda i, t: i.raw("fmi2GetDerivatives", None, 12), r"fmi2GetDerivatives.*NULL"),
    Case("getDerivatives-wrong-nx", lambda i, t: i.raw("fmi2GetDerivatives", (ctypes.c_double * 13)(), 13),
         r"fmi2GetDerivatives: size 13 given, 12 expected"),
    Case("setTime-nan", lambda i, t: i.raw("fmi2SetTime", math.nan), r"fmi2SetTime: time nan is not finite"),
    Case("setReal-fixed-parameter-continuous-mode", lambda i, t: i.set_real_status({"inertia.zz": 1.0}),
         r"'inertia\.zz' cannot be set in state ContinuousTimeMode"),
    Case("tension-nan-ME", lambda i, t: i.set_real_status({"tension[2]": math.nan}), r"'tension\[2\]'"),
    Case("newDiscreteStates-in-continuous-mode", lambda i, t: i.raw("fmi2NewDiscreteStates",
                                                                    ctypes.byref(fmi2EventInfo())),
         r"fmi2NewDiscreteStates: not allowed in state ContinuousTimeMode"),
]


@pytest.mark.parametrize("case", ME_CASES, ids=[c.id for c in ME_CASES])
def test_misuse_of_me_instance(make_instance, case):
    inst = _me_ready(make_instance, "victim")
    twin = _me_ready(make_instance, "twin")
    before = _all_reals(inst)
    n_log = len(inst.log)
    assert case.call(inst, 0.0) == fmi2Error
    _expect_one_error(inst, n_log, case.pattern)
    assert np.array_equal(_all_reals(inst), before)
    assert np.array_equal(_derivatives(inst), _derivatives(twin))
    other = ME_STATE + 0.01
    for probe in (inst, twin):
        assert probe.raw("fmi2SetContinuousStates", (ctypes.c_double * 12)(*other), 12) == fmi2OK
    assert np.array_equal(_derivatives(inst), _derivatives(twin))


# ------------------------------------------------------------------------------------------------ instantiate


def _raw_instantiate(plant, log_callbacks, name: bytes | None, guid: bytes | None, kind: int = fmi2CoSimulation):
    """fmi2Instantiate called directly; returns (component or None, log records, the FMU2Slave, callbacks)."""
    log: list = []
    make_callbacks = log_callbacks
    callbacks = make_callbacks(log)
    fmu = FMU2Slave(guid=plant.md.guid, unzipDirectory=str(plant.unzipdir), modelIdentifier="cdpr_plant",
                    instanceName="raw")
    uri = pathlib.Path(plant.unzipdir, "resources").as_uri().encode()
    component = fmu.fmi2Instantiate(name, kind, guid, uri, ctypes.byref(callbacks), 0, 0)
    return component, log, fmu, callbacks


@pytest.mark.parametrize(("name", "guid", "kind", "pattern"), [
    (b"plant", b"{00000000-0000-0000-0000-000000000000}", fmi2CoSimulation, r"GUID does not match"),
    (b"plant", b"", fmi2CoSimulation, r"GUID"),
    (b"plant", None, fmi2ModelExchange, r"GUID"),
    (b"", None, fmi2CoSimulation, r"empty instance name"),  # guid filled in below
    (None, None, fmi2CoSimulation, r"empty instance name"),
    (b"plant", None, 7, r"interface type not supported"),
], ids=["wrong-guid", "empty-guid", "null-guid-ME", "empty-name", "null-name", "bad-fmuType"])
def test_instantiate_refuses(plant, log_callbacks, name, guid, kind, pattern, make_instance):
    if guid is None and "GUID" not in pattern:
        guid = plant.md.guid.encode()
    component, log, fmu, _callbacks = _raw_instantiate(plant, log_callbacks, name, guid, kind)
    try:
        assert component is None
        errors = [r for r in log if r.status == fmi2Error]
        assert len(errors) == 1 and re.search(pattern, errors[0].message), log
    finally:
        fmu.freeLibrary()
    # the process lives and the FMU still instantiates normally
    inst = make_instance()
    inst.initialize()
    assert inst.do_step_status(0.0, H) == fmi2OK


def test_free_instance_without_terminate_in_every_state(make_instance, plant):
    reference = _continue(make_instance(name="reference").initialize(), plant, 0.0)
    for stage in ("instantiated", "setup", "init", "running", "failed-call", "terminated"):
        inst = make_instance(name=stage)
        if stage != "instantiated":
            inst.fmu.setupExperiment(startTime=0.0)
        if stage in ("init", "running", "failed-call", "terminated"):
            inst.fmu.enterInitializationMode()
        if stage in ("running", "failed-call", "terminated"):
            inst.fmu.exitInitializationMode()
            _continue(inst, plant, 0.0)
        if stage == "failed-call":
            assert inst.do_step_status(123.0, H) == fmi2Error
        if stage == "terminated":
            inst.fmu.terminate()
        inst.free()  # fmi2FreeInstance, whatever the state
    make_instance("ME", name="me-free").free()
    fresh = make_instance(name="after").initialize()
    assert np.array_equal(_continue(fresh, plant, 0.0), reference)


def test_free_instance_null_is_harmless(make_instance):
    inst = make_instance()
    inst.fmu.fmi2FreeInstance(None)
    inst.initialize()
    assert inst.do_step_status(0.0, H) == fmi2OK


def test_terminate_then_step_is_refused(make_instance, plant):
    inst = make_instance()
    t = _warm_up(inst, plant)
    inst.fmu.terminate()
    out = inst.outputs()  # outputs stay readable after terminate
    n_log = len(inst.log)
    assert inst.do_step_status(t, H) == fmi2Error
    _expect_one_error(inst, n_log, r"fmi2DoStep: not allowed in state Terminated")
    n_log = len(inst.log)
    assert inst.raw("fmi2Terminate") == fmi2Error
    _expect_one_error(inst, n_log, r"fmi2Terminate: not allowed in state Terminated")
    assert np.array_equal(inst.outputs(), out)


def test_reset_then_reuse_equals_fresh_instance(make_instance, plant):
    inst = make_instance(name="reused")
    inst.fmu.setupExperiment(startTime=0.0, stopTime=0.025)
    inst.set({"mass": 45.0, "x0": 1.5, "integrator_step": 1e-4, "tension[1]": -3.0})
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    _continue(inst, plant, 0.0)
    assert len(inst.warnings()) == 1  # the negative tension
    inst.fmu.reset()
    n_warn = len(inst.warnings())
    inst.initialize()
    fresh = make_instance(name="fresh").initialize()
    assert inst.last_successful_time() == 0.0
    assert np.array_equal(_all_reals(inst), _all_reals(fresh))
    assert np.array_equal(_continue(inst, plant, 0.0), _continue(fresh, plant, 0.0))
    # the old stop time (0.025) is gone with the reset
    t = inst.last_successful_time()
    assert inst.do_step_status(t, 0.05) == fmi2OK, inst.messages()
    assert fresh.do_step_status(t, 0.05) == fmi2OK
    assert np.array_equal(inst.outputs(), fresh.outputs())
    # the once-per-cable warning is armed again, as in a fresh instance
    inst.set({"tension[1]": -1.0})
    fresh.set({"tension[1]": -1.0})
    assert len(inst.warnings()) == n_warn + 1 and len(fresh.warnings()) == 1


# ------------------------------------------------------------------------------------------------ tensions


def test_negative_tension_logged_once_per_cable_and_acts_as_zero(make_instance, plant):
    tau0 = plant.start(TENSIONS)
    pushing = make_instance(name="pushing").initialize()
    slack = make_instance(name="slack").initialize()
    t = 0.0
    rows_p, rows_s = [], []
    for k in range(500):
        tau = tau0.copy()
        tau[0] = -5.0 - k  # always negative
        tau[2] = -0.1 if k % 3 == 0 else tau0[2]  # sometimes negative
        tau_s = np.maximum(tau, 0.0)
        statuses = (pushing.set_real_status(dict(zip(TENSIONS, tau, strict=True))),
                    slack.set_real_status(dict(zip(TENSIONS, tau_s, strict=True))))
        assert statuses[0] in (fmi2OK, fmi2Warning) and statuses[1] == fmi2OK
        pushing.step(t, H)
        slack.step(t, H)
        t = k * H + H
        rows_p.append(pushing.outputs())
        rows_s.append(slack.outputs())
    assert np.array_equal(np.array(rows_p), np.array(rows_s))
    assert rows_p[-1][2] < plant.starts["z0"] - 0.01  # with cable 1 slack the platform drops
    warnings = pushing.warnings()
    assert len(warnings) == 2, [w.message for w in warnings]
    for w, cable in zip(warnings, (1, 3), strict=True):
        assert f"tension[{cable}]" in w.message and "cannot push" in w.message, w.message
        assert w.category == "logStatusWarning"
    assert pushing.errors() == [] and slack.log == []
    # the set value is stored as given (the FMU reports the input it received)
    assert pushing.get(["tension[1]"])[0] == -5.0 - 499


# ------------------------------------------------------------------------------------------------ FMU state


def _state_blob(inst) -> bytes:
    state = inst.fmu.getFMUstate()
    blob = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    return blob


@pytest.mark.parametrize("corruption", ["truncated", "extended", "bad-magic", "bad-guid"])
def test_corrupt_serialized_state_is_refused(make_instance, plant, corruption):
    donor = make_instance(name="donor")
    _warm_up(donor, plant)
    blob = bytearray(_state_blob(donor))
    if corruption == "truncated":
        blob = blob[:-8]
    elif corruption == "extended":
        blob = blob + b"\0" * 8
    elif corruption == "bad-magic":
        blob[0] ^= 0xFF
    else:
        k = bytes(blob).index(plant.md.guid.encode())
        blob[k + 1] = ord("0") if blob[k + 1] != ord("0") else ord("1")
    inst = make_instance(name="victim")
    twin = make_instance(name="twin")
    t = _warm_up(inst, plant)
    _warm_up(twin, plant)
    before = _all_reals(inst)
    state = ctypes.c_void_p()
    buffer = ctypes.create_string_buffer(bytes(blob), len(blob))
    n_log = len(inst.log)
    assert inst.raw("fmi2DeSerializeFMUstate", buffer, len(blob), ctypes.byref(state)) == fmi2Error
    _expect_one_error(inst, n_log, r"fmi2DeSerializeFMUstate: .*(bytes given|does not belong)")
    assert state.value is None  # nothing allocated
    assert np.array_equal(_all_reals(inst), before)
    assert np.array_equal(_continue(inst, plant, t), _continue(twin, plant, t))


@pytest.mark.parametrize(("source", "target"), [("CS", "ME"), ("ME", "CS")])
def test_fmu_state_of_other_interface_type_is_refused(make_instance, plant, source, target):
    """A state carries its instance's machine state: set into the other interface type it would leave the
    instance in a state of the wrong state machine (an ME instance in StepComplete, stuck)."""
    donor = make_instance(source, name="donor")
    if source == "CS":
        _warm_up(donor, plant)
    else:
        donor.initialize()
    state = donor.fmu.getFMUstate()
    blob = donor.fmu.serializeFMUstate(state)
    victim = make_instance(target, name="victim").initialize()
    before = _all_reals(victim)
    kind = {"CS": "Co-Simulation", "ME": "Model Exchange"}[source]
    n_log = len(victim.log)
    status = victim.raw("fmi2SetFMUstate", state)
    donor.fmu.freeFMUstate(state)
    assert status == fmi2Error, f"a {kind} state was set into a {target} instance"
    _expect_one_error(victim, n_log, rf"fmi2SetFMUstate: .*{kind}")
    restored = ctypes.c_void_p()
    buffer = ctypes.create_string_buffer(blob, len(blob))
    n_log = len(victim.log)
    assert victim.raw("fmi2DeSerializeFMUstate", buffer, len(blob), ctypes.byref(restored)) == fmi2Error
    _expect_one_error(victim, n_log, rf"fmi2DeSerializeFMUstate: .*{kind}")
    assert np.array_equal(_all_reals(victim), before)
    if target == "ME":
        assert victim.raw("fmi2EnterContinuousTimeMode") == fmi2OK, victim.messages()
    else:
        assert victim.do_step_status(0.0, H) == fmi2OK, victim.messages()


# ------------------------------------------------------------------------------------------------ refused steps


def test_step_past_stop_time_is_refused(make_instance, plant):
    inst = make_instance()
    twin = make_instance(name="twin")
    for i in (inst, twin):
        i.initialize(stop_time=0.0105)
    t = 0.0
    for k in range(10):
        inst.step(t, H)
        twin.step(t, H)
        t = k * H + H
    before = _all_reals(inst)
    n_log = len(inst.log)
    assert inst.do_step_status(t, H) == fmi2Error
    _expect_one_error(inst, n_log, r"fmi2DoStep: a step to .* passes the stop time")
    assert np.array_equal(_all_reals(inst), before)
    assert inst.last_successful_time() == t
    assert inst.do_step_status(t, 0.0105 - t) == fmi2OK  # up to the stop time is fine
    assert twin.do_step_status(t, 0.0105 - t) == fmi2OK
    assert np.array_equal(inst.outputs(), twin.outputs())


@pytest.mark.parametrize("why", ["too-many-substeps", "zero-length-cable"])
def test_step_that_cannot_be_taken_is_discarded_and_state_kept(make_instance, plant, why):
    inst = make_instance()
    if why == "zero-length-cable":  # attachment point 1 exactly on anchor 1
        a, b = plant.starts, plant.starts
        start = {"x0": a["anchor[1].x"] - b["attach[1].x"], "y0": a["anchor[1].y"] - b["attach[1].y"],
                 "z0": a["anchor[1].z"] - b["attach[1].z"], "alpha0": 0.0, "beta0": 0.0, "gamma0": 0.0}
        inst.initialize(start)
        h = H
    else:
        inst.initialize()
        h = 1e6  # 1e9 substeps of integrator_step
    saved = inst.fmu.getFMUstate()
    before = inst.states()
    n_log = len(inst.log)
    assert inst.do_step_status(0.0, h) == 2  # fmi2Discard
    new = [r for r in inst.log[n_log:] if r.status >= 2]
    assert len(new) == 1 and new[0].status == 2 and "fmi2DoStep" in new[0].message, new
    assert inst.last_successful_time() == 0.0
    assert np.array_equal(inst.states(), before)
    n_log = len(inst.log)
    assert inst.do_step_status(0.0, H) == fmi2Error  # StepFailed: no further steps
    _expect_one_error(inst, n_log, r"fmi2DoStep: not allowed in state StepFailed")
    terminated = ctypes.c_int(1)
    assert inst.raw("fmi2GetBooleanStatus", 3, ctypes.byref(terminated)) == fmi2OK and terminated.value == 0
    if why == "too-many-substeps":  # going back to a saved state recovers the instance
        inst.fmu.setFMUstate(saved)
        assert inst.do_step_status(0.0, H) == fmi2OK
    inst.fmu.freeFMUstate(saved)
    inst.fmu.reset()  # and so does reset
    inst.initialize()
    assert inst.do_step_status(0.0, H) == fmi2OK


@pytest.mark.parametrize(("bad", "pattern"), [
    ({"mass": 0.0}, r"parameter 'mass' = 0 must be > 0"),
    ({"mass": -30.0}, r"'mass'"),
    ({"inertia.xy": 2.0}, r"'inertia\.\*'.*positive definite"),
    ({"inertia.zz": 0.0}, r"positive definite"),
    ({"integrator_step": 0.0}, r"'integrator_step' = 0 must be > 0"),
    ({"g": -9.81}, r"parameter 'g' = -9\.81 must be >= 0"),
    ({"beta0": math.pi / 2}, r"'beta0'.*singularity"),
], ids=["mass-zero", "mass-negative", "inertia-indefinite", "inertia-singular", "integrator_step-zero",
        "g-negative", "beta0-singular"])
def test_invalid_parameter_refused_at_exit_initialization(make_instance, plant, bad, pattern):
    """The FMU stays in initialization mode, so that the parameter can be corrected."""
    inst = make_instance(name="bad-parameters")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(bad)
    inst.fmu.enterInitializationMode()
    n_log = len(inst.log)
    assert inst.raw("fmi2ExitInitializationMode") == fmi2Error
    _expect_one_error(inst, n_log, pattern)
    assert inst.do_step_status(0.0, H) == fmi2Error  # not initialized
    inst.set({name: plant.starts[name] for name in bad})  # still settable: in initialization mode
    assert inst.raw("fmi2ExitInitializationMode") == fmi2OK
    fresh = make_instance(name="fresh").initialize()
    assert np.array_equal(_continue(inst, plant, 0.0), _continue(fresh, plant, 0.0))


_NULL_COMPONENT_SCRIPT = """
import ctypes, json, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave
md = read_model_description(sys.argv[1])
statuses = {}
for cls in (FMU2Slave, FMU2Model):
    fmu = cls(guid=md.guid, unzipDirectory=sys.argv[2], modelIdentifier="cdpr_plant", instanceName="null")
    for name, f in fmu._functions.items():
        if name in ("fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2Instantiate", "fmi2FreeInstance"):
            continue
        args = [0.0 if t is ctypes.c_double else (0 if t in (ctypes.c_int, ctypes.c_uint, ctypes.c_size_t)
                else None) for t in f.argtypes]
        statuses[name] = f(*args)  # component NULL, every pointer NULL, every number 0
    fmu.fmi2FreeInstance(None)
print(json.dumps(statuses))
"""


def test_every_function_with_null_component_returns_error(plant):
    """Run in a child process, so that a crash is a test failure rather than the end of the test run."""
    result = subprocess.run([sys.executable, "-c", _NULL_COMPONENT_SCRIPT, str(plant.archive), str(plant.unzipdir)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, f"the process died ({result.returncode}): {result.stderr}"
    statuses = json.loads(result.stdout)
    assert len(statuses) == 40  # 44 functions minus the four without a component argument
    assert {name: s for name, s in statuses.items() if s != fmi2Error} == {}
