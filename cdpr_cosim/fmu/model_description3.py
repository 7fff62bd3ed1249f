"""FMI 3.0 modelDescription.xml and sources/buildDescription.xml from the same variable table as FMI 2.0.

The FMI 3.0 interface is a view of the FMI 2.0 one (:func:`fmi3_variables`):

- ``time`` is declared explicitly as the independent variable (value reference 0);
- every complete indexed family of Real variables (``tension[1]`` .. ``tension[4]``, ``anchor[1].x`` ..
  ``anchor[4].z``) becomes **one** Float64 array variable (``tension`` with dimension 4, ``anchor`` 4 x 3),
  when its members share causality, variability, unit and limits, are not states, and lie next to each
  other, in row-major order, in the model's value storage. Its elements keep the FMI 2.0 names under the
  structured naming convention (``tension[1]`` is element 1 of ``tension``; ``anchor[1].y`` is
  ``anchor[1][2]``);
- every other variable keeps its name and type (Real -> Float64, Integer -> Int32, Boolean -> Boolean);
- value references are unique over all types, counted from 1 in declaration order (derivatives last).

The model files never see FMI 3.0 value references: the generated header keeps the FMI 2.0 storage layout
(``VR_*`` are indices into ``ModelData.r`` / ``.i`` / ``.b``) and adds a table mapping each FMI 3.0 value
reference to its storage offset and element count (:func:`cdpr_cosim.fmu.c_header.c_header3`), so the shared
model core and model files compile unchanged under both wrappers.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

from cdpr_cosim import __version__
from cdpr_cosim.fmu.model_description import format_value, interface_uuid, log_categories_xml, unit_definitions_xml
from cdpr_cosim.fmu.variables import CABLES, FAMILY_ELEMENT, ModelSpec, Variable

FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


@dataclass
class Fmi3Variable:
    """One FMI 3.0 variable: a scalar, or an array over several FMI 2.0 scalars (``members``, row-major)."""

    name: str
    vr: int
    type: str  # Float64 | Int32 | Boolean
    causality: str
    variability: str
    description: str
    members: list[Variable] = field(default_factory=list)  # empty for time
    dims: tuple[int, ...] = ()
    unit: str | None = None

    @property
    def is_time(self) -> bool:
        return self.causality == "independent"

    @property
    def count(self) -> int:
        """Number of values (1 for a scalar)."""
        return math.prod(self.dims) if self.dims else 1

    @property
    def offset(self) -> int:
        """Index of the first element in the model's storage (``r``, ``i`` or ``b``); -1 for time."""
        return self.members[0].vr if self.members else -1

    @property
    def first(self) -> Variable:
        return self.members[0]


def _templates(spec: ModelSpec) -> dict[str, tuple[str, dict[str, list]]]:
    """Expanded name -> (description template, foreach table) for every family entry of the table."""
    out: dict[str, tuple[str, dict[str, list]]] = {}
    path = spec.directory / "variables.toml"
    data = tomllib.loads(path.read_text())
    entries = list(data.get("variable", []))
    for inc in data.get("include", []):
        entries += tomllib.loads((path.parent / inc).resolve().read_text()).get("variable", [])
    for entry in entries:
        foreach = entry.get("foreach")
        if not foreach:
            continue
        foreach = {k: list(range(1, spec.ncables + 1)) if v == CABLES else v for k, v in foreach.items()}
        keys = list(foreach)
        for combo in itertools.product(*(foreach[k] for k in keys)):
            name = entry["name"].format(**dict(zip(keys, (str(c) for c in combo), strict=True)))
            out[name] = (entry.get("description", ""), foreach)
    return out


def _array_description(members: list[Variable], templates: dict, dims: tuple[int, ...],
                       comps: list[str | None]) -> str:
    template, foreach = templates.get(members[0].name, (None, None))
    if template is None:
        text = members[0].description
    else:  # the element index reads i, a component (x, y, z) of a 2-D array "coordinate j (x, y, z)"
        names = ", ".join(str(c) for c in comps)
        components = [k for k, values in foreach.items()
                      if len(dims) == 2 and [str(v) for v in values] == [str(c) for c in comps]]
        for k in components:
            template = template.replace(f"{{{k}}} coordinate", f"coordinate {{{k}}}")
        text = template.format(**{k: f"j ({names})" if k in components else "i" for k in foreach})
    index = "i = 1.." + str(dims[0])
    if len(dims) == 2:
        index += ", j = 1.." + str(dims[1]) + " for " + ", ".join(str(c) for c in comps)
        return f"{text}; element [i][j]: {index}"
    return f"{text}; element [i]: {index}"


def fmi3_variables(spec: ModelSpec) -> list[Fmi3Variable]:
    """The FMI 3.0 variables of a model, in declaration order, ``time`` first (see the module docstring)."""
    templates = _templates(spec)
    names = set(spec.by_name())
    families: dict[str, list[Variable]] = {}
    for var in spec.variables:
        match = FAMILY_ELEMENT.match(var.name)
        if match:
            families.setdefault(match.group(1), []).append(var)
    arrays = {base: shape for base, group in families.items() if (shape := _as_array(base, group, names))}
    out = [Fmi3Variable("time", 0, "Float64", "independent", "continuous", "Simulation time", unit="s")]
    for var in spec.variables:
        match = FAMILY_ELEMENT.match(var.name)
        if match and match.group(1) in arrays:
            base = match.group(1)
            group = families[base]
            if var is group[0]:
                dims, comps = arrays[base]
                desc = _array_description(group, templates, dims, comps)
                out.append(Fmi3Variable(base, len(out), "Float64", var.causality, var.variability, desc, group,
                                        dims, var.unit))
            continue
        out.append(Fmi3Variable(var.name, len(out), FMI3_TYPES[var.type], var.causality, var.variability,
                                var.description, [var], (), var.unit if var.type == "Real" else None))
    return out


def _as_array(base: str, group: list[Variable], names: set[str]) -> tuple[tuple[int, ...], list] | None:
    """(dims, components) when ``group`` can be one FMI 3.0 array variable, else None."""
    if base in names or len(group) < 2:
        return None
    first = group[0]
    if first.type != "Real" or first.derivative_of is not None:
        return None
    same = ("type", "causality", "variability", "unit", "min", "max")
    if any(getattr(v, a) != getattr(first, a) for v in group for a in same) or any(v.state for v in group):
        return None
    if any(v.vr != first.vr + n for n, v in enumerate(group)):  # contiguous storage, declaration order
        return None
    parsed = [FAMILY_ELEMENT.match(v.name) for v in group]
    indices = [int(m.group(2)) for m in parsed]
    comps: list[str | None] = []
    for m in parsed:
        if m.group(3) not in comps:
            comps.append(m.group(3))
    n = len(group) // len(comps)
    expected = [(i, c) for i in range(1, n + 1) for c in comps]  # row-major
    if [(i, m.group(3)) for i, m in zip(indices, parsed, strict=True)] != expected:
        return None
    return ((n,), comps) if comps == [None] else ((n, len(comps)), comps)


def instantiation_token(spec: ModelSpec, starts: dict[str, float]) -> str:
    """The FMI 3.0 instantiation token: changes with the interface or any start value, differs from the GUID
    of the FMI 2.0 build of the same table."""
    return interface_uuid(spec, starts, "fmi3|")


def _initial(var: Fmi3Variable) -> str | None:
    if var.is_time or var.causality == "input":
        return None
    return var.first.initial


def _variable_xml(var: Fmi3Variable, starts: dict[str, float], vr_of: dict[str, int]) -> str:
    attrs = [f"name={quoteattr(var.name)}", f'valueReference="{var.vr}"', f"description={quoteattr(var.description)}",
             f'causality="{var.causality}"', f'variability="{var.variability}"']
    initial = _initial(var)
    if initial:
        attrs.append(f'initial="{initial}"')
    if var.unit:
        attrs.append(f"unit={quoteattr(var.unit)}")
    if var.members:
        first = var.first
        if first.derivative_of is not None:
            attrs.append(f'derivative="{vr_of[first.derivative_of]}"')
        if all(m.name in starts for m in var.members):
            attrs.append('start="' + " ".join(format_value(starts[m.name], var.type) for m in var.members) + '"')
        for key in ("min", "max"):
            if getattr(first, key) is not None:
                attrs.append(f'{key}="{format_value(getattr(first, key), var.type)}"')
    dims = "".join(f'\n      <Dimension start="{d}"/>' for d in var.dims)
    if dims:
        return f"    <{var.type} {' '.join(attrs)}>{dims}\n    </{var.type}>"
    return f"    <{var.type} {' '.join(attrs)}/>"


def _unit_definitions(variables: list[Fmi3Variable]) -> str:
    return unit_definitions_xml(v.unit for v in variables)


def _model_structure(spec: ModelSpec, variables: list[Fmi3Variable]) -> str:
    owner = {m.name: v for v in variables for m in v.members}

    def deps(var: Fmi3Variable) -> str:
        first = var.first
        names = [first.name] if first.state else first.depends
        if names is None:
            return ""
        vrs = sorted({owner[n].vr for n in names})
        return f' dependencies="{" ".join(str(vr) for vr in vrs)}"'

    lines = ["  <ModelStructure>"]
    for var in variables:
        if var.causality == "output":
            lines.append(f'    <Output valueReference="{var.vr}"{deps(var)}/>')
    for var in variables:
        if var.members and var.first.derivative_of is not None:
            lines.append(f'    <ContinuousStateDerivative valueReference="{var.vr}"/>')
    for var in variables:
        if var.members and _initial(var) == "calculated":
            lines.append(f'    <InitialUnknown valueReference="{var.vr}"/>')
    lines.append("  </ModelStructure>")
    return "\n".join(lines)


def model_description3_xml(spec: ModelSpec, starts: dict[str, float]) -> str:
    """The whole FMI 3.0 modelDescription.xml text (``starts``: variable name -> resolved start value)."""
    ident = spec.model_identifier
    variables = fmi3_variables(spec)
    vr_of = {m.name: v.vr for v in variables for m in v.members}
    caps = 'canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false"'
    interfaces = []
    if "ModelExchange" in spec.interfaces:
        interfaces.append(f'  <ModelExchange modelIdentifier="{ident}" {caps} needsCompletedIntegratorStep="false"/>')
    if "CoSimulation" in spec.interfaces:
        interfaces.append(f'  <CoSimulation modelIdentifier="{ident}" {caps} '
                          'canHandleVariableCommunicationStepSize="true" maxOutputDerivativeOrder="0" '
                          'providesIntermediateUpdate="false" mightReturnEarlyFromDoStep="false" '
                          'hasEventMode="false"/>')
    body = "\n".join(_variable_xml(v, starts, vr_of) for v in variables)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="{ident}"
  instantiationToken="{instantiation_token(spec, starts)}"
  description={quoteattr(spec.description)}
  generationTool="cdpr-cosim {__version__}"
  variableNamingConvention="structured">
{chr(10).join(interfaces)}
{_unit_definitions(variables)}
{log_categories_xml()}
  <DefaultExperiment startTime="0" stopTime="{spec.default_experiment[0]:g}" stepSize="{spec.default_experiment[1]:g}"/>
  <ModelVariables>
{body}
  </ModelVariables>
{_model_structure(spec, variables)}
</fmiModelDescription>
"""


_BUILD_NOTE = "The FMI 3.0 wrapper, the model core and the model file; needs the FMI 3.0 headers (no FMI 2.0 ones)"


def build_description_xml(model_identifier: str, c_files: list[str], defines: tuple[str, ...] = ()) -> str:
    """sources/buildDescription.xml: one C99 source file set, includes from sources/, linked with libm;
    ``defines`` (``-DNAME=VALUE`` flags) become its preprocessor definitions."""
    files = "".join(f'\n        <SourceFile name="{name}"/>' for name in c_files)
    for flag in defines:
        key, _, value = flag.removeprefix("-D").partition("=")
        files += f'\n        <PreprocessorDefinition name="{key}" value="{value}"/>'

    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="{model_identifier}" description="{_BUILD_NOTE}">
    <SourceFileSet language="C99">{files}
        <IncludeDirectory name="."/>
    </SourceFileSet>
    <Library name="m" external="true" description="the C math library"/>
  </BuildConfiguration>
</fmiBuildDescription>
"""
