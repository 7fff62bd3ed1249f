"""Connections between components: output ``src.var`` feeds input ``dst.var``."""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from cdpr_cosim.cosim.component import FmuComponent
from cdpr_cosim.errors import UserError


class WiringError(UserError, ValueError):
    """A connection names a variable that does not exist or has the wrong causality."""


@dataclass(frozen=True)
class Connection:
    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


def parse_endpoint(text: str) -> tuple[str, str]:
    """``"plant.tension[1]"`` -> ``("plant", "tension[1]")``."""
    instance, sep, variable = text.partition(".")
    if not sep or not instance or not variable:
        raise WiringError(f"'{text}' is not of the form <instance>.<variable>")
    return instance, variable


def default_connections(components: dict[str, FmuComponent],
                        skip: Collection[tuple[str, str]] = ()) -> list[Connection]:
    """Every input fed by the one output of the same name on another component (the default wiring of
    docs/model.md), except the ``skip`` inputs ``(instance, variable)`` (those fed by an explicit connection)."""
    outputs: dict[str, list[str]] = {}
    for name, comp in components.items():
        for var in comp.names("output"):
            outputs.setdefault(var, []).append(name)
    connections = []
    for name, comp in components.items():
        for var in comp.names("input"):
            if (name, var) in skip:
                continue
            sources = [s for s in outputs.get(var, []) if s != name]
            if len(sources) > 1:
                raise WiringError(f"{name}.{var}: several outputs of that name ({', '.join(sources)}); "
                                       "connect it explicitly")
            if sources:
                connections.append(Connection(sources[0], var, name, var))
    return connections


def check_connections(components: dict[str, FmuComponent], connections: list[Connection]) -> None:
    """Refuse a connection to an unknown instance or variable, between wrong causalities, or twice into one input."""
    fed: dict[tuple[str, str], Connection] = {}
    for conn in connections:
        for inst, var, want in ((conn.src, conn.src_var, "output"), (conn.dst, conn.dst_var, "input")):
            if inst not in components:
                raise WiringError(f"connection {conn}: no instance '{inst}' (known: {', '.join(components)})")
            if var not in components[inst].variables:
                raise WiringError(f"connection {conn}: {inst} has no variable '{var}'")
            causality = components[inst].variables[var].causality
            if causality != want:
                article = "an" if causality[0] in "aeiou" else "a"
                raise WiringError(f"connection {conn}: {inst}.{var} is {article} {causality}, not an {want}")
        key = (conn.dst, conn.dst_var)
        if key in fed:
            raise WiringError(f"{conn.dst}.{conn.dst_var} is fed twice: by {fed[key]} and by {conn}")
        fed[key] = conn


def depends_directly(component: FmuComponent, output: str, input_: str) -> bool:
    """Does ``output`` of ``component`` depend on its ``input_`` within a step (direct feedthrough), as its
    modelDescription.xml's ModelStructure says? An output without a dependencies list depends on every input
    (FMI 2.0 and 3.0); an FMU without a model description counts as feedthrough."""
    md = getattr(component, "model_description", None)
    if md is None:
        return True
    for unknown in getattr(md, "outputs", []) or []:
        if unknown.variable.name == output or unknown.variable.name == output.split("[")[0]:
            if unknown.dependencies is None:
                return True
            names = {d.name for d in unknown.dependencies}
            return input_ in names or input_.split("[")[0] in names
    return True


def algebraic_self_loops(components: dict[str, FmuComponent],
                         connections: list[Connection]) -> list[tuple[Connection, str]]:
    """(connection, warning) for every connection that feeds an output back into an input of the same instance
    on which that output depends directly: an algebraic loop, which the master does not iterate (the input
    takes the output's last exchanged value)."""
    return [(conn, f"connection {conn}: an algebraic self-loop ({conn.src}.{conn.src_var} depends directly on "
                   f"{conn.dst}.{conn.dst_var}); the master does not iterate it: the input takes the output's "
                   "last exchanged value")
            for conn in connections
            if conn.src == conn.dst and depends_directly(components[conn.src], conn.src_var, conn.dst_var)]


def apply_overrides(defaults: list[Connection], overrides: list[Connection]) -> list[Connection]:
    """The default wiring with every input that an override feeds taken from the override instead."""
    replaced = {(c.dst, c.dst_var) for c in overrides}
    return [c for c in defaults if (c.dst, c.dst_var) not in replaced] + list(overrides)
