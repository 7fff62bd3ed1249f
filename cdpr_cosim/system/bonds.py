"""Power bonds of a wired system: pairs of connections that carry a force one way and a velocity back.

A connection ``A.f -> B.g`` whose output has the unit N (or N.m) and a connection ``B.v -> A.w`` whose output
has the unit m/s (or rad/s) form a power bond between A and B when A's two variables belong together: the
same index (``tension[2]`` with ``rest_length_rate[2]``), or neither indexed and no other candidate. That is
the rule the co-simulation literature states (a force and a flow exchanged between the same two components);
it reads units, not physics: a pair whose force and velocity act on different shafts (a drive's motor-side
torque against its winch's drum speed) is found too, and its product is no power. :func:`find_bonds` lists what
the units say; a scenario's ``[[bond]]`` tables declare the bonds instead (:func:`declared_bonds` checks each
against the wiring and the units), and :func:`power_bonds` gives whichever applies.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from cdpr_cosim.cosim.component import FmuComponent
from cdpr_cosim.cosim.connections import Connection

__all__ = ["PAIRS", "PowerBond", "declared_bonds", "find_bonds", "power_bonds"]

#: force unit -> the velocity unit it pairs with
PAIRS = {"N": "m/s", "N.m": "rad/s"}
_INDEX = re.compile(r"\[(\d+)\]")


@dataclass(frozen=True)
class PowerBond:
    """``force``: the connection carrying the force from ``force.src`` to ``force.dst``; ``velocity``: the one
    carrying the velocity back; ``unit``: the force's unit."""

    force: Connection
    velocity: Connection
    unit: str

    def __str__(self) -> str:
        return f"{self.force} [{self.unit}]  <->  {self.velocity} [{PAIRS[self.unit]}]"


def _unit(components: dict[str, FmuComponent], instance: str, name: str) -> str | None:
    md = getattr(components[instance], "model_description", None)
    if md is None:
        return None
    for v in md.modelVariables:
        if v.name == name:
            return v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) is not None else None)
    return None


def _indices(name: str) -> tuple[str, ...]:
    return tuple(_INDEX.findall(name))


def find_bonds(components: dict[str, FmuComponent], connections: list[Connection]) -> list[PowerBond]:
    """Every power bond of the wiring (see the module docstring), in the order of the force connections."""
    units = {(c.src, c.src_var): _unit(components, c.src, c.src_var) for c in connections}
    bonds = []
    for force in connections:
        unit = units[(force.src, force.src_var)]
        if unit not in PAIRS:
            continue
        back = [c for c in connections if c.src == force.dst and c.dst == force.src
                and units[(c.src, c.src_var)] == PAIRS[unit]]
        same = [c for c in back if _indices(c.dst_var) == _indices(force.src_var)]
        if len(same) == 1:
            bonds.append(PowerBond(force, same[0], unit))
    return bonds


def declared_bonds(components: dict[str, FmuComponent], connections: list[Connection],
                   declared: tuple[tuple[str, str], ...] | list[tuple[str, str]]) -> list[PowerBond]:
    """The bonds a scenario declares (``[[bond]]`` k: its force output "A.f" and velocity output "B.v"), each
    checked: A.f is connected to an input of B and B.v to an input of A (one connection each), A.f's unit is a
    force (N, N.m) and B.v's its velocity (m/s, rad/s). ValueError naming ``[[bond]] k`` otherwise."""
    bonds = []
    for k, (force, velocity) in enumerate(declared, start=1):
        where = f"[[bond]] {k} ({force} -> {velocity})"
        (a, f), (b, v) = force.split(".", 1), velocity.split(".", 1)
        ahead = [c for c in connections if (c.src, c.src_var) == (a, f) and c.dst == b]
        back = [c for c in connections if (c.src, c.src_var) == (b, v) and c.dst == a]
        for name, found, src, dst in ((force, ahead, a, b), (velocity, back, b, a)):
            if len(found) != 1:
                raise ValueError(f"{where}: {name} is connected to {len(found)} inputs of {dst} (a bond needs "
                                 f"one connection from {src} to {dst} for each of its two outputs)")
        unit_f, unit_v = _unit(components, a, f), _unit(components, b, v)
        if unit_f not in PAIRS:
            raise ValueError(f"{where}: the force {force} has the unit {unit_f or 'none'}, not a force "
                             f"({', '.join(PAIRS)})")
        if unit_v != PAIRS[unit_f]:
            raise ValueError(f"{where}: the units do not pair: the force {force} is in {unit_f}, so its velocity "
                             f"must be in {PAIRS[unit_f]}; {velocity} is in {unit_v or 'no unit'}")
        bonds.append(PowerBond(ahead[0], back[0], unit_f))
    return bonds


def power_bonds(components: dict[str, FmuComponent], connections: list[Connection],
                declared: tuple[tuple[str, str], ...] | list[tuple[str, str]] = ()) -> list[PowerBond]:
    """The scenario's declared bonds (:func:`declared_bonds`) when it declares any, else :func:`find_bonds`'s."""
    return declared_bonds(components, connections, declared) if declared else find_bonds(components, connections)
