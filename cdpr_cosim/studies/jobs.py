"""The jobs of a step-size sweep: one run of the scenario at one step, coupling order and seed, and its row.

A :class:`Job` is what a worker receives (picklable: the scenario and the FMU files to use); :func:`run_job`
runs it and returns a :class:`JobOutput` (its sweep.csv row and position track); it never raises for a run
that fails, so one bad run cannot stop a sweep.
"""

from __future__ import annotations

import copy
import hashlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.studies.metrics import run_metrics
from cdpr_cosim.studies.rows import COLUMNS
from cdpr_cosim.studies.study import Criteria


@dataclass(frozen=True)
class Job:
    """One run: the scenario with its step, coupling order and seed applied, and the FMU files to use.

    ``built`` maps the instances whose FMU the parent built to the FMU's name, so that a worker that does
    not see the file can build the same one; ``keep`` returns the full :class:`Results`.
    """

    phase: str
    algorithm: str
    seed: int
    step: float
    n_steps: int
    scenario: Scenario
    criteria: Criteria
    built: dict[str, str] = field(default_factory=dict)
    keep: bool = False

    @property
    def key(self) -> tuple[str, str, int, int]:
        return (self.phase, self.algorithm, self.seed, self.n_steps)

    @property
    def group(self) -> tuple[str, int]:
        return (self.algorithm, self.seed)

    @property
    def label(self) -> str:
        return f"{self.phase}_{self.algorithm}_n{self.n_steps}_seed{self.seed}"


@dataclass
class JobOutput:
    """What a worker sends back: the row, the position track (n, 3) for the deviation, and optionally the
    full results."""

    row: dict
    time: np.ndarray
    position: np.ndarray
    results: Results | None = None


def _fmus_digest(hashes: dict[str, str]) -> str:
    text = ",".join(f"{k}={hashes[k]}" for k in sorted(hashes))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _base_row(job: Job) -> dict:
    row = {c: math.nan for c in COLUMNS}
    row.update(phase=job.phase, algorithm=job.algorithm, seed=job.seed, step=job.step, n_steps=job.n_steps,
               fmus_sha256="", reason="")
    return row


def error_row(job: Job, reason: str) -> dict:
    """The row of a job that produced no results (a Python exception, a dead worker)."""
    row = _base_row(job)
    row.update(stable=False, status="error", reason=f"error: {reason}")
    return row


class _NoStop:
    """The stop flag of a run in a local worker: never set, installs no signal handler (a SIGTERM kills the
    worker, and the executor reruns the job: :mod:`cdpr_cosim.studies.executors`)."""

    stop = False
    signal_name = None


def run_job(job: Job) -> JobOutput:
    """Run one job (in a worker): simulate, compute its metrics; never raises for a failed run."""
    from cdpr_cosim.fmu.build import fmu_path
    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.studies.executors import in_worker

    t0 = time.perf_counter()
    sc = copy.copy(job.scenario)
    sc.fmus = dict(sc.fmus)
    for inst, name in job.built.items():
        if not Path(sc.fmus[inst]).is_file():  # a worker on another machine: build the same FMU there
            sc.fmus[inst] = fmu_path(name)
    try:
        results = simulate(sc, False, _NoStop()) if in_worker() else simulate(sc)
    except Exception as exc:  # noqa: BLE001 - a row, not a crash of the sweep
        return JobOutput(error_row(job, f"{type(exc).__name__}: {exc}"), np.empty(0), np.empty((0, 3)))
    row = _base_row(job)
    metrics = run_metrics(results, sc, job.criteria)
    metrics.pop("run_reason", None)
    row.update(metrics)
    row["fmus_sha256"] = _fmus_digest(results.info.fmu_sha256)
    row["wall_time_s"] = time.perf_counter() - t0
    if len(results.time) and all(c in results for c in ("plant.x", "plant.y", "plant.z")):
        position = results.stack(["plant.x", "plant.y", "plant.z"])
    else:
        position = np.empty((0, 3))
    return JobOutput(row, np.asarray(results.time, dtype=float).copy(), position, results if job.keep else None)
