"""Fuzzing every scenario key: nothing a scenario or an edited run.json gives may crash or
corrupt either engine.

Every key of the base scenarios of tests/fuzz_cases.py is set to integers near 2**31, 2**63 and 2**64, huge,
tiny and subnormal floats, NaN, infinities, booleans, strings, nested tables and lists. Each mutation must be
refused by parse_scenario with a one-line message naming the file and the key, or accepted within the
documented bounds (docs/scenarios.md). The default suite checks that for every mutation, runs the integer
keys that reach C (record_every, the seeds) through ``cdpr-cosim run`` and ``replay`` in both engines, and a
hypothesis property draws further values; ``-m slow`` runs every accepted mutation in both engines and
replays every mutation of an edited run.json.
"""

from __future__ import annotations

import json
import math
import random
import subprocess
import sys
from pathlib import Path

import pytest
from fuzz_cases import BIG, NASTY, classify, key_name, key_paths, mutate, prepare_parent, run_in_child, write_toml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parent.parent
ENGINES = ("native", "python")
#: the integers that reach the native loop (record_every, a C long) or the noise generators (the seeds)
C_INTEGERS = [("quintic", ("run", "record_every")), ("quintic", ("run", "seed")), ("quintic", ("noise", 0, "seed"))]
NEAR = [2**31 - 1, 2**31, 2**63 - 1, 2**63, 2**64 - 1, 2**64, 2**64 + 1]


def _cases() -> list[tuple[str, tuple, object]]:
    return [(base, path, value) for base, path in key_paths() for value in NASTY]


def test_every_key_with_every_nasty_value_is_refused_cleanly_or_accepted_within_bounds() -> None:
    outcomes: dict[str, list] = {}
    for base, path, value in _cases():
        kind, detail = classify(base, path, value)
        outcomes.setdefault(kind, []).append((base, key_name(path), value, detail))
    assert set(outcomes) <= {"refused", "accepted"}, {k: v[:5] for k, v in outcomes.items()
                                                      if k not in ("refused", "accepted")}
    assert len(outcomes["refused"]) > 5000 and len(outcomes["accepted"]) > 100


def _run(data: dict, tmp: Path, engine: str) -> tuple[int, str, Path]:
    data = json.loads(json.dumps(data))  # a copy
    data["run"]["engine"] = engine
    path = write_toml(data, tmp / f"{engine}.toml")
    out = tmp / f"out-{engine}"
    code, err = run_in_child(["run", str(path), "--out", str(out), "--quiet", "--no-plots", "--no-report"])
    return code, err, path


def _check_run(code: int, err: str, path: Path) -> None:
    assert code >= 0, f"killed by signal {-code}: {err}"
    assert "Traceback" not in err, err
    assert code in (0, 2, 3, 4), (code, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"cdpr-cosim: error: {path}: "), err


@pytest.fixture(scope="module")
def parent() -> None:
    prepare_parent()


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize(("base", "path"), C_INTEGERS, ids=[key_name(p) for _, p in C_INTEGERS])
def test_integers_that_reach_c_never_crash_an_engine(parent, tmp_path: Path, engine: str, base: str,
                                                     path: tuple) -> None:
    """On the main of be58caf ``record_every = 2**64 + 1`` killed the native engine (SIGSEGV, 2**64: SIGFPE)
    and the Python engine threw OverflowError."""
    for value in NEAR:
        d = tmp_path / str(value)
        d.mkdir()
        code, err, file = _run(mutate(base, path, value), d, engine)
        _check_run(code, err, file)
        if value > 2**63 - 1:
            assert code == 2 and f"{key_name(path)}: must be <=" in err, err


def _record(tmp: Path) -> Path:
    """A complete short run's run.json."""
    path = write_toml(mutate("quintic", ("run", "stop_time"), 0.01), tmp / "base.toml")
    code, err = run_in_child(["run", str(path), "--out", str(tmp / "run"), "--quiet", "--no-plots", "--no-report"])
    assert code == 0, err
    return tmp / "run" / "run.json"


def _replay_mutated(run_json: Path, path: tuple, value: object, tmp: Path) -> tuple[int, str, Path]:
    record = json.loads(run_json.read_text())
    node = record["scenario"]["effective"]
    for p in path[:-1]:  # a key the canonical form leaves out is added
        node = node.setdefault(p, {}) if isinstance(node, dict) else node[min(p, len(node) - 1)]
    if isinstance(node, list):
        node[min(path[-1], len(node) - 1)] = value
    else:
        node[path[-1]] = value
    edited = tmp / "run.json"
    text = json.dumps(record, allow_nan=True)
    edited.write_text(text)
    # the recorded results next to it, so that the record itself is whole
    (tmp / "results.csv").write_bytes((run_json.parent / "results.csv").read_bytes())
    code, err = run_in_child(["replay", str(edited), "--out", str(tmp / "replay"), "--quiet"])
    return code, err, edited


def _check_replay(code: int, err: str, run_json: Path) -> None:
    assert code >= 0, f"killed by signal {-code}: {err}"
    assert "Traceback" not in err, err
    assert code in (0, 1, 2, 3, 4), (code, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"cdpr-cosim: error: {run_json}: "), err


def test_an_edited_run_json_with_c_integers_is_refused_at_replay(parent, tmp_path: Path) -> None:
    """On the main of be58caf a run.json edited to ``record_every = 2**64 + 1`` aborted replay with heap
    corruption."""
    run_json = _record(tmp_path)
    for _base, path in C_INTEGERS:
        for value in (2**64 + 1, 2**64, 2**63, BIG):
            d = tmp_path / f"{key_name(path)}-{value % 1000}"
            d.mkdir()
            code, err, edited = _replay_mutated(run_json, path, value, d)
            _check_replay(code, err, edited)
            assert code == 2 and f"{edited}: scenario.effective: {key_name(path)}" in err, err


def test_record_every_through_the_command_line_in_a_fresh_process(tmp_path: Path) -> None:
    """The issue's own example, as a user runs it (a fresh interpreter, the native engine)."""
    path = tmp_path / "s.toml"
    path.write_text("[run]\nstop_time = 0.1\nengine = 'native'\nrecord_every = 18446744073709551617\n")
    proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "run", str(path), "--out", str(tmp_path / "o"),
                           "--quiet", "--no-plots"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 2, proc
    assert proc.stderr.strip() == (f"cdpr-cosim: error: {path}: run.record_every: must be <= 10000000, got "
                                   "18446744073709551617")


# ------------------------------------------------------------------------------------------- hypothesis

def _near(b: int) -> st.SearchStrategy:
    return st.integers(b - 4, b + 4) | st.integers(-b - 4, -b + 4)


NASTY_VALUES = st.one_of(
    _near(2**31), _near(2**63), _near(2**64), st.integers(),
    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), st.booleans(), st.text(max_size=8),
    st.recursive(st.integers() | st.floats() | st.text(max_size=3),
                 lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=3), inner, max_size=3),
                 max_leaves=8))
KEYS = key_paths()


def _property(i: int, value: object) -> None:
    base, path = KEYS[i % len(KEYS)]
    kind, detail = classify(base, path, value)
    assert kind in ("refused", "accepted"), (base, key_name(path), value, kind, detail)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(st.integers(0, 10**6), NASTY_VALUES)
def test_generated_values_for_any_key_are_refused_cleanly_or_within_bounds(i: int, value: object) -> None:
    _property(i, value)


@pytest.mark.slow
@settings(max_examples=20000, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(st.integers(0, 10**6), NASTY_VALUES)
def test_generated_values_for_any_key_many(i: int, value: object) -> None:
    _property(i, value)


# ------------------------------------------------------------------------------------- slow: run them all

def _accepted() -> list[tuple[str, tuple, object]]:
    return [(b, p, v) for b, p, v in _cases() if classify(b, p, v)[0] == "accepted"]


def test_a_sample_of_accepted_mutations_runs_in_both_engines(parent, tmp_path: Path) -> None:
    sample = random.Random(18).sample(_accepted(), 6)
    for n, (base, path, value) in enumerate(sample):
        for engine in ENGINES:
            d = tmp_path / f"{n}-{engine}"
            d.mkdir()
            _check_run(*_run(mutate(base, path, value), d, engine))


@pytest.mark.slow
def test_every_accepted_mutation_runs_in_both_engines(parent, tmp_path: Path) -> None:
    failures = []
    for n, (base, path, value) in enumerate(_accepted()):
        for engine in ENGINES:
            d = tmp_path / f"{n}-{engine}"
            d.mkdir()
            code, err, file = _run(mutate(base, path, value), d, engine)
            try:
                _check_run(code, err, file)
            except AssertionError as exc:
                failures.append((base, key_name(path), value, engine, str(exc)[:200]))
    assert not failures, failures[:10]


@pytest.mark.slow
def test_every_mutation_of_an_edited_run_json_replays_or_is_refused(parent, tmp_path: Path) -> None:
    run_json = _record(tmp_path)
    failures = []
    values = [v for v in NASTY if not (isinstance(v, float) and math.isnan(v))] + [math.nan]
    for n, (base, path) in enumerate(k for k in key_paths() if k[0] == "quintic"):
        for m, value in enumerate(values):
            d = tmp_path / f"{n}-{m}"
            d.mkdir()
            try:
                _check_replay(*_replay_mutated(run_json, path, value, d)[:2], d / "run.json")
            except AssertionError as exc:
                failures.append((base, key_name(path), value, str(exc)[:200]))
    assert not failures, failures[:10]
