"""The native engine: native/plan.c compiled on first use and called through ctypes.

The C loop is built like the FMUs (the machine's C compiler, cached by source hash in the cache directory).
Without a compiler the master falls back to running the same plan in Python (:mod:`.interpreter`). The engine
points the C structures at the plan's own buffers: nothing is copied per step.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.interpreter import record_row
from cdpr_cosim.cosim.kernel_build import build_library
from cdpr_cosim.cosim.plan import OP_DOSTEP, OP_GET, OP_SET, ExchangePlan
from cdpr_cosim.cosim.recorder import Recorder

SOURCE = Path(__file__).resolve().parent / "native" / "plan.c"
#: the operation codes of plan.c for an FMI 3.0 component's SET, GET and DOSTEP
FMI3_OPS = {OP_SET: 5, OP_GET: 6, OP_DOSTEP: 7}
_LONG = np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror")


class _Component(ctypes.Structure):
    _fields_ = [("handle", ctypes.c_void_p), ("get_real", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
                ("get_boolean", ctypes.c_void_p), ("do_step", ctypes.c_void_p), ("get_float64", ctypes.c_void_p),
                ("set_float64", ctypes.c_void_p), ("get_boolean3", ctypes.c_void_p), ("do_step3", ctypes.c_void_p)]


class _Block(ctypes.Structure):
    _fields_ = [("component", ctypes.c_int), ("is_boolean", ctypes.c_int), ("vr", ctypes.c_void_p),
                ("n", ctypes.c_size_t), ("values", ctypes.c_void_p), ("n_vr", ctypes.c_size_t),
                ("raw", ctypes.c_void_p), ("n_raw", ctypes.c_size_t), ("index", ctypes.c_void_p)]


class _Gather(ctypes.Structure):
    _fields_ = [("dst", ctypes.c_void_p), ("src", ctypes.c_void_p), ("n", ctypes.c_size_t),
                ("noise", ctypes.c_void_p)]


class _Extrap(ctypes.Structure):
    _fields_ = [("dst", ctypes.c_void_p), ("src", ctypes.c_void_p), ("n", ctypes.c_size_t), ("noise", ctypes.c_void_p),
                ("history", ctypes.c_void_p), ("weights", ctypes.c_void_p), ("count", ctypes.c_void_p)]


class _Op(ctypes.Structure):
    _fields_ = [("op", ctypes.c_int), ("arg", ctypes.c_int), ("every", ctypes.c_int), ("phase", ctypes.c_int)]


class _Condition(ctypes.Structure):
    _fields_ = [("index", ctypes.c_long), ("op", ctypes.c_int), ("value", ctypes.c_double)]


#: plan.c's codes of a condition's comparison
CONDITION_OPS = {"<": 1, "<=": 2, ">": 3, ">=": 4}


class _Plan(ctypes.Structure):
    _fields_ = [("components", ctypes.c_void_p), ("blocks", ctypes.c_void_p), ("gathers", ctypes.c_void_p),
                ("ops", ctypes.c_void_p), ("n_ops", ctypes.c_int), ("t0", ctypes.c_double), ("h", ctypes.c_double),
                ("y", ctypes.c_void_p), ("n_y", ctypes.c_size_t), ("yb", ctypes.c_void_p), ("n_yb", ctypes.c_size_t),
                ("rec_y", ctypes.c_void_p), ("rec_yb", ctypes.c_void_p), ("every", ctypes.c_long),
                ("extraps", ctypes.c_void_p), ("conds", ctypes.c_void_p), ("n_conds", ctypes.c_int)]


class AdaptiveState(ctypes.Structure):
    """plan.c's AdaptiveState: the adaptive loops in C (:mod:`.native_adaptive`, ECCO's and error control's):
    their settings, their state in and out, the rows they fill; the fields after ``n_rows`` are error
    control's (the outputs feeding inputs, the saved outputs, the FMU states and their functions)."""

    _fields_ = [(name, ctypes.c_double) for name in ("stop_time", "min_step", "max_step", "atol", "rtol", "safety",
                                                      "p_gain", "i_gain", "min_rate", "max_rate")] + [
        ("bonds", ctypes.c_void_p), ("n_bonds", ctypes.c_long), ("y0", ctypes.c_void_p), ("t", ctypes.c_double),
        ("h", ctypes.c_double), ("eps_prev", ctypes.c_double), ("accepted", ctypes.c_long),
        ("taken", ctypes.c_long), ("max_taken", ctypes.c_long), ("rows_y", ctypes.c_void_p),
        ("rows_yb", ctypes.c_void_p), ("yb_width", ctypes.c_long), ("rows_t", ctypes.c_void_p),
        ("rows_h", ctypes.c_void_p), ("n_rows", ctypes.c_long),
        ("sources", ctypes.c_void_p), ("n_sources", ctypes.c_long), ("y_start", ctypes.c_void_p),
        ("yb_start", ctypes.c_void_p), ("y", ctypes.c_void_p), ("yb", ctypes.c_void_p), ("states", ctypes.c_void_p),
        ("get_state", ctypes.c_void_p), ("set_state", ctypes.c_void_p), ("n_components", ctypes.c_long),
        ("rejected", ctypes.c_long), ("at_min_step", ctypes.c_long), ("fail_at_min", ctypes.c_long),
        ("eps", ctypes.c_double)]


def _build() -> Path | None:
    """The cached executor library (:func:`.kernel_build.build_library`); None without a compiler."""
    return build_library(SOURCE, "plan", CFLAGS)


@functools.cache
def _library() -> ctypes.CDLL | None:
    path = _build()
    if path is None:
        return None
    lib = ctypes.CDLL(str(path))
    lib.cdpr_plan_run.argtypes = [ctypes.POINTER(_Plan), ctypes.c_long, ctypes.c_long, ctypes.POINTER(ctypes.c_long),
                                  ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
    lib.cdpr_plan_run.restype = ctypes.c_int
    lib.cdpr_plan_step.argtypes = [ctypes.POINTER(_Plan), ctypes.c_double, ctypes.c_double,
                                   ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
    lib.cdpr_plan_step.restype = ctypes.c_int
    for loop in (lib.cdpr_plan_ecco, lib.cdpr_plan_error):
        loop.argtypes = [ctypes.POINTER(_Plan), ctypes.POINTER(AdaptiveState), ctypes.c_long,
                         ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
        loop.restype = ctypes.c_int
    return lib


def native_available() -> bool:
    """Can the native executor be used (built on first call, then loaded once per process)?"""
    return _library() is not None


class NativeUnsupported(ValueError):
    """A plan with a component the native engine cannot call (a Model Exchange component the master
    integrates in Python)."""


def native_supported(plan: ExchangePlan) -> bool:
    """Can the native engine run every component and operation of the plan (not an energy correction)?"""
    return not plan.corrections and all(c.native_calls() is not None for c in plan.components)


class NativeEngine:
    """Runs a plan in C (see :mod:`.interpreter` for the engine interface)."""

    name = "native"

    def __init__(self, plan: ExchangePlan, rec: Recorder) -> None:
        self.plan, self.rec = plan, rec
        self.k = 0
        self._lib = _library()
        if self._lib is None:
            raise RuntimeError("engine 'native': the native plan executor could not be built (no C compiler?)")
        comps = plan.components
        calls = [c.native_calls() for c in comps]
        for c, table in zip(comps, calls, strict=True):
            if table is None:
                raise NativeUnsupported(f"engine 'native': component '{c.name}' ({c.interface}, integrated by the "
                                        "master in Python) cannot run in the native engine; use engine \"python\" "
                                        "or \"auto\"")
        self._components = (_Component * len(comps))(*[
            _Component(t.handle, t.get_real, t.set_real, t.get_boolean, t.do_step) if t.version == 2 else
            _Component(t.handle, None, None, None, None, t.get_real, t.set_real, t.get_boolean, t.do_step)
            for t in calls])
        version = [t.version for t in calls]
        index = {c.name: i for i, c in enumerate(comps)}
        self._keep = []
        blocks = []
        for b in plan.blocks:
            raw = index_array = None
            if b.raw is not None:
                index_array = np.ascontiguousarray(b.index, dtype=_LONG)
                self._keep.append(index_array)
                raw, index_array = b.raw.ctypes.data, index_array.ctypes.data
            blocks.append(_Block(index[b.component.name], int(b.type == "Boolean"),
                                 ctypes.cast(b.vr, ctypes.c_void_p).value, len(b.names), b.values.ctypes.data,
                                 b.n_vr, raw, 0 if b.raw is None else len(b.raw), index_array))
        self._blocks = (_Block * max(len(blocks), 1))(*blocks)
        gathers = []
        for g in plan.gathers:
            src = np.ascontiguousarray(g.src, dtype=_LONG)
            g.src = src  # the array C reads: an event's freeze (cosim.events) redirects an index in it
            self._keep.append(src)
            gathers.append(_Gather(g.dst.ctypes.data, src.ctypes.data, len(g.dst),
                                   g.injected.ctypes.data if g.injected is not None else None))
        self._gathers = (_Gather * max(len(gathers), 1))(*gathers)
        extraps = []
        for e in plan.extrapolators:
            src = np.ascontiguousarray(e.src, dtype=_LONG)
            if e.count.dtype != _LONG or not (e.history.flags.c_contiguous and e.weights.flags.c_contiguous):
                raise RuntimeError("engine 'native': an extrapolator's buffers do not match C's long or layout")
            self._keep.append(src)
            extraps.append(_Extrap(e.dst.ctypes.data, src.ctypes.data, len(e.dst),
                                   e.injected.ctypes.data if e.injected is not None else None, e.history.ctypes.data,
                                   e.weights.ctypes.data, e.count.ctypes.data))
        self._extraps = (_Extrap * max(len(extraps), 1))(*extraps)
        ops = [(FMI3_OPS[op] if op in FMI3_OPS and version[self._owner(plan, op, arg)] == 3 else op, arg)
               for op, arg in plan.ops]
        schedule = plan.schedule or [(1, 0)] * len(ops)
        self._ops = (_Op * max(len(ops), 1))(*[_Op(op, arg, every, phase)
                                               for (op, arg), (every, phase) in zip(ops, schedule, strict=True)])
        self._plan = _Plan(
            ctypes.addressof(self._components), ctypes.addressof(self._blocks), ctypes.addressof(self._gathers),
            ctypes.addressof(self._ops), len(ops), plan.start_time, plan.step, plan.y.ctypes.data, len(plan.y),
            plan.yb.ctypes.data, len(plan.boolean_columns), rec.real.ctypes.data, rec.boolean.ctypes.data,
            rec.every, ctypes.addressof(self._extraps))
        self._k = ctypes.c_long(0)
        self._op = ctypes.c_int(0)
        self._status = ctypes.c_int(0)
        self._conditions = (_Condition * 1)()
        self._plan_ref, self._op_ref, self._status_ref = (ctypes.byref(self._plan), ctypes.byref(self._op),
                                                          ctypes.byref(self._status))
        #: the step at which the last :meth:`run` stopped because a condition held (None: it did not)
        self.stopped_at: int | None = None

    def set_conditions(self, conditions: list[tuple[int, str, float]]) -> None:
        """The conditions (index into the outputs ``y``, operator, value) the C loop checks after recording
        each row of the next runs; when one holds at a step k > k0 it stops there (:attr:`stopped_at`)."""
        self._conditions = (_Condition * max(len(conditions), 1))(
            *[_Condition(i, CONDITION_OPS[op], v) for i, op, v in conditions])
        self._plan.conds = ctypes.addressof(self._conditions)
        self._plan.n_conds = len(conditions)

    @staticmethod
    def _owner(plan: ExchangePlan, op: int, arg: int) -> int:
        """The index of the component an operation calls."""
        if op == OP_DOSTEP:
            return arg
        return plan.components.index(plan.blocks[arg].component)

    def run_raw(self, k0: int, k1: int) -> tuple[int, int, int] | None:
        """Steps k0 .. k1 - 1 in C alone; None, or (step, operation index (-1: a non-finite output; -2: a
        condition held, status 0), FMI status) of the call that failed. Leaves the recorder's row count to the
        caller (see :meth:`run`)."""
        if self._lib.cdpr_plan_run(ctypes.byref(self._plan), k0, k1, ctypes.byref(self._k), ctypes.byref(self._op),
                                   ctypes.byref(self._status)):
            return self._k.value, self._op.value, self._status.value
        return None

    def step(self, t: float, h: float) -> None:
        """One macro step of an adaptive run (:mod:`.adaptive`): the plan's operations once from ``t`` over
        ``h`` [s] in C, nothing recorded; raises ComponentError for a failed call (a discarded doStep too), as
        the Python engine's macro step does. Only for a plan without component steps, extrapolation, noise or
        events (:func:`~.step_control.check_plan` refuses those)."""
        if self._lib.cdpr_plan_step(self._plan_ref, t, h, self._op_ref, self._status_ref):
            component, function = self.plan.call_of(self._op.value)
            component.check(self._status.value, function)

    def adaptive(self, method: str, state: AdaptiveState, max_accept: int) -> int:
        """At most ``max_accept`` accepted steps of ``method``'s loop in C (plan.c's cdpr_plan_ecco or
        cdpr_plan_error, ``state`` in and out): 0 (done or the steps taken), 1 (a failed FMU call in a macro step),
        3 (a non-finite output, its row recorded), 4 (too many macro steps), 5 (error: a step at min_step over
        the tolerance, ``state.eps``), 6 and 7 (error: a component refused to get or set its FMU state); with 1,
        6 and 7 :meth:`raise_failed_call` raises the failure (the caller first takes over the state)."""
        loop = self._lib.cdpr_plan_ecco if method == "ecco" else self._lib.cdpr_plan_error
        return loop(self._plan_ref, ctypes.byref(state), max_accept, self._op_ref, self._status_ref)

    def raise_failed_call(self, code: int, state_functions: list[tuple[str, str]]) -> None:
        """Raise ComponentError for the call that failed in the last :meth:`adaptive` with ``code`` 1 (a
        macro step's operation), 6 or 7 (component i's get-state or set-state function, ``state_functions[i]``
        their names), with the component's last log message, as the Python engine raises it."""
        if code == 1:
            component, function = self.plan.call_of(self._op.value)
        else:
            component = self.plan.components[self._op.value]
            function = state_functions[self._op.value][0 if code == 6 else 1]
        component.check(self._status.value, function)
        raise ComponentError(component.name, function, self._status.value, "the C loop's failed call")

    def run(self, k0: int, k1: int) -> None:
        rec = self.rec
        self.stopped_at = None
        failure = self.run_raw(k0, k1)
        if failure is not None and failure[1] == -2:  # a condition holds at step k: stop before its operations
            k = failure[0]
            self.stopped_at = self.k = k
            rec.rows = max(rec.rows, k // rec.every + 1)  # the rows of steps 0 .. k
            return
        if failure is not None:
            k, op_index, status = failure
            self.k = k
            rec.rows = k // rec.every + 1 if k % rec.every == 0 else rec.rows
            if op_index < 0:
                record_row(self.plan, rec, k)  # raises with the names of the non-finite outputs
            component, function = self.plan.call_of(op_index)
            component.check(status, function)
        self.k = k1
        rec.rows = max(rec.rows, (k1 - 1) // rec.every + 1)
