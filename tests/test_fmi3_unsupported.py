"""The FMI 3.0 functions the FMUs do not provide (fmus/common/fmi3_unsupported.c), called through the binary:
each refuses with fmi3Error and a log line "<fn>: <why>" after the wrapper's allowed-state check; a get / set
of a type the FMU has no variables of accepts an empty call and refuses any value reference, naming it."""

from __future__ import annotations

import ctypes
import shutil
from collections.abc import Iterator

import fmpy
import pytest
from fmpy import extract, read_model_description

from cdpr_cosim.fmu.build import fmu_path

FMUS = ("cdpr_plant", "cdpr_controller", "cdpr_trajectory")
OK, ERROR = 0, 3
#: (library, instance, the log lines, the instantiation token)
Probe = tuple[ctypes.CDLL, ctypes.c_void_p, list[str], bytes]
LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
#: the types without variables, each with its get / set
NO_VARIABLES = ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64", "String", "Binary")
#: function -> (number of arguments after the instance, the reason its log line gives)
NOT_PROVIDED = {
    "fmi3GetNumberOfVariableDependencies": (2, "providesPerElementDependencies is false"),
    "fmi3GetVariableDependencies": (6, "providesPerElementDependencies is false"),
    "fmi3GetDirectionalDerivative": (8, "providesDirectionalDerivatives is false"),
    "fmi3GetAdjointDerivative": (8, "providesAdjointDerivatives is false"),
    "fmi3EnterConfigurationMode": (0, "there are no structural parameters"),
    "fmi3ExitConfigurationMode": (0, "there are no structural parameters"),
    "fmi3GetIntervalDecimal": (4, "there are no clocks"), "fmi3GetIntervalFraction": (5, "there are no clocks"),
    "fmi3GetShiftDecimal": (3, "there are no clocks"), "fmi3GetShiftFraction": (4, "there are no clocks"),
    "fmi3SetIntervalDecimal": (3, "there are no clocks"), "fmi3SetIntervalFraction": (4, "there are no clocks"),
    "fmi3SetShiftDecimal": (3, "there are no clocks"), "fmi3SetShiftFraction": (4, "there are no clocks"),
    "fmi3EvaluateDiscreteStates": (0, "providesEvaluateDiscreteStates is false"),
    "fmi3GetOutputDerivatives": (5, "maxOutputDerivativeOrder is 0"),
}


@pytest.fixture(params=FMUS)
def instance(request: pytest.FixtureRequest) -> Iterator[Probe]:
    """A Co-Simulation instance of the FMI 3.0 FMU in state Instantiated, through its own binary: (library,
    instance, the log lines, the instantiation token)."""
    archive = fmu_path(request.param, fmi_version="3.0")
    md = read_model_description(str(archive))
    unzipped = extract(str(archive))
    lib = ctypes.CDLL(f"{unzipped}/binaries/{fmpy.platform_tuple}/{request.param}{fmpy.sharedLibraryExtension}")
    lib.fmi3InstantiateCoSimulation.restype = ctypes.c_void_p
    lib.fmi3InstantiateScheduledExecution.restype = ctypes.c_void_p
    messages: list[str] = []
    logger = LOG(lambda env, status, category, message: messages.append(message.decode()))
    token = md.guid.encode()
    inst = ctypes.c_void_p(lib.fmi3InstantiateCoSimulation(b"probe", token, None, 0, 1, 0, 0, None, 0, None, logger,
                                                           None))
    assert inst.value
    yield lib, inst, messages, token
    lib.fmi3FreeInstance(inst)
    shutil.rmtree(unzipped, ignore_errors=True)
    del logger


def test_functions_not_provided_refuse_with_the_reason(instance: Probe) -> None:
    lib, inst, messages, _ = instance
    for name, (n_args, why) in NOT_PROVIDED.items():
        assert getattr(lib, name)(inst, *([None] * n_args)) == ERROR, name
        assert messages[-1] == f"{name}: not provided by this FMU ({why})"
    assert lib.fmi3ActivateModelPartition(inst, ctypes.c_uint32(0), ctypes.c_double(0.0)) == ERROR
    assert messages[-1] == "fmi3ActivateModelPartition: not provided by this FMU (no Scheduled Execution)"
    assert lib.fmi3EnterStepMode(inst) == ERROR  # allowed only in EventMode, which these FMUs never enter
    assert messages[-1] == "fmi3EnterStepMode: not allowed in state Instantiated"


def test_scheduled_execution_is_refused_at_instantiation(instance: Probe) -> None:
    lib, _, messages, token = instance
    logger = LOG(lambda env, status, category, message: messages.append(message.decode()))
    assert lib.fmi3InstantiateScheduledExecution(b"se", token, None, 0, 1, None, logger, None, None, None) is None
    assert messages[-1] == "fmi3InstantiateScheduledExecution: this FMU does not support Scheduled Execution"


def test_types_without_variables_accept_empty_calls_and_refuse_value_references(instance: Probe) -> None:
    lib, inst, messages, _ = instance
    buffer, sizes = (ctypes.c_double * 4)(), (ctypes.c_size_t * 4)()
    refs = (ctypes.c_uint32 * 2)(0, 99999)  # time (a Float64), an unknown value reference
    for kind in NO_VARIABLES:
        for op in ("Get", "Set"):
            fn = getattr(lib, f"fmi3{op}{kind}")
            extra = [sizes] if kind == "Binary" else []
            assert fn(inst, None, ctypes.c_size_t(0), *extra, buffer, ctypes.c_size_t(0)) == OK
            assert fn(inst, refs, ctypes.c_size_t(1), *extra, buffer, ctypes.c_size_t(1)) == ERROR
            assert messages[-1] == f"fmi3{op}{kind}: value reference 0 is 'time', a Float64 variable"
            assert fn(inst, ctypes.byref(refs, 4), ctypes.c_size_t(1), *extra, buffer, ctypes.c_size_t(1)) == ERROR
            assert messages[-1] == f"fmi3{op}{kind}: unknown value reference 99999"
    for op in ("Get", "Set"):
        assert getattr(lib, f"fmi3{op}Clock")(inst, refs, ctypes.c_size_t(1), buffer) == ERROR
        assert messages[-1] == f"fmi3{op}Clock: value reference 0 is 'time', a Float64 variable"
    assert lib.fmi3Terminate(inst) == ERROR  # not allowed in Instantiated: the state is unchanged
    lib.fmi3EnterInitializationMode(inst, 0, ctypes.c_double(0.0), ctypes.c_double(0.0), 0, ctypes.c_double(0.0))
    lib.fmi3ExitInitializationMode(inst)
    assert lib.fmi3Terminate(inst) == OK
    assert lib.fmi3SetInt8(inst, None, ctypes.c_size_t(0), buffer, ctypes.c_size_t(0)) == ERROR
    assert messages[-1] == "fmi3SetInt8: not allowed in state Terminated"
    assert lib.fmi3GetInt8(inst, None, ctypes.c_size_t(0), buffer, ctypes.c_size_t(0)) == OK
