"""A step-size sweep (cdpr_cosim.studies) with one run that fails and one that is interrupted by a real
SIGTERM: the failed run is a row with its reason and time, the interrupted one is not taken for a result, and
every other run's row is on disk and identical to the same sweep undisturbed."""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path

import pytest
from reliability_cases import faulty_fmu

import cdpr_cosim.runs.run as run_module
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.studies.executors import SerialExecutor
from cdpr_cosim.studies.rows import TIMING_COLUMNS, read_rows
from cdpr_cosim.studies.study import Study
from cdpr_cosim.studies.sweep import run_sweep

STEPS = [0.001, 0.002, 0.004, 0.005]
FAILING, INTERRUPTED = 0.005, 0.002
#: the run with H = 5 ms fails: from 0.25 s the faulty reference FMU discards every step longer than 4.5 ms
FAULT = {"fault_time": 0.25, "max_step": 0.0045}


def _study(fault_time: float) -> Study:
    fmu = faulty_fmu("discard_large", fault_time, max_step=FAULT["max_step"])
    sc = Scenario(name="sweep", stop_time=1.0, fmus={"trajectory": fmu})
    return Study(name="reliability", scenario=sc, scenario_path=Path("<test>"), steps=list(STEPS), steps_note="test",
                 algorithms=["gauss-seidel"], reference="finest", boundary=False, plots=False, workers=1)


def _comparable(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in (*TIMING_COLUMNS, "fmus_sha256")}


def _same(x: object, y: object) -> bool:
    return (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)) or x == y


def _differences(a: dict, b: dict) -> dict:
    """The columns where two rows differ, with both values (empty: equal); a column of one only counts too."""
    return {k: (a.get(k, "<missing>"), b.get(k, "<missing>")) for k in a.keys() | b.keys()
            if k not in a or k not in b or not _same(a[k], b[k])}


def test_a_failing_and_an_interrupted_run_leave_the_other_results_of_a_sweep_intact(tmp_path, monkeypatch) -> None:
    undisturbed = run_sweep(_study(fault_time=1e9), tmp_path / "undisturbed", executor=SerialExecutor())
    assert [r["status"] for r in undisturbed.rows] == ["completed"] * len(STEPS)

    real_simulate = run_module.simulate
    interrupted = []

    def simulate(sc, progress=False, stop_flag=None):  # noqa: ANN001, ANN202
        """The interrupted run gets a real SIGTERM while it is set up: it stops after its first chunk."""
        if sc.step != INTERRUPTED:
            return real_simulate(sc, progress, stop_flag)
        with run_module.StopFlag() as flag:
            os.kill(os.getpid(), signal.SIGTERM)
            out = real_simulate(sc, progress, flag)
        interrupted.append(out)
        return out

    monkeypatch.setattr(run_module, "simulate", simulate)
    disturbed = run_sweep(_study(FAULT["fault_time"]), tmp_path / "disturbed", executor=SerialExecutor())
    assert len(interrupted) == 1 and interrupted[0].status == "interrupted"
    assert interrupted[0].reason == "stop requested (SIGTERM)"

    by_step = {r["step"]: r for r in disturbed.rows}
    failed = by_step[FAILING]
    assert failed["status"] == "failed" and failed["failure_time_s"] == pytest.approx(FAULT["fault_time"])
    assert "fmi2Discard" in failed["reason"]
    assert INTERRUPTED not in by_step  # stopped from outside: not a result
    on_disk = {r["step"]: r for r in read_rows(tmp_path / "disturbed" / "sweep.csv")}
    assert sorted(on_disk) == sorted(by_step)
    reference = {r["step"]: r for r in undisturbed.rows}
    others = [h for h in STEPS if h not in (FAILING, INTERRUPTED)]
    for h in others:
        assert by_step[h]["status"] == "completed"
        # the differing columns are named, so that a rare order-dependent failure says what differed
        assert _differences(_comparable(by_step[h]), _comparable(reference[h])) == {}, h
        assert _differences(_comparable(on_disk[h]), _comparable(reference[h])) == {}, h
