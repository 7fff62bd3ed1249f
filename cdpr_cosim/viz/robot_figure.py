"""A 3D picture of a robot file's geometry (matplotlib, off-screen): the room, the anchors, the cables and the
platform at the static equilibrium of a set point (``cdpr-cosim robot FILE``, the pictures of docs/robots.md).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

if matplotlib.get_backend().lower() != "agg":
    matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from cdpr_cosim.model.dynamics import rotation  # noqa: E402
from cdpr_cosim.scenario.robot import Robot, setpoint_pose  # noqa: E402

__all__ = ["robot_figure", "robot_pose"]


def robot_pose(robot: Robot, setpoint: str | None = None) -> tuple[str, np.ndarray, bool]:
    """(set point name, pose X (6,) [m, rad], equilibrium found) of ``setpoint`` (default: ``start``, else the
    first): the static equilibrium there when one is feasible, else the set point with its free angles 0."""
    from cdpr_cosim.model.equilibrium_n import equilibrium_at

    names = list(robot.setpoints)
    name = setpoint or ("start" if "start" in names else names[0] if names else "")
    if not name:
        room = robot.geometry.room
        return "room centre", np.array([room[0] / 2, room[1] / 2, room[2] / 3, 0.0, 0.0, 0.0]), False
    point = robot.setpoints[name]
    eq = equilibrium_at(robot.geometry, point)
    if eq.feasible:
        return name, np.array(eq.pose), True
    return name, setpoint_pose(robot, point), False


def _room_edges(room: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    corners = np.array([[x, y, z] for x in (0, room[0]) for y in (0, room[1]) for z in (0, room[2])])
    return [(a, b) for i, a in enumerate(corners) for b in corners[i + 1:] if np.count_nonzero(a != b) == 1]


def robot_figure(robot: Robot, out: Path, setpoint: str | None = None) -> Path:
    """Draw the robot at :func:`robot_pose` into the PNG ``out``; returns ``out``."""
    geom = robot.geometry
    name, X, at_equilibrium = robot_pose(robot, setpoint)
    points = X[:3] + geom.attach @ rotation(X[3:]).T  # attachment points, base frame (n, 3)
    fig = Figure(figsize=(6.4, 5.6), dpi=100)
    ax = fig.add_subplot(projection="3d")
    for a, b in _room_edges(geom.room):
        ax.plot(*np.c_[a, b], color="0.8", lw=0.8)
    ax.scatter(*geom.anchors.T, color="k", s=18, depthshade=False, label="anchors")
    for i, (a, p) in enumerate(zip(geom.anchors, points, strict=True)):
        ax.plot(*np.c_[a, p], color=f"C{i % 10}", lw=1.2)
        ax.text(*(0.5 * (a + p)), str(i + 1), color=f"C{i % 10}", fontsize=7)
    for a, b in _platform_edges(points):
        ax.plot(*np.c_[a, b], color="k", lw=1.2)
    ax.scatter(*X[:3], color="r", s=20, depthshade=False, label="combined CoM")
    ax.set_xlim(0, geom.room[0])
    ax.set_ylim(0, geom.room[1])
    ax.set_zlim(0, geom.room[2])
    ax.set_box_aspect(tuple(geom.room))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    state = "static equilibrium" if at_equilibrium else "no feasible equilibrium: angles 0"
    ax.set_title(f"{robot.name}: {robot.ncables} cables, {geom.mass:g} kg\nat set point '{name}' ({state})",
                 fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def _platform_edges(points: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The platform drawn through its attachment points: the outline in order of angle about their centroid when
    they lie in a plane, else the edges of their convex hull (triangulated faces)."""
    centre = points.mean(axis=0)
    d = points - centre
    _, sv, vt = np.linalg.svd(d)
    if sv[2] > 1e-6 * max(sv[0], 1e-12):
        from scipy.spatial import ConvexHull

        edges = {tuple(sorted((int(s[i]), int(s[(i + 1) % 3])))) for s in ConvexHull(points).simplices
                 for i in range(3)}
        return [(points[i], points[j]) for i, j in sorted(edges)]
    order = np.argsort(np.arctan2(d @ vt[1], d @ vt[0]))
    ring = points[order]
    return [(ring[i], ring[(i + 1) % len(ring)]) for i in range(len(ring))]
