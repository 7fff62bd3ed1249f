"""What a census does beside the stepping, cut down without changing a row (issue 30's census part).

- The workers get the start equilibrium from the parent (``CensusJob.start``) and import no SciPy: a local
  worker's rows equal the per-run ``simulate()`` path's metrics of the same seeds, bit for bit.
- A census's rows equal ``simulate()`` of each seed whether the noise comes from the normals kernel or from
  NumPy's Generator (the kernel switched off in the worker).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from cdpr_cosim.runs.metrics import summarize
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, with_overrides
from cdpr_cosim.studies.census import WORKER_MODULES, prepared_scenario
from cdpr_cosim.studies.census_metrics import SUMMARY_KEYS
from cdpr_cosim.studies.census_runner import CENSUS_NAMES, CensusCriteria, CensusJob, final_window_sway_deg, run_chunk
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

    rows = run_chunk(job)
    return rows, sorted(m for m in sys.modules if m == "scipy" or m.startswith("scipy."))


def worker_probe_numpy_noise(job: CensusJob) -> list[dict]:
    """In a worker: the job's rows with the noise drawn by NumPy's Generator (the kernel switched off)."""
    from cdpr_cosim.cosim import normals
    from cdpr_cosim.studies.census_runner import drop_sessions

    drop_sessions()
    normals.USE_KERNEL = False
    try:
        return run_chunk(job)
    finally:
        normals.USE_KERNEL = True
        drop_sessions()


def _expected(sc, seed: int, criteria: CensusCriteria) -> dict:
    """The row's numbers from the per-run path: simulate() of the scenario with that seed, then summarize."""
    run_sc = with_overrides(sc, seed=seed)
    results = simulate(run_sc)
    summary = summarize(results, dataclasses.replace(sc, seed=seed))
    row = {CENSUS_NAMES.get(k, k): summary[k] for k in SUMMARY_KEYS}
    row["sway_final_window_deg"] = final_window_sway_deg(results, criteria.sway_window_s)
    return row


def _bits(row: dict, keys) -> dict:  # noqa: ANN001
    return {k: repr(row[k]) for k in keys}


@pytest.fixture(scope="module")
def census_job(tmp_path_factory) -> tuple:
    sc = dataclasses.replace(load_scenario(_short(tmp_path_factory.mktemp("overhead"))), real_time_factor=None)
    sc, built, _ = prepared_scenario(sc)
    criteria = CensusCriteria(sway_window_s=0.5)
    return sc, CensusJob(0, sc, (6, 7, 8, 9), criteria, built, start_equilibrium(sc))


def test_a_worker_handed_the_start_imports_no_scipy_and_gives_the_per_run_rows(census_job):
    sc, job = census_job
    preload_workers(WORKER_MODULES)
    executor = LocalExecutor(1)
    try:
        executor.submit(worker_probe, job)
        _, (rows, scipy_modules), error = executor.next_done()
    finally:
        executor.close()
    assert error is None
    assert scipy_modules == []
    statuses = set()
    for seed, row in zip(job.seeds, rows, strict=True):
        expected = _expected(sc, seed, job.criteria)
        assert _bits(row, expected) == _bits(expected, expected), seed
        statuses.add(row["status"])
    assert statuses == {"completed", "failed"}  # both kinds of row are compared


def test_the_rows_are_the_same_with_numpys_noise(census_job):
    _, job = census_job
    preload_workers(WORKER_MODULES)
    executor = LocalExecutor(1)
    try:
        executor.submit(worker_probe, job)
        _, (kernel_rows, _), _ = executor.next_done()
        executor.submit(worker_probe_numpy_noise, job)
        _, numpy_rows, error = executor.next_done()
    finally:
        executor.close()
    assert error is None
    keys = [k for k in kernel_rows[0] if not k.startswith("stepping")]
    assert [_bits(r, keys) for r in kernel_rows] == [_bits(r, keys) for r in numpy_rows]
