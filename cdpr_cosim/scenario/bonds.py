"""The scenario's ``[[bond]]`` tables: power bonds declared by hand (``force = "plant.tension[1]"``, ``velocity =
"winch1.rest_length_rate"``: the outputs that carry the bond's force one way and its velocity back).

Without ``[[bond]]`` the bonds are those the FMUs' units give (:func:`cdpr_cosim.system.bonds.find_bonds`);
with them, exactly the declared ones: the audit, ``ecco`` step control and the energy correction use those.
Each is checked against the wiring when the co-simulation is built (both connections present, the force in N
or N.m, the velocity in its pair m/s or rad/s: :func:`cdpr_cosim.system.bonds.declared_bonds`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from cdpr_cosim.scenario.validation import ScenarioError, shown, table_entries

if TYPE_CHECKING:
    from cdpr_cosim.scenario.schema import Scenario

__all__ = ["bonds_to_dict", "parse_bonds"]


def _output(value: object, where: str, names: tuple[str, ...]) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"{where}: expected \"<instance>.<output>\", got {shown(value)}")
    instance, sep, variable = value.partition(".")
    if not sep or not variable or instance not in names:
        raise ScenarioError(f"{where}: {shown(value)} is not <instance>.<output> with instance one of "
                            f"{', '.join(names)}")
    return value


def parse_bonds(sc: Scenario, data: dict, names: tuple[str, ...], where: Callable[[str], str]) -> None:
    """Set ``sc.bonds`` (pairs of "instance.output" texts: force, velocity) from ``data``'s ``[[bond]]`` tables,
    numbered from 1; ScenarioError naming the entry and key for an unknown key, a missing one, an endpoint that
    is no "<instance>.<output>" of the scenario's instances, a bond within one instance or declared twice."""
    bonds = []
    for key, entry in table_entries(data, "bond", ("force", "velocity"), ("force", "velocity"), where, first=1):
        force = _output(entry["force"], where(f"{key}.force"), names)
        velocity = _output(entry["velocity"], where(f"{key}.velocity"), names)
        if force.partition(".")[0] == velocity.partition(".")[0]:
            raise ScenarioError(f"{where(key)}: {force} and {velocity} are outputs of one instance; a bond joins "
                                "two")
        if (force, velocity) in bonds:
            raise ScenarioError(f"{where(key)}: {force} -> {velocity} is declared twice")
        bonds.append((force, velocity))
    sc.bonds = tuple(bonds)


def bonds_to_dict(sc: Scenario) -> list[dict]:
    """``sc.bonds`` as the ``[[bond]]`` tables that give them back."""
    return [{"force": f, "velocity": v} for f, v in sc.bonds]
