"""The browser player: one self-contained HTML file that draws the robot on a canvas from the recorded poses.

What the file holds (no network, no external script): the static scene of :class:`~cdpr_cosim.viz.raster.FastScene`
as one PNG (room, axes, anchors, reference path, legend, title, notes, the tension panel's axes), the frame
layout (the 3D axes' orthographic projection as a 3 x 4 matrix to pixels, the tension panel's transform, the
body points, colours, line widths and fonts in pixels), and per frame the row's time (float64), the drawn pose,
the position, alpha and beta, the sway (NaN where it is not measured), the tensions and the reference point
(float32), the cable states (uint8), all base64 in one JSON object. A small canvas 2D renderer in inline
JavaScript draws what :class:`FastScene` draws, in the same order, from the same rows: path, cables (coloured by
tension, slack dashed, saturated thick red, labelled), payload box, rod, plate, CoM, reference point, failure
mark and banner, tension bars and values, clock, tilt and sway. Controls: play/pause, step, a time slider,
playback rate, loop. Playback follows the run's clock (``speed`` run seconds per second, times the rate), so a
player whose rows were decimated plays at the same speed with fewer frames.

At most :data:`MAX_PLAYER_FRAMES` frames: beyond, every m-th frame of the requested grid is kept (and the
failure row), stated in the caption and the notes. Every run-controlled string (name, status, reason) enters
the page escaped: html.escape in the markup, JSON with ``<``, ``>``, ``&`` as \\u escapes inside the script
element, and on the canvas as text (fillText), never as markup.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np
from matplotlib.colors import to_hex

from cdpr_cosim.viz.raster import (
    CABLE_LW,
    COM_MS,
    MAX_LW,
    PLATE_LW,
    REF_MS,
    ROD_LW,
    SLACK_DASH,
    SLACK_LW,
    TRAIL_LW,
    FastScene,
)
from cdpr_cosim.viz.scene import FAR

#: the most frames a player holds (about 75 bytes each: 6000 frames are under 0.6 MB with the scene)
MAX_PLAYER_FRAMES = 6000
STATE_CODES = {"taut": 0, "slack": 1, "max": 2}


def decimation(frames: int, cap: int = MAX_PLAYER_FRAMES) -> int:
    """m: keep every m-th frame of a grid of ``frames`` so that at most ``cap`` remain (1: all)."""
    return max(1, -(-int(frames) // int(cap)))


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def _safe_json(value: object) -> str:
    """JSON that cannot end the script element it sits in nor open markup (``<``, ``>``, ``&`` escaped)."""
    text = json.dumps(value, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _css(rgba: tuple[int, int, int, int]) -> str:
    r, g, b, a = rgba
    return f"rgba({r},{g},{b},{a / 255:.3f})"


def _background_png(scene: FastScene) -> str:
    buf = io.BytesIO()
    scene.background.quantize(colors=255).save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def player_data(scene: FastScene, rows: np.ndarray, times: np.ndarray, failed_last: bool) -> dict:
    """The JSON object the player draws from (see the module docstring): ``rows`` (m,) the recorded rows shown,
    ``times`` (m,) the frame times [s] (shown on the slider's label), ``failed_last`` whether the last frame is
    the failure."""
    d, lay = scene.data, scene.layout
    rows = np.asarray(rows, dtype=int)
    n = d.geometry.ncables
    m = len(rows)
    room = float(np.max(np.asarray(d.geometry.room, dtype=float)))
    drawn = np.array([d.drawn_pose(int(k), scene.magnify) for k in rows], dtype=float)
    finite = np.all(np.isfinite(drawn), axis=1) & np.all(np.abs(drawn[:, :3]) <= FAR * room, axis=1)
    base = d.tilt_baseline()[rows]
    measured = np.array([d.sway_measured(int(k)) for k in rows])
    sway = np.where(measured[:, None], d.pose[rows, 3:5] - base, np.nan)
    tensions = d.tensions(0) is not None
    per = [drawn, d.pose[rows, 3:5], sway]
    if tensions:
        per.append(np.array([d.tensions(int(k)) for k in rows], dtype=float))
    desired = d.desired is not None
    if desired:
        per.append(d.desired[rows])
    values = np.column_stack(per).astype(np.float32)
    states = np.zeros((m, n + 1), dtype=np.uint8)
    if tensions:
        states[:, :n] = [[STATE_CODES[s] for s in d.cable_states(int(k))] for k in rows]
    states[:, n] = finite
    stride = scene._stride
    trail_rows = np.arange(0, len(d.time), stride)
    trail = np.array(d.pose[trail_rows, :3], dtype=float)
    trail[np.abs(trail) > FAR * room] = np.nan
    stop = d.stop_time if d.stop_time is not None else d.end_time
    pt = lay.pt
    return {
        "width": lay.width, "height": lay.height, "proj": lay.proj.tolist(), "bars": lay.bars.tolist(),
        "clock": list(lay.clock_xy), "tilt": list(lay.tilt_xy), "banner": list(lay.banner_xy),
        "tiltStep": scene._tilt_step, "n": n, "frames": m, "stride": values.shape[1],
        "hasTensions": tensions, "hasDesired": desired,
        "anchors": scene.anchors[:, :2].tolist(), "body": scene.body_local.tolist(), "nPlate": scene.n_plate,
        "faces": scene.box_faces, "attach": scene.attach_local.tolist(),
        "tensionMin": d.tension_min, "tensionMax": d.tension_max, "stop": f"{stop:g}",
        "cmap": [to_hex(np.array(c[:3]) / 255) for c in scene.cmap_lut],
        "colors": {k: _css(v) for k, v in scene.colors.items()},
        "widths": {"trail": TRAIL_LW * pt, "cable": CABLE_LW * pt, "slack": SLACK_LW * pt, "max": MAX_LW * pt,
                   "rod": ROD_LW * pt, "plate": PLATE_LW * pt, "box": 0.5 * pt, "marker": 1.0 * pt},
        "dash": [SLACK_DASH[0] * SLACK_LW * pt, SLACK_DASH[1] * SLACK_LW * pt],
        "markers": {"com": (COM_MS + 1.0) / 2.0 * pt, "ref": REF_MS / 2.0 * pt, "fail": scene.markers["fail"].tolist()},
        "fonts": {"clock": f"{scene.fonts['clock'].size:.2f}px 'DejaVu Sans Mono', monospace",
                  "tilt": f"{scene.fonts['tilt'].size:.2f}px 'DejaVu Sans Mono', monospace",
                  "label": f"{scene.fonts['label'].size:.2f}px 'DejaVu Sans', sans-serif",
                  "banner": f"bold {scene.fonts['banner'].size:.2f}px 'DejaVu Sans', sans-serif"},
        "bannerPad": 0.4 * scene.fonts["banner"].size,
        "failedLast": bool(failed_last), "bannerText": scene.banner_text() if failed_last else "",
        "time": _b64(d.time[rows].astype("<f8")), "frameTime": _b64(np.asarray(times, dtype="<f8")),
        "values": _b64(values.astype("<f4")), "states": _b64(states),
        "trail": _b64(trail.astype("<f4")), "trailRows": len(trail_rows), "row": _b64(rows.astype("<i4")),
    }


PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<meta http-equiv="Content-Security-Policy"
 content="default-src 'none'; img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'">
<style>
body {{ font-family: system-ui, sans-serif; margin: 1em; color: #222; }}
#view {{ border: 1px solid #ccc; display: block; max-width: 100%; height: auto; }}
.controls {{ margin: 0.5em 0; display: flex; gap: 0.6em; align-items: center; flex-wrap: wrap; }}
#slider {{ width: min(60vw, 560px); }}
.caption {{ color: #555; font-size: 0.9em; max-width: 60em; }}
#error {{ color: #b00; }}
</style></head>
<body>
<h2>{title}</h2>
<img id="scene" hidden alt="" src="{background}">
<canvas id="view" width="{width}" height="{height}">the robot, drawn by the script of this page</canvas>
<div class="controls">
<button id="play" type="button">&#9654; play</button>
<button id="prev" type="button">&#9664;&#9664;</button><button id="next" type="button">&#9654;&#9654;</button>
<input id="slider" type="range" min="0" max="{last}" value="0" aria-label="frame">
<span id="label"></span>
<label>playback <select id="rate"><option value="0.25">x0.25</option><option value="0.5">x0.5</option>
<option value="1" selected>x1</option><option value="2">x2</option><option value="4">x4</option></select></label>
<label><input id="loop" type="checkbox" checked> loop</label>
</div>
<p class="caption">{caption}</p>
<p id="error"></p>
<script id="run" type="application/json">{data}</script>
<script>
{script}
</script>
</body></html>
"""

SCRIPT = r""""use strict";
window.addEventListener("error", function (e) {
  document.body.setAttribute("data-error", String(e.message));
  document.getElementById("error").textContent = "error: " + e.message;
});
const D = JSON.parse(document.getElementById("run").textContent);
function bytes(b64) {
  const s = atob(b64), out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
  return out;
}
function f64(b64) { const b = bytes(b64), v = new DataView(b.buffer), o = new Float64Array(b.length / 8);
  for (let i = 0; i < o.length; i++) o[i] = v.getFloat64(8 * i, true); return o; }
function f32(b64) { const b = bytes(b64), v = new DataView(b.buffer), o = new Float32Array(b.length / 4);
  for (let i = 0; i < o.length; i++) o[i] = v.getFloat32(4 * i, true); return o; }
function i32(b64) { const b = bytes(b64), v = new DataView(b.buffer), o = new Int32Array(b.length / 4);
  for (let i = 0; i < o.length; i++) o[i] = v.getInt32(4 * i, true); return o; }
const TIME = f64(D.time), FT = f64(D.frameTime), V = f32(D.values), S = bytes(D.states), ROW = i32(D.row);
const TRAIL = f32(D.trail), N = D.n, M = D.frames, W = D.stride;
const canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
const sceneImg = document.getElementById("scene");
const P = D.proj;
function project(x, y, z) {
  return [P[0][0] * x + P[0][1] * y + P[0][2] * z + P[0][3], P[1][0] * x + P[1][1] * y + P[1][2] * z + P[1][3],
          P[2][0] * x + P[2][1] * y + P[2][2] * z + P[2][3]];
}
function barPx(t, i) {
  const B = D.bars;
  return [B[0][0] * t + B[0][1] * i + B[0][2], B[1][0] * t + B[1][1] * i + B[1][2]];
}
function rotation(a, b, g) {
  const sa = Math.sin(a), ca = Math.cos(a), sb = Math.sin(b), cb = Math.cos(b), sg = Math.sin(g), cg = Math.cos(g);
  return [[cb * cg, cg * sa * sb - ca * sg, ca * cg * sb + sa * sg],
          [cb * sg, ca * cg + sa * sb * sg, -cg * sa + ca * sb * sg],
          [-sb, cb * sa, ca * cb]];
}
function world(p, R, q) {
  return [p[0] + R[0][0] * q[0] + R[0][1] * q[1] + R[0][2] * q[2],
          p[1] + R[1][0] * q[0] + R[1][1] * q[1] + R[1][2] * q[2],
          p[2] + R[2][0] * q[0] + R[2][1] * q[1] + R[2][2] * q[2]];
}
function deg(rad) {
  if (!isFinite(rad)) return (rad > 0 ? "+inf" : rad < 0 ? "-inf" : "nan").padStart(8) + "\u00b0";
  const d = rad * 180 / Math.PI, s = d < 0 || Object.is(d, -0) ? "-" : "+";
  const body = Math.abs(d) < 1e4 ? Math.abs(d).toFixed(3) : Math.abs(d).toPrecision(2);
  return (s + body).padStart(8) + "\u00b0";
}
function tensionColor(t) {
  const span = D.tensionMax - D.tensionMin;
  let x = span > 0 ? (t - D.tensionMin) / span : 0;
  x = isFinite(x) ? Math.min(Math.max(x, 0), 1) : 0;
  return D.cmap[Math.round(x * 255)];
}
function line(pts, color, width, dash) {
  ctx.beginPath();
  ctx.moveTo(pts[0][0], pts[0][1]);
  for (let i = 1; i < pts.length; i++) ctx.lineTo(pts[i][0], pts[i][1]);
  ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []); ctx.stroke(); ctx.setLineDash([]);
}
function polygon(pts, fill, edge, width) {
  ctx.beginPath();
  ctx.moveTo(pts[0][0], pts[0][1]);
  for (let i = 1; i < pts.length; i++) ctx.lineTo(pts[i][0], pts[i][1]);
  ctx.closePath(); ctx.fillStyle = fill; ctx.fill();
  if (edge) { ctx.strokeStyle = edge; ctx.lineWidth = width; ctx.stroke(); }
}
function text(s, x, y, font, color, align, baseline) {
  ctx.font = font; ctx.fillStyle = color; ctx.textAlign = align; ctx.textBaseline = baseline; ctx.fillText(s, x, y);
}
function draw(j) {
  const C = D.colors, Wd = D.widths, o = j * W, last = j === M - 1;
  const k = ROW[j], st = S.subarray(j * (N + 1), (j + 1) * (N + 1)), finite = st[N] === 1;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.drawImage(sceneImg, 0, 0);
  // the travelled path: trail points before this row, then this row's position
  const path = [];
  for (let i = 0; i < D.trailRows && i * D.trailStride < k; i++) {
    const x = TRAIL[3 * i], y = TRAIL[3 * i + 1], z = TRAIL[3 * i + 2];
    path.push(isFinite(x) && isFinite(y) && isFinite(z) ? project(x, y, z) : null);
  }
  const px = V[o], py = V[o + 1], pz = V[o + 2];
  path.push(finite ? project(px, py, pz) : null);
  let runStart = 0;
  for (let i = 0; i <= path.length; i++) {
    if (i === path.length || path[i] === null) {
      if (i - runStart > 1) line(path.slice(runStart, i), C.trail, Wd.trail);
      runStart = i + 1;
    }
  }
  const tens = D.hasTensions ? V.subarray(o + 10, o + 10 + N) : null;
  let attach = null, body = null;
  if (finite) {
    const R = rotation(V[o + 3], V[o + 4], V[o + 5]), p = [px, py, pz];
    attach = D.attach.map(q => project(...world(p, R, q)));
    body = D.body.map(q => world(p, R, q));
    for (let i = 0; i < N; i++) {
      const a = D.anchors[i], b = attach[i], s = st[i];
      if (s === 1) line([a, b], C.slack, Wd.slack, D.dash);
      else if (s === 2) line([a, b], C.max, Wd.max);
      else line([a, b], tens ? tensionColor(tens[i]) : C.untensioned, Wd.cable);
    }
    for (let i = 0; i < N; i++) {
      if (st[i] === 0) continue;
      const a = D.anchors[i], b = attach[i];
      text(st[i] === 1 ? "slack" : "max", a[0] + 0.55 * (b[0] - a[0]), a[1] + 0.55 * (b[1] - a[1]), D.fonts.label,
           st[i] === 1 ? C.slack : C.max, "left", "alphabetic");
    }
    const np = D.nPlate, box3 = body.slice(np, np + 8), top = body[body.length - 1];
    const mean = (pts, c) => pts.reduce((s, q) => s + q[c], 0) / pts.length;
    const rodEnd = [mean(box3.slice(0, 4), 0), mean(box3.slice(0, 4), 1), mean(box3.slice(4), 2)];
    line([project(...top), project(...rodEnd)], C.rod, Wd.rod);
    const box = box3.map(q => project(...q));
    const faces = D.faces.map(f => [f, f.reduce((s, i) => s + box[i][2], 0) / f.length]);
    faces.sort((u, v) => v[1] - u[1]);  // back to front
    for (const [f] of faces) polygon(f.map(i => box[i]), C.box, C.box_edge, Wd.box);
    polygon(body.slice(0, np).map(q => project(...q)), C.plate, C.plate_edge, Wd.plate);
    const c = project(px, py, pz);
    ctx.beginPath(); ctx.arc(c[0], c[1], D.markers.com, 0, 2 * Math.PI); ctx.fillStyle = C.trail; ctx.fill();
  }
  if (D.hasDesired) {
    const q = o + 10 + (D.hasTensions ? N : 0), x = V[q], y = V[q + 1], z = V[q + 2];
    if (isFinite(x) && isFinite(y) && isFinite(z)) {
      const c = project(x, y, z), h = D.markers.ref;
      line([[c[0] - h, c[1] - h], [c[0] + h, c[1] + h]], C.black, Wd.marker);
      line([[c[0] - h, c[1] + h], [c[0] + h, c[1] - h]], C.black, Wd.marker);
    }
  }
  if (last && D.failedLast && finite) {
    const c = project(px, py, pz);
    polygon(D.markers.fail.map(q => [c[0] + q[0], c[1] + q[1]]), C.fail, C.fail, 1);
  }
  if (tens) {
    for (let i = 0; i < N; i++) {
      const value = tens[i], shown = isFinite(value) ? value : 0, s = st[i];
      const width = Math.max(0, Math.min(shown, D.tensionMax * 1.08));
      const [u0, v0] = barPx(0, i - 0.3), [u1, v1] = barPx(width, i + 0.3);
      ctx.fillStyle = s === 1 ? C.slack : s === 2 ? C.max : tensionColor(shown);
      ctx.fillRect(u0, Math.min(v0, v1), u1 - u0, Math.abs(v1 - v0));
      const inside = shown > 0.55 * D.tensionMax;
      const tx = inside ? Math.min(shown, D.tensionMax * 1.08) - 6 : Math.max(0, shown) + 6;
      const [tu, tv] = barPx(tx, i);
      const label = (isFinite(value) ? value.toFixed(1) : String(value).toLowerCase()) + " N"
        + (s === 1 ? " slack" : s === 2 ? " max" : "");
      text(label, tu, tv, D.fonts.label, inside ? C.white : C.black, inside ? "right" : "left", "middle");
    }
  }
  const t = TIME[j];
  text("t = " + t.toFixed(3).padStart(7) + " s / " + D.stop + " s", D.clock[0], D.clock[1], D.fonts.clock, C.black,
       "right", "top");
  const a = V[o + 6], b = V[o + 7], sa = V[o + 8], sb = V[o + 9];
  const sw = v => isFinite(v) ? deg(v) : "-".padStart(8) + " ";
  text("tilt \u03b1 = " + deg(a) + "  sway " + sw(sa), D.tilt[0], D.tilt[1], D.fonts.tilt, C.black, "right", "top");
  text("     \u03b2 = " + deg(b) + "  sway " + sw(sb), D.tilt[0], D.tilt[1] + D.tiltStep, D.fonts.tilt, C.black,
       "right", "top");
  if (last && D.failedLast) {
    const lines = D.bannerText.split("\n"), pad = D.bannerPad;
    ctx.font = D.fonts.banner;
    const h = 1.2 * parseFloat(D.fonts.banner.split(" ")[1]);
    const w = Math.max(...lines.map(s => ctx.measureText(s).width));
    const x = D.banner[0], y = D.banner[1] - h * lines.length;
    ctx.fillStyle = C.fail;
    ctx.beginPath();
    if (ctx.roundRect) ctx.roundRect(x - pad, y - pad, w + 2 * pad, h * lines.length + 2 * pad, pad);
    else ctx.rect(x - pad, y - pad, w + 2 * pad, h * lines.length + 2 * pad);
    ctx.fill();
    lines.forEach((s, i) => text(s, x, y + i * h, D.fonts.banner, C.white, "left", "top"));
  }
}
const slider = document.getElementById("slider"), label = document.getElementById("label");
const playButton = document.getElementById("play"), rateBox = document.getElementById("rate");
let current = 0, playing = false, clock = 0, lastWall = null, timer = null;
function show(j) {
  current = Math.max(0, Math.min(M - 1, j));
  draw(current);
  slider.value = current;
  label.textContent = "frame " + (current + 1) + " / " + M + ", t = " + FT[current].toFixed(3) + " s";
}
function frameAt(t) {  // the last frame whose time is at or before t
  let lo = 0, hi = M - 1;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (FT[mid] <= t + 1e-9) lo = mid; else hi = mid - 1; }
  return lo;
}
function tick() {  // every 15 ms of wall time while playing: the run's clock advances by speed x rate
  if (!playing) return;
  const wall = performance.now();
  if (lastWall !== null) clock += (wall - lastWall) / 1000 * D.speed * parseFloat(rateBox.value);
  lastWall = wall;
  if (clock > FT[M - 1]) {
    if (document.getElementById("loop").checked) clock = FT[0];
    else { show(M - 1); pause(); return; }
  }
  const j = frameAt(clock);
  if (j !== current) show(j);
}
function pause() {
  playing = false; playButton.innerHTML = "&#9654; play";
  if (timer !== null) { clearInterval(timer); timer = null; }
}
function play() {
  pause();
  if (current >= M - 1) show(0);
  clock = FT[current]; lastWall = null; playing = true; playButton.innerHTML = "&#10074;&#10074; pause";
  timer = setInterval(tick, 15);
}
playButton.onclick = function () { if (playing) pause(); else play(); };
document.getElementById("prev").onclick = function () { pause(); show(current - 1); };
document.getElementById("next").onclick = function () { pause(); show(current + 1); };
slider.oninput = function () { pause(); show(parseInt(slider.value, 10)); };
function start() {
  const asked = /^#frame=(\d+)$/.exec(window.location.hash);  // a link to one frame: player.html#frame=N (1-based)
  show(asked ? parseInt(asked[1], 10) - 1 : 0);
  // what a test reads (chromium --dump-dom): how many pixels the frame shown drew over the static scene
  try {
    const img = ctx.getImageData(0, 0, canvas.width, canvas.height).data;
    const probe = document.createElement("canvas");
    probe.width = canvas.width; probe.height = canvas.height;
    const pctx = probe.getContext("2d");
    pctx.drawImage(sceneImg, 0, 0);
    const bg = pctx.getImageData(0, 0, canvas.width, canvas.height).data;
    let moved = 0;
    for (let i = 0; i < img.length; i += 4) {
      if (Math.abs(img[i] - bg[i]) + Math.abs(img[i + 1] - bg[i + 1]) + Math.abs(img[i + 2] - bg[i + 2]) > 60) moved++;
    }
    document.body.setAttribute("data-drawn", String(moved));
  } catch (e) { document.body.setAttribute("data-drawn", "unknown"); }
}
if (sceneImg.complete && sceneImg.naturalWidth > 0) start(); else sceneImg.addEventListener("load", start);
"""


def write_player(scene: FastScene, rows: np.ndarray, times: np.ndarray, failed_last: bool, path: Path,
                 speed: float, title: str, caption: str) -> int:
    """Write the player (see the module docstring) to ``path``; returns its size [bytes]."""
    data = player_data(scene, rows, times, failed_last)
    data["speed"] = float(speed)
    data["trailStride"] = scene._stride
    text = PAGE.format(title=html.escape(title), caption=html.escape(caption), background=_background_png(scene),
                       width=scene.layout.width, height=scene.layout.height, last=len(rows) - 1,
                       data=_safe_json(data), script=SCRIPT)
    Path(path).write_text(text, encoding="utf-8")
    return len(text.encode("utf-8"))
