"""Export one of the project's FMUs as a standalone archive for other tools (FMI 2.0 or FMI 3.0).

``export_fmu("cdpr_plant", "plant.fmu", "3.0", {"mass": 35})`` builds the FMU with the given values baked
in as start values (geometry values also move the static-equilibrium start values: initial pose and
tensions), and adds what an importing tool's user needs to read it:

- ``sources/``: everything needed to rebuild the binary (``sources/buildDescription.xml`` for FMI 3.0);
- ``documentation/index.html``: the interface table (name, type, causality, variability, unit, start,
  description), the conventions (R = Rz Ry Rx, the combined centre of mass as reference point, gravity
  along -z) and the geometry baked in.

Before anything is built the variable table is checked: every variable has a description and every Real a
unit (dimensionless ones use ``"1"``; Booleans have none, as FMI has no unit for them). Every ``--param`` goes
through the checks a scenario's value for the same quantity gets (:func:`check_value`: the model parameters,
poles, tension limits, steps and times by :mod:`cdpr_cosim.scenario.bounds`, the rest by its unit), the model
they give must be physical (a positive definite inertia), and the built FMU is instantiated and initialized
once before the archive is written: an FMU that would fail ``ExitInitializationMode`` is never exported.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path

from cdpr_cosim.cache import build_dir
from cdpr_cosim.errors import UserError
from cdpr_cosim.fmu.build import (
    FMI_VERSIONS,
    PER_ROBOT,
    BuildError,
    binary_platform,
    cable_defines,
    compile_binary,
    load_spec,
    resolve_starts,
    stage_version,
    zip_dir,
)
from cdpr_cosim.fmu.catalog import SOURCE_DIRS
from cdpr_cosim.fmu.docs import documentation_html
from cdpr_cosim.fmu.robot_plant import (
    ELASTIC_PLANT,
    elastic_plant_spec,
    elastic_plant_starts,
    plant_equilibrium,
    plant_spec,
    plant_starts,
    robot_note,
)
from cdpr_cosim.fmu.variables import ModelSpec
from cdpr_cosim.scenario.robot import Robot, RobotError


class ExportError(BuildError):
    """A refused export request (unknown parameter, not a number, an output ...): one line, exit status 2
    (a :class:`~cdpr_cosim.errors.UserError`, through :class:`BuildError`)."""


def interface_problems(spec: ModelSpec) -> list[str]:
    """What an exported model description would lack: a variable without description, a Real without unit."""
    problems = []
    for var in spec.variables:
        if not var.description.strip():
            problems.append(f"{spec.model_identifier}: variable '{var.name}' has no description")
        if var.type == "Real" and not var.unit:
            problems.append(f"{spec.model_identifier}: Real variable '{var.name}' has no unit (use \"1\" if "
                            "dimensionless)")
    return problems


def _named_values() -> dict[tuple[str, str], dict[str, float]]:
    """Parameters that also take a name: (FMU, variable) -> {name: value}."""
    from cdpr_cosim.model.sway_damping import LAW_CODES

    return {("cdpr_controller", "law"): dict(LAW_CODES)}


def parse_params(items: Iterable[str], name: str, spec: ModelSpec | None = None) -> dict[str, float]:
    """``["mass=35", "anchor[1].z=3.2"]`` -> ``{"mass": 35.0, ...}``, checked against FMU ``name``'s table.

    Names are the FMI 2.0 scalar names (for FMI 3.0 the same names address array elements). Only parameters
    and inputs take values; each value must be a finite number (Booleans: 0/1/true/false), or for the
    controller's ``law`` its name (``law=sway-damping``, ``law=paper``).
    """
    spec = load_spec(name) if spec is None else spec
    variables = spec.by_name()
    out: dict[str, float] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key:
            raise ExportError(f"--param '{item}': expected NAME=VALUE")
        var = variables.get(key)
        if var is None:
            raise ExportError(f"--param {key}: {name} has no variable '{key}'")
        if var.causality not in ("parameter", "input"):
            raise ExportError(f"--param {key}: '{key}' is an {var.causality} of {name}; only parameters and "
                              "inputs take values")
        if var.type == "Boolean" and text.lower() in ("true", "false"):
            out[key] = 1.0 if text.lower() == "true" else 0.0
            continue
        named = _named_values().get((name, key))
        if named is not None and text in named:
            out[key] = named[text]
            continue
        try:
            value = float(text)
        except ValueError:
            choices = f" (or one of {', '.join(named)})" if named is not None else ""
            raise ExportError(f"--param {key}: '{text}' is not a number{choices}") from None
        if not math.isfinite(value):
            raise ExportError(f"--param {key}: {text} is not a finite number")
        if var.min is not None and value < var.min:
            raise ExportError(f"--param {key}: {value:g} is below the minimum {var.min:g}")
        if var.max is not None and value > var.max:
            raise ExportError(f"--param {key}: {value:g} is above the maximum {var.max:g}")
        out[key] = check_value(key, var.unit, value)
    return out


#: [unit] -> the largest |value| of an FMU input or parameter of that unit (bounds.MAX_*), for the variables
#: that no scenario key describes; any other unit: MAX_MAGNITUDE
def _unit_bounds() -> dict[str, tuple[float, float]]:
    from cdpr_cosim.scenario import bounds as b

    rate = (-b.MAX_RATE, b.MAX_RATE)
    return {"m": (-b.MAX_LENGTH, b.MAX_LENGTH), "rad": (-b.MAX_ANGLE, b.MAX_ANGLE),
            "N": (-b.MAX_TENSION, b.MAX_TENSION), "s": (0.0, b.MAX_TIME), "m/s": rate, "rad/s": rate,
            "m/s2": rate, "rad/s2": rate, "1/s": (-b.MAX_POLE, b.MAX_POLE)}


MAX_MAGNITUDE = 1e9


def check_value(key: str, unit: str | None, value: float) -> float:
    """The value of FMU variable ``key`` (of ``unit``) checked as a scenario checks the same quantity: a model
    parameter as ``[geometry].parameters``, a pole as ``[controller].poles``, ``tension_min`` / ``tension_max`` /
    ``max_condition_number`` / ``integrator_step`` / ``duration`` / a shaper's frequency and damping as their
    scenario keys; any other value within the bounds of its unit (:func:`_unit_bounds`). ExportError otherwise."""
    from cdpr_cosim.model.geometry import FMU_PARAMETER_NAMES
    from cdpr_cosim.scenario import bounds as b
    from cdpr_cosim.scenario.validation import ScenarioError, expect_number

    where = f"--param {key}"
    try:
        if key in FMU_PARAMETER_NAMES:
            return b.check_model_parameter(key, value, where)
        if key.startswith(("pole1_", "pole2_")):
            if not expect_number(value, where, low=-b.MAX_POLE) < 0.0:
                raise ScenarioError(f"{where}: a pole must be < 0 (a stable error dynamics), got {value:g}")
            return value
        if key.startswith("shaper_frequency"):
            return b.frequency(value, where)
        if key.startswith("shaper_damping") and not value < 1.0:
            raise ScenarioError(f"{where}: must be < 1, got {value:g}")
        named = {"tension_min": (0.0, b.MAX_TENSION), "tension_max": (0.0, b.MAX_TENSION),
                 "max_condition_number": (1.0, b.MAX_CONDITION), "integrator_step": (b.MIN_TIME, b.MAX_TIME),
                 "duration": (b.MIN_TIME, b.MAX_TIME), "circle_turns": (-b.MAX_TURNS, b.MAX_TURNS)}
        low, high = named.get(key) or _unit_bounds().get(unit or "", (-MAX_MAGNITUDE, MAX_MAGNITUDE))
        return expect_number(value, where, low=low, high=high)
    except ScenarioError as exc:
        raise ExportError(str(exc)) from None


def _check_starts(name: str, spec: ModelSpec, starts: Mapping[str, float], overrides: Mapping[str, float]) -> None:
    """The start values together, as a scenario's: the model they describe physical, the tension limits in order."""
    from cdpr_cosim.model.geometry import DEFAULT_PRESET, FMU_PARAMETER_NAMES
    from cdpr_cosim.scenario.bounds import check_model
    from cdpr_cosim.scenario.validation import ScenarioError

    model = {k: v for k, v in starts.items() if k in FMU_PARAMETER_NAMES}
    given = [k for k in overrides if k in FMU_PARAMETER_NAMES]
    if given:
        try:
            check_model(DEFAULT_PRESET, model, "@")
        except ScenarioError as exc:
            raise ExportError(f"--param {', '.join(given)}: {str(exc).removeprefix('@: ').removeprefix('@.')}"
                              ) from None
    integers = [v.name for v in spec.variables if v.description.rstrip(". ").endswith("an integer")]
    for key in integers:
        if key in overrides and not float(overrides[key]).is_integer():
            raise ExportError(f"--param {key}={overrides[key]:g}: must be an integer")
    if starts.get("identify_count", 0.0) > 0 and starts.get("law", 1.0) != 1.0:
        raise ExportError(f"--param identify_count={starts['identify_count']:g}: the on-line identification is a "
                          "setting of the sway-damping law (law = 1), not of the paper's law (law = 0)")
    if "tension_min" in starts and "tension_max" in starts and not starts["tension_min"] < starts["tension_max"]:
        raise ExportError(f"--param tension_min: {starts['tension_min']:g} N must be below tension_max = "
                          f"{starts['tension_max']:g} N")


def _initializes(name: str, archive: Path, overrides: Mapping[str, float]) -> None:
    """Instantiate the built archive and run it through initialization once (and one step); ExportError with the
    FMU's own message when it refuses (the export is then not written)."""
    from cdpr_cosim.cosim.component import ComponentError, file_sha256, release_unpacked
    from cdpr_cosim.cosim.loading import open_component

    what = ", ".join(f"{k}={v:g}" for k, v in overrides.items()) or "its defaults"
    sha256 = file_sha256(archive)
    try:
        try:
            component = open_component(name, archive)
        except Exception as exc:  # noqa: BLE001 - loading fails in many ways; all of them refuse the export
            raise ExportError(f"{name}: the built FMU cannot be loaded ({' '.join(str(exc).split())[:200]})"
                              ) from None
        try:
            component.initialize(0.0, None)
            component.check(component.do_step(0.0, 1e-3), "doStep")
        except ComponentError as exc:
            raise ExportError(f"{name} with {what}: the FMU refuses to initialize "
                              f"({' '.join(str(exc).split())[:300]}); nothing was written") from None
        finally:
            component.close()
    finally:
        release_unpacked(sha256)  # the trial's extraction (in the system's temporary directory) goes now


def export_fmu(name: str, out: Path, fmi_version: str = "2.0", overrides: Mapping[str, float] | None = None,
               robot: Robot | None = None, shown: Mapping[str, float] | None = None) -> Path:
    """Build FMU ``name`` as a standalone archive ``out`` (see the module docstring); returns ``out``. With
    ``robot`` (the plant only) the FMU is generated for that robot file (:mod:`cdpr_cosim.fmu.robot_plant`); for
    ``cdpr_plant_elastic`` and a robot the generated n-cable elastic plant, ``overrides`` all its start values
    but those of the geometry (the robot's) and of the equilibrium at the robot's start set point. ``shown``: the
    values a refusal names (default ``overrides``; e.g. only the user's --param values among the derived ones)."""
    if name not in SOURCE_DIRS:
        raise ExportError(f"unknown FMU '{name}'; known: {', '.join(SOURCE_DIRS)}")
    if fmi_version not in FMI_VERSIONS:
        raise ExportError(f"--fmi {fmi_version}: not one of {', '.join(FMI_VERSIONS)}")
    out = Path(out)
    if out.suffix != ".fmu":
        raise ExportError(f"--out {out}: an FMU file name must end in .fmu")
    elastic = robot is not None and name == ELASTIC_PLANT
    if robot is not None and name != PER_ROBOT and not elastic:
        raise ExportError(f"--robot: applies to the plant only (the {name} FMU has the paper's 4 cables)")
    spec = load_spec(name) if robot is None else elastic_plant_spec(robot.ncables) if elastic else plant_spec(robot)
    problems = interface_problems(spec)
    if problems:
        raise ExportError(problems[0])
    overrides = dict(overrides or {})
    try:
        if robot is None:
            starts = resolve_starts(spec, overrides)
        elif elastic:  # overrides: the resting start (drivetrain.elastic_plant_parameters) and --param values
            starts = elastic_plant_starts(spec, robot.geometry, overrides, plant_equilibrium(robot))
        else:
            starts = plant_starts(robot, spec, overrides)
    except (BuildError, RobotError):
        raise
    except ValueError as exc:  # an impossible geometry, or no static equilibrium with it
        raise ExportError(f"{name}: {', '.join(overrides) or 'defaults'}: {exc}") from None
    if robot is None:
        _check_starts(name, spec, starts, overrides)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"--out {out}: cannot create its directory ({exc.strerror or exc})") from None
    if out.is_dir():
        raise ExportError(f"--out {out}: is a directory")
    try:
        with build_dir(out.parent) as tmp:  # beside out: on its file system, nothing in the system's /tmp
            unzipped = tmp / "fmu"
            try:
                stage_version(spec, starts, unzipped, fmi_version)
                docs = unzipped / "documentation"
                docs.mkdir()
                (docs / "index.html").write_text(documentation_html(spec, starts, fmi_version, overrides,
                                                                    None if robot is None else robot_note(robot)))
            except OSError as exc:
                raise ExportError(f"{name}: cannot stage the FMU in {tmp} ({exc.strerror or exc})") from None
            compile_binary(unzipped, spec.model_identifier, binary_platform(fmi_version), cable_defines(spec))
            trial = tmp / "trial.fmu"
            zip_dir(unzipped, trial)
            _initializes(name, trial, overrides if shown is None else shown)
            zip_dir(unzipped, out)
    except UserError:
        raise
    except OSError as exc:  # the build directory itself (a full disk, no permission), or compiling
        raise ExportError(f"--out {out}: cannot build the FMU there ({exc.strerror or exc})") from None
    return out
