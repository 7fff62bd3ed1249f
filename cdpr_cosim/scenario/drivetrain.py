"""The robot as it is built, in a robot file: the cables' model and, with elastic cables, the winch and the
tension loop (drive) of every cable (docs/robots.md, "Cables, winches and drives").

::

    [cables]
    model = "elastic"      # "rigid" (default: the paper's ideal tension source), "elastic" or "catenary"
    stiffness = 1.0e6      # EA [N] of every cable (elastic, catenary)
    damping = 50.0         # D [N s] (elastic, catenary)
    linear_density = 0.07  # [kg/m] (catenary only; default STEEL_ROPE_DENSITY)

    [winch]                # the winch FMU's parameters (fmus/winch/variables.toml) for every cable
    drum_radius = 0.05

    [drive]                # the drive FMU's parameters (fmus/drive/variables.toml) for every cable
    stretch_damping = 150.0

    [[cable]]              # ... and each cable may override any of them:
    stiffness = 1.2e6      # (and linear_density, catenary cables)
    winch = { drum_radius = 0.04 }

A rigid robot has no ``[winch]`` or ``[drive]`` (nothing drives its cables but the ideal tension source). The
start values that follow from the start pose (the winch's ``rest_length_start``, the inputs' start values)
are derived by the system, not given here. :func:`parse_drivetrain` checks every key against the FMUs'
variable tables: a parameter, a number within its declared minimum.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

from cdpr_cosim.scenario.validation import (
    ScenarioError,
    check_keys,
    did_you_mean,
    expect_number,
    expect_string,
    expect_table,
)

__all__ = ["CABLE_MODELS", "CABLE_OVERRIDES", "DRIVETRAIN_KEYS", "STEEL_ROPE_DENSITY", "Drivetrain", "cable_defaults",
           "drivetrain_names", "parse_drivetrain", "settable_parameters"]

CABLE_MODELS = ("rigid", "elastic", "catenary")
#: the default linear density of a catenary cable [kg/m]: a 4 mm galvanized steel wire rope of the 7x7 / 7x19
#: class (about 0.06 .. 0.08 kg/m in manufacturers' tables)
STEEL_ROPE_DENSITY = 0.07
MAX_DENSITY = 100.0
#: the top-level tables of a robot file read here
DRIVETRAIN_KEYS = ("cables", "winch", "drive")
#: the keys a [[cable]] entry may give to override them
CABLE_OVERRIDES = ("stiffness", "damping", "linear_density", "winch", "drive")
#: the FMU parameters the system derives from the start pose (not settable in a robot file)
DERIVED = {"cdpr_winch": ("rest_length_start",), "cdpr_drive": ()}
MAX_STIFFNESS = 1e12
#: the largest value of a winch or drive parameter
MAX_PARAMETER = 1e12
#: the parameters (of either FMU) that must be > their declared minimum 0, not only >= (as the FMUs check)
STRICTLY_POSITIVE = ("drum_radius", "gear_ratio", "coulomb_speed", "torque_max", "integrator_step")


@dataclass(frozen=True)
class Drivetrain:
    """A robot's cables, winches and drives, per cable (tuples of length n).

    Attributes:
        model: ``"rigid"``, ``"elastic"`` or ``"catenary"`` (elastic cables with weight).
        stiffness: EA of each cable [N] (elastic).
        damping: D of each cable [N s] (elastic).
        winch: each cable's winch FMU parameters given in the file (the FMU's defaults for the rest).
        drive: each cable's drive FMU parameters given in the file.
        linear_density: each cable's mass per rest length [kg/m] (catenary; 0 for the others).
    """

    model: str
    stiffness: tuple[float, ...]
    damping: tuple[float, ...]
    winch: tuple[dict[str, float], ...]
    drive: tuple[dict[str, float], ...]
    linear_density: tuple[float, ...] = ()

    @property
    def elastic(self) -> bool:
        """Driven by winches through drives on the elastic-cable plant (elastic and catenary cables)."""
        return self.model in ("elastic", "catenary")

    @property
    def catenary(self) -> bool:
        """Cables with weight: quasi-static catenaries in the elastic-cable plant."""
        return self.model == "catenary"


def drivetrain_names(ncables: int) -> tuple[str, ...]:
    """The instances the drivetrain of an n-cable robot adds to its loop, in run order: ``drive1`` ..
    ``drive<n>``, then ``winch1`` .. ``winch<n>``."""
    return tuple(f"drive{i}" for i in range(1, ncables + 1)) + tuple(f"winch{i}" for i in range(1, ncables + 1))


@cache
def cable_defaults() -> tuple[float, float]:
    """The default EA [N] and D [N s] of an elastic cable: the elastic plant's (fmus/plant_elastic/variables.toml,
    docs/elastic_cables.md: a 4 mm Dyneema-class rope, about 2 % of critical damping of the first axial mode)."""
    from cdpr_cosim.fmu.build import load_spec

    starts = {v.name: v.start for v in load_spec("cdpr_plant_elastic").variables}
    return float(starts["stiffness[1]"]), float(starts["damping[1]"])


@cache
def settable_parameters(fmu_name: str) -> dict[str, float | None]:
    """The parameters of the project's FMU ``fmu_name`` a robot file may set -> their declared minimum."""
    from cdpr_cosim.fmu.build import load_spec

    return {v.name: v.min for v in load_spec(fmu_name).variables
            if v.causality == "parameter" and v.name not in DERIVED[fmu_name]}


def _fmu_values(value: object, fmu_name: str, where: str) -> dict[str, float]:
    table = expect_table(value, where)
    allowed = settable_parameters(fmu_name)
    out = {}
    for key, v in table.items():
        if key in DERIVED[fmu_name]:
            raise ScenarioError(f"{where}.{key}: derived from the start pose (the rest length there), not set here")
        if key not in allowed:
            raise ScenarioError(f"{where}.{key}: not a parameter of {fmu_name}{did_you_mean(str(key), allowed)} "
                                f"(allowed: {', '.join(allowed)})")
        number = expect_number(v, f"{where}.{key}", high=MAX_PARAMETER)
        low = allowed[key]
        strict = key in STRICTLY_POSITIVE
        if low is not None and (number < low or (strict and number <= low)):
            raise ScenarioError(f"{where}.{key}: {number:g} must be {'>' if strict else '>='} {low:g}")
        out[key] = number
    return out


def parse_drivetrain(data: dict, cables: list[dict], where: Callable[[str], str]) -> Drivetrain:
    """The ``[cables]``, ``[winch]`` and ``[drive]`` tables of a robot file and its [[cable]] entries'
    overrides (``cables``: the entries, in order), checked."""
    table = expect_table(data.get("cables", {}), where("cables"))
    check_keys(table, ("model", "stiffness", "damping", "linear_density"), where("cables"))
    model = expect_string(table.get("model", "rigid"), where("cables.model"), CABLE_MODELS)
    n = len(cables)
    if model == "rigid":
        for key in ("stiffness", "damping", "linear_density"):
            if key in table:
                raise ScenarioError(f"{where(f'cables.{key}')}: a rigid cable has no {key} (model = \"elastic\")")
        for key in ("winch", "drive"):
            if key in data:
                raise ScenarioError(f"{where(key)}: a robot with rigid cables takes no [{key}] table (its cables are "
                                    "ideal tension sources); give [cables] model = \"elastic\"")
        for i, cable in enumerate(cables):
            for key in CABLE_OVERRIDES:
                if key in cable:
                    raise ScenarioError(f"{where(f'cable[{i}].{key}')}: only for elastic cables ([cables] model = "
                                        "\"elastic\")")
        return Drivetrain(model, (), (), ({},) * n, ({},) * n, ())

    def stiffness(value: object, key: str) -> float:
        return expect_number(value, where(key), positive=True, high=MAX_STIFFNESS)

    def damping(value: object, key: str) -> float:
        return expect_number(value, where(key), nonneg=True, high=MAX_STIFFNESS)

    if model == "elastic":
        if "linear_density" in table:
            raise ScenarioError(f"{where('cables.linear_density')}: a straight elastic cable has no weight; give "
                                "[cables] model = \"catenary\"")
        for i, cable in enumerate(cables):
            if "linear_density" in cable:
                raise ScenarioError(f"{where(f'cable[{i}].linear_density')}: only for catenary cables ([cables] "
                                    "model = \"catenary\")")

    def density(value: object, key: str) -> float:
        return expect_number(value, where(key), positive=True, high=MAX_DENSITY)

    default_ea, default_d = cable_defaults()
    ea = stiffness(table.get("stiffness", default_ea), "cables.stiffness")
    d = damping(table.get("damping", default_d), "cables.damping")
    winch = _fmu_values(data.get("winch", {}), "cdpr_winch", where("winch"))
    drive = _fmu_values(data.get("drive", {}), "cdpr_drive", where("drive"))
    rho = density(table.get("linear_density", STEEL_ROPE_DENSITY), "cables.linear_density") if model == "catenary" \
        else 0.0
    eas, ds, winches, drives, rhos = [], [], [], [], []
    for i, cable in enumerate(cables):
        rhos.append(density(cable["linear_density"], f"cable[{i}].linear_density") if "linear_density" in cable
                    else rho)
        eas.append(stiffness(cable["stiffness"], f"cable[{i}].stiffness") if "stiffness" in cable else ea)
        ds.append(damping(cable["damping"], f"cable[{i}].damping") if "damping" in cable else d)
        winches.append({**winch, **_fmu_values(cable.get("winch", {}), "cdpr_winch", where(f"cable[{i}].winch"))})
        drives.append({**drive, **_fmu_values(cable.get("drive", {}), "cdpr_drive", where(f"cable[{i}].drive"))})
    return Drivetrain(model, tuple(eas), tuple(ds), tuple(winches), tuple(drives), tuple(rhos))
