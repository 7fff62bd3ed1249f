"""Property-based tests (hypothesis).

Scenario files: generated valid scenarios load and round-trip through scenario_to_dict / parse_scenario to a
fixed point; random mutations of them (unknown keys, wrong types, non-finite or out-of-range numbers, unknown
sections) either still load or raise ScenarioError whose one-line message names the file and the mutated key
— never another exception.

FMU call sequences: random sequences of FMI 2.0 calls on the plant, controller and trajectory, checked
against a model of the FMI state machine: every call's status is the one the state machine allows, and the
FMU never crashes.

The default suite runs 50 examples per property; the same properties run with 1000 under ``-m slow``.
"""

from __future__ import annotations

import copy
import ctypes
import math
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import FMI2_DISCARD, FMI2_ERROR, FMI2_OK, FMI2_WARNING, Instance, PlantFMU
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.fmu.catalog import SOURCE_DIRS as _FMUS
from cdpr_cosim.scenario.parse import parse_scenario, scenario_to_dict
from cdpr_cosim.scenario.validation import ScenarioError

FAST = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FILE = "gen.toml"

# ------------------------------------------------------------------------------------------------ scenarios

finite = st.floats(allow_nan=False, allow_infinity=False)


def _inside(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def scenarios(draw) -> dict:
    """A valid scenario dict, as TOML would give it (only the keys the generator chose to write)."""
    step = draw(st.sampled_from([1e-3, 5e-4, 2e-3, 2.5e-4]))
    n = draw(st.integers(1, 4000))
    run: dict = {"stop_time": n * step, "step": step}
    for key, strat in (("algorithm", st.sampled_from(["gauss-seidel", "jacobi"])),
                       ("record_every", st.integers(1, 20)), ("seed", st.integers(0, 2**31)),
                       ("name", st.text("abcXYZ_-0123", min_size=1, max_size=12)),
                       ("description", st.text(max_size=20)), ("on_discard", st.sampled_from(["stop", "retry"])),
                       ("min_step", st.sampled_from([step, step / 4, step / 64]))):
        if draw(st.booleans()):
            run[key] = draw(strat)
    engines = ["python"] if run.get("on_discard") == "retry" else ["auto", "native", "python"]
    run["engine"] = draw(st.sampled_from(engines))
    pose = st.tuples(_inside(0.5, 4.5), _inside(0.5, 4.5), _inside(0.5, 2.5), _inside(-0.5, 0.5)).map(list)
    data: dict = {"run": run, "plant": {"start": draw(pose)}}
    if draw(st.booleans()):
        data["plant"]["integrator_step"] = draw(st.sampled_from([1e-3, 5e-4, step]))
    if draw(st.booleans()):
        data["geometry"] = {"preset": draw(st.sampled_from(["crossed", "radial"])),
                            "parameters": draw(st.dictionaries(st.sampled_from(["mass", "anchor[1].z"]),
                                                               _inside(2.0, 40.0), max_size=2))}
    duration = draw(_inside(0.5, 30.0))
    traj: dict = {"end": draw(pose), "duration": duration, "t_start": draw(_inside(0.0, 5.0))}
    if draw(st.booleans()):
        times = sorted(draw(st.sets(_inside(0.01, 0.99), min_size=1, max_size=4)))
        traj.update(path="via", via=[draw(pose) + [t * duration] for t in times])
    if draw(st.booleans()):
        freqs = draw(st.lists(st.one_of(st.just(0.0), _inside(1e-3, 3.0)), min_size=1, max_size=2))
        traj.update(shaper_frequency=freqs, shaper_damping=[draw(_inside(0.0, 0.9)) for _ in freqs],
                    shaper_type=draw(st.sampled_from(["zv", "zvd", "zvdd"])))
    data["trajectory"] = traj
    lo = draw(_inside(0.0, 100.0))
    ctrl: dict = {"tension_min": lo, "tension_max": lo + draw(_inside(1.0, 1000.0)),
                  "poles": draw(st.one_of(st.tuples(_inside(-50, -0.1), _inside(-50, -0.1)).map(list),
                                          st.fixed_dictionaries({k: st.tuples(_inside(-50, -0.1), _inside(-50, -0.1))
                                                                .map(list) for k in ("x", "y", "z", "gamma")})))}
    if draw(st.booleans()):
        ctrl["max_condition_number"] = draw(_inside(1.0, 1e12))
    data["controller"] = ctrl
    if draw(st.booleans()):
        data["limits"] = {"tilt_max_deg": draw(_inside(1.0, 90.0)), "room": draw(st.booleans()),
                          "stop_on_singular": draw(st.booleans()), "stop_on_saturation": draw(st.booleans())}
    if draw(st.booleans()):
        data["noise"] = [{"inputs": draw(st.sampled_from(["plant.tension", "controller.x", ["plant.tension[2]"]])),
                          "power": draw(_inside(0.0, 1.0)), "sample_time": step * draw(st.integers(1, 5)),
                          **({"seed": draw(st.integers(0, 1000))} if draw(st.booleans()) else {})}]
    if draw(st.booleans()):
        data["connection"] = [{"from": "plant.x", "to": "controller.x"}]
    return data


def _check_valid(data: dict) -> None:
    sc = parse_scenario(copy.deepcopy(data), FILE)
    canonical = scenario_to_dict(sc)
    again = parse_scenario(copy.deepcopy(canonical), FILE)
    assert scenario_to_dict(again) == canonical  # a fixed point
    for name in ("stop_time", "step", "algorithm", "start", "end", "poles", "tension_min", "tension_max", "noise",
                 "connections", "tilt_max_deg", "room_limit", "on_discard", "min_step", "via", "shaper_frequency"):
        assert getattr(again, name) == getattr(sc, name), name


@FAST
@given(scenarios())
def test_valid_scenarios_load_and_round_trip(data: dict) -> None:
    _check_valid(data)


@pytest.mark.slow
@SLOW
@given(scenarios())
def test_valid_scenarios_load_and_round_trip_many(data: dict) -> None:
    _check_valid(data)


def _leaves(data, path=()):
    """(path, value) of every value in the nested dict/list structure."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(data, list) and data and not all(isinstance(v, (int, float)) for v in data):
        for i, v in enumerate(data):
            yield from _leaves(v, (*path, i))
    yield path, data


def _set(data, path, value) -> None:
    for key in path[:-1]:
        data = data[key]
    data[path[-1]] = value


BAD_VALUES = ["text", True, [1, "a"], {"k": 1}, math.nan, math.inf, -math.inf, -1.0, 0.0, 1e308, -1e308, 10**30,
              [], [[1.0]]]


@st.composite
def mutations(draw) -> tuple[dict, str, bool, tuple]:
    """(mutated scenario, kind, certainly-invalid, path of the mutation)."""
    data = draw(scenarios())
    kind = draw(st.sampled_from(["unknown-key", "unknown-section", "bad-value", "wrong-type"]))
    if kind == "unknown-section":
        data["extra_" + draw(st.text("abc", min_size=1, max_size=4))] = {"x": 1}
        return data, kind, True, ("extra",)
    sections = [k for k, v in data.items() if isinstance(v, dict)]
    if kind == "unknown-key":
        section = draw(st.sampled_from(sections))
        data[section]["zz_" + draw(st.text("xyz", min_size=1, max_size=4))] = 1.0
        return data, kind, True, (section,)
    leaves = [(p, v) for p, v in _leaves(data) if len(p) >= 2]
    path, old = draw(st.sampled_from(leaves))
    value = draw(st.sampled_from(BAD_VALUES))
    if kind == "wrong-type":  # a string where a number, list or table is expected, a number where a string is
        value = 12.5 if isinstance(old, str) else "text"
    _set(data, path, value)
    certainly = kind == "wrong-type" and not (isinstance(path[-1], str) and path[-1] in ("description",)) and \
        not (path[0] == "noise" and path[-1] == "inputs" and isinstance(value, str))
    return data, kind, certainly, path


def _check_mutation(case: tuple) -> None:
    data, kind, certainly, path = case
    try:
        sc = parse_scenario(data, FILE)
    except ScenarioError as exc:
        message = str(exc)
        assert message.startswith(f"{FILE}: "), message
        assert "\n" not in message
        assert str(path[0]) in message, (path, message)  # names the section (and the key below it)
        return
    assert not certainly, f"{kind} at {path} was accepted"
    scenario_to_dict(sc)  # an accepted mutation is a valid scenario


@FAST
@given(mutations())
def test_mutated_scenarios_are_refused_with_file_and_key(case: tuple) -> None:
    _check_mutation(case)


@pytest.mark.slow
@SLOW
@given(mutations())
def test_mutated_scenarios_are_refused_with_file_and_key_many(case: tuple) -> None:
    _check_mutation(case)


# ------------------------------------------------------------------------------------------------ FMU calls

_TARGETS: dict[str, PlantFMU] = {}


def _target(name: str, tmp: Path) -> PlantFMU:
    if name not in _TARGETS:
        archive = Path(fmu_path(name))
        _TARGETS[name] = PlantFMU(archive, Path(fmpy.extract(str(archive), str(tmp / name))))
    return _TARGETS[name]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, PlantFMU]:
    tmp = tmp_path_factory.mktemp("property-fmus")
    return {name: _target(name, tmp) for name in _FMUS}


INSTANTIATED, INIT, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR = range(6)
READABLE = {INIT, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR}

CALL = st.one_of(
    st.just(("setup",)), st.just(("enter",)), st.just(("exit",)), st.just(("terminate",)), st.just(("reset",)),
    st.tuples(st.just("step"), st.sampled_from(["ok", "h0", "hneg", "hnan", "wrong-time"])),
    st.tuples(st.just("get"), st.sampled_from(["output", "parameter", "unknown"])),
    st.tuples(st.just("set"), st.sampled_from(["input", "input-nan", "parameter", "output", "unknown"])),
    st.just(("save",)), st.just(("restore",)),
)


class Model:
    """The FMI 2.0 Co-Simulation state machine as the wrapper implements it (fmus/common/fmi2_wrapper.c)."""

    def __init__(self) -> None:
        self.state = INSTANTIATED
        self.saved: int | None = None

    def expect(self, call: tuple, has_input: bool) -> int | None:
        """The expected status (None: any of OK, Warning, Discard) and the next state, applied to self."""
        kind = call[0]
        s = self.state
        if kind == "setup":
            return FMI2_OK if s == INSTANTIATED else FMI2_ERROR
        if kind == "enter":
            if s != INSTANTIATED:
                return FMI2_ERROR
            self.state = INIT
            return FMI2_OK
        if kind == "exit":
            if s != INIT:
                return FMI2_ERROR
            self.state = STEP_COMPLETE
            return FMI2_OK
        if kind == "terminate":
            if s not in (STEP_COMPLETE, STEP_FAILED):
                return FMI2_ERROR
            self.state = TERMINATED
            return FMI2_OK
        if kind == "reset":
            self.state = INSTANTIATED
            return FMI2_OK
        if kind == "step":
            if s != STEP_COMPLETE or call[1] != "ok":
                return FMI2_ERROR
            return None
        if kind == "get":
            if s not in READABLE or call[1] == "unknown":
                return FMI2_ERROR
            return None
        if kind == "set":
            what = call[1]
            if what in ("output", "unknown") or (what.startswith("input") and not has_input):
                return FMI2_ERROR
            if what == "input":
                return FMI2_OK if s in (INSTANTIATED, INIT, STEP_COMPLETE) else FMI2_ERROR
            if what == "input-nan":
                return FMI2_ERROR
            return FMI2_OK if s in (INSTANTIATED, INIT) else FMI2_ERROR  # a fixed parameter
        if kind == "save":
            if s == ERROR:
                return FMI2_ERROR
            self.saved = s
            return FMI2_OK
        if kind == "restore":
            if self.saved is None:
                return FMI2_ERROR
            self.state = self.saved
            return FMI2_OK
        raise AssertionError(call)


def _perform(inst: Instance, target: PlantFMU, call: tuple, state: ctypes.c_void_p) -> int:
    md = {v.name: v for v in target.md.modelVariables}
    first = {c: next((n for n, v in md.items() if v.causality == c and v.type == "Real"), None)
             for c in ("input", "output", "parameter")}
    kind = call[0]
    if kind == "setup":
        return inst.raw("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
    if kind in ("enter", "exit", "terminate", "reset"):
        name = {"enter": "fmi2EnterInitializationMode", "exit": "fmi2ExitInitializationMode",
                "terminate": "fmi2Terminate", "reset": "fmi2Reset"}[kind]
        return inst.raw(name)
    if kind == "step":
        t = ctypes.c_double(0.0)
        inst.raw("fmi2GetRealStatus", 2, ctypes.byref(t))
        h = {"ok": 1e-3, "h0": 0.0, "hneg": -1e-3, "hnan": math.nan, "wrong-time": 1e-3}[call[1]]
        return inst.do_step_status(t.value + (1.0 if call[1] == "wrong-time" else 0.0), h)
    if kind == "get":
        vr = {"output": target.vr[first["output"]], "parameter": target.vr[first["parameter"]], "unknown": 10**6}
        return inst.raw("fmi2GetReal", (ctypes.c_uint * 1)(vr[call[1]]), 1, (ctypes.c_double * 1)())
    if kind == "set":
        what = call[1]
        name = {"input": first["input"], "input-nan": first["input"], "parameter": first["parameter"],
                "output": first["output"]}.get(what)
        if what == "unknown" or name is None:
            return inst.raw("fmi2SetReal", (ctypes.c_uint * 1)(10**6), 1, (ctypes.c_double * 1)(1.0))
        value = math.nan if what == "input-nan" else target.starts.get(name, 1.0)
        return inst.raw("fmi2SetReal", (ctypes.c_uint * 1)(target.vr[name]), 1, (ctypes.c_double * 1)(value))
    if kind == "save":
        return inst.raw("fmi2GetFMUstate", ctypes.byref(state))
    if kind == "restore":
        return inst.raw("fmi2SetFMUstate", state if state.value is not None else None)
    raise AssertionError(call)


def _check_sequence(fmus: dict[str, PlantFMU], name: str, calls: list[tuple]) -> None:
    target = fmus[name]
    inst = Instance(target, name="prop")
    has_input = any(v.causality == "input" and v.type == "Real" for v in target.md.modelVariables)
    model = Model()
    state = ctypes.c_void_p()
    try:
        for n, call in enumerate(calls):
            want = model.expect(call, has_input)
            errors_before = len(inst.errors())
            got = _perform(inst, target, call, state)
            history = calls[: n + 1]
            if want is None:
                assert got in (FMI2_OK, FMI2_WARNING, FMI2_DISCARD), (history, got, inst.messages())
                if got == FMI2_DISCARD:
                    model.state = STEP_FAILED
            else:
                assert got == want, (history, got, inst.messages())
            if got == FMI2_ERROR:  # every refusal says why
                assert len(inst.errors()) == errors_before + 1, (history, inst.messages())
        if model.state in READABLE:
            status, out = inst.get_real_status([v.name for v in target.md.modelVariables
                                                if v.causality == "output" and v.type == "Real"])
            assert status <= FMI2_WARNING and np.isfinite(out).all()
    finally:
        if state.value is not None:
            inst.raw("fmi2FreeFMUstate", ctypes.byref(state))
        inst.free()


FMU_NAMES = st.sampled_from(list(_FMUS))


@FAST
@given(FMU_NAMES, st.lists(CALL, max_size=40))
def test_random_call_sequences_follow_the_state_machine(fmus, name: str, calls: list[tuple]) -> None:
    _check_sequence(fmus, name, calls)


@pytest.mark.slow
@SLOW
@given(FMU_NAMES, st.lists(CALL, max_size=80))
def test_random_call_sequences_follow_the_state_machine_many(fmus, name: str, calls: list[tuple]) -> None:
    _check_sequence(fmus, name, calls)
