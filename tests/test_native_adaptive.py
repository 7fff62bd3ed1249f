"""Adaptive exchange steps in the native engine (cdpr_cosim.cosim.native_adaptive, plan.c's cdpr_plan_ecco and
cdpr_plan_error): the same step law, estimate and rollback as the Python engine, the whole loop in C, so
results.csv of an ecco and an error run is byte for byte the Python engine's (as for the fixed-step engines),
and so are the ends of a run: a step at min_step over the tolerance (accepted and counted, or failing the run),
a failed FMU call, too many macro steps, a monitor, a stop request, a non-finite output, an FMU state that a
component refuses to save or to restore (the test double tests/fmus/faulty); with FMI 3.0 components too; a component
whose FMU state the C loop cannot save keeps the Python loop, with the same results; ``auto`` picks native.
(A Model Exchange component refused for ``native``: tests/test_step_control.py.)"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from cdpr_cosim.cosim.native import native_available
from cdpr_cosim.runs.run import run_scenario
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, scenario_to_dict

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
WINCH = SCENARIOS / "winch_paper.toml"

pytestmark = pytest.mark.skipif(not native_available(), reason="no C compiler for the native engine")


def _run(tmp_path: Path, engine: str, control: dict, stop_time: float) -> tuple[str, object]:
    data = scenario_to_dict(load_scenario(WINCH))
    data["run"].update(stop_time=stop_time, engine=engine, step_control=control)
    sc = parse_scenario(data, str(WINCH), WINCH.parent)
    out = tmp_path / f"{engine}-{control['method']}"
    outcome = run_scenario(sc, out, plots=False)
    assert outcome.exit_code == 0, outcome.results.reason
    return hashlib.sha256((out / "results.csv").read_bytes()).hexdigest(), outcome.results


@pytest.mark.parametrize("control, stop_time", [
    # from 4 ms: the rows' first capacity (stop_time / initial_step) is outgrown, in C
    ({"method": "ecco", "rtol": 1e-3, "initial_step": 0.004, "max_step": 0.004}, 0.4),
    # 4 ms first steps over the tolerance: rejected and retaken from the saved FMU states
    ({"method": "error", "rtol": 1e-3, "initial_step": 0.004, "max_step": 0.004, "min_step": 1e-4}, 0.2),
])
def test_native_and_python_engines_write_the_same_results(tmp_path: Path, control: dict, stop_time: float) -> None:
    native_hash, native = _run(tmp_path, "native", control, stop_time)
    python_hash, python = _run(tmp_path, "python", control, stop_time)
    assert (native.info.engine, python.info.engine) == ("native", "python")
    record = native.info.step_control
    assert record == python.info.step_control
    assert record["accepted"] > 50 and len(set(native["step"][1:-1])) > 10  # the law did move the step
    assert record["accepted"] > stop_time / control["initial_step"] + 2  # more rows than first reserved
    if control["method"] == "error":
        assert record["rejected"] >= 1  # the rollback was exercised
    assert native_hash == python_hash


def test_auto_runs_an_adaptive_run_in_the_native_engine() -> None:
    from cdpr_cosim.runs.run import simulate

    data = scenario_to_dict(load_scenario(WINCH))
    data["run"].update(stop_time=0.05, engine="auto", step_control={"method": "ecco"})
    r = simulate(parse_scenario(data, str(WINCH), WINCH.parent))
    assert r.status == "completed" and r.info.engine == "native"


def test_a_monitor_stops_ecco_in_c_where_it_stops_the_python_loop() -> None:
    """ECCO's loop in C returns to Python every 100 accepted steps for the monitors (as the Python loop checks
    them): a tilt limit that the winch robot's start (about 12 deg) crosses ends both engines' runs at the same
    row, with the same rows."""
    import numpy as np

    from cdpr_cosim.runs.run import simulate

    out = {}
    for engine in ("native", "python"):
        data = scenario_to_dict(load_scenario(WINCH))
        data["run"].update(stop_time=1.0, engine=engine, step_control={"method": "ecco", "max_step": 0.004})
        data["limits"] = {"tilt_max_deg": 11.99}
        out[engine] = simulate(parse_scenario(data, str(WINCH), WINCH.parent))
    native, python = out["native"], out["python"]
    assert native.status == python.status == "failed" and native.info.stopped_by == "monitor"
    assert native.reason == python.reason and native.failure_time == python.failure_time
    assert 1 < len(native.time) == len(python.time)
    assert np.array_equal(native.data.view(np.uint64), python.data.view(np.uint64))


def _outcome(tmp_path: Path, engine: str, control: dict, stop_time: float, fmus: dict | None = None,
             label: str = "") -> tuple[bytes, object]:
    """results.csv and the results of a winch_paper run over ``stop_time`` [s] with ``control``, whatever its
    status (``fmus``: the scenario's [fmus] table)."""
    data = scenario_to_dict(load_scenario(WINCH))
    data["run"].update(stop_time=stop_time, engine=engine, step_control=control)
    if fmus:
        data["fmus"] = fmus
    out = tmp_path / f"{engine}-{control['method']}{label}"
    outcome = run_scenario(parse_scenario(data, str(WINCH), WINCH.parent), out, plots=False)
    return (out / "results.csv").read_bytes(), outcome.results


def _same_run(native: tuple[bytes, object], python: tuple[bytes, object]) -> None:
    """Both engines' runs are the same: results.csv byte for byte, the rows bit for bit, status, reason,
    failure time and what the controller did."""
    (native_csv, n), (python_csv, p) = native, python
    assert (n.info.engine, p.info.engine) == ("native", "python")
    assert native_csv == python_csv
    assert n.data.tobytes() == p.data.tobytes() and n.time.tobytes() == p.time.tobytes()
    assert (n.status, n.reason, n.failure_time) == (p.status, p.reason, p.failure_time)
    assert n.info.step_control == p.info.step_control


def _fmi3() -> dict:
    from cdpr_cosim.fmu.build import fmu_path

    return {"plant": str(fmu_path("cdpr_plant_elastic", fmi_version="3.0")),
            "controller": str(fmu_path("cdpr_controller", fmi_version="3.0"))}


# tight tolerances at min_step 0.25 ms: the input error stays over the tolerance at min_step from t = 0.045 s
AT_MIN = {"method": "error", "rtol": 1e-4, "atol": 1e-5, "min_step": 2.5e-4}
# tolerances no step fails and 50 ms steps: the elastic plant refuses a step at about 1.3 s (fmi2Discard)
COARSE = {"rtol": 1.0, "atol": 1e6, "max_step": 0.05, "initial_step": 0.05}


@pytest.mark.parametrize("case", ["at_min_accept", "at_min_fail", "fmi3", "discard_error", "discard_ecco",
                                  "too_many_steps"])
def test_error_control_ends_a_run_in_c_as_in_python(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    case: str) -> None:
    from cdpr_cosim.cosim.adaptive import AdaptiveRun

    control, stop_time, fmus = {**AT_MIN}, 0.2, None
    if case == "at_min_fail":
        control["at_min_step"] = "fail"
    if case == "fmi3":  # the FMI 3.0 plant's and controller's fmi3Get/SetFMUState in C, with rejections
        control, fmus = {"method": "error", "rtol": 1e-3, "initial_step": 0.004, "max_step": 0.004,
                         "min_step": 1e-4}, _fmi3()
    if case.startswith("discard"):
        control, stop_time = {"method": case.split("_")[1], **COARSE}, 6.0
    if case == "too_many_steps":
        monkeypatch.setattr(AdaptiveRun, "max_steps", 300)
    native = _outcome(tmp_path, "native", control, stop_time, fmus)
    python = _outcome(tmp_path, "python", control, stop_time, fmus)
    _same_run(native, python)
    r, record = native[1], native[1].info.step_control
    if case == "at_min_accept":
        assert r.status == "completed" and record["at_min_step"] > 10 and record["rejected"] >= 1
    if case == "at_min_fail":  # the step at t = 0.045 s: the rows before it kept
        assert r.status == "failed" and 0 < r.failure_time < stop_time and "at_min_step" in r.reason
        assert len(r.time) == record["accepted"] + 1 > 10
    if case == "fmi3":
        assert r.status == "completed" and record["rejected"] >= 1
        fmi2 = _outcome(tmp_path, "native", control, stop_time, label="-fmi2")
        assert fmi2[0] == native[0]  # the FMI 2.0 FMUs' run, byte for byte
    if case.startswith("discard"):  # a failed doStep mid-run: its time and the rows before it
        assert r.status == "failed" and "fmi2DoStep" in r.reason and r.failure_time > 1.0
        assert len(r.time) == record["accepted"] + 1 > 20
    if case == "too_many_steps":
        assert r.status == "failed" and "more than 300 macro steps" in r.reason
        assert record["accepted"] + record["rejected"] == 300


def test_error_control_runs_its_whole_loop_in_c(monkeypatch: pytest.MonkeyPatch) -> None:
    """The native engine's error control never goes through Python per macro step (NativeEngine.step); with a
    component whose class overrides get_state it does (the Python loop, each macro step in C), with the same
    results."""
    import numpy as np

    from cdpr_cosim.cosim.component import Component, Fmi2Instance
    from cdpr_cosim.cosim.fmu_states import state_functions
    from cdpr_cosim.cosim.native import NativeEngine
    from cdpr_cosim.runs.run import simulate

    data = scenario_to_dict(load_scenario(WINCH))
    data["run"].update(stop_time=0.1, engine="native", step_control={**AT_MIN, "min_step": 1e-4})
    sc = parse_scenario(data, str(WINCH), WINCH.parent)
    calls = []
    step = NativeEngine.step
    monkeypatch.setattr(NativeEngine, "step", lambda self, t, h: calls.append(h) or step(self, t, h))
    in_c = simulate(sc)
    assert in_c.status == "completed" and in_c.info.engine == "native" and in_c.info.step_control["rejected"] >= 1
    assert calls == []

    def get_state(self, state=None):  # noqa: ANN001, ANN202 (the same call, through an override)
        return Fmi2Instance.get_state(self, state)

    monkeypatch.setattr(Component, "get_state", get_state)
    assert state_functions(Component.__new__(Component)) is None
    in_python = simulate(sc)
    assert in_python.info.engine == "native" and len(calls) == sum(in_python.info.step_control[k]
                                                                  for k in ("accepted", "rejected"))
    assert np.array_equal(in_c.data.view(np.uint64), in_python.data.view(np.uint64))
    assert in_c.info.step_control == in_python.info.step_control


def test_a_monitor_and_a_stop_request_end_error_control_in_c_where_they_end_the_python_loop() -> None:
    """Error control's loop in C returns to Python every 100 accepted steps for the monitors and a stop request
    (as the Python loop checks them): a tilt limit the winch robot's start crosses, and a stop requested at the
    third poll, end both engines' runs at the same row, with the same rows."""
    import numpy as np

    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.system import robot_loop

    control = {"method": "error", "rtol": 1e-3, "max_step": 0.004}
    for end in ("monitor", "stop"):
        out = {}
        for engine in ("native", "python"):
            data = scenario_to_dict(load_scenario(WINCH))
            data["run"].update(stop_time=1.0, engine=engine, step_control=control)
            if end == "monitor":
                data["limits"] = {"tilt_max_deg": 11.99}
                out[engine] = simulate(parse_scenario(data, str(WINCH), WINCH.parent))
                continue
            polls = []
            cosim = robot_loop.build(parse_scenario(data, str(WINCH), WINCH.parent))
            try:
                cosim.initialize()
                out[engine] = cosim.run(should_stop=lambda polls=polls: polls.append(1) or len(polls) == 3)
            finally:
                cosim.close()
        native, python = out["native"], out["python"]
        assert native.info.engine == "native"
        assert (native.status, native.reason, native.failure_time) == (python.status, python.reason,
                                                                        python.failure_time)
        if end == "monitor":
            assert native.status == "failed" and native.info.stopped_by == "monitor" and 1 < len(native.time)
        else:
            assert native.status == "interrupted" and len(native.time) == 301  # 3 x 100 accepted steps
        assert len(native.time) == len(python.time)
        assert np.array_equal(native.data.view(np.uint64), python.data.view(np.uint64))


#: error control, Jacobi: a non-finite output reaches the step's input error (NaN, the step accepted) before any
#: downstream setter could refuse it, as Gauss-Seidel's next call would
FAULT_RUN = {"stop_time": 0.5, "algorithm": "jacobi",
             "step_control": {"method": "error", "rtol": 1e-3, "max_step": 0.004}}
T_FAULT = 0.25


def _faulty_run(tmp_path: Path, engine: str, mode: str) -> tuple[bytes, object]:
    """results.csv and the results of error control over the default robot with the trajectory replaced by the
    test double tests/fmus/faulty in fault ``mode`` from T_FAULT on ("none": the undisturbed run)."""
    from reliability_cases import faulty_fmu

    data = {"run": {**FAULT_RUN, "engine": engine}, "fmus": {"trajectory": str(faulty_fmu(mode, T_FAULT))}}
    out = tmp_path / f"{engine}-{mode}"
    outcome = run_scenario(parse_scenario(data, "faulty.toml", tmp_path), out, plots=False)
    return (out / "results.csv").read_bytes(), outcome.results


@pytest.mark.parametrize("mode, reason", [
    ("nan", "trajectory: output returned fmi2Error: non-finite output(s) trajectory.x_des"),  # plan.c code 3
    ("get_state_error", "trajectory: fmi2GetFMUstate returned fmi2Error: t = 0.25"),  # code 6
    ("set_state_error", "trajectory: fmi2SetFMUstate returned fmi2Error: t = "),  # code 7
])
def test_error_control_in_c_fails_on_a_nonfinite_output_or_a_refused_fmu_state_as_python(
        tmp_path: Path, mode: str, reason: str) -> None:
    """The error loop's ends no real run had reached: a non-finite output (plan.c's cdpr_plan_error code 3) and
    an FMU that refuses to save (code 6) or to restore (code 7) its state, from T_FAULT on (the test double's
    fault modes 4, 9 and 10, through the project's FMI wrapper): the same status, reason, failure time, rows and
    step record in both engines, and up to the fault the rows of the undisturbed run."""
    import numpy as np

    native = _faulty_run(tmp_path, "native", mode)
    python = _faulty_run(tmp_path, "python", mode)
    _same_run(native, python)
    r, record = native[1], native[1].info.step_control
    assert r.status == "failed" and r.reason.startswith(reason), r.reason
    assert r.failure_time == r.time[-1] and len(r.time) == record["accepted"] + 1
    healthy = _faulty_run(tmp_path, "native", "none")[1]
    assert healthy.status == "completed" and healthy.time[-1] == FAULT_RUN["stop_time"]
    n = len(r.time) - 1  # the rows before the last, the undisturbed run's
    assert np.array_equal(r.data[:n].view(np.uint64), healthy.data[:n].view(np.uint64))
    x_des = r.columns.index("trajectory.x_des")
    if mode == "nan":  # the step that first reaches T_FAULT: accepted (its input error NaN), its row kept
        assert r.time[-2] < T_FAULT <= r.time[-1] and np.isnan(r.data[-1, x_des])
        assert np.isfinite(r.data[-2]).all()
    if mode == "get_state_error":  # the save before the first step from t >= T_FAULT
        assert r.time[-2] < T_FAULT <= r.time[-1]
        assert r.data[-1].tobytes() == healthy.data[n].tobytes()
    if mode == "set_state_error":  # the first rejected step after T_FAULT: its restore refused
        assert r.time[-1] >= T_FAULT and record["rejected"] >= 1
        assert r.data[-1].tobytes() == healthy.data[n].tobytes()
