"""Step-size sweeps: independent runs of one scenario over exchange steps, coupling orders and noise seeds,
their deviation from a reference solution, the fitted convergence order and the stability boundary.

:func:`run_sweep` does it all; the pieces are public so that tests and other studies can reuse them (the jobs
in :mod:`~cdpr_cosim.studies.jobs`, the rows in :mod:`~cdpr_cosim.studies.rows`, the fits and the bisection
in :mod:`~cdpr_cosim.studies.convergence`):

1. The FMUs are built (or found in the cache) once, here, and every job names those files, so workers
   never compile; a worker that cannot see them (another machine of a Dask cluster) builds its own.
2. The reference (``continuous``: :func:`~cdpr_cosim.model.closed_loop.simulate_continuous` on the sweep's
   finest grid, one job among the others) and the sweep runs go to an executor
   (:mod:`cdpr_cosim.studies.executors`). Each finished run becomes one row of ``sweep.csv``, rewritten
   atomically after every run, so whatever finished is on disk. A run that fails (an FMU error, a Python
   exception, a dead worker) is a row with its reason; it never stops the sweep.
3. The stability boundary of each coupling order (and seed): the largest step that stays stable
   (:func:`~cdpr_cosim.studies.metrics.classify`), bracketed by the sweep and refined by bisection on the
   integer number of steps n, H = T / n, so that every tried step divides the stop time T exactly (the
   horizon is never shortened). The bisection stops when the two steps are adjacent on that grid (or
   their relative distance is below ``boundary_tolerance``). It assumes one transition: a stable step above
   the smallest unstable one is reported as a note.
4. The linearized loop (:mod:`~cdpr_cosim.studies.linear`, in this process while the workers run): per
   distinct (step, coupling order), not per seed, the growth per second of a perturbation at the hold point
   (``predicted_growth_per_s``, NaN with ``predicted_growth_note`` where there is no fixed point), and per
   coupling order the asymptotic boundary, the largest step with spectral radius <= 1 (bisection on the
   linearization), reported beside the finite-horizon one of 3.
5. The convergence order: a least-squares line through log(max deviation from the reference) against
   log(step) over the stable runs in the asymptotic range
   (:func:`~cdpr_cosim.studies.convergence.fit_order`).
6. ``sweep.md``, ``study.json`` and the plots (:mod:`cdpr_cosim.studies.plots`).

Failures: a run that gives no result (a dead worker after its rerun, an exception) is an error row; a run
stopped from outside (status interrupted) is no result and is named in the notes. A SIGTERM to this process
is a Ctrl-C: the workers are killed and waited for, and sweep.csv keeps the runs finished so far. The
summaries of a previous sweep in the output directory (sweep.md, study.json, report.html, the plots) are
removed just before the first row of the new one is written, so that they never sit beside a sweep.csv they do
not describe (a sweep interrupted before its first row leaves the previous one whole).

Every number of a row except ``wall_time_s`` is deterministic: serial, local-parallel and Dask runs give
the same rows bit for bit (the runs are the same computations, only their order of completion differs,
and rows are sorted before they are written).
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_cosim.cosim.recorder import Results, atomic_write_text, write_csv
from cdpr_cosim.runs.output_dir import prepare_directory
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.studies.convergence import Bisection, admissible_n, fit_orders
from cdpr_cosim.studies.jobs import Job, JobOutput, error_row, run_job
from cdpr_cosim.studies.linear import LinearPredictions
from cdpr_cosim.studies.metrics import reference_deviation
from cdpr_cosim.studies.rows import PHASES, SweepResult, sort_rows, write_rows
from cdpr_cosim.studies.study import Study, StudyError
from cdpr_cosim.studies.variants import variant_scenario

__all__ = ["ReferenceSpec", "continuous_reference", "run_job", "run_sweep", "sweep_jobs"]


@dataclass(frozen=True)
class ReferenceSpec:
    """The continuous reference: the scenario and the output grid step [s]."""

    scenario: Scenario
    output_step: float
    rtol: float
    atol: float


def continuous_reference(spec: ReferenceSpec) -> tuple[np.ndarray, np.ndarray]:
    """(time (m,), position (m, 3)) of :func:`simulate_continuous` on the scenario (plant and controller
    geometry, start equilibrium, path, poles, limits as the co-simulation uses them)."""
    from cdpr_cosim.model.closed_loop import simulate_continuous
    from cdpr_cosim.system.robot_loop import controller_geometry, plant_geometry

    sc = spec.scenario
    poles = [sc.poles[q] for q in ("x", "y", "z", "gamma")]
    res = simulate_continuous(plant_geometry(sc), start=sc.start, end=sc.end, t_start=sc.t_start,
                              duration=sc.duration, stop_time=sc.stop_time, output_step=spec.output_step,
                              poles=poles, tension_min=sc.tension_min, tension_max=sc.tension_max,
                              max_condition_number=sc.max_condition_number,
                              controller_geometry=controller_geometry(sc), rtol=spec.rtol, atol=spec.atol)
    return res.time, res.state[:, :3].copy()


class _Sweep:
    """The state of one sweep while it runs (see :func:`run_sweep`)."""

    def __init__(self, study: Study, out_dir: Path | None, executor, progress: bool, keep_runs: bool) -> None:  # noqa: ANN001
        from cdpr_cosim.fmu.catalog import FMU_NAMES
        from cdpr_cosim.system.robot_loop import fmu_files, start_equilibrium

        self.study = study
        self.sc = study.scenario
        self.T = self.sc.stop_time
        self.sample_times = [e.sample_time for e in self.sc.noise]
        self.out_dir = out_dir
        self.executor = executor
        self.keep_runs = keep_runs
        start_equilibrium(self.sc)  # refuse an infeasible start before anything runs
        files = fmu_files(self.sc)  # builds every FMU once, here, so that workers hit the cache
        self.files = {inst: Path(p) for inst, p in files.items()}
        self.built = {inst: FMU_NAMES[inst] for inst in files if inst not in self.sc.fmus}
        self.seeds = [self.sc.seed if s is None else s for s in study.seeds]
        self.rows: dict[tuple, dict] = {}
        self.tracks: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self.reference: dict = {}
        self.ref_track: tuple[np.ndarray, np.ndarray] | None = None
        self.finest: dict[tuple[str, int], tuple] = {}
        self.tickets: dict[int, Any] = {}
        self.progress = progress
        self.bar = None  # made at the first submission, so that a refused study prints no bar
        self.linear = LinearPredictions(self.sc)  # the linearized loop's growth, per (step, coupling order)
        self.interrupted: list[str] = []  # labels of the runs stopped from outside
        self.stale_removed = False

    # ---- jobs
    def job(self, phase: str, algorithm: str, seed: int, n: int, keep: bool = False) -> Job:
        step = self._step(n)
        where = f"{self.study.source or '<study>'}: step {step:g} s, {algorithm}, seed {seed}"
        try:
            sc = variant_scenario(self.sc, step, seed, algorithm)
        except ScenarioError as exc:
            raise StudyError(f"{where}: {exc}") from None
        sc.fmus = dict(self.files)
        sc.name = f"{self.sc.name} H={step:g}s {algorithm} seed {seed}"
        return Job(phase, algorithm, seed, step, n, sc, self.study.criteria, dict(self.built),
                   keep or self.keep_runs)

    def _step(self, n: int) -> float:
        for h in self.study.steps:  # the study's own value where it has one
            if round(self.T / h) == n:
                return h
        return self.T / n

    def submit(self, what: Any, fn: Callable) -> None:
        self.tickets[self.executor.submit(fn, what)] = what
        if self.progress and self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=0, unit="run", desc=self.study.name, leave=False)
        if self.bar is not None:
            self.bar.total += 1
            self.bar.refresh()

    def collect(self) -> tuple[Any, Any]:
        """Wait for one job; record its row (or the reference); returns (what, output)."""
        ticket, value, error = self.executor.next_done()
        what = self.tickets.pop(ticket)
        if self.bar is not None:
            self.bar.update(1)
        if isinstance(what, ReferenceSpec):
            if error is not None:
                self.reference["error"] = f"{type(error).__name__}: {error}"
            else:
                self.ref_track = value
                self.reference["points"] = int(len(value[0]))
            self._deviations()
            self.write()
            return what, value
        if error is not None:
            value = JobOutput(error_row(what, f"{type(error).__name__}: {error}"), np.empty(0), np.empty((0, 3)))
        if what.phase == "plot":
            return what, value
        if value.row["status"] == "interrupted":  # stopped from outside (Ctrl-C, SIGTERM): not a result
            self.interrupted.append(what.label)
            return what, value
        self.rows[what.key] = value.row
        self.linear.fill(value.row)
        self.tracks[what.key] = (value.time, value.position)
        if value.results is not None and self.keep_runs and self.out_dir is not None:
            self._write_run(what, value)
        self._deviations()
        self.write()
        return what, value

    def _write_run(self, job: Job, out: JobOutput) -> None:
        d = Path(self.out_dir) / "runs" / job.label
        d.mkdir(parents=True, exist_ok=True)
        write_csv(out.results, d / "results.csv")
        atomic_write_text(d / "row.json", json.dumps(out.row, indent=2, default=str) + "\n")

    # ---- reference
    def _reference_for(self, key: tuple) -> tuple[np.ndarray, np.ndarray] | None:
        if self.study.reference == "continuous":
            return self.ref_track
        finest = self.finest.get((key[1], key[2]))
        if finest is None or finest not in self.tracks:
            return None
        row = self.rows[finest]
        if not row["stable"]:
            return None
        return self.tracks[finest]

    def _deviations(self) -> None:
        finest_keys = set(self.finest.values())
        for key in list(self.tracks):
            row = self.rows[key]
            ref = self._reference_for(key)
            if ref is None:
                if self._reference_hopeless(key):
                    del self.tracks[key]
                continue
            t, p = self.tracks[key]
            row["max_reference_deviation_m"] = reference_deviation(t, p, *ref) if len(t) else math.nan
            if key not in finest_keys:
                del self.tracks[key]

    def _reference_hopeless(self, key: tuple) -> bool:
        if self.study.reference == "continuous":
            return "error" in self.reference
        finest = self.finest.get((key[1], key[2]))
        return finest in self.rows and not self.rows[finest]["stable"]

    # ---- output
    def sorted_rows(self) -> list[dict]:
        return sort_rows(list(self.rows.values()), self.study.algorithms)

    def write(self) -> None:
        if self.out_dir is not None:
            if not self.stale_removed:  # the previous sweep stays whole until this one has a row to write
                _remove_stale_summaries(Path(self.out_dir))
                self.stale_removed = True
            write_rows(self.sorted_rows(), Path(self.out_dir) / "sweep.csv")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def sweep_jobs(study: Study) -> list[Job]:
    """The sweep's jobs (every coupling order, seed and step), validated, with the FMUs built once here."""
    state = _Sweep(study, None, None, False, False)
    return [state.job("sweep", alg, seed, round(study.stop_time / h))
            for alg in study.algorithms for seed in state.seeds for h in study.steps]


def run_sweep(study: Study, out_dir: Path | None = None, executor=None, progress: bool = False,  # noqa: ANN001
              boundary: bool | None = None, plots: bool | None = None, keep_runs: bool | None = None) -> SweepResult:
    """Run the study (see the module docstring) and, with ``out_dir``, write sweep.csv (as runs finish),
    sweep.md, study.json and the plots there.

    ``executor``: one of :mod:`cdpr_cosim.studies.executors` (default from the study: its ``scheduler``,
    else ``workers`` local processes); it is closed at the end only when made here. ``boundary``, ``plots``
    and ``keep_runs`` override the study's settings.
    """
    from cdpr_cosim.studies.executors import make_executor

    t_start = time.perf_counter()
    boundary = study.boundary if boundary is None else boundary
    plots = study.plots if plots is None else plots
    keep_runs = study.keep_runs if keep_runs is None else keep_runs
    if out_dir is not None:
        out_dir = prepare_directory(Path(out_dir))
    own = executor is None
    state = _Sweep(study, out_dir, None, progress, keep_runs)  # validates and builds before any worker starts
    jobs = [state.job("sweep", alg, seed, round(study.stop_time / h))
            for alg in study.algorithms for seed in state.seeds for h in study.steps]
    if own:
        executor = make_executor(study.default_workers(), study.scheduler)
    state.executor = executor
    timings: dict[str, float] = {}
    notes: list[str] = []
    previous_handler = _sigterm_as_interrupt()
    try:
        # the reference and the sweep runs, all at once
        h_ref = min(study.steps)
        if study.reference == "continuous":
            state.reference = {"kind": "continuous", "output_step": h_ref, "method": "DOP853",
                               "rtol": study.reference_rtol, "atol": study.reference_atol,
                               "how": "cdpr_cosim.model.closed_loop.simulate_continuous on the same scenario "
                                      "(control evaluated continuously inside the ODE right-hand side), "
                                      f"DOP853, rtol {study.reference_rtol:g}, atol {study.reference_atol:g}, "
                                      f"sampled every {h_ref:g} s (the finest step)"}
            state.submit(ReferenceSpec(study.scenario, h_ref, study.reference_rtol, study.reference_atol),
                         continuous_reference)
        else:
            state.reference = {"kind": "finest", "step": h_ref,
                               "how": f"the sweep's finest step H = {h_ref:g} s, of the same coupling order and "
                                      "seed (the fit models its own error: e = C (H^p - h^p))"}
        for job in jobs:
            if job.step == h_ref:
                state.finest[job.group] = job.key
        for job in jobs:
            state.submit(job, run_job)
        # while the workers run: the linearized loop's growth per (step, coupling order), its boundary
        state.linear.compute((job.step, job.algorithm) for job in jobs)
        asymptotic = [state.linear.boundary(alg, study.steps) for alg in study.algorithms] if boundary else []
        if boundary and study.along_path_points:
            for a in asymptotic:
                a["along_path"] = state.linear.along_path(a["algorithm"], study.steps, study.along_path_points)
        while executor.pending:
            state.collect()
        timings["sweep_s"] = time.perf_counter() - t_start

        # the stability boundary, by bisection on n, all groups at once
        t_b = time.perf_counter()
        boundaries = []
        if boundary:
            boundaries, notes = _boundaries(state)
        timings["boundary_s"] = time.perf_counter() - t_b

        for row in state.rows.values():  # any row whose (step, coupling order) is not known yet
            if not state.linear.fill(row):
                state.linear.get(row["step"], row["algorithm"])
                state.linear.fill(row)
        timings["linear_s"] = state.linear.seconds
        rows = state.sorted_rows()
        fits = fit_orders(study, rows, h_ref)

        # the runs to overlay: rerun with their full results (deterministic, so the same runs)
        t_p = time.perf_counter()
        trajectories: dict[str, Results] = {}
        if plots and out_dir is not None:
            labels = {executor.submit(run_job, job): label for label, job in _trajectory_jobs(state, boundaries)}
            if state.bar is not None:
                state.bar.total += len(labels)
            done: dict[str, Results] = {}
            while executor.pending:
                ticket, value, error = executor.next_done()
                if state.bar is not None:
                    state.bar.update(1)
                if error is None and value.results is not None:
                    done[labels[ticket]] = value.results
            trajectories = {label: done[label] for label in labels.values() if label in done}
        timings["plots_runs_s"] = time.perf_counter() - t_p
    except BaseException:  # Ctrl-C, SIGTERM or a bug: stop the workers made here; sweep.csv has what finished
        state.close()
        if own:
            executor.close(cancel=True)
        raise
    finally:
        state.close()
        if previous_handler is not None:
            signal.signal(signal.SIGTERM, previous_handler)
    if own:
        executor.close()
    timings["total_s"] = time.perf_counter() - t_start
    result = SweepResult(study, rows, fits, boundaries, state.reference, timings, executor.name, out_dir,
                         trajectories=trajectories, notes=notes, asymptotic_boundaries=asymptotic,
                         linearization=state.linear.describe())
    if "error" in state.reference:
        result.notes.append(f"the reference failed ({state.reference['error']}): no deviations")
    if study.reference == "finest":
        for (alg, seed), key in state.finest.items():
            if key not in state.rows:
                result.notes.append(f"{alg}, seed {seed}: the finest step gave no result, so there is no reference")
            elif not state.rows[key]["stable"]:
                result.notes.append(f"{alg}, seed {seed}: the finest step is unstable, so there is no reference")
    result.notes += [f"the run {label} was stopped from outside (SIGTERM or Ctrl-C): not a result"
                     for label in state.interrupted]
    if out_dir is not None:
        from cdpr_cosim.studies.report import write_outputs

        try:
            result.files = write_outputs(result, plots)
        except BaseException:  # Ctrl-C or SIGTERM while they are written: no summary is left beside sweep.csv
            _remove_stale_summaries(Path(out_dir))
            raise
    return result


#: what a previous sweep wrote beside sweep.csv (report.write_outputs), removed before a new sweep writes it
STALE_SUMMARIES = ("sweep.md", "study.json", "report.html", "error_vs_step.png", "margins_vs_step.png",
                   "trajectories*.png")


def _remove_stale_summaries(out_dir: Path) -> None:
    for pattern in STALE_SUMMARIES:
        for path in out_dir.glob(pattern):
            if path.is_file() or path.is_symlink():
                path.unlink()


def _interrupt(signum, frame) -> None:  # noqa: ANN001
    raise KeyboardInterrupt


def _sigterm_as_interrupt():  # noqa: ANN202
    """From now on SIGTERM raises KeyboardInterrupt in the main thread, so that the sweep stops its workers and
    waits for them instead of leaving them behind; returns the previous handler to restore (None when this is
    not the main thread: nothing installed)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    previous = signal.signal(signal.SIGTERM, _interrupt)
    return previous if previous is not None else signal.SIG_DFL


def _boundaries(state: _Sweep) -> tuple[list[dict], list[str]]:
    study, T = state.study, state.T
    admissible = admissible_n(T, state.sample_times)
    chains: dict[tuple[str, int], Bisection] = {}
    out: dict[tuple[str, int], dict] = {}
    notes = []
    for alg in study.algorithms:
        for seed in state.seeds:
            rows = sorted((r for r in state.rows.values() if r["phase"] == "sweep" and r["algorithm"] == alg
                           and r["seed"] == seed and r["status"] != "error"), key=lambda r: r["step"])
            info = {"algorithm": alg, "seed": seed, "found": False, "largest_stable_step": math.nan,
                    "smallest_unstable_step": math.nan, "n_stable": None, "n_unstable": None,
                    "relative_width": math.nan, "runs": 0, "unstable_reason": "", "note": ""}
            out[(alg, seed)] = info
            if not rows:
                info["note"] = "no sweep run of this group gave a result"
                continue
            unstable = [r for r in rows if not r["stable"]]
            if not unstable:
                info["note"] = f"every step up to {rows[-1]['step']:g} s is stable: the boundary lies above"
                info["largest_stable_step"] = rows[-1]["step"]
                continue
            h_u = unstable[0]["step"]
            below = [r for r in rows if r["stable"] and r["step"] < h_u]
            if not below:
                info["note"] = f"already unstable at the smallest step {rows[0]['step']:g} s"
                info["smallest_unstable_step"] = h_u
                continue
            islands = [r["step"] for r in rows if r["stable"] and r["step"] > h_u]
            if islands:
                notes.append(f"{alg}, seed {seed}: stable again above the boundary at "
                             f"{', '.join(f'{h:g}' for h in islands)} s: stability is not monotone in the step")
            chains[(alg, seed)] = Bisection(T, round(T / below[-1]["step"]), round(T / h_u), admissible,
                                            study.boundary_tolerance)
            info["unstable_reason"] = unstable[0]["reason"]

    stopped: dict[tuple[str, int], str] = {}

    def advance(group: tuple[str, int]) -> None:
        n = chains[group].next_n()
        if n is not None:
            state.submit(state.job("boundary", group[0], group[1], n), run_job)

    for group in chains:
        advance(group)
    while state.executor.pending:
        job, output = state.collect()
        if not isinstance(job, Job) or job.phase != "boundary":
            continue
        if output.row["status"] in ("error", "interrupted"):  # no evidence either way: stop this chain here
            stopped[job.group] = f"the bisection stopped: the run at n = {job.n_steps} gave no result " \
                                 f"({output.row['reason']})"
            continue
        chains[job.group].record(job.n_steps, bool(output.row["stable"]))
        advance(job.group)
        state.linear.get(job.step, job.algorithm)  # while the next probe runs
        state.linear.fill(state.rows[job.key])
    for group, chain in chains.items():
        info = out[group]
        for phase in PHASES:
            key_u = (phase, group[0], group[1], chain.n_unstable)
            if key_u in state.rows:
                info["unstable_reason"] = state.rows[key_u]["reason"]
        width = chain.n_stable / chain.n_unstable - 1.0
        info.update(found=True, largest_stable_step=chain.largest_stable_step,
                    smallest_unstable_step=chain.smallest_unstable_step, n_stable=chain.n_stable,
                    n_unstable=chain.n_unstable, relative_width=width, runs=len(chain.probes),
                    note=stopped.get(group) or (
                        f"relative width {width:.3g} <= tolerance {chain.tolerance:g}" if width <= chain.tolerance
                        else "the two steps are adjacent on the grid H = T / n"))
    return [out[(a, s)] for a in study.algorithms for s in state.seeds], notes


def _trajectory_jobs(state: _Sweep, boundaries: list[dict]) -> list[tuple[str, Job]]:
    study = state.study
    seed = state.seeds[0]
    picks: list[tuple[str, int]] = []  # (algorithm, n)
    if study.trajectory_steps:
        for alg in study.algorithms:
            picks += [(alg, round(state.T / h)) for h in study.trajectory_steps]
    else:
        picks.append((study.algorithms[0], round(state.T / min(study.steps))))
        for b in boundaries:
            if b["seed"] == seed and b["found"]:
                picks += [(b["algorithm"], b["n_stable"]), (b["algorithm"], b["n_unstable"])]
    jobs, seen = [], set()
    for alg, n in picks:
        if (alg, n) in seen:
            continue
        seen.add((alg, n))
        job = state.job("plot", alg, seed, n, keep=True)
        jobs.append((f"{alg} H = {job.step * 1e3:.4g} ms", job))
    return jobs
