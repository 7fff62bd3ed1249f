"""Model Exchange components: an FMI 2.0 or 3.0 Model Exchange FMU integrated by the master itself.

:class:`ModelExchangeComponent` presents the interface of every component (:mod:`.component`): the plan sets
its inputs and reads its outputs through the same blocks as a Co-Simulation FMU's, and its :meth:`do_step`
(t, h) integrates the FMU's continuous states from t to t + h with the inputs held (they change only at the
exchange points, where the plan sets them). The integration restarts at every exchange step: the
inputs may jump at every exchange point (zero-order hold), and a restart there is exact where an
integrator that runs through would smear the jump. The methods (:class:`Integrator`):

- ``rk4``: the classical fixed-step Runge-Kutta method, in ``n = ceil(h / step)`` equal substeps of every
  exchange step (the rule of the plant FMU's own Co-Simulation RK4, so that with the same ``step`` both
  integrate on the same grid);
- ``dop853``, ``rk45``, ``radau``, ``bdf``, ``lsoda``: SciPy's ``solve_ivp`` with relative and absolute
  tolerances ``rtol``, ``atol``, restarted at every exchange step, ending exactly at t + h.

After a step the FMU holds the state at t + h (``fmi2SetContinuousStates`` / ``fmi3SetContinuousStates``)
and its time t + h, so the outputs the plan reads are those of t + h. The FMUs of this project have no
events; an FMU that asks for event mode after an integrator step fails the step (events are not supported).
Only the Python engine runs these components (:meth:`native_calls` is None).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy import platform, platform_tuple, sharedLibraryExtension
from fmpy.fmi2 import FMU2Model, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Model

from cdpr_cosim.cosim.component import (
    C_DOUBLE_P,
    C_INT_P,
    C_UINT_P,
    ComponentError,
    Fmi2Instance,
    FmuComponent,
    LogRecord,
    Variable,
    load_binary,
)
from cdpr_cosim.cosim.component3 import Fmi3Variables

#: the integration methods: the fixed-step one, then SciPy's solve_ivp methods (adaptive)
METHODS = ("rk4", "dop853", "rk45", "radau", "bdf", "lsoda")
#: at most this many RK4 substeps per exchange step
MAX_SUBSTEPS = 10_000


@dataclass(frozen=True)
class Integrator:
    """How the master integrates a Model Exchange component: ``method`` (one of :data:`METHODS`), ``step``
    [s] (the longest RK4 substep), ``rtol`` and ``atol`` (the adaptive methods' tolerances)."""

    method: str = "rk4"
    step: float = 1e-3
    rtol: float = 1e-8
    atol: float = 1e-10

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"integrator method '{self.method}' is not one of {', '.join(METHODS)}")
        if not (self.step > 0 and math.isfinite(self.step)):
            raise ValueError(f"integrator step must be a positive number of seconds, not {self.step}")
        if not (self.rtol > 0 and self.atol > 0):
            raise ValueError("integrator tolerances rtol and atol must be > 0")

    def record(self) -> dict:
        """The settings as run.json records them."""
        return {"method": self.method, "step": self.step, "rtol": self.rtol, "atol": self.atol}


class _StepFailed(Exception):
    def __init__(self, status: int) -> None:
        super().__init__(status)
        self.status = status


class ModelExchangeComponent(FmuComponent):
    """A named Model Exchange instance of an FMI 2.0 or 3.0 archive, integrated by the master (see the module
    docstring): :class:`Fmi2ModelExchange` or :class:`Fmi3ModelExchange`, opened by
    :func:`~.loading.open_component` with ``interface = "model-exchange"``."""

    interface = "model-exchange"

    def _setup(self, integrator: Integrator | None) -> None:
        """After the version's ``__init__`` bound ``self.dll`` (argument types set): the raw calls, the state
        and derivative buffers."""
        prefix, dll = f"fmi{self.fmi_version[0]}", self.dll
        self._c_set_time = getattr(dll, prefix + "SetTime")
        self._c_set_states = getattr(dll, prefix + "SetContinuousStates")
        self._c_get_states = getattr(dll, prefix + "GetContinuousStates")
        self._c_derivatives = getattr(dll, prefix + self.derivatives_function)
        self._c_completed = getattr(dll, prefix + "CompletedIntegratorStep")
        self.integrator = integrator or Integrator()
        n = self.model_description.numberOfContinuousStates
        self.n_states = n
        self._x = np.zeros(n)
        self._dx = np.zeros(n)
        self._x_ptr = self._x.ctypes.data_as(C_DOUBLE_P)
        self._dx_ptr = self._dx.ctypes.data_as(C_DOUBLE_P)
        self._n = ctypes.c_size_t(n)
        #: exchange steps integrated, and derivative evaluations (for run.json)
        self.steps = self.evaluations = 0

    def native_calls(self) -> None:
        return None

    # ------------------------------------------------------------------------ the version's raw calls

    def _set_time(self, t: float) -> int:
        return self._c_set_time(self.handle, t)

    def _set_states(self) -> int:
        return self._c_set_states(self.handle, self._x_ptr, self._n)

    def _get_states(self) -> int:
        return self._c_get_states(self.handle, self._x_ptr, self._n)

    def _get_derivatives(self) -> int:
        return self._c_derivatives(self.handle, self._dx_ptr, self._n)

    def _completed(self) -> int:
        """CompletedIntegratorStep (noSetFMUStatePriorToCurrentPoint true); an event or terminate request is
        an error: Model Exchange components with events are not supported."""
        status = self._c_completed(self.handle, True, ctypes.byref(self._enter_event), ctypes.byref(self._terminate))
        if status <= 1 and (self._enter_event.value or self._terminate.value):
            self.log.append(LogRecord(self.name, 3, "logStatusError", "the FMU asked for event mode or to "
                                      "terminate: events are not supported for Model Exchange components"))
            return 3
        return status

    # ------------------------------------------------------------------------------------ integration

    def _f(self, t: float, x: np.ndarray) -> np.ndarray:
        """The state derivatives at (t, x) with the inputs as set; raises _StepFailed."""
        self.evaluations += 1
        self._x[:] = x
        for call, function in ((self._set_time, "SetTime"), (self._set_states, "SetContinuousStates"),
                               (self._get_derivatives, self.derivatives_function)):
            status = call(t) if function == "SetTime" else call()
            if status > 1:
                self.step_function = f"fmi{self.fmi_version[0]}{function}"
                raise _StepFailed(status)
        return self._dx.copy()

    def do_step(self, t: float, h: float) -> int:
        """Integrate from t over h [s] (inputs held); the FMI status (Discard/Error of a failed evaluation;
        :attr:`step_function` then names the FMI function that failed)."""
        v = self.fmi_version[0]
        self.step_function = f"fmi{v}GetContinuousStates"
        status = self._get_states()
        if status > 1:
            return status
        self.step_function = type(self).step_function
        x0 = self._x.copy()
        method = self.integrator.method
        try:
            if method == "rk4":
                x = self._rk4(t, h, x0)
            else:
                x = self._adaptive(t, h, x0)
        except _StepFailed as failed:
            self._x[:] = x0  # the state at t, as a refused Co-Simulation step leaves it
            self._set_time(t)
            self._set_states()
            return failed.status
        if x is None:
            return 2
        self._x[:] = x
        status = max(self._set_time(t + h), self._set_states())
        if status > 1:
            self.step_function = f"fmi{v}SetContinuousStates"
        else:
            status = max(status, self._completed())
            if status > 1:
                self.step_function = f"fmi{v}CompletedIntegratorStep"
        self.steps += 1
        return status

    def _rk4(self, t: float, h: float, x: np.ndarray) -> np.ndarray | None:
        substeps = math.ceil(h / self.integrator.step * (1.0 - 1e-12))
        n = max(1, substeps)
        if n > MAX_SUBSTEPS:
            self.log.append(LogRecord(self.name, 2, "logStatusWarning", f"h = {h:g} would take more than "
                                      f"{MAX_SUBSTEPS} RK4 steps of {self.integrator.step:g} s"))
            return None
        dt = h / n
        f = self._f
        for j in range(n):
            tj = t + j * dt
            k1 = f(tj, x)
            k2 = f(tj + 0.5 * dt, x + 0.5 * dt * k1)
            k3 = f(tj + 0.5 * dt, x + 0.5 * dt * k2)
            k4 = f(tj + dt, x + dt * k3)
            x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    def _adaptive(self, t: float, h: float, x: np.ndarray) -> np.ndarray | None:
        from scipy.integrate import solve_ivp

        sol = solve_ivp(self._f, (t, t + h), x, method=self.integrator.method.upper() if self.integrator.method
                        != "lsoda" else "LSODA", rtol=self.integrator.rtol, atol=self.integrator.atol)
        if not sol.success:
            self.log.append(LogRecord(self.name, 2, "logStatusWarning", f"integration from t = {t:g} s: "
                                      f"{sol.message}"))
            return None
        return sol.y[:, -1]


class Fmi2ModelExchange(Fmi2Instance, ModelExchangeComponent):
    """An FMI 2.0 Model Exchange FMU integrated by the master."""

    fmi_version = "2.0"
    step_function = "fmi2GetDerivatives"
    derivatives_function = "GetDerivatives"

    def __init__(self, name: str, fmu_path: Path, integrator: Integrator | None = None) -> None:
        self._open(name, fmu_path)
        md = self.model_description
        self.variables: dict[str, Variable] = {
            v.name: Variable(v.name, v.valueReference, v.type, v.causality, v.variability, v.unit, v.start)
            for v in md.modelVariables}
        ident = md.modelExchange.modelIdentifier
        self._check_binary(Path(self.unzip_dir) / "binaries" / platform / (ident + sharedLibraryExtension))
        self._fmu = load_binary(lambda: FMU2Model(guid=md.guid, unzipDirectory=self.unzip_dir, modelIdentifier=ident,
                                                  instanceName=name))
        self._logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        try:
            self._fmu.instantiate(callbacks=self._callbacks)
        except Exception as exc:
            raise ComponentError(name, "fmi2Instantiate", 3, self.last_error() or str(exc)) from None
        self.dll = self._fmu.dll
        self.handle = ctypes.c_void_p(self._fmu.component)
        self._bind()
        self._setup(integrator)

    def _on_log(self, env, instance, status, category, message) -> None:  # noqa: ANN001 (ctypes callback)
        text = (message or b"").decode(errors="replace").replace("%%", "%")
        self.log.append(LogRecord(self.name, int(status), (category or b"").decode(errors="replace"), text))

    def _bind(self) -> None:
        dll = self.dll
        for fn in ("fmi2GetReal", "fmi2SetReal"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, C_UINT_P, ctypes.c_size_t, C_DOUBLE_P]
        for fn in ("fmi2GetBoolean", "fmi2SetBoolean"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, C_UINT_P, ctypes.c_size_t, C_INT_P]
        for fn in ("fmi2SetContinuousStates", "fmi2GetContinuousStates", "fmi2GetDerivatives"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, C_DOUBLE_P, ctypes.c_size_t]
        dll.fmi2SetTime.argtypes = [ctypes.c_void_p, ctypes.c_double]
        dll.fmi2CompletedIntegratorStep.argtypes = [ctypes.c_void_p, ctypes.c_int, C_INT_P, C_INT_P]
        for fn in ("fmi2GetFMUstate", "fmi2FreeFMUstate"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p)]
        dll.fmi2SetFMUstate.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        for fn in ("fmi2Terminate", "fmi2FreeInstance"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p]
        for fn in ("fmi2GetReal", "fmi2SetReal", "fmi2GetBoolean", "fmi2SetBoolean", "fmi2SetContinuousStates",
                   "fmi2GetContinuousStates", "fmi2GetDerivatives", "fmi2SetTime", "fmi2CompletedIntegratorStep",
                   "fmi2GetFMUstate", "fmi2FreeFMUstate", "fmi2SetFMUstate", "fmi2Terminate"):
            getattr(dll, fn).restype = ctypes.c_int
        self._enter_event, self._terminate = ctypes.c_int(), ctypes.c_int()

    def initialize(self, start_time: float, stop_time: float | None) -> None:
        fmu = self._fmu
        try:
            fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            while fmu.newDiscreteStates()[0]:
                pass
            fmu.enterContinuousTimeMode()
        except Exception as exc:  # noqa: BLE001 (FMPy raises its own exception per failed call)
            raise ComponentError(self.name, "fmi2 initialization", 3, self.last_error() or str(exc)) from None
        self.time = start_time



class Fmi3ModelExchange(Fmi3Variables, ModelExchangeComponent):
    """An FMI 3.0 Model Exchange FMU integrated by the master (arrays as for Co-Simulation, :mod:`.component3`)."""

    fmi_version = "3.0"
    step_function = "fmi3GetContinuousStateDerivatives"
    derivatives_function = "GetContinuousStateDerivatives"

    def __init__(self, name: str, fmu_path: Path, integrator: Integrator | None = None) -> None:
        self._open(name, fmu_path)
        md = self.model_description
        self._scalarize(md)
        ident = md.modelExchange.modelIdentifier
        self._check_binary(Path(self.unzip_dir) / "binaries" / platform_tuple / (ident + sharedLibraryExtension))
        self._fmu = FMU3Model(guid=md.guid, unzipDirectory=self.unzip_dir, modelIdentifier=ident,
                              instanceName=name)
        try:
            self._fmu.instantiate(logMessage=self._on_log)
        except Exception as exc:
            raise ComponentError(name, "fmi3InstantiateModelExchange", 3, self.last_error() or str(exc)) from None
        self.dll = self._fmu.dll
        self.handle = ctypes.c_void_p(self._fmu.component)
        self._bind_io()
        dll = self.dll
        for fn in ("fmi3SetContinuousStates", "fmi3GetContinuousStates", "fmi3GetContinuousStateDerivatives"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, C_DOUBLE_P, ctypes.c_size_t]
            getattr(dll, fn).restype = ctypes.c_int
        dll.fmi3SetTime.argtypes, dll.fmi3SetTime.restype = [ctypes.c_void_p, ctypes.c_double], ctypes.c_int
        _b = ctypes.POINTER(ctypes.c_bool)
        dll.fmi3CompletedIntegratorStep.argtypes = [ctypes.c_void_p, ctypes.c_bool, _b, _b]
        dll.fmi3CompletedIntegratorStep.restype = ctypes.c_int
        self._enter_event, self._terminate = ctypes.c_bool(), ctypes.c_bool()
        self._setup(integrator)

    def initialize(self, start_time: float, stop_time: float | None) -> None:
        fmu = self._fmu
        dll = self.dll
        self.check(dll.fmi3EnterInitializationMode(self.handle, False, 0.0, start_time, stop_time is not None,
                                                   stop_time or 0.0), "fmi3EnterInitializationMode")
        self.check(dll.fmi3ExitInitializationMode(self.handle), "fmi3ExitInitializationMode")
        try:
            while fmu.updateDiscreteStates()[0]:
                pass
            fmu.enterContinuousTimeMode()
        except Exception as exc:  # noqa: BLE001 (FMPy raises its own exception per failed call)
            raise ComponentError(self.name, "fmi3 event mode", 3, self.last_error() or str(exc)) from None
        self.time = start_time

