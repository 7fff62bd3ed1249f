"""Power bonds of a wired system: pairs of connections that carry a force one way and a velocity back.

A connection ``A.f -> B.g`` whose output has the unit N (or N.m) and a connection ``B.v -> A.w`` whose output
has the unit m/s (or rad/s) form a power bond between A and B when A's two variables belong together: the
same index (``tension[2]`` with ``rest_length_rate[2]``), or neither indexed and no other candidate. That is
the rule the co-simulation literature states (a force and a flow exchanged between the same two components);
it reads units, not physics: a pair whose force and velocity act on different shafts (a drive's motor-side
torque against its winch's drum speed) is found too, and its product is no power. The scenario's own
description decides nothing here; :func:`find_bonds` lists what the units say.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from cdpr_cosim.cosim.component import FmuComponent
from cdpr_cosim.cosim.connections import Connection

__all__ = ["PAIRS", "PowerBond", "find_bonds"]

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
