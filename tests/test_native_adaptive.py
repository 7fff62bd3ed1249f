"""Adaptive exchange steps in the native engine (cdpr_cosim.cosim.native_adaptive, plan.c's cdpr_plan_step): the
same step law and rollback as the Python engine, each macro step's plan in C, so results.csv of an ecco and an
error run is byte for byte the Python engine's (as for the fixed-step engines); ``auto`` picks native; a monitor
stops ECCO's C loop where it stops the Python one. (A Model Exchange component refused for ``native``:
tests/test_step_control.py.)"""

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
