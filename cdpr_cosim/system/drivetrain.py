"""The robot as it is built, as part of a system description: with elastic cables (a robot file's
``[cables] model = "elastic"``, :mod:`cdpr_cosim.scenario.drivetrain`) the plant is the elastic-cable plant
``cdpr_plant_elastic``, and every cable i gets a winch ``winch<i>`` (``cdpr_winch``) and a tension loop
``drive<i>`` (``cdpr_drive``) between the controller's tension command and the winch's motor:

    controller.tension[i] -> drive<i>.tension_command      plant.tension[i] -> drive<i>.tension, winch<i>.tension
    winch<i>.drum_speed -> drive<i>.drum_speed             plant.cable_length_rate[i] -> drive<i>.cable_length_rate
    drive<i>.motor_torque -> winch<i>.motor_torque         winch<i>.rest_length(_rate) -> plant.rest_length(_rate)[i]

The Gauss-Seidel order is plant, trajectory, controller, drive1..n, winch1..n. Every start value follows from
the start equilibrium of the rigid model (tensions T_i, chord lengths L_i): the cables' rest lengths
l0_i = EA_i L_i / (EA_i + T_i) (the elastic cable then pulls T_i), the winches paid out to them and holding
them (motor torque r T_i / n), the drives commanding T_i. The drive's friction compensation, drum geometry and
inertia are the winch's values unless the robot file's [drive] says otherwise (nominal copies of the winch's
model).

Catenary cables (``[cables] model = "catenary"``) are elastic cables with weight: the same plant with
``linear_density[i]`` > 0, started at the catenary plant's static equilibrium at the start's (x, y, z, gamma)
(:func:`cdpr_cosim.model.catenary_plant.static_equilibrium`: its rest lengths and its slightly different
alpha, beta), the winches and drives at its tensions (the force magnitudes at the platform).
"""

from __future__ import annotations

from functools import cache

import numpy as np

from cdpr_cosim.fmu.build import fmu_path, load_spec
from cdpr_cosim.model.catenary_plant import CatenaryCables, CatenaryEquilibrium, static_equilibrium
from cdpr_cosim.model.dynamics import cable_lengths
from cdpr_cosim.model.equilibrium import Equilibrium
from cdpr_cosim.model.geometry import Geometry
from cdpr_cosim.scenario.drivetrain import Drivetrain
from cdpr_cosim.system.description import Instance, Link

__all__ = ["DRIVE_COPIES", "ELASTIC_PLANT", "catenary_start", "drivetrain_instances", "elastic_plant_parameters",
           "fmu_defaults", "rest_lengths", "winch_inertia", "winch_parameters"]

ELASTIC_PLANT = "cdpr_plant_elastic"
#: the drive parameters that copy the winch's (its nominal model of the winch)
DRIVE_COPIES = ("drum_radius", "gear_ratio", "viscous_friction", "coulomb_friction", "coulomb_speed")


@cache
def fmu_defaults(fmu_name: str) -> dict[str, float]:
    """The numeric start values of the parameters of the project's FMU ``fmu_name``."""
    return {v.name: float(v.start) for v in load_spec(fmu_name).variables
            if v.causality == "parameter" and isinstance(v.start, (int, float))}


def winch_parameters(drivetrain: Drivetrain, cable: int) -> dict[str, float]:
    """The winch FMU's parameters of cable ``cable`` (0-based): its defaults with the robot file's values."""
    return {**fmu_defaults("cdpr_winch"), **drivetrain.winch[cable]}


def winch_inertia(parameters: dict[str, float]) -> float:
    """A winch's inertia on the drum side [kg m^2]: gear_ratio^2 motor_inertia + drum_inertia."""
    return parameters["gear_ratio"] ** 2 * parameters["motor_inertia"] + parameters["drum_inertia"]


def catenary_start(geometry: Geometry, drivetrain: Drivetrain, eq: Equilibrium) -> CatenaryEquilibrium:
    """The static equilibrium of the catenary cables at the (x, y, z, gamma) of the rigid equilibrium ``eq``:
    rest lengths [m], pose (alpha, beta solved) [m, rad] and the force magnitudes at the platform [N]."""
    cables = CatenaryCables(np.asarray(drivetrain.stiffness, dtype=float), np.asarray(drivetrain.damping,
                            dtype=float), np.asarray(drivetrain.linear_density, dtype=float))
    return static_equilibrium(geometry, cables, eq.pose, eq.tensions)


def _start(geometry: Geometry, drivetrain: Drivetrain, eq: Equilibrium) -> tuple[np.ndarray, np.ndarray,
                                                                                   np.ndarray]:
    """The plant's start pose (6,) [m, rad], rest lengths (n,) [m] and tensions (n,) [N]."""
    if drivetrain.catenary:
        start = catenary_start(geometry, drivetrain, eq)
        return start.pose, start.rest_lengths, start.tensions
    return np.asarray(eq.pose, dtype=float), rest_lengths(geometry, drivetrain, eq), np.asarray(eq.tensions)


def rest_lengths(geometry: Geometry, drivetrain: Drivetrain, eq: Equilibrium) -> np.ndarray:
    """The rest lengths [m] at which the elastic cables pull the equilibrium's tensions at its pose:
    l0_i = EA_i L_i / (EA_i + T_i), with L_i the chord lengths there (catenary cables: the catenary start's)."""
    if drivetrain.catenary:
        return catenary_start(geometry, drivetrain, eq).rest_lengths
    lengths = cable_lengths(geometry, np.asarray(eq.pose, dtype=float))
    ea = np.asarray(drivetrain.stiffness, dtype=float)
    return ea * lengths / (ea + np.asarray(eq.tensions, dtype=float))


def elastic_plant_parameters(geometry: Geometry, drivetrain: Drivetrain, eq: Equilibrium,
                             integrator_step: float) -> dict[str, float]:
    """The start values of the elastic plant resting at ``eq``: geometry, pose, EA, D (and the linear densities
    of catenary cables), and the rest lengths as its inputs' start values (held still)."""
    pose0, l0s, _ = _start(geometry, drivetrain, eq)
    pose = dict(zip(("x", "y", "z", "alpha", "beta", "gamma"), (float(v) for v in pose0), strict=True))
    out = dict(geometry.fmu_parameters())
    out.update({f"{k}0": v for k, v in pose.items()})
    out["integrator_step"] = integrator_step
    for i, (ea, d, l0) in enumerate(zip(drivetrain.stiffness, drivetrain.damping, l0s, strict=True), start=1):
        out.update({f"stiffness[{i}]": float(ea), f"damping[{i}]": float(d), f"rest_length[{i}]": float(l0),
                    f"rest_length_rate[{i}]": 0.0})
        if drivetrain.catenary:
            out[f"linear_density[{i}]"] = float(drivetrain.linear_density[i - 1])
    return out


def drivetrain_instances(geometry: Geometry, drivetrain: Drivetrain, eq: Equilibrium) -> tuple[list[Instance],
                                                                                            list[Link]]:
    """The drive and winch instances of every cable, with their start values at ``eq``, and their links."""
    n = geometry.ncables
    _, l0, tensions = _start(geometry, drivetrain, eq)
    drives, winches, links = [], [], []
    for i in range(1, n + 1):
        tension = float(tensions[i - 1])
        winch = {**winch_parameters(drivetrain, i - 1), "rest_length_start": float(l0[i - 1])}
        winch["tension"] = tension
        winch["motor_torque"] = winch["drum_radius"] * tension / winch["gear_ratio"]
        drive = {**{k: winch[k] for k in DRIVE_COPIES}, "inertia": winch_inertia(winch), **drivetrain.drive[i - 1]}
        drive.update({"tension_command": tension, "tension": tension})
        drives.append(Instance(f"drive{i}", fmu_path("cdpr_drive"), drive))
        winches.append(Instance(f"winch{i}", fmu_path("cdpr_winch"), winch))
        for src, src_var, dst, dst_var in (
                ("controller", f"tension[{i}]", f"drive{i}", "tension_command"),
                ("plant", f"tension[{i}]", f"drive{i}", "tension"),
                (f"winch{i}", "drum_speed", f"drive{i}", "drum_speed"),
                ("plant", f"cable_length_rate[{i}]", f"drive{i}", "cable_length_rate"),
                (f"drive{i}", "motor_torque", f"winch{i}", "motor_torque"),
                ("plant", f"tension[{i}]", f"winch{i}", "tension"),
                (f"winch{i}", "rest_length", "plant", f"rest_length[{i}]"),
                (f"winch{i}", "rest_length_rate", "plant", f"rest_length_rate[{i}]")):
            links.append(Link(src, src_var, dst, dst_var, label=f"drivetrain of cable {i}"))
    return drives + winches, links
