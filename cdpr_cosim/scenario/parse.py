"""Scenario files (TOML): the schema, its validation, and the :class:`Scenario` they become.

This is the only module that reads user files. :func:`parse_scenario` checks every key (type, range, allowed
values); an unknown key, a wrong type or an impossible value raises :class:`ScenarioError` with a one-line
message naming the file and the key, before anything runs.

The sections are :data:`SECTIONS`; their keys, with units, defaults and what each one means, are documented
in ``docs/scenarios.md`` (the keys of each section: :data:`RUN_KEYS`, :data:`LIMIT_KEYS`,
:data:`~cdpr_cosim.scenario.trajectory.TRAJECTORY_KEYS`, and the literal tuples in :func:`parse_scenario`).
:func:`with_overrides` applies the command line's ``--step``, ``--seed``, ``--algorithm`` and ``--engine``
through the same checks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cdpr_cosim.cosim.algorithm import ALGORITHMS, ENGINES, MAX_ROWS, MAX_STEPS
from cdpr_cosim.fmu.catalog import INSTANCES
from cdpr_cosim.model.geometry import PRESET_NAMES
from cdpr_cosim.scenario.bonds import bonds_to_dict, parse_bonds
from cdpr_cosim.scenario.bounds import (
    ATOL_RANGE,
    MAX_CONDITION,
    MAX_NOISE_POWER,
    MAX_SEED,
    MAX_TENSION,
    MAX_TIME,
    MIN_TIME,
    RTOL_RANGE,
    check_model,
    check_model_parameter,
    pole_pair,
    pose,
)
from cdpr_cosim.scenario.coupling import (
    COUPLING_RUN_KEYS,
    check_extrapolation,
    coupling_to_dict,
    extrapolation_name,
    parse_component_steps,
    parse_extrapolation,
    parse_real_time,
    parse_step_control,
)
from cdpr_cosim.scenario.drivetrain import drivetrain_names
from cdpr_cosim.scenario.events import parse_events
from cdpr_cosim.scenario.instances import (
    InstanceEntry,
    expand_template,
    instance_names,
    parse_instances,
)
from cdpr_cosim.scenario.law import parse_law
from cdpr_cosim.scenario.recovery import RECOVERY_KEYS, parse_recovery
from cdpr_cosim.scenario.robot import Robot, load_robot
from cdpr_cosim.scenario.schema import NoiseEntry, Scenario
from cdpr_cosim.scenario.sensing import SENSING_INSTANCES, check_sensing, parse_sensing, sensing_to_dict
from cdpr_cosim.scenario.ssp_section import parse_system
from cdpr_cosim.scenario.trajectory import TRAJECTORY_KEYS, check_room, trajectory_extras
from cdpr_cosim.scenario.validation import ScenarioError, read_toml, shown, table_entries
from cdpr_cosim.scenario.validation import check_keys as _keys
from cdpr_cosim.scenario.validation import expect_boolean as _boolean
from cdpr_cosim.scenario.validation import expect_integer as _integer
from cdpr_cosim.scenario.validation import expect_name as _name
from cdpr_cosim.scenario.validation import expect_number as _number
from cdpr_cosim.scenario.validation import expect_string as _string
from cdpr_cosim.scenario.validation import expect_table as _table
from cdpr_cosim.timegrid import whole_multiple

INTERFACES = ("co-simulation", "model-exchange")
ME_METHODS = ("rk4", "dop853", "rk45", "radau", "bdf", "lsoda")
ROOM_MARGIN = 0.0
DISCARD_POLICIES = ("stop", "retry")
LIMIT_KEYS = ("tilt_max_deg", "room", "stop_on_singular", "stop_on_saturation")
MAX_SUBSTEPS_PER_STEP = 10_000
# ---------------------------------------------------------------------------------------------- validation


def _where(path: str, key: str) -> str:
    return f"{path}: {key}"


def _stem(path: str) -> str:
    """The default name: the file's stem, made a valid name (path separators and control characters as _)."""
    stem = Path(path).stem.strip() or "scenario"
    stem = "".join("_" if ord(c) < 32 or ord(c) == 127 or c == "\\" else c for c in stem)
    return stem.encode("utf-8", "replace")[:150].decode("utf-8", "ignore").strip() or "scenario"


def _model_parameters(value: Any, where: str) -> dict[str, float]:
    table = _table(value, where)
    return {key: check_model_parameter(key, v, f"{where}.{key}") for key, v in table.items()}


def _check_model(sc: Scenario, parameters: dict[str, float], where: str, base: dict[str, float] | None = None) -> None:
    """The preset with ``parameters`` (over ``base``) must be a physical model (:func:`check_model`)."""
    if parameters:
        check_model(sc.preset if sc.robot is None else sc.robot.geometry, {**(base or {}), **parameters}, where)


def checked_model(sc: Scenario, value: Any, where: str, base: dict[str, float] | None = None) -> dict[str, float]:
    """A model table (FMU parameter names, ``where`` names it) as the scenario checks ``[geometry].parameters``
    and ``[controller].model``: each parameter within its bounds, and the scenario's preset or robot with them
    (over ``base``) a physical model. Returns the parameters as floats."""
    parameters = _model_parameters(value, where)
    _check_model(sc, parameters, where, base)
    return parameters


def _endpoint(text: str, where: str, names: tuple[str, ...] = INSTANCES) -> str:
    """``<instance>.<variable>`` with the instance one of ``names``."""
    instance, sep, variable = text.partition(".")
    if not sep or instance not in names or not variable:
        raise ScenarioError(f"{where}: {shown(text)} is not <instance>.<variable> with instance one of "
                            f"{', '.join(names)}")
    return text


SECTIONS = ("run", "geometry", "robot", "plant", "trajectory", "controller", "limits", "fmus", "noise", "connection",
            "system", "instance", "event", "sensing", "bond")
RUN_KEYS = ("name", "description", "stop_time", "step", "algorithm", "record_every", "seed", "engine", "on_discard",
            "min_step", *COUPLING_RUN_KEYS)


def parse_scenario(data: dict, path: str = "<scenario>", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario given as a dict (as read from TOML); ``path`` names it in error messages."""
    return _parse(data, path, base_dir, lambda key: _where(path, key))


def _parse(data: dict, path: str, base_dir: Path | None, where: Callable[[str], str],
           robot: Robot | None = None) -> Scenario:
    """:func:`parse_scenario`, with ``where(key)`` the prefix of the message about a key (``"<path>: <key>"``);
    ``robot``: the robot file as read already (its path's file is not read again)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{where('(the whole scenario)')}: expected a table of sections, got {type(data).__name__}")
    sc = Scenario(raw=data)
    for key in data:
        if key not in SECTIONS:
            raise ScenarioError(f"{where(key)}: unknown section (allowed: {', '.join(SECTIONS)})")

    run = _table(data.get("run", {}), where("run"))
    _keys(run, RUN_KEYS, where("run"))
    ssp = parse_system(sc, data, base_dir, where)  # the run's defaults from the package
    geo = _table(data.get("geometry", {}), where("geometry"))
    _keys(geo, ("preset", "parameters"), where("geometry"))
    sc.preset = _string(geo.get("preset", sc.preset), where("geometry.preset"), tuple(PRESET_NAMES))
    _robot(sc, _table(data.get("robot", {}), where("robot")), "preset" in geo, base_dir, where, robot)
    loop = INSTANCES + (drivetrain_names(sc.robot.ncables) if sc.robot is not None and sc.robot.elastic else ())
    sc.instances = parse_instances(data, base_dir, INTERFACES, where, loop)
    instances = instance_names(sc.instances, loop) if ssp is None else tuple(c.name for c in ssp.components)
    if "sensing" in data:
        ncables = sc.robot.ncables if sc.robot is not None else 4
        sc.sensing = parse_sensing(data["sensing"], where("sensing"), ncables)
        check_sensing(sc.sensing, ncables,
                      sc.robot is not None and sc.robot.elastic, where("sensing"),
                      sc.robot is not None and sc.robot.elastic and sc.robot.drivetrain.catenary)
        if sc.sensing.enabled:
            if ssp is not None:
                raise ScenarioError(f"{where('sensing')}: an SSP system has its own instances; [sensing] wires the "
                                    "project's robot")
            clash = [n for n in SENSING_INSTANCES if n in instances]
            if clash:
                raise ScenarioError(f"{where('sensing')}: an [[instance]] is already called {clash[0]}")
            instances = instances + SENSING_INSTANCES
    sc.name = _name(run.get("name", _stem(path)), where("run.name"))
    sc.description = _string(run.get("description", ""), where("run.description"))
    sc.stop_time = _number(run.get("stop_time", sc.stop_time), where("run.stop_time"), positive=True,
                           low=MIN_TIME, high=MAX_TIME)
    sc.step = _number(run.get("step", sc.step), where("run.step"), positive=True, low=MIN_TIME, high=MAX_TIME)
    sc.algorithm = _string(run.get("algorithm", sc.algorithm), where("run.algorithm"), ALGORITHMS)
    sc.record_every = _integer(run.get("record_every", 1), where("run.record_every"), 1, MAX_STEPS)
    sc.seed = _integer(run.get("seed", 0), where("run.seed"), 0, MAX_SEED)
    sc.engine = _string(run.get("engine", sc.engine), where("run.engine"), ENGINES)
    check_step(sc.stop_time, sc.step, where("run.step"))
    sc.on_discard = _string(run.get("on_discard", sc.on_discard), where("run.on_discard"), DISCARD_POLICIES)
    if "min_step" in run:
        sc.min_step = _number(run["min_step"], where("run.min_step"), positive=True, low=MIN_TIME)
    check_run_size(sc, where)
    parse_component_steps(sc, run, instances, where)
    parse_extrapolation(sc, run, where)
    parse_real_time(sc, run, where)
    parse_step_control(sc, run, where)
    _limits(sc, _table(data.get("limits", {}), where("limits")), where)

    sc.geometry_parameters = checked_model(sc, geo.get("parameters", {}), where("geometry.parameters"))

    plant = _table(data.get("plant", {}), where("plant"))
    _keys(plant, ("start", "integrator_step", "interface", "integrator", "rtol", "atol"), where("plant"))
    sc.start = pose(plant.get("start", list(sc.start)), where("plant.start"))
    sc.integrator_step = _number(plant.get("integrator_step", sc.integrator_step), where("plant.integrator_step"),
                                 positive=True, low=MIN_TIME, high=MAX_TIME)
    if sc.step / sc.integrator_step > MAX_SUBSTEPS_PER_STEP:
        raise ScenarioError(f"{where('plant.integrator_step')}: {sc.integrator_step:g} s would take more than "
                            f"{MAX_SUBSTEPS_PER_STEP} RK4 steps per exchange step of {sc.step:g} s (allowed: >= "
                            f"{sc.step / MAX_SUBSTEPS_PER_STEP:g} s)")
    if _string(plant.get("interface", "co-simulation"), where("plant.interface"), INTERFACES) == "model-exchange":
        sc.model_exchange = ("plant",)
    sc.me_integrator = _string(plant.get("integrator", sc.me_integrator), where("plant.integrator"), ME_METHODS)
    sc.me_rtol = _number(plant.get("rtol", sc.me_rtol), where("plant.rtol"), low=RTOL_RANGE[0], high=RTOL_RANGE[1])
    sc.me_atol = _number(plant.get("atol", sc.me_atol), where("plant.atol"), low=ATOL_RANGE[0], high=ATOL_RANGE[1])

    traj = _table(data.get("trajectory", {}), where("trajectory"))
    _keys(traj, TRAJECTORY_KEYS, where("trajectory"))
    sc.end = pose(traj.get("end", list(sc.end)), where("trajectory.end"))
    sc.t_start = _number(traj.get("t_start", sc.t_start), where("trajectory.t_start"), nonneg=True, high=MAX_TIME)
    sc.duration = _number(traj.get("duration", sc.duration), where("trajectory.duration"), positive=True, low=MIN_TIME,
                          high=MAX_TIME)
    trajectory_extras(sc, traj, where)

    ctrl = _table(data.get("controller", {}), where("controller"))
    _keys(ctrl, ("poles", "tension_min", "tension_max", "max_condition_number", "model", "law", "identify", "design",
                 "design_step", *RECOVERY_KEYS),
          where("controller"))
    parse_law(sc, ctrl, where)
    sc.poles = _poles(ctrl.get("poles", [-10.0, -10.0]), where("controller.poles"))
    sc.tension_min = _number(ctrl.get("tension_min", sc.tension_min), where("controller.tension_min"), nonneg=True,
                             high=MAX_TENSION)
    sc.tension_max = _number(ctrl.get("tension_max", sc.tension_max), where("controller.tension_max"), positive=True,
                             high=MAX_TENSION)
    if not sc.tension_min < sc.tension_max:
        raise ScenarioError(f"{where('controller.tension_min')}: {sc.tension_min:g} N must be below "
                            f"controller.tension_max = {sc.tension_max:g} N")
    sc.max_condition_number = _number(ctrl.get("max_condition_number", sc.max_condition_number),
                                      where("controller.max_condition_number"), low=1.0, high=MAX_CONDITION)
    sc.controller_model = checked_model(sc, ctrl.get("model", {}), where("controller.model"), sc.geometry_parameters)
    sc.recovery = parse_recovery(ctrl, where, 4 if sc.robot is None else sc.robot.ncables, sc.law)

    fmus = _table(data.get("fmus", {}), where("fmus"))
    _keys(fmus, INSTANCES, where("fmus"))
    for key, value in fmus.items():
        if isinstance(value, dict):
            _keys(value, ("path", "interface"), where(f"fmus.{key}"))
            if "path" not in value:
                raise ScenarioError(f"{where(f'fmus.{key}.path')}: required")
            interface = _string(value.get("interface", "co-simulation"), where(f"fmus.{key}.interface"), INTERFACES)
            if interface == "model-exchange" and key not in sc.model_exchange:
                sc.model_exchange = tuple(i for i in INSTANCES if i in (*sc.model_exchange, key))
            elif interface == "co-simulation" and key in sc.model_exchange:
                raise ScenarioError(f"{where(f'fmus.{key}.interface')}: \"co-simulation\", but plant.interface "
                                    "says \"model-exchange\"")
            value = value["path"]
        fmu = Path(_string(value, where(f"fmus.{key}")))
        if not fmu.is_absolute() and base_dir is not None:
            fmu = base_dir / fmu
        if not fmu.is_file():
            raise ScenarioError(f"{where(f'fmus.{key}')}: FMU file {fmu} does not exist")
        sc.fmus[key] = fmu

    for key, entry in table_entries(data, "noise", ("inputs", "power", "sample_time", "seed"),
                               ("inputs", "power", "sample_time"), where):
        inputs = entry["inputs"]
        inputs = [inputs] if isinstance(inputs, str) else inputs
        if not isinstance(inputs, list) or not inputs:
            raise ScenarioError(f"{where(f'{key}.inputs')}: expected a name or a non-empty list of names")
        names = tuple(_endpoint(_string(v, where(f"{key}.inputs[{j}]")), where(f"{key}.inputs[{j}]"), instances)
                      for j, v in enumerate(inputs))
        sample_time = _number(entry["sample_time"], where(f"{key}.sample_time"), positive=True, high=MAX_TIME)
        check_sample_time(sample_time, sc.step, where(f"{key}.sample_time"))
        seed = entry.get("seed")
        if seed is None and sc.seed + len(sc.noise) > MAX_SEED:
            raise ScenarioError(f"{where(f'{key}.seed')}: the derived seed run.seed + {len(sc.noise)} exceeds "
                                f"{MAX_SEED}; give the entry its own seed")
        power = _number(entry["power"], where(f"{key}.power"), nonneg=True, high=MAX_NOISE_POWER)
        sc.noise.append(NoiseEntry(names, power, sample_time,
                                   None if seed is None else _integer(seed, where(f"{key}.seed"), 0, MAX_SEED)))

    for key, entry in table_entries(data, "connection", ("from", "to", "extrapolation"), ("from", "to"), where):
        _connection(sc, key, entry, instances, where)
    if sc.robot is not None and sc.law != "paper" and sc.robot.ncables != 4:
        raise ScenarioError(f"{where('controller.law')}: \"{sc.law}\" is a law of the paper's 4-cable robot; "
                            f"{sc.robot_file.name} has {sc.robot.ncables} cables (law \"paper\")")
    if "event" in data and ssp is not None:
        raise ScenarioError(f"{where('event')}: events are not supported with [system] ssp")
    parse_events(sc, data, instances, where)
    parse_bonds(sc, data, instances, where)
    sc.model_exchange += tuple(n for e in sc.instances if e.interface == "model-exchange" for n in e.names)
    if sc.model_exchange:
        check_run_size(sc, where)  # again, now that the interfaces are known
    check_room(sc, where)
    return sc


def _connection(sc: Scenario, key: str, entry: dict, names: tuple[str, ...], where: Callable[[str], str]) -> None:
    """One ``[[connection]]`` entry: its endpoints (``{i}`` templates expanded, ``src.*`` to ``dst.*`` a rule)
    appended to ``sc.connections``, its extrapolation to ``sc.connection_extrapolation``."""
    src, dst = (_string(entry[k], where(f"{key}.{k}")) for k in ("from", "to"))
    if (src.endswith(".*")) != (dst.endswith(".*")):
        raise ScenarioError(f"{where(key)}: a rule connects \"<instance>.*\" to \"<instance>.*\" (every output "
                            "named like an input); give both sides as .* or neither")
    ncables = sc.robot.ncables if sc.robot is not None else 4
    pairs = expand_template(src, dst, sc.instances, ncables, where(key))
    for a, b in pairs:
        sc.connections.append((_endpoint(a, where(f"{key}.from"), names), _endpoint(b, where(f"{key}.to"), names)))
    if "extrapolation" in entry:
        if src.endswith(".*"):
            raise ScenarioError(f"{where(f'{key}.extrapolation')}: not on a rule (.*) connection: give run."
                                "extrapolation, or connect the inputs one by one")
        name = extrapolation_name(entry["extrapolation"], where(f"{key}.extrapolation"))
        check_extrapolation(sc, name, where(f"{key}.extrapolation"))
        for _, b in pairs:
            sc.connection_extrapolation[b] = name


def check_run_size(sc: Scenario, where: Callable[[str], str]) -> None:
    """Bounds that keep a run within memory, and a retry policy the engine can honour (``where``: as in
    :func:`_parse`)."""
    n_steps = round(sc.stop_time / sc.step)
    if n_steps > MAX_STEPS:
        raise ScenarioError(f"{where('run.stop_time')}: {n_steps} exchange steps of {sc.step:g} s; at most "
                            f"{MAX_STEPS} are allowed (shorten the run or raise run.step)")
    if n_steps // sc.record_every + 1 > MAX_ROWS:
        raise ScenarioError(f"{where('run.record_every')}: {n_steps // sc.record_every + 1} recorded rows; at most "
                            f"{MAX_ROWS} are allowed (record_every >= {-(-n_steps // (MAX_ROWS - 1))})")
    if sc.min_step is not None and sc.min_step > sc.step:
        raise ScenarioError(f"{where('run.min_step')}: {sc.min_step:g} s must be <= run.step = {sc.step:g} s")
    if sc.model_exchange and sc.engine == "native":
        raise ScenarioError(f"{where('run.engine')}: 'native' cannot run Model Exchange components "
                            f"({', '.join(sc.model_exchange)}, integrated by the master in Python): use \"auto\" or "
                            "\"python\"")
    if sc.on_discard == "retry" and sc.engine == "native":
        raise ScenarioError(f"{where('run.engine')}: 'native' cannot retry a discarded step (on_discard = "
                            "\"retry\" needs engine \"python\" or \"auto\")")


def _limits(sc: Scenario, table: dict, where) -> None:  # noqa: ANN001
    """The [limits] section: run monitors checked on the recorded rows."""
    _keys(table, LIMIT_KEYS, where("limits"))
    if "tilt_max_deg" in table:
        sc.tilt_max_deg = _number(table["tilt_max_deg"], where("limits.tilt_max_deg"), positive=True)
        if sc.tilt_max_deg > 90.0:
            raise ScenarioError(f"{where('limits.tilt_max_deg')}: must be in (0, 90] deg, got {sc.tilt_max_deg:g}")
    sc.room_limit = _boolean(table.get("room", sc.room_limit), where("limits.room"))
    sc.stop_on_singular = _boolean(table.get("stop_on_singular", sc.stop_on_singular), where("limits.stop_on_singular"))
    sc.stop_on_saturation = _boolean(table.get("stop_on_saturation", sc.stop_on_saturation),
                                     where("limits.stop_on_saturation"))


def _robot(sc: Scenario, table: dict, has_preset: bool, base_dir: Path | None, where: Callable[[str], str],
           known: Robot | None = None) -> None:
    """The [robot] section: ``file``, a robot file (relative to the scenario's directory) replacing the preset,
    read once: ``known`` is the robot already read from that file (by the scenario this one is a copy of)."""
    _keys(table, ("file",), where("robot"))
    if "file" not in table:
        return
    if has_preset:
        raise ScenarioError(f"{where('robot.file')}: a scenario names a robot file or a geometry.preset, not both")
    path = Path(_string(table["file"], where("robot.file")))
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if known is not None and known.path is not None and Path(known.path).resolve() == path.resolve():
        robot = known
    else:
        try:
            robot = load_robot(path)
        except ScenarioError as exc:
            raise ScenarioError(f"{where('robot.file')}: {exc}") from None
    sc.robot = robot
    sc.robot_file = path.resolve()
    sc.tension_min, sc.tension_max = robot.geometry.tension_min, robot.geometry.tension_max  # the defaults


def _poles(value: Any, where: str) -> dict[str, tuple[float, float]]:
    outputs = ("x", "y", "z", "gamma")
    if isinstance(value, list):
        pair = pole_pair(value, where)
        return {k: pair for k in outputs}
    table = _table(value, where)
    _keys(table, outputs, where)
    missing = [k for k in outputs if k not in table]
    if missing:
        raise ScenarioError(f"{where}: missing output(s) {', '.join(missing)} (give all of x, y, z, gamma)")
    return {k: pole_pair(table[k], f"{where}.{k}") for k in outputs}


def check_step(stop_time: float, step: float, where: str) -> None:
    """The stop time must be a whole multiple of the exchange step."""
    if whole_multiple(stop_time, step) is None:
        raise ScenarioError(f"{where}: the stop time {stop_time:g} s is not a whole multiple of the step {step:g} s")


def check_sample_time(sample_time: float, step: float, where: str) -> None:
    """A noise sample time must be a whole multiple (>= 1) of the exchange step."""
    if whole_multiple(sample_time, step) is None:
        raise ScenarioError(f"{where}: {sample_time:g} s must be a whole multiple (>= 1) of the exchange step "
                            f"{step:g} s; noise is never resampled silently")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    path = Path(path)
    sc = parse_scenario(read_toml(path, "scenario"), str(path), path.parent)
    sc.source = path
    return sc


def with_overrides(sc: Scenario, step: float | None = None, seed: int | None = None,
                   algorithm: str | None = None, engine: str | None = None,
                   extrapolation: str | None = None, real_time_factor: float | None = None,
                   stop_time: float | None = None, correction: str | None = None) -> Scenario:
    """A copy of the scenario with the command line's overrides of ``[run]`` applied, validated by
    :func:`parse_scenario`'s own checks: a message names the option (``--step``), or the key that conflicts
    with it (``noise[0].sample_time (with --step)``)."""
    import copy

    given = {key: value for key, value in (("step", step), ("seed", seed), ("algorithm", algorithm),
                                           ("engine", engine), ("extrapolation", extrapolation),
                                           ("real_time_factor", real_time_factor), ("stop_time", stop_time),
                                           ("correction", correction))
             if value is not None}
    path = str(sc.source or "<scenario>")
    option = {"real_time_factor": "real-time", "stop_time": "stop-time"}
    options = ", ".join(f"--{option.get(key, key)}" for key in given)

    def where(key: str) -> str:
        if key.startswith("run.") and key[4:] in given:
            return f"{path}: --{option.get(key[4:], key[4:])}"
        return f"{path}: {key} (with {options})" if given else f"{path}: {key}"

    data = scenario_to_dict(sc)
    data["run"].update(given)
    out = _parse(data, path, None, where, sc.robot)
    out.source, out.raw = sc.source, copy.deepcopy(sc.raw)
    return out


def noise_seeds(sc: Scenario, seed: int | None = None) -> list[int]:
    """The seed of each ``[[noise]]`` entry, in order: its own ``seed``, else the run's seed (``seed`` when
    given, as for the scenario with that seed) + its index."""
    run_seed = sc.seed if seed is None else seed
    return [e.seed if e.seed is not None else run_seed + i for i, e in enumerate(sc.noise)]


def scenario_to_dict(sc: Scenario) -> dict:
    """The scenario in the canonical form :func:`parse_scenario` reads back to an equal Scenario."""
    run = {"name": sc.name, "description": sc.description, "stop_time": sc.stop_time, "step": sc.step,
           "algorithm": sc.algorithm, "seed": sc.seed, "engine": sc.engine, **coupling_to_dict(sc)}
    if sc.system_ssp is not None:
        return {"run": run, "system": {"ssp": str(sc.system_ssp)}}
    data: dict[str, Any] = {
        "run": {"name": sc.name, "description": sc.description, "stop_time": sc.stop_time, "step": sc.step,
                "algorithm": sc.algorithm, "record_every": sc.record_every, "seed": sc.seed, "engine": sc.engine,
                "on_discard": sc.on_discard, **({"min_step": sc.min_step} if sc.min_step is not None else {}),
                **coupling_to_dict(sc)},
        "limits": {**({"tilt_max_deg": sc.tilt_max_deg} if sc.tilt_max_deg is not None else {}), "room": sc.room_limit,
                   "stop_on_singular": sc.stop_on_singular, "stop_on_saturation": sc.stop_on_saturation},
        **({"robot": {"file": str(sc.robot_file)}} if sc.robot_file is not None else {}),
        "geometry": {**({"preset": sc.preset} if sc.robot_file is None else {}),
                     "parameters": dict(sc.geometry_parameters)},
        "plant": {"start": list(sc.start), "integrator_step": sc.integrator_step,
                  **({"interface": "model-exchange"} if "plant" in sc.model_exchange else {}),
                  **({"integrator": sc.me_integrator, "rtol": sc.me_rtol, "atol": sc.me_atol}
                     if sc.model_exchange else {})},
        "trajectory": {"end": list(sc.end), "t_start": sc.t_start, "duration": sc.duration, "path": sc.path,
                       **({"via": [list(row) for row in sc.via]} if sc.path == "via" else {}),
                       **({"circle_center": list(sc.circle_center), "circle_axis": list(sc.circle_axis),
                           "circle_turns": sc.circle_turns} if sc.path == "circle" else {}),
                       "shaper_frequency": list(sc.shaper_frequency), "shaper_damping": list(sc.shaper_damping),
                       "shaper_type": list(sc.shaper_type)},
        "controller": {"poles": {k: list(v) for k, v in sc.poles.items()}, "tension_min": sc.tension_min,
                       "tension_max": sc.tension_max, "max_condition_number": sc.max_condition_number,
                       "model": dict(sc.controller_model), **({"law": sc.law} if sc.law != "paper" else {}),
                       **({"design": sc.design} if sc.design != "continuous" else {}),
                       **({"design_step": sc.design_step} if sc.design_step is not None else {}),
                       **({"identify": {k: v for k, v in dataclasses.asdict(sc.identify).items()
                                       if k != "sample_from" or v}} if sc.identify.enabled else {}),
                       **sc.recovery.to_dict()},
        "fmus": {k: {"path": str(v), "interface": "model-exchange"} if k in sc.model_exchange and k != "plant"
                 else str(v) for k, v in sc.fmus.items()},
        "noise": [{"inputs": list(e.inputs), "power": e.power, "sample_time": e.sample_time,
                   **({"seed": e.seed} if e.seed is not None else {})} for e in sc.noise],
        "connection": [{"from": a, "to": b, **({"extrapolation": sc.connection_extrapolation[b]}
                                                if b in sc.connection_extrapolation else {})}
                       for a, b in sc.connections],
    }
    if sc.instances:
        data["instance"] = [_instance_to_dict(e) for e in sc.instances]
    if sc.events:
        data["event"] = [e.to_dict() for e in sc.events]
    if sc.bonds:
        data["bond"] = bonds_to_dict(sc)
    if sc.sensing.enabled:  # absent otherwise: a scenario without sensing has the dict it always had
        data["sensing"] = sensing_to_dict(sc.sensing)
    return data


def _instance_to_dict(entry: InstanceEntry) -> dict[str, Any]:
    """An ``[[instance]]`` entry in the form :func:`parse_instances` reads back to an equal one."""
    out: dict[str, Any] = {"name": entry.name, "count": entry.count, "interface": entry.interface,
                           "parameters": {k: list(v) if entry.count > 1 else v[0] for k, v in entry.parameters.items()}}
    out.update({"kind": entry.kind} if entry.kind is not None else {"fmu": str(entry.fmu)})
    if entry.after is not None:
        out["after"] = entry.after
    return out
