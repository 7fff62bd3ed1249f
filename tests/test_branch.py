"""Branching studies (cdpr_cosim.studies.branch): every branch's rows are those of a direct run of the scenario
with the event at that time, bit for bit, in both engines (a cable break, a freeze with a release, a bias, and
branch times the trunk never reaches because a stop event ends it first); the summary counts what the rows
say; the journal resumes to the same branch.csv; bad input is one line with exit status 2."""

from __future__ import annotations

import copy
import csv
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario
from cdpr_cosim.studies.branch import check_study, run_study
from cdpr_cosim.studies.branch_runner import run_branches
from cdpr_cosim.studies.census_report import wilson_interval
from cdpr_cosim.studies.census_runner import CensusCriteria, census_row
from cdpr_cosim.studies.executors import SerialExecutor

ROOT = Path(__file__).resolve().parents[1]
PAPER_BREAK = ROOT / "scenarios" / "paper_cable_break.toml"


def _short_data(stop: float = 3.0, **run) -> dict:
    """paper_cable_break.toml shortened: a 2 s move, 3 s run, cable 3 breaks at 1 s, tumble stops."""
    data = tomllib.loads(PAPER_BREAK.read_text())
    data["run"].update({"stop_time": stop, **run})
    data["trajectory"]["duration"] = 2.0
    data["event"][0]["at"] = 1.0
    return data


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"


def _write(directory: Path, data: dict, name: str = "short_break") -> Path:
    """A scenario file of ``data`` (tables of values; lists of tables as [[key]])."""
    data = copy.deepcopy(data)
    data["run"]["name"] = name
    lines = []
    for key, table in data.items():
        for entry in table if isinstance(table, list) else [table]:
            lines.append(f"[[{key}]]" if isinstance(table, list) else f"[{key}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in entry.items()]
    path = directory / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    assert tomllib.loads(path.read_text()) == data
    return path


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64)


def _direct(data: dict, path: Path, extra: list[dict], t: float, replace_first: bool):
    """The direct run: the scenario's data with the branch event(s) at ``t`` (the first [[event]]'s time
    replaced, or ``extra`` appended), parsed as any scenario and simulated."""
    data = copy.deepcopy(data)
    if replace_first:
        data["event"][0]["at"] = t
    data["event"] = data["event"] + [{**e, "at": t} for e in extra]
    sc = parse_scenario(data, str(path), path.parent)
    sc.source = path
    return simulate(sc)


def _branch_results(path: Path, at_times: str, specs: list[str]) -> tuple[dict, dict]:
    study = check_study(load_scenario(path), at_times, specs)
    from cdpr_cosim.studies.branch import jobs

    kept: dict[int, tuple] = {}
    rows: dict[int, dict] = {}
    for job in jobs(study, list(range(len(study.steps))), CensusCriteria(), 1):
        out = run_branches(job, lambda i, r: kept.__setitem__(i, (r.columns, r.data.copy(), r.status, r.reason,
                                                                     list(r.info.events))))
        assert out["mode"] == "restored FMU states"
        rows.update({r["index"]: r for r in out["rows"]})
    return kept, rows, study


@pytest.mark.parametrize("engine", ["native", "python"])
@pytest.mark.parametrize("case", ["break", "freeze_and_bias", "trunk_stops", "fmi3_plant", "extrapolated",
                                  "multirate"])
def test_a_branch_is_the_direct_run_with_the_event_at_that_time(tmp_path, engine, case):
    data = _short_data(engine=engine)
    if case == "extrapolated":  # the extrapolators' histories saved and restored; every 7th row recorded
        data["run"].update({"algorithm": "jacobi", "extrapolation": "quadratic", "record_every": 7})
    if case == "multirate":  # the controller steps every 2 exchange steps: branch times at either phase
        data["run"]["component_steps"] = {"controller": 0.002}
    if case == "fmi3_plant":  # FMI 3.0 get/set FMU state, and cable_broken set as a whole array
        from cdpr_cosim.fmu.build import fmu_path

        data["fmus"] = {"plant": str(fmu_path("cdpr_plant", fmi_version="3.0"))}
    specs: list[str] = []
    extra: list[dict] = []
    times = "0:2.9:4"  # 0, 0.9667 -> 0.967, 1.933, 2.9: a snapped time among them
    if case == "freeze_and_bias":  # two actions writing the plan's arrays, in one job: undone between branches
        specs = ['freeze = "plant.x", duration = 0.25', 'bias = { "plant.y" = 0.002 }']
        extra = [{"freeze": "plant.x", "duration": 0.25}, {"bias": {"plant.y": 0.002}}]
    if case == "trunk_stops":  # the trunk (no break) stops at x > 1.5 (mid-move): the later branches never act
        data["event"].append({"name": "half way", "when": "plant.x > 1.5", "stop": True})
        specs = ['set = { "plant.mass" = 40.0 }']
        extra = [{"set": {"plant.mass": 40.0}}]
    path = _write(tmp_path, data)
    kept, rows, study = _branch_results(path, times, specs)
    assert len(kept) == 4
    for i, t in enumerate(study.times):
        direct = _direct(data, path, extra, t, replace_first=not specs)
        columns, table, status, reason, events = kept[i]
        assert columns == direct.columns
        assert table.shape == direct.data.shape
        assert np.array_equal(_bits(table), _bits(direct.data)), f"branch {i} at {t} s"
        assert (status, reason, events) == (direct.status, direct.reason, list(direct.info.events))
        expected = census_row(direct, study.scenario, CensusCriteria())
        assert [repr(v) for v in rows[i].values()][2:] == [repr(v) for v in expected.values()]
    if case == "trunk_stops":  # x passes 1.5 near 1 s: the trunk ends there, before the last two branch times
        assert all(rows[i]["reason"].startswith("stopped by [[event]] 6 at t = 1.") for i in (2, 3))
        assert rows[2]["end_time_s"] == rows[3]["end_time_s"] < study.times[2]


def test_without_fmu_states_every_branch_is_a_fresh_run(tmp_path):
    """A Model Exchange plant (its state integrated by the master in Python): fresh runs, the same rows."""
    data = _short_data(stop=1.5)
    data["plant"]["interface"] = "model-exchange"
    data["event"] = data["event"][1:]  # a Model Exchange plant takes no set of cable_broken: a bias instead
    path = _write(tmp_path, data, "me_bias")
    study = check_study(load_scenario(path), "0.5:1:2", ['bias = { "plant.y" = 0.002 }'])
    from cdpr_cosim.studies.branch import jobs

    kept: dict[int, np.ndarray] = {}
    out = {}
    for job in jobs(study, [0, 1], CensusCriteria(), 1):
        out = run_branches(job, lambda i, r: kept.__setitem__(i, r.data.copy()))
        assert out["mode"].startswith("fresh runs (Model Exchange")
    assert sorted(kept) == [0, 1]
    for i, t in enumerate(study.times):
        direct = _direct(data, path, [{"bias": {"plant.y": 0.002}}], t, replace_first=False)
        assert np.array_equal(_bits(kept[i]), _bits(direct.data))


def test_the_scenarios_cable_break_branches_equal_direct_runs_of_cogiro(tmp_path):
    """The 8-cable robot (generated FMUs): three break times, the last after the trunk would tilt? No: the
    trunk (no break) runs to the end; each branch tilts at its own time."""
    data = tomllib.loads((ROOT / "scenarios" / "cogiro_cable_break.toml").read_text())
    data["robot"]["file"] = str(ROOT / "robots" / "cogiro_8.toml")
    data["run"]["stop_time"] = 8.0
    path = _write(tmp_path, data, "cogiro_break")
    kept, rows, study = _branch_results(path, "2:6:3", [])
    for i, t in enumerate(study.times):
        direct = _direct(data, path, [], t, replace_first=True)
        assert np.array_equal(_bits(kept[i][1]), _bits(direct.data)), f"branch at {t} s"
        assert kept[i][2:4] == (direct.status, direct.reason)


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("branch")
    path = _write(base, _short_data())
    out = base / "study"
    assert main(["branch", str(path), "--at-times", "0:2.5:6", "--workers", "0", "--out", str(out), "--quiet"]) == 0
    return path, out


def test_the_summary_counts_what_the_rows_say(study_dir):
    path, out = study_dir
    sc = load_scenario(path)
    with open(out / "branch.csv") as fh:
        rows = list(csv.DictReader(fh))
    summary = json.loads((out / "study.json").read_text())["summary"]
    assert [float(r["time_s"]) for r in rows] == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]
    alive = [r for r in rows if r["status"] == "completed" and math.isclose(float(r["end_time_s"]), sc.stop_time)]
    assert [int(r["survives"]) for r in rows] == [int(r in alive) for r in rows]
    assert summary["survives"]["count"] == len(alive)
    assert summary["survives"]["interval95"] == list(wilson_interval(len(alive), len(rows)))
    for name, c in summary["outcomes"].items():
        assert c["count"] == sum(r["outcome"] == name for r in rows)
    assert (out / "branch.png").stat().st_size > 10_000
    # a break that tumbles the robot ends early with its stop event; with the stop time too close, not at all
    assert any(int(r["survives"]) == 0 for r in rows)


def test_the_journal_resumes_to_the_same_table(study_dir, tmp_path):
    path, out = study_dir
    resumed = tmp_path / "resumed"
    resumed.mkdir()
    journal = (out / "branch_rows.csv").read_text().splitlines(keepends=True)
    (resumed / "branch_rows.csv").write_text("".join(journal[:2 + 2]) + journal[4][:10])  # 2 rows, a cut line
    args = ["branch", str(path), "--at-times", "0:2.5:6", "--workers", "0", "--out", str(resumed), "--quiet",
            "--no-plots"]
    assert main(args) == 2  # a journal there, no --resume
    assert main(args + ["--resume"]) == 0
    assert (resumed / "branch.csv").read_bytes() == (out / "branch.csv").read_bytes()
    assert json.loads((resumed / "study.json").read_text())["timing"]["branches_run"] == 4


@pytest.mark.parametrize(("args", "words"), [
    (["--at-times", "0:3:5"], "T1 must be before the run's stop_time"),
    (["--at-times=-1:2:5"], "0 <= T0 <= T1"),
    (["--at-times", "0:2:0"], "N = 0"),
    (["--at-times", "0:2"], "is not T0:T1:N"),
    (["--at-times", "0:0.002:5"], "snap to the same exchange point"),
    (["--at-times", "0:2:5", "--event", "break_cable = "], "not TOML keys"),
    (["--at-times", "0:2:5", "--event", "break_cable = 9"], "is not a cable of the robot"),
    (["--at-times", "0:2:5", "--event", 'set = { "plant.no_such" = 1.0 }'], "no_such"),
    (["--at-times", "0:2:5", "--event", "at = 1.0, stop = true"], "the branch times are the trigger"),
])
def test_bad_input_is_one_line_with_exit_status_2(study_dir, tmp_path, capsys, args, words):
    path, _ = study_dir
    assert main(["branch", str(path), "--workers", "0", "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err


def test_a_scenario_without_one_time_event_needs_an_event(tmp_path, capsys):
    data = _short_data()
    data["event"] = data["event"][1:]
    path = _write(tmp_path, data, "no_time_event")
    assert main(["branch", str(path), "--at-times", "0:2:3", "--workers", "0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no time-triggered [[event]]" in err and "--event" in err


def _terminated(command: list[str], ready) -> tuple[int, str]:  # noqa: ANN001
    """Start ``command``, send it SIGTERM once ``ready()`` (or after 120 s); (exit status, stderr)."""
    import os
    import signal
    import subprocess
    import time

    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.monotonic() + 120
    while proc.poll() is None and not ready() and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err


@pytest.mark.slow
def test_a_study_stopped_by_sigterm_keeps_its_journal_and_resumes(tmp_path):
    """SIGTERM to `cdpr-cosim branch` with 2 workers: exit 130, finished jobs in the journal; --resume
    completes them to the table of a study never interrupted."""
    import sys

    path = _write(tmp_path, _short_data())
    out = tmp_path / "stopped"
    journal = out / "branch_rows.csv"
    args = ["branch", str(path), "--at-times", "0:2.9:600", "--out", str(out), "--quiet", "--no-plots"]
    status, err = _terminated([sys.executable, "-m", "cdpr_cosim.cli", *args, "--workers", "2"],
                              lambda: journal.is_file() and journal.read_text().count("\n") >= 2 + 1)
    assert status == 130, err
    assert "interrupted" in err and "Traceback" not in err
    kept = journal.read_text().count("\n") - 2
    assert 1 <= kept < 600
    assert main([*args, "--workers", "0", "--resume"]) == 0
    assert main(["branch", str(path), "--at-times", "0:2.9:600", "--out", str(tmp_path / "whole"), "--quiet",
                 "--no-plots", "--workers", "0"]) == 0
    assert (out / "branch.csv").read_bytes() == (tmp_path / "whole" / "branch.csv").read_bytes()


@pytest.mark.slow
def test_dask_rows_equal_serial_rows(study_dir, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    from cdpr_cosim.studies.executors import DaskExecutor

    path, out = study_dir
    study = check_study(load_scenario(path), "0:2.5:6", [])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        executor = DaskExecutor(cluster.scheduler_address)
        try:
            run_study(study, tmp_path, executor=executor, plots=False)
        finally:
            executor.close()
    assert (tmp_path / "branch.csv").read_bytes() == (out / "branch.csv").read_bytes()
    serial = run_study(study, tmp_path / "serial", executor=SerialExecutor(), plots=False)
    assert serial.ran == 6
