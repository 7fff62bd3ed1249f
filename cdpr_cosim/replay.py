"""Replay of a recorded run: check the record first, rerun it elsewhere, and compare byte for byte.

A replay answers "does this directory hold what its run.json says, and does the same run give it again?".
Before anything runs, the recorded results.csv must exist, have the SHA-256 and the row count run.json gives,
and every recorded FMU must still be the same file; the replay is then written into another directory (never
the recorded run's own) and its results.csv must be the same bytes (a text-only edit counts as a difference),
with the same status and row count. Any difference is a NO, listed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from cdpr_cosim.cosim.component import file_sha256
from cdpr_cosim.run import RunOutcome, run_scenario, scenario_from_record
from cdpr_cosim.scenario import Scenario


class ReplayError(ValueError):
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


def _rows(path: Path) -> int:
    with open(path, "rb") as fh:
        return max(sum(1 for _ in fh) - 1, 0)


def load_record(run_json: Path) -> dict:
    """run.json as a dict; ReplayError (one line, naming the file) when it is not one of ours."""
    try:
        record = json.loads(Path(run_json).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReplayError(f"{run_json}: not a readable run.json ({exc})") from None
    if not isinstance(record, dict):
        raise ReplayError(f"{run_json}: not a run.json of cdpr-cosim (not a JSON object)")
    for key in ("ssp" if "ssp" in record else "scenario", "fmus", "status", "rows", "results_sha256"):
        if key not in record:
            raise ReplayError(f"{run_json}: not a run.json of cdpr-cosim (no '{key}')")
    return record


def recorded_differences(run_json: Path, record: dict) -> list[str]:
    """What is wrong with the recorded run itself: its results.csv missing, or not what run.json describes."""
    csv = Path(run_json).parent / "results.csv"
    if not csv.is_file():
        return [f"{csv}: missing (run.json describes a results.csv that is not there)"]
    problems = []
    if _sha256(csv) != record["results_sha256"]:
        problems.append(f"{csv}: its sha256 is not the one run.json records (changed after the run)")
    if _rows(csv) != record["rows"]:
        problems.append(f"{csv}: {_rows(csv)} rows, run.json records {record['rows']}")
    return problems


def replay(run_json: Path, out: Path | None = None, progress: bool = False) -> ReplayVerdict:
    """Replay ``run_json`` into ``out`` (default ``<run dir>/replay``) and compare (see the module docstring).

    Raises ReplayError for a record that cannot be replayed at all."""
    run_json = Path(run_json)
    record = load_record(run_json)
    if "ssp" in record:
        return _replay_ssp(run_json, record, out)
    try:
        sc = scenario_from_record(record)
    except (KeyError, TypeError, AttributeError) as exc:
        raise ReplayError(f"{run_json}: not a run.json of cdpr-cosim (bad entry {exc})") from None
    for inst, fmu in sc.fmus.items():
        if not fmu.is_file() or file_sha256(fmu) != record["fmus"][inst].get("sha256"):
            raise ReplayError(f"{run_json}: fmus.{inst}: the recorded FMU {fmu} is missing or has changed "
                              "(its sha256 differs), so the run cannot be replayed exactly")
    run_dir = run_json.parent.resolve()
    out = Path(out) if out is not None else run_json.parent / "replay"
    if out.resolve() == run_dir:
        raise ReplayError(f"--out {out}: that is the recorded run's own directory; a replay never writes over "
                          "the run it checks")
    verdict = ReplayVerdict(recorded_differences(run_json, record), scenario=sc)
    outcome = run_scenario(sc, out, progress=progress, plots=False)
    verdict.outcome = outcome
    new_csv = outcome.out_dir / "results.csv"
    if outcome.results.status != record["status"]:
        verdict.differences.append(f"status: {outcome.results.status}, recorded {record['status']}")
    if len(outcome.results.time) != record["rows"]:
        verdict.differences.append(f"rows: {len(outcome.results.time)}, recorded {record['rows']}")
    if _sha256(new_csv) != record["results_sha256"]:
        verdict.differences.append(f"{new_csv}: not the same bytes as the recorded results.csv (sha256 differs)")
    return verdict


def _out_dir(run_json: Path, out: Path | None) -> Path:
    out = Path(out) if out is not None else run_json.parent / "replay"
    if out.resolve() == run_json.parent.resolve():
        raise ReplayError(f"--out {out}: that is the recorded run's own directory; a replay never writes over "
                          "the run it checks")
    return out


def _replay_ssp(run_json: Path, record: dict, out: Path | None) -> ReplayVerdict:
    """The replay of an SSP run (cdpr_cosim.ssp_import): the same package (by SHA-256), the same settings."""
    from cdpr_cosim.ssp_import import run_ssp

    info = record["ssp"]
    ssp = Path(info["file"])
    if not ssp.is_file() or _sha256(ssp) != info["sha256"]:
        raise ReplayError(f"{run_json}: ssp: the recorded package {ssp} is missing or has changed (its sha256 "
                          "differs), so the run cannot be replayed exactly")
    out = _out_dir(run_json, out)
    verdict = ReplayVerdict(recorded_differences(run_json, record))
    s = info["settings"]
    outcome = run_ssp(ssp, out, s["stop_time"], s["step"], s["algorithm"], s["engine"])
    verdict.outcome = outcome  # type: ignore[assignment]
    if outcome.results.status != record["status"]:
        verdict.differences.append(f"status: {outcome.results.status}, recorded {record['status']}")
    if len(outcome.results.time) != record["rows"]:
        verdict.differences.append(f"rows: {len(outcome.results.time)}, recorded {record['rows']}")
    if _sha256(outcome.out_dir / "results.csv") != record["results_sha256"]:
        verdict.differences.append(f"{outcome.out_dir / 'results.csv'}: not the same bytes as the recorded "
                                   "results.csv (sha256 differs)")
    return verdict
