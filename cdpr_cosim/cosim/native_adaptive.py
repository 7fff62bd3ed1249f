"""Who runs an adaptive run (``[run] step_control`` with ``engine``): the native engine or Python.

The Python engine runs :class:`.adaptive.AdaptiveRun`'s loop with each macro step's operations through
:func:`.interpreter.execute`. The native engine runs the same loop with each macro step's exchange plan in C
(:meth:`.native.NativeEngine.step`, plan.c's ``cdpr_plan_step``: the operations of one fixed step, with the
step's own t and H); for ``ecco``, which never rolls back, the whole loop is in C (plan.c's ``cdpr_plan_ecco``:
the step law, the estimate and the rows, the same arithmetic in the same order), run in chunks of
``check_every`` accepted steps between which the monitors and the stop request are checked as in the Python
loop. The FMUs see the same calls with the same arguments in the same order and the law computes the same
doubles, so both engines give bit-identical results (tests/test_native_adaptive.py).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cdpr_cosim.cosim.monitors import check_rows
from cdpr_cosim.cosim.native import AdaptiveState, NativeEngine, native_available, native_supported
from cdpr_cosim.cosim.plan import ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder

#: an :class:`cdpr_cosim.cosim.adaptive.AdaptiveRun` (not imported: that module imports this one)
AdaptiveRun = Any

__all__ = ["adaptive_engine"]


def adaptive_engine(plan: ExchangePlan, engine: str, bonds: np.ndarray
                    ) -> tuple[str, Callable[[float, float], None] | None, Callable[[AdaptiveRun], int] | None]:
    """(the engine's name, its macro step ``step(t, h)``, its whole-run loop ``loop(run)``) for an adaptive run
    of ``plan`` with the bond index pairs ``bonds`` (bonds, 2): ``"python"`` (None, None: :class:`.adaptive.
    AdaptiveRun` runs the operations itself), ``"native"``, or for ``"auto"`` native where a C compiler is there
    and every component can run in C (as a fixed-step run picks, :func:`.engines.make_engine`). The native
    engine's own recorder is one unused row: the adaptive loop records the accepted steps itself."""
    if engine == "python" or (engine == "auto" and not (native_supported(plan) and native_available())):
        return "python", None, None
    native = NativeEngine(plan, Recorder(plan.real_columns, plan.boolean_columns, 0))
    return "native", native.step, EccoLoop(native, bonds)


class EccoLoop:
    """ECCO's whole loop in C for :class:`.adaptive.AdaptiveRun` (``loop``; not used for a method that rolls
    back): :meth:`__call__` runs it to stop_time and returns the rows the monitors have checked."""

    def __init__(self, native: NativeEngine, bonds: np.ndarray) -> None:
        self.native = native
        self.bonds = np.ascontiguousarray(bonds, dtype=np.dtype(f"i{AdaptiveState.n_bonds.size}"))
        self.y0 = np.empty(2 * len(self.bonds))

    def __call__(self, run: AdaptiveRun) -> int:
        c, rows, rec = run.control, run.rows, run.record
        s = AdaptiveState(run.stop_time, c.min_step, c.max_step, c.atol, c.rtol, c.safety, c.p_gain, c.i_gain,
                          c.min_change_rate, c.max_change_rate, self.bonds.ctypes.data, len(self.bonds),
                          self.y0.ctypes.data, run.t, c.initial_step, 0.0, rec.accepted, 0, run.max_steps)
        checked = 0
        while run.t < run.stop_time:
            rows.reserve()
            s.rows_y, s.rows_yb, s.yb_width = rows.real.ctypes.data, rows.boolean.ctypes.data, rows.boolean.shape[1]
            s.rows_t, s.rows_h, s.n_rows = rows.time.ctypes.data, rows.step.ctypes.data, rows.n
            room = min(run.check_every - rec.accepted % run.check_every, len(rows.time) - rows.n)
            code = self.native.ecco(s, room)
            run.t, rec.accepted, rows.n = s.t, s.accepted, s.n_rows
            if code == 3:
                raise run.nonfinite()
            if code == 4:
                raise run.too_many_steps()
            if rec.accepted % run.check_every == 0:
                check_rows(run.monitors, rows.real, rows.boolean, checked, rows.n)
                checked = rows.n
                if run.should_stop is not None and run.should_stop():
                    raise InterruptedError("stop requested")
        return checked
