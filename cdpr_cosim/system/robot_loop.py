"""The closed loop of a scenario as a system description, and its co-simulation.

The loop is the plant, trajectory and controller with the start values derived here, and any further
instances the scenario declares (``[[instance]]``, :mod:`cdpr_cosim.scenario.instances`). The plant starts at
the static equilibrium of the scenario's start point (alpha, beta from the NumPy solver, rates zero); the
trajectory runs from that point to the scenario's end point; the controller gets the same model parameters as
the plant unless the scenario gives it its own (``[controller].model``). :func:`resolve` derives all of that
once (:class:`ResolvedSystem`); :func:`describe` makes it a
:class:`~cdpr_cosim.system.description.SystemDescription`; :func:`build` instantiates that
(:func:`~cdpr_cosim.system.description.instantiate`) and couples it as the scenario's ``[run]`` says.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.algorithm import CoSimulation
from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.connections import WiringError, parse_endpoint
from cdpr_cosim.cosim.model_exchange import Integrator
from cdpr_cosim.cosim.monitors import scenario_monitors
from cdpr_cosim.cosim.plan import Injection
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.fmu.catalog import FMU_NAMES, SOURCE_DIRS
from cdpr_cosim.model.equilibrium import Equilibrium, require_equilibrium
from cdpr_cosim.model.equilibrium_n import require_equilibrium_at
from cdpr_cosim.model.geometry import Geometry
from cdpr_cosim.model.sway_damping import LAW_CODES, SwayDampingSettings
from cdpr_cosim.scenario.coupling import component_rates, extrapolation_orders
from cdpr_cosim.scenario.parse import noise_seeds
from cdpr_cosim.scenario.robot import base_geometry
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system.description import Instance, Link, NoiseSource, SystemDescription, instantiate
from cdpr_cosim.system.drivetrain import ELASTIC_PLANT, drivetrain_instances, elastic_plant_parameters, fmu_defaults

__all__ = ["DEFAULT_ORDER", "FMU_NAMES", "ResolvedSystem", "build", "component_parameters", "controller_geometry",
           "describe", "fmu_files", "plant_geometry", "remember_start_equilibrium", "resolve", "start_equilibrium",
           "sway_settings", "trajectory_extras"]

#: Gauss-Seidel order that gives the zero-delay sampled controller (see cosim.algorithm)
DEFAULT_ORDER = ["plant", "trajectory", "controller"]


@dataclass(frozen=True, eq=False)
class ResolvedSystem:
    """What a scenario's closed loop is made of, derived once from the scenario by :func:`resolve`.

    Attributes:
        plant_geometry: the plant's model: the robot file or preset with ``[geometry].parameters``.
        controller_geometry: the controller's copy: the plant's model with ``[controller].model``.
        equilibrium: the static equilibrium at ``[plant].start`` (read-only arrays, see :func:`start_equilibrium`).
        parameters: the start values of every instance, by instance name (see :func:`component_parameters`).
        fmu_files: the FMU archive of every instance (see :func:`fmu_files`).
    """

    plant_geometry: Geometry
    controller_geometry: Geometry
    equilibrium: Equilibrium
    parameters: dict[str, dict[str, float]]
    fmu_files: dict[str, Path]


def resolve(sc: Scenario) -> ResolvedSystem:
    """Derive the scenario's models, start equilibrium, start values and FMU files (building the project's
    FMUs on first use); raises ScenarioError when there is no static equilibrium at the start."""
    plant = plant_geometry(sc)
    controller = _controller_geometry(sc, plant)
    eq = _start_equilibrium(sc, plant)
    parameters = _parameters(sc, plant, controller, eq)
    return ResolvedSystem(plant, controller, eq, parameters, fmu_files(sc, eq, parameters["plant"]))


def plant_geometry(sc: Scenario) -> Geometry:
    """The plant's model: the scenario's robot file or preset with its ``[geometry].parameters``."""
    geometry = base_geometry(sc.preset, sc.robot)
    return geometry.with_parameters(sc.geometry_parameters) if sc.geometry_parameters else geometry


def _controller_geometry(sc: Scenario, plant: Geometry) -> Geometry:
    return plant.with_parameters(sc.controller_model) if sc.controller_model else plant


def controller_geometry(sc: Scenario) -> Geometry:
    """The controller's model: the plant's with the scenario's ``[controller].model``."""
    return _controller_geometry(sc, plant_geometry(sc))


def _geometry_key(geometry: Geometry) -> tuple:
    """Every field of a Geometry as hashable values (arrays by shape and bytes)."""
    values = (getattr(geometry, f.name) for f in dataclasses.fields(geometry))
    return tuple((v.shape, v.tobytes()) if isinstance(v, np.ndarray) else v for v in values)


#: start equilibria solved in this process, by (geometry key, start point): a sweep's runs share their start
_EQUILIBRIA: dict[tuple, Equilibrium] = {}


def start_equilibrium(sc: Scenario) -> Equilibrium:
    """The static equilibrium at the start point; raises ScenarioError when there is none within limits.

    Solved once per geometry and start point in a process (the solver is deterministic), then reused; the
    returned arrays are read-only."""
    return _start_equilibrium(sc, plant_geometry(sc))


def remember_start_equilibrium(sc: Scenario, eq: Equilibrium) -> None:
    """Take ``eq`` as the start equilibrium of ``sc`` in this process, solved elsewhere (by a census's parent
    with :func:`start_equilibrium`, the same numbers after pickling): this process then neither solves it again
    nor imports the solver (SciPy's, imported on first use)."""
    for array in (eq.pose, eq.tensions):
        array.setflags(write=False)
    _EQUILIBRIA.setdefault(_equilibrium_key(sc, plant_geometry(sc)), eq)


def _equilibrium_key(sc: Scenario, geometry: Geometry) -> tuple:
    return _geometry_key(geometry), tuple(float(v) for v in sc.start)


def _start_equilibrium(sc: Scenario, geometry: Geometry) -> Equilibrium:
    key = _equilibrium_key(sc, geometry)
    eq = _EQUILIBRIA.get(key)
    if eq is None:
        x, y, z, gamma = sc.start
        try:
            if geometry.ncables == 4:
                eq = require_equilibrium(geometry, x, y, z, gamma)
            else:
                eq = require_equilibrium_at(geometry, robot_setpoint(geometry.ncables, sc.start))
        except ValueError as exc:
            raise ScenarioError(f"{sc.source or '<scenario>'}: plant.start: {exc}") from None
        for array in (eq.pose, eq.tensions):
            array.setflags(write=False)
        _EQUILIBRIA[key] = eq
    return eq


def component_parameters(sc: Scenario, eq: Equilibrium) -> dict[str, dict[str, float]]:
    """The start values every instance gets, by instance name, with the plant starting at ``eq``."""
    plant = plant_geometry(sc)
    return _parameters(sc, plant, _controller_geometry(sc, plant), eq)


def robot_setpoint(n: int, start: tuple[float, ...]) -> tuple[float, ...]:
    """The set point of an n-cable robot (cdpr_cosim.model.equilibrium_n.setpoint_indices) for a scenario's
    (x, y, z, gamma): the platform held level (alpha = beta = 0) where the robot controls its tilt."""
    x, y, z, gamma = start
    return {3: (x, y, z), 4: (x, y, z, gamma), 5: (x, y, z, 0.0, gamma)}.get(n, (x, y, z, 0.0, 0.0, gamma))


def _parameters(sc: Scenario, plant_model: Geometry, controller_model: Geometry,
                eq: Equilibrium) -> dict[str, dict[str, float]]:
    pose = dict(zip(("x", "y", "z", "alpha", "beta", "gamma"), (float(v) for v in eq.pose), strict=True))
    if sc.robot is not None and sc.robot.elastic:
        plant = elastic_plant_parameters(plant_model, sc.robot.drivetrain, eq, sc.integrator_step)
    else:
        plant = dict(plant_model.fmu_parameters())
        plant.update({f"{k}0": v for k, v in pose.items()})
        plant.update({f"tension[{i + 1}]": float(t) for i, t in enumerate(eq.tensions)})
        plant["integrator_step"] = sc.integrator_step
    controller = dict(controller_model.fmu_parameters())
    controller.update(pose)
    controller.update({"tension_min": sc.tension_min, "tension_max": sc.tension_max,
                       "max_condition_number": sc.max_condition_number})
    controller.update({f"{n}_des": v for n, v in zip(("x", "y", "z", "gamma"), sc.start, strict=True)})
    for out, (p1, p2) in sc.poles.items():
        controller[f"pole1_{out}"], controller[f"pole2_{out}"] = p1, p2
    if plant_model.ncables != 4:  # the generated controller: the tilt held level with gamma's poles
        controller.update({"alpha_des": 0.0, "beta_des": 0.0})
        for out in ("alpha", "beta"):
            controller[f"pole1_{out}"], controller[f"pole2_{out}"] = sc.poles["gamma"]
    if sc.law != "paper":
        controller["law"] = LAW_CODES[sc.law]
    if sc.design != "continuous":
        controller.update({k: v for k, v in sway_settings(sc).fmu_parameters().items()
                           if k.startswith("design")})
    controller.update(sc.recovery.fmu_parameters())
    if sc.identify.enabled:
        controller.update({"identify_count": float(sc.identify.count), "identify_start": sc.identify.start,
                           "identify_interval": sc.identify.interval, "identify_every": float(sc.identify.every),
                           "identify_sample_from": sc.identify.sample_from})
    trajectory = {}
    for k, name in enumerate(("x", "y", "z", "gamma")):
        trajectory[f"{name}_start"] = sc.start[k]
        trajectory[f"{name}_end"] = sc.end[k]
    trajectory.update({"t_start": sc.t_start, "duration": sc.duration})
    trajectory.update(trajectory_extras(sc))
    return {"plant": plant, "controller": controller, "trajectory": trajectory}


def sway_settings(sc: Scenario, step: float | None = None, algorithm: str | None = None) -> SwayDampingSettings:
    """The sway-damping law's settings of a scenario: the FMU's default weights, and ``[controller] design``;
    a sampled design is made for the exchange step ``step`` [s] and coupling ``algorithm`` (default the
    scenario's own: ``[controller] design_step``, else ``run.step``, and ``run.algorithm``)."""
    if sc.design == "continuous":
        return SwayDampingSettings()
    if step is None:
        step = sc.step if sc.design_step is None else sc.design_step
    return SwayDampingSettings(design=sc.design, design_step=float(step),
                               design_coupling=sc.algorithm if algorithm is None else algorithm)


def trajectory_extras(sc: Scenario) -> dict[str, float]:
    """The trajectory FMU's path-kind and input-shaper parameters of a scenario (none for the paper's move)."""
    from cdpr_cosim.scenario.trajectory import SHAPER_TYPES

    out: dict[str, float] = {}
    if sc.path == "via":
        out.update({"path": 1.0, "n_via": float(len(sc.via))})
        for k, row in enumerate(sc.via, start=1):
            out.update({f"via[{k}].{c}": float(v) for c, v in zip(("x", "y", "z", "gamma", "t"), row, strict=True)})
    elif sc.path == "circle":
        out.update({"path": 2.0, "circle_x": sc.circle_center[0], "circle_y": sc.circle_center[1],
                    "circle_z": sc.circle_center[2], "circle_turns": sc.circle_turns,
                    "circle_axis_x": sc.circle_axis[0], "circle_axis_y": sc.circle_axis[1],
                    "circle_axis_z": sc.circle_axis[2]})
    for k, (f, zeta, kind) in enumerate(zip(sc.shaper_frequency, sc.shaper_damping, sc.shaper_type, strict=True),
                                        start=1):
        out.update({f"shaper_frequency{k}": f, f"shaper_damping{k}": zeta,
                    f"shaper_order{k}": float(SHAPER_TYPES[kind])})
    return out


def fmu_files(sc: Scenario, eq: Equilibrium | None = None,
              plant_parameters: dict[str, float] | None = None) -> dict[str, Path]:
    """The FMU archive of each instance: the scenario's own file, or the project's (built on demand): for a
    robot file with n != 4 cables the plant and controller generated for it (their start values at ``eq``,
    default the scenario's start equilibrium); for a robot with elastic cables the elastic-cable plant (for
    n != 4 generated for n cables, its start values ``plant_parameters``, default
    :func:`~cdpr_cosim.system.drivetrain.elastic_plant_parameters` at ``eq``)."""
    robot = sc.robot
    if robot is not None and robot.elastic and robot.ncables == 4:
        files = {inst: sc.fmus.get(inst) or fmu_path(FMU_NAMES[inst]) for inst in DEFAULT_ORDER}
        return {**files, "plant": sc.fmus.get("plant") or fmu_path(ELASTIC_PLANT)}
    if robot is None or robot.ncables == 4:
        return {inst: sc.fmus.get(inst) or fmu_path(FMU_NAMES[inst]) for inst in DEFAULT_ORDER}
    from cdpr_cosim.fmu.robot_controller import robot_controller_path
    from cdpr_cosim.fmu.robot_plant import robot_elastic_plant_path, robot_plant_path

    eq = eq if eq is not None else start_equilibrium(sc)

    def elastic_plant() -> Path:
        geometry = plant_geometry(sc)
        values = plant_parameters if plant_parameters is not None else elastic_plant_parameters(
            geometry, robot.drivetrain, eq, sc.integrator_step)
        return robot_elastic_plant_path(geometry, values, eq)

    built = {"plant": elastic_plant if robot.elastic else lambda: robot_plant_path(robot, equilibrium=eq),
             "controller": lambda: robot_controller_path(robot, eq),
             "trajectory": lambda: fmu_path(FMU_NAMES["trajectory"])}
    return {inst: sc.fmus.get(inst) or built[inst]() for inst in DEFAULT_ORDER}


def me_integrator(sc: Scenario) -> Integrator:
    """How the master integrates the scenario's Model Exchange components (plant.integrator, .rtol, .atol; the
    RK4 step is plant.integrator_step)."""
    return Integrator(sc.me_integrator, sc.integrator_step, sc.me_rtol, sc.me_atol)


def build(sc: Scenario, injections: Sequence[Injection] = (), start: Equilibrium | None = None) -> CoSimulation:
    """Instantiate, parameterize and wire the scenario's co-simulation (not yet initialized).

    ``injections`` add values to connected inputs over the exchange steps, beside the scenario's noise (e.g.
    identification impulses, :class:`~cdpr_cosim.cosim.plan.Injection`); ``start`` starts the plant at that
    pose, at rest, with those tensions as its inputs' start values, instead of the static equilibrium at
    ``[plant].start`` (e.g. a fixed point of the sampled loop)."""
    system = resolve(sc)
    if start is not None:
        system = dataclasses.replace(system, equilibrium=start, parameters=component_parameters(sc, start))
    return _build(sc, system, list(injections))


def describe(sc: Scenario, system: ResolvedSystem | None = None) -> SystemDescription:
    """The scenario's system as data: the plant, trajectory and controller of ``system`` (default:
    :func:`resolve`) with the further instances of its ``[[instance]]`` entries in their places of the
    Gauss-Seidel order, its ``[[connection]]`` entries as links, the same-name wiring of every other input,
    and its noise."""
    system = system if system is not None else resolve(sc)
    interface = {True: "model-exchange", False: "co-simulation"}
    instances = [Instance(inst, system.fmu_files[inst], system.parameters.get(inst, {}),
                          interface[inst in sc.model_exchange], f"fmus.{inst}" if inst in sc.fmus else None)
                 for inst in DEFAULT_ORDER]
    links = [Link(*parse_endpoint(a), *parse_endpoint(b), label=f"connection[{i}]")
             for i, (a, b) in enumerate(sc.connections)]
    if sc.robot is not None and sc.robot.elastic:
        drivetrain, drivetrain_links = drivetrain_instances(system.plant_geometry, sc.robot.drivetrain,
                                                            system.equilibrium)
        instances += drivetrain
        fed = {(link.dst, link.dst_var) for link in links}  # a scenario's own connection replaces the default
        links = [link for link in drivetrain_links if (link.dst, link.dst_var) not in fed] + links
    kind_fmus = {kind: name for name, kind in SOURCE_DIRS.items()}
    for entry in sc.instances:
        fmu = entry.fmu if entry.fmu is not None else fmu_path(kind_fmus[entry.kind])
        family = [Instance(name, fmu, entry.parameters_of(k), entry.interface, f"{entry.key} ({name})")
                  for k, name in enumerate(entry.names)]
        at = len(instances) if entry.after is None else [i.name for i in instances].index(entry.after) + 1
        instances[at:at] = family
    mirror: tuple[tuple[str, str], ...] = ()
    if sc.sensing.enabled:
        instances, links = _with_sensing(sc, system, instances, links)
        mirror = (("plant", "sensors"),)  # the load cells and the accelerometer feel the plant's force noise
    noise = tuple(NoiseSource(entry.inputs, entry.power, entry.sample_time, seed, f"noise[{i}]", mirror)
                  for i, (entry, seed) in enumerate(zip(sc.noise, noise_seeds(sc), strict=True)))
    return SystemDescription(tuple(instances), tuple(links), True, noise, str(sc.source or "<scenario>"))


#: the 12 pose and rate signals: the plant's outputs, the sensors' inputs, the estimator's outputs, the
#: controller's inputs
STATE_SIGNALS = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")


def sensing_parameters(sc: Scenario, system: ResolvedSystem) -> dict[str, dict[str, float]]:
    """The start values of ``[sensing]``'s sensors (the plant's geometry: they measure the real robot; the noise
    seed) and estimator (the controller's model: what the robot's software believes; its forward kinematics
    starts at the plant's start pose), the scenario's overrides last."""
    eq = system.equilibrium
    pose = dict(zip(STATE_SIGNALS[:6], (float(v) for v in eq.pose), strict=True))
    tensions = {f"tension[{i + 1}]": float(t) for i, t in enumerate(eq.tensions)}
    sensors = {**system.plant_geometry.fmu_parameters(), **pose, **tensions,
               "seed": float(sc.sensing.seed if sc.sensing.seed is not None else sc.seed), **sc.sensing.sensors}
    estimator = {**system.controller_geometry.fmu_parameters(), **{f"{k}0": v for k, v in pose.items()},
                 **tensions, "encoder_quantum": sensor_quantum(sensors), **sc.sensing.estimator}
    return {"sensors": sensors, "estimator": estimator}


def sensor_quantum(sensors: dict[str, float]) -> float:
    """The encoders' count [m] of the sensors' parameters ``sensors`` (their FMU's defaults where not given):
    2 pi drum_radius / encoder_counts_per_turn, 0 for unquantized encoders (counts 0)."""
    start = fmu_defaults("cdpr_sensors")
    counts = float(sensors.get("encoder_counts_per_turn", start["encoder_counts_per_turn"]))
    radius = float(sensors.get("drum_radius", start["drum_radius"]))
    return 2.0 * math.pi * radius / counts if counts > 0 else 0.0


def _with_sensing(sc: Scenario, system: ResolvedSystem, instances: list[Instance],
                  links: list[Link]) -> tuple[list[Instance], list[Link]]:
    """``[sensing]``: the sensors and the estimator right after the plant; the plant's state into the sensors,
    the estimator's state into the controller, the load cells into the estimator's tensions when
    ``model_input = "load_cell"`` (the rest by name: the controller's tensions into the sensors and, by default,
    into the estimator; the readings into the estimator)."""
    params = sensing_parameters(sc, system)
    elastic = sc.robot is not None and sc.robot.elastic
    if elastic:
        _drum_encoders(sc, params, {i.name: i for i in instances})
    at = [i.name for i in instances].index("plant") + 1
    instances[at:at] = [Instance(name, sensing_fmu(SENSING_FMUS[name], system), params[name], "co-simulation",
                                 f"sensing.{name}") for name in SENSING_FMUS]
    fed = {(link.dst, link.dst_var) for link in links}
    wiring = ([Link("plant", v, "sensors", v, "sensing") for v in STATE_SIGNALS]
              + [Link("estimator", v, "controller", v, "sensing") for v in STATE_SIGNALS]
              + [Link("plant", v, "estimator", f"true_{v}", "sensing") for v in STATE_SIGNALS])  # its nees only
    cables = range(1, system.plant_geometry.ncables + 1)
    if sc.sensing.model_input == "load_cell":  # else by name: the controller's command
        wiring += [Link("sensors", f"load_cell[{i}]", "estimator", f"tension[{i}]", "sensing") for i in cables]
    if elastic:  # (the plant's tension and the controller's command: two outputs of that name, wired here)
        wiring += [link for i in cables for link in (
            Link("plant", f"tension[{i}]", "sensors", f"tension[{i}]", "sensing"),
            Link(f"winch{i}", "drum_angle", "sensors", f"drum_angle[{i}]", "sensing"))]
        # the tension the estimator believes, in its model and in the stretch: the command or the load cells'
        believed = ("controller", "tension") if sc.sensing.model_input == "command" else ("sensors", "load_cell")
        wiring += [Link(believed[0], f"{believed[1]}[{i}]", "estimator", f"{dst}[{i}]", "sensing")
                   for i in cables for dst in ("tension", "stretch_tension")]
    return instances, [link for link in wiring if (link.dst, link.dst_var) not in fed] + links


#: the estimator's initial standard deviations on drum encoders [m, rad, m/s, rad/s]: the platform rests at its
#: start and the homed drums read the start's rest lengths with no count error (drum angle 0). With the rigid
#: robot's defaults (1 mm, 2e-3 rad, 1e-2 m/s, 1e-2 rad/s) the filter's first, high-gain updates set the drives'
#: tension loops swinging: the move's first 0.2 s reached 11 mm of estimation error and a slack cable
#: (docs/sensing.md)
DRUM_START_SIGMAS = {"sigma0_position": 1e-4, "sigma0_angle": 1e-4, "sigma0_velocity": 1e-4,
                     "sigma0_angle_rate": 1e-4}


def _drum_encoders(sc: Scenario, params: dict[str, dict[str, float]], instances: dict[str, Instance]) -> None:
    """The robot as it is built (elastic cables on winches): the encoders count the drums' angles and read the rest
    lengths they pay out (the sensors' length_source 2, each winch's rest_length_start and drum radius); the
    estimator stretches them to chords by the tension it believes (its stiffness[i], the cables' EA; the command,
    stretch_tension_sigma its own tension_sigma, or with model_input "load_cell" the load cells', their noise and
    offset), and takes them as one sample older than the sensors' encoder_latency says: the winches step after
    the sensors, whose drum angle input is the one of the step before; its initial uncertainty
    :data:`DRUM_START_SIGMAS`; no phasor of the quantization error (quantization_harmonics 0: its turn would need the
    change of the stretch over the step, which the filter does not carry; docs/sensing.md) (the scenario's own
    estimator parameters last)."""
    n = len(sc.robot.drivetrain.stiffness)
    winches = [instances[f"winch{i}"].parameters for i in range(1, n + 1)]
    radii = {w["drum_radius"] for w in winches}
    if len(radii) != 1:
        raise ScenarioError(f"{sc.source or '<scenario>'}: sensing: the drum encoders read one drum_radius; the "
                            f"winches have {', '.join(f'{r:g}' for r in sorted(radii))} m")
    sensors = params["sensors"]
    sensors.update({"length_source": 2.0, "drum_radius": radii.pop(),
                    **{f"rest_length_start[{i}]": w["rest_length_start"] for i, w in enumerate(winches, start=1)},
                    **sc.sensing.sensors})
    start = fmu_defaults("cdpr_sensors")
    own = {k: float(sensors.get(k, start[k])) for k in ("encoder_latency", "load_cell_noise",
                                                        "load_cell_offset_sigma")}
    if sc.sensing.model_input == "command":
        sigma = float(sc.sensing.estimator.get("tension_sigma", fmu_defaults("cdpr_estimator")["tension_sigma"]))
    else:
        sigma = math.hypot(own["load_cell_noise"], own["load_cell_offset_sigma"])
    params["estimator"].update({
        **DRUM_START_SIGMAS,
        "encoder_quantum": sensor_quantum(sensors), "encoder_latency": own["encoder_latency"] + 1.0,
        "stretch_tension_sigma": sigma, "quantization_harmonics": 0.0,
        **{f"stiffness[{i}]": float(ea) for i, ea in enumerate(sc.robot.drivetrain.stiffness, start=1)},
        **sc.sensing.estimator})


#: the FMUs of ``[sensing]``, by instance
SENSING_FMUS = {"sensors": "cdpr_sensors", "estimator": "cdpr_estimator"}


def sensing_fmu(model: str, system: ResolvedSystem) -> Path:
    """The archive of ``[sensing]``'s FMU ``model``: the project's for 4 cables, else generated for the robot's n
    cables (:mod:`cdpr_cosim.fmu.robot_sensing`, its start values at the system's start equilibrium)."""
    if system.plant_geometry.ncables == 4:
        return fmu_path(model)
    from cdpr_cosim.fmu.robot_sensing import robot_sensing_path

    return robot_sensing_path(model, system.plant_geometry, system.equilibrium)


def _build(sc: Scenario, system: ResolvedSystem, injections: list[Injection] | None = None) -> CoSimulation:
    desc = describe(sc, system)
    wired = instantiate(desc, me_integrator(sc))
    try:
        room = tuple(system.plant_geometry.room) if sc.room_limit else None
        monitors = scenario_monitors(sc.tilt_max_deg, room, sc.stop_on_singular, sc.stop_on_saturation)
        # a retry needs FMU states, which only the Python engine handles (see cosim.retry)
        engine = "python" if sc.on_discard == "retry" else sc.engine
        return CoSimulation(wired.components, wired.connections, sc.step, sc.stop_time, sc.algorithm, desc.order,
                            wired.noise, sc.record_every, engine=engine, monitors=monitors, on_discard=sc.on_discard,
                            min_step=sc.min_step, injections=injections or [], rates=component_rates(sc),
                            extrapolation=extrapolation_orders(sc, wired.connections),
                            real_time_factor=sc.real_time_factor, events=list(sc.events),
                            step_control=sc.step_control, correction=sc.correction,
                            declared_bonds=sc.bonds)
    except (WiringError, KeyError, ValueError, ComponentError) as exc:
        wired.close()
        if isinstance(exc, ScenarioError):
            raise
        detail = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise ScenarioError(f"{desc.source}: {detail}") from None
