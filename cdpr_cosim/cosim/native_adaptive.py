"""Who runs an adaptive run (``[run] step_control`` with ``engine``): the native engine or Python.

The Python engine runs :class:`.adaptive.AdaptiveRun`'s loop with each macro step's operations through
:func:`.interpreter.execute`. The native engine runs the whole loop in C (:class:`AdaptiveLoop`): for ``ecco``
plan.c's ``cdpr_plan_ecco`` (the step law, the residual estimate and the rows), for ``error`` plan.c's
``cdpr_plan_error`` (before every step y, yb and every component's FMU state saved through its
fmi2GetFMUstate / fmi3GetFMUState into one buffer per component reused over the run; the input error estimate;
a rejected step retaken after fmi2SetFMUstate / fmi3SetFMUState and y, yb restored; the rejected-step and PI
laws, at_min_step, max_steps, non-finite outputs and the rows), the same arithmetic in the same order as the
Python loop, run in chunks of ``check_every`` accepted steps between which the monitors and the stop request
are checked as in the Python loop. (A step-controlled plan has no extrapolation histories, noise or events to
save: :func:`.step_control.check_plan` refuses them.) Error control whose components are not all plain FMI 2.0
/ 3.0 instances with the standard state functions (:func:`.fmu_states.state_functions`: a class overriding
``get_state`` or ``set_state``) keeps the Python loop with each macro step in C (:meth:`.native.NativeEngine.
step`, plan.c's ``cdpr_plan_step``: the operations of one fixed step, with the step's own t and H). The FMUs see
the same calls with the same arguments in the same order and the law computes the same doubles, so both engines
give bit-identical results (tests/test_native_adaptive.py).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Any

import numpy as np

from cdpr_cosim.cosim.component import function_address
from cdpr_cosim.cosim.fmu_states import state_functions
from cdpr_cosim.cosim.monitors import check_rows
from cdpr_cosim.cosim.native import AdaptiveState, NativeEngine, native_available, native_supported
from cdpr_cosim.cosim.plan import ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder

#: an :class:`cdpr_cosim.cosim.adaptive.AdaptiveRun` (not imported: that module imports this one)
AdaptiveRun = Any

__all__ = ["AdaptiveLoop", "adaptive_engine"]

_LONG = np.dtype(f"i{AdaptiveState.n_bonds.size}")


def adaptive_engine(plan: ExchangePlan, engine: str, bonds: np.ndarray, method: str
                    ) -> tuple[str, Callable[[float, float], None] | None, Callable[[AdaptiveRun], int] | None]:
    """(the engine's name, its macro step ``step(t, h)``, its whole-run loop ``loop(run)``) for an adaptive run
    of ``plan`` with ``method`` and the bond index pairs ``bonds`` (bonds, 2): ``"python"`` (None, None:
    :class:`.adaptive.AdaptiveRun` runs the operations itself), ``"native"``, or for ``"auto"`` native where a C
    compiler is there and every component can run in C (as a fixed-step run picks, :func:`.engines.make_engine`).
    The loop is None (the Python loop with the native macro step) for ``error`` with a component whose FMU
    state the C loop cannot save (module docstring). The native engine's own recorder is one unused row: the
    adaptive loop records the accepted steps itself."""
    if engine == "python" or (engine == "auto" and not (native_supported(plan) and native_available())):
        return "python", None, None
    native = NativeEngine(plan, Recorder(plan.real_columns, plan.boolean_columns, 0))
    if method == "error" and any(state_functions(c) is None for c in plan.components):
        return "native", native.step, None
    return "native", native.step, AdaptiveLoop(native, method, bonds)


class AdaptiveLoop:
    """The whole adaptive loop of ``method`` in C for :class:`.adaptive.AdaptiveRun` (``loop``):
    :meth:`__call__` runs it to stop_time and returns the rows the monitors have checked. ``bonds`` (bonds, 2):
    ecco's bond-work index pairs."""

    def __init__(self, native: NativeEngine, method: str, bonds: np.ndarray) -> None:
        self.native, self.method = native, method
        self.bonds = np.ascontiguousarray(bonds, dtype=_LONG)
        self.y0 = np.empty(2 * len(self.bonds))
        plan = native.plan
        self.y_start, self.yb_start = plan.y.copy(), plan.yb.copy()
        n = len(plan.components)
        #: error: every component's (get-state, set-state) function names and their addresses (C arrays)
        self.functions = [state_functions(c) for c in plan.components] if method == "error" else []
        addresses = [[function_address(getattr(c.dll, name)) for name in names]
                     for c, names in zip(plan.components, self.functions, strict=False)]
        self.get_state = (ctypes.c_void_p * max(n, 1))(*[a[0] for a in addresses])
        self.set_state = (ctypes.c_void_p * max(n, 1))(*[a[1] for a in addresses])

    def _state(self, run: AdaptiveRun, states: ctypes.Array) -> AdaptiveState:
        c, plan, rec = run.control, self.native.plan, run.record
        s = AdaptiveState(run.stop_time, c.min_step, c.max_step, c.atol, c.rtol, c.safety, c.p_gain, c.i_gain,
                          c.min_change_rate, c.max_change_rate, self.bonds.ctypes.data, len(self.bonds),
                          self.y0.ctypes.data, run.t, c.initial_step, 0.0, rec.accepted, 0, run.max_steps)
        if self.method == "error":
            self.sources = np.ascontiguousarray(run.sources, dtype=_LONG)  # the outputs that feed Real inputs
            s.sources, s.n_sources = self.sources.ctypes.data, len(self.sources)
            s.y_start, s.yb_start = self.y_start.ctypes.data, self.yb_start.ctypes.data
            s.y, s.yb = plan.y.ctypes.data, plan.yb.ctypes.data
            s.states, s.n_components = ctypes.addressof(states), len(plan.components)
            s.get_state, s.set_state = ctypes.addressof(self.get_state), ctypes.addressof(self.set_state)
            s.rejected, s.at_min_step = rec.rejected, rec.at_min_step
            s.fail_at_min = int(c.at_min_step == "fail")
        return s

    def __call__(self, run: AdaptiveRun) -> int:
        plan = self.native.plan
        states = (ctypes.c_void_p * max(len(plan.components), 1))()  # NULL: the FMU allocates on the first save
        try:
            return self._loop(run, self._state(run, states))
        finally:
            for c, state in zip(plan.components, states, strict=False):
                if state is not None:
                    c.free_state(ctypes.c_void_p(state))

    def _loop(self, run: AdaptiveRun, s: AdaptiveState) -> int:
        rows, rec = run.rows, run.record
        checked = 0
        while run.t < run.stop_time:
            rows.reserve()
            s.rows_y, s.rows_yb, s.yb_width = rows.real.ctypes.data, rows.boolean.ctypes.data, rows.boolean.shape[1]
            s.rows_t, s.rows_h, s.n_rows = rows.time.ctypes.data, rows.step.ctypes.data, rows.n
            room = min(run.check_every - rec.accepted % run.check_every, len(rows.time) - rows.n)
            code = self.native.adaptive(self.method, s, room)
            run.t, rec.accepted, rows.n = s.t, s.accepted, s.n_rows
            if self.method == "error":
                rec.rejected, rec.at_min_step = s.rejected, s.at_min_step
            if code:
                self._fail(run, code, s)
            if rec.accepted % run.check_every == 0:
                check_rows(run.monitors, rows.real, rows.boolean, checked, rows.n)
                checked = rows.n
                if run.should_stop is not None and run.should_stop():
                    raise InterruptedError("stop requested")
        return checked

    def _fail(self, run: AdaptiveRun, code: int, s: AdaptiveState) -> None:
        """Raise the failure the C loop's ``code`` (:meth:`.native.NativeEngine.adaptive`) stands for, as the
        Python loop raises it."""
        if code == 3:
            raise run.nonfinite()
        if code == 4:
            raise run.too_many_steps()
        if code == 5:
            raise run.at_min_step_failure(s.eps)
        self.native.raise_failed_call(code, self.functions)
