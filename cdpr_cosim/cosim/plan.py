"""The exchange plan: one exchange step of a co-simulation compiled into a few operations on fixed buffers.

Conventions (row k of the results is the exchange point t_k = t0 + k H):
- every component's outputs are read at t_k; its inputs are set from the outputs they are connected to;
- **Jacobi**: all inputs are set from the outputs at t_k, then every component steps t_k -> t_k+1. A
  direct-feedthrough component (the controller) therefore answers at t_k with the inputs it got at t_k-1:
  the plant applies over [t_k, t_k+1) the command computed from the state at t_k-1 (a one-step delay H).
- **Gauss-Seidel**: components step one after the other in ``order``; each takes its inputs from the latest
  outputs, including those of components already stepped to t_k+1. With the order plant, trajectory,
  controller the plant applies over [t_k, t_k+1) the command computed from the state at t_k: a sampled
  controller with zero-order hold and no delay.

A plan owns the master's buffers: ``y`` (every Real output, in component order), ``yb`` (every Boolean
output), one buffer per gathered input set, and the I/O block of every FMU call
(:meth:`~cdpr_cosim.cosim.component.FmuComponent.io_block`: FMI 2.0 or 3.0, the plan does not care). Its
``ops`` are (op code, argument) pairs over those: GATHER (copy connected outputs into an input buffer, adding
the injected values of that step), SET and GET (one block), DOSTEP (one component).

**Extrapolation** (``extrapolation``: an input's order 1 or 2): an EXTRAP operation instead of GATHER sets
the input over [t_k, t_k+1) to the polynomial through its source's values at the last 2 or 3 exchange points,
evaluated at t_k + H/2 (:func:`_extrapolating_ops`); the first steps of a run use the values there are (hold,
then linear). A component whose inputs all hold keeps the single-rate operations.

**Multi-rate** (a component's own step ``m H``, ``rates[name] = m`` > 1): the plan's ``schedule`` gives every
operation a (period, phase); the engines execute it in exchange step k only when ``k % period == phase``.
A slow component's DOSTEP and GETs run in the last base step of its own step (phase m - 1), stepping
t_k+1-m -> t_k+1 over m H; its input operations run at phase m - 1 too with Gauss-Seidel (it reads the latest
outputs at its place in the order, like a fast one), at phase 0 with Jacobi (the outputs at the start of its
step t_jm). Its outputs therefore change only at the exchange points t_jm and are held in between. With
every rate 1 there is no schedule: the plan is the single-rate one, operation for operation. The engines
(:mod:`~cdpr_cosim.cosim.interpreter`, :mod:`~cdpr_cosim.cosim.native`, :mod:`~cdpr_cosim.cosim.retry`)
execute a plan; they never build one.

**Event overrides** (``overridden``: inputs whose connection a scenario event may fail, :mod:`.events`): each such
input is set through a GATHER with an injected matrix (zeros until an event writes a bias or a drift into its
rows) and has a spare slot after the outputs in ``y_ext`` (the output vector ``y`` is its first part): a freeze
points the gather's source index at the slot, which holds the frozen value, and a release points it back. Both
engines read the same arrays, so an override costs nothing per step and is the same bit for bit. Without
overridden inputs there is no spare slot and every operation is what it was.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cdpr_cosim.cosim.component import FmuComponent, IOBlock
from cdpr_cosim.cosim.connections import Connection, WiringError

#: coupling orders; the first is the default
ALGORITHMS = ("gauss-seidel", "jacobi")

# operation codes of an exchange plan (the same numbers as native/plan.c)
OP_GATHER, OP_SET, OP_GET, OP_DOSTEP = 1, 2, 3, 4
#: a GATHER through an :class:`Extrapolator` (plan.c: 8; 5..7 are the FMI 3.0 variants of SET, GET, DOSTEP)
OP_EXTRAP = 8
#: input extrapolation orders by name: the value set over [t_k, t_k+1) from the last 1, 2 or 3 exchanged values
EXTRAPOLATIONS = {"hold": 0, "linear": 1, "quadratic": 2}

Op = tuple[int, int]


class InjectionError(WiringError):
    """Values injected into an input that no connection feeds."""


@dataclass(frozen=True)
class Injection:
    """Values added to connected inputs at every exchange step (noise, identification impulses).

    ``targets`` are ``(instance, variable)`` inputs fed by a connection; ``values`` has shape
    (n_steps + 1, len(targets)): row k is added to the connection's value over [t_k, t_k+1). ``label`` names
    the recorded columns ``<label>.<instance>.<variable>``.
    """

    label: str
    targets: tuple[tuple[str, str], ...]
    values: np.ndarray


@dataclass
class Gather:
    """Copy connected outputs (indices ``src`` into the output vector) into ``dst``, adding injected rows."""

    dst: np.ndarray
    src: np.ndarray
    injected: np.ndarray | None  # (n_steps + 1, len(dst)) or None
    #: the indices of its inputs among the plan's connected inputs (to refill ``injected``, :meth:`ExchangePlan.reseed`)
    columns: np.ndarray | None = None


@dataclass
class Extrapolator:
    """A GATHER that sets each input to a polynomial through its source's last exchanged values.

    ``history`` (3, n) holds the gathered values of the last three executions (row 0 the latest); ``count``
    (one C long) how many there were (at most 3; 0 after :meth:`ExchangePlan.reset_history`: the next
    execution fills every row with its value). ``weights`` (3, n, 3): with c values known, input j is
    ``w[c-1, j, 0] h0 + w[c-1, j, 1] h1 + w[c-1, j, 2] h2`` (in that order), then the injected row is added.
    """

    dst: np.ndarray
    src: np.ndarray
    injected: np.ndarray | None
    history: np.ndarray
    weights: np.ndarray
    count: np.ndarray
    columns: np.ndarray | None = None


def lagrange_weights(order: int, s: float) -> list[float]:
    """Weights of the values at nodes 0, -1, .., -order (in exchange steps) of the polynomial of that order
    through them, evaluated at ``s`` (exact binary fractions for s = 1/2), padded to 3."""
    if order == 0:
        w = [1.0]
    elif order == 1:
        w = [1.0 + s, -s]
    else:
        w = [(s + 1.0) * (s + 2.0) / 2.0, -s * (s + 2.0), s * (s + 1.0) / 2.0]
    return w + [0.0] * (3 - len(w))


@dataclass(frozen=True)
class EventSlot:
    """Where an overridable input lives in the plan: its ``gather`` and position ``pos`` there, its index
    ``input_index`` among the connected inputs (:class:`InputColumns`), its ``source`` output (index into
    ``y``) and its ``spare`` slot (index into ``y_ext``)."""

    gather: Gather
    pos: int
    input_index: int
    source: int
    spare: int


@dataclass(frozen=True)
class InputColumns:
    """The connected inputs as the recorder derives them: ``names`` (``<instance>.<variable>``), the index
    of each one's source in the output vector, and the values injected over the exchange steps (or None)."""

    names: list[str]
    sources: np.ndarray
    injected: np.ndarray | None


@dataclass
class ExchangePlan:
    """A compiled exchange step (see the module docstring); build one with :func:`build_plan`."""

    components: list[FmuComponent]
    algorithm: str
    step: float
    start_time: float
    n_steps: int
    y: np.ndarray
    yb: np.ndarray
    real_columns: list[str]
    boolean_columns: list[str]
    blocks: list[IOBlock]
    gathers: list[Gather]
    #: block indices of each component's output reads, by component name
    reads: dict[str, list[int]]
    #: the operations that set each component's connected inputs, by component name
    transfers: dict[str, list[Op]]
    inputs: InputColumns
    #: recorded injection columns: name -> values over exchange steps (n_steps + 1,)
    injected_columns: dict[str, np.ndarray]
    ops: list[Op] = dataclasses.field(default_factory=list)
    #: each component's step as a whole number of exchange steps, by name (absent: 1, the base step)
    rates: dict[str, int] = dataclasses.field(default_factory=dict)
    #: per operation of :attr:`ops`, (period, phase): run in exchange step k only when k % period == phase;
    #: None (every rate 1): every operation in every step
    schedule: list[tuple[int, int]] | None = None
    #: the extrapolating gathers (OP_EXTRAP arguments); none when every connection holds
    extrapolators: list[Extrapolator] = dataclasses.field(default_factory=list)
    #: ``y`` followed by one spare slot per overridden input (None without any): what a GATHER indexes
    y_ext: np.ndarray | None = None
    #: the energy corrections of power bonds (OP_CORRECT arguments, :mod:`.correction`); none by default
    corrections: list = dataclasses.field(default_factory=list)
    #: the inputs an event may override, by (instance, variable) (see the module docstring)
    event_slots: dict[tuple[str, str], EventSlot] = dataclasses.field(default_factory=dict)
    #: the injected values as built, before any event wrote into them (:meth:`reset_events`)
    event_pristine: list[tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=list)

    def reset_events(self) -> None:
        """Undo what the events of a previous run wrote (freezes, biases, drifts), in place (the engines hold
        the arrays): every overridable input reads its source again, the injected values are those built."""
        for slot in self.event_slots.values():
            slot.gather.src[slot.pos] = slot.source
        for target, pristine in self.event_pristine:
            np.copyto(target, pristine)
    #: per component with connected inputs: (their indices among the connected inputs, whether anything was
    #: injected into them), the structure :meth:`reseed` keeps
    injection_groups: list[tuple[np.ndarray, bool]] = dataclasses.field(default_factory=list)

    def reseed(self, injections: list[Injection]) -> bool:
        """Replace the injected values (another noise seed) in place, where the plan's operations stay what
        :func:`build_plan` would compile for them: the same inputs injected into. Returns False, changing
        nothing, when they would not (build a new plan then), and for a plan with scenario events (their
        overrides write its arrays while a run goes: a new plan starts clean)."""
        if self.event_slots:
            return False
        index = {name: j for j, name in enumerate(self.inputs.names)}
        columns: dict[str, np.ndarray] = {}
        parts: dict[int, list[np.ndarray]] = {}  # input index -> what is injected into it, in build order
        for injection in injections:
            if injection.values.shape[0] != self.n_steps + 1:
                return False
            for j, (inst, var) in enumerate(injection.targets):
                if f"{inst}.{var}" not in index:
                    return False
                parts.setdefault(index[f"{inst}.{var}"], []).append(injection.values[:, j])
                columns[f"{injection.label}.{inst}.{var}"] = injection.values[:, j]
        if set(columns) != set(self.injected_columns) or (not parts) != (self.inputs.injected is None):
            return False
        if not parts:
            return True
        sums = {}  # input index -> the sum of what is injected into it: ((0.0 + v1) + v2) ..., as build_plan adds
        for k, values in parts.items():
            total = np.add(values[0], 0.0)  # 0.0 + v bit for bit (IEEE addition commutes): -0.0 becomes +0.0
            for v in values[1:]:
                total += v
            sums[k] = total
        nonzero = {k for k, v in sums.items() if v.any()}
        for cols, had in self.injection_groups:
            if any(int(k) in nonzero for k in cols) != had:
                return False
        carriers = [g for g in (*self.gathers, *self.extrapolators) if g.injected is not None]
        if any(g.columns is None for g in carriers):
            return False
        for k, values in sums.items():  # the other columns were zero and stay zero (the same targets)
            self.inputs.injected[:, k] = values
        for g in carriers:
            for j, k in enumerate(g.columns):
                if int(k) in sums:
                    g.injected[:, j] = sums[int(k)]
        self.injected_columns.update(columns)
        return True

    @property
    def order(self) -> list[str]:
        return [c.name for c in self.components]

    def add_block(self, block: IOBlock) -> int:
        """Register an FMU call's block; returns its index for SET/GET operations."""
        self.blocks.append(block)
        return len(self.blocks) - 1

    def read_ops(self) -> list[Op]:
        """GET of every output, in component order."""
        return [(OP_GET, b) for c in self.components for b in self.reads[c.name]]

    def transfer_ops(self) -> list[Op]:
        """Every connected input set from the output vector, in component order."""
        return [op for c in self.components for op in self.transfers[c.name]]

    def with_ops(self, ops: list[Op]) -> ExchangePlan:
        """The same buffers and blocks with other operations per exchange step (e.g. a benchmark's reduced
        step), every one of them run in every step (no schedule); the blocks list is shared, so
        :meth:`add_block` on either adds to both."""
        return dataclasses.replace(self, ops=list(ops), schedule=None)

    def reset_history(self) -> None:
        """Forget the exchanged values of every extrapolator (after initialization: the first step holds)."""
        for e in self.extrapolators:
            e.count[0] = 0

    def span(self, op_index: int) -> int:
        """The number of base steps a DOSTEP at ``op_index`` covers (its component's rate; 1 without a
        schedule)."""
        return 1 if self.schedule is None else self.schedule[op_index][0]

    def call_of(self, op_index: int) -> tuple[FmuComponent, str]:
        """The component and FMI function of operation ``op_index`` of :attr:`ops` (to name a failure)."""
        op, arg = self.ops[op_index]
        if op == OP_DOSTEP:
            return self.components[arg], self.components[arg].step_function
        block = self.blocks[arg]
        return block.component, block.set_function if op == OP_SET else block.get_function

    def nonfinite_outputs(self) -> list[str]:
        """The columns of the Real outputs that are not finite now."""
        return [self.real_columns[i] for i in np.flatnonzero(~np.isfinite(self.y))]


def build_plan(components: dict[str, FmuComponent], order: list[str], connections: list[Connection],
               injections: list[Injection], step: float, start_time: float, n_steps: int,
               algorithm: str, rates: dict[str, int] | None = None,
               extrapolation: dict[tuple[str, str], int] | None = None,
               overridden: Sequence[tuple[str, str]] = ()) -> ExchangePlan:
    """Compile one exchange step of the components (stepped in ``order``) joined by ``connections``.

    ``injections`` add values to connected inputs (every target must be fed by a connection). ``rates``
    gives a component its own step, a whole number of exchange steps (see the module docstring);
    ``extrapolation`` an input (instance, variable) its extrapolation order (0 hold, the default; 1 linear; 2
    quadratic; not with a component that has its own step); ``overridden`` inputs (instance, variable) get an
    :class:`EventSlot` each (events, see the module docstring). Only Real
    connections are supported. Raises ValueError (InjectionError) for what cannot be compiled.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm '{algorithm}' is not one of {ALGORITHMS}")
    rates = check_rates(rates or {}, order, n_steps)
    comps = [components[n] for n in order]
    real_out = [(c.name, v) for c in comps for v in c.names("output") if c.variables[v].type == "Real"]
    bool_out = [(c.name, v) for c in comps for v in c.names("output") if c.variables[v].type == "Boolean"]
    overridden = list(dict.fromkeys(overridden))
    y_ext = np.zeros(len(real_out) + len(overridden)) if overridden else None
    y = np.zeros(len(real_out)) if y_ext is None else y_ext[:len(real_out)]
    yb = np.zeros(max(len(bool_out), 1), dtype=np.int32)
    plan = ExchangePlan(comps, algorithm, step, start_time, n_steps, y, yb, [f"{i}.{v}" for i, v in real_out],
                        [f"{i}.{v}" for i, v in bool_out], [], [], {c.name: [] for c in comps},
                        {c.name: [] for c in comps}, InputColumns([], np.zeros(0, dtype=np.intp), None), {},
                        rates=rates, y_ext=y_ext)
    offset = boffset = 0
    for c in comps:
        names = [v for i, v in real_out if i == c.name]
        if names:
            plan.reads[c.name].append(plan.add_block(c.io_block(names, "Real", y[offset:offset + len(names)])))
            offset += len(names)
        bnames = [v for i, v in bool_out if i == c.name]
        if bnames:
            plan.reads[c.name].append(plan.add_block(c.io_block(bnames, "Boolean", yb[boffset:boffset + len(bnames)])))
            boffset += len(bnames)
    position = {name: k for k, name in enumerate(real_out)}
    source = {(k.dst, k.dst_var): k for k in connections}
    in_names = [(c.name, v) for c in comps for v in c.names("input") if (c.name, v) in source]
    for inst, var in in_names:
        conn = source[(inst, var)]
        if components[conn.src].variables[conn.src_var].type != "Real":
            raise ValueError(f"connection {conn}: only Real connections are supported")
    gather_all = np.array([position[(source[key].src, source[key].src_var)] for key in in_names], dtype=np.intp)
    injected_all = _injected_matrix(plan, injections, in_names, source, n_steps)
    for key in overridden:
        if key not in source:
            raise ValueError(f"an event on {key[0]}.{key[1]}: that input is not fed by a connection")
    if overridden and injected_all is None:
        injected_all = np.zeros((n_steps + 1, len(in_names)))
    plan.inputs = InputColumns([f"{i}.{v}" for i, v in in_names], gather_all, injected_all)
    orders = _orders(extrapolation or {}, in_names, source, rates)
    index = {c.name: k for k, c in enumerate(comps)}
    for c in comps:
        cols = [j for j, (i, _) in enumerate(in_names) if i == c.name]
        if not cols:
            continue
        injected = None if injected_all is None else injected_all[:, cols]
        fresh = [algorithm == "gauss-seidel" and index[source[in_names[j]].src] < index[c.name] for j in cols]
        n_gathers, n_extrapolators = len(plan.gathers), len(plan.extrapolators)
        events_here = [j for j in cols if in_names[j] in overridden]
        if events_here:
            extrapolated = [in_names[j] for j in events_here if orders[j]]
            if extrapolated:
                raise ValueError(f"an event on {extrapolated[0][0]}.{extrapolated[0][1]}: not on an extrapolated input")
            plan.transfers[c.name] = _input_ops(plan, c, [in_names[j][1] for j in cols], gather_all[cols], injected,
                                                force_gather=True)
            g = plan.gathers[-1]
            for j in events_here:
                plan.event_slots[in_names[j]] = EventSlot(g, cols.index(j), j, int(gather_all[j]),
                                                          len(real_out) + overridden.index(in_names[j]))
        elif any(orders[j] and not f for j, f in zip(cols, fresh, strict=True)):
            plan.transfers[c.name] = _extrapolating_ops(plan, c, [in_names[j][1] for j in cols], gather_all[cols],
                                                        injected, [orders[j] for j in cols], fresh)
        else:
            plan.transfers[c.name] = _input_ops(plan, c, [in_names[j][1] for j in cols], gather_all[cols], injected)
        for g in (*plan.gathers[n_gathers:], *plan.extrapolators[n_extrapolators:]):
            g.columns = np.array(cols, dtype=np.intp)
        plan.injection_groups.append((np.array(cols, dtype=np.intp), injected is not None and bool(injected.any())))
    plan.ops, plan.schedule = _step_ops(plan)
    if plan.event_slots:
        carriers = {id(slot.gather): slot.gather.injected for slot in plan.event_slots.values()}
        plan.event_pristine = [(a, a.copy()) for a in (plan.inputs.injected, *carriers.values())]
    return plan


#: the largest component rate (base steps per component step)
MAX_RATE = 1_000_000


def check_rates(rates: dict[str, int], order: list[str], n_steps: int) -> dict[str, int]:
    """The rates > 1 of known components, each an integer in 1..MAX_RATE dividing ``n_steps`` (ValueError)."""
    out = {}
    for name, m in rates.items():
        if name not in order:
            raise ValueError(f"a step for '{name}', which is not a component (known: {', '.join(order)})")
        if isinstance(m, bool) or not isinstance(m, int) or not 1 <= m <= MAX_RATE:
            raise ValueError(f"component '{name}': its rate must be an integer in 1..{MAX_RATE}, got {m!r:.40}")
        if n_steps % m:
            raise ValueError(f"component '{name}': its step of {m} exchange steps does not divide the run's "
                             f"{n_steps} exchange steps")
        if m > 1:
            out[name] = m
    return out


def _orders(extrapolation: dict[tuple[str, str], int], in_names: list[tuple[str, str]], source: dict,
            rates: dict[str, int]) -> list[int]:
    """The extrapolation order of every connected input (ValueError for an unknown input or order, or an
    extrapolation touching a component with its own step)."""
    for key, order in extrapolation.items():
        if key not in source:
            raise ValueError(f"extrapolation on {key[0]}.{key[1]}: that input is not fed by a connection")
        if order not in EXTRAPOLATIONS.values():
            raise ValueError(f"extrapolation order {order!r} on {key[0]}.{key[1]}: not one of 0, 1, 2")
        conn = source[key]
        if order and (conn.src in rates or conn.dst in rates):
            raise ValueError(f"extrapolation on {conn}: not with a component that has its own step (multi-rate)")
    return [extrapolation.get(key, 0) for key in in_names]


def _extrapolating_ops(plan: ExchangePlan, c: FmuComponent, names: list[str], src: np.ndarray,
                       injected: np.ndarray | None, orders: list[int], fresh: list[bool]) -> list[Op]:
    """An EXTRAP into a buffer and one SET: every connected input of ``c`` through one :class:`Extrapolator`.

    The value set over [t_k, t_k+1) is the polynomial through the source's values at t_k, t_k-1 (linear) and
    t_k-2 (quadratic), evaluated at the middle of the step, t_k + H/2 (for a linear signal: its exact mean
    over the step). An input that holds, and one whose source has already stepped to t_k+1 (``fresh``:
    Gauss-Seidel, the source before ``c`` in the order), takes the latest value as it is (weights 1, 0, 0).
    """
    n = len(src)
    weights = np.zeros((3, n, 3))
    for r in range(3):
        for j in range(n):
            weights[r, j] = lagrange_weights(0 if fresh[j] else min(r, orders[j]), 0.5)
    if injected is not None and not injected.any():
        injected = None
    buffer = np.zeros(n)
    plan.extrapolators.append(Extrapolator(buffer, np.ascontiguousarray(src, dtype=np.intp),
                                           None if injected is None else np.ascontiguousarray(injected),
                                           np.zeros((3, n)), np.ascontiguousarray(weights),
                                           np.zeros(1, dtype=np.int64)))
    return [(OP_EXTRAP, len(plan.extrapolators) - 1), (OP_SET, plan.add_block(c.io_block(names, "Real", buffer)))]


def _injected_matrix(plan: ExchangePlan, injections: list[Injection], in_names: list[tuple[str, str]],
                     source: dict, n_steps: int) -> np.ndarray | None:
    """Sum of the injections over exchange steps for every connected input (None without any); fills the
    plan's injected columns."""
    total = None
    for injection in injections:
        for inst, var in injection.targets:
            if (inst, var) not in source:
                raise InjectionError(f"{injection.label} on {inst}.{var}: that input is not fed by a connection")
        if total is None:
            total = np.zeros((n_steps + 1, len(in_names)))
        for j, (inst, var) in enumerate(injection.targets):
            total[:, in_names.index((inst, var))] += injection.values[:, j]
            plan.injected_columns[f"{injection.label}.{inst}.{var}"] = injection.values[:, j]
    return total


def _input_ops(plan: ExchangePlan, c: FmuComponent, names: list[str], src: np.ndarray,
               injected: np.ndarray | None, force_gather: bool = False) -> list[Op]:
    """The operations that set component ``c``'s connected inputs: SETs straight from the output vector
    for up to three contiguous runs with nothing injected (no copy) when each run can be set on its own (FMI
    3.0 sets arrays whole), else a GATHER into a buffer and one SET. ``force_gather``: always the GATHER, with
    its injected matrix even when it is all zeros (events write into it while the run goes)."""
    if injected is not None and not injected.any() and not force_gather:
        injected = None
    runs = np.split(np.arange(len(src)), np.flatnonzero(np.diff(src) != 1) + 1)
    if injected is None and not force_gather and len(runs) <= 3 and (len(runs) == 1 or all(
            c.settable_alone([names[j] for j in run]) for run in runs)):
        ops = []
        for run in runs:
            lo = int(src[run[0]])
            block = c.io_block([names[j] for j in run], "Real", plan.y[lo:lo + len(run)])
            ops.append((OP_SET, plan.add_block(block)))
        return ops
    buffer = np.zeros(len(src))
    plan.gathers.append(Gather(buffer, np.ascontiguousarray(src, dtype=np.intp),
                               None if injected is None else np.ascontiguousarray(injected)))
    return [(OP_GATHER, len(plan.gathers) - 1), (OP_SET, plan.add_block(c.io_block(names, "Real", buffer)))]


def _step_ops(plan: ExchangePlan) -> tuple[list[Op], list[tuple[int, int]] | None]:
    """The operations of one exchange step, in order, and their schedule (None when every rate is 1; see
    the module docstring for the semantics)."""
    tagged: list[tuple[Op, str, bool]] = []  # (operation, component, is an input operation)
    index = {c.name: i for i, c in enumerate(plan.components)}
    names = plan.order
    if plan.algorithm == "jacobi":
        for name in names:
            tagged += [(op, name, True) for op in plan.transfers[name]]
        tagged += [((OP_DOSTEP, index[name]), name, False) for name in names]
        for name in names:
            tagged += [((OP_GET, b), name, False) for b in plan.reads[name]]
    else:
        for name in names:
            tagged += [(op, name, True) for op in plan.transfers[name]]
            tagged.append(((OP_DOSTEP, index[name]), name, False))
            tagged += [((OP_GET, b), name, False) for b in plan.reads[name]]
    ops = [op for op, _, _ in tagged]
    if not plan.rates:
        return ops, None
    schedule = []
    for _, name, is_input in tagged:
        m = plan.rates.get(name, 1)
        schedule.append((m, 0 if m == 1 or (is_input and plan.algorithm == "jacobi") else m - 1))
    return ops, schedule
