"""The ``[trajectory]`` section of a scenario beyond the paper's move: path kinds (quintic, via points, circle),
input shaping, and the check that the whole path lies inside the room (keys: docs/scenarios.md).

``where(key)`` names a key in the messages as :mod:`cdpr_cosim.scenario` does; errors are ScenarioError.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from cdpr_cosim.scenario.bounds import MAX_LENGTH, MAX_TURNS, MIN_AXIS_NORM, frequency, via_point
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.scenario.validation import expect_number as _number
from cdpr_cosim.scenario.validation import expect_string as _string
from cdpr_cosim.scenario.validation import expect_vector as _vector

if TYPE_CHECKING:
    import numpy as np

    from cdpr_cosim.scenario.schema import Scenario

TRAJECTORY_KEYS = ("end", "t_start", "duration", "path", "via", "circle_center", "circle_axis", "circle_turns",
                   "shaper_frequency", "shaper_damping", "shaper_type")
PATH_KINDS = ("quintic", "via", "circle")
SHAPER_TYPES = {"zv": 1, "zvd": 2, "zvdd": 3}
MAX_VIA = 8


def circle_points(start: tuple[float, ...], center: tuple[float, ...], axis: tuple[float, ...], turns: float,
                  n: int = 72) -> list[tuple[float, float, float]]:
    """Points (x, y, z) [m] of the circle path (without the helix's z motion): n around the full circle, then
    the end point after ``turns`` turns (the last entry)."""
    from cdpr_cosim.model.references import circle_frame

    c, u, v, rad = circle_frame(start, center, axis)
    angles = [2.0 * math.pi * k / n for k in range(n)] + [2.0 * math.pi * turns]
    return [tuple(float(q) for q in c + rad * (math.cos(a) * u + math.sin(a) * v)) for a in angles]


def trajectory_extras(sc: Scenario, traj: dict, where: Callable[[str], str]) -> None:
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
        sc.via = [via_point(row, where(f"trajectory.via[{i}]")) for i, row in enumerate(rows)]  # type: ignore[misc]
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
        sc.circle_center = _vector(center, where("trajectory.circle_center"), 3, low=-MAX_LENGTH,
                                   high=MAX_LENGTH)  # type: ignore[assignment]
        sc.circle_axis = _vector(traj.get("circle_axis", [0.0, 0.0, 1.0]), where("trajectory.circle_axis"), 3,
                                 low=-MAX_LENGTH, high=MAX_LENGTH)  # type: ignore[assignment]
        if not math.hypot(*sc.circle_axis) >= MIN_AXIS_NORM:
            raise ScenarioError(f"{where('trajectory.circle_axis')}: its length must be >= {MIN_AXIS_NORM:g}")
        sc.circle_turns = _number(traj.get("circle_turns", 1.0), where("trajectory.circle_turns"), low=-MAX_TURNS,
                                  high=MAX_TURNS)
        if abs(sc.circle_turns) < 1e-6:
            raise ScenarioError(f"{where('trajectory.circle_turns')}: must not be 0 (|turns| >= 1e-06)")
        try:
            *_, (ex, ey, _ez) = circle_points(sc.start, sc.circle_center, sc.circle_axis, sc.circle_turns)
        except ValueError as exc:
            raise ScenarioError(f"{where('trajectory.circle_center')} and trajectory.circle_axis: {exc}") from None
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
    sc.shaper_frequency = tuple(frequency(f, where(f"trajectory.shaper_frequency[{i}]")) for i, f in enumerate(freqs))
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
    from cdpr_cosim.model.zero_dynamics import zero_dynamics
    from cdpr_cosim.scenario.robot import base_geometry

    geometry = base_geometry(sc.preset, sc.robot)
    if sc.geometry_parameters:
        geometry = geometry.with_parameters(sc.geometry_parameters)
    try:
        zd = zero_dynamics(geometry, *sc.end)
    except ValueError as exc:
        raise ScenarioError(f"{where}: \"auto\" needs the sway modes at trajectory.end: {exc}") from None
    return [round(float(f), 4) for f in zd.frequencies_hz]


def check_room(sc: Scenario, where: Callable[[str], str]) -> None:
    """Every point of the path (start, end, via points, the circle) must lie strictly inside the room."""
    from cdpr_cosim.scenario.robot import base_geometry

    room = base_geometry(sc.preset, sc.robot).room
    points = [("plant.start", sc.start), ("trajectory.end", sc.end)]
    points += [(f"trajectory.via[{i}]", row) for i, row in enumerate(sc.via)]
    if sc.path == "circle":
        points += [("trajectory.circle_center (a point of the circle)", p)
                   for p in circle_points(sc.start, sc.circle_center, sc.circle_axis, sc.circle_turns)]
    for key, point in points:
        for axis, value, size in zip("xyz", point[:3], room, strict=True):
            if not (0.0 < value < size):
                raise ScenarioError(f"{where(key)}: {axis} = {value:g} m is outside the room (0..{size:g} m)")


def impulses(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(amplitudes, delays [s]) of the scenario's input shaper (one impulse 1 at 0 when it has none)."""
    from cdpr_cosim.model.references import shaper_impulses

    return shaper_impulses(sc.shaper_frequency, sc.shaper_damping, [SHAPER_TYPES[k] for k in sc.shaper_type])


def move_end_time(sc: Scenario) -> float:
    """When the reference comes to rest [s]: t_start + duration + the shaper's last delay."""
    return sc.t_start + sc.duration + float(impulses(sc)[1][-1])
