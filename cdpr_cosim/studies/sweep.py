"""Step-size sweeps: independent runs of one scenario over exchange steps, coupling orders and noise seeds,
their deviation from a reference solution, the fitted convergence order and the stability boundary.

:func:`run_sweep` does it all; the pieces are public so that tests and other studies can reuse them:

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
4. The convergence order: a least-squares line through log(max deviation from the reference) against
   log(step) over the stable runs in the asymptotic range (:func:`fit_order`).
5. ``sweep.md``, ``study.json`` and the plots (:mod:`cdpr_cosim.studies.plots`).

Every number of a row except ``wall_time_s`` is deterministic: serial, local-parallel and Dask runs give
the same rows bit for bit (the runs are the same computations, only their order of completion differs,
and rows are sorted before they are written).
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_cosim.cosim.recorder import Results, atomic_write_text, write_csv
from cdpr_cosim.scenario import Scenario, ScenarioError, with_overrides
from cdpr_cosim.studies.metrics import reference_deviation, run_metrics
from cdpr_cosim.studies.study import Criteria, Study, StudyError
from cdpr_cosim.timegrid import whole_ratio

PHASES = ("sweep", "boundary")
#: Columns of sweep.csv, in order (units in the names; ``step`` in s).
COLUMNS = (
    "phase", "algorithm", "seed", "step", "n_steps", "stable", "reason", "status", "failure_time_s", "end_time_s",
    "max_err_x_m", "rms_err_x_m", "max_err_y_m", "rms_err_y_m", "max_err_z_m", "rms_err_z_m",
    "max_err_gamma_rad", "rms_err_gamma_rad", "max_tracking_error_m", "rms_tracking_error_m",
    "max_reference_deviation_m", "final_position_error_m", "final_gamma_error_rad", "settle_position_error_m",
    "settle_gamma_error_rad", "settle_saturated_rows", "tension_applied_min_N", "tension_applied_max_N",
    "tension_commanded_min_N", "tension_commanded_max_N", "time_at_tension_limit_s", "saturation_time_s",
    "alpha_min_deg", "alpha_max_deg", "beta_min_deg", "beta_max_deg", "max_tilt_deg", "residual_sway_deg",
    "sway_growth", "max_condition_number", "fmus_sha256", "wall_time_s",
)
#: Columns that legitimately differ between two executions of the same sweep.
TIMING_COLUMNS = ("wall_time_s",)


# ------------------------------------------------------------------------------------------------ jobs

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


def run_job(job: Job) -> JobOutput:
    """Run one job (in a worker): simulate, compute its metrics; never raises for a failed run."""
    from cdpr_cosim.fmu.build import fmu_path
    from cdpr_cosim.run import simulate

    t0 = time.perf_counter()
    sc = copy.copy(job.scenario)
    sc.fmus = dict(sc.fmus)
    for inst, name in job.built.items():
        if not Path(sc.fmus[inst]).is_file():  # a worker on another machine: build the same FMU there
            sc.fmus[inst] = fmu_path(name)
    try:
        results = simulate(sc)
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
    from cdpr_cosim.system import controller_geometry, plant_geometry

    sc = spec.scenario
    poles = [sc.poles[q] for q in ("x", "y", "z", "gamma")]
    res = simulate_continuous(plant_geometry(sc), start=sc.start, end=sc.end, t_start=sc.t_start,
                              duration=sc.duration, stop_time=sc.stop_time, output_step=spec.output_step,
                              poles=poles, tension_min=sc.tension_min, tension_max=sc.tension_max,
                              max_condition_number=sc.max_condition_number,
                              controller_geometry=controller_geometry(sc), rtol=spec.rtol, atol=spec.atol)
    return res.time, res.state[:, :3].copy()


# ------------------------------------------------------------------------------------------------ fits

def fit_order(steps: list[float], errors: list[float], reference_step: float = 0.0) -> dict:
    """Convergence order p of errors e ~ C H^p (least squares in log-log).

    With ``reference_step`` h > 0 (the reference is itself a run with step h, whose own error is in every
    deviation) the model is e = C (H^p - h^p), fitted by nonlinear least squares on log e; with h = 0 a
    straight line through (log H, log e). Only points with H > h and finite e > 0 count.

    Returns ``{"order", "constant", "points", "min_step", "max_step", "max_log10_residual"}`` (order nan
    with fewer than two points).
    """
    pts = sorted((h, e) for h, e in zip(steps, errors, strict=True)
                 if h > reference_step * (1 + 1e-9) and math.isfinite(e) and e > 0)
    out = {"order": math.nan, "constant": math.nan, "points": len(pts), "min_step": math.nan,
           "max_step": math.nan, "max_log10_residual": math.nan}
    if len(pts) < 2:
        return out
    H = np.array([p[0] for p in pts])
    E = np.array([p[1] for p in pts])
    slope, intercept = np.polyfit(np.log(H), np.log(E), 1)
    p, logc = float(slope), float(intercept)
    if reference_step > 0:
        from scipy.optimize import least_squares

        h = reference_step

        def resid(theta: np.ndarray) -> np.ndarray:
            q, lc = theta
            gap = np.maximum(H**q - h**q, 1e-300)
            return lc + np.log(gap) - np.log(E)

        sol = least_squares(resid, x0=[p, logc], bounds=([0.05, -np.inf], [10.0, np.inf]))
        p, logc = float(sol.x[0]), float(sol.x[1])
        model = np.exp(logc) * (H**p - h**p)
    else:
        model = np.exp(logc) * H**p
    out.update(order=p, constant=math.exp(logc), min_step=float(H[0]), max_step=float(H[-1]),
               max_log10_residual=float(np.max(np.abs(np.log10(E) - np.log10(model)))))
    return out


# ------------------------------------------------------------------------------------------------ boundary

class Bisection:
    """Bisection for the largest stable step on the grid H = T / n (n integer, ``admissible(n)``).

    Starts from a stable n_s and an unstable n_u < n_s (a larger step). Each probe is the admissible n in
    the middle of the bracket; it stops when no admissible n lies strictly inside, or when the bracket's
    relative width n_s / n_u - 1 is at most ``tolerance``.
    """

    def __init__(self, stop_time: float, n_stable: int, n_unstable: int, admissible: Callable[[int], bool],
                 tolerance: float = 0.0) -> None:
        if not n_unstable < n_stable:
            raise ValueError("the unstable step must be larger than the stable one (fewer steps)")
        self.T = stop_time
        self.n_stable, self.n_unstable = n_stable, n_unstable
        self.tolerance = tolerance
        self._candidates = [n for n in range(n_unstable + 1, n_stable) if admissible(n)]
        self.probes: list[tuple[int, bool]] = []

    def next_n(self) -> int | None:
        """The next n to try, or None when the bracket is final."""
        if self.n_stable / self.n_unstable - 1.0 <= self.tolerance:
            return None
        inside = [n for n in self._candidates if self.n_unstable < n < self.n_stable]
        return inside[len(inside) // 2] if inside else None

    def record(self, n: int, stable: bool) -> None:
        self.probes.append((n, stable))
        if stable:
            self.n_stable = min(self.n_stable, n)
        else:
            self.n_unstable = max(self.n_unstable, n)

    @property
    def largest_stable_step(self) -> float:
        return self.T / self.n_stable

    @property
    def smallest_unstable_step(self) -> float:
        return self.T / self.n_unstable


def admissible_n(stop_time: float, sample_times: list[float]) -> Callable[[int], bool]:
    """n is admissible when H = T / n divides every noise sample time (s n / T is an integer)."""

    def ok(n: int) -> bool:
        return all(whole_ratio(s * n / stop_time) is not None for s in sample_times)

    return ok


# ------------------------------------------------------------------------------------------------ output

def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (np.floating, np.integer)):
        return repr(value.item())
    return str(value)


def sort_rows(rows: list[dict], algorithms: list[str] | None = None) -> list[dict]:
    order = {a: i for i, a in enumerate(algorithms or [])}
    return sorted(rows, key=lambda r: (PHASES.index(r["phase"]) if r["phase"] in PHASES else 9,
                                       order.get(r["algorithm"], 99), r["algorithm"], r["seed"], r["step"]))


def write_rows(rows: list[dict], path: Path) -> None:
    """sweep.csv: a header of :data:`COLUMNS`, one row per run, floats ``repr``-exact; written atomically."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_cell(row.get(c, math.nan)) for c in COLUMNS])
    atomic_write_text(Path(path), buf.getvalue())


def read_rows(path: Path) -> list[dict]:
    """Read sweep.csv back (numbers as float, ``stable`` as bool, n_steps and seed as int)."""
    rows = []
    with open(path, newline="") as fh:
        for raw in csv.DictReader(fh):
            row: dict = {}
            for key, value in raw.items():
                if key in ("phase", "algorithm", "reason", "status", "fmus_sha256"):
                    row[key] = value
                elif key == "stable":
                    row[key] = value == "True"
                elif key in ("n_steps", "seed"):
                    row[key] = int(value)
                else:
                    row[key] = float(value)
            rows.append(row)
    return rows


# ------------------------------------------------------------------------------------------------ the sweep

@dataclass
class SweepResult:
    """Everything :func:`run_sweep` found; ``rows`` sorted as in sweep.csv."""

    study: Study
    rows: list[dict]
    fits: list[dict]
    boundaries: list[dict]
    reference: dict
    timings: dict
    executor: str
    out_dir: Path | None = None
    files: list[Path] = field(default_factory=list)
    trajectories: dict[str, Results] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def errors(self) -> list[dict]:
        """Rows of jobs that produced no results (status ``error``)."""
        return [r for r in self.rows if r["status"] == "error"]


class _Sweep:
    """The state of one sweep while it runs (see :func:`run_sweep`)."""

    def __init__(self, study: Study, out_dir: Path | None, executor, progress: bool, keep_runs: bool) -> None:  # noqa: ANN001
        from cdpr_cosim.system import FMU_NAMES, fmu_files, start_equilibrium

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

    # ---- jobs
    def job(self, phase: str, algorithm: str, seed: int, n: int, keep: bool = False) -> Job:
        step = self._step(n)
        where = f"{self.study.source or '<study>'}: step {step:g} s, {algorithm}, seed {seed}"
        try:
            sc = with_overrides(self.sc, step=step, seed=seed, algorithm=algorithm)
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
            return what, value
        self.rows[what.key] = value.row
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
            write_rows(self.sorted_rows(), Path(self.out_dir) / "sweep.csv")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def sweep_jobs(study: Study) -> list[Job]:
    """The sweep's jobs (every coupling order, seed and step), validated, with the FMUs built once here."""
    state = _Sweep(study, None, None, False, False)
    return [state.job("sweep", alg, seed, round(study.stop_time / h))
            for alg in study.algorithms for seed in state.seeds for h in study.steps]


def _default_fit_range(rows: list[dict]) -> tuple[float, float]:
    unstable = [r["step"] for r in rows if not r["stable"] and r["status"] != "error"]
    return 0.0, (min(unstable) / 4.0 if unstable else math.inf)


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
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
    own = executor is None
    state = _Sweep(study, out_dir, None, progress, keep_runs)  # validates and builds before any worker starts
    jobs = [state.job("sweep", alg, seed, round(study.stop_time / h))
            for alg in study.algorithms for seed in state.seeds for h in study.steps]
    if own:
        executor = make_executor(study.default_workers(), study.scheduler)
    state.executor = executor
    timings: dict[str, float] = {}
    notes: list[str] = []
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
        while executor.pending:
            state.collect()
        timings["sweep_s"] = time.perf_counter() - t_start

        # the stability boundary, by bisection on n, all groups at once
        t_b = time.perf_counter()
        boundaries = []
        if boundary:
            boundaries, notes = _boundaries(state)
        timings["boundary_s"] = time.perf_counter() - t_b

        rows = state.sorted_rows()
        fits = _fits(study, rows, h_ref)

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
    except BaseException:  # Ctrl-C or a bug: stop the workers made here; sweep.csv has what finished
        state.close()
        if own:
            executor.close(cancel=True)
        raise
    finally:
        state.close()
    if own:
        executor.close()
    timings["total_s"] = time.perf_counter() - t_start
    result = SweepResult(study, rows, fits, boundaries, state.reference, timings, executor.name, out_dir,
                         trajectories=trajectories, notes=notes)
    if "error" in state.reference:
        result.notes.append(f"the reference failed ({state.reference['error']}): no deviations")
    if study.reference == "finest":
        for (alg, seed), key in state.finest.items():
            if not state.rows[key]["stable"]:
                result.notes.append(f"{alg}, seed {seed}: the finest step is unstable, so there is no reference")
    if out_dir is not None:
        from cdpr_cosim.studies.report import write_outputs

        result.files = write_outputs(result, plots)
    return result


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


def _fits(study: Study, rows: list[dict], h_ref: float) -> list[dict]:
    fits = []
    seeds = sorted({r["seed"] for r in rows})
    for alg in study.algorithms:
        for seed in seeds:
            group = [r for r in rows if r["phase"] == "sweep" and r["algorithm"] == alg and r["seed"] == seed]
            if not group:
                continue
            lo, hi = _default_fit_range(group)
            lo = study.fit_min_step if study.fit_min_step is not None else lo
            hi = study.fit_max_step if study.fit_max_step is not None else hi
            use = [r for r in group if r["stable"] and lo * (1 - 1e-9) <= r["step"] <= hi * (1 + 1e-9)]
            ref_step = h_ref if study.reference == "finest" else 0.0
            fit = fit_order([r["step"] for r in use], [r["max_reference_deviation_m"] for r in use], ref_step)
            fit.update(algorithm=alg, seed=seed, range=[lo, hi if math.isfinite(hi) else None],
                       quantity="max_reference_deviation_m")
            fits.append(fit)
    return fits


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
