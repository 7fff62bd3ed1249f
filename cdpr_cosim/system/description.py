"""A system as data, and its instantiation: which FMU instances, with which start values, wired how.

A :class:`SystemDescription` holds the instances (name, FMU archive, start values, interface) in the order a
Gauss-Seidel step visits them, the explicit connections (:class:`Link`, each a concrete ``src.var -> dst.var``
or the rule ``src.* -> dst.*``: every output of ``src`` named like an input of ``dst``), whether every other
input is fed by the one output of its name on another instance (the same-name wiring of docs/model.md), and the
noise on inputs. It knows nothing of robots or scenarios: :mod:`cdpr_cosim.system.robot_loop` derives the
description of a scenario's closed loop, and any other source of a system (a further instance declared in a
scenario, an SSP package) is one more way to fill it.

:func:`instantiate` opens, parameterizes and wires any description into a :class:`WiredSystem` (components,
connections, noise specs) ready for :class:`~cdpr_cosim.cosim.algorithm.CoSimulation`; a refusal is a
:class:`~cdpr_cosim.scenario.validation.ScenarioError` naming the description's source and the entry.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from cdpr_cosim.cosim.component import Component, ComponentError, FmuComponent, LogRecord
from cdpr_cosim.cosim.connections import (
    Connection,
    WiringError,
    algebraic_self_loops,
    apply_overrides,
    check_connections,
    default_connections,
    parse_endpoint,
)
from cdpr_cosim.cosim.loading import FmuInterfaceError, open_component
from cdpr_cosim.cosim.model_exchange import Integrator
from cdpr_cosim.cosim.noise import NoiseSpec
from cdpr_cosim.scenario.validation import ScenarioError

__all__ = ["ALL_MATCHING", "Instance", "Link", "NoiseSource", "SystemDescription", "WiredSystem", "instantiate"]

#: the variable part of a :class:`Link` that stands for every same-named output/input pair of its two instances
ALL_MATCHING = "*"


@dataclass(frozen=True)
class Instance:
    """One FMU instance of a system.

    Attributes:
        name: the instance name (the prefix of its results' columns).
        fmu: the FMU archive (FMI 2.0 or 3.0).
        parameters: start values set before initialization, by variable name.
        interface: ``"co-simulation"`` or ``"model-exchange"`` (integrated by the master).
        label: how a refusal names where the user gave this instance (``"fmus.plant"``, ``"instance[0]
            (probe)"``); None for the project's own FMUs, which are loaded without the interface checks.
        shown: how a refusal names the FMU file (default: ``fmu``; an SSP package's resource name, say).
    """

    name: str
    fmu: Path
    parameters: Mapping[str, float] = field(default_factory=dict)
    interface: str = "co-simulation"
    label: str | None = None
    shown: str | None = None


@dataclass(frozen=True)
class Link:
    """An explicit connection ``src.src_var -> dst.dst_var``; with both variables :data:`ALL_MATCHING`, every
    output of ``src`` whose name is an input of ``dst``. ``label`` names it in a refusal (``connection[0]``)."""

    src: str
    src_var: str
    dst: str
    dst_var: str
    label: str = "connection"

    @property
    def is_rule(self) -> bool:
        return self.src_var == ALL_MATCHING


@dataclass(frozen=True)
class NoiseSource:
    """Noise on inputs: ``inputs`` are ``"<instance>.<input>"`` or ``"<instance>.<family>"`` (every input
    ``family[k]``); ``power`` [unit^2 s], ``sample_time`` [s], ``seed``; ``label`` names it in a refusal."""

    inputs: tuple[str, ...]
    power: float
    sample_time: float
    seed: int
    label: str = "noise"
    #: (from, to) instance pairs: every target input of ``from`` that ``to`` has as an input too gets the same
    #: values there (the sensors' tension inputs measure the plant's force noise)
    mirror: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class SystemDescription:
    """Instances (in Gauss-Seidel order), explicit links, the same-name wiring of the rest, noise; ``source``
    names the description in refusals (the scenario file)."""

    instances: tuple[Instance, ...]
    links: tuple[Link, ...] = ()
    wire_by_name: bool = True
    noise: tuple[NoiseSource, ...] = ()
    source: str = "<system>"

    @property
    def order(self) -> list[str]:
        """The instance names in the order a Gauss-Seidel step visits them."""
        return [inst.name for inst in self.instances]

    def instance(self, name: str) -> Instance:
        """The instance called ``name`` (KeyError when there is none)."""
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise KeyError(name)


@dataclass
class WiredSystem:
    """A description instantiated: open, parameterized components, every connection, the noise on inputs."""

    components: dict[str, FmuComponent]
    connections: list[Connection]
    noise: list[NoiseSpec]

    def close(self) -> None:
        for comp in self.components.values():
            comp.close()


def _open(inst: Instance, where: str, integrator: Integrator | None) -> FmuComponent:
    """Load one instance (any FMI 2.0 or 3.0 archive, Co-Simulation or, integrated by the master, Model
    Exchange); an FMU the user named that cannot be used is a refused input."""
    if inst.label is None and inst.interface == "co-simulation":
        return Component(inst.name, inst.fmu)
    label = inst.label or inst.name
    try:
        return open_component(inst.name, inst.fmu, inst.interface, integrator)
    except FmuInterfaceError as exc:
        raise ScenarioError(f"{where}: {label}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 (zip, XML, library loading and instantiation all fail differently)
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise ScenarioError(f"{where}: {label}: {inst.shown or inst.fmu} is not a usable FMU ({detail})") from None


def _connections(link: Link, components: dict[str, FmuComponent], where: str) -> list[Connection]:
    """The concrete connections of a link, each checked against the components' variables."""
    if link.is_rule:
        for inst in (link.src, link.dst):
            if inst not in components:
                raise ScenarioError(f"{where}: {link.label}: no instance '{inst}' (known: {', '.join(components)})")
        inputs = set(components[link.dst].names("input"))
        found = [Connection(link.src, v, link.dst, v) for v in components[link.src].names("output") if v in inputs]
        if not found:
            raise ScenarioError(f"{where}: {link.label}: {link.src} has no output named like an input of {link.dst}")
    else:
        found = [Connection(link.src, link.src_var, link.dst, link.dst_var)]
    for conn in found:
        try:
            check_connections(components, [conn])
        except WiringError as exc:
            raise ScenarioError(f"{where}: {link.label}: {exc}") from None
    return found


def _expand_inputs(names: tuple[str, ...], components: dict[str, FmuComponent], where: str) -> tuple:
    targets = []
    for text in names:
        inst, var = parse_endpoint(text)
        comp = components[inst]
        if var in comp.variables:
            targets.append((inst, var))
            continue
        family = [v for v in comp.names("input") if v.startswith(var + "[")]
        if not family:
            raise ScenarioError(f"{where}: {inst} has no input '{var}' (nor a family {var}[...])")
        targets += [(inst, v) for v in family]
    for inst, var in targets:
        if components[inst].variables[var].causality != "input":
            raise ScenarioError(f"{where}: {inst}.{var} is not an input")
    return tuple(targets)


def instantiate(desc: SystemDescription, integrator: Integrator | None = None) -> WiredSystem:
    """Open every instance of ``desc`` (``integrator``: how the master integrates its Model Exchange ones), set
    its start values, wire it (the links, then the same-name wiring of every other input when
    ``desc.wire_by_name``) and expand its noise. Nothing is initialized. A refusal closes what was opened
    and raises ScenarioError naming ``desc.source`` and the entry."""
    where = desc.source
    components: dict[str, FmuComponent] = {}
    try:
        for inst in desc.instances:
            components[inst.name] = _open(inst, where, integrator)
        for inst in desc.instances:
            try:
                components[inst.name].set_parameters(dict(inst.parameters))
            except (KeyError, ValueError, ComponentError) as exc:
                if inst.label is None:
                    raise
                detail = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
                raise ScenarioError(f"{where}: {inst.label}: {detail}") from None
        explicit = [conn for link in desc.links for conn in _connections(link, components, where)]
        try:
            check_connections(components, explicit)  # two links into one input
        except WiringError as exc:
            raise ScenarioError(f"{where}: {exc}") from None
        fed = {(c.dst, c.dst_var) for c in explicit}
        defaults = default_connections(components, skip=fed) if desc.wire_by_name else []
        connections = apply_overrides(defaults, explicit)
        for conn, text in algebraic_self_loops(components, explicit):  # a warning, in run.json's log
            components[conn.src].log.append(LogRecord(conn.src, 1, "wiring", f"{where}: {text}"))
        noise = []
        for n in desc.noise:
            targets = _expand_inputs(n.inputs, components, f"{where}: {n.label}.inputs")
            mirrors = tuple((j, dst, var) for src, dst in n.mirror for j, (inst, var) in enumerate(targets)
                            if inst == src and var in components[dst].names("input"))
            noise.append(NoiseSpec(targets, n.power, n.sample_time, n.seed, mirrors))
        return WiredSystem(components, connections, noise)
    except (WiringError, KeyError, ValueError, ComponentError) as exc:
        for comp in components.values():
            comp.close()
        if isinstance(exc, ScenarioError):
            raise
        detail = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise ScenarioError(f"{where}: {detail}") from None
    except BaseException:
        for comp in components.values():
            comp.close()
        raise
