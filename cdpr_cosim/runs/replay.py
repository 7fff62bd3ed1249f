"""Replay of a recorded run: check the record first, rerun it elsewhere, and compare byte for byte.

A replay answers "does this directory hold what its run.json says, and does the same run give it again?".
Before anything runs, the recorded results file (results.csv, .mat or .parquet: :mod:`cdpr_cosim.runs.results_io`)
must exist, have the SHA-256 and the row count run.json gives, and every recorded FMU must still be the same
file; the replay is then written in the same format into another directory (never the recorded run's own). A
CSV must be the same bytes (a text-only edit counts as a difference); a MAT or Parquet file, whose container
carries a creation time, must hold the same columns and the same numbers bit for bit. Status and row count must
match. Any difference is a NO, listed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_cosim.analysis.step_cap import apply_stability_cap
from cdpr_cosim.cosim.component import file_sha256
from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.errors import UserError
from cdpr_cosim.runs.record import scenario_from_record
from cdpr_cosim.runs.results_io import ResultsFormatError, check_record, format_of, read_results, results_file
from cdpr_cosim.runs.run import RunOutcome, run_scenario
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError, expect_number, read_text_file, shown


class ReplayError(UserError, ValueError):
    """A run.json that cannot be replayed (unreadable, not ours, its FMUs gone, or an output path over it)."""


@dataclass
class ReplayVerdict:
    """``identical`` is True when nothing differs; ``differences`` says what did, one line each."""

    differences: list[str] = field(default_factory=list)
    outcome: RunOutcome | None = None
    scenario: Scenario | None = None

    @property
    def identical(self) -> bool:
        return not self.differences


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _same_numbers(a: Results, b: Results) -> bool:
    """The same columns, times and values, bit for bit (NaN payloads and signed zeros included)."""
    return a.columns == b.columns and a.data.shape == b.data.shape and \
        np.array_equal(np.asarray(a.time).view(np.uint64), np.asarray(b.time).view(np.uint64)) and \
        np.array_equal(np.ascontiguousarray(a.data).view(np.uint64), np.ascontiguousarray(b.data).view(np.uint64))


#: the type of each entry replay relies on
_RECORD_TYPES = {"scenario": dict, "ssp": dict, "fmus": dict, "status": str, "rows": int, "results_sha256": str}


def load_record(run_json: Path) -> dict:
    """run.json as a dict; ReplayError (one line, naming the file) when it is not one of ours: unreadable, not
    a regular UTF-8 file, not JSON (or nested beyond reason), or an entry missing or of the wrong type."""
    text = read_text_file(Path(run_json), "run.json", ReplayError)
    try:
        record = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ReplayError(f"{run_json}: not a readable run.json ({exc})") from None
    except ValueError as exc:  # an integer beyond Python's digit limit
        raise ReplayError(f"{run_json}: not a readable run.json ({' '.join(str(exc).split()[:8])} ...)") from None
    except RecursionError:
        raise ReplayError(f"{run_json}: not a readable run.json (nested too deeply)") from None
    if not isinstance(record, dict):
        raise ReplayError(f"{run_json}: not a run.json of cdpr-cosim (not a JSON object)")
    for key in ("ssp" if "ssp" in record else "scenario", "fmus", "status", "rows", "results_sha256"):
        if key not in record:
            raise ReplayError(f"{run_json}: not a run.json of cdpr-cosim (no '{key}')")
        if not isinstance(record[key], _RECORD_TYPES[key]) or isinstance(record[key], bool):
            raise ReplayError(f"{run_json}: {key}: expected a {_RECORD_TYPES[key].__name__}, got "
                              f"{shown(record[key])}")
    try:
        check_record(record, run_json)
    except ResultsFormatError as exc:
        raise ReplayError(str(exc)) from None
    return record


def recorded_differences(run_json: Path, record: dict) -> tuple[list[str], Results | None]:
    """What is wrong with the recorded run itself (its results file missing, unreadable, or not what run.json
    describes), and its results when they could be read."""
    path = results_file(record, Path(run_json).parent)
    if not path.is_file():
        return [f"{path}: missing (run.json describes a results file that is not there)"], None
    problems = []
    if _sha256(path) != record["results_sha256"]:
        problems.append(f"{path}: its sha256 is not the one run.json records (changed after the run)")
    try:
        recorded = read_results(path)
    except ResultsFormatError as exc:
        return problems + [str(exc)], None
    if len(recorded.time) != record["rows"]:
        problems.append(f"{path}: {len(recorded.time)} rows, run.json records {record['rows']}")
    return problems, recorded


def replay(run_json: Path, out: Path | None = None, progress: bool = False) -> ReplayVerdict:
    """Replay ``run_json`` into ``out`` (default ``<run dir>/replay``) and compare (see the module docstring).

    Raises ReplayError for a record that cannot be replayed at all."""
    run_json = Path(run_json)
    record = load_record(run_json)
    if "ssp" in record:
        return _replay_ssp(run_json, record, out)
    robot = record.get("robot")
    if robot is not None:
        if not (isinstance(robot, dict) and isinstance(robot.get("file"), str)
                and isinstance(robot.get("sha256"), str)):
            raise ReplayError(f"{run_json}: robot: expected its file and sha256")
        if not Path(robot["file"]).is_file() or file_sha256(Path(robot["file"])) != robot["sha256"]:
            raise ReplayError(f"{run_json}: robot: the robot file {robot['file']} is missing or has changed since the "
                              "run (its sha256 differs), so the run cannot be replayed exactly")
    try:
        sc = scenario_from_record(record, f"{run_json}: scenario.effective")
    except (KeyError, TypeError, AttributeError) as exc:
        raise ReplayError(f"{run_json}: not a run.json of cdpr-cosim (bad entry {shown(exc)})") from None
    for inst, fmu in sc.fmus.items():
        if not fmu.is_file() or file_sha256(fmu) != record["fmus"][inst].get("sha256"):
            raise ReplayError(f"{run_json}: fmus.{inst}: the recorded FMU {fmu} is missing or has changed "
                              "(its sha256 differs), so the run cannot be replayed exactly")
    run_dir = run_json.parent.resolve()
    out = Path(out) if out is not None else run_json.parent / "replay"
    if out.resolve() == run_dir:
        raise ReplayError(f"--out {out}: that is the recorded run's own directory; a replay never writes over "
                          "the run it checks")
    problems, recorded = recorded_differences(run_json, record)
    verdict = ReplayVerdict(problems, scenario=sc)
    original = results_file(record, run_json.parent)
    fmt = format_of(original)
    outcome = run_scenario(apply_stability_cap(sc), out, progress=progress, plots=False, fmt=fmt)
    verdict.outcome = outcome
    new = outcome.files[0]
    if outcome.results.status != record["status"]:
        verdict.differences.append(f"status: {outcome.results.status}, recorded {record['status']}")
    if len(outcome.results.time) != record["rows"]:
        verdict.differences.append(f"rows: {len(outcome.results.time)}, recorded {record['rows']}")
    if record.get("events", []) != outcome.results.info.events:
        verdict.differences.append(f"events: {outcome.results.info.events}, recorded {record.get('events', [])}")
    if fmt == "csv":
        if _sha256(new) != record["results_sha256"]:
            verdict.differences.append(f"{new}: not the same bytes as the recorded {original.name} (sha256 differs)")
    elif recorded is not None and not _same_numbers(recorded, read_results(new)):
        verdict.differences.append(f"{new}: not the same numbers as the recorded {original.name}")
    return verdict


def _out_dir(run_json: Path, out: Path | None) -> Path:
    out = Path(out) if out is not None else run_json.parent / "replay"
    if out.resolve() == run_json.parent.resolve():
        raise ReplayError(f"--out {out}: that is the recorded run's own directory; a replay never writes over "
                          "the run it checks")
    return out


def _replay_ssp(run_json: Path, record: dict, out: Path | None) -> ReplayVerdict:
    """The replay of an SSP run (cdpr_cosim.ssp.read): the same package (by SHA-256), the same settings."""
    from cdpr_cosim.ssp.run import run_ssp

    info = record["ssp"]
    s = info.get("settings")
    if not (isinstance(info.get("file"), str) and isinstance(info.get("sha256"), str) and isinstance(s, dict)
            and all(isinstance(s.get(k), str) for k in ("algorithm", "engine"))):
        raise ReplayError(f"{run_json}: ssp: expected file, sha256 and settings (stop_time, step, algorithm, "
                          f"engine), got {shown(info)}")
    try:
        stop_time = expect_number(s.get("stop_time"), f"{run_json}: ssp.settings.stop_time")
        step = expect_number(s.get("step"), f"{run_json}: ssp.settings.step", positive=True)
    except ScenarioError as exc:
        raise ReplayError(str(exc)) from None
    ssp = Path(info["file"])
    if not ssp.is_file() or _sha256(ssp) != info["sha256"]:
        raise ReplayError(f"{run_json}: ssp: the recorded package {ssp} is missing or has changed (its sha256 "
                          "differs), so the run cannot be replayed exactly")
    out = _out_dir(run_json, out)
    verdict = ReplayVerdict(recorded_differences(run_json, record)[0])
    extras = {k: s[k] for k in ("component_steps", "extrapolation", "real_time_factor") if k in s}
    outcome = run_ssp(ssp, out, stop_time, step, s["algorithm"], s["engine"], extras)
    verdict.outcome = outcome  # type: ignore[assignment]
    if outcome.results.status != record["status"]:
        verdict.differences.append(f"status: {outcome.results.status}, recorded {record['status']}")
    if len(outcome.results.time) != record["rows"]:
        verdict.differences.append(f"rows: {len(outcome.results.time)}, recorded {record['rows']}")
    if _sha256(outcome.out_dir / "results.csv") != record["results_sha256"]:
        verdict.differences.append(f"{outcome.out_dir / 'results.csv'}: not the same bytes as the recorded "
                                   "results.csv (sha256 differs)")
    return verdict
