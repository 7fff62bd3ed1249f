"""FMI 3.0 details: the start values can be read in state Instantiated, as the FMI 3.0
state table allows (and PyFMI does right after loading), while calculated variables are refused there with a
message; the array descriptions name the coordinate index, not a template's placeholder."""

from __future__ import annotations

import math
import shutil

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

from cdpr_cosim.fmu.build import fmu_path

FMUS = ("cdpr_plant", "cdpr_controller", "cdpr_trajectory")


def _size(var) -> int:  # noqa: ANN001
    return math.prod(int(d.start) for d in var.dimensions) if var.dimensions else 1


def _start(var) -> list[float]:  # noqa: ANN001
    start = var.start
    return [float(v) for v in (start.split() if isinstance(start, str) else [start])]


@pytest.fixture(params=FMUS)
def instantiated(request):  # noqa: ANN201
    archive = fmu_path(request.param, fmi_version="3.0")
    md = read_model_description(str(archive))
    unzipped = extract(str(archive))
    messages: list[str] = []
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="probe")
    fmu.instantiate(loggingOn=True, logMessage=lambda env, status, category, message: messages.append(
        message.decode()))
    yield md, fmu, messages
    fmu.freeInstance()
    shutil.rmtree(unzipped, ignore_errors=True)


def test_every_start_value_can_be_read_in_state_instantiated(instantiated) -> None:
    md, fmu, _ = instantiated
    readable = [v for v in md.modelVariables if v.causality in ("parameter", "input") and v.type == "Float64"]
    values = fmu.getFloat64([v.valueReference for v in readable], sum(_size(v) for v in readable))
    expected = [x for v in readable for x in _start(v)]
    assert values == expected  # before: fmi3Error "not allowed in state Instantiated"
    booleans = [v for v in md.modelVariables if v.causality in ("parameter", "input") and v.type == "Boolean"]
    if booleans:
        assert fmu.getBoolean([v.valueReference for v in booleans]) == [bool(v.start) for v in booleans]
    time = next(v for v in md.modelVariables if v.causality == "independent")
    assert fmu.getFloat64([time.valueReference]) == [0.0]


def test_a_set_start_value_reads_back_in_state_instantiated(instantiated) -> None:
    md, fmu, _ = instantiated
    var = next(v for v in md.modelVariables if v.causality == "parameter" and v.type == "Float64" and not v.dimensions
               and v.variability != "constant")
    value = _start(var)[0] * 1.25 + 0.5
    fmu.setFloat64([var.valueReference], [value])
    assert fmu.getFloat64([var.valueReference]) == [value]


def test_calculated_variables_are_refused_in_state_instantiated_then_readable(instantiated) -> None:
    md, fmu, messages = instantiated
    output = next(v for v in md.modelVariables if v.causality == "output" and v.type == "Float64")
    with pytest.raises(FMICallException):
        fmu.getFloat64([output.valueReference], _size(output))
    assert "is calculated and has no value in state Instantiated" in messages[-1]
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    assert all(math.isfinite(v) for v in fmu.getFloat64([output.valueReference], _size(output)))


@pytest.mark.parametrize("name", FMUS)
def test_array_descriptions_name_the_coordinate_index(name: str) -> None:
    """Every 2-D array's description says what its two indices are (no template left in it): the element
    [i][j] with the range and meaning of each, and a coordinate array names j as x, y, z."""
    import re

    md = read_model_description(str(fmu_path(name, fmi_version="3.0")))
    arrays = [v for v in md.modelVariables if len(v.dimensions) == 2]
    for var in arrays:
        assert "c coordinate" not in var.description and "{" not in var.description, var.description
        assert re.search(r"element \[i\]\[j\]: i = 1\.\.\d+, j = 1\.\.\d+ for \S", var.description), var.description
        if "coordinate" in var.description:
            assert "coordinate j (x, y, z)" in var.description, var.description
    assert not any("{" in v.description for v in md.modelVariables)
