"""Scenario files (TOML): the schema, its validation, and the :class:`Scenario` they become.

This is the only module that reads user files. Every key is checked against :data:`SCHEMA` (type, range,
allowed values); an unknown key, a wrong type or an impossible value raises :class:`ScenarioError` with a
one-line message naming the file and the key, before anything runs.

Sections and keys (units in brackets; defaults in parentheses):

``[run]``: ``name``; ``description``; ``stop_time`` [s] (20); ``step`` [s], the exchange step H (0.001);
``algorithm`` ("gauss-seidel" | "jacobi"); ``record_every`` (1); ``seed`` (0); ``engine``, who executes the
exchange plan ("auto": native when a C compiler is there | "native" | "python"; all give identical results);
``on_discard``, what an fmi2Discard of a doStep does ("stop": the run fails | "retry": every component goes back
to its state saved at the start of the exchange step, which is redone as 2, 4, 8 ... substeps of H / k down to
``min_step`` [s] (H / 16); only the Python engine can do that, so "retry" runs the Python engine).
At most 1e7 exchange steps and 2e6 recorded rows (raise ``record_every`` for long runs).
``[limits]``, monitors checked on the recorded rows (off by default); a violation ends the run as failed at the
first violating row (exit status 4): ``tilt_max_deg`` [deg] (|alpha|, |beta| bound, 0 < .. <= 90);
``room`` (true: the platform's centre of mass must stay inside the room); ``stop_on_singular`` (true: stop when
the controller's decoupling matrix becomes singular); ``stop_on_saturation`` (true: stop when a commanded
tension saturates).
``[geometry]``: ``preset`` ("crossed" | "radial"); ``parameters``, a table of FMU model parameters
(``mass``, ``"anchor[1].x"``, ...) overriding the preset for plant and controller alike.
``[plant]``: ``start`` = [x, y, z, gamma] [m, m, m, rad] ([1, 1, 1, 0]): alpha, beta and the start tensions
come from the static equilibrium there; ``integrator_step`` [s] (0.001).
``[trajectory]``: ``end`` = [x, y, z, gamma] ([2, 2, 1.5, 0]); ``t_start`` [s] (0); ``duration`` [s] (10);
``path`` ("quintic": point to point | "via": through ``via`` = [[x, y, z, gamma, t], ...], 1..8 points passed
at t_start + t, t increasing in (0, duration) | "circle": through the start point about the axis through
``circle_center`` = [x, y] or [x, y, z] along ``circle_axis`` ([0, 0, 1]: a horizontal circle), ``circle_turns``
(1) turns, z (a helix) and gamma moving to end's; end's x, y default to, and must be, the circle's end);
input shaping of the reference against the sway: ``shaper_frequency`` = "auto" or [f1] or
[f1, f2] [Hz] (one per sway mode; 0 or absent: off), ``shaper_damping`` (zeros), ``shaper_type`` "zv" |
"zvd" | "zvdd" (one for all modes, or a list) ("zv").
``[controller]``: ``poles`` [1/s]: two real poles for every output ([-10, -10]), or a table with keys x, y,
z, gamma each [p1, p2]; ``tension_min``, ``tension_max`` [N] (1, 500); ``max_condition_number`` (1e6);
``model``: a table of model parameters for the controller's own copy, where it differs from the plant;
``law`` ("paper": the paper's input-output linearization | "sway-damping": a full-state LQR that also damps
alpha and beta, see :mod:`cdpr_cosim.model.sway_damping`) ("paper").
``[fmus]``: ``plant``, ``controller``, ``trajectory``: paths of FMU files to use instead of the built ones.
``[[noise]]``: ``inputs``: input names ``"plant.tension[1]"``, or a family ``"plant.tension"`` for all of
its elements; ``power`` (the PSD height); ``sample_time`` [s]; ``seed`` (the run's seed + index).
``[[connection]]``: ``from = "instance.output"``, ``to = "instance.input"``, replacing the default wiring
of that input (default: same name, output to input).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cdpr_cosim.model.geometry import FMU_PARAMETER_NAMES, PRESET_NAMES
from cdpr_cosim.model.sway_damping import LAWS
from cdpr_cosim.timegrid import whole_multiple
from cdpr_cosim.validation import ScenarioError, read_toml
from cdpr_cosim.validation import check_keys as _keys
from cdpr_cosim.validation import expect_boolean as _boolean
from cdpr_cosim.validation import expect_integer as _integer
from cdpr_cosim.validation import expect_number as _number
from cdpr_cosim.validation import expect_string as _string
from cdpr_cosim.validation import expect_table as _table
from cdpr_cosim.validation import expect_vector as _vector

ALGORITHMS = ("gauss-seidel", "jacobi")
ENGINES = ("auto", "native", "python")
INSTANCES = ("plant", "controller", "trajectory")
ROOM_MARGIN = 0.0
DISCARD_POLICIES = ("stop", "retry")
LIMIT_KEYS = ("tilt_max_deg", "room", "stop_on_singular", "stop_on_saturation")
MAX_STEPS = 10_000_000
MAX_ROWS = 2_000_000
MAX_SUBSTEPS_PER_STEP = 10_000


@dataclass(frozen=True)
class NoiseEntry:
    inputs: tuple[str, ...]
    power: float
    sample_time: float
    seed: int | None


@dataclass
class Scenario:
    """A validated scenario. ``source`` is the file it came from (None when built in code)."""

    name: str = "scenario"
    description: str = ""
    stop_time: float = 20.0
    step: float = 0.001
    algorithm: str = "gauss-seidel"
    record_every: int = 1
    seed: int = 0
    engine: str = "auto"
    on_discard: str = "stop"
    min_step: float | None = None
    tilt_max_deg: float | None = None
    room_limit: bool = False
    stop_on_singular: bool = False
    stop_on_saturation: bool = False
    preset: str = "crossed"
    geometry_parameters: dict[str, float] = field(default_factory=dict)
    start: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 0.0)
    integrator_step: float = 0.001
    end: tuple[float, float, float, float] = (2.0, 2.0, 1.5, 0.0)
    t_start: float = 0.0
    duration: float = 10.0
    path: str = "quintic"
    via: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    circle_center: tuple[float, ...] = (2.5, 2.5, 1.0)
    circle_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    circle_turns: float = 1.0
    shaper_frequency: tuple[float, ...] = ()
    shaper_damping: tuple[float, ...] = ()
    shaper_type: tuple[str, ...] = ()
    poles: dict[str, tuple[float, float]] = field(
        default_factory=lambda: {k: (-10.0, -10.0) for k in ("x", "y", "z", "gamma")})
    tension_min: float = 1.0
    tension_max: float = 500.0
    max_condition_number: float = 1e6
    controller_model: dict[str, float] = field(default_factory=dict)
    law: str = "paper"
    fmus: dict[str, Path] = field(default_factory=dict)
    noise: list[NoiseEntry] = field(default_factory=list)
    connections: list[tuple[str, str]] = field(default_factory=list)
    source: Path | None = None
    raw: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------- validation

def _where(path: str, key: str) -> str:
    return f"{path}: {key}"


def _model_parameters(value: Any, where: str) -> dict[str, float]:
    table = _table(value, where)
    out = {}
    for key, v in table.items():
        if key not in FMU_PARAMETER_NAMES:
            raise ScenarioError(f"{where}.{key}: unknown model parameter (allowed: {', '.join(FMU_PARAMETER_NAMES)})")
        out[key] = _number(v, f"{where}.{key}")
    if "mass" in out and not out["mass"] > 0:
        raise ScenarioError(f"{where}.mass: must be > 0, got {out['mass']:g}")
    return out


def _check_model(sc: Scenario, parameters: dict[str, float], where: str, base: dict[str, float] | None = None) -> None:
    """The preset with ``parameters`` (over ``base``) must be a physical model: inertia positive definite, g >= 0."""
    import numpy as np

    from cdpr_cosim.model.geometry import preset

    if not parameters:
        return
    try:
        geometry = preset(sc.preset).with_parameters({**(base or {}), **parameters})
    except ValueError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    smallest = float(np.linalg.eigvalsh(geometry.inertia).min())
    if not smallest > 0.0:
        raise ScenarioError(f"{where}.inertia.*: the inertia tensor must be positive definite (smallest eigenvalue "
                            f"{smallest:g} kg m^2)")
    if not geometry.g >= 0.0:
        raise ScenarioError(f"{where}.g: must be >= 0 (gravity acts along -z), got {geometry.g:g}")


def _entries(data: dict, section: str, allowed: tuple[str, ...], required: tuple[str, ...],
             where: Callable[[str], str]) -> Iterator[tuple[str, dict]]:
    """The entries of the array of tables ``[[section]]`` as (``"section[i]"``, table), each checked for
    unknown and missing keys just before it is yielded (so that entry i is reported before entry i + 1)."""
    entries = data.get(section, [])
    if not isinstance(entries, list):
        raise ScenarioError(f"{where(section)}: expected [[{section}]] entries")
    for i, entry in enumerate(entries):
        key = f"{section}[{i}]"
        entry = _table(entry, where(key))
        _keys(entry, allowed, where(key))
        for name in required:
            if name not in entry:
                raise ScenarioError(f"{where(f'{key}.{name}')}: required")
        yield key, entry


def _endpoint(value: Any, where: str) -> str:
    text = _string(value, where)
    instance, sep, variable = text.partition(".")
    if not sep or instance not in INSTANCES or not variable:
        raise ScenarioError(f"{where}: '{text}' is not <instance>.<variable> with instance one of "
                            f"{', '.join(INSTANCES)}")
    return text


SECTIONS = ("run", "geometry", "plant", "trajectory", "controller", "limits", "fmus", "noise", "connection")
RUN_KEYS = ("name", "description", "stop_time", "step", "algorithm", "record_every", "seed", "engine", "on_discard",
            "min_step")


def parse_scenario(data: dict, path: str = "<scenario>", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario given as a dict (as read from TOML); ``path`` names it in error messages."""
    sc = Scenario(raw=data)
    for key in data:
        if key not in SECTIONS:
            raise ScenarioError(f"{path}: {key}: unknown section (allowed: {', '.join(SECTIONS)})")
    where = lambda key: _where(path, key)  # noqa: E731

    run = _table(data.get("run", {}), where("run"))
    _keys(run, RUN_KEYS, where("run"))
    sc.name = _string(run.get("name", Path(path).stem), where("run.name"))
    if not sc.name.strip() or sc.name in (".", "..") or any(c in sc.name for c in "/\\\0"):
        raise ScenarioError(f"{where('run.name')}: '{sc.name}' cannot name a results directory (non-empty, no / or \\)")
    sc.description = _string(run.get("description", ""), where("run.description"))
    sc.stop_time = _number(run.get("stop_time", sc.stop_time), where("run.stop_time"), positive=True)
    sc.step = _number(run.get("step", sc.step), where("run.step"), positive=True)
    sc.algorithm = _string(run.get("algorithm", sc.algorithm), where("run.algorithm"), ALGORITHMS)
    sc.record_every = _integer(run.get("record_every", 1), where("run.record_every"), 1)
    sc.seed = _integer(run.get("seed", 0), where("run.seed"), 0)
    sc.engine = _string(run.get("engine", sc.engine), where("run.engine"), ENGINES)
    check_step(sc.stop_time, sc.step, where("run.step"))
    sc.on_discard = _string(run.get("on_discard", sc.on_discard), where("run.on_discard"), DISCARD_POLICIES)
    if "min_step" in run:
        sc.min_step = _number(run["min_step"], where("run.min_step"), positive=True)
    check_run_size(sc, path)
    _limits(sc, _table(data.get("limits", {}), where("limits")), where)

    geo = _table(data.get("geometry", {}), where("geometry"))
    _keys(geo, ("preset", "parameters"), where("geometry"))
    sc.preset = _string(geo.get("preset", sc.preset), where("geometry.preset"), tuple(PRESET_NAMES))
    sc.geometry_parameters = _model_parameters(geo.get("parameters", {}), where("geometry.parameters"))
    _check_model(sc, sc.geometry_parameters, where("geometry.parameters"))

    plant = _table(data.get("plant", {}), where("plant"))
    _keys(plant, ("start", "integrator_step"), where("plant"))
    sc.start = _vector(plant.get("start", list(sc.start)), where("plant.start"), 4)
    sc.integrator_step = _number(plant.get("integrator_step", sc.integrator_step), where("plant.integrator_step"),
                                 positive=True)
    if sc.step / sc.integrator_step > MAX_SUBSTEPS_PER_STEP:
        raise ScenarioError(f"{where('plant.integrator_step')}: {sc.integrator_step:g} s would take more than "
                            f"{MAX_SUBSTEPS_PER_STEP} RK4 steps per exchange step of {sc.step:g} s (allowed: >= "
                            f"{sc.step / MAX_SUBSTEPS_PER_STEP:g} s)")

    traj = _table(data.get("trajectory", {}), where("trajectory"))
    _keys(traj, TRAJECTORY_KEYS, where("trajectory"))
    sc.end = _vector(traj.get("end", list(sc.end)), where("trajectory.end"), 4)
    sc.t_start = _number(traj.get("t_start", sc.t_start), where("trajectory.t_start"), nonneg=True)
    sc.duration = _number(traj.get("duration", sc.duration), where("trajectory.duration"), positive=True)
    _trajectory_extras(sc, traj, where)

    ctrl = _table(data.get("controller", {}), where("controller"))
    _keys(ctrl, ("poles", "tension_min", "tension_max", "max_condition_number", "model", "law"), where("controller"))
    sc.law = _string(ctrl.get("law", sc.law), where("controller.law"), LAWS)
    sc.poles = _poles(ctrl.get("poles", [-10.0, -10.0]), where("controller.poles"))
    sc.tension_min = _number(ctrl.get("tension_min", sc.tension_min), where("controller.tension_min"), nonneg=True)
    sc.tension_max = _number(ctrl.get("tension_max", sc.tension_max), where("controller.tension_max"), positive=True)
    if not sc.tension_min < sc.tension_max:
        raise ScenarioError(f"{where('controller.tension_min')}: {sc.tension_min:g} N must be below "
                            f"controller.tension_max = {sc.tension_max:g} N")
    sc.max_condition_number = _number(ctrl.get("max_condition_number", sc.max_condition_number),
                                      where("controller.max_condition_number"), positive=True)
    if sc.max_condition_number < 1:
        raise ScenarioError(f"{where('controller.max_condition_number')}: must be >= 1")
    sc.controller_model = _model_parameters(ctrl.get("model", {}), where("controller.model"))
    _check_model(sc, sc.controller_model, where("controller.model"), sc.geometry_parameters)

    fmus = _table(data.get("fmus", {}), where("fmus"))
    _keys(fmus, INSTANCES, where("fmus"))
    for key, value in fmus.items():
        fmu = Path(_string(value, where(f"fmus.{key}")))
        if not fmu.is_absolute() and base_dir is not None:
            fmu = base_dir / fmu
        if not fmu.is_file():
            raise ScenarioError(f"{where(f'fmus.{key}')}: FMU file {fmu} does not exist")
        sc.fmus[key] = fmu

    for key, entry in _entries(data, "noise", ("inputs", "power", "sample_time", "seed"),
                               ("inputs", "power", "sample_time"), where):
        inputs = entry["inputs"]
        inputs = [inputs] if isinstance(inputs, str) else inputs
        if not isinstance(inputs, list) or not inputs:
            raise ScenarioError(f"{where(f'{key}.inputs')}: expected a name or a non-empty list of names")
        names = tuple(_endpoint(v, where(f"{key}.inputs[{j}]")) for j, v in enumerate(inputs))
        sample_time = _number(entry["sample_time"], where(f"{key}.sample_time"), positive=True)
        check_sample_time(sample_time, sc.step, where(f"{key}.sample_time"))
        seed = entry.get("seed")
        sc.noise.append(NoiseEntry(names, _number(entry["power"], where(f"{key}.power"), nonneg=True), sample_time,
                                   None if seed is None else _integer(seed, where(f"{key}.seed"), 0)))

    for key, entry in _entries(data, "connection", ("from", "to"), ("from", "to"), where):
        sc.connections.append((_endpoint(entry["from"], where(f"{key}.from")),
                               _endpoint(entry["to"], where(f"{key}.to"))))
    _check_room(sc, path)
    return sc


def check_run_size(sc: Scenario, path: str) -> None:
    """Bounds that keep a run within memory, and a retry policy the engine can honour."""
    n_steps = round(sc.stop_time / sc.step)
    if n_steps > MAX_STEPS:
        raise ScenarioError(f"{path}: run.stop_time: {n_steps} exchange steps of {sc.step:g} s; at most {MAX_STEPS} "
                            "are allowed (shorten the run or raise run.step)")
    if n_steps // sc.record_every + 1 > MAX_ROWS:
        raise ScenarioError(f"{path}: run.record_every: {n_steps // sc.record_every + 1} recorded rows; at most "
                            f"{MAX_ROWS} are allowed (record_every >= {-(-n_steps // (MAX_ROWS - 1))})")
    if sc.min_step is not None and sc.min_step > sc.step:
        raise ScenarioError(f"{path}: run.min_step: {sc.min_step:g} s must be <= run.step = {sc.step:g} s")
    if sc.on_discard == "retry" and sc.engine == "native":
        raise ScenarioError(f"{path}: run.engine: 'native' cannot retry a discarded step (on_discard = \"retry\" "
                            "needs engine \"python\" or \"auto\")")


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


TRAJECTORY_KEYS = ("end", "t_start", "duration", "path", "via", "circle_center", "circle_axis", "circle_turns",
                   "shaper_frequency", "shaper_damping", "shaper_type")
PATH_KINDS = ("quintic", "via", "circle")
SHAPER_TYPES = {"zv": 1, "zvd": 2, "zvdd": 3}
MAX_VIA = 8


def circle_points(start: tuple[float, ...], center: tuple[float, ...], axis: tuple[float, ...], turns: float,
                  n: int = 72) -> list[tuple[float, float, float]]:
    """Points (x, y, z) [m] of the circle path (without the helix's z motion): n around the full circle, then
    the end point after ``turns`` turns (the last entry)."""
    from cdpr_cosim.model.closed_loop import circle_frame

    c, u, v, rad = circle_frame(start, center, axis)
    angles = [2.0 * math.pi * k / n for k in range(n)] + [2.0 * math.pi * turns]
    return [tuple(float(q) for q in c + rad * (math.cos(a) * u + math.sin(a) * v)) for a in angles]


def _trajectory_extras(sc: Scenario, traj: dict, where) -> None:  # noqa: ANN001
    """The [trajectory] keys beyond the paper's move: path kinds and input shaping."""
    sc.path = _string(traj.get("path", "quintic"), where("trajectory.path"), PATH_KINDS)
    for key, kind in (("via", "via"), ("circle_center", "circle"), ("circle_turns", "circle"),
                      ("circle_axis", "circle")):
        if key in traj and sc.path != kind:
            raise ScenarioError(f"{where(f'trajectory.{key}')}: only used with path = \"{kind}\" (path is "
                                f"\"{sc.path}\")")
    if sc.path == "via":
        rows = traj.get("via")
        if not isinstance(rows, list) or not 1 <= len(rows) <= MAX_VIA:
            raise ScenarioError(f"{where('trajectory.via')}: path = \"via\" needs a list of 1..{MAX_VIA} via points "
                                "[x, y, z, gamma, t]")
        sc.via = [_vector(row, where(f"trajectory.via[{i}]"), 5) for i, row in enumerate(rows)]  # type: ignore[misc]
        previous = 0.0
        for i, row in enumerate(sc.via):
            if not previous < row[4] < sc.duration:
                raise ScenarioError(f"{where(f'trajectory.via[{i}]')}: time t = {row[4]:g} s must be > {previous:g} s "
                                    f"and < trajectory.duration = {sc.duration:g} s")
            previous = row[4]
    if sc.path == "circle":
        center = traj.get("circle_center", [*sc.circle_center, sc.start[2]])
        if isinstance(center, list) and len(center) == 2:
            center = [*center, sc.start[2]]
        sc.circle_center = _vector(center, where("trajectory.circle_center"), 3)  # type: ignore[assignment]
        sc.circle_axis = _vector(traj.get("circle_axis", [0.0, 0.0, 1.0]), where("trajectory.circle_axis"), 3)
        sc.circle_turns = _number(traj.get("circle_turns", 1.0), where("trajectory.circle_turns"))
        if sc.circle_turns == 0.0:
            raise ScenarioError(f"{where('trajectory.circle_turns')}: must not be 0")
        try:
            *_, (ex, ey, _ez) = circle_points(sc.start, sc.circle_center, sc.circle_axis, sc.circle_turns)
        except ValueError as exc:
            raise ScenarioError(f"{where('trajectory.circle_center')}: {exc}") from None
        if "end" not in traj:
            sc.end = (ex, ey, sc.start[2], sc.start[3])
        elif math.hypot(sc.end[0] - ex, sc.end[1] - ey) > 1e-6:
            raise ScenarioError(f"{where('trajectory.end')}: the circle ends at x, y = {ex:.9g}, {ey:.9g} m, not at "
                                f"{sc.end[0]:g}, {sc.end[1]:g} m (give only z and gamma's end, or omit end)")
    freqs = traj.get("shaper_frequency", [])
    if freqs == "auto":
        freqs = _sway_frequencies(sc, where("trajectory.shaper_frequency"))
    if not isinstance(freqs, list) or len(freqs) > 2:
        raise ScenarioError(f"{where('trajectory.shaper_frequency')}: expected \"auto\" or a list of 1 or 2 "
                            "frequencies [Hz]")
    sc.shaper_frequency = tuple(_number(f, where(f"trajectory.shaper_frequency[{i}]"), nonneg=True)
                                for i, f in enumerate(freqs))
    n = len(sc.shaper_frequency)
    damp = traj.get("shaper_damping", [0.0] * n)
    if not isinstance(damp, list) or len(damp) != n:
        raise ScenarioError(f"{where('trajectory.shaper_damping')}: expected {n} damping ratio(s), one per "
                            "shaper_frequency")
    sc.shaper_damping = tuple(_number(z, where(f"trajectory.shaper_damping[{i}]"), nonneg=True)
                              for i, z in enumerate(damp))
    for i, z in enumerate(sc.shaper_damping):
        if not z < 1.0:
            raise ScenarioError(f"{where(f'trajectory.shaper_damping[{i}]')}: must be < 1, got {z:g}")
    kinds = traj.get("shaper_type", "zv")
    kinds = [kinds] * n if isinstance(kinds, str) else kinds
    if not isinstance(kinds, list) or len(kinds) != n:
        raise ScenarioError(f"{where('trajectory.shaper_type')}: expected one type, or one per shaper_frequency")
    sc.shaper_type = tuple(_string(k, where(f"trajectory.shaper_type[{i}]"), tuple(SHAPER_TYPES))
                           for i, k in enumerate(kinds))


def _sway_frequencies(sc: Scenario, where: str) -> list[float]:
    """``shaper_frequency = "auto"``: the two sway frequencies [Hz] of the zero dynamics at the end point
    (plant geometry), rounded to 1e-4 Hz."""
    from cdpr_cosim.analysis.zero_dynamics import zero_dynamics
    from cdpr_cosim.model.geometry import preset

    geometry = preset(sc.preset)
    if sc.geometry_parameters:
        geometry = geometry.with_parameters(sc.geometry_parameters)
    try:
        zd = zero_dynamics(geometry, *sc.end)
    except ValueError as exc:
        raise ScenarioError(f"{where}: \"auto\" needs the sway modes at trajectory.end: {exc}") from None
    return [round(float(f), 4) for f in zd.frequencies_hz]


def _poles(value: Any, where: str) -> dict[str, tuple[float, float]]:
    outputs = ("x", "y", "z", "gamma")
    if isinstance(value, list):
        pair = _vector(value, where, 2)
        return {k: pair for k in outputs}
    table = _table(value, where)
    _keys(table, outputs, where)
    missing = [k for k in outputs if k not in table]
    if missing:
        raise ScenarioError(f"{where}: missing output(s) {', '.join(missing)} (give all of x, y, z, gamma)")
    return {k: _vector(table[k], f"{where}.{k}", 2) for k in outputs}


def check_step(stop_time: float, step: float, where: str) -> None:
    """The stop time must be a whole multiple of the exchange step."""
    if whole_multiple(stop_time, step) is None:
        raise ScenarioError(f"{where}: the stop time {stop_time:g} s is not a whole multiple of the step {step:g} s")


def check_sample_time(sample_time: float, step: float, where: str) -> None:
    """A noise sample time must be a whole multiple (>= 1) of the exchange step."""
    if whole_multiple(sample_time, step) is None:
        raise ScenarioError(f"{where}: {sample_time:g} s must be a whole multiple (>= 1) of the exchange step "
                            f"{step:g} s; noise is never resampled silently")


def _check_room(sc: Scenario, path: str) -> None:
    from cdpr_cosim.model.geometry import preset

    room = preset(sc.preset).room
    points = [("plant.start", sc.start), ("trajectory.end", sc.end)]
    points += [(f"trajectory.via[{i}]", row) for i, row in enumerate(sc.via)]
    if sc.path == "circle":
        points += [("trajectory.circle_center (a point of the circle)", p)
                   for p in circle_points(sc.start, sc.circle_center, sc.circle_axis, sc.circle_turns)]
    for key, point in points:
        for axis, value, size in zip("xyz", point[:3], room, strict=True):
            if not (0.0 < value < size):
                raise ScenarioError(f"{path}: {key}: {axis} = {value:g} m is outside the room (0..{size:g} m)")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    path = Path(path)
    sc = parse_scenario(read_toml(path, "scenario"), str(path), path.parent)
    sc.source = path
    return sc


def with_overrides(sc: Scenario, step: float | None = None, seed: int | None = None,
                   algorithm: str | None = None, engine: str | None = None) -> Scenario:
    """A copy of the scenario with the command line's overrides applied (and validated)."""
    import copy

    out = copy.deepcopy(sc)
    where = str(sc.source or "<scenario>")
    if step is not None:
        out.step = _number(step, f"{where}: --step", positive=True)
        check_step(out.stop_time, out.step, f"{where}: --step")
        for i, entry in enumerate(out.noise):
            check_sample_time(entry.sample_time, out.step, f"{where}: noise[{i}].sample_time (with --step)")
        if out.step / out.integrator_step > MAX_SUBSTEPS_PER_STEP:
            raise ScenarioError(f"{where}: --step: {out.step:g} s is more than {MAX_SUBSTEPS_PER_STEP} RK4 steps of "
                                f"plant.integrator_step = {out.integrator_step:g} s")
    if seed is not None:
        out.seed = _integer(seed, f"{where}: --seed", 0)
    if algorithm is not None:
        out.algorithm = _string(algorithm, f"{where}: --algorithm", ALGORITHMS)
    if engine is not None:
        out.engine = _string(engine, f"{where}: --engine", ENGINES)
    check_run_size(out, f"{where}: (with the command line's overrides)")
    return out


def scenario_to_dict(sc: Scenario) -> dict:
    """The scenario in the canonical form :func:`parse_scenario` reads back to an equal Scenario."""
    data: dict[str, Any] = {
        "run": {"name": sc.name, "description": sc.description, "stop_time": sc.stop_time, "step": sc.step,
                "algorithm": sc.algorithm, "record_every": sc.record_every, "seed": sc.seed, "engine": sc.engine,
                "on_discard": sc.on_discard, **({"min_step": sc.min_step} if sc.min_step is not None else {})},
        "limits": {**({"tilt_max_deg": sc.tilt_max_deg} if sc.tilt_max_deg is not None else {}), "room": sc.room_limit,
                   "stop_on_singular": sc.stop_on_singular, "stop_on_saturation": sc.stop_on_saturation},
        "geometry": {"preset": sc.preset, "parameters": dict(sc.geometry_parameters)},
        "plant": {"start": list(sc.start), "integrator_step": sc.integrator_step},
        "trajectory": {"end": list(sc.end), "t_start": sc.t_start, "duration": sc.duration, "path": sc.path,
                       **({"via": [list(row) for row in sc.via]} if sc.path == "via" else {}),
                       **({"circle_center": list(sc.circle_center), "circle_axis": list(sc.circle_axis),
                           "circle_turns": sc.circle_turns} if sc.path == "circle" else {}),
                       "shaper_frequency": list(sc.shaper_frequency), "shaper_damping": list(sc.shaper_damping),
                       "shaper_type": list(sc.shaper_type)},
        "controller": {"poles": {k: list(v) for k, v in sc.poles.items()}, "tension_min": sc.tension_min,
                       "tension_max": sc.tension_max, "max_condition_number": sc.max_condition_number,
                       "model": dict(sc.controller_model), **({"law": sc.law} if sc.law != "paper" else {})},
        "fmus": {k: str(v) for k, v in sc.fmus.items()},
        "noise": [{"inputs": list(e.inputs), "power": e.power, "sample_time": e.sample_time,
                   **({"seed": e.seed} if e.seed is not None else {})} for e in sc.noise],
        "connection": [{"from": a, "to": b} for a, b in sc.connections],
    }
    return data
