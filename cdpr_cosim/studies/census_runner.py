"""The worker side of a noise census: one scenario's co-simulation set up once per process, run for seed after seed.

A census run differs from ``cdpr-cosim run SCENARIO --seed S`` only in what is done around the stepping, never
in the stepping itself, so that each census row is what that run's metrics are, bit for bit:

- A :class:`CensusSession` builds the scenario's co-simulation once (FMUs loaded, instantiated and given their
  start values, the native executor loaded) and saves every component's FMU state right then, before
  initialization. For each seed it restores those states (``fmi2SetFMUstate`` / ``fmi3SetFMUstate``: every
  persistent value of the project's FMUs lives in the saved state, so a restored instance is the instance
  that :func:`cdpr_cosim.system.robot_loop.build` returns), restores the components' log as it was, compiles the
  exchange plan again with the new seed's noise (:class:`~cdpr_cosim.cosim.algorithm.CoSimulation`'s own
  construction, so the noise and the plan are those of a fresh run), initializes and runs. What is saved per
  run: loading and instantiating three FMUs, solving the start equilibrium, building the native executor.
- Nothing is written per run, and the full results table is never assembled: the metrics
  (:mod:`~cdpr_cosim.studies.census_metrics`: the numbers of :func:`cdpr_cosim.runs.metrics.summarize`, the
  function a run's summary comes from, bit for bit, plus the hold window's sway) read only the recorder's
  columns they need (every exchange point, as in the run: no strided record, so no rule is
  needed for when a subsampled record would classify a run the same way). The runs of a job reuse one
  recorder and one native engine (``CoSimulation.run(reuse=True)``: nothing allocated, filled or built per
  run; each run's results are read before the next overwrites them): a worker's memory does not grow with
  the number of runs.
- Where the FMU states cannot be saved and restored (an FMU without that capability, a Model Exchange
  component whose state the master integrates in Python), each seed is a fresh
  :func:`cdpr_cosim.runs.run.simulate` (slower, the same rows).

:func:`run_chunk` is what an executor runs: a few seeds of one scenario, with the session kept per process
and thread (a Dask worker may run several threads) in a small cache.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.algorithm import CoSimulation
from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.recorder import Results, RunInfo
from cdpr_cosim.model.equilibrium import Equilibrium
from cdpr_cosim.runs.record import scenario_digest
from cdpr_cosim.scenario.parse import noise_seeds
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.studies.census_metrics import SUMMARY_KEYS, census_metrics

#: summary keys a census row names otherwise (the two sways say which interval they cover)
CENSUS_NAMES = {"residual_sway_deg": "sway_after_move_deg"}
#: outcome classes of a census run, in report order
OUTCOMES = ("ends well", "completes badly", "fails")
#: sessions a worker keeps (one per scenario of a census with several)
MAX_SESSIONS = 4


@dataclass(frozen=True)
class CensusCriteria:
    """What "ends well" means. A run *fails* when it does not complete (an FMU error, a non-finite value, a
    [limits] monitor); a completed run *ends well* when its final position error is at most
    ``position_tolerance_m`` [m], its residual sway over the last ``sway_window_s`` [s] of the run (half the
    peak-to-peak of alpha and of beta, the larger) is below ``sway_tolerance_deg`` [deg], its tilt never
    exceeded ``tilt_limit_deg`` [deg] (a platform that tumbled and came back is no success), and it spent at
    most ``limit_time_s`` [s] with a commanded tension at a limit after the first second (a loop chattering
    between the tension limits that still ends near the point is no success); otherwise it *completes
    badly*."""

    position_tolerance_m: float = 1e-3
    sway_tolerance_deg: float = 0.05
    sway_window_s: float = 5.0
    tilt_limit_deg: float = 90.0
    limit_time_s: float = 0.1

    def describe(self) -> str:
        """The criteria in one sentence (for reports)."""
        return (f"ends well: completed, final position error <= {self.position_tolerance_m * 1e3:g} mm, residual "
                f"sway over the last {self.sway_window_s:g} s < {self.sway_tolerance_deg:g} deg, tilt never "
                f"beyond {self.tilt_limit_deg:g} deg and at most {self.limit_time_s:g} s at a tension limit after "
                "the first second; completes badly: completed otherwise; fails: did not "
                "complete (an FMU error, a non-finite value, a [limits] monitor)")


def final_window_sway_deg(results: Results, window: float) -> float:
    """Residual sway [deg] over the last ``window`` seconds of a completed run: max over alpha and beta of
    (peak-to-peak) / 2 over the rows with t > t_end - window; nan for a run that did not complete or has
    fewer than two rows in the window."""
    time = np.asarray(results.time, dtype=float)
    if results.status != "completed" or not time.size:
        return math.nan
    rows = time > time[-1] - window
    sways = [float(np.ptp(np.degrees(results[f"plant.{a}"][rows]))) / 2.0 for a in ("alpha", "beta")
             if f"plant.{a}" in results and rows.sum() >= 2]
    return max(sways) if sways else math.nan


def outcome(row: dict, criteria: CensusCriteria) -> str:
    """The outcome class (one of :data:`OUTCOMES`) of a row's metrics under ``criteria``."""
    if row["status"] != "completed":
        return "fails"
    good = (row["final_position_error_m"] <= criteria.position_tolerance_m
            and row["sway_final_window_deg"] < criteria.sway_tolerance_deg
            and row["max_tilt_deg"] <= criteria.tilt_limit_deg
            and not row["time_at_tension_limit_after_1s_s"] > criteria.limit_time_s)  # nan: no tension command
    return "ends well" if good else "completes badly"


def census_row(results: Results, sc: Scenario, criteria: CensusCriteria) -> dict:
    """The census metrics of one run: :data:`SUMMARY_KEYS` of :func:`~cdpr_cosim.runs.metrics.summarize` (the
    summary's ``residual_sway_deg``, over the whole hold after the move, as ``sway_after_move_deg``),
    ``sway_final_window_deg`` (:func:`final_window_sway_deg`, over the criteria's last window) and ``outcome``;
    computed by :func:`~cdpr_cosim.studies.census_metrics.census_metrics` from only the columns they need, the
    same numbers bit for bit."""
    metrics = census_metrics(results, sc, criteria.sway_window_s)
    row = {CENSUS_NAMES.get(key, key): metrics[key] for key in SUMMARY_KEYS}
    row["sway_final_window_deg"] = metrics["sway_final_window_deg"]
    row["outcome"] = outcome(row, criteria)
    return row


class UnpausedFlag:
    """A stop flag that is never set and installs no signal handler (the census decides about signals)."""

    stop = False
    signal_name = None


class CensusSession:
    """One scenario's co-simulation, built once and run for one seed after another (see the module docstring).

    ``fast`` says whether the FMU states are restored (False: every seed is a fresh run)."""

    def __init__(self, sc: Scenario) -> None:
        from cdpr_cosim.system import robot_loop

        self.sc = sc
        self.cosim: CoSimulation | None = None
        # a seed also seeds [sensing]'s sensors (a parameter, set before initialization): a fresh run per seed
        self.fast = not sc.model_exchange and not (sc.sensing.enabled and sc.sensing.seed is None)
        if not self.fast:
            return
        cosim = robot_loop.build(sc)
        try:
            self.states = [c.get_state() for c in cosim.components.values()]
        except Exception:  # noqa: BLE001 - no FMU state (capability, interface): a fresh run per seed
            cosim.close()
            self.fast = False
            return
        self.logs = [list(c.log) for c in cosim.components.values()]
        self.cosim = cosim

    def run(self, seed: int, reuse: bool = False) -> Results:
        """The run of the scenario with ``seed`` (the same results as ``simulate`` of the scenario with that seed).

        ``reuse``: the recorder and engine of the previous such run serve again (:meth:`CoSimulation.run`): the
        results are valid until the next run (what :func:`run_chunk` needs: it reads them at once)."""
        if not self.fast:
            from cdpr_cosim.runs.run import simulate

            return simulate(dataclasses.replace(self.sc, seed=seed), False, UnpausedFlag())
        base = self.cosim
        noise = [dataclasses.replace(spec, seed=s) for spec, s in zip(base.noise, noise_seeds(self.sc, seed),
                                                                      strict=True)]
        cosim = base.reseed(noise)  # the compiled plan kept: only the injected values change
        for comp, state, log in zip(cosim.components.values(), self.states, self.logs, strict=True):
            comp.set_state(state)
            comp.log[:] = log
        try:
            cosim.initialize()
        except ComponentError as exc:  # as cdpr_cosim.runs.run.simulate reports it
            return Results(time=np.empty(0), columns=[], data=np.empty((0, 0)), status="failed",
                           reason=f"initialization: {exc}", failure_time=0.0, info=RunInfo())
        return cosim.run(reuse=reuse)

    def close(self) -> None:
        if self.cosim is not None:
            for comp, state in zip(self.cosim.components.values(), self.states, strict=True):
                comp.free_state(state)
            self.cosim.close()
            self.cosim = None


@dataclass(frozen=True)
class CensusJob:
    """A few seeds of one scenario of a census (what a worker receives; picklable).

    ``index`` is the scenario's place in the census; ``scenario`` names the FMU files to use and ``built``
    the project FMUs among them by name, so that a worker that cannot see a file builds the same one; ``start``
    is the start equilibrium (:func:`cdpr_cosim.system.robot_loop.start_equilibrium`, the same numbers)."""

    index: int
    scenario: Scenario
    seeds: tuple[int, ...]
    criteria: CensusCriteria
    built: dict[str, str] = field(default_factory=dict)
    #: the scenario's start equilibrium as the census's parent solved it (None: the worker solves it); handed
    #: to the worker's session so that the workers need not import SciPy's solver at all
    start: Equilibrium | None = None


_LOCAL = threading.local()


def _session(job: CensusJob, key: str) -> CensusSession:
    """This thread's session of the job's scenario (``key``: its :func:`scenario_digest`), built when missing."""
    sessions: OrderedDict = getattr(_LOCAL, "sessions", None) or OrderedDict()
    _LOCAL.sessions = sessions
    if key not in sessions:
        sc = dataclasses.replace(job.scenario, fmus=dict(job.scenario.fmus))
        for inst, name in job.built.items():
            if not Path(sc.fmus[inst]).is_file():  # a worker on another machine: build the same FMU there
                from cdpr_cosim.fmu.build import fmu_path

                sc.fmus[inst] = fmu_path(name)
        if job.start is not None:
            from cdpr_cosim.system.robot_loop import remember_start_equilibrium

            remember_start_equilibrium(sc, job.start)
        sessions[key] = CensusSession(sc)
        while len(sessions) > MAX_SESSIONS:
            sessions.popitem(last=False)[1].close()
    sessions.move_to_end(key)
    return sessions[key]


def drop_sessions() -> None:
    """Close this thread's sessions (their FMU instances)."""
    for session in getattr(_LOCAL, "sessions", {}).values():
        session.close()
    _LOCAL.sessions = OrderedDict()


def run_chunk(job: CensusJob) -> list[dict]:
    """Run the job's seeds; one row per seed (``seed`` and ``index`` added to :func:`census_row`'s keys, and the
    run's stepping time, ``stepping_s`` wall and ``stepping_cpu_s`` CPU [s], for benchmarks: not census columns).

    A run stopped from outside (status ``interrupted``: a Ctrl-C in this process) is no result: it raises
    KeyboardInterrupt. A session whose FMUs cannot be restored is built again once."""
    rows = []
    key = scenario_digest(job.scenario)  # once per job, not per seed
    for seed in job.seeds:
        session = _session(job, key)
        try:
            results = session.run(seed, reuse=True)
        except ComponentError:  # an instance that refuses its saved state: start from new instances
            drop_sessions()
            session = _session(job, key)
            results = session.run(seed, reuse=True)
        if results.status == "interrupted":
            raise KeyboardInterrupt(f"seed {seed}: {results.reason}")
        row = census_row(results, session.sc, job.criteria)
        rows.append({"index": job.index, "seed": seed, **row, "stepping_s": results.info.wall_time,
                     "stepping_cpu_s": results.info.cpu_time})
    return rows
