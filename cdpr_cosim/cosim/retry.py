"""The retry engine: a discarded exchange step redone in substeps (a scenario's ``[run] on_discard = "retry"``).

Before every exchange step t_k -> t_k + H the state of every component is saved (fmi2GetFMUstate into one
reused buffer per component). When a component answers a doStep with fmi2Discard, every component goes back
to that saved state, the master's output vector goes back to its values at t_k, and the step is redone as m
substeps of H / m, m = 2, 4, 8, ... while H / m >= ``min_step`` and m <= 2**MAX_HALVINGS; a stop request is
honoured between substeps. Every substep runs the same exchange plan (Gauss-Seidel or Jacobi, same order)
with the inputs held at their t_k injected values; only the exchange grid t_k is recorded. When even the
smallest substep is discarded, the run fails with the component's message.

It executes the plan in Python (:mod:`.interpreter`): the native loop has no FMU-state calls.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from dataclasses import dataclass

from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.interpreter import execute, record_row
from cdpr_cosim.cosim.plan import OP_DOSTEP, ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder

FMI2_DISCARD = 2
#: at most 2**20 substeps per exchange step, whatever min_step says
MAX_HALVINGS = 20


class StepInterrupted(Exception):
    """A stop request arrived while a step was being redone; the components are between exchange points."""


@dataclass(frozen=True)
class Retry:
    """One exchange step that was redone: at ``time`` [s], ``substeps`` substeps, after ``instance`` discarded."""

    time: float
    substeps: int
    instance: str


class RetryEngine:
    """Runs a plan in Python, redoing discarded steps (see the module docstring); ``retries`` lists every step
    redone, as :class:`Retry`."""

    name = "python"

    def __init__(self, plan: ExchangePlan, rec: Recorder, min_step: float,
                 should_stop: Callable[[], bool] | None = None) -> None:
        self.plan, self.rec = plan, rec
        self.requested_min_step = min_step
        self.min_step = max(min_step, plan.step / 2**MAX_HALVINGS)
        self.should_stop = should_stop
        self.k = 0
        self.retries: list[Retry] = []

    def _step(self, k: int, t: float, h: float) -> str | None:
        """The plan once from t over h [s]; the name of the component that discarded its doStep, or None."""
        plan = self.plan
        for op, arg in plan.ops:
            if execute(plan, op, arg, k, t, h) == FMI2_DISCARD and op == OP_DOSTEP:
                return plan.components[arg].name
        return None

    def run(self, k0: int, k1: int) -> None:
        plan, rec = self.plan, self.rec
        H, t0 = plan.step, plan.start_time
        states = [ctypes.c_void_p() for _ in plan.components]
        try:
            for k in range(k0, k1):
                self.k = k
                record_row(plan, rec, k)
                t = t0 + k * H
                for c, state in zip(plan.components, states, strict=True):
                    c.get_state(state)
                y0, yb0 = plan.y.copy(), plan.yb.copy()
                who = self._step(k, t, H)
                m = 1
                while who is not None:
                    m *= 2
                    h = H / m
                    if h < self.min_step * (1.0 - 1e-12):
                        c = next(c for c in plan.components if c.name == who)
                        raise ComponentError(who, "fmi2DoStep", FMI2_DISCARD,
                                             f"{c.last_error()} (still discarded with substeps of {2 * h:g} s; "
                                             f"run.min_step = {self.requested_min_step:g} s"
                                             + ("" if self.min_step == self.requested_min_step else
                                                f", at most 2**{MAX_HALVINGS} substeps") + ")")
                    for c, state in zip(plan.components, states, strict=True):
                        c.set_state(state)
                    plan.y[:], plan.yb[:] = y0, yb0
                    culprit = who
                    who = None
                    for j in range(m):
                        if self.should_stop is not None and j % 64 == 0 and self.should_stop():
                            raise StepInterrupted(f"stop requested while redoing the step at t = {t:g} s")
                        who = self._step(k, t + j * h, h)
                        if who is not None:
                            break
                    if who is None:
                        self.retries.append(Retry(t, m, culprit))
        finally:
            for c, state in zip(plan.components, states, strict=True):
                c.free_state(state)
