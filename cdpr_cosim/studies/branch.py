"""Branching studies: the moment of a failure varied over N times, each branch run from the trunk's saved state.

``cdpr-cosim branch SCENARIO --at-times T0:T1:N [--event SPEC ...]`` runs the scenario once (the trunk) and,
at each branch time t_i, a branch in which the branch events act at t_i (:mod:`.branch_runner`); every
branch's rows are those of a direct run of the scenario with those events at t_i, bit for bit.

- **Branch times.** ``T0:T1:N``: N times evenly spaced from T0 to T1 inclusive (N = 1: T0 alone), each
  snapped to the nearest exchange point t_k = k H (a half step rounds up); 0 <= T0 <= T1 < stop_time. Two
  times that snap to the same exchange point are refused (N is then finer than the step), as are a time
  outside the run and N < 1.
- **Branch events.** Without ``--event``: the scenario's one time-triggered ``[[event]]`` (``at = ...``; e.g.
  ``break_cable = 3``), its time replaced by t_i; the scenario's other events (conditions, stops) act in the
  trunk and in every branch as in a run. A scenario with no time event, or several, needs ``--event``. With
  ``--event SPEC`` (repeatable): each SPEC is an ``[[event]]`` table's keys in TOML without the trigger,
  as ``'break_cable = 3'`` or ``'set = { "plant.mass" = 36.0 }, name = "payload"'`` (braces optional); the
  SPECs are added after the scenario's events (all of which are kept) and act at t_i. They are checked as the
  scenario's own entries are (keys, cable index, instances, then the variables against the FMUs): a bad one
  is one line, exit 2.
- **Outcome.** Each branch is classified as a census run is
  (:class:`~cdpr_cosim.studies.census_runner.CensusCriteria`: ends well, completes badly, fails) and also as
  *survives* or not: it ran to the scenario's stop time (status completed, not ended by a ``stop`` event, a
  failed FMU or a [limits] monitor). Fractions with 95 % Wilson intervals.
- **Files** in ``--out``: ``branch_rows.csv`` (the journal, as the census's: resumable, a journal of other
  arguments refused), ``branch.csv`` (one row per branch time, sorted), ``study.json`` (the inputs, the
  summary, the timing and how the branches ran), ``branch.png`` (:mod:`.branch_report`).
- **Where.** Jobs of a few branch times each (strided over the times, so that every job's trunk costs about
  the same) go to the census's executors: this process, local worker processes, a Dask cluster
  (``--scheduler``). Ctrl-C or SIGTERM: the workers are stopped, the journal keeps every finished job's rows,
  exit 130; the same command resumes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from cdpr_cosim.cosim.events import Event
from cdpr_cosim.errors import UserError
from cdpr_cosim.scenario.parse import parse_scenario, scenario_to_dict
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.studies.branch_runner import BranchJob, direct_scenario, run_branches
from cdpr_cosim.studies.census import census_arguments, locked_journal, prepared_scenario, sigterm_is_ctrl_c
from cdpr_cosim.studies.census_rows import Journal
from cdpr_cosim.studies.census_runner import CensusCriteria

#: the most branch times of one study
MAX_BRANCHES = 100_000
#: the most branches one job carries (fewer when there are few per worker, so that every worker gets some)
MAX_JOB = 64


class BranchError(UserError, ValueError):
    """A branching study that cannot run as asked (bad times, a bad or missing branch event)."""


class BranchJournal(Journal):
    """The census's journal, under the branching study's name (rows: "seed" = the branch index)."""

    file_name = "branch_rows.csv"


@dataclass
class BranchStudy:
    """A checked study: the trunk's scenario (the scenario's events less the branch events; FMU files
    named), the branch events, the requested times ``(T0, T1, N)`` and the exchange point of each branch."""

    scenario: Scenario
    events: tuple[Event, ...]
    requested: tuple[float, float, int]
    steps: list[int]
    built: dict[str, str] = field(default_factory=dict)
    hashes: dict[str, str] = field(default_factory=dict)

    @property
    def times(self) -> list[float]:
        """The branch times [s] (exchange points)."""
        return [k * self.scenario.step for k in self.steps]


def parse_times(text: str) -> tuple[float, float, int]:
    """``T0:T1:N`` as (T0 [s], T1 [s], N); BranchError naming --at-times otherwise."""
    parts = str(text).split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        t0, t1, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise BranchError(f"--at-times: {text!r:.60} is not T0:T1:N (two times in seconds and a count)") from None
    if not (math.isfinite(t0) and math.isfinite(t1)):
        raise BranchError(f"--at-times: {text!r:.60}: the times must be finite")
    if not 1 <= n <= MAX_BRANCHES:
        raise BranchError(f"--at-times: N = {n} must be in 1..{MAX_BRANCHES}")
    return t0, t1, n


def branch_steps(sc: Scenario, t0: float, t1: float, n: int) -> list[int]:
    """The exchange point of each of the N times from T0 to T1 (the module docstring's snapping rule)."""
    where = f"--at-times {t0:g}:{t1:g}:{n}"
    if not 0.0 <= t0 <= t1:
        raise BranchError(f"{where}: the times must satisfy 0 <= T0 <= T1")
    if not t1 < sc.stop_time:
        raise BranchError(f"{where}: T1 must be before the run's stop_time {sc.stop_time:g} s "
                          f"({sc.source or sc.name})")
    times = [t0] if n == 1 else [t0 + (t1 - t0) * i / (n - 1) for i in range(n)]
    steps = [math.floor(t / sc.step + 0.5) for t in times]
    n_steps = round(sc.stop_time / sc.step)
    steps = [min(k, n_steps - 1) for k in steps]
    for a, b in zip(steps, steps[1:], strict=False):
        if a == b:
            raise BranchError(f"{where}: two branch times snap to the same exchange point {a * sc.step:g} s (the "
                              f"step is {sc.step:g} s): give at most {(t1 - t0) / sc.step + 1:.0f} times over "
                              "that span")
    return steps


def parse_event_spec(text: str) -> dict:
    """One ``--event`` SPEC as an ``[[event]]`` table without its trigger (BranchError otherwise)."""
    body = str(text).strip()
    inline = body if body.startswith("{") else "{ " + body + " }"
    try:
        table = tomllib.loads("event = " + inline)["event"]
    except tomllib.TOMLDecodeError as exc:
        raise BranchError(f"--event {text!r:.80}: not TOML keys of an [[event]] table ({exc})") from None
    if not isinstance(table, dict) or not table:
        raise BranchError(f"--event {text!r:.80}: give the event's keys, e.g. 'break_cable = 3'")
    for key in ("at", "when"):
        if key in table:
            raise BranchError(f"--event {text!r:.80}: no '{key}' here: the branch times are the trigger")
    return table


def branch_events(sc: Scenario, specs: list[str], t_first: float) -> tuple[Scenario, tuple[Event, ...]]:
    """(the trunk's scenario, the branch events): see the module docstring; every SPEC checked as a scenario's
    ``[[event]]`` entry at ``t_first`` [s]."""
    if not specs:
        timed = [e for e in sc.events if e.at is not None]
        if len(timed) != 1:
            found = "no time-triggered [[event]]" if not timed else \
                f"{len(timed)} time-triggered [[event]]s ({', '.join(str(e.index) for e in timed)})"
            raise BranchError(f"{sc.source or sc.name}: {found}: say which event branches with --event SPEC, "
                              "e.g. --event 'break_cable = 3'")
        return dataclasses.replace(sc, events=[e for e in sc.events if e is not timed[0]]), (timed[0],)
    tables = [parse_event_spec(s) for s in specs]
    data = scenario_to_dict(sc)
    data["event"] = list(data.get("event", [])) + [{**t, "at": t_first} for t in tables]
    path = str(sc.source or "<scenario>")
    try:
        parsed = parse_scenario(data, path, sc.source.parent if sc.source else None)
    except ScenarioError as exc:
        message = str(exc)
        for j, spec in enumerate(specs):
            label = f"[[event]] {len(sc.events) + j + 1}"
            if label in message:
                raise BranchError(f"--event {spec!r:.80}: {message.split(label + ': ', 1)[-1]}") from None
        raise BranchError(message) from None
    return sc, tuple(parsed.events[len(sc.events):])


def check_study(sc: Scenario, at_times: str, specs: list[str]) -> BranchStudy:
    """Everything that can be refused before a worker starts: the times, the events (also against the FMUs:
    the system is built once with them), the start equilibrium. Raises BranchError / ScenarioError."""
    from cdpr_cosim.system import robot_loop

    t0, t1, n = parse_times(at_times)
    steps = branch_steps(sc, t0, t1, n)
    sc = dataclasses.replace(sc, real_time_factor=None)  # pacing changes no row: branches run as fast as they can
    trunk, events = branch_events(sc, specs, steps[0] * sc.step)
    trunk, built, hashes = prepared_scenario(trunk)
    robot_loop.build(direct_scenario(trunk, events, steps[0] * sc.step)).close()  # unknown variables: refused
    return BranchStudy(trunk, events, (t0, t1, n), steps, built, hashes)


def study_arguments(study: BranchStudy, criteria: CensusCriteria) -> dict:
    """What the rows depend on (the journal's first line): the census's arguments with the branches as
    seeds 0..N-1, plus the times and the branch events."""
    arguments = census_arguments([study.scenario], len(study.steps), 0, criteria, [study.hashes])
    arguments["branch"] = {"at_times": list(study.requested), "steps": [study.steps[0], study.steps[-1]],
                           "step": study.scenario.step, "events": [e.to_dict() | {"index": e.index}
                                                                   for e in study.events]}
    return arguments


@dataclass
class BranchResult:
    """What :func:`run_study` found: the rows sorted by branch index, the runs done now, the errors per
    branch index, how the jobs ran (``modes``), the wall time, the executor, the CPU time [s] the jobs took
    in their processes (``cpu_s``: what the wall time would be on one free core) and the files written."""

    rows: list[dict]
    ran: int
    errors: dict[int, str]
    modes: list[str]
    wall_time_s: float
    executor: str
    out_dir: Path
    cpu_s: float = 0.0
    summary: dict = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)


def jobs(study: BranchStudy, todo: list[int], criteria: CensusCriteria, workers: int) -> list[BranchJob]:
    """The jobs of the branches ``todo`` (indices): each about MAX_JOB branches or fewer, strided over the
    times so that the trunks cost about the same."""
    count = max(1, min(len(todo), max(2 * workers, math.ceil(len(todo) / MAX_JOB))))
    return [BranchJob(study.scenario, study.events, tuple((i, study.steps[i]) for i in todo[j::count]), criteria,
                      study.built) for j in range(count) if todo[j::count]]


def run_study(study: BranchStudy, out_dir: Path, criteria: CensusCriteria | None = None,
              executor=None, progress: bool = False, plots: bool = True) -> BranchResult:  # noqa: ANN001
    """Run the study's missing branches (the journal's rows kept) and write its files into ``out_dir``.

    ``executor``: one of :mod:`cdpr_cosim.studies.executors` (default: local processes, one per core), closed
    only when made here; Ctrl-C (or SIGTERM) cancels it and re-raises KeyboardInterrupt."""
    from cdpr_cosim.studies.branch_report import write_report
    from cdpr_cosim.studies.executors import drain, make_executor

    criteria = criteria or CensusCriteria()
    arguments = study_arguments(study, criteria)
    name = study.scenario.name
    out_dir, lock, journal = locked_journal(out_dir, arguments, BranchJournal)
    t0 = time.perf_counter()
    own = executor is None
    bar = None
    errors: dict[int, str] = {}
    modes: list[str] = []
    ran = 0
    cpu = 0.0
    signals = contextlib.ExitStack()
    signals.callback(lock.release)
    signals.enter_context(sigterm_is_ctrl_c())
    signals.callback(journal.close)
    try:
        todo = [i for i in range(len(study.steps)) if not journal.done(name, i)]
        if todo and own:
            executor = make_executor(None, None)
        tickets = {executor.submit(run_branches, job): job
                   for job in jobs(study, todo, criteria, max(getattr(executor, "workers", 1), 1))} if todo else {}
        if progress and todo:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), unit="branch", desc="branch", leave=False)
            signals.callback(bar.close)

        def done(job: BranchJob, value: dict, error: BaseException | None) -> None:
            nonlocal ran, cpu
            if error is not None:
                errors.update({i: f"{type(error).__name__}: {error}" for i, _ in job.branches})
                return
            journal.append([(name, row) for row in value["rows"]])
            ran += len(value["rows"])
            cpu += value["cpu_s"]
            if value["mode"] not in modes:
                modes.append(value["mode"])

        drain(executor, tickets, done, None if bar is None else lambda job: bar.update(len(job.branches)))
    except KeyboardInterrupt:
        if executor is not None:
            executor.close(cancel=True)
        raise
    finally:
        signals.close()  # the bar, the journal, the SIGTERM handler, the lock
    wall = time.perf_counter() - t0
    executor_name = "none (every branch was in the journal)" if executor is None else executor.name
    if own and executor is not None:
        executor.close()
    result = BranchResult(journal.rows([name]), ran, errors, modes, wall, executor_name, out_dir, cpu_s=cpu)
    write_report(result, study, arguments, criteria, journal, plots)
    return result
