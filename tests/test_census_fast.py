"""The census's cost: what was cut beside the stepping gives the same numbers, bit for bit.

- A census row's metrics (:mod:`cdpr_cosim.studies.census_metrics`) against ``summarize`` and the hold
  window's sway, key by key, over completed, failed and diverged runs, and over synthetic tables built to
  hit the shortcuts' edges (nan and inf samples, tensions exactly at and just beside the limits, signed zeros).
- The noise drawn straight into its output against ``Generator.normal`` held over each sample.
- ``Results.gather`` against the columns one by one.
- The stepping's CPU time is a CPU time (never more than the wall time of the same loop).
- The forkserver preload: a local worker starts with the census runner imported, not importing it itself.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cosim.noise import NoiseSpec, generate
from cdpr_cosim.cosim.recorder import Results, RunInfo
from cdpr_cosim.runs.metrics import diverged_row, summarize
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.studies.census_metrics import COLUMNS, SUMMARY_KEYS, census_metrics, plain
from cdpr_cosim.studies.census_runner import CensusSession, final_window_sway_deg

ROOT = Path(__file__).resolve().parent.parent
PAPER_NOISE = ROOT / "scenarios" / "paper_noise.toml"


def _short(directory: Path, power: float, extra: str = "") -> Path:
    """paper_noise.toml with a 2 s move and a 1 s hold, noise ``power``: some runs fail, some tumble."""
    text = (PAPER_NOISE.read_text().replace("stop_time = 20.0", "stop_time = 3.0")
            .replace("duration = 10.0", "duration = 2.0").replace("power = 0.001", f"power = {power}")) + extra
    path = directory / f"short_{power}_{len(extra)}.toml"
    path.write_text(text)
    return path


def _reference(results: Results, sc, window: float) -> dict:
    summary = summarize(results, sc)
    out = {key: summary[key] for key in SUMMARY_KEYS}
    out["sway_final_window_deg"] = final_window_sway_deg(results, window)
    return out


def _bits(row: dict) -> dict:
    return {k: repr(v) for k, v in row.items()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple:
    """Runs of two noise levels: completed, failed (a [limits] monitor at 5 deg of tilt), and failed after
    their rows diverged (tilt past 90 deg)."""
    directory = tmp_path_factory.mktemp("fast")
    out = []
    for power, extra in ((0.01, ""), (0.05, ""), (0.01, "\n[limits]\ntilt_max_deg = 5.0\n")):
        sc = load_scenario(_short(directory, power, extra))
        session = CensusSession(sc)
        try:
            out += [(sc, session.run(seed)) for seed in range(8)]
        finally:
            session.close()
    return out


def test_census_metrics_are_summarize_bit_for_bit(runs):
    kinds = set()
    for sc, results in runs:
        assert plain(results)
        for window in (0.5, 5.0):
            assert _bits(census_metrics(results, sc, window)) == _bits(_reference(results, sc, window))
        kinds.add("diverged" if results.status == "failed" and diverged_row(results) is not None else results.status)
    assert kinds == {"completed", "failed", "diverged"}, kinds  # every path was taken


def test_the_stepping_cpu_time_is_at_most_its_wall_time(runs):
    for _, results in runs:
        info = results.info
        assert 0.0 < info.cpu_time <= info.wall_time + 1e-3


def _synthetic(sc, runs, rng: np.random.Generator, status: str) -> Results:
    """A results table with the plain columns of a real run, their values edited to the shortcuts' edges."""
    base = next(r for _, r in runs if r.status == "completed")
    columns = list(COLUMNS) + ["controller.saturated", "controller.condition_number"]
    data = base.stack(columns).copy()
    n = len(base.time)
    tension = [columns.index(f"controller.tension[{i}]") for i in range(1, 5)]
    applied = [columns.index(f"plant.tension[{i}]") for i in range(1, 5)]
    tol = 1e-9
    for j in tension + applied:  # at a limit, within and just beyond the tolerance, signed zeros
        rows = rng.choice(n, 40, replace=False)
        data[rows, j] = rng.choice([sc.tension_min, sc.tension_max, sc.tension_min + tol, sc.tension_max - tol,
                                    sc.tension_min - 2 * tol, np.nextafter(sc.tension_min + tol, 2.0), 0.0, -0.0],
                                   40)
    for j in range(len(columns) - 2):  # nan samples anywhere, an inf in a failed run's angles
        data[rng.choice(n, 5, replace=False), j] = np.nan
    if status == "failed":
        data[n // 2, columns.index("plant.beta")] = np.inf
    info = RunInfo(sources=dict(base.info.sources))
    return Results(base.time.copy(), columns, data, status=status, failure_time=base.time[-1] if status == "failed"
                   else None, info=info)


@pytest.mark.parametrize("status", ["completed", "failed"])
def test_census_metrics_at_the_edges_of_their_shortcuts(runs, status):
    sc = runs[0][0]
    rng = np.random.default_rng(30)
    for _ in range(5):
        results = _synthetic(sc, runs, rng, status)
        assert plain(results)
        assert _bits(census_metrics(results, sc, 0.5)) == _bits(_reference(results, sc, 0.5))


def test_a_run_of_another_shape_takes_summarize_itself(runs):
    sc, base = next((sc, r) for sc, r in runs if r.status == "completed")
    columns = [c for c in base.columns if c != "plant.gamma"]
    results = Results(base.time, columns, base.stack(columns), info=base.info)
    assert not plain(results)
    assert _bits(census_metrics(results, sc, 0.5)) == _bits(_reference(results, sc, 0.5))


def _normal_held(spec: NoiseSpec, step: float, n_steps: int, stream: int) -> np.ndarray:
    """The noise as it was drawn before: Generator.normal(0, sigma) per channel, each sample held m steps."""
    m = round(spec.sample_time / step)
    children = np.random.SeedSequence([spec.seed, stream]).spawn(len(spec.targets))
    out = np.empty((n_steps, len(spec.targets)))
    for j, child in enumerate(children):
        held = np.random.default_rng(child).normal(0.0, spec.sigma, -(-n_steps // m))
        out[:, j] = held[np.arange(n_steps) // m]
    return out


@pytest.mark.parametrize("power, sample_time, step, n_steps", [
    (0.001, 0.001, 0.001, 20001), (0.5, 0.004, 0.001, 1003), (3e-7, 0.002, 0.002, 77), (0.0, 0.001, 0.001, 10)])
def test_the_noise_is_generator_normal_held_bit_for_bit(power, sample_time, step, n_steps):
    for seed in (0, 1, 12345, 2**62):
        spec = NoiseSpec(tuple(("plant", f"tension[{i}]") for i in range(1, 1 + seed % 5 + 1)), power, sample_time,
                         seed)
        for stream in (0, 2):
            new, old = generate(spec, step, n_steps, stream), _normal_held(spec, step, n_steps, stream)
            assert new.shape == old.shape
            assert np.array_equal(np.ascontiguousarray(new).view(np.int64), old.view(np.int64))


def test_gather_is_the_columns_one_by_one(runs):
    for _, results in runs[:3]:
        columns = [c for c in results.columns[::-1] if c != "controller.singular"]  # every kind, in any order
        table = results.gather(columns)
        assert table.shape == (len(columns), len(results.time)) and table.flags.c_contiguous
        for row, column in zip(table, columns, strict=True):
            assert np.array_equal(row.view(np.int64), np.asarray(results[column], dtype=float).view(np.int64))
        assembled = Results(results.time, list(results.columns), results.data)
        assert np.array_equal(assembled.gather(columns).view(np.int64), table.view(np.int64))
    with pytest.raises(KeyError, match="no recorded column 'plant.nothing'"):
        runs[0][1].gather(["plant.x", "plant.nothing"])


_WORKER_CPU = """
import resource, sys
from cdpr_cosim.studies.executors import LocalExecutor, preload_workers
if sys.argv[1] == "preload":
    preload_workers(("cdpr_cosim.studies.census_runner",))
executor = LocalExecutor(1)
executor.submit(resource.getrusage, resource.RUSAGE_SELF)
_, usage, error = executor.next_done()
executor.close()
print(usage.ru_utime + usage.ru_stime)
"""


def test_a_local_worker_starts_with_the_preloaded_modules():
    """With preload_workers the forkserver imports the census runner (NumPy, the package) once and a
    worker is a fork of it: the CPU a worker has spent by its first job is a fraction of a worker's that
    imports them itself (its initializer's module pulls in the package)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cpu = {}
    for mode in ("preload", "plain"):
        out = subprocess.run([sys.executable, "-c", _WORKER_CPU, mode], capture_output=True, text=True, env=env,
                             timeout=120, check=True)
        cpu[mode] = float(out.stdout.strip().splitlines()[-1])
    assert cpu["preload"] < 0.5 * cpu["plain"], cpu


def test_the_census_rows_equal_fresh_runs_with_the_new_metrics(tmp_path):
    """A census row (restored FMU states, reseeded plan, census_metrics) against summarize of a fresh run."""
    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import with_overrides

    sc = load_scenario(_short(tmp_path, 0.05))
    session = CensusSession(sc)
    try:
        for seed in (4, 1):
            row = census_metrics(session.run(seed), sc, 0.5)
            fresh = simulate(with_overrides(sc, seed=seed))
            assert _bits(row) == _bits(_reference(fresh, dataclasses.replace(sc, seed=seed), 0.5))
    finally:
        session.close()


def test_finite_rows_is_isfinite_all_of_each_row():
    """recorder.finite_rows (the rows of the non-finite values marked) against np.isfinite(...).all(axis=1)."""
    from cdpr_cosim.cosim.recorder import finite_rows

    rng = np.random.default_rng(7)
    for n, m in ((0, 3), (5, 0), (1, 1), (200, 33), (31, 4)):
        table = rng.standard_normal((n, m))
        if table.size:
            for value in (np.nan, np.inf, -np.inf):
                table.flat[rng.choice(table.size, max(1, table.size // 50), replace=False)] = value
        for t in (table, table[::2], table[:, ::-1]):  # C-contiguous, strided, reversed columns
            assert np.array_equal(finite_rows(t), np.isfinite(t).all(axis=1))


def test_runs_that_reuse_their_buffers_are_fresh_runs(tmp_path):
    """run_chunk's runs reuse one recorder and engine (stale rows of a longer run beneath a shorter one): every
    row equals that of a run with new buffers, and the reused run's results are those of a fresh one."""
    from cdpr_cosim.studies.census_runner import CensusCriteria, CensusJob, census_row, drop_sessions, run_chunk

    sc = load_scenario(_short(tmp_path, 0.2))
    seeds = (6, 7, 8, 9, 10)  # seed 8 fails before the end, between runs that complete
    try:
        rows = run_chunk(CensusJob(0, sc, seeds, CensusCriteria()))
    finally:
        drop_sessions()
    session = CensusSession(sc)
    try:
        statuses = set()
        for seed, row in zip(seeds, rows, strict=True):
            fresh = session.run(seed)
            statuses.add(fresh.status)
            expected = census_row(fresh, sc, CensusCriteria())
            assert _bits({k: row[k] for k in expected}) == _bits(expected), seed
        assert statuses == {"completed", "failed"}  # both kinds, one after the other
        reused = [session.run(seed, reuse=True) for seed in (0, 0)][1]
        fresh = session.run(0)
        assert np.array_equal(reused.data.view(np.int64), fresh.data.view(np.int64))
    finally:
        session.close()
