"""Robot files (TOML, ``robots/*.toml``): any cable robot with 3 to 12 cables as data (docs/robots.md).

A robot file gives the cables (anchor point in the base frame, attachment point on the platform, tension
limits), the moving bodies (platform and payloads: mass, centre of mass, inertia), gravity, the room (the
workspace box) and optional named set points. :func:`load_robot` checks every key (an unknown key, a wrong
shape, a non-finite number, fewer than 3 or more than 12 cables, a singular inertia, a cable of zero length
at a set point: one-line :class:`RobotError` naming the file and the key) and derives the
:class:`~cdpr_cosim.model.geometry.Geometry` the models use: the combined centre of mass (CoM) of the bodies
and their inertia about it, exactly as :func:`~cdpr_cosim.model.geometry.build_geometry` derives the paper's
plate-and-payload (so ``robots/paper_crossed.toml`` gives the ``crossed`` preset bit for bit).

Units: SI throughout (m, kg, kg m^2, N, m/s^2), angles of set points in rad, ``tilt_max_deg`` in degrees.
Frames: the base frame has z up, gravity along -z; the platform frame is the frame the file states the
attachment points and bodies in (its origin is any point of the platform; axes parallel to the base frame at
zero Euler angles). The model's body frame is the platform frame moved to the combined CoM.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_cosim.model.equilibrium_n import setpoint_indices
from cdpr_cosim.model.geometry import MAX_CABLES, MIN_CABLES, Geometry
from cdpr_cosim.scenario.bounds import MASS_RANGE, MAX_GRAVITY, MAX_INERTIA, MAX_LENGTH, MAX_TENSION, parameter_bounds
from cdpr_cosim.scenario.bounds import MIN_INERTIA_EIGENVALUE as _MIN_EIG
from cdpr_cosim.scenario.drivetrain import CABLE_OVERRIDES, DRIVETRAIN_KEYS, Drivetrain, parse_drivetrain
from cdpr_cosim.scenario.validation import (
    ScenarioError,
    expect_number,
    expect_string,
    expect_table,
    read_toml,
    table_entries,
)
from cdpr_cosim.scenario.validation import expect_vector as _vector

__all__ = ["LIBRARY", "MIN_CABLE_LENGTH", "SETPOINT_COORDINATES", "Body", "Robot", "RobotError", "base_geometry",
           "four_cable_geometry", "library_robots", "load_robot", "parse_robot", "setpoint_pose"]

#: the project's robot library: robots/ beside the package in a checkout, or installed as package data
LIBRARY = next((d for d in (Path(__file__).resolve().parents[2] / "robots",
                            Path(__file__).resolve().parents[1] / "robot_library") if d.is_dir()),
               Path(__file__).resolve().parents[2] / "robots")
#: a cable shorter than this at a set point is refused [m]
MIN_CABLE_LENGTH = 1e-6
TOP_KEYS = ("name", "description", "source", "gravity", "room", "tilt_max_deg", "tension_min", "tension_max",
            "cable", "body", "setpoints", *DRIVETRAIN_KEYS)
CABLE_KEYS = ("anchor", "attach", "tension_min", "tension_max", *CABLE_OVERRIDES)
BODY_KEYS = ("name", "mass", "com", "inertia")
_INERTIA = (("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2))


_POSE = ("x", "y", "z", "alpha", "beta", "gamma")


def _coordinates(n: int) -> tuple[str, ...]:
    """The pose coordinates a set point of an n-cable robot gives (as many as it has cables, at most 6)."""
    return tuple(_POSE[k] for k in setpoint_indices(n))


#: the coordinates of a set point by number of cables: 3: x, y, z; 4: x, y, z, gamma (the paper's outputs);
#: 5: x, y, z, beta, gamma; 6 and more: the full pose x, y, z, alpha, beta, gamma [m, rad]
SETPOINT_COORDINATES = {n: _coordinates(n) for n in range(MIN_CABLES, MAX_CABLES + 1)}


class RobotError(ScenarioError):
    """A robot file is invalid (or cannot be used as asked); the message is one line naming the file and key."""


@dataclass(frozen=True)
class Body:
    """One rigid body of the moving platform: ``mass`` [kg], ``com`` (3,) its centre of mass in the platform
    frame [m], ``inertia`` (3, 3) about its own CoM, platform-frame axes [kg m^2] (zero for a point mass)."""

    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True, eq=False)
class Robot:
    """A validated robot file.

    Attributes:
        name, description, source: from the file (``source``: the publication the dimensions come from).
        path: the file (None when parsed from a dict).
        geometry: the model: anchors, attachment points relative to the combined CoM, total mass, inertia
            about the combined CoM, gravity, room, tilt limit, and the tension limits every cable satisfies
            (the largest of the minima, the smallest of the maxima).
        tension_min, tension_max: (n,) each cable's own limits [N].
        bodies: the bodies the geometry was derived from.
        setpoints: name -> coordinates (:data:`SETPOINT_COORDINATES` of n) [m, rad], in file order.
        drivetrain: the cables' model, winches and drives (:mod:`cdpr_cosim.scenario.drivetrain`; rigid cables
            without them by default).
        sha256: the SHA-256 of the file's bytes as they were read ("" when parsed from a dict): what every
            journal and record names the robot by, not its path.
    """

    name: str
    description: str
    source: str
    path: Path | None
    geometry: Geometry
    tension_min: np.ndarray
    tension_max: np.ndarray
    bodies: tuple[Body, ...]
    setpoints: dict[str, tuple[float, ...]]
    drivetrain: Drivetrain | None = None
    sha256: str = ""

    @property
    def elastic(self) -> bool:
        """Are the cables elastic (driven by winches through drives), not the paper's ideal tension sources?"""
        return self.drivetrain is not None and self.drivetrain.elastic

    @property
    def ncables(self) -> int:
        """The number of cables n."""
        return self.geometry.ncables

    @property
    def coordinates(self) -> tuple[str, ...]:
        """The names of a set point's coordinates."""
        return SETPOINT_COORDINATES[self.ncables]


def _reraise(exc: ScenarioError) -> RobotError:
    return exc if isinstance(exc, RobotError) else RobotError(str(exc))


def _inertia(value: Any, where: str) -> np.ndarray:
    """[xx, yy, zz, xy, xz, yz] (tensor components: xy is the matrix element [0, 1], not its negative product
    of inertia) or a symmetric 3 x 3 list of rows [kg m^2], positive semi-definite."""
    if isinstance(value, list) and len(value) == 3 and all(isinstance(r, list) for r in value):
        rows = [_vector(r, f"{where}[{i}]", 3, low=-MAX_INERTIA, high=MAX_INERTIA) for i, r in enumerate(value)]
        out = np.array(rows)
        if not np.array_equal(out, out.T):
            raise RobotError(f"{where}: the inertia tensor must be symmetric")
    elif isinstance(value, list) and len(value) == 6:
        comps = _vector(value, where, 6, low=-MAX_INERTIA, high=MAX_INERTIA)
        out = np.zeros((3, 3))
        for v, (_, r, c) in zip(comps, _INERTIA, strict=True):
            out[r, c] = out[c, r] = v
    else:
        raise RobotError(f"{where}: expected [xx, yy, zz, xy, xz, yz] or a 3 x 3 list of rows [kg m^2]")
    smallest = float(np.linalg.eigvalsh(out).min())
    if smallest < -1e-12 * max(1.0, float(np.abs(out).max())):
        raise RobotError(f"{where}: the inertia tensor must be positive semi-definite (smallest eigenvalue "
                         f"{smallest:g} kg m^2)")
    return out


def _combine(bodies: list[Body], where: str) -> tuple[float, np.ndarray, np.ndarray]:
    """Total mass m [kg], combined CoM (3,) [m, platform frame] and inertia about it (3, 3) [kg m^2]: the
    operations of build_geometry in the same order (sum of m_i r_i over m; own inertias plus the parallel-axis
    terms m_i (|r_i|^2 I - r_i r_i^T), r_i the body's offset from the combined CoM)."""
    m = bodies[0].mass
    for body in bodies[1:]:
        m = m + body.mass
    if not m >= MASS_RANGE[0]:
        raise RobotError(f"{where}: the total mass {m:g} kg must be >= {MASS_RANGE[0]:g} kg")
    acc = bodies[0].mass * np.array(bodies[0].com)
    for body in bodies[1:]:
        acc = acc + body.mass * np.array(body.com)
    com = acc / m
    inertia = np.array(bodies[0].inertia)
    for k, body in enumerate(bodies):
        ri = np.array(body.com) - com
        if k > 0:
            inertia = inertia + np.array(body.inertia)
        inertia = inertia + body.mass * (float(ri @ ri) * np.eye(3) - np.outer(ri, ri))
    smallest = float(np.linalg.eigvalsh(inertia).min())
    if not smallest >= _MIN_EIG:
        raise RobotError(f"{where}: the combined inertia about the combined centre of mass is singular or not "
                         f"positive definite (smallest eigenvalue {smallest:g} kg m^2; at least {_MIN_EIG:g} needed)")
    return m, com, inertia


def _check_derived(geometry: Geometry, where: str) -> None:
    """The model parameters a robot file gives by combining its bodies (total mass, inertia about the combined
    CoM, attachment points relative to it) within the bounds the same parameters have anywhere else
    (:func:`~cdpr_cosim.scenario.bounds.parameter_bounds`: a scenario's [controller.model], export --param)."""
    for name, value in geometry.fmu_parameters().items():
        low, high = parameter_bounds(name)
        if not low <= value <= high:
            raise RobotError(f"{where}: the combined bodies give {name} = {value:g}, outside [{low:g}, {high:g}] "
                             "(the bounds of that parameter wherever it is given)")


def setpoint_pose(robot: Robot, values: tuple[float, ...]) -> np.ndarray:
    """The pose X (6,) [m, rad] of set point coordinates ``values`` (the angles a set point leaves free: 0)."""
    X = np.zeros(6)
    X[list(setpoint_indices(robot.ncables))] = values
    return X


def parse_robot(data: dict, path: str = "<robot>") -> Robot:
    """Validate a robot given as a dict (as read from TOML); ``path`` names it in error messages."""
    try:
        return _parse(data, path)
    except ScenarioError as exc:
        raise _reraise(exc) from None


def _parse(data: dict, path: str) -> Robot:
    def where(key: str) -> str:
        return f"{path}: {key}"

    if not isinstance(data, dict):
        raise RobotError(f"{path}: expected a table of keys")
    for key in data:
        if key not in TOP_KEYS:
            raise RobotError(f"{where(key)}: unknown key (allowed: {', '.join(TOP_KEYS)})")
    name = expect_string(data.get("name", Path(path).stem), where("name"))
    description = expect_string(data.get("description", ""), where("description"))
    source = expect_string(data.get("source", ""), where("source"))
    g = expect_number(data.get("gravity", 9.81), where("gravity"), nonneg=True, high=MAX_GRAVITY)
    room = _vector(data.get("room", [5.0, 5.0, 3.0]), where("room"), 3, low=0.0, high=MAX_LENGTH)
    if min(room) <= 0.0:
        raise RobotError(f"{where('room')}: every side of the room must be > 0 m, got {list(room)}")
    tilt = expect_number(data.get("tilt_max_deg", 30.0), where("tilt_max_deg"), positive=True, high=90.0)
    t_min = expect_number(data.get("tension_min", 1.0), where("tension_min"), nonneg=True, high=MAX_TENSION)
    t_max = expect_number(data.get("tension_max", 500.0), where("tension_max"), positive=True, high=MAX_TENSION)

    cables = data.get("cable")
    if not isinstance(cables, list) or not all(isinstance(c, dict) for c in cables):
        raise RobotError(f"{where('cable')}: expected [[cable]] entries (at least {MIN_CABLES})")
    if not MIN_CABLES <= len(cables) <= MAX_CABLES:
        raise RobotError(f"{where('cable')}: {len(cables)} cables; a robot has {MIN_CABLES} to {MAX_CABLES}")
    anchors, attach, lows, highs = [], [], [], []
    for key, cable in table_entries(data, "cable", CABLE_KEYS, ("anchor", "attach"), where, 1, RobotError):
        anchors.append(_vector(cable["anchor"], where(f"{key}.anchor"), 3, low=-MAX_LENGTH, high=MAX_LENGTH))
        attach.append(_vector(cable["attach"], where(f"{key}.attach"), 3, low=-MAX_LENGTH, high=MAX_LENGTH))
        lo = expect_number(cable.get("tension_min", t_min), where(f"{key}.tension_min"), nonneg=True,
                           high=MAX_TENSION)
        hi = expect_number(cable.get("tension_max", t_max), where(f"{key}.tension_max"), positive=True,
                           high=MAX_TENSION)
        if not lo < hi:
            raise RobotError(f"{where(f'{key}.tension_min')}: {lo:g} N must be below tension_max = {hi:g} N")
        lows.append(lo)
        highs.append(hi)

    entries = data.get("body")
    if not isinstance(entries, list) or not entries or not all(isinstance(b, dict) for b in entries):
        raise RobotError(f"{where('body')}: expected [[body]] entries (at least one: the platform)")
    bodies = []
    for i, (key, entry) in enumerate(table_entries(data, "body", BODY_KEYS, ("mass", "com"), where, 1, RobotError),
                                     start=1):
        mass = expect_number(entry["mass"], where(f"{key}.mass"), nonneg=True, high=MASS_RANGE[1])
        com = _vector(entry["com"], where(f"{key}.com"), 3, low=-MAX_LENGTH, high=MAX_LENGTH)
        inertia = _inertia(entry.get("inertia", [0.0] * 6), where(f"{key}.inertia"))
        bodies.append(Body(expect_string(entry.get("name", f"body {i}"), where(f"{key}.name")), mass,
                           com, tuple(tuple(float(v) for v in row) for row in inertia)))  # type: ignore[arg-type]
    m, com, inertia = _combine(bodies, where("body"))

    geometry = Geometry(name=name, anchors=np.array(anchors), attach=np.array(attach) - com, mass=m,
                        inertia=inertia, g=g, tension_min=max(lows), tension_max=min(highs),
                        tilt_max=math.radians(tilt), room=np.array(room))
    _check_derived(geometry, where("body"))
    if not geometry.tension_min < geometry.tension_max:
        raise RobotError(f"{where('cable')}: no tension lies within every cable's limits (largest minimum "
                         f"{geometry.tension_min:g} N, smallest maximum {geometry.tension_max:g} N)")
    drivetrain = parse_drivetrain(data, cables, where)
    robot = Robot(name, description, source, None, geometry, np.array(lows), np.array(highs), tuple(bodies), {},
                  drivetrain)
    table = expect_table(data.get("setpoints", {}), where("setpoints"))
    coords = robot.coordinates
    for key, value in table.items():
        point = _vector(value, where(f"setpoints.{key}"), len(coords), low=-MAX_LENGTH, high=MAX_LENGTH)
        _check_setpoint(robot, point, where(f"setpoints.{key}"))
        robot.setpoints[key] = point
    return robot


def _check_setpoint(robot: Robot, point: tuple[float, ...], where: str) -> None:
    """Inside the room, angles within one turn, no cable of (nearly) zero length there."""
    from cdpr_cosim.model.dynamics import cable_lengths

    for axis, value, size in zip("xyz", point[:3], robot.geometry.room, strict=True):
        if not 0.0 < value < size:
            raise RobotError(f"{where}: {axis} = {value:g} m is outside the room (0..{size:g} m)")
    for name, value in zip(robot.coordinates[3:], point[3:], strict=True):
        if abs(value) > 2.0 * math.pi:
            raise RobotError(f"{where}: {name} = {value:g} rad is more than one turn")
    lengths = cable_lengths(robot.geometry, setpoint_pose(robot, point))
    short = int(np.argmin(lengths))
    if not lengths[short] > MIN_CABLE_LENGTH:
        raise RobotError(f"{where}: cable[{short + 1}] has zero length there (anchor on the attachment point)")


#: robots read in this process, by (resolved path, file bytes)
_LOADED: dict[tuple[str, bytes], Robot] = {}


def load_robot(path: str | Path) -> Robot:
    """Read and validate a robot file (cached per process by path and content)."""
    path = Path(path)
    data = read_toml(path, "robot", RobotError)
    try:
        key = (str(path.resolve()), path.read_bytes())
    except OSError as exc:
        raise RobotError(f"{path}: cannot read the robot file ({exc.strerror or exc})") from None
    robot = _LOADED.get(key)
    if robot is None:
        parsed = parse_robot(data, str(path))
        robot = Robot(parsed.name, parsed.description, parsed.source, path, parsed.geometry, parsed.tension_min,
                      parsed.tension_max, parsed.bodies, parsed.setpoints, parsed.drivetrain,
                      hashlib.sha256(key[1]).hexdigest())
        for arr in (robot.tension_min, robot.tension_max):
            arr.setflags(write=False)
        _LOADED[key] = robot
    return robot


def base_geometry(preset_name: str, robot: Robot | None) -> Geometry:
    """A scenario's model before its ``[geometry].parameters``: its robot's geometry (the robot file as the
    scenario read it), else the preset's."""
    if robot is not None:
        return robot.geometry
    from cdpr_cosim.model.geometry import preset

    return preset(preset_name)


def four_cable_geometry(path: str | Path, what: str) -> Geometry:
    """The geometry of a 4-cable robot file for ``what`` (an analysis of the paper's 4-cable model: outputs x, y,
    z, gamma); RobotError naming the file when the robot has another number of cables."""
    robot = load_robot(path)
    if robot.ncables != 4:
        raise RobotError(f"{path}: {robot.ncables} cables; {what} analyses the paper's 4-cable model (outputs x, y, "
                         "z, gamma): for any robot, cdpr-cosim robot FILE gives its set points' equilibria")
    if robot.elastic:
        raise RobotError(f"{path}: elastic cables ([cables] model = \"elastic\"); {what} analyses the rigid model "
                         "of the paper's robot: name a robot file with rigid cables")
    return robot.geometry


def library_robots() -> list[Path]:
    """The robot files of the project's library (robots/*.toml), sorted by name."""
    return sorted(LIBRARY.glob("*.toml"))
