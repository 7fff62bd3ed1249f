"""Scenario events: a trigger (a time, or a condition on a recorded variable) and actions the master applies
between two exchange steps.

Semantics (``docs/scenarios.md``, ``[[event]]``):

- **Where an event acts.** Every event acts at an exchange point t_k = t0 + k H, after row k is recorded (the
  outputs at t_k) and before step k's operations: what it changes acts over [t_k, t_k+1) and after. Row k itself
  therefore holds the outputs as they were (an input's column shows an override from row k on, since that is the
  value its consumer gets over the step from t_k).
- **Time trigger** ``at = T``: T must be an exchange point of the run, 0 <= T < stop_time, a whole multiple of
  the step (within the relative tolerance of :mod:`cdpr_cosim.timegrid`); any other time is refused. Step k =
  round(T / H).
- **Condition trigger** ``when = "inst.var OP value"`` (OP one of < <= > >=; var any recorded column: an output,
  a Boolean output as 0/1, or a connected input as its consumer gets it, e.g. ``plant.tension[3]``): evaluated
  at every exchange point k = 0 .. n - 1 on the values of row k; the event fires **once**, at the first k at
  which the comparison holds (no hysteresis: it never re-arms). It acts at t_k, the time it records; the
  crossing happened in (t_k-1, t_k] and is located there by linear interpolation of rows k-1 and k where the
  rows allow it (``crossing``, :class:`EventRunner`): an estimate, not a located FMU event.
- **Actions** (several in one event are applied in this order): ``set`` a tunable parameter or an unconnected
  input of an instance; ``freeze`` outputs (every connection out of it holds its value at t_k, for ``duration``
  seconds, a whole number of steps, or to the end); ``bias`` (a constant added to an output as its consumers see
  it, from t_k on) and ``drift`` (a ramp rate [unit/s]: rate * (t_j - t_k) added at t_j >= t_k); ``break_cable
  = i`` (the plant's ``cable_broken[i]`` = 1, cables numbered 1..n as a robot file's ``[[cable]]`` entries and
  the ``tension[i]`` inputs; and the controller's ``cable_lost[i]`` input = 1 where it has one, at the same
  point: its ``cable_loss_delay`` parameter is the detection delay, docs/recovery.md); ``stop`` (the run ends
  at t_k with rows 0..k, status completed).

Both engines run the steps between two event points unchanged; the actions are applied from Python (a set is one
FMI call, an override writes the plan's arrays, :mod:`.plan`), so events give the same rows bit for bit in both.
While a condition is armed the native engine checks it in C after recording each row (a condition on a Real
output; plan.c stops at the step where one holds and the master fires the event there), the Python engine (or
a condition on an input or a Boolean) by one step per engine call (the costs are measured in the README).
:class:`EventRunner` is the runtime; :func:`check_events` the checks that need the FMUs.

Branches from a saved state (FMI get/set FMU state, a later step) fit this design: everything an event changes
on the master's side lives in the plan's arrays (the gathers' ``src`` and ``injected``, ``y_ext``'s spare slots)
and in the runner (its pending events, holds and releases); a branch from exchange point k restores the FMU
states and those arrays as they were at k and runs a runner whose events are due at k or later.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cdpr_cosim.cosim.component import FmuComponent
from cdpr_cosim.cosim.connections import Connection
from cdpr_cosim.cosim.plan import ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder
from cdpr_cosim.timegrid import RELATIVE_TOLERANCE

#: comparison operators of a condition
OPERATORS = ("<=", ">=", "<", ">")
_CONDITION = re.compile(r"^\s*([A-Za-z_][\w-]*)\.(\S+?)\s*(<=|>=|<|>)\s*(\S+)\s*$")


class EventError(ValueError):
    """An event that cannot be applied to the system (an unknown variable, a fixed parameter, ...); the message
    starts with ``[[event]] N:`` (N counts the file's events from 1)."""


@dataclass(frozen=True)
class Condition:
    """``instance.variable OP value``."""

    instance: str
    variable: str
    op: str
    value: float

    @property
    def column(self) -> str:
        return f"{self.instance}.{self.variable}"

    def __str__(self) -> str:
        return f"{self.column} {self.op} {self.value!r}"

    def holds(self, x: float) -> bool:
        return {"<": x < self.value, "<=": x <= self.value, ">": x > self.value, ">=": x >= self.value}[self.op]


def parse_condition(text: str) -> Condition:
    """A condition from its text (ValueError saying what is wrong)."""
    m = _CONDITION.match(text)
    if not m or "=" in m.group(2) or "<" in m.group(2) or ">" in m.group(2):
        raise ValueError(f"condition {text!r:.80} is not \"<instance>.<variable> OP <number>\" with OP one of "
                         f"{', '.join(OPERATORS)}")
    try:
        value = float(m.group(4))
    except ValueError:
        raise ValueError(f"condition {text!r:.80}: {m.group(4)!r:.40} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"condition {text!r:.80}: the value must be finite")
    return Condition(m.group(1), m.group(2), m.group(3), value)


@dataclass(frozen=True)
class Event:
    """One ``[[event]]`` entry, as parsed (``index`` counts from 1 in file order; times in seconds)."""

    index: int
    name: str
    at: float | None = None
    when: Condition | None = None
    set: tuple[tuple[str, float], ...] = ()
    freeze: tuple[str, ...] = ()
    duration: float | None = None
    bias: tuple[tuple[str, float], ...] = ()
    drift: tuple[tuple[str, float], ...] = ()
    break_cable: int | None = None
    stop: bool = False

    @property
    def label(self) -> str:
        return f"[[event]] {self.index}"

    @property
    def trigger(self) -> str:
        return f"at = {self.at!r}" if self.when is None else f"when {self.when}"

    @property
    def action(self) -> str:
        parts = [f"set {k} = {v!r}" for k, v in self.set]
        held = f" for {self.duration!r} s" if self.duration is not None else ""
        parts += [f"freeze {k}{held}" for k in self.freeze]
        parts += [f"bias {k} + {v!r}" for k, v in self.bias]
        parts += [f"drift {k} {v!r}/s" for k, v in self.drift]
        parts += [f"break_cable {self.break_cable}"] if self.break_cable is not None else []
        parts += ["stop"] if self.stop else []
        return "; ".join(parts)

    def to_dict(self) -> dict:
        """The entry in the form the scenario parser reads back to an equal Event."""
        out: dict = {"name": self.name}
        if self.at is not None:
            out["at"] = self.at
        if self.when is not None:
            out["when"] = str(self.when)
        for key in ("set", "bias", "drift"):
            if getattr(self, key):
                out[key] = dict(getattr(self, key))
        if self.freeze:
            out["freeze"] = list(self.freeze)
        if self.duration is not None:
            out["duration"] = self.duration
        if self.break_cable is not None:
            out["break_cable"] = self.break_cable
        if self.stop:
            out["stop"] = True
        return out


def _split(endpoint: str) -> tuple[str, str]:
    inst, _, var = endpoint.partition(".")
    return inst, var


def event_inputs(events: Sequence[Event], connections: Sequence[Connection]) -> list[tuple[str, str]]:
    """The connected inputs the events' freeze, bias and drift act on: every input fed by one of their outputs
    (EventError for an output that feeds no connection)."""
    out: list[tuple[str, str]] = []
    for e in events:
        for endpoint in (*e.freeze, *(k for k, _ in e.bias), *(k for k, _ in e.drift)):
            fed = [(c.dst, c.dst_var) for c in connections if (c.src, c.src_var) == _split(endpoint)]
            if not fed:
                raise EventError(f"{e.label}: {endpoint} is not an output that feeds a connection (freeze, bias and "
                                 "drift act on what an output's consumers see)")
            out += fed
    return list(dict.fromkeys(out))


def _consumers(endpoint: str, connections: Sequence[Connection]) -> list[tuple[str, str]]:
    return [(c.dst, c.dst_var) for c in connections if (c.src, c.src_var) == _split(endpoint)]


def _steps(seconds: float, step: float) -> int | None:
    """``seconds`` as a whole number of exchange steps (of either sign), or None."""
    ratio = seconds / step
    if not math.isfinite(ratio):
        return None
    k = round(ratio)
    if abs(ratio - k) > RELATIVE_TOLERANCE * max(1.0, abs(ratio)):
        return None
    return k


def event_step(e: Event, step: float, n_steps: int) -> int | None:
    """The exchange step of a time event (EventError for a time that is not one of the run's exchange points
    0 .. n - 1); None for a condition."""
    if e.at is None:
        return None
    k = _steps(e.at, step) if math.isfinite(e.at) else None
    if k is None or not 0 <= k < n_steps:
        where = "within the run" if k is not None else "a whole multiple of the step"
        raise EventError(f"{e.label}: at = {e.at!r} s is not {where}: a time event acts at an exchange point "
                         f"0 <= k H < stop_time (H = {step!r} s, {n_steps} steps)")
    return k


def check_events(events: Sequence[Event], components: dict[str, FmuComponent], connections: Sequence[Connection],
                 plan: ExchangePlan) -> None:
    """What the parser cannot know: every named instance and variable exists, a set target is a tunable
    parameter or an unconnected input (the model description's causality and variability), a freeze, bias or
    drift names an output feeding a connection, a condition a recorded column, a cable exists (EventError)."""
    fed = {(c.dst, c.dst_var) for c in connections}
    columns = set(plan.real_columns) | set(plan.boolean_columns) | set(plan.inputs.names)
    for e in events:
        named = [k for k, _ in e.set] + list(e.freeze) + [k for k, _ in e.bias] + [k for k, _ in e.drift]
        if e.when is not None:
            named.append(e.when.column)
        for endpoint in named:
            inst, var = _split(endpoint)
            if inst not in components:
                raise EventError(f"{e.label}: {endpoint}: no instance '{inst}' (instances: {', '.join(components)})")
            if var not in components[inst].variables:
                raise EventError(f"{e.label}: {endpoint}: {inst} ({components[inst].path.name}) has no variable "
                                 f"'{var}'")
        if e.when is not None and e.when.column not in columns:
            raise EventError(f"{e.label}: when: {e.when.column} is not a recorded variable (an output, or an input "
                             "fed by a connection)")
        for endpoint, value in e.set:
            inst, var = _split(endpoint)
            _check_settable(e, components[inst], var, fed)
            _check_range(e, components[inst], var, value)
        for endpoint in (*e.freeze, *(k for k, _ in e.bias), *(k for k, _ in e.drift)):
            inst, var = _split(endpoint)
            if components[inst].variables[var].causality != "output":
                raise EventError(f"{e.label}: {endpoint} is not an output (freeze, bias and drift act on outputs)")
        if e.break_cable is not None:
            plant = components.get("plant")
            name = f"cable_broken[{e.break_cable}]"
            if plant is None or "cable_broken[1]" not in plant.variables:
                raise EventError(f"{e.label}: break_cable: the plant has no cable fault (cable_broken[i]); only "
                                 "the project's plants (rigid and elastic, any number of cables) have one")
            if name not in plant.variables:
                n = sum(1 for v in plant.variables if v.startswith("cable_broken["))
                raise EventError(f"{e.label}: break_cable = {e.break_cable}: the plant has cables 1..{n}")
            _check_settable(e, plant, name, fed)
            told = components.get("controller")
            if told is not None and f"cable_lost[{e.break_cable}]" in told.variables:
                _check_settable(e, told, f"cable_lost[{e.break_cable}]", fed)


def _check_range(e: Event, c: FmuComponent, var: str, value: float) -> None:
    """A set value within the variable's min and max of the model description (EventError)."""
    md = getattr(c, "model_description", None)
    for v in getattr(md, "modelVariables", None) or []:
        if v.name == var:
            low, high = getattr(v, "min", None), getattr(v, "max", None)
            if (low is not None and value < float(low)) or (high is not None and value > float(high)):
                raise EventError(f"{e.label}: set {c.name}.{var} = {value!r}: outside its range [{low}, {high}] "
                                 f"({c.path.name}'s model description)")
            return


def _check_settable(e: Event, c: FmuComponent, var: str, fed: set[tuple[str, str]]) -> None:
    v = c.variables[var]
    if v.type != "Real":
        raise EventError(f"{e.label}: {c.name}.{var} is a {v.type}; an event sets Real variables")
    if v.causality == "parameter" and v.variability == "tunable":
        if c.interface == "model-exchange":
            raise EventError(f"{e.label}: set {c.name}.{var}: a Model Exchange instance takes a tunable parameter "
                             "only in event mode, which the master's integrator does not enter; run it as "
                             "Co-Simulation")
        return
    if v.causality == "input":
        if (c.name, var) in fed:
            raise EventError(f"{e.label}: set {c.name}.{var}: that input is fed by a connection, which overwrites "
                             "it every step; fail the connection with freeze, bias or drift on its source")
        return
    if v.causality == "parameter":
        raise EventError(f"{e.label}: set {c.name}.{var}: a {v.variability} parameter, which the FMU refuses "
                         f"while it runs ({c.path.name}'s model description); only tunable parameters and inputs")
    raise EventError(f"{e.label}: set {c.name}.{var}: an {v.causality}, not a parameter or input")


@dataclass
class Hold:
    """A frozen input: input column ``input_index`` holds ``value`` over exchange steps [k0, k1) (k1 None: to
    the end of the run)."""

    input_index: int
    k0: int
    k1: int | None
    value: float


@dataclass
class EventRunner:
    """The events of one run, bound to its plan and components (:meth:`due` / :meth:`fire` from the master loop).

    ``fired`` is the log: one dict per fired event (index, name, time [s], step, trigger, action, crossing:
    for a condition on a Real output or an unfrozen input with every row recorded, the time [s] at which the
    straight line through its values at t_k-1 and t_k crosses the threshold, in (t_k-1, t_k]; else None).
    """

    events: Sequence[Event]
    plan: ExchangePlan
    components: dict[str, FmuComponent]
    connections: Sequence[Connection]
    #: the run's recorder (optional): with every row recorded, a condition's crossing is located within the step
    rec: Recorder | None = None
    fired: list[dict] = field(default_factory=list)
    holds: list[Hold] = field(default_factory=list)

    def __post_init__(self) -> None:
        plan = self.plan
        self.n = plan.n_steps
        self._time_steps = {e.index: event_step(e, plan.step, self.n) for e in self.events}
        self._pending = [e for e in self.events]
        self._releases: list[tuple[int, tuple[str, str]]] = []  # (step, input) of a freeze with a duration
        self._column = {c: ("real", j) for j, c in enumerate(plan.real_columns)}
        self._column.update({c: ("bool", j) for j, c in enumerate(plan.boolean_columns)})
        self._column.update({c: ("input", j) for j, c in enumerate(plan.inputs.names)})

    def branch(self, extra: Sequence[Event], rec: Recorder | None = None) -> EventRunner:
        """A runner for a branch from here (:mod:`.branching`): this one's state (pending events, holds,
        releases, log) copied, plus the ``extra`` events pending (file order kept: by index); recording into
        ``rec`` (default: this runner's)."""
        events = sorted([*self.events, *extra], key=lambda e: e.index)
        out = EventRunner(events, self.plan, self.components, self.connections, self.rec if rec is None else rec)
        out.fired = [dict(f) for f in self.fired]
        out.holds = list(self.holds)
        out._pending = sorted([*self._pending, *extra], key=lambda e: e.index)
        out._releases = list(self._releases)
        return out

    @property
    def armed(self) -> bool:
        """Is a condition still waiting to fire (the master then runs one step at a time)?"""
        return any(e.when is not None for e in self._pending)

    def native_conditions(self) -> list[tuple[int, str, float]] | None:
        """The armed conditions as (index into the outputs, operator, value) for an engine that checks them
        itself after recording each row (the native engine); None when one of them is on a column that is not
        a Real output (an input, a Boolean): the master then runs one step per engine call."""
        out = []
        for e in self._pending:
            if e.when is not None:
                kind, j = self._column[e.when.column]
                if kind != "real":
                    return None
                out.append((j, e.when.op, e.when.value))
        return out

    def boundary(self, k: int, k_next: int, engine_checks: bool = False) -> int:
        """The step the engine may run to from ``k`` (at most ``k_next``): the next time an event or a release
        is due, or k + 1 while a condition is armed that the engine does not check itself (``engine_checks``:
        it does, and stops at the step where one holds)."""
        if self.armed and not engine_checks:
            return min(k_next, k + 1)
        dues = [self._time_steps[e.index] for e in self._pending if self._time_steps[e.index] is not None]
        dues += [s for s, _ in self._releases]
        later = [s for s in dues if k < s < k_next]
        return min(later, default=k_next)

    def value(self, column: str, k: int) -> float:
        """Column ``column`` of row k as it will be recorded (the plan's buffers at exchange point k)."""
        kind, j = self._column[column]
        plan = self.plan
        if kind == "real":
            return float(plan.y[j])
        if kind == "bool":
            return float(plan.yb[j])
        src = plan.inputs.sources[j]
        source = plan.y[src]
        for h in self.holds:
            if h.input_index == j and h.k0 <= k and (h.k1 is None or k < h.k1):
                source = h.value
        injected = plan.inputs.injected
        return float(source + injected[k, j]) if injected is not None else float(source)

    def fire(self, k: int) -> bool:
        """Apply every event due at exchange point k (releases of freezes first, then the events in file order);
        returns True when one of them stops the run. Raises ComponentError for a set the FMU refuses."""
        for s, key in [r for r in self._releases if r[0] == k]:
            self._release(key, k)
            self._releases.remove((s, key))
        stop = False
        for e in list(self._pending):
            due = self._time_steps[e.index] == k if e.when is None else e.when.holds(self.value(e.when.column, k))
            if not due:
                continue
            self._pending.remove(e)
            t = self.plan.start_time + k * self.plan.step
            self.fired.append({"index": e.index, "name": e.name, "time": t, "step": k, "trigger": e.trigger,
                               "action": e.action, "crossing": self._crossing(e, k)})
            self._apply(e, k)
            stop = stop or e.stop
        return stop

    def _crossing(self, e: Event, k: int) -> float | None:
        """Where the condition's column crossed its threshold between t_k-1 and t_k, by linear interpolation of
        rows k-1 and k (None: a time event, k = 0, rows not all recorded, a Boolean or frozen column)."""
        rec, plan = self.rec, self.plan
        if e.when is None or rec is None or rec.every != 1 or k == 0:
            return None
        kind, j = self._column[e.when.column]
        if kind == "real":
            before = float(rec.real[k - 1, j])
        elif kind == "input" and not any(h.input_index == j for h in self.holds):
            injected = plan.inputs.injected
            source = rec.real[k - 1, plan.inputs.sources[j]]
            before = float(source + injected[k - 1, j]) if injected is not None else float(source)
        else:
            return None
        now = self.value(e.when.column, k)
        if not (math.isfinite(before) and math.isfinite(now)) or now == before:
            return None
        s = (e.when.value - before) / (now - before)
        if not 0.0 <= s <= 1.0:  # it held without crossing (a jump, an override): no location
            return None
        return plan.start_time + (k - 1 + s) * plan.step

    def _apply(self, e: Event, k: int) -> None:
        for endpoint, value in e.set:
            inst, var = _split(endpoint)
            self._set(inst, var, value)
        for endpoint in e.freeze:
            for key in _consumers(endpoint, self.connections):
                self._freeze(key, k, None if e.duration is None else k + _steps(e.duration, self.plan.step))
        for endpoint, b in e.bias:
            for key in _consumers(endpoint, self.connections):
                self._add(key, k, np.full(self.n + 1 - k, b))
        for endpoint, rate in e.drift:
            for key in _consumers(endpoint, self.connections):
                self._add(key, k, rate * (np.arange(self.n + 1 - k) * self.plan.step))
        if e.break_cable is not None:
            self._set("plant", f"cable_broken[{e.break_cable}]", 1.0)
            told = self.components.get("controller")
            if told is not None and f"cable_lost[{e.break_cable}]" in told.variables:
                self._set("controller", f"cable_lost[{e.break_cable}]", 1.0)  # it acts after its cable_loss_delay

    def _set(self, inst: str, var: str, value: float) -> None:
        c = self.components[inst]
        block = c.io_block([var], "Real", np.zeros(1))
        if getattr(block, "raw", None) is not None:  # FMI 3.0 sets an array whole: read the other elements first
            c.check(block.get(), block.get_function)
        block.values[0] = value
        c.check(block.set(), block.set_function)

    def _freeze(self, key: tuple[str, str], k: int, k1: int | None) -> None:
        slot = self.plan.event_slots[key]
        if slot.gather.src[slot.pos] == slot.spare:  # frozen already: the first freeze holds
            return
        value = float(self.plan.y[slot.source])
        self.plan.y_ext[slot.spare] = value
        slot.gather.src[slot.pos] = slot.spare
        self.holds.append(Hold(slot.input_index, k, k1, value))
        if k1 is not None and k1 < self.n:
            self._releases.append((k1, key))

    def _release(self, key: tuple[str, str], k: int) -> None:
        slot = self.plan.event_slots[key]
        slot.gather.src[slot.pos] = slot.source

    def _add(self, key: tuple[str, str], k: int, values: np.ndarray) -> None:
        """Add ``values`` (rows k .. n) to what the consumer of ``key`` gets, and to its recorded column."""
        slot = self.plan.event_slots[key]
        slot.gather.injected[k:, slot.pos] += values
        self.plan.inputs.injected[k:, slot.input_index] += values
