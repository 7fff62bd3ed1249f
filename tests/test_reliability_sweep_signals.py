"""Sweeps under signals and bad schedulers: a SIGTERM to one worker loses no result, a
SIGTERM to the sweep leaves no process behind and no stale summary beside the partial sweep.csv, a scheduler
that accepts and never answers is given up after its timeout, an interrupted finest run is no KeyError, and a
study that would run away is refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from proc_tree import alive, descendants
from silent_server import silent_server
from sweep_jobs_for_tests import die_first, slow_square

import cdpr_cosim.runs.run as run_module
from cdpr_cosim.scenario.schema import NoiseEntry, Scenario
from cdpr_cosim.studies import executors
from cdpr_cosim.studies.executors import ExecutorError, LocalExecutor, SerialExecutor
from cdpr_cosim.studies.rows import read_rows
from cdpr_cosim.studies.study import StudyError, parse_study
from cdpr_cosim.studies.sweep import run_sweep

ROOT = Path(__file__).resolve().parent.parent
LINUX = pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")


@LINUX
def test_a_worker_killed_by_sigterm_mid_job_loses_no_result() -> None:
    executor = LocalExecutor(2)
    try:
        tickets = {executor.submit(slow_square, x): x for x in range(4)}
        time.sleep(0.8)  # the first two jobs are running
        workers = [pid for pid in descendants(os.getpid()) if alive(pid)]
        victims = [pid for pid in workers if any("forkserver" in part for part in
                                                 Path(f"/proc/{pid}/cmdline").read_text().split("\0"))]
        target = max(victims)  # a worker (the forkserver itself is the oldest, the smallest pid)
        os.kill(target, signal.SIGTERM)
        results = {}
        while executor.pending:
            ticket, value, error = executor.next_done()
            assert error is None, error
            results[tickets[ticket]] = value[0]
        assert results == {x: x * x for x in range(4)}
    finally:
        executor.close(cancel=True)


@pytest.mark.parametrize("deaths", [1, executors.MAX_ATTEMPTS - 1, executors.MAX_ATTEMPTS, 10])
def test_a_job_whose_worker_is_killed_again_and_again_is_rerun_a_bounded_number_of_times(
        tmp_path: Path, deaths: int) -> None:
    """A dead worker means "run that job again" (alone, in a fresh process), up to MAX_ATTEMPTS runs in all;
    then the job comes back as WorkerDied saying how often it died (the sweep's failed row), never lost."""
    executor = LocalExecutor(2)
    try:
        tickets = {executor.submit(die_first, (str(tmp_path / "dying"), deaths)): "dying"}
        tickets.update({executor.submit(slow_square, x): x for x in range(3)})
        results = {}
        while executor.pending:
            ticket, value, error = executor.next_done()
            results[tickets[ticket]] = (value, error)
    finally:
        executor.close(cancel=True)
    assert {x: results[x] for x in range(3)} == {x: ((x * x, results[x][0][1]), None) for x in range(3)}
    value, error = results["dying"]
    if deaths < executors.MAX_ATTEMPTS:
        assert error is None and value == deaths + 1
    else:
        assert value is None and isinstance(error, executors.WorkerDied), error
        assert f"each of the {executors.MAX_ATTEMPTS} times" in str(error)
        assert int((tmp_path / "dying").read_text()) == executors.MAX_ATTEMPTS


@LINUX
def test_closing_with_cancel_kills_running_workers_at_once() -> None:
    executor = LocalExecutor(2)
    for x in range(4):
        executor.submit(slow_square, x)
    time.sleep(0.8)
    workers = set(executor._pool._processes)  # noqa: SLF001 - the pool's own table, as executors._kill reads it
    t0 = time.monotonic()
    executor.close(cancel=True)
    assert time.monotonic() - t0 < 1.4  # not waiting for the running jobs to finish
    assert workers and not any(alive(pid) for pid in workers)


def test_a_scheduler_that_accepts_and_never_answers_is_given_up() -> None:
    distributed = pytest.importorskip("dask.distributed")
    server, port = silent_server()
    t0 = time.monotonic()
    try:
        with pytest.raises(ExecutorError, match=f"tcp://127.0.0.1:{port}.*no answer within 1 s"):
            executors._connect(distributed.Client, f"tcp://127.0.0.1:{port}", timeout=1.0)
    finally:
        server.close()
    assert time.monotonic() - t0 < 10  # before: hung for good (Client's own timeout does not cover it)


def _study_text(tmp: Path, engine: str = "python", reference: str = "finest") -> Path:
    (tmp / "move.toml").write_text(f"[run]\nstop_time = 8.0\nstep = 0.0005\nengine = '{engine}'\n"
                                   "[trajectory]\nend = [1.2, 1.2, 1.1, 0.0]\nduration = 2.0\n")
    path = tmp / "study.toml"
    path.write_text(f"[study]\nname = 'signals'\nscenario = 'move.toml'\nreference = '{reference}'\nworkers = 2\n"
                    "[steps]\nvalues = [0.0005, 0.001, 0.002, 0.004]\n[stability]\nboundary = false\n"
                    "[plots]\nenabled = false\n")
    return path


@LINUX
def test_sigterm_to_the_sweep_stops_every_process_and_leaves_no_stale_summary(tmp_path: Path) -> None:
    study = _study_text(tmp_path)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    first = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "sweep", str(study), "--out", str(out), "--quiet",
                            "--workers", "0"], capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    assert first.returncode == 0 and (out / "study.json").is_file(), first.stderr
    proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", "sweep", str(study), "--out", str(out),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    before = (out / "sweep.csv").stat().st_mtime_ns
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (out / "sweep.csv").stat().st_mtime_ns == before:  # a first new row
        time.sleep(0.05)
    family = descendants(proc.pid)
    assert len(family) >= 4, family
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err  # before: 143, the forkserver, workers and resource tracker left behind
    assert "Traceback" not in err and "interrupted" in err
    time.sleep(3)
    assert [pid for pid in family if alive(pid)] == []
    assert not (out / "study.json").exists() and not (out / "sweep.md").exists()  # not beside a new sweep.csv
    assert 1 <= len(read_rows(out / "sweep.csv")) < 4


def test_an_interrupted_finest_run_is_a_note_not_a_key_error(tmp_path: Path, monkeypatch) -> None:
    from cdpr_cosim.studies.study import load_study

    study = load_study(_study_text(tmp_path, engine="auto"))
    real = run_module.simulate

    def simulate(sc, progress=False, stop_flag=None):  # noqa: ANN001, ANN202
        if sc.step != 0.0005:
            return real(sc, progress, stop_flag)
        with run_module.StopFlag() as flag:
            os.kill(os.getpid(), signal.SIGTERM)
            return real(sc, progress, flag)

    monkeypatch.setattr(run_module, "simulate", simulate)
    result = run_sweep(study, tmp_path / "out", executor=SerialExecutor())  # before: KeyError
    assert sorted(r["step"] for r in result.rows) == [0.001, 0.002, 0.004]
    assert any("finest step gave no result" in n for n in result.notes)
    assert any("stopped from outside" in n for n in result.notes)
    assert (tmp_path / "out" / "study.json").is_file() and (tmp_path / "out" / "sweep.md").is_file()


@pytest.mark.parametrize(("steps", "study", "fragment"), [
    ("min = 0.001\nmax = 0.1\ncount = 100000000", "", "steps.count: must be <= 1000"),
    ("min = 0.001\nmax = 0.1\ncount = 1e8", "", "steps.count: expected an integer"),
    ("values = [" + ", ".join(["0.001"] * 1001) + "]", "", "steps.values: 1001 entries; at most 1000"),
    ("values = [0.001]", "workers = 1000000", "study.workers: must be <= 256"),
    ("values = [0.001]\nseeds = [18446744073709551617]", "", "steps.seeds[0]: must be <="),
    ("values = [0.001]", "name = '../../../../tmp/x'", "study.name"),
    ("values = [0.001]", "reference_rtol = 1e-300", "study.reference_rtol: must be >="),
])
def test_a_study_that_would_run_away_is_refused(tmp_path: Path, steps: str, study: str, fragment: str) -> None:
    import tomllib

    (tmp_path / "move.toml").write_text("[run]\nstop_time = 1.0\n[[noise]]\ninputs = 'plant.tension'\npower = 1e-6\n"
                                        "sample_time = 0.001\n")
    text = f"[study]\nscenario = 'move.toml'\nreference = 'finest'\n{study}\n[steps]\n{steps}\n"
    t0 = time.monotonic()
    with pytest.raises(StudyError) as info:
        parse_study(tomllib.loads(text), "s.toml", tmp_path)
    assert time.monotonic() - t0 < 5
    assert str(info.value).startswith("s.toml: ") and fragment in str(info.value), str(info.value)


def test_too_many_runs_in_all_are_refused(tmp_path: Path) -> None:
    study = {"study": {"reference": "finest"},
             "steps": {"min": 0.001, "max": 1.0, "count": 1000, "seeds": list(range(100)),
                       "algorithms": ["gauss-seidel", "jacobi"]}}
    sc = Scenario(stop_time=720.0, step=0.001, noise=[NoiseEntry(("plant.tension",), 1e-6, 720.0, None)])
    with pytest.raises(StudyError, match="runs; at most 10000"):
        parse_study(study, "s.toml", scenario=sc)


def test_an_interrupt_while_the_summaries_are_written_leaves_none_beside_the_complete_sweep_csv(
        tmp_path: Path, monkeypatch) -> None:
    """A SIGTERM (as KeyboardInterrupt) after the last run, while sweep.md / study.json / the report are written:
    sweep.csv keeps every row, and no summary (a half set, or study.json alone) claims the sweep was summarized."""
    from cdpr_cosim.studies import report
    from cdpr_cosim.studies.study import load_study

    study = load_study(_study_text(tmp_path))
    real = report.write_outputs

    def interrupted(result, plots=True):  # noqa: ANN001, ANN202
        real(result, plots)  # every file written ...
        raise KeyboardInterrupt  # ... and the signal comes before run_sweep returns

    monkeypatch.setattr(report, "write_outputs", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(study, tmp_path / "out", executor=SerialExecutor())
    assert len(read_rows(tmp_path / "out" / "sweep.csv")) == 4
    assert not (tmp_path / "out" / "study.json").exists() and not (tmp_path / "out" / "sweep.md").exists()
