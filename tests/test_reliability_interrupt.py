"""Interruptions: SIGTERM or Ctrl-C (SIGINT) during `cdpr-cosim run`, in a real child process.

The run stops at the end of the current chunk of steps and writes complete, readable files: results.csv up to
the last recorded step, run.json marked 'interrupted' with that step's time, the row count and the CSV's
sha256, summary.txt; exit status 130; no temporary file left behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from proc_tree import wait_until_fmu_loaded

from cdpr_cosim.cosim.recorder import read_csv

ROOT = Path(__file__).resolve().parent.parent
#: long enough that the signal always finds the loop running (the native engine steps a few hundred seconds of
#: it in a second), with the law that holds the platform (the paper's law tumbles after 1040 s: a run that has
#: failed before the signal arrives is no interrupted run)
LONG = """[run]
name = "long"
stop_time = 6000.0
step = 0.001
record_every = 100

[controller]
law = "sway-damping"
"""


def _start(scenario: Path, out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", "run", str(scenario), "--out", str(out),
                             "--no-plots", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            cwd=ROOT)


def _wait_until_running(proc: subprocess.Popen, timeout: float = 120.0) -> None:
    """Wait until the child's run has started (it has loaded the FMUs: from then on both signals are answered
    by a clean stop; before, by an interruption with nothing written)."""
    wait_until_fmu_loaded(proc, timeout)


def _check_interrupted(out: Path, code: int, stderr: str, cause: str) -> None:
    assert code == 130, stderr
    assert "Traceback" not in stderr, stderr
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "interrupted"
    assert cause in record["reason"], record["reason"]
    csv = read_csv(out / "results.csv")  # parseable, and complete for the rows it claims
    assert len(csv.time) == record["rows"] > 1
    assert csv.time[-1] == pytest.approx(record["failure_time"], abs=1e-9)
    assert 0.0 < record["failure_time"] < 6000.0
    np.testing.assert_allclose(np.diff(csv.time), 0.1, rtol=1e-9)
    assert np.isfinite(csv.data).all()
    assert hashlib.sha256((out / "results.csv").read_bytes()).hexdigest() == record["results_sha256"]
    assert (out / "summary.txt").read_text().strip()
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "run.json", "summary.txt"]  # no temporaries


def test_sigterm_and_sigint_leave_complete_files_marked_interrupted(tmp_path: Path) -> None:
    scenario = tmp_path / "long.toml"
    scenario.write_text(LONG)
    runs = {sig: (_start(scenario, tmp_path / sig.name), tmp_path / sig.name)
            for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        for proc, _ in runs.values():
            _wait_until_running(proc)
        time.sleep(1.0)  # building, initializing and a second of stepping
        for sig, (proc, _) in runs.items():
            proc.send_signal(sig)
        for sig, (proc, out) in runs.items():
            _, err = proc.communicate(timeout=120)
            _check_interrupted(out, proc.returncode, err.decode(), "SIGTERM" if sig == signal.SIGTERM else "Ctrl-C")
    finally:
        for proc, _ in runs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_a_rerun_into_the_same_directory_that_fails_to_write_leaves_the_previous_run_whole(tmp_path: Path) -> None:
    """The new run is written beside the old one and swapped in when complete: a write that fails (a full disk)
    leaves the previous run, its results.csv and the run.json that describes it, as they were."""
    from cdpr_cosim.runs.run import run_scenario
    from cdpr_cosim.scenario.schema import Scenario

    out = tmp_path / "out"
    run_scenario(Scenario(name="a", stop_time=0.1), out, plots=False)
    first = json.loads((out / "run.json").read_text())
    assert first["rows"] == 101
    import cdpr_cosim.runs.run as run_module

    def crash(*args, **kwargs):  # noqa: ANN002, ANN003
        raise OSError("disk full")

    original = run_module.write_json
    run_module.write_json = crash
    try:
        with pytest.raises(OSError, match="disk full"):
            run_scenario(Scenario(name="a", stop_time=0.2), out, plots=False)
    finally:
        run_module.write_json = original
    assert json.loads((out / "run.json").read_text()) == first
    assert len(read_csv(out / "results.csv").time) == 101
    assert [p.name for p in tmp_path.iterdir() if ".partial-" in p.name] == []


def _signal_self_at(monkeypatch: pytest.MonkeyPatch, owner: object, name: str, after: bool) -> None:
    """Make ``owner.name`` send this process a SIGTERM just before (or just after) it does its work."""
    real = getattr(owner, name)

    def wrapped(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        if not after:
            os.kill(os.getpid(), signal.SIGTERM)
        out = real(*args, **kwargs)
        if after:
            os.kill(os.getpid(), signal.SIGTERM)
        return out

    monkeypatch.setattr(owner, name, wrapped)


@pytest.mark.parametrize("where", ["right after the commit", "while run.json is written", "while plotting"])
def test_a_sigterm_at_the_commit_ends_the_plots_with_a_message_and_keeps_the_run(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str) -> None:
    """The instant between the committed results and the plots: the signal is never met by the
    default action (the process would die of it); it ends the plots with a KeyboardInterrupt saying the results
    are complete, the run's files are whole, and the previous SIGTERM handler is back afterwards."""
    import cdpr_cosim.runs.plots as plots_module
    import cdpr_cosim.runs.run as run_module
    from cdpr_cosim.runs.output_dir import RunDirectory
    from cdpr_cosim.scenario.schema import Scenario

    if where == "right after the commit":
        _signal_self_at(monkeypatch, RunDirectory, "commit", after=True)
    elif where == "while run.json is written":
        _signal_self_at(monkeypatch, run_module, "write_json", after=False)
    else:
        _signal_self_at(monkeypatch, plots_module, "plot_run", after=False)
    out = tmp_path / "run"
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt, match=f"results in {out} are complete"):
        run_module.run_scenario(Scenario(name="a", stop_time=0.1), out, plots=True)
    assert signal.getsignal(signal.SIGTERM) is before
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "completed"
    assert hashlib.sha256((out / "results.csv").read_bytes()).hexdigest() == record["results_sha256"]


def test_the_command_line_ignores_a_signal_once_the_run_and_its_plots_are_done(tmp_path: Path) -> None:
    """As the process's own command (exiting=True) a run leaves SIGTERM ignored when it returns, so that a
    signal on the way out cannot end the process with status -15 after its work is complete."""
    import cdpr_cosim.runs.run as run_module
    from cdpr_cosim.scenario.schema import Scenario

    before = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        outcome = run_module.run_scenario(Scenario(name="a", stop_time=0.05), tmp_path / "run", plots=False,
                                          exiting=True)
        assert outcome.exit_code == 0
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGTERM)  # ignored: this test goes on
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


@pytest.mark.parametrize("verb", ["run", "stability", "workspace"])
def test_a_sigterm_from_the_first_instant_is_an_interruption(tmp_path: Path, verb: str) -> None:
    """SIGTERM while the command is still importing its packages (the moment its handler is installed,
    before any FMU is loaded) ends it with exit status 130 and one line, never a bare death by the signal."""
    scenario = tmp_path / "long.toml"
    scenario.write_text(LONG)
    args = {"run": [str(scenario), "--out", str(tmp_path / "out"), "--no-plots", "--quiet"],
            "stability": [str(scenario)], "workspace": ["--out", str(tmp_path / "ws")]}[verb]
    proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", verb, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)
    status = Path(f"/proc/{proc.pid}/status")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        caught = next((line.split()[1] for line in status.read_text().splitlines() if line.startswith("SigCgt:")), "0")
        if int(caught, 16) & (1 << (signal.SIGTERM - 1)):
            break
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    lines = err.decode().strip().splitlines()
    assert proc.returncode == 130, err
    assert len(lines) == 1 and "interrupted" in lines[0] and "Traceback" not in lines[0], lines
