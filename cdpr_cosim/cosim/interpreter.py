"""The Python engine: executes an exchange plan operation by operation (the reference for native/plan.c).

Every engine has the same small interface (see :mod:`cdpr_cosim.cosim.engines`): ``run(k0, k1)`` executes
exchange steps k0 .. k1 - 1, recording row k (the outputs at t_k) before step k, and raises
:class:`~cdpr_cosim.cosim.component.ComponentError` for a failed FMU call or a non-finite output; ``k`` is
the step in progress (the failed one after an error).
"""

from __future__ import annotations

import numpy as np

from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.correction import OP_CORRECT, correct
from cdpr_cosim.cosim.plan import OP_DOSTEP, OP_EXTRAP, OP_GATHER, OP_SET, ExchangePlan, Extrapolator
from cdpr_cosim.cosim.recorder import Recorder


def execute(plan: ExchangePlan, op: int, arg: int, k: int, t: float, h: float | None = None, span: int = 1) -> int:
    """One operation of exchange step ``k`` at time ``t`` [s] (DOSTEP over ``h``, default the plan's step).

    ``span`` > 1: a DOSTEP of a component with its own step of ``span`` exchange steps, run in the last of
    them (:mod:`.plan`): it steps from t0 + (k + 1 - span) H over span H, whatever ``t`` is.
    Returns the FMI status of a DOSTEP (OK or Warning, or Discard when ``h`` is given: the caller decides);
    raises :class:`ComponentError` for any other failed call."""
    if op == OP_GATHER:
        g = plan.gathers[arg]
        np.take(plan.y if plan.y_ext is None else plan.y_ext, g.src, out=g.dst)
        if g.injected is not None:
            g.dst += g.injected[k]
        return 0
    if op == OP_EXTRAP:
        extrapolate(plan, plan.extrapolators[arg], k)
        return 0
    if op == OP_CORRECT:
        correct(plan, arg)
        return 0
    if op == OP_DOSTEP:
        c = plan.components[arg]
        if span > 1:
            status = c.do_step(plan.start_time + (k + 1 - span) * plan.step, plan.step * span)
        else:
            status = c.do_step(t, plan.step if h is None else h)
        if status > 1 and not (h is not None and status == 2):
            c.check(status, c.step_function)
        return status
    block = plan.blocks[arg]
    status = block.set() if op == OP_SET else block.get()
    if status > 1:
        block.component.check(status, block.set_function if op == OP_SET else block.get_function)
    return status


def extrapolate(plan: ExchangePlan, e: Extrapolator, k: int) -> None:
    """The EXTRAP operation (plan.c does the same arithmetic in the same order): push the gathered values into
    the history, then the weighted sum of the history plus the injected row of step k."""
    hist = e.history
    if e.count[0] == 0:
        hist[:] = np.take(plan.y, e.src)
    else:
        hist[2] = hist[1]
        hist[1] = hist[0]
        np.take(plan.y, e.src, out=hist[0])
    e.count[0] = min(int(e.count[0]) + 1, 3)
    w = e.weights[e.count[0] - 1]
    np.multiply(w[:, 0], hist[0], out=e.dst)
    e.dst += w[:, 1] * hist[1]
    e.dst += w[:, 2] * hist[2]
    if e.injected is not None:
        e.dst += e.injected[k]


def record_row(plan: ExchangePlan, rec: Recorder, k: int) -> None:
    """Record the outputs as row k // every when step k is a recorded one; a non-finite output fails the run
    (after its row is kept, so the failure can be seen)."""
    if k % rec.every:
        return
    row = k // rec.every
    rec.real[row] = plan.y
    if plan.boolean_columns:
        rec.boolean[row] = plan.yb
    rec.rows = row + 1
    if not np.isfinite(plan.y).all():
        bad = plan.nonfinite_outputs()
        raise ComponentError(bad[0].split(".")[0], "output", 3, f"non-finite output(s) {', '.join(bad)}")


class PythonEngine:
    """Runs a plan in Python, bit for bit what the native engine does."""

    name = "python"

    def __init__(self, plan: ExchangePlan, rec: Recorder) -> None:
        self.plan, self.rec = plan, rec
        self.k = 0

    def run(self, k0: int, k1: int) -> None:
        plan, rec = self.plan, self.rec
        ops = plan.ops
        H, t0 = plan.step, plan.start_time
        if plan.schedule is not None:
            self._run_scheduled(k0, k1)
            return
        for k in range(k0, k1):
            self.k = k
            record_row(plan, rec, k)
            t = t0 + k * H
            for op, arg in ops:
                execute(plan, op, arg, k, t)

    def _run_scheduled(self, k0: int, k1: int) -> None:
        """:meth:`run` for a multi-rate plan: an operation runs in step k when k % period == phase."""
        plan, rec = self.plan, self.rec
        H, t0 = plan.step, plan.start_time
        scheduled = [(op, arg, period, phase) for (op, arg), (period, phase) in
                     zip(plan.ops, plan.schedule, strict=True)]
        for k in range(k0, k1):
            self.k = k
            record_row(plan, rec, k)
            t = t0 + k * H
            for op, arg, period, phase in scheduled:
                if period == 1 or k % period == phase:
                    execute(plan, op, arg, k, t, span=period)
