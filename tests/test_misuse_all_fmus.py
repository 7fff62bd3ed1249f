"""FMI 2.0 API misuse, for every FMU the project builds (plant, controller, trajectory, winch, drive,
plant_elastic, sensors, estimator; the plant's own deeper suite is test_fmu_api_misuse.py): wrong call order,
NULL component and arrays, n = 0, unknown value references, a parameter set after initialization, NaN and huge
inputs, doStep with h <= 0 or a wrong time, reset and reuse, free without terminate, 200 instances, instances used
from several threads.

Every misuse is answered with fmi2Error and one error log line naming the function, never a crash; the
instance keeps working and continues bit-identically to a twin that never saw the misuse.
"""

from __future__ import annotations

import ctypes
import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import FMI2_DISCARD, FMI2_ERROR, FMI2_OK, FMI2_WARNING, Instance, PlantFMU

from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.fmu.catalog import SOURCE_DIRS

#: the FMUs generated for a robot's n cables, as "model:robot file" (the sensors and the estimator of [sensing]);
#: not the 3-cable estimator: these tests' 1 % input wiggles move a cable 8 mm per step, no motion a platform on 3
#: cables can make, and its filter, which re-admits lasting disagreements (nis_gate_steps), ends at the Euler-angle
#: singularity (fmi2Discard); .ci/sanitize.sh runs its call sequences with the gate kept closed
GENERATED = ("cdpr_sensors:robots/cogiro_8.toml", "cdpr_estimator:robots/cogiro_8.toml")
FMUS = tuple(SOURCE_DIRS) + GENERATED
H = 1e-3


class Target(PlantFMU):
    """An extracted FMU with the names misuse tests need: Real inputs, fixed parameters, outputs."""

    def __init__(self, name: str, archive: Path, unzipdir: Path) -> None:
        super().__init__(archive, unzipdir)
        self.name = name
        real = [v for v in self.md.modelVariables if v.type == "Real"]
        self.inputs = [v.name for v in real if v.causality == "input"]
        self.parameters = [v.name for v in real if v.causality == "parameter"]
        self.outputs = [v.name for v in real if v.causality == "output"]
        self.n_real = len(real)
        self.booleans = [v.name for v in self.md.modelVariables if v.type == "Boolean"]
        #: declared upper bounds of the Real inputs
        self.maxima = {v.name: float(v.max) for v in real if v.causality == "input" and v.max is not None}

    def changed_input(self, name: str) -> float:
        """Another valid value of input ``name`` than its start: 1 % more; for a start of 0, 1e-3, or the
        declared max where it is 1 (a flag or a fraction in [0, 1]: cable_lost[i] takes 0 or 1 only)."""
        start = self.starts[name]
        return start * 1.01 if start else (1.0 if self.maxima.get(name) == 1.0 else 1e-3)


@pytest.fixture(scope="module", params=FMUS)
def target(request, tmp_path_factory) -> Target:
    name, _, robot_file = request.param.partition(":")
    archive = Path(fmu_path(name) if not robot_file else _generated(name, robot_file))
    unzipdir = Path(fmpy.extract(str(archive), str(tmp_path_factory.mktemp(name))))
    return Target(name, archive, unzipdir)


def _generated(model: str, robot_file: str) -> Path:
    """The archive of ``model`` generated for the robot file's n cables, at its start equilibrium."""
    from cdpr_cosim.fmu.robot_plant import plant_equilibrium
    from cdpr_cosim.fmu.robot_sensing import robot_sensing_path
    from cdpr_cosim.scenario.robot import load_robot

    robot = load_robot(Path(__file__).resolve().parent.parent / robot_file)
    return robot_sensing_path(model, robot.geometry, plant_equilibrium(robot))


@pytest.fixture
def make(target):
    created: list[Instance] = []

    def factory(name: str = "inst") -> Instance:
        inst = Instance(target, name=name)
        created.append(inst)
        return inst

    yield factory
    for inst in created:
        inst.free()


def _inputs(target: Target, k: int) -> dict[str, float]:
    """Slowly varying inputs around the start values (nothing for the trajectory, which has none)."""
    return {n: target.starts[n] * (1.0 + 0.01 * math.sin(0.3 * k + j)) for j, n in enumerate(target.inputs)}


def _run(inst: Instance, target: Target, t: float, n: int) -> tuple[float, np.ndarray]:
    rows = []
    for k in range(n):
        if target.inputs:
            inst.set(_inputs(target, k))
        inst.step(t, H)
        t = round(t + H, 12)
        rows.append(inst.get(target.outputs))
    return t, np.array(rows)


def _everything(inst: Instance, target: Target) -> np.ndarray:
    """Every Real variable (parameters, inputs, outputs, locals) of the instance."""
    status, values = inst.get_real_status([n for n, v in target.variables.items() if v.type == "Real"])
    assert status <= FMI2_WARNING, inst.messages()
    return values


def _one_error(inst: Instance, n_before: int, function: str) -> None:
    errors = [r for r in inst.log[n_before:] if r.status >= FMI2_ERROR]
    assert len(errors) == 1, [(r.status, r.message) for r in inst.log[n_before:]]
    assert errors[0].category == "logStatusError" and errors[0].message.startswith(function), errors[0].message


def _vrs(*values: int):
    return (ctypes.c_uint * len(values))(*values)


def _reals(n: int, value: float = 0.0):
    return (ctypes.c_double * n)(*([value] * n))


# ------------------------------------------------------------------------------------------------ call order

ORDER_CASES = {
    "doStep-before-init": ("instantiated", lambda i, t: i.do_step_status(0.0, H), "fmi2DoStep"),
    "getReal-before-init": ("instantiated", lambda i, t: i.raw("fmi2GetReal", _vrs(0), 1, _reals(1)), "fmi2GetReal"),
    "exit-before-enter": ("instantiated", lambda i, t: i.raw("fmi2ExitInitializationMode"),
                          "fmi2ExitInitializationMode"),
    "terminate-before-init": ("instantiated", lambda i, t: i.raw("fmi2Terminate"), "fmi2Terminate"),
    "doStep-in-init-mode": ("init", lambda i, t: i.do_step_status(0.0, H), "fmi2DoStep"),
    "enter-init-twice": ("init", lambda i, t: i.raw("fmi2EnterInitializationMode"), "fmi2EnterInitializationMode"),
    "enter-init-after-init": ("running", lambda i, t: i.raw("fmi2EnterInitializationMode"),
                              "fmi2EnterInitializationMode"),
    "setup-after-init": ("running", lambda i, t: i.raw("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0),
                         "fmi2SetupExperiment"),
    "ME-call-on-CS": ("running", lambda i, t: i.raw("fmi2SetTime", 1.0), "fmi2SetTime"),
}


@pytest.mark.parametrize("case", list(ORDER_CASES))
def test_wrong_call_order_is_refused(make, target, case) -> None:
    stage, call, function = ORDER_CASES[case]
    inst, twin = make("victim"), make("twin")
    for i in (inst, twin):
        i.fmu.setupExperiment(startTime=0.0)
        if stage in ("init", "running"):
            i.fmu.enterInitializationMode()
        if stage == "running":
            i.fmu.exitInitializationMode()
    n = len(inst.log)
    assert call(inst, 0.0) == FMI2_ERROR
    _one_error(inst, n, function)
    for i in (inst, twin):
        if stage == "instantiated":
            i.fmu.enterInitializationMode()
        if stage != "running":
            i.fmu.exitInitializationMode()
    np.testing.assert_array_equal(_run(inst, target, 0.0, 10)[1], _run(twin, target, 0.0, 10)[1])


# ------------------------------------------------------------------------------------------------ bad arguments

def _bad_argument_cases(target: Target) -> dict:
    out = target.vr[target.outputs[0]]
    param = target.vr[target.parameters[0]]
    cases = {
        "getReal-NULL-vr": (lambda i, t: i.raw("fmi2GetReal", None, 2, _reals(2)), "fmi2GetReal"),
        "getReal-NULL-value": (lambda i, t: i.raw("fmi2GetReal", _vrs(out, out), 2, None), "fmi2GetReal"),
        "setReal-NULL-value": (lambda i, t: i.raw("fmi2SetReal", _vrs(param), 1, None), "fmi2SetReal"),
        "getReal-unknown-vr": (lambda i, t: i.raw("fmi2GetReal", _vrs(out, target.n_real), 2, _reals(2)),
                               "fmi2GetReal"),
        "getReal-vr-2^32-1": (lambda i, t: i.raw("fmi2GetReal", _vrs(2**32 - 1), 1, _reals(1)), "fmi2GetReal"),
        "setReal-unknown-vr": (lambda i, t: i.raw("fmi2SetReal", _vrs(target.n_real + 5), 1, _reals(1, 1.0)),
                               "fmi2SetReal"),
        "getInteger-unknown-vr": (lambda i, t: i.raw("fmi2GetInteger", _vrs(0), 1, (ctypes.c_int * 1)()),
                                  "fmi2GetInteger"),
        "getBoolean-unknown-vr": (lambda i, t: i.raw("fmi2GetBoolean", _vrs(len(target.booleans)), 1,
                                                     (ctypes.c_int * 1)()), "fmi2GetBoolean"),
        "setReal-output": (lambda i, t: i.set_real_status({target.outputs[0]: 1.0}), "fmi2SetReal"),
        "setReal-fixed-parameter-after-init": (lambda i, t: i.set_real_status({target.parameters[0]: 1.0}),
                                               "fmi2SetReal"),
        "doStep-h-zero": (lambda i, t: i.do_step_status(t, 0.0), "fmi2DoStep"),
        "doStep-h-negative": (lambda i, t: i.do_step_status(t, -H), "fmi2DoStep"),
        "doStep-h-nan": (lambda i, t: i.do_step_status(t, math.nan), "fmi2DoStep"),
        "doStep-h-inf": (lambda i, t: i.do_step_status(t, math.inf), "fmi2DoStep"),
        "doStep-time-ahead": (lambda i, t: i.do_step_status(t + 5 * H, H), "fmi2DoStep"),
        "doStep-time-behind": (lambda i, t: i.do_step_status(0.0, H), "fmi2DoStep"),
        "doStep-time-nan": (lambda i, t: i.do_step_status(math.nan, H), "fmi2DoStep"),
        "getFMUstate-NULL": (lambda i, t: i.raw("fmi2GetFMUstate", None), "fmi2GetFMUstate"),
        "deserialize-garbage": (lambda i, t: i.raw("fmi2DeSerializeFMUstate", ctypes.create_string_buffer(64), 64,
                                                   ctypes.byref(ctypes.c_void_p())), "fmi2DeSerializeFMUstate"),
    }
    if target.inputs:
        name = target.inputs[0]
        cases["setReal-input-nan"] = (lambda i, t: i.set_real_status({name: math.nan}), "fmi2SetReal")
        cases["setReal-input-inf"] = (lambda i, t: i.set_real_status({name: -math.inf}), "fmi2SetReal")
        cases["setReal-valid-then-nan"] = (lambda i, t: i.set_real_status({name: 1.0, target.inputs[-1]: math.nan}),
                                           "fmi2SetReal")
    return cases


CASE_IDS = ["getReal-NULL-vr", "getReal-NULL-value", "setReal-NULL-value", "getReal-unknown-vr", "getReal-vr-2^32-1",
            "setReal-unknown-vr", "getInteger-unknown-vr", "getBoolean-unknown-vr", "setReal-output",
            "setReal-fixed-parameter-after-init", "doStep-h-zero", "doStep-h-negative", "doStep-h-nan",
            "doStep-h-inf", "doStep-time-ahead", "doStep-time-behind", "doStep-time-nan", "getFMUstate-NULL",
            "deserialize-garbage", "setReal-input-nan", "setReal-input-inf", "setReal-valid-then-nan"]


@pytest.mark.parametrize("case", CASE_IDS)
def test_bad_arguments_are_refused_and_change_nothing(make, target, case) -> None:
    cases = _bad_argument_cases(target)
    if case not in cases:
        pytest.skip(f"{target.name} has no Real inputs")
    call, function = cases[case]
    inst, twin = make("victim"), make("twin")
    inst.initialize()
    twin.initialize()
    t, _ = _run(inst, target, 0.0, 5)
    _run(twin, target, 0.0, 5)
    before = _everything(inst, target)
    n = len(inst.log)
    assert call(inst, t) == FMI2_ERROR
    _one_error(inst, n, function)
    np.testing.assert_array_equal(_everything(inst, target), before)
    np.testing.assert_array_equal(_run(inst, target, t, 10)[1], _run(twin, target, t, 10)[1])


def test_zero_length_calls_with_null_arrays_are_fine(make, target) -> None:
    """n = 0 with NULL arrays is a valid call (FMI 2.0): fmi2OK, no log line, nothing changed."""
    inst = make()
    inst.initialize()
    before = _everything(inst, target)
    n = len(inst.log)
    for fn in ("fmi2GetReal", "fmi2SetReal", "fmi2GetInteger", "fmi2SetInteger", "fmi2GetBoolean", "fmi2SetBoolean"):
        assert inst.raw(fn, None, 0, None) == FMI2_OK, fn
    assert inst.log[n:] == []
    np.testing.assert_array_equal(_everything(inst, target), before)


def test_null_component_answers_error_in_every_function(target) -> None:
    """Every function of both interfaces with a NULL component (and NULL pointers, zeros), in a child process
    so that a crash is a failure rather than the end of the test run."""
    script = """
import ctypes, json, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave
md = read_model_description(sys.argv[1])
statuses = {}
for cls in (FMU2Slave, FMU2Model):
    if cls is FMU2Model and md.modelExchange is None:
        continue
    fmu = cls(guid=md.guid, unzipDirectory=sys.argv[2], modelIdentifier=sys.argv[3], instanceName="null")
    for name, f in fmu._functions.items():
        if name in ("fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2Instantiate", "fmi2FreeInstance"):
            continue
        args = [0.0 if t is ctypes.c_double else (0 if t in (ctypes.c_int, ctypes.c_uint, ctypes.c_size_t)
                else None) for t in f.argtypes]
        statuses[name] = f(*args)
    fmu.fmi2FreeInstance(None)
print(json.dumps(statuses))
"""
    result = subprocess.run([sys.executable, "-c", script, str(target.archive), str(target.unzipdir),
                             target.model_identifier], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, f"the process died ({result.returncode}): {result.stderr}"
    statuses = json.loads(result.stdout)
    assert len(statuses) >= 26
    assert {name: s for name, s in statuses.items() if s != FMI2_ERROR} == {}


# ------------------------------------------------------------------------------------------------ huge inputs

def test_huge_inputs_never_crash_and_leave_a_finite_state_or_a_refusal(make, target) -> None:
    """1e300 on every input: the FMU either refuses a step (fmi2Discard, its state kept) or computes finite
    outputs; a non-finite output or a crash is a failure. The trajectory has no inputs: a 1e300 duration."""
    inst = make()
    if target.inputs:
        inst.initialize()
        statuses = []
        for value in (1e300, -1e300, 1e-300, 1e300):
            assert inst.set_real_status({n: value for n in target.inputs}) <= FMI2_WARNING
            t = inst.last_successful_time()
            status = inst.do_step_status(t, H)
            statuses.append(status)
            if status == FMI2_DISCARD:
                assert inst.last_successful_time() == t
                break
            assert status <= FMI2_WARNING, inst.messages()
            n = len(inst.log)
            status, out = inst.get_real_status(target.outputs)
            if status == FMI2_ERROR:  # outputs undefined for these inputs: refused, with a log line
                _one_error(inst, n, "t = ")
                break
            assert status <= FMI2_WARNING and np.isfinite(out).all(), (status, out, inst.messages())
        if target.name in ("cdpr_plant", "cdpr_winch", "cdpr_sensors", "cdpr_estimator", "cdpr_quarter_chassis",
                           "cdpr_quarter_wheel"):
            # 1e300 N on a 30 kg platform, or on a winch drum (its friction power overflows), or on a quarter-car's
            # mass (1e300 m/s or N: its bond power overflows), or a pose 1e300 m
            # away whose measurements overflow (the sensors), or 1e300 m readings whose innovation overflows the
            # filter's update (the estimator): not taken
            assert statuses[0] == FMI2_DISCARD
        elif target.name == "cdpr_plant_elastic":  # 1e300 m rest lengths: slack cables, a free fall; then
            assert statuses == [FMI2_OK, FMI2_DISCARD]  # -1e300 m: no rest length > 0, the step is not taken
        else:  # the controller and the drive recover with sane inputs
            # the controller refuses to define its outputs for such a state; the drive's law stays finite for
            # every finite input (and its integral of tension_command - tension stays 0: both inputs are equal)
            assert statuses == ([FMI2_OK] * 4 if target.name == "cdpr_drive" else [FMI2_OK])
            inst.set({n: target.starts[n] for n in target.inputs})
            if target.name == "cdpr_drive":  # its chord acceleration is the difference over the last step:
                inst.step(inst.last_successful_time(), H)  # one step with sane inputs forgets the huge ones
            fresh = make("fresh").initialize()
            np.testing.assert_array_equal(inst.get(target.outputs), fresh.get(target.outputs))
    else:
        inst.initialize({"duration": 1e300, "x_end": 1e300})
        _, rows = _run(inst, target, 0.0, 5)
        assert np.isfinite(rows).all()


# ------------------------------------------------------------------------------------------------ lifecycle

def test_reset_then_reuse_equals_a_fresh_instance(make, target) -> None:
    inst = make("reused")
    inst.initialize(stop_time=0.02)
    _run(inst, target, 0.0, 20)
    assert inst.do_step_status(0.02, H) == FMI2_ERROR  # past the stop time
    inst.fmu.reset()
    inst.initialize()
    fresh = make("fresh").initialize()
    np.testing.assert_array_equal(_everything(inst, target), _everything(fresh, target))
    np.testing.assert_array_equal(_run(inst, target, 0.0, 30)[1], _run(fresh, target, 0.0, 30)[1])


def test_free_without_terminate_in_every_state(make, target) -> None:
    for stage in ("instantiated", "setup", "init", "running", "refused-call", "terminated"):
        inst = make(stage)
        if stage != "instantiated":
            inst.fmu.setupExperiment(startTime=0.0)
        if stage in ("init", "running", "refused-call", "terminated"):
            inst.fmu.enterInitializationMode()
        if stage in ("running", "refused-call", "terminated"):
            inst.fmu.exitInitializationMode()
            _run(inst, target, 0.0, 3)
        if stage == "refused-call":
            assert inst.do_step_status(123.0, H) == FMI2_ERROR
        if stage == "terminated":
            inst.fmu.terminate()
        inst.free()
    a, b = make("a").initialize(), make("b").initialize()
    np.testing.assert_array_equal(_run(a, target, 0.0, 10)[1], _run(b, target, 0.0, 10)[1])


def test_two_hundred_instances_are_independent(target) -> None:
    instances = [Instance(target, name=f"i{k}") for k in range(200)]
    try:
        for k, inst in enumerate(instances):
            inst.initialize()
            if target.inputs and k % 2:
                inst.set({n: target.changed_input(n) for n in target.inputs})
        results = []
        for inst in instances:
            inst.step(0.0, H)
            results.append(inst.get(target.outputs))
        even = np.array(results[0::2])
        odd = np.array(results[1::2])
        assert (even == even[0]).all() and (odd == odd[0]).all()
        if target.inputs:
            assert not np.array_equal(even[0], odd[0])
        assert all(inst.errors() == [] for inst in instances)
    finally:
        for inst in instances:
            inst.free()


def test_instances_used_from_several_threads_match_a_serial_run(target) -> None:
    """Eight instances stepped concurrently (ctypes releases the GIL during the FMU calls) give the same
    values as one instance run alone: the FMU keeps no state outside its instance."""
    serial = Instance(target, name="serial")
    try:
        serial.initialize()
        expected = _run(serial, target, 0.0, 200)[1]
    finally:
        serial.free()
    outcomes: dict[int, np.ndarray | BaseException] = {}
    # loaded here, one after the other: FMPy's loader changes the process's working directory while it loads a
    # binary (not thread-safe); the FMU calls below are what runs concurrently
    loaded = [Instance(target, name=f"thread{k}") for k in range(8)]

    def work(k: int) -> None:
        inst = loaded[k]
        try:
            inst.initialize()
            outcomes[k] = _run(inst, target, 0.0, 200)[1]
        except BaseException as exc:  # noqa: BLE001 (reported by the main thread)
            outcomes[k] = exc
        finally:
            inst.free()

    threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    assert sorted(outcomes) == list(range(8))
    for k, rows in outcomes.items():
        assert not isinstance(rows, BaseException), f"thread {k}: {rows!r}"
        np.testing.assert_array_equal(rows, expected)


# ------------------------------------------------------------------------------------------------ FMU state

#: byte offsets in the serialized state (fmi2_wrapper.c SavedState: magic, size, guid[64], type, machine_state, d)
OFFSET_MACHINE_STATE = 4 + 4 + 64 + 4
OFFSET_TIME = OFFSET_MACHINE_STATE + 4 + 0  # ModelData starts with r[]: the time is found by value below


@pytest.mark.parametrize("corruption", ["machine-state-zero", "machine-state-all-bits", "machine-state-error",
                                        "machine-state-of-ME", "time-nan"])
def test_a_corrupt_state_with_a_valid_header_is_refused(make, target, corruption) -> None:
    """A serialized state whose header is intact but whose machine state or time is impossible must be refused:
    set, it would leave the instance in no state (every call refused, even reset) or in all of them."""
    donor = make("donor")
    t, _ = _run(donor.initialize(), target, 0.0, 3)
    state = donor.fmu.getFMUstate()
    blob = bytearray(donor.fmu.serializeFMUstate(state))
    donor.fmu.freeFMUstate(state)
    ms = int.from_bytes(blob[OFFSET_MACHINE_STATE:OFFSET_MACHINE_STATE + 4], sys.byteorder)
    assert ms == 1 << 2  # StepComplete
    if corruption == "time-nan":
        k = bytes(blob).rindex(np.float64(t).tobytes())  # ModelData.time follows the variable arrays
        blob[k:k + 8] = np.float64(math.nan).tobytes()
    else:
        value = {"machine-state-zero": 0, "machine-state-all-bits": 0xFF, "machine-state-error": 1 << 7,
                 "machine-state-of-ME": 1 << 5}[corruption]
        blob[OFFSET_MACHINE_STATE:OFFSET_MACHINE_STATE + 4] = value.to_bytes(4, sys.byteorder)
    inst, twin = make("victim"), make("twin")
    t_inst, _ = _run(inst.initialize(), target, 0.0, 3)
    _run(twin.initialize(), target, 0.0, 3)
    restored = ctypes.c_void_p()
    buffer = ctypes.create_string_buffer(bytes(blob), len(blob))
    n = len(inst.log)
    assert inst.raw("fmi2DeSerializeFMUstate", buffer, len(blob), ctypes.byref(restored)) == FMI2_ERROR
    _one_error(inst, n, "fmi2DeSerializeFMUstate")
    assert restored.value is None
    np.testing.assert_array_equal(_run(inst, target, t_inst, 5)[1], _run(twin, target, t_inst, 5)[1])
