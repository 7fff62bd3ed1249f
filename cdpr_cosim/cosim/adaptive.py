"""The adaptive exchange loop: an exchange plan run with a step chosen per macro step (``[run] step_control``).

The laws and the settings are in :mod:`cdpr_cosim.cosim.step_control`. Every macro step runs the same exchange
plan as a fixed-step run (Jacobi or Gauss-Seidel, same order; the Python engine's operations, or the native
engine's in C, :mod:`cdpr_cosim.cosim.native_adaptive`, which runs the whole loop in C where it can) from t_n over
H_n; with ``method = "error"`` the FMU states are saved before it (one reused buffer per component,
:mod:`cdpr_cosim.cosim.fmu_states`) and a rejected
step is retaken from them, with the master's output vector restored too, so that a retaken step is exactly
the step a run would have taken with that H from that state. Every accepted step is recorded: its row holds
the outputs at t_{n+1} = t_n + H_n, and the extra column ``step`` holds H_n (0 in the first row). The step
sequence is a deterministic function of the run, so a replay of the scenario takes the same steps bit for bit.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cdpr_cosim.analysis.bond_audit import work_column
from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.fmu_states import SavedStates
from cdpr_cosim.cosim.interpreter import execute
from cdpr_cosim.cosim.monitors import Monitor, MonitorStop, check_rows
from cdpr_cosim.cosim.native_adaptive import adaptive_engine
from cdpr_cosim.cosim.plan import ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder, Results, RunInfo
from cdpr_cosim.cosim.step_control import InputErrorEstimate, StepControl, error_estimate, pi_step, rejected_step
from cdpr_cosim.system.bonds import PowerBond

__all__ = ["AdaptiveRun", "StepRecord", "bond_indices", "run_adaptive", "step_summary"]

#: at most this many macro steps (accepted + rejected) in one adaptive run
MAX_ADAPTIVE_STEPS = 10_000_000


def bond_indices(bonds: list[PowerBond], real_columns: list[str]) -> np.ndarray:
    """(bonds, 2) indices into the output vector of every power bond's [force side, velocity side]
    ``bond_work`` outputs (:mod:`cdpr_cosim.analysis.bond_audit`; ``bonds``: the wiring's,
    :attr:`~cdpr_cosim.cosim.algorithm.CoSimulation.wiring_bonds`); bonds without both are left out."""
    index = {c: i for i, c in enumerate(real_columns)}
    pairs = []
    for b in bonds:
        fw, vw = work_column(b.force.src, b.force.src_var), work_column(b.velocity.src, b.velocity.src_var)
        if fw in index and vw in index:
            pairs.append((index[fw], index[vw]))
    return np.array(pairs, dtype=int).reshape(-1, 2)


@dataclass
class StepRecord:
    """What the controller did: ``accepted`` and ``rejected`` macro steps, ``at_min_step`` steps accepted at
    min_step over the tolerance, and the accepted steps' smallest, largest and mean H [s]."""

    method: str
    accepted: int = 0
    rejected: int = 0
    at_min_step: int = 0
    settings: dict = field(default_factory=dict)
    min_h: float = float("nan")
    max_h: float = float("nan")
    mean_h: float = float("nan")

    def as_dict(self) -> dict:
        return {"method": self.method, "accepted": self.accepted, "rejected": self.rejected,
                "at_min_step": self.at_min_step, "min_step_taken_s": self.min_h, "max_step_taken_s": self.max_h,
                "mean_step_s": self.mean_h, "settings": self.settings}


class _Rows:
    """Growing storage of the accepted rows (outputs, Boolean outputs, time, step)."""

    def __init__(self, n_real: int, n_bool: int, capacity: int) -> None:
        self.real = np.empty((capacity, n_real))
        self.boolean = np.zeros((capacity, max(n_bool, 1)), dtype=np.int32)
        self.time = np.empty(capacity)
        self.step = np.empty(capacity)
        self.n, self.n_bool = 0, n_bool

    def reserve(self) -> None:
        """Room for at least one more row (the capacity doubled when full; the arrays may be new ones)."""
        if self.n == len(self.time):
            grow = len(self.time)
            self.real = np.vstack([self.real, np.empty_like(self.real[:grow])])
            self.boolean = np.vstack([self.boolean, np.zeros_like(self.boolean[:grow])])
            self.time = np.concatenate([self.time, np.empty(grow)])
            self.step = np.concatenate([self.step, np.empty(grow)])

    def add(self, y: np.ndarray, yb: np.ndarray, t: float, h: float) -> None:
        self.reserve()
        n = self.n
        self.real[n] = y
        if self.n_bool:
            self.boolean[n, : self.n_bool] = yb
        self.time[n] = t
        self.step[n] = h
        self.n = n + 1


class AdaptiveRun:
    """The adaptive loop over ``plan`` from its start time to ``stop_time`` [s] (module docstring).

    ``bonds`` (bonds, 2): :func:`bond_indices` (ecco); ``monitors`` are checked on the recorded rows every
    ``check_every`` accepted steps; ``should_stop()`` is polled as often. ``macro_step(t, h)`` runs the plan once
    from t over h [s] (raising ComponentError): the native engine's :meth:`~.native.NativeEngine.step`, or None
    for the Python engine's operations; ``loop(run)``, where given, takes the whole run instead of the loop
    below, bit for bit the same (:mod:`.native_adaptive`'s C loops, ecco's and error control's with its
    rollback), and returns the rows the monitors have checked. After :meth:`run`, ``rows`` holds the accepted
    rows and ``record`` what the controller did; ``t`` is the time reached."""

    def __init__(self, plan: ExchangePlan, control: StepControl, stop_time: float, bonds: np.ndarray,
                 monitors: list[Monitor] | None = None, should_stop: Callable[[], bool] | None = None,
                 check_every: int = 100, macro_step: Callable[[float, float], None] | None = None,
                 loop: Callable[[AdaptiveRun], int] | None = None) -> None:
        self.plan, self.control, self.stop_time = plan, control, float(stop_time)
        self.macro_step = self._macro_step if macro_step is None else macro_step
        self.loop = loop
        self.bonds = bonds
        self.sources = np.unique(np.asarray(plan.inputs.sources, dtype=int))
        self.monitors, self.should_stop, self.check_every = monitors or [], should_stop, check_every
        span = self.stop_time - plan.start_time
        self.rows = _Rows(len(plan.y), len(plan.yb), int(min(span / control.initial_step, 1e5)) + 2)
        self.record = StepRecord(control.method, settings=control.as_dict())
        self.t = plan.start_time

    #: at most this many macro steps (accepted + rejected)
    max_steps = MAX_ADAPTIVE_STEPS

    def too_many_steps(self) -> ComponentError:
        """The failure of a run over :attr:`max_steps` macro steps."""
        return ComponentError("master", "step_control", 3, f"more than {self.max_steps} macro steps (raise min_step)")

    def nonfinite(self) -> ComponentError:
        """The failure of a step whose outputs are not all finite, naming them."""
        bad = self.plan.nonfinite_outputs()
        return ComponentError(bad[0].split(".")[0], "output", 3, f"non-finite output(s) {', '.join(bad)}")

    def at_min_step_failure(self, eps: float) -> ComponentError:
        """The failure of a step at min_step whose estimate ``eps`` is over the tolerance (at_min_step = "fail")."""
        return ComponentError("master", "step_control", 3,
                              f"at t = {self.t!r} s the input error {eps:.3g} exceeds the tolerance at min_step = "
                              f"{self.control.min_step:g} s (step_control.at_min_step = \"fail\")")

    def _macro_step(self, t: float, h: float) -> None:
        """The exchange plan once from t over h [s]; ComponentError for a failed or discarded doStep."""
        plan = self.plan
        for op, arg in plan.ops:
            if execute(plan, op, arg, 0, t, h) == 2:
                c = plan.components[arg]
                c.check(2, c.step_function)

    def _next_h(self, t: float, h: float) -> tuple[float, bool]:
        """The step to try from t [s] with the proposed h [s], and whether it ends the run."""
        remaining = self.stop_time - t
        if h < remaining and remaining - h >= self.control.min_step:
            return h, False
        if remaining <= self.control.max_step:
            return remaining, True
        return remaining / 2, False

    def run(self) -> None:
        """Step to stop_time; raises ComponentError (a failed FMU call, a non-finite output, or a step at
        min_step over the tolerance with at_min_step = "fail"), MonitorStop, or InterruptedError (stop
        requested)."""
        plan, control, rows, rec, macro_step = self.plan, self.control, self.rows, self.record, self.macro_step
        rollback = control.method == "error"
        saved = SavedStates(plan.components) if rollback and self.loop is None else None
        estimate = InputErrorEstimate(control, self.sources) if rollback else None
        y0 = plan.y.copy()
        yb0 = plan.yb.copy()
        rows.add(plan.y, plan.yb, self.t, 0.0)
        h, eps_prev, checked, taken = control.initial_step, 0.0, 0, 0
        try:
            if self.loop is not None:  # the whole run in C: the loop below then has nothing left
                checked = self.loop(self)
            while self.t < self.stop_time:
                h_try, last = self._next_h(self.t, h)
                np.copyto(y0, plan.y)
                np.copyto(yb0, plan.yb)
                if saved is not None:
                    saved.save()
                while True:
                    taken += 1
                    if taken > self.max_steps:
                        raise self.too_many_steps()
                    macro_step(self.t, h_try)
                    if estimate is None:
                        eps = error_estimate(control, y0, plan.y, self.bonds, self.sources)
                        break
                    eps = estimate(y0, plan.y)
                    if eps <= 1.0 or not math.isfinite(eps):
                        break
                    if h_try <= control.min_step * (1 + 1e-12):
                        if control.at_min_step == "fail":
                            raise self.at_min_step_failure(eps)
                        rec.at_min_step += 1
                        break
                    rec.rejected += 1
                    saved.restore()
                    plan.y[:], plan.yb[:] = y0, yb0
                    h_try, last = rejected_step(control, h_try, eps), False
                self.t = self.stop_time if last else self.t + h_try
                rec.accepted += 1
                rows.add(plan.y, plan.yb, self.t, h_try)
                if not np.isfinite(plan.y).all():
                    raise self.nonfinite()
                h = pi_step(control, h_try, eps, eps_prev) if math.isfinite(eps) else control.min_step
                eps_prev = eps
                if rec.accepted % self.check_every == 0:
                    check_rows(self.monitors, rows.real, rows.boolean, checked, rows.n)
                    checked = rows.n
                    if self.should_stop is not None and self.should_stop():
                        raise InterruptedError("stop requested")
            check_rows(self.monitors, rows.real, rows.boolean, checked, rows.n)
        finally:
            if saved is not None:
                saved.free()
            steps = rows.step[1: rows.n]
            if len(steps):
                rec.min_h, rec.max_h, rec.mean_h = float(steps.min()), float(steps.max()), float(steps.mean())


def run_adaptive(plan: ExchangePlan, control: StepControl, stop_time: float, bonds: np.ndarray,
                 monitors: list[Monitor], should_stop: Callable[[], bool] | None,
                 info: dict, engine: str = "python") -> Results:
    """Run ``plan`` adaptively (:class:`AdaptiveRun`) and return its results with the ``step`` column; a failure,
    a monitor or a stop request ends the run with its status as in a fixed-step run. ``info``: further
    :class:`~cdpr_cosim.cosim.recorder.RunInfo` fields (sources, ...); ``engine``: who runs the macro steps,
    ``"python"``, ``"native"`` or ``"auto"`` (:func:`~.native_adaptive.adaptive_engine`; bit-identical)."""
    engine, macro_step, loop = adaptive_engine(plan, engine, bonds, control.method)
    run = AdaptiveRun(plan, control, stop_time, bonds, monitors, should_stop, macro_step=macro_step, loop=loop)
    status, reason, failure_time, stopped_by = "completed", "", None, None
    wall, cpu = _time.perf_counter(), _time.thread_time()
    try:
        run.run()
    except MonitorStop as stop:
        status, stopped_by, reason = "failed", "monitor", stop.reason
        run.rows.n = stop.row + 1
        failure_time = float(run.rows.time[stop.row])
    except ComponentError as exc:
        status, reason, failure_time, stopped_by = "failed", str(exc), run.t, "component"
    except (InterruptedError, KeyboardInterrupt):
        status, reason, failure_time = "interrupted", "stop requested", run.t
    wall_time, cpu_time = _time.perf_counter() - wall, _time.thread_time() - cpu
    rows = run.rows
    n = rows.n
    rec = Recorder(plan.real_columns, plan.boolean_columns, max(n - 1, 0))
    rec.real[:n] = rows.real[:n]
    rec.boolean[:n] = rows.boolean[:n]
    rec.rows = n
    inputs = plan.inputs
    info = RunInfo(engine=engine, wall_time=wall_time, cpu_time=cpu_time, steps_done=run.record.accepted,
                   stopped_by=stopped_by, step_control=run.record.as_dict(), **info)
    results = rec.results(plan.start_time, plan.step, (inputs.names, inputs.sources, inputs.injected),
                          {"step": rows.step[:n].copy()}, status, reason, failure_time, info)
    results.time = rows.time[:n].copy()
    return results


def step_summary(results: Results) -> dict[str, float]:
    """The summary's keys of an adaptive run (none for a fixed-step one): steps accepted and rejected, steps
    accepted at min_step over the tolerance, and the smallest, largest and mean step [s]."""
    record = getattr(results.info, "step_control", None)
    if not record:
        return {}
    out = {"step_control_method": record["method"], "steps_accepted": record["accepted"],
           "steps_rejected": record["rejected"], "steps_at_min_step": record["at_min_step"],
           "min_step_taken_s": record["min_step_taken_s"], "max_step_taken_s": record["max_step_taken_s"],
           "mean_step_s": record["mean_step_s"]}
    cap = record["settings"].get("cap_record")
    if cap:  # cap = "stability": the loop's boundary and the cap it set
        out.update(stability_boundary_s=cap["boundary_s"], step_cap_s=cap["cap_s"])
    return out
