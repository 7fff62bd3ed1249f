"""An FMI 3.0 Co-Simulation component, with the interface of every component (:mod:`.component`).

FMI 3.0 differs from FMI 2.0 where the master touches it:

- **array variables**: one value reference stands for all the elements of an array (our plant's ``tension``
  (4) and ``anchor`` (4 x 3)); a get or set passes the values of every element of every value reference it
  names (``nValues``). The master keeps one scalar name per element, FMI 2.0 style, as the structured naming
  convention writes them: ``tension[1]`` .. ``tension[4]``, ``anchor[1][1]`` .. ``anchor[4][3]`` (1-based,
  row-major). The elements of an N x 3 array are also reachable as ``anchor[i].x|y|z``, the FMI 2.0 names of
  this project's FMUs (see cdpr_cosim.fmu.model_description3), so one parameter table serves both versions;
- the getters and setters are per type (Float64, Boolean as C ``bool``, ...) and take ``nValues``;
- ``fmi3DoStep`` has out-arguments (event handling needed, terminate, early return, last successful time);
  a requested termination fails the step.

:class:`IOBlock3` is the prepared get/set of a list of scalar names. When the names are whole arrays in
declaration order (every output read, the inputs of a component fed from one place) the FMI call reads and
writes the master's buffer itself; otherwise (some elements of an array, or Booleans, which FMI 3.0 passes as
1-byte ``bool``) the call goes through ``raw``, all the values of the value references named, and ``index``
maps the block's values to their places in it. A set of some elements of an array writes the others with the
values they have (start values, or parameters set): the plan sets an array from one block only
(:meth:`Fmi3Slave.settable_alone`).
"""

from __future__ import annotations

import ctypes
import math
import re
from pathlib import Path

import numpy as np
from fmpy import platform_tuple, sharedLibraryExtension
from fmpy.fmi3 import FMU3Slave

from cdpr_cosim.cosim.component import (
    ComponentError,
    FmuComponent,
    LogRecord,
    NativeCalls,
    Variable,
    function_address,
    load_binary,
)

_c_double_p = ctypes.POINTER(ctypes.c_double)
_c_uint_p = ctypes.POINTER(ctypes.c_uint)
_c_bool_p = ctypes.POINTER(ctypes.c_bool)
#: FMI 3.0 type -> the master's type name (as FMI 2.0 says it)
TYPES = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "Int32": "Integer", "Int64": "Integer",
         "Int16": "Integer", "Int8": "Integer", "UInt32": "Integer", "UInt64": "Integer", "UInt16": "Integer",
         "UInt8": "Integer", "String": "String", "Binary": "Binary", "Clock": "Clock"}
#: column names of an N x 3 array's elements under this project's FMI 2.0 naming (``anchor[1].x``)
XYZ = ("x", "y", "z")
_ALIAS = re.compile(r"^(.+)\[(\d+)\]\.([xyz])$")


class Element:
    """Where a scalar name lives: value reference ``vr``, element ``index`` of the ``count`` it has."""

    __slots__ = ("vr", "index", "count")

    def __init__(self, vr: int, index: int, count: int) -> None:
        self.vr, self.index, self.count = vr, index, count


class IOBlock3:
    """A fixed set of Float64 (or Boolean) scalars of an FMI 3.0 component read or written in one call (see the
    module docstring); ``values`` (float64, or int32 for Booleans, like the FMI 2.0 block) is the master's side."""

    def __init__(self, component: Fmi3Variables, names: list[str], type_name: str = "Real",
                 values: np.ndarray | None = None) -> None:
        self.component = component
        self.names = list(names)
        self.type = type_name
        for n in names:
            if component.variable(n).type != type_name:
                raise ValueError(f"{component.name}.{n} is a {component.variable(n).type}, not a {type_name}")
        elements = [component.element(n) for n in names]
        vrs: list[int] = []
        for e in elements:
            if e.vr not in vrs:
                vrs.append(e.vr)
        dtype = np.float64 if type_name == "Real" else np.int32
        if values is None:
            values = np.zeros(len(names), dtype=dtype)
        if values.dtype != dtype or values.shape != (len(names),) or not values.flags.c_contiguous:
            raise ValueError("IOBlock values must be a contiguous array of the right type and length")
        self.values = values
        self.vr = (ctypes.c_uint * max(len(vrs), 1))(*vrs)
        self.n_vr = len(vrs)
        start = {}
        n_raw = 0
        for vr in vrs:
            start[vr] = n_raw
            n_raw += component.count(vr)
        positions = np.array([start[e.vr] + e.index for e in elements], dtype=np.intp)
        whole = n_raw == len(names) and bool((positions == np.arange(len(names))).all())
        suffix = "Float64" if type_name == "Real" else "Boolean"
        self.get_function, self.set_function = f"fmi3Get{suffix}", f"fmi3Set{suffix}"
        dll = component.dll
        self._get, self._set = getattr(dll, self.get_function), getattr(dll, self.set_function)
        if whole and type_name == "Real":
            #: None: the FMI call uses ``values``; else all the values of the value references (``n_raw``)
            self.raw: np.ndarray | None = None
            self.index: np.ndarray | None = None
            self._ptr = values.ctypes.data_as(_c_double_p)
        else:
            raw_type = np.float64 if type_name == "Real" else np.uint8
            self.raw = np.concatenate([component.known_values(vr) for vr in vrs]).astype(raw_type)
            self.index = positions
            self._ptr = self.raw.ctypes.data_as(_c_double_p if type_name == "Real" else _c_bool_p)
        self._n_vr = ctypes.c_size_t(self.n_vr)
        self._n_values = ctypes.c_size_t(n_raw)

    def get(self) -> int:
        """Read the variables into ``values``; returns the FMI status."""
        status = self._get(self.component.handle, self.vr, self._n_vr, self._ptr, self._n_values)
        if self.raw is not None:
            self.values[:] = self.raw[self.index]
        return status

    def set(self) -> int:
        """Write ``values`` to the variables (the other elements of a partly named array unchanged); returns
        the FMI status."""
        if self.raw is not None:
            self.raw[self.index] = self.values
        return self._set(self.component.handle, self.vr, self._n_vr, self._ptr, self._n_values)


class Fmi3Variables:
    """The FMI 3.0 variable handling shared by the Co-Simulation and the Model Exchange component: one
    :class:`~.component.Variable` per scalar element (see the module docstring), :meth:`element` says where
    it lives; the get/set blocks are :class:`IOBlock3`."""

    def _scalarize(self, md) -> None:  # noqa: ANN001 (an fmpy ModelDescription)
        """One Variable per scalar element, the element table, the known values of every Float64 array."""
        self.variables: dict[str, Variable] = {}
        self._elements: dict[str, Element] = {}
        self._counts: dict[int, int] = {}
        self._known: dict[int, np.ndarray] = {}
        self._aliases: dict[str, str] = {}
        for v in md.modelVariables:
            if v.causality == "independent":
                continue
            dims = []
            for d in v.dimensions:
                if d.start is None:
                    raise ValueError(f"{self.name}: {self.path}: array '{v.name}' has a size set by a structural "
                                     "parameter; only fixed-size arrays are supported")
                dims.append(int(d.start))
            count = math.prod(dims) if dims else 1
            kind = TYPES.get(v.type, v.type)
            starts = v.start.split() if isinstance(v.start, str) and dims else [v.start] * count
            self._counts[v.valueReference] = count
            if kind == "Real":
                self._known[v.valueReference] = np.array(
                    [float(x) if x not in (None, "") else 0.0 for x in starts], dtype=np.float64)
            elif kind == "Boolean":
                self._known[v.valueReference] = np.array(
                    [1.0 if str(x).lower() in ("true", "1") else 0.0 for x in starts])
            for e, index in enumerate(np.ndindex(*dims) if dims else [()]):
                element = v.name + "".join(f"[{i + 1}]" for i in index)
                self.variables[element] = Variable(element, v.valueReference, kind, v.causality, v.variability,
                                                   v.unit, starts[e] if e < len(starts) else None)
                self._elements[element] = Element(v.valueReference, e, count)
                if len(dims) == 2 and dims[1] == len(XYZ):
                    self._aliases[f"{v.name}[{index[0] + 1}].{XYZ[index[1]]}"] = element

    def _on_log(self, env, status, category, message) -> None:  # noqa: ANN001 (ctypes callback)
        text = (message or b"").decode(errors="replace")
        self.log.append(LogRecord(self.name, int(status), (category or b"").decode(errors="replace"), text))

    # ------------------------------------------------------------------------------------------ variables

    def variable(self, name: str) -> Variable:
        return super().variable(self._aliases.get(name, name))

    def element(self, name: str) -> Element:
        """Value reference and element index of a scalar name (or its ``[i].x`` alias)."""
        self.variable(name)
        return self._elements[self._aliases.get(name, name)]

    def count(self, vr: int) -> int:
        """The number of elements of value reference ``vr`` (1 for a scalar)."""
        return self._counts[vr]

    def known_values(self, vr: int) -> np.ndarray:
        """The values of every element of ``vr`` as far as the master knows them (start values, then what
        :meth:`set_parameters` set)."""
        return self._known[vr].copy()

    def io_block(self, names: list[str], type_name: str = "Real", values: np.ndarray | None = None) -> IOBlock3:
        return IOBlock3(self, names, type_name, values)

    def settable_alone(self, names: list[str]) -> bool:
        elements = [self.element(n) for n in names]
        vrs = {e.vr for e in elements}
        return sum(self._counts[vr] for vr in vrs) == len(elements) and len({(e.vr, e.index) for e in elements}) \
            == len(elements)

    def set_parameters(self, values: dict[str, float]) -> None:
        super().set_parameters(values)
        for key, value in values.items():
            e = self.element(key)
            if e.vr in self._known:
                self._known[e.vr][e.index] = float(value)


    def _bind_io(self) -> None:
        """Argument types of the get/set, life-cycle and FMU-state functions both interfaces share."""
        dll = self.dll
        for fn in ("fmi3GetFloat64", "fmi3SetFloat64"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, _c_uint_p, ctypes.c_size_t, _c_double_p, ctypes.c_size_t]
            getattr(dll, fn).restype = ctypes.c_int
        for fn in ("fmi3GetBoolean", "fmi3SetBoolean"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, _c_uint_p, ctypes.c_size_t, _c_bool_p, ctypes.c_size_t]
            getattr(dll, fn).restype = ctypes.c_int
        dll.fmi3EnterInitializationMode.argtypes = [ctypes.c_void_p, ctypes.c_bool, ctypes.c_double, ctypes.c_double,
                                                    ctypes.c_bool, ctypes.c_double]
        for fn in ("fmi3EnterInitializationMode", "fmi3ExitInitializationMode", "fmi3Terminate"):
            getattr(dll, fn).restype = ctypes.c_int
        for fn in ("fmi3ExitInitializationMode", "fmi3Terminate", "fmi3FreeInstance"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p]
        for fn in ("fmi3GetFMUState", "fmi3FreeFMUState"):
            getattr(dll, fn).argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p)]
            getattr(dll, fn).restype = ctypes.c_int
        dll.fmi3SetFMUState.argtypes, dll.fmi3SetFMUState.restype = [ctypes.c_void_p, ctypes.c_void_p], ctypes.c_int

    def get_state(self, state: ctypes.c_void_p | None = None) -> ctypes.c_void_p:
        """fmi3GetFMUState: a new FMU state, or the given one overwritten."""
        state = ctypes.c_void_p() if state is None else state
        self.check(self.dll.fmi3GetFMUState(self.handle, ctypes.byref(state)), "fmi3GetFMUState")
        return state

    def set_state(self, state: ctypes.c_void_p) -> None:
        """fmi3SetFMUState: the component goes back to ``state``."""
        self.check(self.dll.fmi3SetFMUState(self.handle, state), "fmi3SetFMUState")

    def free_state(self, state: ctypes.c_void_p) -> None:
        """fmi3FreeFMUState; nothing to do for an empty state or a closed component."""
        if state.value is not None and not self.closed:
            self.dll.fmi3FreeFMUState(self.handle, ctypes.byref(state))

    def close(self) -> None:
        """Terminate (where allowed) and free the instance; safe to call twice and after a failure."""
        if self.closed:
            return
        self.closed = True
        self.dll.fmi3Terminate(self.handle)
        self.dll.fmi3FreeInstance(self.handle)
        self._fmu.freeLibrary()


class Fmi3Slave(Fmi3Variables, FmuComponent):
    """A named FMI 3.0 Co-Simulation instance of an FMU archive (the interface of :class:`.component.Component`).

    ``variables`` has one entry per scalar element (see the module docstring); :meth:`element` says where it
    lives."""

    fmi_version = "3.0"
    step_function = "fmi3DoStep"

    def __init__(self, name: str, fmu_path: Path, logging: bool = False) -> None:
        self._open(name, fmu_path)
        md = self.model_description
        if md.coSimulation is None:
            raise ValueError(f"{name}: {self.path} has no Co-Simulation interface")
        self._scalarize(md)
        ident = md.coSimulation.modelIdentifier
        self._check_binary(Path(self.unzip_dir) / "binaries" / platform_tuple / (ident + sharedLibraryExtension))
        self._fmu = load_binary(lambda: FMU3Slave(guid=md.guid, unzipDirectory=self.unzip_dir, modelIdentifier=ident,
                                                  instanceName=name))
        try:
            self._fmu.instantiate(loggingOn=logging, logMessage=self._on_log)
        except Exception as exc:
            raise ComponentError(name, "fmi3InstantiateCoSimulation", 3, self.last_error() or str(exc)) from None
        self.dll = self._fmu.dll
        self.handle = ctypes.c_void_p(self._fmu.component)
        self._bind()

    def _bind(self) -> None:
        self._bind_io()
        dll = self.dll
        dll.fmi3DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool, _c_bool_p,
                                   _c_bool_p, _c_bool_p, _c_double_p]
        dll.fmi3DoStep.restype = ctypes.c_int
        self._do_step = dll.fmi3DoStep
        self._event, self._terminate, self._early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
        self._last = ctypes.c_double()
        self._out = (ctypes.byref(self._event), ctypes.byref(self._terminate), ctypes.byref(self._early),
                     ctypes.byref(self._last))

    def native_calls(self) -> NativeCalls:
        dll = self.dll
        return NativeCalls(3, self.handle.value, function_address(dll.fmi3GetFloat64),
                           function_address(dll.fmi3SetFloat64), function_address(dll.fmi3GetBoolean),
                           function_address(dll.fmi3DoStep))

    # ---------------------------------------------------------------------------------------- life cycle

    def initialize(self, start_time: float, stop_time: float | None) -> None:
        dll = self.dll
        self.check(dll.fmi3EnterInitializationMode(self.handle, False, 0.0, start_time, stop_time is not None,
                                                   stop_time or 0.0), "fmi3EnterInitializationMode")
        self.check(dll.fmi3ExitInitializationMode(self.handle), "fmi3ExitInitializationMode")
        self.time = start_time

    def do_step(self, t: float, h: float) -> int:
        status = self._do_step(self.handle, t, h, True, *self._out)
        if self._terminate.value and status < 3:
            self.log.append(LogRecord(self.name, 3, "logStatusError", "fmi3DoStep: the FMU requested termination"))
            return 3
        return status
