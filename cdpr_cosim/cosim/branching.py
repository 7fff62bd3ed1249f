"""Branches of a run: pause a run (the trunk) at exchange points, run a branch from each, go on with the trunk.

The master's whole state at an exchange point t_k, between two exchange steps, is

- every component's FMU state (FMI 2.0 ``fmi2GetFMUstate`` / FMI 3.0 ``fmi3GetFMUstate``);
- the plan's buffers (:class:`~cdpr_cosim.cosim.plan.ExchangePlan`): the output vector ``y`` (with the spare
  slots of frozen inputs, ``y_ext``) and the Boolean outputs ``yb``, the values of every FMI call's block, the
  extrapolators' histories and counts, the gathers' source indices (an event's freeze redirects them) and,
  where events add to them (bias, drift), the injected values;
- the recorder's rows before k, the event runner (pending events, holds, releases, its log) and the number of
  rows the monitors have seen (:class:`RunStart`).

:class:`MasterState` saves the first two and puts them back; :meth:`CoSimulation.run
<cdpr_cosim.cosim.algorithm.CoSimulation.run>` with ``start`` resumes a run from a :class:`RunStart`, and with
``pauses`` (:class:`Pauses`) calls back at given exchange points before the events due there act. A branch is
therefore the run that a fresh co-simulation would do from t_k on, bit for bit: the same FMU states, the same
buffers, the same operations (the chunks the steps run in change no value). The branch writes its rows into
the trunk's recorder from row k on; the trunk, restored, writes them again as it goes on.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cdpr_cosim.cosim.component import FmuComponent
from cdpr_cosim.cosim.events import EventRunner
from cdpr_cosim.cosim.plan import ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder


@dataclass
class RunStart:
    """Where a run resumes: exchange point ``k``, the recorder holding the rows before k (``rec.rows`` of
    them), the event runner as it is at k (None: a run without events), the recorded rows the monitors have
    checked already."""

    k: int
    rec: Recorder
    events: EventRunner | None
    checked: int


class Pauses:
    """Exchange points at which a run calls ``callback(RunStart)`` (in increasing order, each at most once).

    The callback may do anything with the co-simulation (run a branch from there) as long as it leaves the
    FMUs, the plan's buffers and ``rec.rows`` as it found them (:class:`MasterState`). ``visited`` lists the
    points called back, in order."""

    def __init__(self, steps: Sequence[int], callback: Callable[[RunStart], None]) -> None:
        self.steps = sorted(set(int(k) for k in steps))
        self.callback = callback
        self.visited: list[int] = []
        self._next = 0

    def visit(self, here: RunStart, k_next: int) -> int:
        """At the top of the master's loop at ``here.k``: call back when a pause is due there; returns the
        step the engine may run to (``k_next``, or the next pause before it)."""
        k = here.k
        while self._next < len(self.steps) and self.steps[self._next] < k:
            self._next += 1  # a point the run jumped over (it cannot, the boundaries stop at each): skipped
        if self._next < len(self.steps) and self.steps[self._next] == k:
            self._next += 1
            self.visited.append(k)
            self.callback(here)
        if self._next < len(self.steps):
            return min(k_next, self.steps[self._next])
        return k_next


def _buffers(plan: ExchangePlan, injected: bool) -> list[np.ndarray]:
    """The plan's arrays that a step or an event writes (see the module docstring); the injected values only
    with ``injected``."""
    arrays = [plan.y_ext if plan.y_ext is not None else plan.y, plan.yb]
    for block in plan.blocks:
        arrays.append(block.values)
        raw = getattr(block, "raw", None)
        if raw is not None:
            arrays.append(raw)
    for e in plan.extrapolators:
        arrays += [e.history, e.count]
    for g in plan.gathers:
        arrays.append(g.src)
        if injected and g.injected is not None:
            arrays.append(g.injected)
    for e in plan.extrapolators:
        if injected and e.injected is not None:
            arrays.append(e.injected)
    if injected and plan.inputs.injected is not None:
        arrays.append(plan.inputs.injected)
    return arrays


class MasterState:
    """The FMU states and the plan's buffers of a co-simulation at one exchange point (:meth:`save` again
    overwrites them, reusing the FMU state objects); :meth:`restore` puts them back in place (the engines keep
    pointers to the arrays). ``injected``: also save the injected values (needed when what runs in between
    adds a bias or a drift; a few MB for a long run). Raises ComponentError when a component refuses."""

    def __init__(self, plan: ExchangePlan, components: Sequence[FmuComponent], injected: bool = False) -> None:
        self.plan = plan
        self.components = list(components)
        self.injected = injected
        self.fmu: list[ctypes.c_void_p | None] = [None] * len(self.components)
        self.copies: list[np.ndarray] = []
        self.logs: list[int] = []

    def save(self) -> None:
        """Save the current state."""
        for i, c in enumerate(self.components):
            self.fmu[i] = c.get_state(self.fmu[i])
        arrays = _buffers(self.plan, self.injected)
        if len(self.copies) != len(arrays) or any(a.shape != b.shape for a, b in zip(arrays, self.copies, strict=True)):
            self.copies = [a.copy() for a in arrays]
        else:
            for copy, a in zip(self.copies, arrays, strict=True):
                np.copyto(copy, a)
        self.logs = [len(c.log) for c in self.components]

    def restore(self) -> None:
        """Put the saved state back (the components' logs cut back to their length then)."""
        for c, state in zip(self.components, self.fmu, strict=True):
            c.set_state(state)
        for target, copy in zip(_buffers(self.plan, self.injected), self.copies, strict=True):
            np.copyto(target, copy)
        for c, n in zip(self.components, self.logs, strict=True):
            del c.log[n:]

    def free(self) -> None:
        """Free the FMU states."""
        for c, state in zip(self.components, self.fmu, strict=True):
            if state is not None:
                c.free_state(state)
        self.fmu = [None] * len(self.components)
