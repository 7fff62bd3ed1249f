"""Generate an FMI 2.0 modelDescription.xml from a :class:`~cdpr_cosim.fmu.variables.ModelSpec`."""

from __future__ import annotations

import hashlib
import uuid
from collections.abc import Iterable
from xml.sax.saxutils import quoteattr

from cdpr_cosim import __version__
from cdpr_cosim.fmu.variables import ModelSpec, Variable

#: SI base-unit exponents of every unit the tables may use (FMI 2.0 <BaseUnit>).
UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1}, "rad": {"rad": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "N": {"kg": 1, "m": 1, "s": -2},
    "N.s": {"kg": 1, "m": 1, "s": -1},
    "m/s": {"m": 1, "s": -1}, "rad/s": {"rad": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
    "rad/s2": {"rad": 1, "s": -2}, "kg.m2": {"kg": 1, "m": 2}, "1/s": {"s": -1}, "1/s2": {"s": -2},
    "1": {}, "Hz": {"s": -1}, "rad/m": {"rad": 1, "m": -1}, "N/m": {"kg": 1, "s": -2},
    "N/rad": {"kg": 1, "m": 1, "s": -2, "rad": -1}, "N.s/m": {"kg": 1, "s": -1},
    "N.s/rad": {"kg": 1, "m": 1, "s": -1, "rad": -1}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2}, "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "kg/m": {"kg": 1, "m": -1},
}
LOG_CATEGORIES = {
    "logEvents": "Informational messages: initialization, parameter summary",
    "logStatusWarning": "Warnings: clamped inputs, saturation, near-singular configurations",
    "logStatusError": "Errors: invalid calls and arguments, failed steps",
}


def interface_uuid(spec: ModelSpec, starts: dict[str, float], prefix: str = "") -> str:
    """``{uuid}`` hashed (SHA-256) from ``prefix``, the model identifier and every variable's name, type,
    causality, variability, value reference and start value: it changes whenever any of them changes."""
    text = prefix + spec.model_identifier + "".join(
        f"|{v.name}:{v.type}:{v.causality}:{v.variability}:{v.vr}:{starts.get(v.name)!r}" for v in spec.variables)
    return "{" + str(uuid.UUID(hashlib.sha256(text.encode()).hexdigest()[:32])) + "}"


def guid_for(spec: ModelSpec, starts: dict[str, float]) -> str:
    """A GUID that changes whenever the interface or a start value changes."""
    return interface_uuid(spec, starts)


def format_value(value: float | int | bool, type_name: str) -> str:
    """An XML attribute value: ``true``/``false`` for Boolean, a decimal integer for Integer (FMI 2.0) or
    Int32 (FMI 3.0), ``repr(float)`` (round-trips exactly) for Real/Float64."""
    if type_name == "Boolean":
        return "true" if value else "false"
    if type_name in ("Integer", "Int32"):
        return str(int(value))
    return repr(float(value))



def _scalar_variable(var: Variable, spec: ModelSpec, starts: dict[str, float]) -> str:
    attrs = [f"name={quoteattr(var.name)}", f'valueReference="{var.vr}"',
             f"description={quoteattr(var.description)}", f'causality="{var.causality}"',
             f'variability="{var.variability}"']
    if var.initial and var.causality != "input":
        attrs.append(f'initial="{var.initial}"')
    type_attrs = []
    if var.type == "Real" and var.unit:
        type_attrs.append(f"unit={quoteattr(var.unit)}")
    if var.derivative_of is not None:
        index = spec.variables.index(spec.by_name()[var.derivative_of]) + 1
        type_attrs.append(f'derivative="{index}"')
    if var.name in starts:
        type_attrs.append(f'start="{format_value(starts[var.name], var.type)}"')
    for key in ("min", "max"):
        if getattr(var, key) is not None:
            type_attrs.append(f'{key}="{format_value(getattr(var, key), var.type)}"')
    return (f"    <ScalarVariable {' '.join(attrs)}>\n"
            f"      <{var.type} {' '.join(type_attrs)}/>\n"
            f"    </ScalarVariable>")


def unit_definitions_xml(units: Iterable[str | None], context: str = "") -> str:
    """The ``<UnitDefinitions>`` element (FMI 2.0 and 3.0 alike) of the distinct non-empty ``units``, sorted.

    Raises:
        ValueError: a unit is not in :data:`UNITS` (the message starts with ``context: `` when given).
    """
    used = sorted({u for u in units if u})
    unknown = [u for u in used if u not in UNITS]
    if unknown:
        where = f"{context}: " if context else ""
        raise ValueError(f"{where}unit(s) {unknown} have no definition in UNITS")
    lines = ["  <UnitDefinitions>"]
    for unit in used:
        exps = "".join(f' {k}="{e}"' for k, e in UNITS[unit].items())
        lines.append(f"    <Unit name={quoteattr(unit)}><BaseUnit{exps}/></Unit>")
    lines.append("  </UnitDefinitions>")
    return "\n".join(lines)


def log_categories_xml() -> str:
    """The ``<LogCategories>`` element of :data:`LOG_CATEGORIES` (FMI 2.0 and 3.0 alike)."""
    categories = "\n".join(f"    <Category name={quoteattr(n)} description={quoteattr(d)}/>"
                           for n, d in LOG_CATEGORIES.items())
    return f"  <LogCategories>\n{categories}\n  </LogCategories>"


def _unit_definitions(spec: ModelSpec) -> str:
    return unit_definitions_xml((v.unit for v in spec.variables), spec.model_identifier)


def _model_structure(spec: ModelSpec) -> str:
    index = {v.name: n + 1 for n, v in enumerate(spec.variables)}

    def unknown(var: Variable) -> str:
        if var.state:
            deps = [var.name]
        elif var.depends is not None:
            deps = var.depends
        else:
            return f'      <Unknown index="{index[var.name]}"/>'
        return f'      <Unknown index="{index[var.name]}" dependencies="{" ".join(str(index[d]) for d in deps)}"/>'

    outputs = [v for v in spec.variables if v.causality == "output"]
    derivatives = [v for v in spec.variables if v.derivative_of is not None]
    initial = [v for v in spec.variables if v.initial == "calculated"]
    lines = ["  <ModelStructure>"]
    for tag, group, dependencies in (("Outputs", outputs, True), ("Derivatives", derivatives, True),
                                     ("InitialUnknowns", initial, False)):
        if group:
            lines.append(f"    <{tag}>")
            lines += [unknown(v) if dependencies else f'      <Unknown index="{index[v.name]}"/>' for v in group]
            lines.append(f"    </{tag}>")
    lines.append("  </ModelStructure>")
    return "\n".join(lines)


def model_description_xml(spec: ModelSpec, starts: dict[str, float], source_files: list[str]) -> str:
    """The whole modelDescription.xml text.

    ``starts`` maps variable names to their resolved start values; ``source_files`` are the file names
    listed under ``<SourceFiles>`` (relative to the archive's ``sources/``).
    """
    ident = spec.model_identifier
    sources = "".join(f'\n      <File name="{name}"/>' for name in source_files if name.endswith(".c"))
    caps = ('canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
            'canNotUseMemoryManagementFunctions="true" providesDirectionalDerivative="false"')
    interfaces = []
    if "ModelExchange" in spec.interfaces:
        interfaces.append(f'  <ModelExchange modelIdentifier="{ident}" {caps} completedIntegratorStepNotNeeded="true">'
                          f"\n    <SourceFiles>{sources}\n    </SourceFiles>\n  </ModelExchange>")
    if "CoSimulation" in spec.interfaces:
        interfaces.append(f'  <CoSimulation modelIdentifier="{ident}" {caps} '
                          'canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" '
                          'maxOutputDerivativeOrder="0" canRunAsynchronuously="false">'
                          f"\n    <SourceFiles>{sources}\n    </SourceFiles>\n  </CoSimulation>")
    variables = "\n".join(_scalar_variable(v, spec, starts) for v in spec.variables)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="{ident}"
  guid="{guid_for(spec, starts)}"
  description={quoteattr(spec.description)}
  generationTool="cdpr-cosim {__version__}"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">
{chr(10).join(interfaces)}
{_unit_definitions(spec)}
{log_categories_xml()}
  <DefaultExperiment startTime="0" stopTime="{spec.default_experiment[0]:g}" stepSize="{spec.default_experiment[1]:g}"/>
  <ModelVariables>
{variables}
  </ModelVariables>
{_model_structure(spec)}
</fmiModelDescription>
"""
