"""The 3D scene of one recorded run at one instant, drawn with matplotlib (off-screen, Agg).

What a frame shows: the room (a wire box, base frame: origin at a floor corner, z up, [m]), the four anchors
A1..A4, the cables as straight segments from anchor a_i to attachment point p + R b_i coloured by their
applied tension (``plant.tension[i]``; the colour scale spans the controller's limits), a slack cable (its
tension at or below ``tension_min``, or its command clipped there) dashed grey and labelled *slack*, a
saturated one (at ``tension_max``) thick red and labelled *max*; the platform plate (the polygon of the
attachment points) and the payload (a box on the body z axis below the plate, where the geometry presets put
the 20 kg point mass) as bodies; a sagging cable (a catenary plant's ``plant.sag[i]`` > 0) as its curve, the
parabola through its two ends whose largest vertical distance below the chord is the recorded sag (the
shallow cable's form of the catenary; the sag is drawn to scale, so centimetres in a room of metres); the
path the reference point (the combined centre of mass, ``plant.x/y/z``) has travelled, the reference path
(``trajectory.*_des``, dashed) and the current reference point; a clock, the current tilt (alpha, beta, true
values in degrees), the tensions as bars against their limits, and, for a run that failed, a red banner with
the time and the reason on the frames at its end.

Pose convention: X = [x, y, z, alpha, beta, gamma], R = Rz(gamma) Ry(beta) Rx(alpha). ``magnify`` = k draws the
platform with alpha and beta multiplied by k (gamma and the position as they are) so that a sway of a fraction
of a degree becomes visible; the frame says so in red.
"""

from __future__ import annotations

import io
import math
import sys
import textwrap
from dataclasses import dataclass, field

import matplotlib

if "matplotlib.pyplot" not in sys.modules:  # never switch the backend of a session that already uses pyplot
    matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib import colormaps  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from cdpr_cosim.cosim.recorder import Results  # noqa: E402
from cdpr_cosim.model.geometry import Geometry  # noqa: E402
from cdpr_cosim.runs.metrics import APPLIED_TENSIONS, COMMANDED_TENSIONS, LIMIT_TOLERANCE_N, desired_signal  # noqa: E402

POSE_COLUMNS = tuple(f"plant.{q}" for q in ("x", "y", "z", "alpha", "beta", "gamma"))
#: depth of the payload below the attachment plane in the geometry presets: plate CoM 0.2 m + payload 0.4 m
PAYLOAD_BELOW_ATTACHMENT_PLANE_M = 0.6
PAYLOAD_SIZE_M = 0.16  # edge of the box drawn for the payload (a point mass in the model)
FIGSIZE = (8.0, 5.0)  # [in]
DPI = 90
CMAP = "viridis"
SLACK_COLOR, MAX_COLOR, FAIL_COLOR = "0.55", "#d62728", "#d62728"
TRAIL_POINTS = 1500  # the travelled path is drawn with at most about this many points
VIEW = (22.0, -58.0)  # elevation, azimuth [deg]
#: the magnifier enlarges alpha and beta about their centred moving average over this window [s] (the sway
#: modes of the paper's robot are at 1.2 .. 2.8 Hz, so one second averages them out)
SWAY_WINDOW_S = 1.0


BANNER_WIDTH = 100  # characters per line of the failure banner (two lines at most)


def _deg(angle_rad: float) -> str:
    """An angle [rad] in degrees, 8 characters wide, fixed-point while that is readable."""
    deg = math.degrees(angle_rad) if math.isfinite(angle_rad) else angle_rad
    return f"{deg:+8.3f}\u00b0" if abs(deg) < 1e4 else f"{deg:+8.2g}\u00b0"


def rotation(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """R = Rz(gamma) Ry(beta) Rx(alpha), (3, 3), body to base frame."""
    sa, ca, sb, cb, sg, cg = (math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta), math.sin(gamma),
                              math.cos(gamma))
    return np.array([[cb * cg, cg * sa * sb - ca * sg, ca * cg * sb + sa * sg],
                     [cb * sg, ca * cg + sa * sb * sg, -cg * sa + ca * sb * sg],
                     [-sb, cb * sa, ca * cb]])


@dataclass
class RunData:
    """The signals a frame needs, taken from a run's results.

    ``time`` (n,) [s]; ``pose`` (n, 6) [m, rad]; ``applied`` / ``commanded`` (n, 4) [N] or None when not
    recorded; ``desired`` (n, 3) [m] or None; ``geometry`` the plant's; tension limits [N]; ``status``,
    ``reason``, ``failure_time`` [s] (None unless the run failed or was interrupted) as in run.json.
    """

    name: str
    time: np.ndarray
    pose: np.ndarray
    applied: np.ndarray | None
    commanded: np.ndarray | None
    desired: np.ndarray | None
    geometry: Geometry
    tension_min: float
    tension_max: float
    status: str = "completed"
    reason: str = ""
    failure_time: float | None = None
    stop_time: float | None = None
    #: (rows, n) the cables' sags [m] (``plant.sag[i]``, the catenary plant), None when not recorded
    sags: np.ndarray | None = None
    _baseline: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def from_results(cls, results: Results, geometry: Geometry, tension_min: float, tension_max: float,
                     name: str = "", stop_time: float | None = None) -> RunData:
        """Raises ``ValueError`` when the pose columns (``plant.x`` ... ``plant.gamma``) were not recorded."""
        missing = [c for c in POSE_COLUMNS if c not in results]
        if missing:
            raise ValueError(f"the results have no pose column {missing[0]} (an animation needs plant.x ... "
                             "plant.gamma)")
        if len(results.time) == 0:
            raise ValueError("the results have no rows")

        def stack(columns: tuple[str, ...]) -> np.ndarray | None:
            return results.stack(list(columns)) if all(c in results for c in columns) else None

        desired = [desired_signal(results, f"{q}_des") for q in "xyz"]
        failure = results.failure_time if results.status != "completed" else None
        n = geometry.ncables  # the paper's 4 columns, or those of an n-cable robot

        def cables(columns: tuple[str, ...]) -> tuple[str, ...]:
            return columns if n == 4 else tuple(f"{columns[0].removesuffix('[1]')}[{i}]" for i in range(1, n + 1))

        return cls(name=name, time=np.asarray(results.time, dtype=float), pose=results.stack(list(POSE_COLUMNS)),
                   applied=stack(cables(APPLIED_TENSIONS)), commanded=stack(cables(COMMANDED_TENSIONS)),
                   desired=None if any(d is None for d in desired) else np.column_stack(desired),
                   geometry=geometry, tension_min=float(tension_min), tension_max=float(tension_max),
                   status=results.status, reason=results.reason or "",
                   failure_time=None if failure is None else float(failure), stop_time=stop_time,
                   sags=stack(tuple(f"plant.sag[{i}]" for i in range(1, n + 1))))

    def tilt_baseline(self, window_s: float | None = None) -> np.ndarray:
        """(n, 2) the centred moving average of alpha and beta over ``window_s`` [s] (default
        :data:`SWAY_WINDOW_S`; shorter at the ends): the tilt without the sway, which the magnifier keeps."""
        if self._baseline is None:
            window = SWAY_WINDOW_S if window_s is None else window_s
            n = len(self.time)
            dt = float(np.median(np.diff(self.time))) if n > 1 else 1.0
            half = max(0, int(round(window / dt / 2)))
            angles = self.pose[:, 3:5]
            csum = np.vstack([np.zeros((1, 2)), np.cumsum(np.where(np.isfinite(angles), angles, 0.0), axis=0)])
            lo = np.clip(np.arange(n) - half, 0, n)
            hi = np.clip(np.arange(n) + half + 1, 0, n)
            with np.errstate(invalid="ignore", over="ignore"):
                base = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
            self._baseline = np.where(np.isfinite(base), base, angles)
        return self._baseline

    def drawn_pose(self, k: int, magnify: float) -> np.ndarray:
        """The pose drawn at row k: with ``magnify`` = K != 1, alpha and beta are their baseline
        (:meth:`tilt_baseline`) plus K times the sway about it."""
        pose = np.array(self.pose[k], dtype=float)
        if magnify != 1.0:
            base = self.tilt_baseline()[k]
            drawn = base + magnify * (pose[3:5] - base)
            pose[3:5] = np.where(np.isfinite(drawn), drawn, pose[3:5])
        return pose

    @property
    def end_time(self) -> float:
        """The last recorded time [s] (for a failed run: where it stopped)."""
        return float(self.time[-1])

    def tensions(self, k: int) -> np.ndarray | None:
        return self.applied[k] if self.applied is not None else (
            self.commanded[k] if self.commanded is not None else None)

    def cable_states(self, k: int) -> list[str]:
        """Per cable at row k: ``"slack"`` (tension or command at or below tension_min), ``"max"`` (at or above
        tension_max) or ``"taut"``."""
        out = []
        tol = LIMIT_TOLERANCE_N
        for i in range(self.geometry.ncables):
            values = [a[k, i] for a in (self.applied, self.commanded) if a is not None]
            if any(v <= self.tension_min + tol for v in values):
                out.append("slack")
            elif any(v >= self.tension_max - tol for v in values):
                out.append("max")
            else:
                out.append("taut")
        return out


#: the points a sagging cable is drawn with
CURVE_POINTS = 25


def cable_curve(anchor: np.ndarray, attach: np.ndarray, sag: float) -> np.ndarray:
    """The points (m, 3) [m] a cable is drawn with from its anchor to its attachment point (3,): the chord (2
    points) when ``sag`` [m] is not > 0 (or not finite, or the chord vertical), else the parabola below the
    chord whose vertical distance to it is 4 sag t (1 - t), t in [0, 1] along the chord (largest, ``sag``, at
    mid-span: a shallow catenary's form)."""
    a, b = np.asarray(anchor, dtype=float), np.asarray(attach, dtype=float)
    if not (math.isfinite(sag) and sag > 0.0 and math.hypot(*(a[:2] - b[:2])) > 0.0):
        return np.array([a, b])
    t = np.linspace(0.0, 1.0, CURVE_POINTS)[:, None]
    points = a + t * (b - a)
    points[:, 2] -= 4.0 * sag * t[:, 0] * (1.0 - t[:, 0])
    return points


def _body_points(geometry: Geometry) -> tuple[np.ndarray, list[list[int]], np.ndarray, list[list[int]]]:
    """(plate polygon (m, 3), its faces, payload box (8, 3), its faces), body frame [m]."""
    attach = np.asarray(geometry.attach, dtype=float)
    order = np.argsort(np.arctan2(attach[:, 1], attach[:, 0]))
    plate = attach[order]
    plane = float(np.mean(attach[:, 2]))
    centre = np.array([0.0, 0.0, plane - PAYLOAD_BELOW_ATTACHMENT_PLANE_M])
    h = PAYLOAD_SIZE_M / 2.0
    box = np.array([[sx, sy, sz] for sz in (-h, h) for sy in (-h, h) for sx in (-h, h)]) + centre
    faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    return plate, [list(range(len(plate)))], box, faces


#: a platform farther from the origin than FAR room sizes is a diverged state, not drawn
FAR = 10.0

class Scene:
    """One matplotlib figure of the run, its artists updated by :meth:`draw` for each frame.

    ``magnify``: factor on alpha and beta as drawn (>= 1 typically); ``speed``: the playback speed shown on
    the frame (None: not shown).
    """

    def __init__(self, data: RunData, magnify: float = 1.0, speed: float | None = None,
                 figsize: tuple[float, float] = FIGSIZE, dpi: int = DPI) -> None:
        self.data, self.magnify, self.speed = data, float(magnify), speed
        self.fig = Figure(figsize=figsize, dpi=dpi)
        FigureCanvasAgg(self.fig)
        self.fig.patch.set_facecolor("white")
        self.norm = Normalize(data.tension_min, data.tension_max)
        self.cmap = colormaps[CMAP]
        g = data.geometry
        room = np.asarray(g.room, dtype=float)
        self.ax = ax = self.fig.add_axes((-0.06, -0.02, 0.80, 1.0), projection="3d")
        ax.set_proj_type("ortho")
        ax.view_init(*VIEW)
        ax.set_xlim(0, room[0])
        ax.set_ylim(0, room[1])
        ax.set_zlim(0, room[2])
        ax.set_box_aspect(tuple(room), zoom=1.12)
        ax.set_xlabel("x [m]", labelpad=-6)
        ax.set_ylabel("y [m]", labelpad=-6)
        ax.set_zlabel("z [m]", labelpad=-8)
        ax.tick_params(labelsize=7, pad=-2)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_pane_color((0.97, 0.97, 0.97, 1.0))
        ax.set_xticks(np.arange(0, room[0] + 0.01, 1.0))
        ax.set_yticks(np.arange(0, room[1] + 0.01, 1.0))
        ax.set_zticks(np.arange(0, room[2] + 0.01, 1.0))
        corners = np.array([[x, y, z] for z in (0, room[2]) for y in (0, room[1]) for x in (0, room[0])])
        edges = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)]
        ax.add_collection3d(Line3DCollection([corners[list(e)] for e in edges], colors="0.6", linewidths=0.6))
        anchors = np.asarray(g.anchors, dtype=float)
        ax.scatter(anchors[:, 0], anchors[:, 1], anchors[:, 2], marker="v", s=30, color="black", depthshade=False)
        for i, a in enumerate(anchors):
            ax.text(a[0], a[1], a[2] + 0.12, f"A{i + 1}", fontsize=7, ha="center")
        if data.desired is not None:
            stride = max(1, len(data.time) // TRAIL_POINTS)
            d = data.desired[::stride]
            ax.plot(d[:, 0], d[:, 1], d[:, 2], ls="--", lw=0.9, color="black", alpha=0.7, label="reference")
        self.trail, = ax.plot([], [], [], lw=1.4, color="C1", label="path (CoM)")
        self.ref_point, = ax.plot([], [], [], marker="x", ms=6, color="black", lw=0, label="reference point")
        self.com, = ax.plot([], [], [], marker="o", ms=3, color="C1", lw=0)
        n = g.ncables
        self.cables = [ax.plot([], [], [], lw=2.0)[0] for _ in range(n)]
        self.cable_labels = [ax.text(0, 0, 0, "", fontsize=7, color=MAX_COLOR) for _ in range(n)]
        plate, plate_faces, box, box_faces = _body_points(g)
        self.body_local = np.vstack([plate, box, [[0.0, 0.0, float(np.mean(plate[:, 2]))]]])
        self.n_plate = len(plate)
        self.plate_faces, self.box_faces = plate_faces, box_faces
        self.plate = Poly3DCollection([plate], facecolors=(0.35, 0.55, 0.85, 0.55), edgecolors="navy",
                                      linewidths=0.8)
        self.box = Poly3DCollection([box[f] for f in box_faces], facecolors=(0.6, 0.6, 0.6, 0.9),
                                    edgecolors="0.25", linewidths=0.5)
        ax.add_collection3d(self.plate)
        ax.add_collection3d(self.box)
        self.rod, = ax.plot([], [], [], color="0.25", lw=1.2)
        self.fail_mark, = ax.plot([], [], [], marker="X", ms=12, color=FAIL_COLOR, lw=0)
        ax.legend(loc="upper left", fontsize=7, framealpha=0.8, bbox_to_anchor=(0.02, 0.93))

        fig = self.fig
        title = data.name + ("" if data.status == "completed" else f" ({data.status})")
        fig.text(0.02, 0.965, title, fontsize=10, weight="bold", va="top")
        self.clock = fig.text(0.98, 0.965, "", fontsize=13, ha="right", va="top", family="monospace")
        self.tilt = fig.text(0.98, 0.885, "", fontsize=8, ha="right", va="top", family="monospace")
        notes = []
        if self.magnify != 1.0:
            notes.append(f"sway magnified \u00d7{self.magnify:g}: \u03b1, \u03b2 drawn as their 1 s mean\n"
                         f"+ {self.magnify:g} \u00d7 the sway about it")
        if speed is not None:
            notes.append(f"playback \u00d7{speed:g} real time")
        self.note = fig.text(0.98, 0.805, "\n".join(notes), fontsize=8, ha="right", va="top",
                             color=FAIL_COLOR if self.magnify != 1.0 else "0.3")
        self.banner = fig.text(0.02, 0.03, "", fontsize=9, color="white", va="bottom", weight="bold",
                               bbox={"facecolor": FAIL_COLOR, "edgecolor": FAIL_COLOR, "boxstyle": "round,pad=0.4"})
        self.banner.set_visible(False)

        # tension bars
        self.bar_ax = bx = fig.add_axes((0.80, 0.30, 0.175, 0.33))
        bx.set_xlim(0, data.tension_max * 1.08)
        bx.set_ylim(-0.6, n - 0.4)
        bx.invert_yaxis()
        bx.set_yticks(range(n), [str(i + 1) for i in range(n)], fontsize=7)
        bx.set_ylabel("cable", fontsize=7.5, labelpad=1)
        bx.tick_params(axis="x", labelsize=7)
        bx.set_xlabel("tension [N]", fontsize=7.5)
        for limit in (data.tension_min, data.tension_max):
            bx.axvline(limit, color="0.3", ls="--", lw=0.8)
        bx.set_title(f"limits {data.tension_min:g} / {data.tension_max:g} N", fontsize=7.5)
        self.bars = bx.barh(range(n), [0.0] * n, height=0.6, color="0.7")
        self.bar_text = [bx.text(0, i, "", fontsize=7, va="center") for i in range(n)]
        if data.tensions(0) is None:
            bx.text(0.5, 0.5, "no tensions recorded", transform=bx.transAxes, ha="center", fontsize=7)
        self._stride = max(1, len(data.time) // TRAIL_POINTS)
        self._background = None

    def draw(self, k: int, failed_here: bool | None = None) -> Figure:
        """Update the artists to row ``k`` of the run. ``failed_here``: show the failure banner (default: on the
        last row of a run that did not complete)."""
        d = self.data
        k = int(min(max(k, 0), len(d.time) - 1))
        if failed_here is None:
            failed_here = d.status != "completed" and k == len(d.time) - 1
        x, y, z, alpha, beta, gamma = (float(v) for v in d.pose[k])
        drawn = d.drawn_pose(k, self.magnify)
        # a diverged row (non-finite, or the platform thousands of metres away: drawing its labels there
        # overflows the rasterizer) shows no platform
        room_size = float(np.max(np.asarray(d.geometry.room, dtype=float)))
        finite = bool(np.all(np.isfinite(drawn)) and np.all(np.abs(drawn[:3]) <= FAR * room_size))
        p = np.array([x, y, z])
        if finite:
            R = rotation(*drawn[3:])
            world = p + self.body_local @ R.T
            attach = p + np.asarray(d.geometry.attach, dtype=float) @ R.T
        else:  # a diverged last row: draw nothing of the platform
            world = np.full_like(self.body_local, np.nan)
            attach = np.full((d.geometry.ncables, 3), np.nan)
        plate = world[: self.n_plate]
        box = world[self.n_plate: self.n_plate + 8]
        self.plate.set_verts([plate])
        self.box.set_verts([box[f] for f in self.box_faces])
        top = world[-1]
        self.rod.set_data_3d(np.array([top[0], box[:4, 0].mean()]), np.array([top[1], box[:4, 1].mean()]),
                             np.array([top[2], box[4:, 2].mean()]))
        rows = np.r_[np.arange(0, k, self._stride), k]
        trail = np.array(d.pose[rows, :3], dtype=float)
        trail[np.abs(trail) > FAR * room_size] = np.nan  # the diverged part of the path is not drawn
        self.trail.set_data_3d(trail[:, 0], trail[:, 1], trail[:, 2])
        cx, cy, cz = (float(v) for v in (p if finite else np.full(3, np.nan)))
        self.com.set_data_3d(np.array([cx]), np.array([cy]), np.array([cz]))
        if d.desired is not None:
            self.ref_point.set_data_3d([d.desired[k, 0]], [d.desired[k, 1]], [d.desired[k, 2]])
        tensions = d.tensions(k)
        states = d.cable_states(k) if tensions is not None else ["taut"] * d.geometry.ncables
        anchors = np.asarray(d.geometry.anchors, dtype=float)
        for i, (line, label) in enumerate(zip(self.cables, self.cable_labels, strict=True)):
            a, b = anchors[i], attach[i]
            curve = cable_curve(a, b, 0.0 if d.sags is None else float(d.sags[k, i]))
            line.set_data_3d(curve[:, 0], curve[:, 1], curve[:, 2])
            state = states[i]
            if state == "slack":
                line.set_color(SLACK_COLOR)
                line.set_linestyle((0, (3, 2)))
                line.set_linewidth(1.4)
            elif state == "max":
                line.set_color(MAX_COLOR)
                line.set_linestyle("-")
                line.set_linewidth(3.2)
            else:
                color = self.cmap(self.norm(tensions[i])) if tensions is not None else "0.2"
                line.set_color(color)
                line.set_linestyle("-")
                line.set_linewidth(2.0)
            mid = a + 0.55 * (b - a)
            label.set_position_3d(tuple(mid))
            label.set_text({"slack": "slack", "max": "max"}.get(state, ""))
            label.set_color(SLACK_COLOR if state == "slack" else MAX_COLOR)
        if tensions is not None:
            for i, (bar, text) in enumerate(zip(self.bars, self.bar_text, strict=True)):
                value = float(tensions[i])
                shown = value if math.isfinite(value) else 0.0
                bar.set_width(max(0.0, min(shown, d.tension_max * 1.08)))
                bar.set_color({"slack": SLACK_COLOR, "max": MAX_COLOR}.get(states[i]) or
                              self.cmap(self.norm(shown)))
                inside = shown > 0.55 * d.tension_max  # a long bar carries its label inside, in white
                text.set_position((min(shown, d.tension_max * 1.08) - 6.0 if inside else max(0.0, shown) + 6.0, i))
                text.set_horizontalalignment("right" if inside else "left")
                text.set_color("white" if inside else "black")
                text.set_text(f"{value:.1f} N" + {"slack": " slack", "max": " max"}.get(states[i], ""))
        stop = d.stop_time if d.stop_time is not None else d.end_time
        self.clock.set_text(f"t = {d.time[k]:7.3f} s / {stop:g} s")
        base = d.tilt_baseline()[k]
        self.tilt.set_text(f"tilt \u03b1 = {_deg(alpha)}  sway {_deg(alpha - base[0])}\n"
                           f"     \u03b2 = {_deg(beta)}  sway {_deg(beta - base[1])}")
        if failed_here:
            t_fail = d.failure_time if d.failure_time is not None else d.end_time
            text = f"{d.status.upper()} at t = {t_fail:.6g} s" + (f": {d.reason}" if d.reason else "")
            text = textwrap.shorten(text, 2 * BANNER_WIDTH - 4, placeholder=" ...")
            self.banner.set_text(textwrap.fill(text, BANNER_WIDTH))
            self.banner.set_visible(True)
            self.fail_mark.set_data_3d([x], [y], [z]) if finite else self.fail_mark.set_data_3d([], [], [])
        else:
            self.banner.set_visible(False)
            self.fail_mark.set_data_3d([], [], [])
        return self.fig

    def _dynamic(self) -> list:
        return [self.trail, *self.cables, *self.cable_labels, self.rod, self.box, self.plate, self.com,
                self.ref_point, self.fail_mark, *self.bars, *self.bar_text, self.clock, self.tilt, self.banner]

    def rgba(self) -> np.ndarray:
        """The current figure as an (h, w, 4) uint8 array (after :meth:`draw`).

        The static part (room, axes, anchors, reference path, labels) is rendered once and kept; each frame
        restores it and draws only the artists that move (blitting), about 10x faster than a full draw."""
        canvas = self.fig.canvas
        if self._background is None:
            for artist in self._dynamic():
                artist.set_animated(True)
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._background)
        renderer = canvas.get_renderer()
        for artist in self._dynamic():
            if isinstance(artist, Poly3DCollection):
                artist.do_3d_projection()
            artist.draw(renderer)
        return np.asarray(canvas.buffer_rgba()).copy()

    def png(self, k: int, failed_here: bool | None = None) -> bytes:
        """Row ``k`` as PNG bytes (255 colours, which the frame has at most, give or take antialiasing)."""
        from PIL import Image

        self.draw(k, failed_here)
        buf = io.BytesIO()
        image = Image.fromarray(self.rgba()[:, :, :3]).quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        image.save(buf, format="PNG")
        return buf.getvalue()
