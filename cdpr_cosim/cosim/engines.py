"""Who executes an exchange plan: the engines and the rule that picks one.

Every engine has ``name``, ``k`` (the exchange step in progress, the failed one after an error) and
``run(k0, k1)`` (steps k0 .. k1 - 1, recording row k before step k; raises ComponentError). ``native``
(:class:`~.native.NativeEngine`, a C loop calling the FMUs' functions) and ``python``
(:class:`~.interpreter.PythonEngine`) give bit-identical results; the retry engine (:class:`~.retry.RetryEngine`)
is the Python one with discarded steps redone from saved FMU states.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from cdpr_cosim.cosim.interpreter import PythonEngine
from cdpr_cosim.cosim.native import NativeEngine, NativeUnsupported, native_available, native_supported
from cdpr_cosim.cosim.plan import ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder
from cdpr_cosim.cosim.retry import RetryEngine

#: engine choices of a scenario's ``[run] engine``; ``auto`` is native where a C compiler is there
ENGINES = ("auto", "native", "python")
#: what the master does when a component discards a step: fail the run, or redo it in substeps
ON_DISCARD = ("stop", "retry")


class Engine(Protocol):
    name: str
    k: int

    def run(self, k0: int, k1: int) -> None: ...


def check_engine(engine: str, on_discard: str, plan: ExchangePlan | None = None) -> None:
    """Refuse an unknown engine or discard policy, a retry of a multi-rate or extrapolating plan, and ``native``
    for a plan with a component only the Python engine can run (ValueError; NativeUnsupported)."""
    if engine not in ENGINES:
        raise ValueError(f"engine '{engine}' is not one of {ENGINES}")
    if on_discard not in ON_DISCARD:
        raise ValueError(f"on_discard '{on_discard}' is not one of {ON_DISCARD}")
    if plan is not None and on_discard == "retry" and plan.schedule is not None:
        raise ValueError("on_discard \"retry\" cannot redo the steps of components with their own step "
                         "(multi-rate): use on_discard \"stop\"")
    if plan is not None and on_discard == "retry" and plan.extrapolators:
        raise ValueError("on_discard \"retry\" cannot redo steps with extrapolated inputs: use on_discard \"stop\"")
    if plan is not None and plan.corrections and (engine == "native" or on_discard == "retry"):
        raise NativeUnsupported("run.correction = \"energy\" runs in the Python engine only: use engine \"auto\" "
                                "or \"python\" and on_discard \"stop\"")
    if plan is not None and engine == "native" and not native_supported(plan):
        names = [c.name for c in plan.components if c.native_calls() is None]
        raise NativeUnsupported(f"engine 'native' cannot run {', '.join(names)} (Model Exchange, integrated by "
                                "the master in Python): use engine \"auto\" or \"python\"")


def prepare(engine: str, on_discard: str) -> None:
    """Build and load the native executor now (its first use on a machine compiles it) when it will be used."""
    if engine != "python" and on_discard != "retry":
        native_available()


def make_engine(plan: ExchangePlan, rec: Recorder, engine: str = "auto", on_discard: str = "stop",
                min_step: float | None = None, should_stop: Callable[[], bool] | None = None) -> Engine:
    """The engine for a run: retry (``on_discard = "retry"``, minimum substep ``min_step`` [s], default
    H / 16; ``should_stop`` polled while a step is redone), else native unless ``engine`` is ``python`` or
    (for ``auto``) no C compiler is there or a component can only run in Python (Model Exchange)."""
    check_engine(engine, on_discard, plan)
    if on_discard == "retry":
        return RetryEngine(plan, rec, min_step if min_step is not None else plan.step / 16, should_stop)
    if engine == "python" or (engine == "auto" and not (native_supported(plan) and native_available())):
        return PythonEngine(plan, rec)
    return NativeEngine(plan, rec)
