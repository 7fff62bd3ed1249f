"""The controller FMU generated for a robot file with n != 4 cables (the paper's 4-cable robot keeps
``cdpr_controller``): ``fmus/robot_controller/`` expanded for n cables and compiled with ``-DCDPR_NCABLES=n``.

It linearizes as many pose outputs as the robot has cables, at most six (3: x, y, z; 5: x, y, z, beta, gamma;
6 and more: the full pose), and for more than 6 cables distributes the tensions within their limits (the
improved closed-form method, in C), raising ``infeasible`` when no distribution exists; see
``fmus/robot_controller/cdpr_robot_controller.c``. Its model parameters and tension limits are the robot
file's; its start values the static equilibrium it is given. Cached like every FMU (by content).
"""

from __future__ import annotations

from pathlib import Path

from cdpr_cosim.fmu.build import cached_fmu, fmus_root, resolve_starts
from cdpr_cosim.fmu.variables import ModelSpec, load_table
from cdpr_cosim.model.equilibrium import Equilibrium
from cdpr_cosim.scenario.robot import Robot, RobotError

__all__ = ["ROBOT_CONTROLLER", "controller_outputs", "controller_spec", "controller_starts", "robot_controller_path"]

#: the FMU name (model identifier) of the generated controller
ROBOT_CONTROLLER = "cdpr_robot_controller"


def controller_outputs(n: int) -> tuple[str, ...]:
    """The pose coordinates the controller of an n-cable robot tracks."""
    return {3: ("x", "y", "z"), 5: ("x", "y", "z", "beta", "gamma")}.get(
        n, ("x", "y", "z", "alpha", "beta", "gamma"))


def controller_spec(robot: Robot) -> ModelSpec:
    """The generated controller's variable table for the robot's cables (RobotError for 4 cables)."""
    if robot.ncables == 4:
        raise RobotError(f"{robot.path or robot.name}: a 4-cable robot uses the paper's controller (cdpr_controller)")
    return load_table(fmus_root() / "robot_controller" / "variables.toml", robot.ncables)


def controller_starts(robot: Robot, spec: ModelSpec, equilibrium: Equilibrium,
                      values: dict[str, float] | None = None) -> dict[str, float]:
    """Its start values: the robot's geometry and tension limits, the inputs at ``equilibrium``, ``values``."""
    limits = {"tension_min": robot.geometry.tension_min, "tension_max": robot.geometry.tension_max}
    return resolve_starts(spec, {**limits, **(values or {})}, robot.geometry, equilibrium)


def robot_controller_path(robot: Robot, equilibrium: Equilibrium, fmi_version: str = "2.0") -> Path:
    """The cached controller archive of the robot, its start values at ``equilibrium`` (built on first use)."""
    spec = controller_spec(robot)
    return cached_fmu(f"{ROBOT_CONTROLLER}{robot.ncables}", spec, controller_starts(robot, spec, equilibrium),
                      fmi_version)
