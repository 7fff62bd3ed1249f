"""Who runs an adaptive run's macro steps (``[run] step_control`` with ``engine``): the native engine or Python.

The adaptive loop (:mod:`.adaptive`: the step law, the rollback, the rows) stays in Python for both engines;
the native engine runs each macro step's exchange plan in C (:meth:`.native.NativeEngine.step`, plan.c's
``cdpr_plan_step``: the operations of one fixed step, with the step's own t and H), the Python engine runs the
same operations through :func:`.interpreter.execute`. The FMUs see the same calls with the same arguments in
the same order, so both give bit-identical results (tests/test_native_adaptive.py).
"""

from __future__ import annotations

from collections.abc import Callable

from cdpr_cosim.cosim.native import NativeEngine, native_available, native_supported
from cdpr_cosim.cosim.plan import ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder

__all__ = ["adaptive_engine"]


def adaptive_engine(plan: ExchangePlan, engine: str) -> tuple[str, Callable[[float, float], None] | None]:
    """The engine's name and its macro step ``step(t, h)`` for an adaptive run of ``plan``: ``"python"``
    (None: :class:`.adaptive.AdaptiveRun` runs the operations itself), ``"native"``, or for ``"auto"`` native
    where a C compiler is there and every component can run in C (as a fixed-step run picks,
    :func:`.engines.make_engine`). The native engine's own recorder is one unused row: the adaptive loop
    records the accepted steps itself."""
    if engine == "python" or (engine == "auto" and not (native_supported(plan) and native_available())):
        return "python", None
    return "native", NativeEngine(plan, Recorder(plan.real_columns, plan.boolean_columns, 0)).step
