"""Shared fixtures: the plant FMU archive (built once, cached by content hash), its extraction, and a thin
wrapper around one FMPy instance that collects the FMU's log messages and can make raw FMI calls (returning
the status instead of raising, and passing NULL pointers)."""

from __future__ import annotations

import os
import sys
from pathlib import Path as _Path

# the tools the test extra installs into the environment (cmake) come first, even without an activated venv
os.environ["PATH"] = f"{_Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"

import ctypes
import inspect
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from cdpr_cosim.fmu.build import fmu_path

FMI2_OK, FMI2_WARNING, FMI2_DISCARD, FMI2_ERROR, FMI2_FATAL = 0, 1, 2, 3, 4

#: The 12 continuous states of the plant, in the order of the FMU's state vector.
STATE_NAMES: tuple[str, ...] = (
    "x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma",
)
TENSION_NAMES: tuple[str, ...] = tuple(f"tension[{i}]" for i in range(1, 5))
CABLE_LENGTH_NAMES: tuple[str, ...] = tuple(f"cable_length[{i}]" for i in range(1, 5))
OUTPUT_NAMES: tuple[str, ...] = STATE_NAMES + CABLE_LENGTH_NAMES
POSE0_NAMES: tuple[str, ...] = ("x0", "y0", "z0", "alpha0", "beta0", "gamma0")


@dataclass(frozen=True)
class LogRecord:
    instance: str
    status: int
    category: str
    message: str


class Instance:
    """One instance of an FMU (Co-Simulation or Model Exchange) with its log collected in ``self.log``.

    ``raw(name, *args)`` calls the FMI function ``name`` with this instance's component as the first argument
    and returns its status (FMPy's wrappers raise on errors instead); ``None`` passes a NULL pointer.
    """

    def __init__(self, fmu_dir: PlantFMU, kind: str = "CS", name: str = "plant", logging_on: bool = False,
                 guid: str | None = None) -> None:
        cls = {"CS": FMU2Slave, "ME": FMU2Model}[kind]
        self.kind = kind
        self.fmu_dir = fmu_dir
        self.vr = fmu_dir.vr
        self.log: list[LogRecord] = []
        self.fmu = cls(guid=guid or fmu_dir.md.guid, unzipDirectory=str(fmu_dir.unzipdir),
                       modelIdentifier=fmu_dir.model_identifier, instanceName=name)
        self.callbacks = make_callbacks(self.log)
        self.freed = False
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=logging_on)

    # ---- raw calls

    def raw(self, function: str, *args) -> int:
        """Call FMI function ``function`` (of either interface) on this component; return its status."""
        f = self.fmu._functions.get(function)
        if f is None:  # a function of the other interface (FMPy loads only its own): same C signature
            f = _c_function(self.fmu.dll, function)
        return f(self.fmu.component, *args)

    def exit_initialization_status(self, values: Mapping[str, float]) -> int:
        """Set up the experiment at t = 0, set ``values`` (start values of parameters), enter initialization
        mode (which must succeed) and return the status of leaving it: where a model checks its parameters."""
        self.fmu.setupExperiment(startTime=0.0)
        self.set(values)
        assert self.raw("fmi2EnterInitializationMode") == FMI2_OK
        return self.raw("fmi2ExitInitializationMode")

    def vrs(self, names: Iterable[str]):
        names = list(names)
        return (ctypes.c_uint * len(names))(*(self.vr[n] for n in names))

    def set_real_status(self, values: Mapping[str, float]) -> int:
        names = list(values)
        buf = (ctypes.c_double * len(names))(*(float(values[n]) for n in names))
        return self.raw("fmi2SetReal", self.vrs(names), len(names), buf)

    def get_real_status(self, names: Iterable[str]) -> tuple[int, np.ndarray]:
        names = list(names)
        buf = (ctypes.c_double * len(names))()
        status = self.raw("fmi2GetReal", self.vrs(names), len(names), buf)
        return status, np.array(buf[:])

    def do_step_status(self, t: float, h: float) -> int:
        return self.raw("fmi2DoStep", ctypes.c_double(t), ctypes.c_double(h), 1)

    def last_successful_time(self) -> float:
        value = ctypes.c_double(np.nan)
        status = self.raw("fmi2GetRealStatus", 2, ctypes.byref(value))  # fmi2LastSuccessfulTime
        assert status == FMI2_OK
        return value.value

    # ---- checked calls

    def set(self, values: Mapping[str, float]) -> None:
        status = self.set_real_status(values)
        assert status <= FMI2_WARNING, f"fmi2SetReal({list(values)}) returned {status}: {self.messages()}"

    def get(self, names: Iterable[str]) -> np.ndarray:
        status, values = self.get_real_status(names)
        assert status <= FMI2_WARNING, f"fmi2GetReal returned {status}: {self.messages()}"
        return values

    def outputs(self) -> np.ndarray:
        return self.get(OUTPUT_NAMES)

    def states(self) -> np.ndarray:
        return self.get(STATE_NAMES)

    def step(self, t: float, h: float) -> None:
        status = self.do_step_status(t, h)
        assert status == FMI2_OK, f"fmi2DoStep({t}, {h}) returned {status}: {self.messages()}"

    def initialize(self, start_values: Mapping[str, float] | None = None, start_time: float = 0.0,
                   stop_time: float | None = None) -> Instance:
        self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
        if start_values:
            self.set(start_values)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    # ---- FMU state

    def serialized_state(self) -> bytes:
        """The instance's FMU state, serialized (fmi2GetFMUstate + fmi2SerializeFMUstate)."""
        state = self.fmu.getFMUstate()
        try:
            return bytes(self.fmu.serializeFMUstate(state))
        finally:
            self.fmu.freeFMUstate(state)

    def restore(self, blob: bytes) -> None:
        """Continue from a serialized FMU state (fmi2DeSerializeFMUstate + fmi2SetFMUstate)."""
        state = self.fmu.deSerializeFMUstate(blob)
        try:
            self.fmu.setFMUstate(state)
        finally:
            self.fmu.freeFMUstate(state)

    # ---- log

    def messages(self, min_status: int = FMI2_OK) -> list[str]:
        return [r.message for r in self.log if r.status >= min_status]

    def errors(self) -> list[LogRecord]:
        return [r for r in self.log if r.status >= FMI2_ERROR]

    def warnings(self) -> list[LogRecord]:
        return [r for r in self.log if r.status == FMI2_WARNING]

    def free(self) -> None:
        if not self.freed:
            self.freed = True
            self.fmu.freeInstance()  # also releases this object's handle on the shared library


def _c_function(dll, name: str):
    """The C function ``name`` of ``dll`` with the argument and result types FMPy declares for it."""
    for cls in (FMU2Slave, FMU2Model):
        method = getattr(cls, name, None)
        if method is not None:
            break
    else:
        raise KeyError(name)
    sig = inspect.signature(method)
    argtypes = []
    for param in list(sig.parameters.values())[1:]:  # skip self
        annotation = param.annotation
        if isinstance(annotation, types.UnionType):
            annotation = typing.get_args(annotation)[0]
        argtypes.append(annotation)
    f = getattr(dll, name)
    f.argtypes = argtypes
    f.restype = ctypes.c_int if sig.return_annotation is int else sig.return_annotation
    return f


def make_callbacks(log: list[LogRecord]) -> fmi2CallbackFunctions:
    """FMI 2.0 callbacks whose logger appends to ``log``.

    The FMU formats its messages itself and escapes every '%' as '%%' (the logger is a printf-style
    function): the escape is undone here. No variadic arguments are read.
    """

    def logger(env, instance_name, status, category, message):
        log.append(LogRecord(
            instance=(instance_name or b"").decode("utf-8", "replace"),
            status=int(status),
            category=(category or b"").decode("utf-8", "replace"),
            message=(message or b"").decode("utf-8", "replace").replace("%%", "%"),
        ))

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
    return callbacks


class PlantFMU:
    """The extracted plant FMU: its archive, directory, model description and name -> value reference map."""

    def __init__(self, archive: Path, unzipdir: Path) -> None:
        self.archive = archive
        self.unzipdir = unzipdir
        self.md = fmpy.read_model_description(str(archive))
        self.model_identifier = self.md.coSimulation.modelIdentifier
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.starts = {v.name: float(v.start) for v in self.md.modelVariables if v.start is not None}
        self.library = unzipdir / "binaries" / fmpy.platform / f"{self.model_identifier}{fmpy.sharedLibraryExtension}"

    def start(self, names: Iterable[str]) -> np.ndarray:
        return np.array([self.starts[n] for n in names])


@pytest.fixture(scope="session")
def plant_fmu() -> Path:
    """The plant FMU archive, as ``fmu_path`` builds and caches it (default cache, so reruns are fast)."""
    return Path(fmu_path("cdpr_plant"))


@pytest.fixture(scope="session")
def plant(plant_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    unzipdir = Path(fmpy.extract(str(plant_fmu), str(tmp_path_factory.mktemp("cdpr_plant"))))
    return PlantFMU(plant_fmu, unzipdir)


def extracted_fmu(name: str, tmp: pytest.TempPathFactory) -> PlantFMU:
    """The project's FMU ``name`` (a model identifier) as ``fmu_path`` builds it, extracted into a fresh
    temporary directory (the loader works for any of the project's FMI 2.0 Co-Simulation FMUs)."""
    archive = Path(fmu_path(name))
    return PlantFMU(archive, Path(fmpy.extract(str(archive), str(tmp.mktemp(name)))))


@pytest.fixture
def instances():
    """Factory of instances of any extracted FMU, ``instances(fmu, name=..., kind="CS", logging_on=False)``;
    all freed at teardown."""
    created: list[Instance] = []

    def factory(fmu: PlantFMU, name: str = "instance", kind: str = "CS", logging_on: bool = False) -> Instance:
        inst = Instance(fmu, kind=kind, name=name, logging_on=logging_on)
        created.append(inst)
        return inst

    yield factory
    for inst in created:
        inst.free()


@pytest.fixture
def make_instance(plant: PlantFMU, instances):  # noqa: ANN001
    """Factory of plant instances, ``make_instance(kind="CS", name="plant", ...)``; all freed at teardown."""
    return lambda kind="CS", name="plant", logging_on=False: instances(plant, name=name, kind=kind,
                                                                       logging_on=logging_on)


@pytest.fixture(scope="session")
def log_callbacks():
    """``make_callbacks(log)``: FMI 2.0 callbacks whose logger appends LogRecords to the list ``log``."""
    return make_callbacks


@pytest.fixture(scope="session")
def model_core(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """The C model core alone (fmus/common/cdpr_model.c and the other common sources the controller FMU
    compiles: kinematics, linear algebra) as a shared library, built with the FMUs' flags (symbols visible),
    for tests of its functions on inputs no FMU interface can reach."""
    import subprocess

    from cdpr_cosim.fmu.build import CFLAGS, compiler, fmus_root, load_spec

    out = tmp_path_factory.mktemp("model_core") / "libcdpr_model.so"
    flags = [f for f in CFLAGS if f != "-fvisibility=hidden"]
    sources = [str(fmus_root() / "common" / name) for name in load_spec("cdpr_controller").common_sources
               if name.startswith("cdpr_") and name.endswith(".c")]  # the model core (no FMU glue)
    subprocess.run([compiler(), *flags, *sources, "-lm", "-o", str(out)], check=True, capture_output=True, text=True)
    return ctypes.CDLL(str(out))


def random_geometry_overrides(rng: np.random.Generator, geom) -> dict[str, float]:
    """FMU parameter values of a random geometry near ``geom`` (a ``cdpr_cosim.model.geometry.Geometry``):
    anchors +-0.4 m, attachment points +-0.1 m, mass 10..60 kg, a full random positive definite inertia,
    g 1..12 m/s^2."""
    from scipy.spatial.transform import Rotation

    values = dict(geom.fmu_parameters())
    for i in range(4):
        for k, c in enumerate("xyz"):
            values[f"anchor[{i + 1}].{c}"] = float(geom.anchors[i, k] + rng.uniform(-0.4, 0.4))
            values[f"attach[{i + 1}].{c}"] = float(geom.attach[i, k] + rng.uniform(-0.1, 0.1))
    values["mass"] = float(rng.uniform(10.0, 60.0))
    q = Rotation.random(random_state=rng).as_matrix()
    inertia = q @ np.diag(rng.uniform(0.2, 2.0, 3)) @ q.T  # symmetric positive definite, full
    for c, r, k in (("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2)):
        values[f"inertia.{c}"] = float(inertia[r, k])
    values["g"] = float(rng.uniform(1.0, 12.0))
    return values


def trajectory_reference(res, step: float):  # noqa: ANN001, ANN201
    """The trajectory FMU's recorded outputs of a co-simulation as a reference function t -> (pos, vel, acc)
    for :func:`cdpr_cosim.model.closed_loop.simulate_sampled` (t on the grid of exchange step ``step`` [s]): the
    NumPy loop then follows exactly the values the controller FMU was given."""
    ref = [res.stack([f"trajectory.{c}" for c in cols]) for cols in (
        ("x_des", "y_des", "z_des", "gamma_des"), ("vx_des", "vy_des", "vz_des", "dgamma_des"),
        ("ax_des", "ay_des", "az_des", "ddgamma_des"))]

    def reference(t):  # noqa: ANN001, ANN202
        k = np.rint(np.asarray(t) / step).astype(int)
        return ref[0][k], ref[1][k], ref[2][k]

    return reference


@pytest.fixture(autouse=True)
def _working_directory_unchanged():
    """No test may leave the process in another working directory (later tests name files relative to it)."""
    before = os.getcwd()
    yield
    after = os.getcwd()
    if after != before:
        os.chdir(before)
        pytest.fail(f"the test changed the working directory to {after}", pytrace=False)


@pytest.fixture(autouse=True)
def _signal_handlers_unchanged():
    """No test may leave SIGTERM or SIGINT handled otherwise than it found them: a SIGTERM left ignored is
    inherited by every subprocess that later tests start (which then cannot be stopped by it)."""
    import signal

    before = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    yield
    changed = [sig.name for sig, handler in before.items() if signal.getsignal(sig) != handler]
    for sig, handler in before.items():
        signal.signal(sig, handler)
    if changed:
        pytest.fail(f"the test left the handler of {', '.join(changed)} changed", pytrace=False)
