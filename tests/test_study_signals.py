"""A SIGTERM or Ctrl-C to a command that runs several co-simulations in turn (`sway`, `multirate`) ends the
command, not only the run it arrives in: exit status 130, one line, no traceback, nothing written. (Before,
each run took the signal for itself, the command went on with the next one and printed a table with an
interrupted row.)"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from proc_tree import wait_until_fmu_loaded

ROOT = Path(__file__).resolve().parent.parent

LONG = "[run]\nstop_time = 9000.0\nrecord_every = 100\n[trajectory]\nduration = 2.0\nend = [1.2, 1.2, 1.1, 0.0]\n"


@pytest.mark.parametrize(("verb", "sig"), [("sway", signal.SIGTERM), ("sway", signal.SIGINT),
                                           ("multirate", signal.SIGTERM)])
def test_a_signal_ends_the_whole_command(tmp_path: Path, verb: str, sig: signal.Signals) -> None:
    long = tmp_path / "long.toml"
    long.write_text(LONG)  # 9 million steps: the signal finds the first run still going
    out = tmp_path / "out"
    args = [str(long), str(long)] if verb == "sway" else [str(long), "--steps", "2"]
    proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", verb, *args, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    wait_until_fmu_loaded(proc)  # start-up, the FMU build (cached) and into the first run, however long it takes
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    name = "Ctrl-C" if sig == signal.SIGINT else "SIGTERM"
    assert proc.returncode == 130, stderr
    assert f"interrupted ({name}) in run 1 of " in stderr and "nothing written" in stderr, stderr
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert not (out / "sway.md").exists() and not (out / "multirate.md").exists()
