"""What a census does beside the stepping, cut down without changing a row (issue 30's census part).

- The workers get the start equilibrium from the parent (``CensusJob.start``) and import no SciPy: a local
  worker's rows equal the per-run ``simulate()`` path's metrics of the same seeds, bit for bit.
- A census's rows equal ``simulate()`` of each seed whether the noise comes from the normals kernel or from
  NumPy's Generator (the kernel switched off in the worker).
- The one-pass scan of a row's metrics (:mod:`cdpr_cosim.studies.census_scan`) against their NumPy path and
  ``summarize``, bit for bit, over real runs edited to its edges (nan and inf samples, tensions at the limits,
  signed zeros).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.runs.metrics import summarize
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, with_overrides
from cdpr_cosim.studies import census_runner
from cdpr_cosim.studies.census import WORKER_MODULES, prepared_scenario
from cdpr_cosim.studies.census_metrics import COLUMNS, CONDITION, SUMMARY_KEYS, census_metrics
from cdpr_cosim.studies.census_runner import CENSUS_NAMES, CensusCriteria, CensusJob, CensusSession
from cdpr_cosim.studies.executors import LocalExecutor, preload_workers
from cdpr_cosim.system.robot_loop import start_equilibrium

ROOT = Path(__file__).resolve().parent.parent
PAPER_NOISE = ROOT / "scenarios" / "paper_noise.toml"


def _short(directory: Path) -> Path:
    """paper_noise.toml with a 2 s move and a 1 s hold and stronger noise: some seeds fail, some complete."""
    text = (PAPER_NOISE.read_text().replace("stop_time = 20.0", "stop_time = 3.0")
            .replace("duration = 10.0", "duration = 2.0").replace("power = 0.001", "power = 0.2"))
    path = directory / "short.toml"
    path.write_text(text)
    return path


def worker_probe(job: CensusJob) -> tuple[list[dict], list[str]]:
    """In a worker: the job's rows and the SciPy modules imported by then."""
    import sys

    rows = census_runner.run_chunk(job)
    return rows, sorted(m for m in sys.modules if m == "scipy" or m.startswith("scipy."))


def worker_probe_numpy_noise(job: CensusJob) -> list[dict]:
    """In a worker: the job's rows with the noise drawn by NumPy's Generator (the kernel switched off)."""
    from cdpr_cosim.cosim import normals
    from cdpr_cosim.studies.census_runner import drop_sessions

    drop_sessions()
    normals.USE_KERNEL = False
    try:
        return census_runner.run_chunk(job)
    finally:
        normals.USE_KERNEL = True
        drop_sessions()


def _expected(sc, seed: int, criteria: CensusCriteria) -> dict:
    """The row's numbers from the per-run path: simulate() of the scenario with that seed, then summarize."""
    run_sc = with_overrides(sc, seed=seed)
    results = simulate(run_sc)
    summary = summarize(results, dataclasses.replace(sc, seed=seed))
    row = {CENSUS_NAMES.get(k, k): summary[k] for k in SUMMARY_KEYS}
    row["sway_final_window_deg"] = census_runner.final_window_sway_deg(results, criteria.sway_window_s)
    return row


def _bits(row: dict, keys) -> dict:  # noqa: ANN001
    return {k: repr(row[k]) for k in keys}


@pytest.fixture(scope="module")
def census_job(tmp_path_factory) -> tuple:
    sc = dataclasses.replace(load_scenario(_short(tmp_path_factory.mktemp("overhead"))), real_time_factor=None)
    sc, built, _ = prepared_scenario(sc)
    criteria = CensusCriteria(sway_window_s=0.5)
    return sc, CensusJob(0, sc, (6, 7, 8, 9), criteria, built, start_equilibrium(sc))


def _in_a_worker(job: CensusJob, *probes) -> list:  # noqa: ANN002
    """What each probe returns for the job, run one after the other in one local census worker."""
    preload_workers(WORKER_MODULES)
    executor = LocalExecutor(1)
    answers = []
    try:
        for probe in probes:
            executor.submit(probe, job)
            _, value, error = executor.next_done()
            assert error is None
            answers.append(value)
    finally:
        executor.close()
    return answers


def test_a_worker_handed_the_start_imports_no_scipy_and_gives_the_per_run_rows(census_job):
    sc, job = census_job
    [(rows, scipy_modules)] = _in_a_worker(job, worker_probe)
    assert scipy_modules == []
    statuses = set()
    for seed, row in zip(job.seeds, rows, strict=True):
        expected = _expected(sc, seed, job.criteria)
        assert _bits(row, expected) == _bits(expected, expected), seed
        statuses.add(row["status"])
    assert statuses == {"completed", "failed"}  # both kinds of row are compared


def test_the_rows_are_the_same_with_numpys_noise(census_job):
    _, job = census_job
    (kernel_rows, _), numpy_rows = _in_a_worker(job, worker_probe, worker_probe_numpy_noise)
    keys = [k for k in kernel_rows[0] if not k.startswith("stepping")]
    assert [_bits(r, keys) for r in kernel_rows] == [_bits(r, keys) for r in numpy_rows]


def _edited(results, rng: np.random.Generator, sc, zeros: bool) -> None:
    """The recorded rows of ``results`` edited in place to the scan's edges: tensions at a limit, within and just
    beyond the tolerance; nan samples in every metric column and in the noise; an inf in an unused column;
    with ``zeros``, signed zeros among the tensions (an extreme that is a zero: NumPy's path decides)."""
    real, noise, where, _ = results.recorded_rows()
    n = len(results.time)
    tol = 1e-9
    edges = [sc.tension_min, sc.tension_max, sc.tension_min + tol, sc.tension_max - tol, sc.tension_min - 2 * tol,
             np.nextafter(sc.tension_min + tol, 2.0)] + ([0.0, -0.0] if zeros else [])
    for i in range(1, 5):
        for name in (f"controller.tension[{i}]", f"plant.tension[{i}]"):
            rows = rng.choice(n, 40, replace=False)
            real[rows, where[name][0]] = rng.choice(edges, 40)
            if where[name][1] >= 0:
                noise[rows, where[name][1]] = 0.0
    for name in (*COLUMNS, CONDITION):
        src, nz = where[name]
        real[rng.choice(n, 3, replace=False), src] = np.nan
        if nz >= 0:
            noise[rng.choice(n, 2, replace=False), nz] = np.nan
    unused = next(j for j in range(real.shape[1]) if j not in {where[c][0] for c in (*COLUMNS, CONDITION)})
    real[rng.integers(n // 2, n), unused] = np.inf


@pytest.mark.parametrize("zeros", [False, True])
def test_the_one_pass_scan_is_numpys_path_at_its_edges(tmp_path, zeros):
    """census_metrics with the scan kernel against its NumPy path and against summarize, bit for bit, over real
    runs (completed, failed, diverged) whose recorded rows were edited to the edges of the scan's shortcuts."""
    from cdpr_cosim.studies import census_scan

    if not census_scan.kernel_available():
        pytest.skip("no C compiler: no scan kernel")
    sc = load_scenario(_short(tmp_path))
    session = CensusSession(sc)
    rng = np.random.default_rng(31)
    kinds = set()
    try:
        for seed in (6, 7, 8):
            for status in ("completed", "failed"):
                results = session.run(seed)
                if status == "failed" and results.status == "completed":
                    results.status = "failed"  # its nan and inf rows now cut its metrics
                _edited(results, rng, sc, zeros)
                kinds.add(results.status)
                for window in (0.5, 5.0):
                    fast = census_metrics(results, sc, window)
                    census_scan.USE_KERNEL = False
                    try:
                        slow = census_metrics(results, sc, window)
                    finally:
                        census_scan.USE_KERNEL = True
                    reference = {k: summarize(results, sc)[k] for k in SUMMARY_KEYS}
                    reference["sway_final_window_deg"] = census_runner.final_window_sway_deg(results, window)
                    assert _bits(fast, fast) == _bits(slow, fast) == _bits(reference, fast), (seed, status)
    finally:
        session.close()
    assert kinds == {"completed", "failed"}


def test_the_scan_refuses_what_it_cannot_read():
    from cdpr_cosim.studies import census_scan

    if not census_scan.kernel_available():
        pytest.skip("no C compiler: no scan kernel")
    lib = census_scan._library()  # noqa: SLF001 - the C entry point itself
    real = np.zeros((4, 3))
    cols = np.zeros(2 * (len(COLUMNS) + 1), dtype=np.int64)
    cols[1::2] = -1  # every metric column in Real column 0, no noise
    par, err, at, out = np.zeros(4), np.zeros(4), np.zeros(4, dtype=np.uint8), np.zeros(len(census_scan.OUT))
    args = [real.ctypes.data, 4, 3, 3, None, 0, 0, cols.ctypes.data, par.ctypes.data, 0, 0, 0, err.ctypes.data,
            at.ctypes.data, out.ctypes.data]
    assert lib.cdpr_census_scan(*args) == 0
    cols[0] = 3  # a column beyond the row
    assert lib.cdpr_census_scan(*args) == -1
    cols[0], cols[1] = 0, 0  # a noise column without noise
    assert lib.cdpr_census_scan(*args) == -1
    cols[1] = -1
    assert lib.cdpr_census_scan(*[a if k != 1 else -1 for k, a in enumerate(args)]) == -1  # a negative row count
