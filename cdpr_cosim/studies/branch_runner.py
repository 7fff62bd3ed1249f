"""The worker side of a branching study: one trunk per job, and a branch from each of the job's exchange points.

A job (:class:`BranchJob`) holds the scenario without the branch events (the trunk's events: every other
``[[event]]`` of the scenario), the branch events, and a few (branch index, exchange point k) pairs. The
worker builds the co-simulation of the scenario *with* the branch events (so that the exchange plan is the
one a direct run compiles: an event may need spare slots in it), initializes it and runs the trunk: the
scenario with the trunk's events only. At each k the trunk pauses (:class:`~cdpr_cosim.cosim.branching.Pauses`),
the FMU states and the plan's buffers are saved (:class:`~cdpr_cosim.cosim.branching.MasterState`), the branch
runs to its end from there with the trunk's event runner plus the branch events due at t_k
(:meth:`~cdpr_cosim.cosim.events.EventRunner.branch`), its census row is taken, and the saved state is put back
for the trunk to go on. A branch is thus the direct run of the scenario with the branch events at t_k, bit for
bit (tests/test_branch.py compares the rows).

- A branch point the trunk never reaches (the trunk stopped before: a stop event, a failed FMU, a [limits]
  monitor) is a branch whose events never act: its run *is* the trunk's run, and its row is the trunk's row
  (exactly what a direct run gives: the run ends before t_k, the same way).
- Where the states cannot be saved (a Model Exchange component, whose state the master integrates in Python;
  an FMU that refuses ``fmi2GetFMUstate``), every branch is a fresh run of the scenario with the branch events
  at t_k (:func:`cdpr_cosim.runs.run.simulate`): the same rows, at the cost of running the trunk again each
  time; the job says so (``mode``).
- Each branch runs to its end (or to where the scenario's own events or monitors stop it): no branch is cut
  short by the study. The trunk is: it stops at the job's last branch point, where nothing after is needed.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cdpr_cosim.cosim.branching import MasterState, Pauses, RunStart
from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.events import Event, EventRunner
from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.studies.census_runner import CensusCriteria, census_row

#: how a job ran its branches: from the trunk's saved states, or each one as a fresh run
RESTORED = "restored FMU states"
FRESH = "fresh runs"


class BranchAborted(Exception):
    """What a branch raised inside the trunk's pause (kept apart from the trunk's own failures)."""


class TrunkDone(Exception):
    """Raised by the last branch point's callback: the trunk is not run beyond it."""


@dataclass(frozen=True)
class BranchJob:
    """A few branches of one study (picklable).

    ``scenario``: the scenario with the trunk's events only (its FMU files named; ``built`` names the project
    FMUs among them, rebuilt on a worker that cannot see a file); ``events``: the branch events (their ``at``
    is replaced by each branch's time); ``branches``: (branch index, exchange point k) pairs."""

    scenario: Scenario
    events: tuple[Event, ...]
    branches: tuple[tuple[int, int], ...]
    criteria: CensusCriteria
    built: dict[str, str] = field(default_factory=dict)


def at_time(events: Sequence[Event], t: float) -> list[Event]:
    """The events with their trigger time replaced by ``t`` [s]."""
    return [dataclasses.replace(e, at=t, when=None) for e in events]


def direct_scenario(sc: Scenario, events: Sequence[Event], t: float) -> Scenario:
    """The scenario of a direct run of branch time ``t`` [s]: ``sc``'s events and ``events`` at ``t``, in file
    order (by index)."""
    return dataclasses.replace(sc, events=sorted([*sc.events, *at_time(events, t)], key=lambda e: e.index))


def _worker_scenario(job: BranchJob) -> Scenario:
    sc = dataclasses.replace(job.scenario, fmus=dict(job.scenario.fmus))
    for inst, name in job.built.items():
        if not Path(sc.fmus[inst]).is_file():  # a worker on another machine: build the same FMU there
            from cdpr_cosim.fmu.build import fmu_path

            sc.fmus[inst] = fmu_path(name)
    return sc


def _row(results: Results, sc: Scenario, index: int, criteria: CensusCriteria) -> dict:
    if results.status == "interrupted":
        raise KeyboardInterrupt(f"branch {index}: {results.reason}")
    return {"index": index, "seed": index, **census_row(results, sc, criteria)}


def run_branches(job: BranchJob, keep: Callable[[int, Results], None] | None = None) -> dict:
    """Run the job's branches; returns ``{"rows": [...], "mode": RESTORED or FRESH + why}``, one row per branch
    (:func:`~cdpr_cosim.studies.census_runner.census_row`'s keys, ``index`` and ``seed`` = the branch index).
    ``keep(index, results)`` sees each branch's results while they are valid (tests: the rows); ``cpu_s``: the
    CPU time [s] the job took in its process."""
    cpu = time.process_time()
    out = _run_branches(job, keep)
    out["cpu_s"] = time.process_time() - cpu  # this process's CPU time for the job (the study adds them up)
    return out


def _run_branches(job: BranchJob, keep: Callable[[int, Results], None] | None) -> dict:
    from cdpr_cosim.system import robot_loop

    sc = _worker_scenario(job)
    step = sc.step
    times = {i: k * step for i, k in job.branches}
    if not sc.model_exchange:
        cosim = robot_loop.build(direct_scenario(sc, job.events, times[job.branches[0][0]]))
        try:
            cosim.initialize()
            state = MasterState(cosim.plan, list(cosim.components.values()),
                                injected=any(e.bias or e.drift for e in job.events))
            state.save()  # may be refused: then fresh runs
        except ComponentError as exc:
            cosim.close()
            return _fresh(job, sc, keep, f"{FRESH} ({exc})")
        try:
            return {"rows": _trunk(job, sc, cosim, state, keep), "mode": RESTORED}
        finally:
            state.free()
            cosim.close()
    return _fresh(job, sc, keep, f"{FRESH} (Model Exchange: the master integrates the state in Python)")


def _trunk(job: BranchJob, sc: Scenario, cosim, state: MasterState,  # noqa: ANN001
           keep: Callable[[int, Results], None] | None) -> list[dict]:
    by_step: dict[int, list[int]] = {}
    for i, k in job.branches:
        by_step.setdefault(k, []).append(i)
    rows: dict[int, dict] = {}

    def branch(here: RunStart) -> None:
        try:
            rows_before = here.rec.rows
            state.save()
            for i in by_step[here.k]:
                try:
                    runner = here.events.branch(at_time(job.events, here.k * sc.step))
                    results = cosim.run(start=RunStart(here.k, here.rec, runner, here.checked))
                    if keep is not None:
                        keep(i, results)
                    rows[i] = _row(results, sc, i, job.criteria)
                finally:
                    state.restore()
                    here.rec.rows = rows_before
        except BaseException as exc:  # noqa: BLE001 - out of the trunk's loop, whatever it was
            raise BranchAborted(exc) from exc
        if here.k == last:
            raise TrunkDone  # nothing after the last branch point is needed: the trunk stops there

    last = max(by_step)

    trunk_events = [e for e in sc.events]
    rec = cosim.recorder()
    runner = EventRunner(trunk_events, cosim.plan, cosim.components, cosim.connections, rec)
    cosim.plan.reset_events()
    pauses = Pauses(list(by_step), branch)
    trunk = None
    try:
        trunk = cosim.run(start=RunStart(0, rec, runner, 0), pauses=pauses)
    except BranchAborted as exc:
        raise exc.args[0] from None
    except TrunkDone:
        pass
    seen = set(pauses.visited)
    for k, indices in by_step.items():
        if k not in seen:  # the trunk ended before k: the branch events never act, the run is the trunk's
            for i in indices:
                if keep is not None:
                    keep(i, trunk)
                rows[i] = _row(trunk, sc, i, job.criteria)
    return [rows[i] for i, _ in job.branches]


def _fresh(job: BranchJob, sc: Scenario, keep: Callable[[int, Results], None] | None, mode: str) -> dict:
    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.studies.census_runner import UnpausedFlag

    rows = []
    for i, k in job.branches:
        direct = direct_scenario(sc, job.events, k * sc.step)
        results = simulate(direct, False, UnpausedFlag())
        if keep is not None:
            keep(i, results)
        rows.append(_row(results, sc, i, job.criteria))
    return {"rows": rows, "mode": mode}
