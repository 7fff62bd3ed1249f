"""The scenario's further FMU instances (``[[instance]]``) and the templates of its ``[[connection]]`` entries.

Beside the closed loop's plant, trajectory and controller a scenario may declare any number of instances::

    [[instance]]
    name = "reference"          # the instance name (count > 1: reference1, reference2, ...)
    kind = "trajectory"         # one of the project's FMUs (an export target) ...
    # fmu = "my_filter.fmu"     # ... or an FMU archive (FMI 2.0/3.0), relative to the scenario
    count = 1                   # instances of this entry (default 1: one instance called `name`)
    after = "plant"             # its place in the Gauss-Seidel order: right after that instance (default: last)
    interface = "co-simulation" # or "model-exchange" (integrated by the master)
    parameters = { x_end = 2.5 }  # start values; with count > 1 a list gives each instance its own

A ``[[connection]]`` endpoint may hold ``{i}``: the entry stands for one connection per index i = 1..n, where n
is the count of the instance family whose name holds ``{i}`` (``"winch{i}.tension"``), or, where neither
instance does, the number of cables of the robot (``"plant.tension[{i}]"``). ``"src.*"`` to ``"dst.*"`` is the
rule "every output of src named like an input of dst". Semantics in docs/scenarios.md ("Further instances").
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cdpr_cosim.fmu.catalog import INSTANCES, SOURCE_DIRS
from cdpr_cosim.scenario.validation import ScenarioError, shown, table_entries
from cdpr_cosim.scenario.validation import expect_integer as _integer
from cdpr_cosim.scenario.validation import expect_number as _number
from cdpr_cosim.scenario.validation import expect_string as _string
from cdpr_cosim.scenario.validation import expect_table as _table

__all__ = ["INSTANCE_KEYS", "MAX_INSTANCES", "InstanceEntry", "expand_template", "instance_names", "kinds",
           "parse_instances"]

INSTANCE_KEYS = ("name", "kind", "fmu", "count", "after", "interface", "parameters")
#: the most instances one entry may declare, and a scenario in all
MAX_INSTANCES = 64
#: an instance name: a letter, then letters, digits and underscores
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")
INDEX = "{i}"


@dataclass(frozen=True)
class InstanceEntry:
    """One ``[[instance]]`` entry, checked. ``fmu`` is absolute (None: the project's FMU ``kind``);
    ``parameters`` maps each start value to one number per instance of the entry."""

    name: str
    kind: str | None
    fmu: Path | None
    count: int
    after: str | None
    interface: str
    parameters: dict[str, tuple[float, ...]] = field(default_factory=dict)
    #: the entry's place in the file, for messages ("instance[0]")
    key: str = "instance"

    @property
    def names(self) -> tuple[str, ...]:
        """The instance names of the entry: ``name`` alone, or ``name1 .. name<count>``."""
        return (self.name,) if self.count == 1 else tuple(f"{self.name}{k}" for k in range(1, self.count + 1))

    def parameters_of(self, k: int) -> dict[str, float]:
        """The start values of the entry's k-th instance (0-based)."""
        return {name: values[k] for name, values in self.parameters.items()}


def kinds() -> tuple[str, ...]:
    """The project's FMUs an entry may name as its ``kind`` (the names ``cdpr-cosim export`` takes)."""
    return tuple(sorted(SOURCE_DIRS.values()))


def _parameters(value: Any, count: int, where: str) -> dict[str, tuple[float, ...]]:
    out = {}
    for name, v in _table(value, where).items():
        key = f"{where}.{name}"
        if isinstance(v, list):
            if len(v) != count:
                raise ScenarioError(f"{key}: {len(v)} values for {count} instance(s) (one per instance, or one "
                                    "number for all)")
            out[name] = tuple(_number(x, f"{key}[{j}]") for j, x in enumerate(v))
        else:
            out[name] = (_number(v, key),) * count
    return out


def parse_instances(data: dict, base_dir: Path | None, interfaces: tuple[str, ...], where: Callable[[str], str],
                    loop: tuple[str, ...] = INSTANCES) -> list[InstanceEntry]:
    """The ``[[instance]]`` entries of a scenario, checked (names unique and not the loop's ``loop``, ``kind``
    xor ``fmu``, the file present, ``after`` a known instance, counts and parameters)."""
    entries: list[InstanceEntry] = []
    taken = set(loop)
    reserved = {"noise", "time"}  # a column's prefix (noise.<instance>.<input>) and the time column
    for key, entry in table_entries(data, "instance", INSTANCE_KEYS, ("name",), where):
        name = _string(entry["name"], where(f"{key}.name"))
        if not _NAME.fullmatch(name):
            raise ScenarioError(f"{where(f'{key}.name')}: {shown(name)} is not an instance name (a letter, then "
                                "letters, digits or _; at most 64)")
        count = _integer(entry.get("count", 1), where(f"{key}.count"), 1, MAX_INSTANCES)
        names = (name,) if count == 1 else tuple(f"{name}{k}" for k in range(1, count + 1))
        for n in names:
            if n in reserved:
                raise ScenarioError(f"{where(f'{key}.name')}: '{n}' is reserved (results columns 'time' and "
                                    "'noise.<instance>.<input>')")
            if n in taken:
                raise ScenarioError(f"{where(f'{key}.name')}: the instance name '{n}' is taken (by the closed loop "
                                    "or another entry)")
        if len(taken) + count > MAX_INSTANCES + len(loop):
            raise ScenarioError(f"{where(f'{key}.count')}: more than {MAX_INSTANCES} further instances in all")
        if ("kind" in entry) == ("fmu" in entry):
            raise ScenarioError(f"{where(key)}: give either kind (one of {', '.join(kinds())}) or fmu (a file)")
        kind = fmu = None
        if "kind" in entry:
            kind = _string(entry["kind"], where(f"{key}.kind"), kinds())
        else:
            fmu = Path(_string(entry["fmu"], where(f"{key}.fmu")))
            if not fmu.is_absolute() and base_dir is not None:
                fmu = base_dir / fmu
            if not fmu.is_file():
                problem = "is not a file" if fmu.exists() else "does not exist"
                raise ScenarioError(f"{where(f'{key}.fmu')}: FMU file {fmu} {problem}")
            fmu = fmu.resolve()
        after = None
        if "after" in entry:
            after = _string(entry["after"], where(f"{key}.after"))
            if after not in taken:
                raise ScenarioError(f"{where(f'{key}.after')}: no instance '{after}' before this entry (known: "
                                    f"{', '.join(sorted(taken))})")
        interface = _string(entry.get("interface", "co-simulation"), where(f"{key}.interface"), interfaces)
        parameters = _parameters(entry.get("parameters", {}), count, where(f"{key}.parameters"))
        entries.append(InstanceEntry(name, kind, fmu, count, after, interface, parameters, key))
        taken.update(names)
    return entries


def instance_names(entries: list[InstanceEntry], loop: tuple[str, ...] = INSTANCES) -> tuple[str, ...]:
    """Every instance of a scenario: the closed loop's ``loop`` and those of its entries (not in run order)."""
    return loop + tuple(n for e in entries for n in e.names)


def expand_template(src: str, dst: str, entries: list[InstanceEntry], ncables: int,
                    where: str) -> list[tuple[str, str]]:
    """A connection's endpoints with ``{i}`` expanded (see the module docstring); without it, the pair itself."""
    if INDEX not in src and INDEX not in dst:
        return [(src, dst)]
    counts = {e.name: e.count for e in entries}
    families = set()
    for text in (src, dst):
        instance = text.partition(".")[0]
        if INDEX in instance:
            family = instance.replace(INDEX, "")
            if not instance.endswith(INDEX) or family not in counts or counts[family] < 2:
                raise ScenarioError(f"{where}: {shown(text)}: {INDEX} in an instance name must end the name of an "
                                    "[[instance]] entry with count >= 2 (e.g. \"winch{i}.tension\")")
            families.add(counts[family])
    if len(families) > 1:
        raise ScenarioError(f"{where}: the families of {shown(src)} and {shown(dst)} have different counts")
    n = families.pop() if families else ncables
    return [(src.replace(INDEX, str(i)), dst.replace(INDEX, str(i))) for i in range(1, n + 1)]
