"""Export a scenario's whole closed loop as an SSP 1.0 package (System Structure and Parameterization).

``export_ssp(scenario, "loop.ssp")`` writes a zip archive with

- ``SystemStructure.ssd``: one system with the components ``plant``, ``controller`` and ``trajectory``
  (``source="resources/<fmu>.fmu"``), a connector for every output and every connected input (with its type
  and unit), the connections (the default same-name wiring with the scenario's ``[[connection]]``
  overrides), the units, and a DefaultExperiment (start 0, the scenario's stop time) whose
  ``com.opensimulationplatform`` annotation gives OSP libcosim the fixed exchange step;
- ``resources/<instance>.ssv``: the parameter values the scenario gives each instance (the same values
  :func:`cdpr_cosim.system.robot_loop.component_parameters` gives our own master), bound to the component by an
  ``ssd:ParameterBinding``;
- ``resources/<fmu>.fmu``: the three FMI 2.0 FMUs, **with the same values baked in as start values**, so an
  importer that reads the package but does not apply parameter bindings still runs the scenario.

What SSP 1.0 cannot express is left out and reported: noise on connections, the coupling algorithm
(Jacobi or Gauss-Seidel), the recording. Importers differ in coupling: OSP libcosim's fixed-step algorithm
is our Jacobi; FMPy's ``simulate_ssp`` is Jacobi too, but starts every connection at 0.0 (see the README).

FMPy 0.3's ``fmpy.ssp`` reads parameter bindings (``source`` and inline) but ``simulate_ssp`` applies only
the ``parameter_set`` it is given, with names prefixed by the component: :func:`fmpy_parameter_set` makes it
from the package's bindings.
"""

from __future__ import annotations

import shutil
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import fmpy

from cdpr_cosim import __version__
from cdpr_cosim.cache import build_dir, kill_compilers
from cdpr_cosim.errors import UserError
from cdpr_cosim.fmu.build import zip_dir
from cdpr_cosim.fmu.export import ExportError, export_fmu
from cdpr_cosim.fmu.model_description import UNITS

NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
      'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
      'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
      'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"')
SSV_NS = ('xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
          'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"')


@dataclass
class _Var:
    name: str
    type: str
    causality: str
    unit: str | None


class _Declared:
    """What :func:`default_connections` and :func:`check_connections` need of a component: its variables."""

    def __init__(self, name: str, fmu: Path) -> None:
        md = fmpy.read_model_description(str(fmu), validate=False)
        if md.fmiVersion != "2.0":
            raise ExportError(f"{fmu}: an SSP of this project holds FMI 2.0 FMUs, not FMI {md.fmiVersion}")
        self.name = name
        self.fmu = fmu
        self.variables = {v.name: _Var(v.name, v.type, v.causality, v.unit) for v in md.modelVariables}

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == causality]


def _check_user_fmu(inst: str, fmu: Path, where: str) -> None:
    """A scenario's own FMU must be usable (a zip with a model description, an intact binary of its FMI version:
    loaded and freed once, as a run would) before it goes into a package; ExportError naming it otherwise."""
    from cdpr_cosim.cosim.loading import open_component

    try:
        open_component(inst, fmu).close()
    except Exception as exc:  # noqa: BLE001 (zip, XML, ELF and library loading all fail differently)
        detail = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise ExportError(f"{where}: fmus.{inst}: {fmu} is not a usable FMU ({detail})") from None


def _units_xml(units: set[str], prefix: str, indent: str) -> str:
    lines = [f"{indent}<{prefix}:Units>"]
    for unit in sorted(units):
        exps = "".join(f' {k}="{e}"' for k, e in UNITS.get(unit, {}).items())
        lines.append(f"{indent}  <ssc:Unit name={quoteattr(unit)}><ssc:BaseUnit{exps}/></ssc:Unit>")
    lines.append(f"{indent}</{prefix}:Units>")
    return "\n".join(lines)


def parameter_set_xml(name: str, values: dict[str, float], comp: _Declared) -> str:
    """An SSV parameter set (one Real per value, with the variable's unit)."""
    rows, units = [], set()
    for key, value in values.items():
        var = comp.variables[key]
        if var.type == "Boolean":
            rows.append(f'    <ssv:Parameter name={quoteattr(key)}><ssv:Boolean value="{str(bool(value)).lower()}"/>'
                        "</ssv:Parameter>")
            continue
        unit = f" unit={quoteattr(var.unit)}" if var.unit else ""
        if var.unit:
            units.add(var.unit)
        rows.append(f'    <ssv:Parameter name={quoteattr(key)}><ssv:Real value="{float(value)!r}"{unit}/>'
                    "</ssv:Parameter>")
    unit_block = ("\n" + _units_xml(units, "ssv", "  ")) if units else ""
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<ssv:ParameterSet {SSV_NS} version="1.0" name={quoteattr(name)}>\n'
            "  <ssv:Parameters>\n" + "\n".join(rows) + "\n  </ssv:Parameters>" + unit_block + "\n</ssv:ParameterSet>\n")


def _connector(var: _Var) -> str:
    if var.type == "Real":
        unit = f" unit={quoteattr(var.unit)}" if var.unit else ""
        typ = f"<ssc:Real{unit}/>"
    else:
        typ = f"<ssc:{var.type}/>"
    return f"          <ssd:Connector name={quoteattr(var.name)} kind=\"{var.causality}\">{typ}</ssd:Connector>"


def ssd_xml(sc_name: str, description: str, components: dict[str, _Declared], connections: list,
            stop_time: float, step: float) -> str:
    """The SystemStructure.ssd text (``connections``: :class:`~cdpr_cosim.cosim.connections.Connection`)."""
    connected = {(c.dst, c.dst_var) for c in connections}
    units: set[str] = set()
    elements = []
    for inst, comp in components.items():
        conns = [v for v in comp.variables.values() if v.causality == "output"
                 or (v.causality == "input" and (inst, v.name) in connected)]
        units |= {v.unit for v in conns if v.type == "Real" and v.unit}
        elements.append(
            f'      <ssd:Component name="{inst}" type="application/x-fmu-sharedlibrary" '
            f'source="resources/{comp.fmu.name}">\n'
            "        <ssd:Connectors>\n" + "\n".join(_connector(v) for v in conns) + "\n        </ssd:Connectors>\n"
            "        <ssd:ParameterBindings>\n"
            f'          <ssd:ParameterBinding source="resources/{inst}.ssv"/>\n'
            "        </ssd:ParameterBindings>\n"
            "      </ssd:Component>")
    rows = [f'      <ssd:Connection startElement="{c.src}" startConnector={quoteattr(c.src_var)} '
            f'endElement="{c.dst}" endConnector={quoteattr(c.dst_var)}/>' for c in connections]
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} version="1.0" name={quoteattr(sc_name)} generationTool="cdpr-cosim {__version__}">
  <ssd:System name="cdpr" description={quoteattr(description)}>
    <ssd:Elements>
{chr(10).join(elements)}
    </ssd:Elements>
    <ssd:Connections>
{chr(10).join(rows)}
    </ssd:Connections>
  </ssd:System>
{_units_xml(units, "ssd", "  ")}
  <ssd:DefaultExperiment startTime="0" stopTime="{stop_time!r}">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm>
          <osp:FixedStepAlgorithm baseStepSize="{step!r}"/>
        </osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def export_ssp(sc, out: Path) -> tuple[Path, list[str]]:  # noqa: ANN001 (a cdpr_cosim.scenario.schema.Scenario)
    """Write the SSP package of scenario ``sc`` to ``out``; returns the path and the warnings (what the
    package cannot carry)."""
    from cdpr_cosim.system.robot_loop import component_parameters, start_equilibrium

    out = Path(out)
    if out.suffix != ".ssp":
        raise ExportError(f"--out {out}: an SSP file name must end in .ssp")
    where = str(sc.source or "<scenario>")
    if sc.instances:
        raise ExportError(f"{where}: {sc.instances[0].key}: an SSP package of this project holds the closed loop's "
                          "plant, trajectory and controller; further instances are not exported yet")
    robot = sc.robot
    if robot is not None and (robot.elastic or robot.ncables != 4):
        what = "elastic cables with their winches and drives" if robot.elastic else f"{robot.ncables} cables"
        raise ExportError(f"{where}: robot {robot.name}: an SSP package of this project holds the rigid 4-cable "
                          f"loop's plant, trajectory and controller; this robot has {what}, not exported yet (its "
                          "plant exports on its own: cdpr-cosim export plant --robot FILE)")
    if sc.events:
        raise ExportError(f"{where}: [[event]] 1: an SSP package cannot carry scenario events; export the scenario "
                          "without its [[event]] entries")
    params = component_parameters(sc, start_equilibrium(sc))
    warnings = []
    if sc.noise:
        warnings.append(f"{where}: the scenario's [[noise]] is not in the SSP (SSP 1.0 cannot express it)")
    warnings.append(f"{where}: the coupling ({sc.algorithm}) is the importer's choice; OSP libcosim and FMPy "
                    "couple like our 'jacobi'")
    if sc.identify.enabled:
        warnings.append(f"{where}: controller.identify: the on-line identification needs Gauss-Seidel coupling "
                        "with held inputs; `cdpr-cosim run PACKAGE.ssp` refuses it otherwise (its default is "
                        "jacobi: add --algorithm gauss-seidel), an importer that couples like 'jacobi' corrupts it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with build_dir(out.parent) as tmp:  # beside out: on its file system, removed whatever happens
            _package(sc, out, tmp / "ssp", params, where)
    except UserError:
        raise
    except OSError as exc:  # a full disk, no permission
        raise ExportError(f"--out {out}: cannot write the SSP package there ({exc.strerror or exc}"
                          f"{f': {exc.filename}' if exc.filename else ''})") from None
    return out, warnings


def _package(sc, out: Path, root: Path, params: dict, where: str) -> None:  # noqa: ANN001 (a Scenario)
    """Write the SSP package of ``sc`` staged in ``root`` (a new directory) and zip it to ``out``."""
    from cdpr_cosim.cosim.connections import (
        Connection,
        WiringError,
        apply_overrides,
        check_connections,
        default_connections,
        parse_endpoint,
    )
    from cdpr_cosim.fmu.catalog import FMU_NAMES
    from cdpr_cosim.system.robot_loop import DEFAULT_ORDER

    resources = root / "resources"
    resources.mkdir(parents=True)
    targets = {inst: resources / f"{FMU_NAMES[inst]}.fmu" for inst in DEFAULT_ORDER}
    for inst in sc.fmus:
        _check_user_fmu(inst, sc.fmus[inst], where)
        shutil.copyfile(sc.fmus[inst], targets[inst])
    builds = [inst for inst in DEFAULT_ORDER if inst not in sc.fmus]
    pool = ThreadPoolExecutor(max_workers=2)  # the compiler runs outside the GIL
    try:
        list(pool.map(lambda inst: export_fmu(FMU_NAMES[inst], targets[inst], "2.0", params[inst]), builds))
    except BaseException:  # Ctrl-C or SIGTERM here: the builds in the threads stop now, not when they are done
        pool.shutdown(wait=False, cancel_futures=True)  # no next build starts ...
        kill_compilers()  # ... and the running ones fail at once (and clean up)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    components = {inst: _Declared(inst, targets[inst]) for inst in DEFAULT_ORDER}
    try:
        overrides = [Connection(*parse_endpoint(a), *parse_endpoint(b)) for a, b in sc.connections]
        connections = apply_overrides(default_connections(components), overrides)  # type: ignore[arg-type]
        check_connections(components, connections)  # type: ignore[arg-type]
    except WiringError as exc:
        raise ExportError(f"{where}: {exc}") from None
    for inst, comp in components.items():
        unknown = [k for k in params[inst] if k not in comp.variables]
        if unknown:
            raise ExportError(f"{where}: fmus.{inst}: {comp.fmu.name} has no variable '{unknown[0]}'")
        (resources / f"{inst}.ssv").write_text(parameter_set_xml(inst, params[inst], comp))
    description = (f"{sc.name}: {sc.description} " if sc.description else f"{sc.name}: ") + \
        f"closed loop of cdpr-cosim, exchange step {sc.step:g} s, {sc.stop_time:g} s"
    (root / "SystemStructure.ssd").write_text(
        ssd_xml(sc.name, description.strip(), components, connections, sc.stop_time, sc.step))
    zip_dir(root, out)


def fmpy_parameter_set(ssp: Path):  # noqa: ANN201 (an fmpy.ssp.ssd.ParameterSet)
    """The package's component parameter bindings as one FMPy ParameterSet with names ``<component>.<name>``,
    what ``fmpy.ssp.simulation.simulate_ssp(..., parameter_set=...)`` applies (it ignores the bindings)."""
    from fmpy.ssp.ssd import Parameter, ParameterSet, find_components, read_ssd

    ssd = read_ssd(str(ssp))
    out = ParameterSet(name="bindings")
    for comp in find_components(ssd.system):
        for binding in comp.parameterBindings:
            for values in binding.parameterValues:
                for p in values.parameters:
                    out.parameters.append(Parameter(name=f"{comp.name}.{p.name}", type=p.type, value=p.value,
                                                    unit=p.unit))
    return out


def ssp_members(ssp: Path) -> list[str]:
    """The file names inside an SSP package."""
    with zipfile.ZipFile(ssp) as archive:
        return archive.namelist()
