"""Animations of a recorded run: GIF, a self-contained HTML player, MP4 (ffmpeg, where installed).

Frames are drawn by :class:`cdpr_cosim.viz.raster.FastScene` (the default renderer: the static scene rendered
once by matplotlib, what moves drawn by Pillow) or, with ``renderer="matplotlib"``, by
:class:`cdpr_cosim.viz.scene.Scene` (every frame through matplotlib, about 7x slower). Frame j shows the
recorded row nearest to t_j = t0 + j * speed / fps, for j = 0 .. floor((t1 - t0) * fps / speed) (t0, t1 from
``--from`` / ``--to``, default the whole run); a run that failed or was interrupted ends on its last recorded
row (one more frame when that row is not on the grid), with the failure marked. Playback runs at ``fps``
frames per second, so one second of video shows ``speed`` seconds of the run.

Formats, by the output file's suffix:

- ``.gif``: every frame mapped to one 255-colour palette (made once from the first frame, the tension colour
  map and the marking colours), frame duration round(1000 / fps) ms (GIF counts in 1/100 s, so 25 fps is
  exact, 30 fps plays at 1/0.03 s). The fast renderer streams it: each frame stores the box of what changed,
  unchanged pixels transparent, drawn by up to two forked processes (the same bytes with one);
- ``.html``: one file, no network. Default: :mod:`cdpr_cosim.viz.player`, the robot drawn in the browser from
  the recorded rows (at most :data:`~cdpr_cosim.viz.player.MAX_PLAYER_FRAMES` frames, decimated beyond and
  stated); with the matplotlib renderer the frames as palette PNGs in data URIs (at most
  :data:`MAX_IMAGE_PLAYER_FRAMES`) and a small player;
- ``.mp4``: H.264 through the ``ffmpeg`` program (matplotlib's ``animation.ffmpeg_path``), raw RGB frames piped
  to it, refused with a clear message when it is not installed.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import shutil
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_cosim.errors import UserError
from cdpr_cosim.viz.gif import palette_image, write_fast_gif
from cdpr_cosim.viz.player import MAX_PLAYER_FRAMES, decimation, write_player
from cdpr_cosim.viz.raster import FastScene
from cdpr_cosim.viz.scene import RunData, Scene

FORMATS = {".gif": "gif", ".html": "html", ".htm": "html", ".mp4": "mp4"}
DEFAULT_FPS = 25
MAX_FRAMES = 20_000
RENDERERS = ("fast", "matplotlib")
#: the most frames the matplotlib renderer embeds as images in an HTML player (about 26 kB each)
MAX_IMAGE_PLAYER_FRAMES = 2000


class AnimationError(UserError, ValueError):
    """A request that cannot be animated as asked (one-line message)."""


@dataclass
class AnimationResult:
    """What :func:`animate` wrote: the file, its frames and how long it took [s]."""

    path: Path
    format: str
    frames: int
    fps: float
    speed: float
    t0: float
    t1: float
    render_s: float = 0.0
    total_s: float = 0.0
    bytes: int = 0
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        per_frame = 1e3 * self.render_s / max(self.frames, 1)
        return (f"{self.path}: {self.frames} frames at {self.fps:g} fps ({self.frames / self.fps:.1f} s of video for "
                f"t = {self.t0:g} .. {self.t1:g} s, speed x{self.speed:g}), {self.bytes / 1e6:.2f} MB, in "
                f"{self.total_s:.1f} s ({per_frame:.0f} ms per frame)")


def output_format(path: Path) -> str:
    """``gif``, ``html`` or ``mp4`` from the file's suffix; :class:`AnimationError` otherwise."""
    fmt = FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise AnimationError(f"{path}: unknown animation format '{Path(path).suffix}' (valid: .gif, .html, .mp4)")
    return fmt


def ffmpeg_path() -> str | None:
    """The ffmpeg program matplotlib would use, or None when it is not installed."""
    import matplotlib

    return shutil.which(matplotlib.rcParams["animation.ffmpeg_path"])


def frame_rows(time_s: np.ndarray, t0: float, t1: float, fps: float, speed: float,
               include_end: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(rows (m,), frame times (m,)): the row nearest to each frame time t0 + j * speed / fps <= t1 of the
    recorded times ``time_s`` (increasing); with ``include_end`` the last row up to t1 is added when the grid
    misses it (the end of a failed run)."""
    time_s = np.asarray(time_s, dtype=float)
    dt = speed / fps
    n = int(math.floor((t1 - t0) / dt + 1e-9)) + 1
    times = t0 + np.arange(n) * dt
    right = np.clip(np.searchsorted(time_s, times), 0, len(time_s) - 1)
    left = np.clip(right - 1, 0, len(time_s) - 1)
    rows = np.where(np.abs(time_s[left] - times) <= np.abs(time_s[right] - times), left, right)
    if include_end:
        last = int(np.searchsorted(time_s, t1 + 1e-9 * max(1.0, abs(t1)), side="right")) - 1
        if last > rows[-1]:
            rows, times = np.append(rows, last), np.append(times, time_s[last])
    return rows, times


def check_output(path: Path) -> None:
    """Create the parent directory and make sure a file can be written there; :class:`AnimationError` with
    one line otherwise (before anything is drawn)."""
    path = Path(path)
    if path.is_dir():
        raise AnimationError(f"{path}: is a directory; give a file name ending in .gif, .html or .mp4")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = path.with_name(f".{path.name}.probe{os.getpid()}")
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise AnimationError(f"{path}: cannot write there ({exc.strerror or exc})") from None


def _frames(scene: Scene, rows: np.ndarray, failed_last: bool, on_frame: Callable[[], None]) -> Iterator[np.ndarray]:
    """RGBA arrays of the frames, drawn one at a time."""
    for j, k in enumerate(rows):
        scene.draw(int(k), failed_here=failed_last and j == len(rows) - 1)
        yield scene.rgba()
        on_frame()


def _write_gif(frames: Iterator[np.ndarray], path: Path, fps: float, scene: Scene) -> None:
    from PIL import Image

    first = next(frames)
    palette = palette_image(first, scene)

    def to_p(rgba: np.ndarray):  # noqa: ANN202
        return Image.fromarray(rgba[:, :, :3]).quantize(palette=palette, dither=Image.Dither.NONE)

    head = to_p(first)
    head.save(path, format="GIF", save_all=True, append_images=(to_p(f) for f in frames),
              duration=max(10, round(1000.0 / fps)), loop=0)


def _write_mp4(frames: Iterator[np.ndarray], path: Path, fps: float) -> None:
    program = ffmpeg_path()
    first = next(frames)
    h, w = first.shape[:2]
    command = [program, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
               "-r", f"{fps:g}", "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-f", "mp4", str(path)]
    proc = subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.stdin.write(np.ascontiguousarray(first[:, :, :3]).tobytes())
        for frame in frames:
            proc.stdin.write(np.ascontiguousarray(frame[:, :, :3]).tobytes())
        proc.stdin.close()
    except BrokenPipeError:
        pass
    finally:
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        code = proc.wait()
    if code != 0:
        raise AnimationError(f"{path}: ffmpeg failed (exit status {code}): {' '.join(err.split())[:200]}")


def _fast_rgb_frames(scene: FastScene, rows: np.ndarray, failed_last: bool,
                     on_frames: Callable[[int], None]) -> Iterator[np.ndarray]:
    for j, k in enumerate(rows):
        yield scene.rgb(int(k), failed_last and j == len(rows) - 1)
        on_frames(1)


PLAYER = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1em; color: #222; }}
#frame {{ border: 1px solid #ccc; display: block; max-width: 100%; height: auto; }}
.controls {{ margin: 0.5em 0; display: flex; gap: 0.6em; align-items: center; flex-wrap: wrap; }}
#slider {{ width: min(60vw, 560px); }}
.caption {{ color: #555; font-size: 0.9em; max-width: 60em; }}
</style></head>
<body>
<h2>{title}</h2>
<img id="frame" width="{width}" height="{height}" alt="frame of the animation">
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
<script id="frames" type="application/json">{frames}</script>
<script>
"use strict";
const FRAMES = JSON.parse(document.getElementById("frames").textContent);
const TIMES = {times};
const FPS = {fps};
const img = document.getElementById("frame"), slider = document.getElementById("slider");
const label = document.getElementById("label"), playButton = document.getElementById("play");
let current = 0, timer = null;
function show(j) {{
  current = Math.max(0, Math.min(FRAMES.length - 1, j));
  img.src = FRAMES[current];
  slider.value = current;
  label.textContent = "frame " + (current + 1) + " / " + FRAMES.length + ", t = " + TIMES[current].toFixed(3) + " s";
}}
function stop() {{
  if (timer !== null) {{ clearInterval(timer); timer = null; }}
  playButton.innerHTML = "&#9654; play";
}}
function play() {{
  stop();
  const rate = parseFloat(document.getElementById("rate").value);
  if (current >= FRAMES.length - 1) show(0);
  timer = setInterval(function () {{
    if (current >= FRAMES.length - 1) {{
      if (document.getElementById("loop").checked) show(0); else stop();
    }} else show(current + 1);
  }}, 1000 / (FPS * rate));
  playButton.innerHTML = "&#10074;&#10074; pause";
}}
playButton.onclick = function () {{ if (timer === null) play(); else stop(); }};
document.getElementById("prev").onclick = function () {{ stop(); show(current - 1); }};
document.getElementById("next").onclick = function () {{ stop(); show(current + 1); }};
document.getElementById("rate").onchange = function () {{ if (timer !== null) play(); }};
slider.oninput = function () {{ stop(); show(parseInt(slider.value, 10)); }};
show(0);
</script>
</body></html>
"""


def _write_html(frames: Iterator[np.ndarray], path: Path, fps: float, scene: Scene, times: np.ndarray,
                title: str, caption: str) -> None:
    from PIL import Image

    first = next(frames)
    palette = palette_image(first, scene)
    h, w = first.shape[:2]

    def uri(rgba: np.ndarray) -> str:
        buf = io.BytesIO()
        Image.fromarray(rgba[:, :, :3]).quantize(palette=palette, dither=Image.Dither.NONE).save(buf, format="PNG")
        return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")

    uris = [uri(first)]
    uris.extend(uri(f) for f in frames)
    text = PLAYER.format(title=html.escape(title), width=w, height=h, last=len(uris) - 1,
                         caption=html.escape(caption), frames=json.dumps(uris),
                         times=json.dumps([round(float(t), 6) for t in times]), fps=json.dumps(float(fps)))
    path.write_text(text, encoding="utf-8")


def animate(data: RunData, out: Path, fps: float = DEFAULT_FPS, speed: float = 1.0, t_from: float | None = None,
            t_to: float | None = None, magnify: float = 1.0, progress: bool = False, renderer: str = "fast",
            workers: int | None = None) -> AnimationResult:
    """Write the animation of ``data`` to ``out`` (format by suffix, see the module docstring).

    ``fps`` frames per second of video (> 0), ``speed`` seconds of the run per second of video (> 0),
    ``t_from`` / ``t_to`` [s] the part of the run (default all of it; ``t_to`` beyond the last recorded time
    of a failed run ends at the failure, with a note), ``magnify`` the factor on alpha and beta as drawn,
    ``renderer`` ``"fast"`` (:class:`~cdpr_cosim.viz.raster.FastScene`) or ``"matplotlib"`` (every frame drawn
    by :class:`~cdpr_cosim.viz.scene.Scene`, the renderer before it), ``workers`` the processes drawing a fast
    GIF (default :func:`gif_workers`). Raises :class:`AnimationError` (one line) for a request that cannot be
    done, before drawing anything.
    """
    t_start = time.perf_counter()
    out = Path(out)
    fmt = output_format(out)
    if renderer not in RENDERERS:
        raise AnimationError(f"--renderer: unknown renderer '{renderer}' (valid: {', '.join(RENDERERS)})")
    if not (math.isfinite(fps) and fps > 0):
        raise AnimationError(f"--fps: must be > 0, got {fps:g}")
    if not (math.isfinite(speed) and speed > 0):
        raise AnimationError(f"--speed: must be > 0, got {speed:g}")
    if not (math.isfinite(magnify) and magnify > 0):
        raise AnimationError(f"--magnify: must be > 0, got {magnify:g}")
    if fmt == "mp4" and ffmpeg_path() is None:
        raise AnimationError(f"{out}: MP4 needs the ffmpeg program, which is not installed here (e.g. apt-get "
                             "install ffmpeg); write .gif or .html instead")
    first, last = float(data.time[0]), data.end_time
    t0 = first if t_from is None else float(t_from)
    t1 = last if t_to is None else float(t_to)
    notes = []
    if not first <= t0 <= last:
        raise AnimationError(f"--from: {t0:g} s is outside the recorded times {first:g} .. {last:g} s")
    if t1 > last:
        notes.append(f"--to {t1:g} s is after the last recorded time: the animation ends at t = {last:g} s"
                     + (f" (the run {data.status} there)" if data.status != "completed" else ""))
        t1 = last
    if not t1 > t0:
        raise AnimationError(f"--to: {t1:g} s must be after --from {t0:g} s")
    partial = data.status != "completed"
    frames = math.floor((t1 - t0) * fps / speed + 1e-9) + 1  # counted before any frame grid is allocated
    grid_fps = fps
    player = fmt == "html" and renderer == "fast"
    if player and frames > MAX_PLAYER_FRAMES:  # the browser player keeps every m-th frame of the grid
        m = decimation(frames)
        grid_fps = fps / m
        kept = math.floor((t1 - t0) * grid_fps / speed + 1e-9) + 1
        notes.append(f"the player holds {kept} frames, one in every {m} of the {frames} at {fps:g} fps (at most "
                     f"{MAX_PLAYER_FRAMES}: rows decimated; it plays at the same speed)")
        frames = kept
    elif fmt == "html" and frames > MAX_IMAGE_PLAYER_FRAMES:
        raise AnimationError(f"{frames} frames would be embedded as images (more than {MAX_IMAGE_PLAYER_FRAMES}, "
                             "about 26 kB each): use the default renderer, which draws the robot in the browser")
    if frames > MAX_FRAMES:
        raise AnimationError(f"{frames:.4g} frames would be drawn (more than {MAX_FRAMES}): lower --fps, raise "
                             "--speed or shorten --from/--to")
    rows, times = frame_rows(data.time, t0, t1, grid_fps, speed, include_end=partial)
    if len(rows) > MAX_FRAMES:
        raise AnimationError(f"{len(rows)} frames would be drawn (more than {MAX_FRAMES}): lower --fps, raise "
                             "--speed or shorten --from/--to")
    check_output(out)
    failed_last = partial and int(rows[-1]) == len(data.time) - 1
    fast = renderer == "fast"
    scene = FastScene(data, magnify=magnify, speed=speed) if fast else Scene(data, magnify=magnify, speed=speed)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(rows), unit="frame", delay=1.0, desc=f"animate {out.name}", leave=False, disable=None)
    render = [0.0]
    tick = [time.perf_counter()]

    def on_frames(count: int) -> None:
        now = time.perf_counter()
        render[0] += now - tick[0]
        tick[0] = now
        if bar is not None:
            bar.update(count)

    def on_frame() -> None:
        on_frames(1)

    tmp = out.with_name(f".{out.stem}.tmp{os.getpid()}{out.suffix}")
    title = f"{data.name}: {data.status}" + (f" at t = {data.end_time:g} s" if partial else "")
    caption = (f"{len(rows)} frames at {grid_fps:g} fps, t = {t0:g} .. {float(times[-1]):g} s of the run, "
               f"playback x{speed:g}"
               + (f" (rows decimated: one frame in every {round(fps / grid_fps)} of {fps:g} fps)"
                  if grid_fps != fps else "")
               + (f"; sway magnified: alpha, beta drawn x{magnify:g}" if magnify != 1.0 else "")
               + (f"; {data.status}: {data.reason}" if partial else "")
               + ". Cables coloured by tension (limits on the bar panel); slack cables dashed grey, cables at the "
               "upper limit red.")
    try:
        if fast and fmt == "gif":
            write_fast_gif(scene, rows, failed_last, tmp, fps, on_frames, workers)
        elif player:
            write_player(scene, rows, times, failed_last, tmp, speed, title, caption)
            on_frames(len(rows))
        else:
            frames = (_fast_rgb_frames(scene, rows, failed_last, on_frames) if fast
                      else _frames(scene, rows, failed_last, on_frame))
            if fmt == "gif":
                _write_gif(frames, tmp, fps, scene)
            elif fmt == "mp4":
                _write_mp4(frames, tmp, fps)
            else:
                _write_html(frames, tmp, fps, scene, times, title, caption)
        os.replace(tmp, out)
    except OSError as exc:
        raise AnimationError(f"{out}: cannot write ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)
        if bar is not None:
            bar.close()
    return AnimationResult(out, fmt, len(rows), grid_fps, speed, t0, float(times[-1]), render_s=render[0],
                           total_s=time.perf_counter() - t_start, bytes=out.stat().st_size, notes=notes)


def still(data: RunData, row: int, path: Path | None = None, magnify: float = 1.0,
          failed_here: bool | None = None) -> bytes:
    """One frame (row ``row``, negative counts from the end) as PNG bytes, also written to ``path`` if given."""
    scene = Scene(data, magnify=magnify)
    png = scene.png(row if row >= 0 else len(data.time) + row, failed_here)
    if path is not None:
        Path(path).write_bytes(png)
    return png
