"""Bad scenario files (the catalogue in tests/reliability_cases.py) are refused by `cdpr-cosim run` before
anything runs: exit status 2, one line naming the file, the key (or [[connection]] entry and variable) and the
allowed values, no traceback, no results directory.

Every case runs through cli.main in this process; the connection and FMU-file cases, which are only found
when the system is built, and a few others also through ``python -m cdpr_cosim.cli run`` in a child process
(all of them under ``-m slow``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from reliability_cases import CASES, BadInput, fmu_dir_for_cases, materialize

from cdpr_cosim.cli import main

ROOT = Path(__file__).resolve().parent.parent
BY_ID = {c.id: c for c in CASES}
CHILD = ["connection-unknown-variable", "connection-to-output", "connection-second-entry-bad", "fmu-not-a-zip",
         "fmu-missing", "toml-syntax", "stop-not-multiple", "tension-min-above-max"]


@pytest.fixture(scope="module")
def fmu_dir() -> Path:
    return fmu_dir_for_cases()


def _check(case: BadInput, path: Path, out: Path, code: int, stderr: str) -> None:
    assert "Traceback" not in stderr, stderr
    assert code == 2, (code, stderr)
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"cdpr-cosim: error: {path}: "), lines[0]
    for fragment in case.fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert not out.exists(), "a results directory was created for a refused input"


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_scenario_is_refused_before_anything_runs(case: BadInput, tmp_path: Path, fmu_dir: Path, capsys) -> None:
    path = materialize(case, tmp_path, fmu_dir)
    out = tmp_path / "results"
    code = main(["run", str(path), "--out", str(out), "--quiet", "--no-plots"])
    _check(case, path, out, code, capsys.readouterr().err)


def _child(case: BadInput, tmp_path: Path, fmu_dir: Path) -> None:
    path = materialize(case, tmp_path, fmu_dir)
    out = tmp_path / "results"
    proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "run", str(path), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=tmp_path,
                          timeout=300)
    _check(case, path, out, proc.returncode, proc.stderr)
    assert proc.stdout == ""
    assert not (tmp_path / "results").exists() and not (tmp_path / "results" / case.id).exists()


@pytest.mark.parametrize("case_id", CHILD)
def test_bad_scenario_is_refused_by_the_cli_in_a_child_process(case_id: str, tmp_path: Path, fmu_dir: Path) -> None:
    _child(BY_ID[case_id], tmp_path, fmu_dir)


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in CASES if c.id not in CHILD],
                         ids=[c.id for c in CASES if c.id not in CHILD])
def test_every_bad_scenario_is_refused_by_the_cli_in_a_child_process(case: BadInput, tmp_path: Path,
                                                                     fmu_dir: Path) -> None:
    _child(case, tmp_path, fmu_dir)


def test_the_catalogue_covers_every_category_the_issue_names() -> None:
    ids = set(BY_ID)
    for needed in ("unknown-run-key", "fmu-missing", "connection-unknown-variable", "connection-to-output",
                   "step-zero", "stop-not-multiple", "noise-sample-not-multiple", "tension-min-equals-max",
                   "start-outside-room", "end-below-floor"):
        assert needed in ids
    assert len({c.category for c in CASES}) == 5 and len(CASES) >= 60


def test_command_line_overrides_cannot_smuggle_in_what_the_file_may_not_say(tmp_path: Path, capsys) -> None:
    path = tmp_path / "retry.toml"
    path.write_text("[run]\non_discard = 'retry'\nmin_step = 0.0005\n")
    assert main(["run", str(path), "--engine", "native", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "cannot retry" in capsys.readouterr().err
    assert main(["run", str(path), "--step", "0.0002", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "run.min_step" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
