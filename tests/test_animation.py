"""The fast renderer (cdpr_cosim.viz.raster) against the matplotlib scene it replaces, its streamed GIF, and the
sway text of the first frame."""

from __future__ import annotations

import base64
import json
import math
import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mpl_toolkits.mplot3d import proj3d
from PIL import Image

from cdpr_cosim.cli import main
from cdpr_cosim.runs.run import run_scenario
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.viz.animate import animate, frame_rows
from cdpr_cosim.viz.cli import load
from cdpr_cosim.viz.gif import palette_image
from cdpr_cosim.viz.raster import FastScene
from cdpr_cosim.viz.scene import RunData, Scene, rotation

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="module")
def nominal(tmp_path_factory) -> Path:
    """3 s of the paper's move (no plots, no report: fast)."""
    out = tmp_path_factory.mktemp("nominal")
    run_scenario(replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=3.0), out, plots=False)
    return out


@pytest.fixture(scope="module")
def failed(tmp_path_factory) -> Path:
    """The paper's move stopped by a tilt monitor of 12 deg at t = 0.194 s."""
    out = tmp_path_factory.mktemp("failed")
    sc = replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=1.0, tilt_max_deg=12.0)
    assert run_scenario(sc, out, plots=False).results.status == "failed"
    return out


def _mpl_pixels(scene: Scene, points: np.ndarray) -> np.ndarray:
    """(m, 3) base-frame points [m] -> (m, 2) image pixels as matplotlib itself projects them (after a draw)."""
    ax = scene.ax
    xs, ys, _ = proj3d.proj_transform(points[:, 0], points[:, 1], points[:, 2], ax.M)
    uv = ax.transData.transform(np.column_stack([xs, ys]))
    return np.column_stack([uv[:, 0], scene.fig.bbox.height - uv[:, 1]])


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    s = np.clip(((points - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.hypot(*(points - (a + s[:, None] * ab)).T)


# ------------------------------------------------------------------------------------- the fast renderer

def test_the_cables_are_drawn_where_matplotlib_projects_them(nominal: Path) -> None:
    """Every pixel of a cable's colour in a fast frame lies on the segment from its anchor to its attachment
    point (p + R b_i of the recorded pose) as matplotlib's own projection puts them, and the segment is
    covered: the same rows, the same projection."""
    _, _, _, data = load(nominal)
    fast = FastScene(data)
    k = len(data.time) // 2
    frame = fast.rgb(k).astype(int)
    scene = fast.scene
    pose = data.pose[k]
    attach = pose[:3] + np.asarray(data.geometry.attach) @ rotation(*pose[3:]).T
    anchors = np.asarray(data.geometry.anchors, dtype=float)
    a_px, b_px = _mpl_pixels(scene, anchors), _mpl_pixels(scene, attach)
    tensions = data.tensions(k)
    assert data.cable_states(k) == ["taut"] * 4
    colors = [fast.tension_color(float(t))[:3] for t in tensions]
    for i in range(4):
        v, u = np.nonzero(np.all(frame == np.array(colors[i]), axis=2))
        pixels = np.column_stack([u, v]).astype(float)
        near = _segment_distance(pixels, a_px[i], b_px[i])
        on = pixels[near <= 2.5]
        length = float(np.hypot(*(b_px[i] - a_px[i])))
        assert len(on) >= 0.8 * length, (i, len(on), length)  # the whole segment is drawn ...
        # ... and its pixels do not stray: those of this colour away from it are on a cable of the same
        # colour or in the tension panel (right of the 3D axes), but for a stray pixel or so
        away = pixels[near > 2.5]
        for j in range(4):
            if j != i and colors[j] == colors[i]:
                away = away[_segment_distance(away, a_px[j], b_px[j]) > 2.5]
        stray = away[away[:, 0] <= 0.78 * fast.layout.width]
        assert len(stray) <= 3, (i, len(stray), stray[:5])  # (a blended pixel may hit the colour by chance)


def test_a_fast_frame_matches_the_matplotlib_frame(nominal: Path, failed: Path) -> None:
    """The two renderers' frames of the same rows differ only in antialiasing and sub-pixel placement: few
    pixels differ strongly, none of the static scene, and the moving parts are where matplotlib draws them
    (the differing pixels' mass centre within a few pixels)."""
    for run in (nominal, failed):
        _, _, _, data = load(run)
        fast, slow = FastScene(data, magnify=20.0, speed=1.0), Scene(data, magnify=20.0, speed=1.0)
        for k in (0, len(data.time) // 3, len(data.time) - 1):
            a = fast.rgb(k).astype(int)
            slow.draw(k)
            b = slow.rgba()[:, :, :3].astype(int)
            bg = np.asarray(fast.background).astype(int)
            assert a.shape == b.shape
            strong = np.abs(a - b).max(axis=2) > 80
            assert strong.mean() < 0.02, (run.name, k, strong.mean())
            moved_a = np.abs(a - bg).max(axis=2) > 80
            moved_b = np.abs(b - bg).max(axis=2) > 80
            ca, cb = np.argwhere(moved_a).mean(axis=0), np.argwhere(moved_b).mean(axis=0)
            # (matplotlib clips a cable at the 3D axes' box, short of an anchor beyond it; the fast renderer
            # draws it to the anchor: a few pixels of the mass centre)
            assert np.hypot(*(ca - cb)) < 6.0, (run.name, k, ca, cb)
            assert 0.6 < moved_a.sum() / moved_b.sum() < 1.4, (moved_a.sum(), moved_b.sum())


def test_the_failure_frame_has_the_banner_and_the_mark(failed: Path) -> None:
    _, _, _, data = load(failed)
    fast = FastScene(data)
    last = len(data.time) - 1
    with_banner, without = fast.rgb(last, failed_here=True).astype(int), fast.rgb(last, failed_here=False).astype(int)
    red = np.array(fast.colors["fail"][:3])
    v, u = np.nonzero(np.all(with_banner == red, axis=2) & ~np.all(without == red, axis=2))
    bottom = v > 0.8 * fast.layout.height
    assert bottom.sum() > 2000  # the banner, at the bottom
    mark = _mpl_pixels(fast.scene, data.pose[last:, :3])[0]
    assert np.all(np.hypot(u[~bottom] - mark[0], v[~bottom] - mark[1]) < 0.75 * 12 * 1.25)  # the X on the platform
    assert (~bottom).sum() > 30


@pytest.mark.parametrize("value", [1e47, math.nan])
def test_a_diverged_row_draws_no_platform(failed: Path, value: float) -> None:
    _, _, _, data = load(failed)
    pose = data.pose.copy()
    pose[-1] = value
    diverged = replace(data, pose=pose, _baseline=None)
    frame = FastScene(diverged).rgb(len(pose) - 1)
    assert frame.shape == (450, 720, 3)


# ------------------------------------------------------------------------------------------------- GIF

def test_the_streamed_gif_holds_the_drawn_frames(failed: Path, tmp_path: Path, monkeypatch) -> None:
    """Each frame of the GIF, decoded by Pillow, is the fast frame mapped to the palette, exactly (the boxes
    of change, the transparent unchanged pixels); one or two processes (jobs of 4 frames: each job's first frame
    is drawn against the frame before it, which the job draws again) write the same bytes."""
    from cdpr_cosim.viz import gif as anim

    monkeypatch.setattr(anim, "GIF_CHUNK", 4)
    _, _, _, data = load(failed)
    one = animate(data, tmp_path / "one.gif", fps=50, t_to=5.0, workers=1)
    two = animate(data, tmp_path / "two.gif", fps=50, t_to=5.0, workers=2)
    assert one.frames == two.frames == 11  # 0 .. 0.18 s every 0.02 s, then the failure row at 0.194 s
    assert (tmp_path / "one.gif").read_bytes() == (tmp_path / "two.gif").read_bytes()
    fast = FastScene(data, speed=1.0)
    rows = [int(round(t / 0.001)) for t in np.arange(10) * 0.02] + [len(data.time) - 1]
    palette = palette_image(fast.rgb(rows[0]), fast.scene)
    with Image.open(tmp_path / "one.gif") as gif:
        assert gif.n_frames == 11 and gif.info["duration"] == 20 and gif.info["loop"] == 0
        for j, k in enumerate(rows):
            gif.seek(j)
            decoded = np.asarray(gif.convert("RGB"))
            expected = fast.draw(k, failed_here=j == 10).quantize(palette=palette, dither=Image.Dither.NONE)
            assert np.array_equal(decoded, np.asarray(expected.convert("RGB"))), j


def test_the_renderer_option(nominal: Path, tmp_path: Path, capsys) -> None:
    assert main(["animate", str(nominal), "--out", str(tmp_path / "m.gif"), "--to", "0.2", "--fps", "10",
                 "--renderer", "matplotlib", "--quiet"]) == 0
    assert main(["animate", str(nominal), "--out", str(tmp_path / "f.gif"), "--to", "0.2", "--fps", "10",
                 "--quiet"]) == 0
    with Image.open(tmp_path / "m.gif") as m, Image.open(tmp_path / "f.gif") as f:
        assert m.n_frames == f.n_frames == 3 and m.size == f.size
    assert main(["animate", str(nominal), "--renderer", "opengl"]) == 2
    assert "invalid choice: 'opengl'" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not installed")
def test_mp4_of_fast_frames(nominal: Path, tmp_path: Path) -> None:
    _, _, _, data = load(nominal)
    result = animate(data, tmp_path / "a.mp4", fps=10, t_to=0.5)
    assert result.frames == 6 and result.path.read_bytes()[4:8] == b"ftyp"
# ----------------------------------------------------------------------------------------- the sway text

def _synthetic(data: RunData, alpha: np.ndarray, dt: float = 0.001) -> RunData:
    """``data`` with its time base replaced by n rows at ``dt`` [s] and alpha (n,) [rad]; beta = -alpha."""
    n = len(alpha)
    pose = np.zeros((n, 6))
    pose[:, :3] = data.pose[0, :3]
    pose[:, 3], pose[:, 4] = alpha, -alpha
    return replace(data, time=np.arange(n) * dt, pose=pose, applied=None, commanded=None, desired=None,
                   _baseline=None)


def test_a_slow_tilt_trend_is_no_sway_at_any_row(nominal: Path) -> None:
    """The quasi-static tilt along a path changes linearly over a window: its centred mean is itself, so the
    sway (tilt minus its 1 s mean) is 0 at every row, the first included (the one-sided window at the
    start made the nominal run's first frame, the platform at rest, show "sway +0.025 deg")."""
    _, _, _, data = load(nominal)
    t = np.arange(3001) * 0.001
    trend = _synthetic(data, -0.05 - 0.02 * t)  # -0.02 rad/s: the nominal move's tilt rate is of this order
    sway = trend.pose[:, 3:5] - trend.tilt_baseline()
    assert np.max(np.abs(sway)) < 1e-12, np.max(np.abs(sway))
    assert sway[0, 0] == 0.0 and sway[0, 1] == 0.0
    # a 2 Hz sway of 0.001 rad on top of the trend: recovered where the window is full (2 periods in 1 s)
    c, f = 1e-3, 2.0
    swaying = _synthetic(data, -0.05 - 0.02 * t + c * np.sin(2 * np.pi * f * t))
    sway = swaying.pose[:, 3] - swaying.tilt_baseline()[:, 0]
    inner = slice(500, len(t) - 500)
    np.testing.assert_allclose(sway[inner], c * np.sin(2 * np.pi * f * t[inner]), atol=c * 3e-3)
    # the nominal run starts at rest: its first frame shows no sway, no number where the window does not fit
    base = data.tilt_baseline()
    assert np.array_equal(base[0], data.pose[0, 3:5])
    assert [data.sway_measured(k) for k in (0, 499, 500, 2500, 2501, 3000)] == [False, False, True, True, False,
                                                                               False]
    first, middle = data.tilt_text(0), data.tilt_text(1500)
    assert first.count("sway        - ") == 2 and "\u00b0  sway" in first  # the tilt itself is shown
    sway = np.degrees(data.pose[1500, 3] - base[1500, 0])
    assert f"sway {sway:+8.3f}\u00b0" in middle


# ---------------------------------------------------------------------------------------- browser player

CHROMIUM = next((Path(p) for p in (shutil.which("chromium") or "", "/usr/bin/chromium") if p and Path(p).is_file()),
                None)


def _player_json(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    return json.loads(text.split('<script id="run" type="application/json">', 1)[1].split("</script>", 1)[0])


def _decode(data: dict) -> dict:
    n = data["n"]
    values = np.frombuffer(base64.b64decode(data["values"]), dtype="<f4").reshape(data["frames"], data["stride"])
    return {"time": np.frombuffer(base64.b64decode(data["time"]), dtype="<f8"),
            "row": np.frombuffer(base64.b64decode(data["row"]), dtype="<i4"), "values": values,
            "states": np.frombuffer(base64.b64decode(data["states"]), dtype=np.uint8).reshape(-1, n + 1)}


def _moved(frame: np.ndarray, background: np.ndarray) -> int:
    """Pixels a frame drew over the static scene (as the player's script counts them)."""
    return int((np.abs(frame.astype(int) - background.astype(int)).sum(axis=2) > 60).sum())


def _body_tag(dom: str) -> str:
    """The <body ...> tag of a dumped DOM: where the player's script writes data-drawn (or data-error)."""
    return re.search(r"<body[^>]*>", dom).group(0)


def _dom(page: Path, tmp_path: Path, fragment: str = "") -> str:
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--virtual-time-budget=5000", f"--user-data-dir={tmp_path / 'profile'}"]
    return subprocess.run([str(CHROMIUM), *flags, "--dump-dom", page.resolve().as_uri() + fragment],
                          capture_output=True, timeout=120, check=True, text=True).stdout


def test_the_player_holds_the_recorded_rows(nominal: Path, tmp_path: Path) -> None:
    """The player's data are the rows frame_rows picks, their drawn pose (the magnifier applied), tilt, sway
    (NaN where not measured), tensions and reference point, to float32; no script from elsewhere."""
    _, _, _, data = load(nominal)
    result = animate(data, tmp_path / "p.html", fps=10, magnify=30.0)
    assert result.frames == 31 and result.bytes < 1_000_000
    text = result.path.read_text()
    assert "<script src" not in text and "http://" not in text and "https://" not in text
    got = _decode(_player_json(result.path))
    rows, _ = frame_rows(data.time, 0.0, 3.0, 10.0, 1.0)
    assert np.array_equal(got["row"], rows) and np.array_equal(got["time"], data.time[rows])
    v = got["values"]
    drawn = np.array([data.drawn_pose(int(k), 30.0) for k in rows])
    np.testing.assert_array_equal(v[:, :6], drawn.astype(np.float32))
    base = data.tilt_baseline()[rows]
    sway = (data.pose[rows, 3:5] - base).astype(np.float32)
    measured = np.array([data.sway_measured(int(k)) for k in rows])
    assert np.all(np.isnan(v[~measured, 8:10])) and np.array_equal(v[measured, 8:10], sway[measured])
    np.testing.assert_array_equal(v[:, 10:14], data.applied[rows].astype(np.float32))
    np.testing.assert_array_equal(v[:, 14:17], data.desired[rows].astype(np.float32))
    assert np.all(got["states"][:, 4] == 1) and np.all(got["states"][:, :4] == 0)  # finite, every cable taut


def test_a_long_player_is_decimated_and_says_so(nominal: Path, tmp_path: Path) -> None:
    from cdpr_cosim.viz.player import MAX_PLAYER_FRAMES

    _, _, _, data = load(nominal)
    fps = 2.0 * MAX_PLAYER_FRAMES / 3.0 + 100.0  # 3 s of run: over twice the cap before decimation
    requested = math.floor(3.0 * fps + 1e-9) + 1
    result = animate(data, tmp_path / "long.html", fps=fps)
    m = -(-requested // MAX_PLAYER_FRAMES)
    assert m == 3 and result.frames == math.floor(3.0 * fps / m + 1e-9) + 1 <= MAX_PLAYER_FRAMES
    assert any("rows decimated" in n and f"one in every {m}" in n for n in result.notes)
    assert "rows decimated: one frame in every 3" in result.path.read_text()
    got = _decode(_player_json(result.path))
    np.testing.assert_allclose(np.diff(got["time"]), m / fps, atol=0.0011)  # every m-th frame, nearest rows
    assert result.bytes < 1_000_000


def test_run_strings_cannot_inject_markup(failed: Path, tmp_path: Path) -> None:
    """A name or a failure reason (they come from files) holding markup stays text: two script elements, the
    page's own; in a browser, no element of theirs and no script error."""
    _, _, _, data = load(failed)
    evil = '</script><script>document.body.id="pwned"</script><img src=x onerror="document.title=1">&amp;'
    bad = replace(data, name=evil, reason=evil)
    page = animate(bad, tmp_path / "evil.html", fps=25, t_to=5.0).path
    text = page.read_text()
    assert text.count("<script") == 2 and text.count("</script>") == 2
    assert "<img src=x" not in text and "&lt;/script&gt;" in text
    assert "\\u003c/script\\u003e" in text  # inside the JSON, escaped
    assert _player_json(page)["bannerText"].startswith("FAILED at t = 0.194 s: </script>")
    if CHROMIUM is None:
        pytest.skip("no chromium to load the page in")
    dom = _dom(page, tmp_path, "#frame=11")
    body = _body_tag(dom)
    assert "pwned" not in body and "data-error" not in body and "data-drawn" in body
    assert '<img src="x"' not in dom and "<title>1</title>" not in dom


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")
def test_the_player_draws_in_a_headless_browser(nominal: Path, failed: Path, tmp_path: Path) -> None:
    """The page loads without a script error and draws the robot: the pixels its first frame (and a failed
    run's last, with the banner) drew over the static scene are about as many as the fast renderer's."""
    for run, fragment in ((nominal, ""), (failed, "#frame=6")):
        _, _, _, data = load(run)
        page = animate(data, tmp_path / f"{run.name}.html", fps=25, t_to=5.0).path
        dom = _dom(page, tmp_path, fragment)
        body = _body_tag(dom)
        assert "data-error" not in body, body
        drawn = int(body.split('data-drawn="', 1)[1].split('"', 1)[0])
        fast = FastScene(data, speed=1.0)
        last = fragment != ""
        k = len(data.time) - 1 if last else 0
        expected = _moved(fast.rgb(k, failed_here=last), np.asarray(fast.background))
        assert 0.7 * expected < drawn < 1.4 * expected, (run.name, drawn, expected)
        frames = 6 if last else 76
        j = frames if last else 1
        assert f"frame {j} / {frames}, t = " in dom


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")
def test_the_player_plays_at_the_run_clock(nominal: Path, tmp_path: Path) -> None:
    """Pressing play (a click from a script appended to a copy of the page) and waiting 1.5 s of the browser's
    virtual time moves the player to about t = 1.5 s of the run at speed 1 (headless virtual time lets the
    page's clock lag a little), twice as far at speed 2."""
    _, _, _, data = load(nominal)
    reached = {}
    for speed in (1.0, 2.0):
        page = animate(data, tmp_path / f"s{speed:g}.html", fps=25, speed=speed).path
        probe = tmp_path / f"probe{speed:g}.html"
        script = ('document.getElementById("loop").checked = false; document.getElementById("play").click(); '
                  'setTimeout(function () { document.body.setAttribute("data-after", '
                  'document.getElementById("label").textContent); }, 1500);')
        probe.write_text(page.read_text().replace("</body>", f"<script>{script}</script></body>"))
        body = _body_tag(_dom(probe, tmp_path))
        assert "data-error" not in body, body
        t = float(body.split('data-after="', 1)[1].split("t = ", 1)[1].split(" s", 1)[0])
        reached[speed] = t
        assert 0.6 * 1.5 * speed <= t <= 1.5 * speed + 0.1, (speed, t)
    assert 1.6 < reached[2.0] / reached[1.0] < 2.4, reached
