"""The variable table of an FMU: the one declaration its modelDescription.xml and C header come from.

Each FMU has ``fmus/<model>/variables.toml``. Its top-level keys describe the model (``model_identifier``,
``description``, ``interfaces``, ``sources``, ``common_sources``, ``include``, ``equilibrium_at``,
``default_experiment`` (``{ stop_time, step }`` [s] of the modelDescription's DefaultExperiment; 20 and
0.001), ``private_reals``: the number of model-private doubles of an instance's state that are no variable, e.g. the
controller's identification samples; default 0; a number, or for a table expanded per number of cables n
``{ base = a, per_cable = b, per_cable_squared = c }``: a + b n + c n^2 (the estimator's covariance);
``input_hook`` (true: the model file defines
``model_input_set``, which the shared wrapper calls after every Real input is set, e.g. the plant's warning on a
negative tension; default false: no such function, the wrapper calls nothing); ``state_hook`` (true: the model
file defines ``model_state_hook``, which the wrapper calls before an FMU state is taken or restored, and which
may refuse it: the test double tests/fmus/faulty; default false); ``tunable``: names (shell
patterns, ``inertia.*``) of included
fixed parameters this FMU lets be changed while it runs, variability ``tunable``: the plant's ``mass``, whose
derived values the model recomputes when it is set); each
``[[variable]]`` entry declares one variable, or a family of them with ``foreach`` (the cartesian product of
the listed values, substituted into ``{key}`` placeholders of ``name`` and ``description``; the value
``"cables"`` instead of a list stands for 1..n, the number of cables the table is expanded for: 4, or the n of
a plant generated for a robot file, see :func:`load_table`).

Variable keys: ``name``, ``type`` (Real | Integer | Boolean; default Real), ``causality`` (parameter |
input | output | local), ``variability`` (fixed | tunable | continuous | discrete), ``unit``, ``start``
(a number, ``"geometry"`` for the default geometry preset's value, ``"equilibrium"`` for the static
equilibrium at ``equilibrium_at``, or ``"equilibrium_rest_length"`` for an elastic cable's rest length
``rest_length[i]`` at which that equilibrium pose holds still: EA_i L_i / (EA_i + T_i), EA_i the start value
of ``stiffness[i]``, docs/elastic_cables.md), ``min``, ``max``, ``description``, ``state`` (true: a continuous state,
its derivative ``der(name)`` is added), ``depends`` (the outputs' dependencies, by name; state outputs
depend on themselves only).
"""

from __future__ import annotations

import fnmatch
import itertools
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

TYPES = ("Real", "Integer", "Boolean")
CAUSALITIES = ("parameter", "input", "output", "local")
VARIABILITIES = ("fixed", "tunable", "continuous", "discrete")
START_SOURCES = ("geometry", "equilibrium", "equilibrium_rest_length")
INTERFACES = ("CoSimulation", "ModelExchange")
#: the ``foreach`` value that stands for the cable numbers 1..n
CABLES = "cables"
#: the name of one element of an indexed family, ``base[i]`` or ``base[i].component`` (``tension[1]``,
#: ``anchor[2].z``); groups: base, index (1-based), component (None without one)
FAMILY_ELEMENT = re.compile(r"^([A-Za-z_]\w*)\[(\d+)\](?:\.([A-Za-z_]\w*))?$")
MODEL_KEYS = {
    "model_identifier", "description", "interfaces", "sources", "common_sources", "include",
    "equilibrium_at", "variable", "private_reals", "default_experiment", "tunable", "input_hook",
    "state_hook",
}
VARIABLE_KEYS = {
    "name", "foreach", "type", "causality", "variability", "unit", "start", "min", "max",
    "description", "state", "depends",
}


class VariableTableError(ValueError):
    """A variable table is malformed; the message names the file and the entry."""


@dataclass
class Variable:
    """One scalar FMU variable. ``vr`` counts per type, in declaration order (derivatives last)."""

    name: str
    type: str
    causality: str
    variability: str
    description: str
    unit: str | None = None
    start: float | str | None = None
    min: float | None = None
    max: float | None = None
    state: bool = False
    derivative_of: str | None = None
    depends: list[str] | None = None
    vr: int = -1

    @property
    def c_name(self) -> str:
        """The C identifier: ``VR_`` + the name upper-cased, every run of other characters as one ``_``."""
        return "VR_" + re.sub(r"[^A-Za-z0-9]+", "_", self.name).strip("_").upper()

    @property
    def initial(self) -> str | None:
        """FMI 2.0 ``initial``: exact for parameters, calculated for outputs and derivatives."""
        if self.causality == "parameter":
            return "exact"
        if self.causality == "output" or self.derivative_of is not None:
            return "calculated"
        return None


def _default_experiment(value: object, path: Path) -> tuple[float, float]:
    """``default_experiment = { stop_time = T, step = H }`` (seconds; default 20 and 0.001)."""
    if not isinstance(value, dict) or set(value) - {"stop_time", "step"}:
        raise VariableTableError(f"{path}: 'default_experiment' must be a table of stop_time and step [s]")
    stop, step = value.get("stop_time", 20.0), value.get("step", 0.001)
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < 1e9 for v in (stop, step)) \
            or step > stop:
        raise VariableTableError(f"{path}: default_experiment: 0 < step <= stop_time, got {value!r}")
    return float(stop), float(step)


#: the keys of a ``private_reals`` table: the coefficients of 1, n and n^2
PRIVATE_REALS_TERMS = ("base", "per_cable", "per_cable_squared")


def _private_reals(value: object, path: Path, ncables: int = 4) -> int:
    """``private_reals``: an integer, or the table of :data:`PRIVATE_REALS_TERMS` evaluated at ``ncables``."""
    terms = value if isinstance(value, dict) else {"base": value}
    if set(terms) - set(PRIVATE_REALS_TERMS) or not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 1_000_000 for v in terms.values()):
        raise VariableTableError(f"{path}: 'private_reals' must be an integer in 0..1000000 or a table of such "
                                 f"terms {PRIVATE_REALS_TERMS} (a + b n + c n^2), got {value!r}")
    total = sum(int(terms.get(k, 0)) * ncables ** e for e, k in enumerate(PRIVATE_REALS_TERMS))
    if total > 1_000_000:
        raise VariableTableError(f"{path}: 'private_reals' = {total} for {ncables} cables exceeds 1000000")
    return total


def _flag(data: dict, key: str, path: Path) -> bool:
    """The top-level Boolean ``key`` of a table (false when absent)."""
    value = data.get(key, False)
    if not isinstance(value, bool):
        raise VariableTableError(f"{path}: '{key}' must be true or false, got {value!r}")
    return value


@dataclass
class ModelSpec:
    """A whole variable table, expanded: what the generators need."""

    model_identifier: str
    description: str
    interfaces: list[str]
    sources: list[str]
    common_sources: list[str]
    directory: Path
    equilibrium_at: list[float] | None
    variables: list[Variable] = field(default_factory=list)
    #: the number of cables n the table was expanded for (``foreach`` value ``"cables"``)
    ncables: int = 4
    #: model-private doubles of the instance's state (ModelData.private_r), no variables
    private_reals: int = 0
    #: the modelDescription's DefaultExperiment: (stop time [s], step size [s])
    default_experiment: tuple[float, float] = (20.0, 0.001)
    #: the model file defines model_input_set (the wrapper calls it after each Real input set)
    input_hook: bool = False
    #: the model file defines model_state_hook (the wrapper calls it before an FMU state is taken or restored)
    state_hook: bool = False

    def by_name(self) -> dict[str, Variable]:
        return {v.name: v for v in self.variables}

    def of_type(self, type_name: str) -> list[Variable]:
        return [v for v in self.variables if v.type == type_name]

    @property
    def states(self) -> list[Variable]:
        return [v for v in self.variables if v.state]

    @property
    def has_me(self) -> bool:
        return "ModelExchange" in self.interfaces


def _expand(entry: dict, where: str, ncables: int = 4) -> list[dict]:
    foreach = entry.get("foreach", {})
    if isinstance(foreach, dict):
        foreach = {k: list(range(1, ncables + 1)) if v == CABLES else v for k, v in foreach.items()}
    if not isinstance(foreach, dict) or not all(isinstance(v, list) and v for v in foreach.values()):
        raise VariableTableError(f"{where}: 'foreach' must map placeholder names to non-empty lists "
                                 f"(or \"{CABLES}\")")
    keys = list(foreach)
    out = []
    for combo in itertools.product(*(foreach[k] for k in keys)):
        subst = dict(zip(keys, (str(c) for c in combo), strict=True))
        item = {k: v for k, v in entry.items() if k != "foreach"}
        try:
            item["name"] = entry["name"].format(**subst)
            item["description"] = entry.get("description", "").format(**subst)
            if "depends" in entry:
                item["depends"] = [d.format(**subst) for d in entry["depends"]]
        except KeyError as exc:
            raise VariableTableError(f"{where}: placeholder {exc} is not in 'foreach'") from None
        out.append(item)
    return out


def _check_entry(item: dict, where: str) -> Variable:
    unknown = set(item) - VARIABLE_KEYS
    if unknown:
        raise VariableTableError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(VARIABLE_KEYS)}")
    for key in ("name", "causality", "variability", "description"):
        if not item.get(key):
            raise VariableTableError(f"{where}: '{key}' is required")
    var = Variable(
        name=item["name"], type=item.get("type", "Real"), causality=item["causality"],
        variability=item["variability"], description=item["description"], unit=item.get("unit"),
        start=item.get("start"), min=item.get("min"), max=item.get("max"), state=bool(item.get("state", False)),
        depends=item.get("depends"),
    )
    where = f"{where} ({var.name})"
    for value, allowed, key in ((var.type, TYPES, "type"), (var.causality, CAUSALITIES, "causality"),
                                (var.variability, VARIABILITIES, "variability")):
        if value not in allowed:
            raise VariableTableError(f"{where}: {key} '{value}' is not one of {allowed}")
    if isinstance(var.start, str) and var.start not in START_SOURCES:
        raise VariableTableError(f"{where}: start '{var.start}' is not a number or one of {START_SOURCES}")
    if var.causality in ("parameter", "input") and var.start is None:
        raise VariableTableError(f"{where}: a {var.causality} needs a start value")
    if var.causality == "output" and var.start is not None:
        raise VariableTableError(f"{where}: an output is calculated and takes no start value")
    if var.state and (var.type != "Real" or var.variability != "continuous"):
        raise VariableTableError(f"{where}: a state must be a continuous Real")
    return var


def load_table(path: Path, ncables: int = 4) -> ModelSpec:
    """Read and expand ``variables.toml`` (with its includes) for ``ncables`` cables and assign value references.

    Raises :class:`VariableTableError` naming the file and entry on any inconsistency.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise VariableTableError(f"{path}: {exc}") from None
    unknown = set(data) - MODEL_KEYS
    if unknown:
        raise VariableTableError(f"{path}: unknown key(s) {sorted(unknown)}")
    interfaces = data.get("interfaces", [])
    if not interfaces or any(i not in INTERFACES for i in interfaces):
        raise VariableTableError(f"{path}: 'interfaces' must be a non-empty subset of {INTERFACES}")
    spec = ModelSpec(
        model_identifier=data["model_identifier"], description=data["description"], interfaces=interfaces,
        sources=data.get("sources", []), common_sources=data.get("common_sources", []),
        directory=path.parent, equilibrium_at=data.get("equilibrium_at"), ncables=ncables,
        private_reals=_private_reals(data.get("private_reals", 0), path, ncables),
        default_experiment=_default_experiment(data.get("default_experiment", {}), path),
        input_hook=_flag(data, "input_hook", path),
        state_hook=_flag(data, "state_hook", path),
    )
    entries = [(e, f"{path}: variable #{n + 1}") for n, e in enumerate(data.get("variable", []))]
    for inc in data.get("include", []):
        inc_path = (path.parent / inc).resolve()
        try:
            inc_data = tomllib.loads(inc_path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise VariableTableError(f"{path}: include '{inc}': {exc}") from None
        entries += [(e, f"{inc_path}: variable #{n + 1}") for n, e in enumerate(inc_data.get("variable", []))]
    for entry, where in entries:
        for item in _expand(entry, where, ncables):
            spec.variables.append(_check_entry(item, where))
    _make_tunable(spec, data.get("tunable", []), path)
    for var in list(spec.states):
        spec.variables.append(Variable(
            name=f"der({var.name})", type="Real", causality="local", variability="continuous",
            description=f"Time derivative of {var.name}", unit=_derivative_unit(var.unit), derivative_of=var.name,
        ))
    names = [v.name for v in spec.variables]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise VariableTableError(f"{path}: variable(s) declared twice: {dupes}")
    c_names = [v.c_name for v in spec.variables]
    clashes = sorted({n for n in c_names if c_names.count(n) > 1})
    if clashes:
        raise VariableTableError(f"{path}: names collide as C identifiers: {clashes}")
    known = set(names)
    for var in spec.variables:
        for dep in var.depends or []:
            if dep not in known:
                raise VariableTableError(f"{path}: {var.name} depends on unknown variable '{dep}'")
    if any(v.start in START_SOURCES[1:] for v in spec.variables) and not spec.equilibrium_at:
        raise VariableTableError(f"{path}: start = 'equilibrium' needs 'equilibrium_at' = [x, y, z, gamma]")
    for type_name in TYPES:
        for vr, var in enumerate(spec.of_type(type_name)):
            var.vr = vr
    return spec


def _make_tunable(spec: ModelSpec, patterns: object, path: Path) -> None:
    """The ``tunable`` key: every parameter matching one of the patterns becomes variability ``tunable``."""
    if not isinstance(patterns, list) or not all(isinstance(p, str) for p in patterns):
        raise VariableTableError(f"{path}: 'tunable' must be a list of variable names or patterns")
    for pattern in patterns:
        matched = [v for v in spec.variables if fnmatch.fnmatchcase(v.name, pattern)]
        if not matched or any(v.causality != "parameter" for v in matched):
            raise VariableTableError(f"{path}: tunable '{pattern}' must name parameters of the table")
        for v in matched:
            v.variability = "tunable"


def _derivative_unit(unit: str | None) -> str | None:
    derived = {"m": "m/s", "rad": "rad/s", "m/s": "m/s2", "rad/s": "rad/s2"}
    return derived.get(unit or "", None)
