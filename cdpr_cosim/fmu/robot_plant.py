"""The plant FMU generated for a robot file (:mod:`cdpr_cosim.scenario.robot`): n cables, the robot's values baked in.

The plant's variable table is expanded for the robot's n cables (``tension[1..n]``, ``cable_length[1..n]``,
``anchor[i].*``, ``attach[i].*``), compiled with ``-DCDPR_NCABLES=n`` (no flag for 4: the paper's sources as
they are), and its start values are the robot's geometry and the static equilibrium at its start set point
(``setpoints.start``, else the first set point): the FMU rests there until its tensions change.
The archive is cached like the project's own FMUs, by the hash of its contents (so per n and per robot).

The elastic-cable plant (``cdpr_plant_elastic``, a robot file's ``[cables] model = "elastic"`` or
``"catenary"``) is generated the same way for n != 4 cables: fmus/plant_elastic/variables.toml expanded for n
(``rest_length[1..n]``, ``stiffness[1..n]`` ...), compiled with ``-DCDPR_NCABLES=n``, its start values given
by the caller (:func:`elastic_plant_starts`: the system's resting start, rest lengths included). The
4-cable robot keeps the project's ``cdpr_plant_elastic`` as it is built (no flag, the same sources).
"""

from __future__ import annotations

from collections.abc import Mapping
from html import escape
from pathlib import Path

from cdpr_cosim.fmu.build import PER_ROBOT, cached_fmu, load_spec, resolve_starts
from cdpr_cosim.fmu.variables import ModelSpec
from cdpr_cosim.model.equilibrium import Equilibrium
from cdpr_cosim.model.geometry import Geometry
from cdpr_cosim.scenario.robot import Robot, RobotError

__all__ = ["ELASTIC_PLANT", "elastic_plant_spec", "elastic_plant_starts", "plant_equilibrium", "plant_setpoint",
           "plant_spec", "plant_starts", "robot_elastic_plant_path", "robot_note", "robot_plant_path"]

#: the elastic-cable plant's model identifier (generated per number of cables, as the rigid plant)
ELASTIC_PLANT = "cdpr_plant_elastic"


def plant_spec(robot: Robot) -> ModelSpec:
    """The plant's variable table expanded for the robot's cables."""
    spec = load_spec(PER_ROBOT, robot.ncables)
    if robot.ncables != 4:
        spec.description = (f"Spatial {robot.ncables}-cable cable-driven parallel robot '{robot.name}': rigid "
                            "platform on massless rigid cables that can only pull (Newton-Euler with Euler-angle "
                            "rates)")
    return spec


def elastic_plant_spec(ncables: int) -> ModelSpec:
    """The elastic-cable plant's variable table expanded for ``ncables`` cables (3..12)."""
    spec = load_spec(ELASTIC_PLANT, ncables)
    if ncables != 4:
        spec.description = (f"Spatial {ncables}-cable cable-driven parallel robot on straight massless unilateral "
                            "Kelvin-Voigt cables (or quasi-static elastic catenaries) whose rest lengths are inputs "
                            "(winches): rigid platform, Newton-Euler with Euler-angle rates")
    return spec


def elastic_plant_starts(spec: ModelSpec, geometry: Geometry, values: Mapping[str, float],
                         equilibrium: Equilibrium) -> dict[str, float]:
    """Every start value of the elastic-cable plant ``spec`` with ``geometry`` (n cables): ``values`` (name ->
    value, e.g. :func:`cdpr_cosim.system.drivetrain.elastic_plant_parameters`: the start pose, EA, D, the linear
    densities and the resting rest lengths; geometry names among them are ignored, the geometry is
    ``geometry``'s), the rest from the rigid ``equilibrium`` (n tensions) as :func:`resolve_starts` derives them."""
    names = set(geometry.parameter_names)
    return resolve_starts(spec, {k: v for k, v in values.items() if k not in names}, geometry, equilibrium)


def robot_elastic_plant_path(geometry: Geometry, values: Mapping[str, float], equilibrium: Equilibrium,
                             fmi_version: str = "2.0") -> Path:
    """The cached elastic-cable plant archive for ``geometry``'s n cables with the start values of
    :func:`elastic_plant_starts` (built on first use)."""
    spec = elastic_plant_spec(geometry.ncables)
    return cached_fmu(f"{ELASTIC_PLANT}{geometry.ncables}", spec,
                      elastic_plant_starts(spec, geometry, values, equilibrium), fmi_version)


def plant_setpoint(robot: Robot) -> tuple[str, tuple[float, ...]]:
    """The set point the plant starts at: ``start``, else the robot's first; RobotError when it has none."""
    if "start" in robot.setpoints:
        return "start", robot.setpoints["start"]
    if robot.setpoints:
        return next(iter(robot.setpoints.items()))
    raise RobotError(f"{robot.path or robot.name}: setpoints: the plant needs a set point to start at (give "
                     f"setpoints.start = [{', '.join(robot.coordinates)}])")


def plant_equilibrium(robot: Robot) -> Equilibrium:
    """The static equilibrium at :func:`plant_setpoint`; RobotError (file and set point named) when infeasible."""
    from cdpr_cosim.model.equilibrium_n import equilibrium_at

    name, point = plant_setpoint(robot)
    eq = equilibrium_at(robot.geometry, point)
    if not eq.feasible:
        raise RobotError(f"{robot.path or robot.name}: setpoints.{name}: no feasible static equilibrium there "
                         f"({eq.reason})")
    return eq


def plant_starts(robot: Robot, spec: ModelSpec, overrides: Mapping[str, float] | None = None,
                 equilibrium: Equilibrium | None = None) -> dict[str, float]:
    """Every start value of the robot's plant: its geometry, the equilibrium at its start (or ``equilibrium``),
    ``overrides`` (values of non-geometry variables only: the geometry is the robot file's)."""
    given = [k for k in (overrides or {}) if k in robot.geometry.parameter_names]
    if given:
        raise RobotError(f"{robot.path or robot.name}: {', '.join(given)}: the geometry comes from the robot file "
                         "(edit it instead of giving --param)")
    return resolve_starts(spec, overrides, robot.geometry, equilibrium or plant_equilibrium(robot))


def robot_note(robot: Robot) -> str:
    """The documentation's paragraph (HTML) on where the baked-in values come from."""
    name, point = plant_setpoint(robot)
    where = ", ".join(f"{c} = {v:g}" for c, v in zip(robot.coordinates, point, strict=True))
    return (f"<p>The values are those of the robot file <code>{escape(str(robot.path or robot.name))}</code> "
            f"({robot.ncables} cables{': ' + escape(robot.description) if robot.description else ''}; source: "
            f"{escape(robot.source or 'not given')}). The start values of the pose and the tensions are the "
            f"static equilibrium at its set point <code>{escape(name)}</code> ({escape(where)}).</p>")


def robot_plant_path(robot: Robot, fmi_version: str = "2.0", equilibrium: Equilibrium | None = None) -> Path:
    """The cached plant archive of the robot (built on first use), starting at ``equilibrium`` (default: at its
    start set point)."""
    spec = plant_spec(robot)
    return cached_fmu(f"{PER_ROBOT}{robot.ncables}", spec, plant_starts(robot, spec, None, equilibrium), fmi_version)
