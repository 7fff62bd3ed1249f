"""The fast frame renderer: the static scene rasterized once, each frame only what moves (Pillow).

:class:`FastScene` draws what :class:`cdpr_cosim.viz.scene.Scene` draws, from the same rows, in the same
projection: matplotlib renders the scene once with every moving artist hidden (room, panes, ticks and axis
labels, anchors A1..An, the reference path, the legend, the title, the notes, the tension panel's axes and
limit lines), and reads off the 3D axes' orthographic projection, an exact affine map from the base frame [m]
to pixels (checked to 1e-6 px at construction), and the tension panel's axes transform. Each frame is a copy
of that background on which Pillow draws, in the order and with the colours, line widths (points x dpi / 72)
and fonts (matplotlib's DejaVu files) of the matplotlib scene: the travelled path, the cables (coloured by
tension, slack dashed grey and labelled, saturated thick red and labelled), the payload box (faces back to
front) and the plate (translucent), the CoM and the current reference point, the failure mark, the tension
bars and their values, the clock, the tilt and sway text and, on a failed run's last frame, the banner.

What differs from matplotlib's drawing: lines and polygon edges are not antialiased (text is), dashes restart
at each cable's anchor, and a cable is drawn up to its anchor where matplotlib clips it at the 3D axes' box
(the anchors right of it); positions agree to within about a pixel (tests/test_animation.py compares the two
renderers). :meth:`FastScene.layout` gives the same geometry to the browser player (``animate`` .html).
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass

import numpy as np
from matplotlib import font_manager
from matplotlib.colors import to_rgba
from matplotlib.markers import MarkerStyle
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from PIL import Image, ImageDraw, ImageFont

from cdpr_cosim.viz.scene import (
    BANNER_WIDTH,
    FAIL_COLOR,
    FAR,
    MAX_COLOR,
    SLACK_COLOR,
    RunData,
    Scene,
    rotation,
)

#: the moving artists' styles in the matplotlib scene (scene.py), [pt] and colours
TRAIL_LW, CABLE_LW, SLACK_LW, MAX_LW, ROD_LW, PLATE_LW, BOX_LW = 1.4, 2.0, 1.4, 3.2, 1.2, 0.8, 0.5
SLACK_DASH = (3.0, 2.0)  # on, off [line widths]
PLATE_FACE, PLATE_EDGE = (0.35, 0.55, 0.85, 0.55), "navy"
BOX_FACE, BOX_EDGE = (0.6, 0.6, 0.6, 0.9), "0.25"
TRAIL_COLOR, ROD_COLOR = "C1", "0.25"
COM_MS, REF_MS, FAIL_MS = 3.0, 6.0, 12.0  # marker sizes [pt]
CLOCK_PT, TILT_PT, LABEL_PT, BANNER_PT = 13.0, 8.0, 7.0, 9.0
LINESPACING = 1.2  # matplotlib's default, for the two lines of the tilt text
AFFINE_TOLERANCE_PX = 1e-6


def _rgba(color: object) -> tuple[int, int, int, int]:
    return tuple(int(round(255 * c)) for c in to_rgba(color))  # type: ignore[return-value]


def _font(size_px: float, family: str = "sans-serif", weight: str = "normal") -> ImageFont.FreeTypeFont:
    path = font_manager.findfont(font_manager.FontProperties(family=family, weight=weight))
    return ImageFont.truetype(path, size=size_px, layout_engine=ImageFont.Layout.BASIC)


@dataclass
class Layout:
    """The geometry of a frame in pixels, shared by :class:`FastScene` and the browser player.

    ``proj`` (3, 4): [u, v, depth] = proj @ [x, y, z, 1] for a point of the base frame [m]: u, v image pixels
    (v down), depth larger farther from the viewer; ``bars`` (2, 3): [u, v] = bars @ [tension [N], cable
    index, 1] in the tension panel; ``pt`` pixels per point; the text anchors in pixels.
    """

    width: int
    height: int
    proj: np.ndarray
    bars: np.ndarray
    pt: float
    clock_xy: tuple[float, float]
    tilt_xy: tuple[float, float]
    banner_xy: tuple[float, float]

    def project(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) base-frame points [m] -> (m, 3) [u, v, depth] (pixels)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        return points @ self.proj[:, :3].T + self.proj[:, 3]


def _affine(points: np.ndarray, values: np.ndarray, what: str) -> np.ndarray:
    """The affine map (k, d + 1) taking points (m, d) to values (m, k), exact to AFFINE_TOLERANCE_PX."""
    a = np.column_stack([points, np.ones(len(points))])
    sol = np.linalg.lstsq(a, values, rcond=None)[0]
    err = float(np.max(np.abs(a @ sol - values)))
    if err > AFFINE_TOLERANCE_PX:
        raise RuntimeError(f"the {what} transform is not affine ({err:.3g} px off): the fast renderer needs an "
                           "orthographic view")
    return sol.T


def _marker_polygon(marker: str, size_px: float) -> np.ndarray:
    """The outline (m, 2) of a matplotlib marker of ``size_px`` pixels, about (0, 0), image axes (v down)."""
    style = MarkerStyle(marker)
    path = style.get_path().transformed(style.get_transform())
    poly = path.to_polygons(closed_only=False)[0] * size_px
    return poly * np.array([1.0, -1.0])


class GlyphText:
    """Text of one font drawn from cached glyph masks (antialiased, 8 bit): each character rendered once, a
    string composed at the font's advances (no kerning; positions rounded to whole pixels per glyph), about
    5x faster than rendering the string each frame. Anchors: ``l``/``r`` (left, right) + ``a`` (top), ``s``
    (baseline) or ``m`` (middle), top and middle as matplotlib's ``va`` top and center place a line: from
    the height of "l" above the baseline and the depth of "p" below it."""

    def __init__(self, font: ImageFont.FreeTypeFont) -> None:
        self.font = font
        _, top, _, bottom = font.getbbox("lp", anchor="ls")
        self.top, self.bottom = float(-top), float(bottom)  # [px] above and below the baseline
        self._glyphs: dict[str, tuple[np.ndarray, int, int, float]] = {}

    def _glyph(self, c: str) -> tuple[np.ndarray, int, int, float]:
        g = self._glyphs.get(c)
        if g is None:
            x0, y0, x1, y1 = self.font.getbbox(c, anchor="ls")
            mask = Image.new("L", (max(1, x1 - x0), max(1, y1 - y0)), 0)
            ImageDraw.Draw(mask).text((-x0, -y0), c, font=self.font, fill=255, anchor="ls")
            g = self._glyphs[c] = (np.asarray(mask), int(x0), int(y0), float(self.font.getlength(c)))
        return g

    def draw(self, draw: ImageDraw.ImageDraw, xy: tuple[float, float], text: str, anchor: str,
             fill: tuple[int, int, int, int]) -> None:
        glyphs = [self._glyph(c) for c in text]
        advance = sum(g[3] for g in glyphs)
        x, y = float(xy[0]), float(xy[1])
        pen = x - advance if anchor[0] == "r" else x
        base = y + {"a": self.top, "s": 0.0, "m": (self.top - self.bottom) / 2.0}[anchor[1]]
        placed = []
        for mask, x0, y0, adv in glyphs:
            if mask.shape[1] > 1 or mask.any():
                placed.append((mask, int(round(pen)) + x0, int(round(base)) + y0))
            pen += adv
        if not placed:
            return
        u0 = min(u for _, u, _ in placed)
        v0 = min(v for _, _, v in placed)
        u1 = max(u + m.shape[1] for m, u, _ in placed)
        v1 = max(v + m.shape[0] for m, _, v in placed)
        out = np.zeros((v1 - v0, u1 - u0), dtype=np.uint8)
        for mask, u, v in placed:
            region = out[v - v0: v - v0 + mask.shape[0], u - u0: u - u0 + mask.shape[1]]
            np.maximum(region, mask, out=region)
        draw.bitmap((u0, v0), Image.fromarray(out, "L"), fill=fill)


class FastScene:
    """The frames of ``data`` as (h, w, 3) uint8 arrays, drawn by Pillow over a background matplotlib rendered
    once (see the module docstring). ``magnify``, ``speed``, ``figsize``, ``dpi`` as for
    :class:`~cdpr_cosim.viz.scene.Scene`."""

    def __init__(self, data: RunData, magnify: float = 1.0, speed: float | None = None,
                 figsize: tuple[float, float] | None = None, dpi: int | None = None) -> None:
        kwargs = {k: v for k, v in (("figsize", figsize), ("dpi", dpi)) if v is not None}
        self.scene = scene = Scene(data, magnify=magnify, speed=speed, **kwargs)
        self.data, self.magnify = data, float(magnify)
        moving = scene._dynamic()
        for artist in moving:
            artist.set_visible(False)
        canvas = scene.fig.canvas
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        self.background = Image.fromarray(np.ascontiguousarray(rgba[:, :, :3]))
        for artist in moving:
            artist.set_visible(True)
        h, w = rgba.shape[:2]
        fig, ax, bx = scene.fig, scene.ax, scene.bar_ax
        flip = np.array([[1.0, 0.0], [0.0, -1.0]])

        def to_image(display: np.ndarray) -> np.ndarray:  # display pixels (y up) -> image pixels (v down)
            return display @ flip + np.array([0.0, float(h)])

        from mpl_toolkits.mplot3d import proj3d

        rng = np.random.default_rng(0)
        room = np.asarray(data.geometry.room, dtype=float)
        pts = rng.uniform(-1.0, 2.0, size=(16, 3)) * room
        xs, ys, zs = proj3d.proj_transform(pts[:, 0], pts[:, 1], pts[:, 2], ax.M)
        uv = to_image(ax.transData.transform(np.column_stack([xs, ys])))
        proj = _affine(pts, np.column_stack([uv, zs]), "3D axes")
        tp = rng.uniform(0.0, 1.0, size=(8, 2)) * np.array([data.tension_max, data.geometry.ncables])
        bars = _affine(tp, to_image(bx.transData.transform(tp)), "tension panel")

        def fig_xy(artist: object) -> tuple[float, float]:
            u, v = to_image(fig.transFigure.transform(np.array([artist.get_position()])))[0]
            return float(u), float(v)

        self.pt = pt = fig.dpi / 72.0
        self.layout = Layout(width=w, height=h, proj=proj, bars=bars, pt=pt, clock_xy=fig_xy(scene.clock),
                             tilt_xy=fig_xy(scene.tilt), banner_xy=fig_xy(scene.banner))
        self.anchors = self.layout.project(np.asarray(data.geometry.anchors, dtype=float))
        self.body_local = scene.body_local
        self.n_plate = scene.n_plate
        self.box_faces = scene.box_faces
        self._faces = np.array(scene.box_faces, dtype=int)
        self.attach_local = np.asarray(data.geometry.attach, dtype=float)
        self.fonts = {"clock": _font(CLOCK_PT * pt, "monospace"), "tilt": _font(TILT_PT * pt, "monospace"),
                      "label": _font(LABEL_PT * pt), "banner": _font(BANNER_PT * pt, weight="bold")}
        self.text = {name: GlyphText(font) for name, font in self.fonts.items() if name != "banner"}
        self.cmap_lut = [_rgba(scene.cmap(v)) for v in np.linspace(0.0, 1.0, 256)]
        self.colors = {name: _rgba(c) for name, c in (
            ("trail", TRAIL_COLOR), ("slack", SLACK_COLOR), ("max", MAX_COLOR), ("fail", FAIL_COLOR),
            ("rod", ROD_COLOR), ("plate", PLATE_FACE), ("plate_edge", PLATE_EDGE), ("box", BOX_FACE),
            ("box_edge", BOX_EDGE), ("black", "black"), ("white", "white"), ("untensioned", "0.2"))}
        h = REF_MS * pt / 2.0  # the unfilled 'x': two strokes (its end points)
        self.markers = {"com": _marker_polygon("o", COM_MS * pt), "ref": np.array([[-h, -h], [h, h], [-h, h], [h, -h]]),
                        "fail": _marker_polygon("X", FAIL_MS * pt)}
        self._room_size = float(np.max(room))
        self._stride = scene._stride
        self._bar_max = data.tension_max * 1.08
        tilt = self.fonts["tilt"].getbbox("lp")
        self._tilt_step = LINESPACING * (tilt[3] - tilt[1])
        stop = data.stop_time if data.stop_time is not None else data.end_time
        self._stop = f"{stop:g}"
        if any(isinstance(a, Poly3DCollection) and not a.get_visible() for a in moving):
            raise RuntimeError("a moving artist stayed hidden")

    # ------------------------------------------------------------------------------------------ helpers

    def _width(self, lw_pt: float) -> int:
        return max(1, int(lw_pt * self.pt + 0.5))  # half a pixel up: matplotlib's antialiased 2.5 px looks 3

    def tension_color(self, value: float) -> tuple[int, int, int, int]:
        """The colour of a taut cable at ``value`` [N] (the scene's colour map over the tension limits)."""
        d = self.data
        span = d.tension_max - d.tension_min
        x = (value - d.tension_min) / span if span > 0 else 0.0
        x = min(max(x, 0.0), 1.0) if math.isfinite(x) else 0.0
        return self.cmap_lut[int(round(x * 255))]

    def _dashed(self, draw: ImageDraw.ImageDraw, a: np.ndarray, b: np.ndarray, color: tuple, lw_pt: float) -> None:
        on, off = (s * lw_pt * self.pt for s in SLACK_DASH)
        vec = b - a
        length = float(np.hypot(*vec))
        if length == 0.0:
            return
        unit = vec / length
        width = self._width(lw_pt)
        s = 0.0
        while s < length:
            e = min(s + on, length)
            p, q = a + unit * s, a + unit * e
            draw.line([(p[0], p[1]), (q[0], q[1])], fill=color, width=width)
            s = e + off

    @staticmethod
    def _polyline(draw: ImageDraw.ImageDraw, uv: np.ndarray, color: tuple, width: int) -> None:
        """A polyline through the finite points (m, 2), broken where a point is not finite."""
        ok = np.all(np.isfinite(uv), axis=1)
        if not ok.any():
            return
        breaks = np.flatnonzero(np.diff(ok.astype(np.int8)))
        for run in np.split(np.arange(len(uv)), breaks + 1):
            if ok[run[0]] and len(run) > 1:
                draw.line(uv[run].ravel().tolist(), fill=color, width=width)

    def _marker(self, draw: ImageDraw.ImageDraw, name: str, at: np.ndarray, color: tuple) -> None:
        poly = self.markers[name] + at[:2]
        if name == "ref":  # an unfilled 'x': two strokes
            width = self._width(1.0)
            draw.line([tuple(poly[0]), tuple(poly[1])], fill=color, width=width)
            draw.line([tuple(poly[2]), tuple(poly[3])], fill=color, width=width)
        else:
            draw.polygon([tuple(p) for p in poly.tolist()], fill=color, outline=color)

    # ------------------------------------------------------------------------------------------- frames

    def draw(self, k: int, failed_here: bool | None = None) -> Image.Image:
        """Row ``k`` of the run as an RGB image; ``failed_here`` as for :meth:`Scene.draw`."""
        d, lay, col = self.data, self.layout, self.colors
        k = int(min(max(k, 0), len(d.time) - 1))
        if failed_here is None:
            failed_here = d.status != "completed" and k == len(d.time) - 1
        x, y, z = (float(v) for v in d.pose[k, :3])
        drawn = d.drawn_pose(k, self.magnify)
        far = FAR * self._room_size
        finite = bool(np.all(np.isfinite(drawn)) and np.all(np.abs(drawn[:3]) <= far))
        img = self.background.copy()
        draw = ImageDraw.Draw(img, "RGBA")
        # the travelled path
        rows = np.r_[np.arange(0, k, self._stride), k]
        trail = np.array(d.pose[rows, :3], dtype=float)
        trail[np.abs(trail) > far] = np.nan
        self._polyline(draw, lay.project(trail)[:, :2], col["trail"], self._width(TRAIL_LW))
        p = np.array([x, y, z])
        if finite:
            R = rotation(*drawn[3:])
            body = p + self.body_local @ R.T  # plate polygon, payload box, plate centre [m]
            world = lay.project(body)
            attach = lay.project(p + self.attach_local @ R.T)
        # the cables and their labels
        tensions = d.tensions(k)
        states = d.cable_states(k) if tensions is not None else ["taut"] * d.geometry.ncables
        if finite:
            for i, state in enumerate(states):
                a, b = self.anchors[i, :2], attach[i, :2]
                if state == "slack":
                    self._dashed(draw, a, b, col["slack"], SLACK_LW)
                elif state == "max":
                    draw.line([tuple(a), tuple(b)], fill=col["max"], width=self._width(MAX_LW))
                else:
                    color = self.tension_color(float(tensions[i])) if tensions is not None else col["untensioned"]
                    draw.line([tuple(a), tuple(b)], fill=color, width=self._width(CABLE_LW))
            for i, state in enumerate(states):
                if state in ("slack", "max"):
                    mid = self.anchors[i, :2] + 0.55 * (attach[i, :2] - self.anchors[i, :2])
                    self.text["label"].draw(draw, tuple(mid), state, "ls",
                                            col["slack"] if state == "slack" else col["max"])
            # the payload box (faces back to front), the rod, the plate
            plate, box = world[: self.n_plate], world[self.n_plate: self.n_plate + 8]
            # the rod as Scene draws it: from the plate centre to (x, y of the box's lower face, z of its upper)
            box3 = body[self.n_plate: self.n_plate + 8]
            rod = lay.project(np.array([body[-1], [box3[:4, 0].mean(), box3[:4, 1].mean(), box3[4:, 2].mean()]]))
            draw.line([tuple(rod[0, :2]), tuple(rod[1, :2])], fill=col["rod"], width=self._width(ROD_LW))
            depth = box[self._faces, 2].mean(axis=1)
            for f in np.argsort(-depth, kind="stable"):  # back to front
                draw.polygon(box[self._faces[f], :2].ravel().tolist(), fill=col["box"], outline=col["box_edge"],
                             width=self._width(BOX_LW))
            draw.polygon([tuple(q) for q in plate[:, :2].tolist()], fill=col["plate"], outline=col["plate_edge"],
                         width=self._width(PLATE_LW))
            self._marker(draw, "com", lay.project(p)[0], col["trail"])
        if d.desired is not None and np.all(np.isfinite(d.desired[k])) and np.all(np.abs(d.desired[k]) <= far):
            self._marker(draw, "ref", lay.project(d.desired[k])[0], col["black"])
        if failed_here and finite:
            self._marker(draw, "fail", lay.project(p)[0], col["fail"])
        # the tension bars
        if tensions is not None:
            label = self.text["label"]
            for i in range(d.geometry.ncables):
                value = float(tensions[i])
                shown = value if math.isfinite(value) else 0.0
                width = max(0.0, min(shown, self._bar_max))
                state = states[i]
                color = col.get(state) if state in ("slack", "max") else self.tension_color(shown)
                u0, v0 = lay.bars @ np.array([0.0, i - 0.3, 1.0])
                u1, v1 = lay.bars @ np.array([width, i + 0.3, 1.0])
                if u1 - u0 >= 0.5:
                    draw.rectangle([u0, min(v0, v1), u1 - 1, max(v0, v1)], fill=color)
                inside = shown > 0.55 * d.tension_max
                tx = min(shown, self._bar_max) - 6.0 if inside else max(0.0, shown) + 6.0
                tu, tv = lay.bars @ np.array([tx, float(i), 1.0])
                text = f"{value:.1f} N" + {"slack": " slack", "max": " max"}.get(state, "")
                label.draw(draw, (tu, tv), text, "rm" if inside else "lm", col["white"] if inside else col["black"])
        # the texts
        self.text["clock"].draw(draw, lay.clock_xy, f"t = {d.time[k]:7.3f} s / {self._stop} s", "ra", col["black"])
        for j, line in enumerate(d.tilt_text(k).split("\n")):
            self.text["tilt"].draw(draw, (lay.tilt_xy[0], lay.tilt_xy[1] + j * self._tilt_step), line, "ra",
                                   col["black"])
        if failed_here:
            self._banner(draw)
        return img

    def banner_text(self) -> str:
        """The failure banner's text (wrapped lines), as Scene writes it."""
        d = self.data
        t_fail = d.failure_time if d.failure_time is not None else d.end_time
        text = f"{d.status.upper()} at t = {t_fail:.6g} s" + (f": {d.reason}" if d.reason else "")
        text = textwrap.shorten(text, 2 * BANNER_WIDTH - 4, placeholder=" ...")
        return textwrap.fill(text, BANNER_WIDTH)

    def _banner(self, draw: ImageDraw.ImageDraw) -> None:
        font = self.fonts["banner"]
        text = self.banner_text()
        u, v = self.layout.banner_xy
        box = draw.multiline_textbbox((u, v), text, font=font, anchor="ld")
        pad = 0.4 * BANNER_PT * self.pt
        draw.rounded_rectangle([box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad], radius=pad,
                               fill=self.colors["fail"])
        draw.multiline_text((u, v), text, font=font, anchor="ld", fill=self.colors["white"])

    def rgb(self, k: int, failed_here: bool | None = None) -> np.ndarray:
        """Row ``k`` as an (h, w, 3) uint8 array."""
        return np.asarray(self.draw(k, failed_here))
