"""The master algorithm: a fixed exchange step, Jacobi or Gauss-Seidel coupling (semantics: :mod:`.plan`).

:class:`CoSimulation` sets a run up (checks the wiring, turns the noise into injections, compiles the exchange
plan, binds the monitors), initializes the components, and runs the status loop: chunks of steps executed by
an engine (:mod:`.engines`), the monitors checked on the recorded rows after every chunk, and whatever ends the
run (completion, a failed FMU call, a violated limit, a stop request) turned into a status. Before the first
step the connections are propagated len(components) times, so that feedthrough chains start consistent (as
libcosim's initialization does).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cdpr_cosim.cosim.adaptive import bond_indices, run_adaptive
from cdpr_cosim.cosim.branching import Pauses, RunStart
from cdpr_cosim.cosim.component import ComponentError, FmuComponent
from cdpr_cosim.cosim.connections import Connection, check_connections
from cdpr_cosim.cosim.correction import CORRECTIONS, add_energy_correction, reset_corrections
from cdpr_cosim.cosim.engines import ENGINES, Engine, check_engine, make_engine, prepare
from cdpr_cosim.cosim.events import Event, EventRunner, check_events, event_inputs
from cdpr_cosim.cosim.interpreter import execute, record_row
from cdpr_cosim.cosim.model_exchange import ModelExchangeComponent
from cdpr_cosim.cosim.monitors import Monitor, MonitorStop, check_rows
from cdpr_cosim.cosim.noise import NoiseSpec, NoiseSpecError, generate
from cdpr_cosim.cosim.pacing import Pacer, chunk_steps
from cdpr_cosim.cosim.plan import ALGORITHMS, ExchangePlan, Injection, build_plan
from cdpr_cosim.cosim.premises import check_premises
from cdpr_cosim.cosim.recorder import Recorder, Results, RunInfo
from cdpr_cosim.cosim.retry import StepInterrupted
from cdpr_cosim.cosim.step_control import StepControl, check_plan
from cdpr_cosim.system.bonds import PowerBond, power_bonds
from cdpr_cosim.timegrid import whole_multiple

__all__ = ["ALGORITHMS", "ENGINES", "CoSimulation", "RunInterrupted", "whole_steps"]


class RunInterrupted(Exception):
    """Raised by a stop request (Ctrl-C, SIGTERM) inside the loop; the master records and stops."""


def whole_steps(stop_time: float, step: float, where: str = "simulation") -> int:
    """Number of exchange steps; refuses a stop time that is not a whole multiple of the step."""
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"{where}: step must be a positive number of seconds, not {step}")
    n = whole_multiple(stop_time, step)
    if n is None:
        raise ValueError(f"{where}: stop_time {stop_time:g} s is not a whole multiple of the step {step:g} s")
    return n


#: at most this many exchange steps in a run, and this many recorded rows (the recorder's arrays are allocated
#: for the whole run: about 1 GB for the closed loop's columns at MAX_ROWS)
MAX_STEPS = 10_000_000
MAX_ROWS = 2_000_000


def check_size(n_steps: int, record_every: int) -> None:
    """Refuse (ValueError) a run longer than MAX_STEPS exchange steps, a ``record_every`` that is not an integer
    in 1..MAX_STEPS (it reaches the native loop as a C long), or more than MAX_ROWS recorded rows."""
    if n_steps > MAX_STEPS:
        raise ValueError(f"{n_steps} exchange steps; at most {MAX_STEPS} are allowed")
    if isinstance(record_every, bool) or not isinstance(record_every, int) or not 1 <= record_every <= MAX_STEPS:
        raise ValueError(f"record_every must be an integer in 1..{MAX_STEPS}, got {record_every!r:.40}")
    if n_steps // record_every + 1 > MAX_ROWS:
        raise ValueError(f"{n_steps // record_every + 1} recorded rows; at most {MAX_ROWS} are allowed")


def noise_injections(noise: list[NoiseSpec], connections: list[Connection], step: float,
                     n_steps: int) -> list[Injection]:
    """The noise of a run as injections over its n_steps + 1 exchange points (stream i for noise spec i)."""
    fed = {(k.dst, k.dst_var) for k in connections}
    injections = []
    for stream, spec in enumerate(noise):
        mirrored = tuple((inst, var) for _, inst, var in spec.mirrors)
        for inst, var in spec.targets + mirrored:
            if (inst, var) not in fed:
                raise NoiseSpecError(f"noise on {inst}.{var}: that input is not fed by a connection")
        values = generate(spec, step, n_steps + 1, stream)
        if spec.mirrors:
            values = np.hstack([values, values[:, [j for j, _, _ in spec.mirrors]]])
        injections.append(Injection("noise", tuple(spec.targets) + mirrored, values))
    return injections


def column_units(components: dict, columns: list[str]) -> dict[str, str]:
    """The unit of ``time`` (s) and of every recorded column ``<instance>.<variable>`` (a noise column
    ``noise.<instance>.<variable>`` has its input's) as the component declares it; "" for none."""
    units = {"time": "s"}
    for column in columns:
        instance, _, name = column.removeprefix("noise.").partition(".")
        variable = getattr(components.get(instance), "variables", {}).get(name)
        units[column] = (variable.unit or "") if variable is not None else ""
    return units


@dataclass
class CoSimulation:
    """A configured co-simulation: components, connections, noise, exchange step, coupling order.

    ``order`` is the stepping order (Gauss-Seidel) and the component order everywhere else. ``engine``
    chooses who executes the exchange plan: ``native`` (a small C loop calling the FMUs' functions
    directly), ``python`` (the same plan interpreted in Python) or ``auto`` (native when it can be built).
    ``injections`` add further values to connections (e.g. identification impulses), like the noise.
    After construction, :attr:`plan` is the compiled exchange step.
    """

    components: dict[str, FmuComponent]
    connections: list[Connection]
    step: float
    stop_time: float
    algorithm: str = "gauss-seidel"
    order: list[str] | None = None
    noise: list[NoiseSpec] = field(default_factory=list)
    record_every: int = 1
    start_time: float = 0.0
    engine: str = "auto"
    #: limits checked on the recorded rows after every chunk (cosim.monitors); a violation fails the run
    monitors: list[Monitor] = field(default_factory=list)
    #: "stop" (a discarded doStep fails the run) or "retry" (cosim.retry; runs the Python engine)
    on_discard: str = "stop"
    min_step: float | None = None
    injections: list[Injection] = field(default_factory=list)
    #: a component's own step as a whole number of exchange steps (multi-rate, see :mod:`.plan`), by name
    rates: dict[str, int] = field(default_factory=dict)
    #: an input's (instance, variable) extrapolation order: 0 hold (default), 1 linear, 2 quadratic (:mod:`.plan`)
    extrapolation: dict[tuple[str, str], int] = field(default_factory=dict)
    #: simulated seconds per wall second (real-time pacing, :mod:`.pacing`); None: as fast as possible
    real_time_factor: float | None = None
    #: scenario events (:mod:`.events`): applied between exchange steps, in both engines alike
    events: list[Event] = field(default_factory=list)
    #: an adaptive exchange step (:mod:`.step_control`, run by :mod:`.adaptive`); None: the fixed step ``step``
    step_control: StepControl | None = None
    #: "none" or "energy": the power bonds' energy-conserving input correction (:mod:`.correction`)
    correction: str = "none"
    #: the scenario's ``[[bond]]`` declarations, (force output, velocity output) pairs; empty: the bonds the
    #: units give (:func:`cdpr_cosim.system.bonds.power_bonds`)
    declared_bonds: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm '{self.algorithm}' is not one of {ALGORITHMS}")
        check_engine(self.engine, self.on_discard)
        self.n_steps = whole_steps(self.stop_time - self.start_time, self.step)
        check_size(self.n_steps, self.record_every)
        check_connections(self.components, self.connections)
        self.order = list(self.order or self.components)
        if sorted(self.order) != sorted(self.components):
            raise ValueError(f"order {self.order} must list each component once: {list(self.components)}")
        check_premises(self.components, self.connections, self.algorithm, self.extrapolation)
        injections = noise_injections(self.noise, self.connections, self.step, self.n_steps) + self.injections
        self.plan: ExchangePlan = build_plan(self.components, self.order, self.connections, injections, self.step,
                                             self.start_time, self.n_steps, self.algorithm, self.rates,
                                             self.extrapolation, event_inputs(self.events, self.connections))
        if self.correction not in CORRECTIONS:
            raise ValueError(f"correction '{self.correction}' is not one of {CORRECTIONS}")
        if self.declared_bonds:
            _ = self.wiring_bonds  # the declarations checked now: ValueError
        if self.correction == "energy":
            add_energy_correction(self.plan, self.wiring_bonds, self.extrapolation)
        check_engine(self.engine, self.on_discard, self.plan)
        if self.events:
            check_events(self.events, self.components, self.connections, self.plan)
            EventRunner(self.events, self.plan, self.components, self.connections)  # the times: refused now
        for monitor in self.monitors:
            monitor.bind(self.real_columns, self.boolean_columns)
        if self.step_control is not None:
            self.bonds = bond_indices(self.wiring_bonds, self.real_columns)
            check_plan(self.step_control, rates=self.rates, extrapolation=self.extrapolation, events=self.events,
                       injections=injections, record_every=self.record_every, on_discard=self.on_discard,
                       real_time_factor=self.real_time_factor, n_bonds=len(self.bonds),
                       states=not any(isinstance(c, ModelExchangeComponent) for c in self.components.values()),
                       correction=self.correction)

    @functools.cached_property
    def wiring_bonds(self) -> list[PowerBond]:
        """The wiring's power bonds, found once: the declared ones (checked against the wiring and the units,
        ValueError naming ``[[bond]] k``) or, without declarations, those the FMUs' units give
        (:func:`cdpr_cosim.system.bonds.power_bonds`)."""
        return power_bonds(self.components, self.connections, self.declared_bonds)

    def reseed(self, noise: list[NoiseSpec]) -> CoSimulation:
        """This co-simulation with ``noise`` instead of its own (another seed, say): the compiled plan's injected
        values replaced in place where its operations stay the same (:meth:`ExchangePlan.reseed`), else a new
        co-simulation of the same components. Either way the same run as a fresh one with that noise."""
        injections = noise_injections(noise, self.connections, self.step, self.n_steps) + self.injections
        if self.plan.reseed(injections):
            self.noise = list(noise)
            return self
        return dataclasses.replace(self, noise=list(noise))

    @property
    def real_columns(self) -> list[str]:
        return self.plan.real_columns

    @property
    def boolean_columns(self) -> list[str]:
        return self.plan.boolean_columns

    def initialize(self) -> None:
        """Initialize every component and propagate the connections until feedthrough chains are consistent."""
        for name in self.order:
            self.components[name].initialize(self.start_time, self.stop_time)
        plan = self.plan
        reads, transfers = plan.read_ops(), plan.transfer_ops()
        for op, arg in reads:
            execute(plan, op, arg, 0, self.start_time)
        for _ in range(len(self.order)):
            for op, arg in transfers + reads:
                execute(plan, op, arg, 0, self.start_time)
        plan.reset_history()  # the propagation is not an exchange: extrapolation starts from the first step
        reset_corrections(plan)  # the bonds' residuals count from here
        prepare(self.engine, self.on_discard)  # build and load the native executor now, not inside run()

    def recorder(self, every: int | None = None) -> Recorder:
        """Storage for this run's rows (every ``every``-th exchange point, default ``record_every``)."""
        return Recorder(self.real_columns, self.boolean_columns, self.n_steps,
                        self.record_every if every is None else every)

    def run(self, progress: Callable[[int, int], None] | None = None, progress_every: int = 1000,
            should_stop: Callable[[], bool] | None = None, start: RunStart | None = None,
            pauses: Pauses | None = None, reuse: bool = False) -> Results:
        """Run from start_time to stop_time; always returns the results recorded so far, with a status.

        The steps run in chunks of ``progress_every``; after each chunk ``progress(k, n_steps)`` is called and
        ``should_stop()`` polled. A component failure, a non-finite output, or an interruption ends the run
        with status ``failed`` or ``interrupted`` instead of raising; the rows recorded up to then are kept.

        Branches (:mod:`.branching`): ``start`` resumes a run at exchange point ``start.k`` with its recorder,
        event runner and monitor count (the plan's arrays and the FMUs as they were there: the caller's job);
        ``pauses`` calls its callback at each of its exchange points, before the events due there act.

        ``reuse``: the recorder and the native engine of the previous run with ``reuse`` serve again (a census
        runs seed after seed: no new arrays to allocate and fill, no engine to build); that run's
        :class:`Results` are then overwritten, so read them before the next run.
        """
        if self.step_control is not None:
            if start is not None or pauses is not None:
                raise ValueError("a run with step control cannot be resumed or paused (branching studies need a "
                                 "fixed step)")
            return self._run_adaptive(should_stop)
        n = self.n_steps
        status, reason, failure_time = "completed", "", None
        if start is None:
            self.plan.reset_events()  # a second run of this co-simulation starts without the first one's events
        rec, engine = self._buffers(should_stop, reuse) if start is None else (start.rec, None)
        if engine is None:
            engine = make_engine(self.plan, rec, self.engine, self.on_discard, self.min_step, should_stop)
        if self.monitors:  # a violation is found at most one chunk late: keep chunks short
            progress_every = max(1, min(progress_every, 100))
        pacer = None
        if self.real_time_factor is not None:
            progress_every = max(1, min(progress_every, chunk_steps(self.step, self.real_time_factor)))
        wall, cpu = _time.perf_counter(), _time.thread_time()
        if self.real_time_factor is not None:
            pacer = Pacer(self.real_time_factor, self.step, wall, progress_every, should_stop)
        k = 0 if start is None else start.k
        checked = 0 if start is None else start.checked  # recorded rows the monitors have seen
        stopped_by = None
        events = EventRunner(self.events, self.plan, self.components, self.connections, rec) if self.events else None
        if start is not None:
            events = start.events
        stop_event = False
        try:
            while k < n:
                k_next = min(n, k + progress_every)
                if pauses is not None:
                    k_next = pauses.visit(RunStart(k, rec, events, checked), k_next)
                if events is not None:  # the events due at t_k act before step k, then the engine runs to the next
                    engine.k = k
                    if events.fire(k):
                        stop_event = True
                        break
                    conditions = events.native_conditions() if hasattr(engine, "set_conditions") else None
                    if conditions is not None:
                        engine.set_conditions(conditions)
                    k_next = events.boundary(k, k_next, engine_checks=conditions is not None)
                engine.run(k, k_next)
                if events is not None and getattr(engine, "stopped_at", None) is not None:
                    k_next = engine.stopped_at  # a condition holds there: the next turn fires it
                check_rows(self.monitors, rec.real, rec.boolean, checked, rec.rows)
                checked = rec.rows
                k = engine.k = k_next
                if pacer is not None:
                    pacer.after(k)
                if progress is not None:
                    progress(k, n)
                if should_stop is not None and k < n and should_stop():
                    raise RunInterrupted("stop requested")
            record_row(self.plan, rec, k if stop_event else n)
            check_rows(self.monitors, rec.real, rec.boolean, checked, rec.rows)
            if stop_event:
                reason = f"stopped by [[event]] {events.fired[-1]['index']} at t = {events.fired[-1]['time']!r} s"
        except MonitorStop as stop:
            status, stopped_by = "failed", "monitor"
            reason, failure_time, k = self._monitor_stop(rec, stop)
        except ComponentError as exc:
            k = engine.k
            status, reason, failure_time = "failed", str(exc), self.start_time + k * self.step
            stopped_by = "component"
            # blame the source first
            if exc.function.startswith(("fmi2Set", "fmi3Set")) and self.plan.nonfinite_outputs():
                reason = f"non-finite output(s) {', '.join(self.plan.nonfinite_outputs())}, refused downstream: {exc}"
            try:  # a limit violated before the failure is the first cause
                check_rows(self.monitors, rec.real, rec.boolean, checked, rec.rows)
            except MonitorStop as stop:
                status, stopped_by = "failed", "monitor"
                reason, failure_time, k = self._monitor_stop(rec, stop)
        except RunInterrupted:  # between two chunks: the state at t_k is complete and worth its row
            status, reason, failure_time = "interrupted", "stop requested (SIGTERM)", self.start_time + k * self.step
            record_row(self.plan, rec, k)
        except (KeyboardInterrupt, StepInterrupted) as exc:
            k = engine.k
            status = "interrupted"
            reason = "interrupted by the user (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else str(exc)
            # no extra row (the state may be mid-step): the failure time is that of the last recorded row
            failure_time = self.start_time + max(rec.rows - 1, 0) * rec.every * self.step
        wall_time = _time.perf_counter() - wall
        info = RunInfo(engine=engine.name, wall_time=wall_time, cpu_time=_time.thread_time() - cpu, steps_done=k,
                       stopped_by=stopped_by,
                       retries=list(getattr(engine, "retries", [])),
                       real_time=None if pacer is None else pacer.record(k, wall_time),
                       sources={f"{c.dst}.{c.dst_var}": f"{c.src}.{c.src_var}" for c in self.connections},
                       events=[] if events is None else list(events.fired))
        inputs = self.plan.inputs
        holds: dict[int, list[tuple[int, int | None, float]]] = {}
        for h in [] if events is None else events.holds:
            holds.setdefault(h.input_index, []).append((h.k0, h.k1, h.value))
        results = rec.results(self.start_time, self.step, (inputs.names, inputs.sources, inputs.injected),
                              self.plan.injected_columns, status, reason, failure_time, info, holds)
        key = tuple(results.columns)
        if getattr(self, "_units", (None,))[0] != key:  # the same columns run after run (a census): looked up once
            self._units = (key, column_units(self.components, results.columns))
        info.units = dict(self._units[1])
        return results

    def _buffers(self, should_stop: Callable[[], bool] | None, reuse: bool) -> tuple[Recorder, Engine | None]:
        """A recorder for a run from the start, and its engine where the last run with ``reuse`` left one (the
        native engine, whose only state is its step, pointing at that recorder's rows; None: make one)."""
        kept = getattr(self, "_kept", None)
        if reuse and kept is not None and kept[1].plan is self.plan and should_stop is None:
            rec, engine = kept
            rec.rows, engine.k = 0, 0
            return rec, engine
        rec = self.recorder()
        if not reuse:
            return rec, None
        engine = make_engine(self.plan, rec, self.engine, self.on_discard, self.min_step, should_stop)
        self._kept = (rec, engine) if engine.name == "native" and should_stop is None else None
        return rec, engine

    def _run_adaptive(self, should_stop: Callable[[], bool] | None) -> Results:
        """The run with an adaptive exchange step (:func:`.adaptive.run_adaptive`)."""
        sources = {f"{c.dst}.{c.dst_var}": f"{c.src}.{c.src_var}" for c in self.connections}
        results = run_adaptive(self.plan, self.step_control, self.stop_time, self.bonds, self.monitors, should_stop,
                               {"sources": sources}, self.engine)
        results.info.units = column_units(self.components, results.columns)
        results.info.units["step"] = "s"
        return results

    def _monitor_stop(self, rec: Recorder, stop: MonitorStop) -> tuple[str, float, int]:
        """A monitor stopped the run at recorded row ``stop.row``: keep the rows up to it (the violating row
        included); returns (reason, failure time [s] of that row, exchange steps done up to it)."""
        rec.rows = stop.row + 1
        return stop.reason, self.start_time + stop.row * rec.every * self.step, stop.row * rec.every

    def close(self) -> None:
        for c in self.components.values():
            c.close()
