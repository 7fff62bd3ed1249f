"""Retry of a discarded exchange step (a scenario's ``[run] on_discard = "retry"``), in the Python engine.

Before every exchange step t_k -> t_k + H the state of every component is saved (fmi2GetFMUstate into one
reused buffer per component). When a component answers a doStep with fmi2Discard, every component goes back
to that saved state, the master's output vector goes back to its values at t_k, and the step is redone as m
substeps of H / m, m = 2, 4, 8, ... while H / m >= ``min_step``. Every substep runs the same exchange plan
(Gauss-Seidel or Jacobi, same order) with the inputs held at their t_k noise sample; only the exchange grid
t_k is recorded. When even the smallest substep is discarded, the run fails with the component's message.

The native engine cannot do this (it has no FMU-state calls), which is why "retry" runs the Python engine.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import TYPE_CHECKING

from cdpr_cosim.cosim.component import ComponentError

if TYPE_CHECKING:
    from cdpr_cosim.cosim.algorithm import CoSimulation
    from cdpr_cosim.cosim.recorder import Recorder

FMI2_DISCARD = 2


@dataclass(frozen=True)
class Retry:
    """One exchange step that was redone: at ``time`` [s], ``substeps`` substeps, after ``instance`` discarded."""

    time: float
    substeps: int
    instance: str


class _Saved:
    """One reusable FMU-state buffer per component."""

    def __init__(self, cosim: CoSimulation) -> None:
        self.components = [cosim.components[n] for n in cosim.order]
        self.states = [ctypes.c_void_p() for _ in self.components]
        for c in self.components:
            for name in ("fmi2GetFMUstate", "fmi2FreeFMUstate"):
                fn = getattr(c.dll, name)
                fn.argtypes, fn.restype = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p)], ctypes.c_int
            c.dll.fmi2SetFMUstate.argtypes, c.dll.fmi2SetFMUstate.restype = [ctypes.c_void_p, ctypes.c_void_p], \
                ctypes.c_int

    def save(self) -> None:
        for c, state in zip(self.components, self.states, strict=True):
            c.check(c.dll.fmi2GetFMUstate(c.handle, ctypes.byref(state)), "fmi2GetFMUstate")

    def restore(self) -> None:
        for c, state in zip(self.components, self.states, strict=True):
            c.check(c.dll.fmi2SetFMUstate(c.handle, state), "fmi2SetFMUstate")

    def free(self) -> None:
        for c, state in zip(self.components, self.states, strict=True):
            if state.value is not None and not c.closed:
                c.dll.fmi2FreeFMUstate(c.handle, ctypes.byref(state))


def _step(cosim: CoSimulation, ops: list[tuple[int, int]], k: int, t: float, h: float) -> str | None:
    """The plan once from t over h; the name of the component that discarded its doStep, or None."""
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP

    for op, arg in ops:
        if op == OP_DOSTEP:
            c = cosim.components[cosim.order[arg]]
            status = c.do_step(t, h)
            if status == FMI2_DISCARD:
                return c.name
            if status > 1:
                c.check(status, "fmi2DoStep")
        else:
            cosim._execute(op, arg, k, t)
    return None


def run_with_retry(cosim: CoSimulation, rec: Recorder, k0: int, k1: int, min_step: float) -> None:
    """Exchange steps k0 .. k1 - 1 like the Python engine, redoing a discarded step with substeps (see the module
    docstring); appends a :class:`Retry` to ``cosim.retries`` for every step redone."""
    ops = cosim.plan()
    H, t0 = cosim.step, cosim.start_time
    saved = _Saved(cosim)
    try:
        for k in range(k0, k1):
            cosim._k = k
            cosim._record(rec, k)
            t = t0 + k * H
            saved.save()
            y0, yb0 = cosim.y.copy(), cosim.yb.copy()
            who = _step(cosim, ops, k, t, H)
            m = 1
            while who is not None:
                m *= 2
                h = H / m
                if h < min_step * (1.0 - 1e-12):
                    c = cosim.components[who]
                    raise ComponentError(who, "fmi2DoStep", FMI2_DISCARD,
                                         f"{c._last_error()} (still discarded with substeps of {2 * h:g} s; "
                                         f"run.min_step = {min_step:g} s)")
                saved.restore()
                cosim.y[:], cosim.yb[:] = y0, yb0
                culprit = who
                who = None
                for j in range(m):
                    who = _step(cosim, ops, k, t + j * h, h)
                    if who is not None:
                        break
                if who is None:
                    cosim.retries.append(Retry(t, m, culprit))
    finally:
        saved.free()
