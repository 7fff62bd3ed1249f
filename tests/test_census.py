"""Noise censuses: rows equal to the metrics of single runs, identical across executors and across an
interruption, the Wilson interval, the classification's criteria, and the refusals of bad input."""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.bounds import MAX_SEED
from cdpr_cosim.scenario.parse import load_scenario, with_overrides
from cdpr_cosim.studies.census import run_census
from cdpr_cosim.studies.census_report import Z95, wilson_interval
from cdpr_cosim.studies.census_rows import JOURNAL, TABLE, CensusError, parse_line
from cdpr_cosim.studies.census_runner import (
    CENSUS_NAMES,
    OUTCOMES,
    SUMMARY_KEYS,
    CensusCriteria,
    CensusSession,
    census_row,
    final_window_sway_deg,
    outcome,
)
from cdpr_cosim.studies.executors import LocalExecutor, SerialExecutor

ROOT = Path(__file__).resolve().parent.parent
PAPER_NOISE = ROOT / "scenarios" / "paper_noise.toml"
SEEDS = 6
#: the short scenario's classes are all "completes badly" or "fails" under the default criteria; these mix all three
LOOSE = CensusCriteria(position_tolerance_m=0.15, sway_tolerance_deg=150.0, sway_window_s=0.5, tilt_limit_deg=800.0,
                       limit_time_s=100.0)


def _short(directory: Path, power: float = 0.02, name: str = "short_noise", extra: str = "") -> Path:
    """paper_noise.toml shortened to a 1 s move and a 1 s hold, with stronger noise (some runs fail)."""
    text = (PAPER_NOISE.read_text().replace("stop_time = 20.0", "stop_time = 2.0")
            .replace("duration = 10.0", "duration = 1.0").replace("power = 0.001", f"power = {power}")
            .replace('name = "paper_noise"', f'name = "{name}"')) + extra
    path = directory / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> Path:
    return _short(tmp_path_factory.mktemp("census"))


@pytest.fixture(scope="module")
def serial(short, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return run_census([load_scenario(short)], SEEDS, out, criteria=LOOSE, executor=SerialExecutor(), plots=True)


def _same(a: float | str, b: float | str) -> bool:
    """Equal bit for bit (nan equal to nan)."""
    if isinstance(a, float) and isinstance(b, float):
        return repr(a) == repr(b)
    return a == b


def test_a_census_row_is_the_metrics_of_the_run_with_that_seed(serial, short):
    sc = load_scenario(short)
    assert [r["seed"] for r in serial.rows] == list(range(SEEDS))
    for row in serial.rows:
        fresh = census_row(simulate(with_overrides(sc, seed=row["seed"])), sc, LOOSE)
        for key in (*(CENSUS_NAMES.get(k, k) for k in SUMMARY_KEYS), "sway_final_window_deg", "outcome"):
            assert _same(row[key], fresh[key]), (row["seed"], key, row[key], fresh[key])


def test_the_classes_follow_the_criteria_and_name_their_seeds(serial):
    s = serial.summaries["short_noise"]
    assert s["runs"] == SEEDS and sum(s["classes"][o]["count"] for o in OUTCOMES) == SEEDS
    for o in OUTCOMES:
        assert s["classes"][o]["seeds"] == [r["seed"] for r in serial.rows if r["outcome"] == o]
    assert all(s["classes"][o]["count"] > 0 for o in OUTCOMES), s  # the loose criteria mix all three
    for r in serial.rows:
        ok = r["status"] == "completed" and r["final_position_error_m"] <= LOOSE.position_tolerance_m and \
            r["sway_final_window_deg"] < LOOSE.sway_tolerance_deg and r["max_tilt_deg"] <= LOOSE.tilt_limit_deg \
            and not r["time_at_tension_limit_after_1s_s"] > LOOSE.limit_time_s
        assert r["outcome"] == ("fails" if r["status"] != "completed" else "ends well" if ok else "completes badly")
    failures = [r["failure_time_s"] for r in serial.rows if r["outcome"] == "fails"]
    assert s["failure_time_s"]["count"] == len(failures) and s["failure_time_s"]["max"] == max(failures)
    names = {p.name for p in serial.files}
    assert {"census.csv", "census.json", "census.md", "census_outcomes.png", "census_failure_times.png",
            "census_sway.png"} <= names


def test_a_run_chattering_at_the_tension_limits_does_not_end_well():
    """The time at a tension limit after the first second decides between "ends well" and "completes badly"
    at the criteria's limit (0.1 s by default); no tension command recorded (nan) does not count."""
    good = {"status": "completed", "final_position_error_m": 1e-4, "sway_final_window_deg": 0.01,
            "max_tilt_deg": 1.0, "time_at_tension_limit_after_1s_s": 0.0}
    criteria = CensusCriteria()
    assert criteria.limit_time_s == 0.1 and "0.1 s at a tension limit" in criteria.describe()
    assert outcome(good, criteria) == "ends well"
    assert outcome({**good, "time_at_tension_limit_after_1s_s": 0.1}, criteria) == "ends well"
    assert outcome({**good, "time_at_tension_limit_after_1s_s": 0.101}, criteria) == "completes badly"
    assert outcome({**good, "time_at_tension_limit_after_1s_s": 5.1}, CensusCriteria(limit_time_s=6.0)) == "ends well"
    assert outcome({**good, "time_at_tension_limit_after_1s_s": math.nan}, criteria) == "ends well"
    assert outcome({**good, "status": "failed"}, criteria) == "fails"


def test_rows_are_identical_with_one_and_two_workers(serial, short, tmp_path):
    sc = load_scenario(short)
    for workers in (1, 2):
        executor = LocalExecutor(workers)
        try:
            result = run_census([sc], SEEDS, tmp_path / f"w{workers}", criteria=LOOSE, executor=executor, plots=False)
        finally:
            executor.close()
        assert result.ran == SEEDS and not result.errors
        assert (tmp_path / f"w{workers}" / TABLE).read_bytes() == (serial.out_dir / TABLE).read_bytes()


def test_an_interrupted_census_resumes_to_the_same_rows(serial, short, tmp_path):
    out = tmp_path / "resumed"
    out.mkdir()
    lines = (serial.out_dir / JOURNAL).read_text().splitlines(keepends=True)
    # the header, two finished runs, and a third cut short by the interruption
    (out / JOURNAL).write_text("".join(lines[:4]) + lines[4][:25])
    result = run_census([load_scenario(short)], SEEDS, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)
    assert result.ran == SEEDS - 2
    assert (out / TABLE).read_bytes() == (serial.out_dir / TABLE).read_bytes()
    again = run_census([load_scenario(short)], SEEDS, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)
    assert again.ran == 0 and (out / TABLE).read_bytes() == (serial.out_dir / TABLE).read_bytes()


def test_a_journal_of_other_arguments_is_refused(serial, short, tmp_path):
    out = tmp_path / "other"
    shutil.copytree(serial.out_dir, out)
    with pytest.raises(CensusError, match="other arguments"):
        run_census([load_scenario(short)], SEEDS + 1, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)
    with pytest.raises(CensusError, match="criteria"):
        run_census([load_scenario(short)], SEEDS, out, executor=SerialExecutor(), plots=False)


def _tampered(serial, tmp_path: Path, name: str, edit) -> Path:
    out = tmp_path / name
    out.mkdir()
    lines = (serial.out_dir / JOURNAL).read_text().splitlines(keepends=True)
    row = lines[3].rstrip("\n").split(",")
    (out / JOURNAL).write_text("".join(lines[:3]) + ",".join(edit(row)) + "\n" + "".join(lines[4:]))
    return out


@pytest.mark.parametrize("name, edit, words", [
    ("seed", lambda r: [r[0], "999", *r[2:]], "seed 999 is outside the census's seeds 0..5"),
    ("twice", lambda r: [r[0], "0", *r[2:]], "seed 0 of short_noise is there twice"),
    ("unknown", lambda r: [r[0], r[1], "splendid", *r[3:]], "outcome 'splendid' is not one of"),
    ("flipped", lambda r: [r[0], r[1], "ends well" if r[2] != "ends well" else "fails", *r[3:]],
     "is not what its metrics give"),
    ("scenario", lambda r: ["other", *r[1:]], "scenario 'other' is not one of this census"),
])
def test_a_journal_row_this_census_did_not_write_is_refused(serial, short, tmp_path, name, edit, words):
    """A journal is not trusted: a row with a seed outside the census, seen twice, an outcome that is not one
    or not the one its own metrics give, or another scenario's, refuses the journal naming its line."""
    out = _tampered(serial, tmp_path, name, edit)
    with pytest.raises(CensusError, match=re.escape(words)) as info:
        run_census([load_scenario(short)], SEEDS, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)
    assert f"{JOURNAL}: line 4: " in str(info.value) and "\n" not in str(info.value)
    assert not (out / TABLE).exists()


def test_a_journal_that_is_not_utf8_or_not_a_file_is_refused(serial, short, tmp_path):
    out = tmp_path / "bytes"
    out.mkdir()
    (out / JOURNAL).write_bytes((serial.out_dir / JOURNAL).read_bytes()[:200] + b"\xff\xfe,\n")
    with pytest.raises(CensusError, match="is not UTF-8 text"):
        run_census([load_scenario(short)], SEEDS, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)
    out = tmp_path / "directory"
    (out / JOURNAL).mkdir(parents=True)
    with pytest.raises(CensusError, match="not a regular file"):
        run_census([load_scenario(short)], SEEDS, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)


def test_fresh_runs_give_the_rows_of_restored_fmu_states(serial, short):
    """The fallback for components whose states cannot be restored: a fresh run per seed, the same rows."""
    sc = load_scenario(short)
    session = CensusSession(sc)
    assert session.fast
    session.close()
    session.fast = False
    for row in serial.rows[:2]:
        fresh = census_row(session.run(row["seed"]), sc, LOOSE)
        assert all(_same(row[k], fresh[k]) for k in fresh)


def test_dask_rows_equal_local_rows(serial, short, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    from cdpr_cosim.studies.executors import DaskExecutor

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        executor = DaskExecutor(cluster.scheduler_address)
        try:
            run_census([load_scenario(short)], SEEDS, tmp_path, criteria=LOOSE, executor=executor, plots=False)
        finally:
            executor.close()
    assert (tmp_path / TABLE).read_bytes() == (serial.out_dir / TABLE).read_bytes()


def test_two_scenarios_side_by_side(serial, short, tmp_path):
    other = _short(tmp_path, power=0.001, name="short_quiet")
    result = run_census([load_scenario(short), load_scenario(other)], 3, tmp_path / "out", criteria=LOOSE,
                        executor=SerialExecutor(), plots=False)
    assert list(result.summaries) == ["short_noise", "short_quiet"]
    assert [(r["scenario"], r["seed"]) for r in result.rows] == [(n, s) for n in result.summaries for s in range(3)]
    assert all(_same(a[k], b[k]) for a, b in zip(result.rows[:3], serial.rows[:3], strict=True) for k in a)
    assert "| outcome | short_noise | short_quiet |" in (tmp_path / "out" / "census.md").read_text()


def test_the_hold_sway_is_that_of_the_last_seconds(serial, short):
    sc = with_overrides(load_scenario(short), seed=1)
    res = simulate(sc)
    import numpy as np

    window = res.time > res.time[-1] - 0.5
    tilt = np.degrees(res.stack(["plant.alpha", "plant.beta"]))[window]
    assert final_window_sway_deg(res, 0.5) == float(np.ptp(tilt, axis=0).max() / 2)


def test_the_wilson_interval_against_known_values():
    scipy_stats = pytest.importorskip("scipy.stats")
    for k, n in ((18, 40), (1, 7), (494, 1000), (3, 3)):
        ci = scipy_stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        low, high = wilson_interval(k, n)
        assert math.isclose(low, ci.low, rel_tol=1e-9, abs_tol=1e-12)
        assert math.isclose(high, ci.high, rel_tol=1e-9, abs_tol=1e-12)
    # closed forms at the edges: no success in n trials, every trial a success
    assert wilson_interval(0, 10) == (0.0, pytest.approx(Z95**2 / (10 + Z95**2), rel=1e-12))
    assert wilson_interval(10, 10) == (pytest.approx(10 / (10 + Z95**2), rel=1e-12), 1.0)
    assert wilson_interval(18, 40) == (pytest.approx(0.307053, abs=1e-6), pytest.approx(0.601709, abs=1e-6))


def test_a_row_round_trips_bit_for_bit(serial):
    lines = (serial.out_dir / TABLE).read_text().splitlines(keepends=True)[1:]
    assert all(_same(parse_line(line)[k], row[k]) for line, row in zip(lines, serial.rows, strict=True)
               for k in row)


@pytest.mark.parametrize("args, words", [
    (["--seeds", "0"], "--seeds"),
    (["--seeds", "-5"], "--seeds"),
    (["--seeds", "ten"], "--seeds"),
    (["--seeds", "3", "--first", "-1"], "--first"),
    (["--seeds", "3", "--first", str(MAX_SEED - 1)], "overflow"),
    (["--seeds", "3", "--workers", "-2"], "--workers"),
])
def test_bad_arguments_are_one_line_with_exit_status_2(short, tmp_path, capsys, args, words):
    assert main(["census", str(short), "--out", str(tmp_path / "o"), "--quiet", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and "Traceback" not in err


@pytest.mark.parametrize("case, words", [
    ("no noise", "has no [[noise]]"),
    ("own seeds", "seed of its own"),
    ("twice", "two scenarios are called"),
    ("other arguments", "other arguments"),
])
def test_bad_scenarios_are_one_line_with_exit_status_2(serial, short, tmp_path, capsys, case, words):
    files = {"no noise": [ROOT / "scenarios" / "paper_nominal.toml"],
             "own seeds": [_short(tmp_path, name="seeded", extra="seed = 4\n")],
             "twice": [short, short],
             "other arguments": [short]}[case]
    out = tmp_path / "o"
    if case == "other arguments":
        shutil.copytree(serial.out_dir, out)
    assert main(["census", *map(str, files), "--seeds", "3", "--out", str(out), "--quiet", "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and "Traceback" not in err


@pytest.mark.slow
def test_the_damping_law_ends_well_for_the_first_40_seeds(tmp_path):
    """The census of damped_noise.toml over seeds 0..39 at the default criteria: every run ends well, as the
    sway-damping law's own acceptance test (tests/test_sway_damping.py) finds run by run."""
    result = run_census([load_scenario(ROOT / "scenarios" / "damped_noise.toml")], 40, tmp_path, plots=False)
    classes = result.summaries["damped_noise"]["classes"]
    assert classes["ends well"]["seeds"] == list(range(40))
    assert classes["ends well"]["interval95"] == [pytest.approx(40 / (40 + Z95**2), rel=1e-12), 1.0]


def test_a_census_stopped_by_sigterm_keeps_its_runs_and_resumes_to_the_same_rows(short, tmp_path):
    """SIGTERM to `cdpr-cosim census` with 2 workers: exit status 130, the finished runs in the journal; the same
    command then runs only the others, and census.csv is that of a census never interrupted."""
    import os
    import signal
    import subprocess
    import sys
    import time

    n = 300
    out = tmp_path / "stopped"
    command = [sys.executable, "-m", "cdpr_cosim.cli", "census", str(short), "--seeds", str(n), "--out", str(out),
               "--workers", "2", "--quiet", "--no-plots"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    journal = out / JOURNAL
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.is_file() and journal.read_text().count("\n") >= 2 + 10:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    kept = journal.read_text().count("\n") - 2
    assert 10 <= kept < n
    resumed = run_census([load_scenario(short)], n, out, executor=SerialExecutor(), plots=False)
    assert resumed.ran == n - kept
    run_census([load_scenario(short)], n, tmp_path / "whole", executor=SerialExecutor(), plots=False)
    assert (out / TABLE).read_bytes() == (tmp_path / "whole" / TABLE).read_bytes()


def test_a_census_is_not_resumed_across_a_changed_robot_file(tmp_path: Path) -> None:
    """The journal names the robot file by its content, not its path: editing the robot file between an
    interrupted census and its resumption is 'other arguments', not old rows mixed with new ones."""
    robot = tmp_path / "robot.toml"
    robot.write_text((ROOT / "robots" / "paper_crossed.toml").read_text())
    path = _short(tmp_path, name="robot_noise")
    path.write_text(path.read_text().replace('[geometry]\npreset = "crossed"', '[robot]\nfile = "robot.toml"'))
    out = tmp_path / "census"
    first = run_census([load_scenario(path)], 2, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)
    assert first.ran == 2
    again = run_census([load_scenario(path)], 2, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)
    assert again.ran == 0  # the same file: resumed from the journal
    robot.write_text(robot.read_text().replace("mass = 20.0", "mass = 21.0"))
    with pytest.raises(CensusError, match="other arguments"):
        run_census([load_scenario(path)], 2, out, criteria=LOOSE, executor=SerialExecutor(), plots=False)


def test_no_process_outlives_a_census_killed_with_sigkill(short, tmp_path):
    """SIGKILL leaves the census no chance to close its pool: its workers notice that it is gone and end, and
    the forkserver and the resource tracker end with them."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from proc_tree import alive, descendants

    out = tmp_path / "killed"
    command = [sys.executable, "-m", "cdpr_cosim.cli", "census", str(short), "--seeds", "300", "--out", str(out),
               "--workers", "2", "--quiet", "--no-plots"]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    journal = out / JOURNAL
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.is_file() and journal.read_text().count("\n") >= 2 + 4:
            break
        time.sleep(0.02)
    children = descendants(proc.pid)
    assert len(children) >= 3, children  # the forkserver, the resource tracker, the workers
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(alive(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if alive(p)]


def test_a_census_does_not_pace_its_runs(tmp_path, capsys):
    """A scenario paced at 1/100 of real time would take 200 s a seed; the census says it does not pace and runs
    its seeds as fast as it can, to the rows of the unpaced scenario."""
    import time

    unpaced = _short(tmp_path)
    paced = tmp_path / "paced.toml"
    paced.write_text(unpaced.read_text().replace("[run]\n", "[run]\nreal_time_factor = 0.01\n", 1))
    start = time.monotonic()
    assert main(["census", str(paced), "--seeds", "2", "--out", str(tmp_path / "paced"), "--workers", "0", "--quiet",
                 "--no-plots"]) == 0
    assert time.monotonic() - start < 100.0  # paced, the first seed alone would take 200 s
    assert "real_time_factor = 0.01 is not applied to the census's runs" in capsys.readouterr().err
    run_census([load_scenario(unpaced)], 2, tmp_path / "unpaced", executor=SerialExecutor(), plots=False)
    assert (tmp_path / "paced" / TABLE).read_bytes() == (tmp_path / "unpaced" / TABLE).read_bytes()


def test_a_reseeded_plan_runs_the_fresh_run_of_that_seed_bit_for_bit(short):
    """A census worker keeps its compiled exchange plan and only replaces the injected noise
    (CoSimulation.reseed); every recorded value equals that of a run built from scratch with the seed."""
    import numpy as np

    sc = load_scenario(short)
    session = CensusSession(sc)
    try:
        plan = session.cosim.plan
        for seed in (3, 0, 5):
            reused = session.run(seed)
            assert session.cosim.plan is plan  # not rebuilt
            fresh = simulate(with_overrides(sc, seed=seed))
            assert reused.columns == fresh.columns and reused.status == fresh.status
            assert np.array_equal(reused.data.view(np.int64), fresh.data.view(np.int64)), seed
    finally:
        session.close()
