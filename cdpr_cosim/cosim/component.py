"""One FMU instance in a co-simulation: loading, parameters, initialization and fast raw calls.

FMPy reads the model description, extracts the archive (once per archive content and process, see
:func:`unpacked`) and loads the shared library; the hot loop then
calls the FMI functions of the library directly through ctypes with value-reference and value buffers that
are prepared once (:class:`IOBlock`), so an exchange step allocates nothing.

Every component the master runs has the small interface of :class:`FmuComponent`: its ``variables`` (scalar
names, FMI 2.0 style: ``tension[1]``), :meth:`~FmuComponent.io_block` (a prepared get/set of some of them),
:meth:`~FmuComponent.set_parameters`, :meth:`~FmuComponent.initialize`, :meth:`~FmuComponent.do_step`, the
FMU-state calls, :meth:`~FmuComponent.close`, and :meth:`~FmuComponent.native_calls` (the function table the
native engine calls, or None when only the Python engine can run it). :class:`Component` is the FMI 2.0
Co-Simulation one; :mod:`.component3` has the FMI 3.0 Co-Simulation one, :mod:`.model_exchange` the Model
Exchange wrapper the master integrates itself; :func:`open_component` picks by the archive's FMI version.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import multiprocessing.util
import os
import shutil
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
from fmpy import extract, read_model_description, sharedLibraryExtension
from fmpy import platform as fmpy_platform
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.model_description import ModelDescription

from cdpr_cosim.cosim.binary_check import BinaryError, check_shared_library

FMI_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
C_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
C_UINT_P = ctypes.POINTER(ctypes.c_uint)
C_INT_P = ctypes.POINTER(ctypes.c_int)


class ComponentError(RuntimeError):
    """An FMU call failed; ``status`` is the FMI status, ``instance`` the component's name."""

    def __init__(self, instance: str, function: str, status: int, detail: str = "") -> None:
        label = FMI_STATUS[status] if 0 <= status < len(FMI_STATUS) else str(status)
        prefix = "fmi3" if function.startswith("fmi3") else "fmi2"
        super().__init__(f"{instance}: {function} returned {prefix}{label}" + (f": {detail}" if detail else ""))
        self.instance = instance
        self.function = function
        self.status = status


@dataclass
class Variable:
    """What the master needs to know of one FMU variable."""

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    unit: str | None
    start: str | None


@dataclass(frozen=True)
class NativeCalls:
    """What the native engine needs to call a component from C: its FMI version (2 or 3: which operation
    variants of native/plan.c apply), the instance handle and the addresses of its get-Real (Float64),
    set-Real, get-Boolean and doStep functions."""

    version: int
    handle: int
    get_real: int
    set_real: int
    get_boolean: int
    do_step: int


def function_address(fn: object) -> int:
    """The address of a ctypes function pointer."""
    return ctypes.cast(fn, ctypes.c_void_p).value


@dataclass
class LogRecord:
    instance: str
    status: int
    category: str
    message: str


_LOADED = TypeVar("_LOADED")
#: FMPy's FMU classes change the process's working directory while they load a binary: one load at a time
_LOAD_LOCK = threading.Lock()


def load_binary(factory: Callable[[], _LOADED]) -> _LOADED:
    """``factory()`` (an FMPy FMU class's constructor, which loads the binary) one at a time in this process,
    and the working directory as it was afterwards: FMPy changes it while loading, which is not thread-safe
    (two threads loading at once could leave the process in an FMU's binaries directory)."""
    with _LOAD_LOCK:
        cwd = os.getcwd()
        try:
            return factory()
        finally:
            if os.getcwd() != cwd:
                os.chdir(cwd)


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file, streamed (an FMU of any size is never read whole)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


@dataclass(frozen=True)
class _Unpacked:
    model_description: ModelDescription
    unzip_dir: str


#: FMU archives unpacked in this process, by the SHA-256 of the archive: the instances of a sweep's runs
#: share one extraction and one parsed model description; the directories are removed when the process ends
_UNPACKED: dict[str, _Unpacked] = {}
_UNPACKED_LOCK = threading.Lock()


def _remove_unpacked() -> None:
    with _UNPACKED_LOCK:
        for entry in _UNPACKED.values():
            shutil.rmtree(entry.unzip_dir, ignore_errors=True)
        _UNPACKED.clear()


def unpacked(path: Path, sha256: str) -> _Unpacked:
    """The parsed model description and extraction directory of the archive ``path`` (content ``sha256``)."""
    with _UNPACKED_LOCK:
        entry = _UNPACKED.get(sha256)
        if entry is None or not Path(entry.unzip_dir).is_dir():
            model_description = read_model_description(str(path))
            entry = _Unpacked(model_description, extract(str(path)))
            if not _UNPACKED:
                # runs at the end of the main process and of multiprocessing workers (which skip atexit)
                multiprocessing.util.Finalize(None, _remove_unpacked, exitpriority=0)
            _UNPACKED[sha256] = entry
        return entry


def release_unpacked(sha256: str) -> None:
    """Remove the extraction of the archive of content ``sha256`` now (its instances closed) rather than when
    the process ends: for an archive opened once, such as an export's trial build."""
    with _UNPACKED_LOCK:
        entry = _UNPACKED.pop(sha256, None)
    if entry is not None:
        shutil.rmtree(entry.unzip_dir, ignore_errors=True)


class IOBlock:
    """A fixed set of Real (or Boolean) variables of one component read or written in one call.

    ``values`` is a NumPy array (float64, or int32 for Booleans) whose memory the FMI call uses directly.
    """

    def __init__(self, component: Component, names: list[str], type_name: str = "Real",
                 values: np.ndarray | None = None) -> None:
        self.component = component
        self.names = list(names)
        self.type = type_name
        vrs = [component.variable(n).vr for n in names]
        for n in names:
            if component.variable(n).type != type_name:
                raise ValueError(f"{component.name}.{n} is a {component.variable(n).type}, not a {type_name}")
        #: the value references, as the C array the FMI calls take
        self.vr = (ctypes.c_uint * max(len(vrs), 1))(*vrs)
        dtype = np.float64 if type_name == "Real" else np.int32
        if values is None:
            values = np.zeros(len(vrs), dtype=dtype)
        if values.dtype != dtype or values.shape != (len(vrs),) or not values.flags.c_contiguous:
            raise ValueError("IOBlock values must be a contiguous array of the right type and length")
        self.values = values
        self._n = ctypes.c_size_t(len(vrs))
        self._ptr = values.ctypes.data_as(C_DOUBLE_P if type_name == "Real" else C_INT_P)
        suffix = "Real" if type_name == "Real" else "Boolean"
        self._get = getattr(component.dll, f"fmi2Get{suffix}")
        self._set = getattr(component.dll, f"fmi2Set{suffix}")
        #: the FMI functions a get and a set call (named in failures)
        self.get_function, self.set_function = f"fmi2Get{suffix}", f"fmi2Set{suffix}"
        #: FMI 3.0 arrays (see component3.IOBlock3): the number of value references, and None here: the FMI
        #: call reads or writes ``values`` itself
        self.n_vr = len(vrs)
        self.raw: np.ndarray | None = None
        self.index: np.ndarray | None = None

    def get(self) -> int:
        """Read the variables into ``values``; returns the FMI status."""
        return self._get(self.component.handle, self.vr, self._n, self._ptr)

    def set(self) -> int:
        """Write ``values`` to the variables; returns the FMI status."""
        return self._set(self.component.handle, self.vr, self._n, self._ptr)


#: the interfaces a component can be run through (a scenario's ``[plant] interface`` / ``[fmus]`` entries)
INTERFACES = ("co-simulation", "model-exchange")
#: the FMI versions the master runs
FMI_VERSIONS = ("2.0", "3.0")


class FmuComponent:
    """What every component offers the master (see the module docstring); subclasses open an FMU archive.

    ``name`` is the instance name, ``path`` the archive, ``sha256`` its content hash, ``fmi_version`` "2.0" or
    "3.0", ``interface`` "co-simulation" or "model-exchange", ``variables`` the scalar variables by name,
    ``log`` the FMU's messages, ``step_function`` the FMI function a doStep failure names.
    """

    fmi_version = "2.0"
    interface = "co-simulation"
    step_function = "fmi2DoStep"

    def _open(self, name: str, fmu_path: Path) -> None:
        """The archive's parsed model description and extraction directory (shared per content, see unpacked)."""
        self.name = name
        self.path = Path(fmu_path)
        self.sha256 = file_sha256(self.path)
        archive = unpacked(self.path, self.sha256)
        self.model_description, self.unzip_dir = archive.model_description, archive.unzip_dir
        self.log: list[LogRecord] = []
        self.time = 0.0
        self.closed = False
        self.values_set: dict[str, float] = {}

    def _check_binary(self, binary: Path) -> None:
        if binary.is_file():  # a missing one is FMPy's to report
            try:
                check_shared_library(binary)
            except BinaryError as exc:
                raise BinaryError(f"{self.name}: {self.path}: {exc}") from None

    def last_error(self) -> str:
        """The message of the last Error or Fatal the FMU logged ('' when none)."""
        errors = [r.message for r in self.log if r.status > 1]
        return errors[-1] if errors else ""

    def variable(self, name: str) -> Variable:
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(f"{self.name} ({self.path.name}) has no variable '{name}'") from None

    def names(self, causality: str) -> list[str]:
        """Variable names of one causality, in value-reference order of the model description."""
        return [v.name for v in self.variables.values() if v.causality == causality]

    def io_block(self, names: list[str], type_name: str = "Real", values: np.ndarray | None = None) -> IOBlock:
        """A prepared get/set of ``names`` (all of type ``type_name``) through ``values`` (see :class:`IOBlock`)."""
        return IOBlock(self, names, type_name, values)

    def settable_alone(self, names: list[str]) -> bool:
        """Can these inputs be set by a call of their own, apart from the component's other inputs? (FMI 3.0
        sets an array variable whole: only when the names are whole arrays.)"""
        return True

    def native_calls(self) -> NativeCalls | None:
        """The function table the native engine calls; None: only the Python engine can run this component."""
        return None

    def set_parameters(self, values: dict[str, float]) -> None:
        """Set parameter or input start values (before :meth:`initialize`)."""
        reals = {k: float(v) for k, v in values.items()}
        for key, value in reals.items():
            var = self.variable(key)
            if var.causality not in ("parameter", "input"):
                article = "an" if var.causality[0] in "aeiou" else "a"
                raise ValueError(f"{self.name}.{key} is {article} {var.causality}, not a parameter or input")
            if not math.isfinite(value):
                raise ValueError(f"{self.name}.{key} = {value} is not finite")
        if reals:
            block = self.io_block(list(reals), "Real", np.array(list(reals.values()), dtype=np.float64))
            self.check(block.set(), block.set_function)
            self.values_set.update(reals)

    def configured(self, name: str) -> float | None:
        """The value a parameter or input was set to (:meth:`set_parameters`), else its declared start value
        (None without one, or when it is no number)."""
        if name in self.values_set:
            return self.values_set[name]
        try:
            return float(self.variable(name).start)
        except (TypeError, ValueError):
            return None

    def check(self, status: int, function: str) -> None:
        """Raise :class:`ComponentError` (with the FMU's last log message) unless status is OK or Warning."""
        if status > 1:
            raise ComponentError(self.name, function, status, self.last_error())


class Fmi2Instance:
    """What every FMI 2.0 instance (Co-Simulation, or Model Exchange integrated by the master) does the same
    way: its FMU states and its end. Needs ``dll``, ``handle``, ``closed``, ``check`` and FMPy's ``_fmu``."""

    def get_state(self, state: ctypes.c_void_p | None = None) -> ctypes.c_void_p:
        """fmi2GetFMUstate: a new FMU state, or the given one overwritten (a state from an earlier call of this
        component is reused without a new allocation). Raises :class:`ComponentError` when refused."""
        state = ctypes.c_void_p() if state is None else state
        self.check(self.dll.fmi2GetFMUstate(self.handle, ctypes.byref(state)), "fmi2GetFMUstate")
        return state

    def set_state(self, state: ctypes.c_void_p) -> None:
        """fmi2SetFMUstate: the component goes back to ``state``."""
        self.check(self.dll.fmi2SetFMUstate(self.handle, state), "fmi2SetFMUstate")

    def free_state(self, state: ctypes.c_void_p) -> None:
        """fmi2FreeFMUstate; nothing to do for an empty state or a closed component."""
        if state.value is not None and not self.closed:
            self.dll.fmi2FreeFMUstate(self.handle, ctypes.byref(state))

    def close(self) -> None:
        """Terminate (where allowed) and free the instance; safe to call twice and after a failure."""
        if self.closed:
            return
        self.closed = True
        self.dll.fmi2Terminate(self.handle)  # may be refused after a failure; freeing must happen regardless
        self.dll.fmi2FreeInstance(self.handle)
        self._fmu.freeLibrary()


class Component(Fmi2Instance, FmuComponent):
    """A named FMI 2.0 Co-Simulation instance of an FMU archive.

    Usage: ``Component("plant", path)``, then :meth:`set_parameters`, :meth:`initialize`, and
    :meth:`do_step` / :class:`IOBlock` in the loop; :meth:`close` at the end (also on failure).
    """

    def __init__(self, name: str, fmu_path: Path, logging: bool = False) -> None:
        self._open(name, fmu_path)
        md = self.model_description
        if md.coSimulation is None:
            raise ValueError(f"{name}: {self.path} has no Co-Simulation interface")
        self.variables: dict[str, Variable] = {
            v.name: Variable(v.name, v.valueReference, v.type, v.causality, v.variability, v.unit, v.start)
            for v in md.modelVariables
        }
        self._check_binary(Path(self.unzip_dir) / "binaries" / fmpy_platform / (md.coSimulation.modelIdentifier
                                                                                 + sharedLibraryExtension))
        self._fmu = load_binary(lambda: FMU2Slave(guid=md.guid, unzipDirectory=self.unzip_dir,
                                                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name))
        self._logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        # No FMPy logger proxy here: it routes every FMU's messages to the last logger registered in the
        # process. Without it a message arrives as its printf format (ours are pre-formatted, '%' as '%%').
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging)
        except Exception as exc:
            raise ComponentError(name, "fmi2Instantiate", 3, self.last_error() or str(exc)) from None
        self.dll = self._fmu.dll
        self.handle = ctypes.c_void_p(self._fmu.component)
        self._bind()

    def _on_log(self, env, instance, status, category, message) -> None:  # noqa: ANN001 (ctypes callback)
        text = (message or b"").decode(errors="replace").replace("%%", "%")
        self.log.append(LogRecord(self.name, int(status), (category or b"").decode(errors="replace"), text))

    def _bind(self) -> None:
        dll = self.dll
        for fn in ("fmi2GetReal", "fmi2SetReal"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, C_UINT_P, ctypes.c_size_t, C_DOUBLE_P]
            getattr(dll, fn).restype = ctypes.c_int
        for fn in ("fmi2GetBoolean", "fmi2SetBoolean"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, C_UINT_P, ctypes.c_size_t, C_INT_P]
            getattr(dll, fn).restype = ctypes.c_int
        dll.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        dll.fmi2DoStep.restype = ctypes.c_int
        dll.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                            ctypes.c_int, ctypes.c_double]
        for fn in ("fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
                   "fmi2Terminate"):
            getattr(dll, fn).restype = ctypes.c_int
        for fn in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
                   "fmi2FreeInstance"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p]
        for fn in ("fmi2GetFMUstate", "fmi2FreeFMUstate"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p)]
            getattr(dll, fn).restype = ctypes.c_int
        dll.fmi2SetFMUstate.argtypes, dll.fmi2SetFMUstate.restype = [ctypes.c_void_p, ctypes.c_void_p], ctypes.c_int
        self._do_step = dll.fmi2DoStep

    def native_calls(self) -> NativeCalls:
        dll = self.dll
        return NativeCalls(2, self.handle.value, function_address(dll.fmi2GetReal), function_address(dll.fmi2SetReal),
                           function_address(dll.fmi2GetBoolean), function_address(dll.fmi2DoStep))

    def initialize(self, start_time: float, stop_time: float | None) -> None:
        dll = self.dll
        self.check(dll.fmi2SetupExperiment(self.handle, 0, 0.0, start_time, 1 if stop_time is not None else 0,
                                           stop_time or 0.0), "fmi2SetupExperiment")
        self.check(dll.fmi2EnterInitializationMode(self.handle), "fmi2EnterInitializationMode")
        self.check(dll.fmi2ExitInitializationMode(self.handle), "fmi2ExitInitializationMode")
        self.time = start_time

    def do_step(self, t: float, h: float) -> int:
        return self._do_step(self.handle, t, h, 1)



#: an FMI 2.0 Co-Simulation component by its version's name (the FMI 3.0 one is component3.Fmi3Slave)
Fmi2Slave = Component
