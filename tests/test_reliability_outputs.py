"""A run's output directory: checked before the run, never left claiming a run it does not hold, never
destroyed by a rerun that fails; replay checks the recorded run first and never writes over it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cdpr_cosim.runs.output_dir import OutputError, RunDirectory
from cdpr_cosim.runs.replay import ReplayError, replay
from cdpr_cosim.runs.run import run_scenario
from cdpr_cosim.scenario.parse import load_scenario

REPO = Path(__file__).resolve().parents[1]
SHORT = REPO / "tests" / "data" / "short_move.toml"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("recorded") / "run"
    run_scenario(load_scenario(SHORT), out, plots=False)
    return out


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir()) if p.is_file()}


@pytest.mark.parametrize("make", ["file", "under_file", "dangling", "loop", "long_name", "csv_is_dir"])
def test_unusable_output_paths_are_refused_before_the_run(tmp_path, make) -> None:
    (tmp_path / "f").write_text("x")
    target = {"file": tmp_path / "f", "under_file": tmp_path / "f" / "sub", "dangling": tmp_path / "d",
              "loop": tmp_path / "l1" / "x", "long_name": tmp_path / ("n" * 300), "csv_is_dir": tmp_path / "c"}[make]
    if make == "dangling":
        target.symlink_to(tmp_path / "nowhere")
    if make == "loop":
        (tmp_path / "l1").symlink_to(tmp_path / "l2")
        (tmp_path / "l2").symlink_to(tmp_path / "l1")
    if make == "csv_is_dir":
        (target / "results.csv").mkdir(parents=True)
    with pytest.raises(OutputError, match="--out"):
        RunDirectory(target)
    assert not any(p.name.startswith(".") and ".partial-" in p.name for p in tmp_path.iterdir())


def test_a_second_writer_of_the_same_directory_is_refused(tmp_path) -> None:
    with RunDirectory(tmp_path / "out"):
        with pytest.raises(OutputError, match="another run is writing"):
            RunDirectory(tmp_path / "out")
    RunDirectory(tmp_path / "out").close()  # free again once the first is done


def test_a_rerun_that_dies_while_writing_leaves_the_previous_run_whole(tmp_path, recorded) -> None:
    out = tmp_path / "run"
    run_scenario(load_scenario(SHORT), out, plots=False)
    before = _snapshot(out)
    code = ("import os, signal, cdpr_cosim.runs.run as r\n"
            "from cdpr_cosim.scenario.parse import load_scenario\n"
            "def die(*a, **k): os.kill(os.getpid(), signal.SIGKILL)\n"
            "r.write_json = die\n"  # killed -9 after results.csv, before run.json
            f"r.run_scenario(load_scenario({str(SHORT)!r}), {str(out)!r}, plots=False)\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)},
                          timeout=300)
    assert proc.returncode == -9
    assert _snapshot(out) == before  # the complete previous run, untouched


def test_a_rerun_replaces_the_previous_run_only_when_complete(tmp_path) -> None:
    out = tmp_path / "run"
    run_scenario(load_scenario(SHORT), out, plots=False)
    (out / "extra.txt").write_text("an old file")
    run_scenario(load_scenario(SHORT), out, plots=False)
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "completed" and not (out / "extra.txt").exists()
    assert [p.name for p in tmp_path.iterdir() if ".partial-" in p.name or ".previous-" in p.name] == []


def test_replay_of_an_intact_run_is_identical(recorded, tmp_path) -> None:
    verdict = replay(recorded / "run.json", tmp_path / "replay")
    assert verdict.identical, verdict.differences


@pytest.mark.parametrize("tamper", ["number", "text_only", "rows", "missing", "status"])
def test_replay_says_no_to_any_tampering(recorded, tmp_path, tamper) -> None:
    run = tmp_path / "run"
    run.mkdir()
    for name in ("results.csv", "run.json"):
        (run / name).write_bytes((recorded / name).read_bytes())
    csv, record = run / "results.csv", json.loads((run / "run.json").read_text())
    lines = csv.read_text().splitlines(keepends=True)
    if tamper == "number":
        lines[5] = lines[5].replace("1", "2", 1)
    if tamper == "text_only":  # the same numbers written differently
        lines[5] = lines[5].replace(",", ", ", 1)
    if tamper == "rows":
        del lines[-1]
    if tamper != "status":
        csv.write_text("".join(lines))
    if tamper == "missing":
        csv.unlink()
    if tamper == "status":
        record["status"] = "failed"
        (run / "run.json").write_text(json.dumps(record))
    verdict = replay(run / "run.json", tmp_path / "replay")
    assert not verdict.identical and verdict.differences


def test_replay_never_writes_into_the_run_it_checks(recorded) -> None:
    before = _snapshot(recorded)
    with pytest.raises(ReplayError, match="own directory"):
        replay(recorded / "run.json", recorded)
    assert _snapshot(recorded) == before


@pytest.mark.parametrize("content", ["", "{", "[1, 2]", '{"scenario": 1}', "\xff\xfe"])
def test_replay_of_a_broken_run_json_is_refused(tmp_path, content) -> None:
    path = tmp_path / "run.json"
    path.write_bytes(content.encode("latin-1"))
    with pytest.raises(ReplayError, match="run.json"):
        replay(path, tmp_path / "out")
