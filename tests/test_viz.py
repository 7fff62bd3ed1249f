"""Animations, report.html (runs and sweeps, in a real headless browser where Debian's chromium is installed),
results in MAT and Parquet read back bit for bit, and the one-line refusals of bad input."""

from __future__ import annotations

import base64
import html.parser
import io
import json
import math
import os
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.recorder import Results, read_csv
from cdpr_cosim.runs.results_io import (
    ResultsFormatError,
    matlab_names,
    read_results,
    read_run,
    write_results,
)
from cdpr_cosim.runs.run import run_scenario
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.viz import animate as anim
from cdpr_cosim.viz.animate import animate, frame_rows
from cdpr_cosim.viz.cli import load

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
CHROMIUM = Path("/usr/bin/chromium")


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.fixture(scope="module")
def nominal(tmp_path_factory) -> Path:
    """0.6 s of the paper's move, written with its report (no plots: fast)."""
    out = tmp_path_factory.mktemp("nominal")
    sc = replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=0.6)
    run_scenario(sc, out, plots=False, report=True)
    return out


@pytest.fixture(scope="module")
def failed(tmp_path_factory) -> Path:
    """The paper's move stopped by a tilt monitor of 12 deg at t = 0.194 s (exit status 4)."""
    out = tmp_path_factory.mktemp("failed")
    sc = replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=1.0, tilt_max_deg=12.0)
    outcome = run_scenario(sc, out, plots=False, report=True)
    assert outcome.results.status == "failed" and outcome.exit_code == 4
    return out


class _Parser(html.parser.HTMLParser):
    """Collects tags, image sources, links and scripts; fails on unbalanced block elements."""

    VOID = {"meta", "img", "br", "input", "link", "hr", "source"}

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.tags: list[str] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self.script_sources: list[str] = []
        self.scripts: list[str] = []
        self._in_script = False

    def handle_starttag(self, tag, attrs) -> None:  # noqa: ANN001
        attrs = dict(attrs)
        self.tags.append(tag)
        if tag == "img":
            self.images.append(attrs.get("src", ""))
        if tag == "a":
            self.links.append(attrs.get("href", ""))
        if tag == "script":
            self._in_script = True
            if "src" in attrs:
                self.script_sources.append(attrs["src"])
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag) -> None:  # noqa: ANN001
        if tag in self.VOID:
            return
        assert self.stack and self.stack[-1] == tag, (tag, self.stack[-5:])
        self.stack.pop()
        if tag == "script":
            self._in_script = False

    def handle_data(self, data) -> None:  # noqa: ANN001
        if self._in_script:
            self.scripts.append(data)


def _parse(path: Path) -> _Parser:
    parser = _Parser()
    parser.feed(path.read_text(encoding="utf-8"))
    parser.close()
    assert parser.stack == [], parser.stack
    return parser


def _decode_png(uri: str) -> Image.Image:
    assert uri.startswith("data:image/png;base64,")
    image = Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1])))
    image.load()
    return image


# ------------------------------------------------------------------------------------------- animation

def test_frame_grid_nearest_rows_and_the_end_of_a_failed_run() -> None:
    time = np.arange(0, 1001) * 0.001  # 0 .. 1 s
    rows, times = frame_rows(time, 0.0, 1.0, fps=25, speed=1.0)
    assert len(rows) == 26 and rows[0] == 0 and rows[-1] == 1000 and np.all(np.diff(rows) == 40)
    rows, times = frame_rows(time, 0.2, 0.9, fps=10, speed=2.0)  # one frame every 0.2 s of the run
    assert list(rows) == [200, 400, 600, 800]
    rows, times = frame_rows(time[:950], 0.0, 0.949, fps=10, speed=1.0, include_end=True)
    assert list(rows) == [0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 949] and times[-1] == time[949]


def test_gif_and_html_of_a_short_run(nominal: Path, tmp_path: Path) -> None:
    _, _, _, data = load(nominal)
    gif = animate(data, tmp_path / "a.gif", fps=10)
    expected = math.floor(0.6 * 10 + 1e-9) + 1  # t = 0, 0.1, ..., 0.6 s
    assert gif.frames == expected
    with Image.open(gif.path) as image:
        assert image.format == "GIF" and image.n_frames == expected and image.info["duration"] == 100
        assert image.size == (720, 450)
    for renderer in ("fast", "matplotlib"):  # the robot drawn in the browser, or frames embedded as images
        page = animate(data, tmp_path / f"{renderer}.html", fps=20, speed=0.5, t_from=0.1, t_to=0.3, magnify=50,
                       renderer=renderer)
        assert page.frames == math.floor(0.2 * 20 / 0.5 + 1e-9) + 1 == 9
        parsed = _parse(page.path)
        assert parsed.script_sources == [] and not any(s.startswith("http") for s in parsed.images + parsed.links)
        assert "sway magnified: alpha, beta drawn x50" in page.path.read_text()
        if renderer == "fast":
            run = json.loads(next(s for s in parsed.scripts if s.lstrip().startswith("{")))
            assert run["frames"] == 9 and (run["width"], run["height"]) == (720, 450)
            assert _decode_png(parsed.images[0]).size == (720, 450)  # the static scene
        else:
            frames = json.loads(next(s for s in parsed.scripts if s.lstrip().startswith("[")))
            assert len(frames) == 9 and _decode_png(frames[0]).size == (720, 450)


def test_a_failed_run_ends_at_the_failure(failed: Path, tmp_path: Path) -> None:
    record, results, _, data = load(failed)
    assert data.status == "failed" and data.failure_time == pytest.approx(0.194)
    result = animate(data, tmp_path / "f.html", fps=25, t_to=5.0)
    assert result.t1 == pytest.approx(0.194) and any("after the last recorded time" in n for n in result.notes)
    assert result.frames == 6  # 0, 0.04 .. 0.16 on the grid, then the failure row at 0.194 s
    text = result.path.read_text()
    run = json.loads(text.split('<script id="run" type="application/json">', 1)[1].split("</script>", 1)[0])
    times = np.frombuffer(base64.b64decode(run["frameTime"]), dtype="<f8")
    assert times[-1] == pytest.approx(0.194) and len(times) == 6 and run["failedLast"]
    assert "failed: limits.tilt_max_deg" in text


def test_the_magnifier_enlarges_the_sway_about_its_mean(nominal: Path) -> None:
    _, _, _, data = load(nominal)
    k = len(data.time) // 2
    assert np.array_equal(data.drawn_pose(k, 1.0), data.pose[k])
    base = data.tilt_baseline()[k]
    drawn = data.drawn_pose(k, 30.0)
    np.testing.assert_allclose(drawn[3:5] - base, 30.0 * (data.pose[k, 3:5] - base), rtol=1e-12, atol=1e-15)
    assert np.array_equal(drawn[[0, 1, 2, 5]], data.pose[k, [0, 1, 2, 5]])


def test_mp4_without_ffmpeg_is_refused_before_drawing(nominal: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(anim, "ffmpeg_path", lambda: None)
    assert main(["animate", str(nominal), "--out", str(tmp_path / "a.mp4"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ffmpeg" in err[0] and "not installed" in err[0]
    assert not (tmp_path / "a.mp4").exists()


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not installed")
def test_mp4_with_ffmpeg(nominal: Path, tmp_path: Path) -> None:
    _, _, _, data = load(nominal)
    result = animate(data, tmp_path / "a.mp4", fps=10, t_to=0.3)
    assert result.frames == 4 and result.path.read_bytes()[4:8] == b"ftyp"


# ---------------------------------------------------------------------------------------------- report

def test_report_of_a_run(nominal: Path) -> None:
    path = nominal / "report.html"
    parsed = _parse(path)
    text = path.read_text()
    for heading in ("Summary", "Warnings (analyze)", "The robot", "Figures", "Scenario", "Provenance (run.json)"):
        assert f"<h2>{heading}</h2>" in text, heading
    assert '<span class="status completed">completed</span>' in text
    assert "cables 2 and 4 come within" in text  # the crossed cables, from analyze
    assert "max condition number" in text and "applied tension min" in text
    record = json.loads((nominal / "run.json").read_text())
    assert record["results_sha256"] in text and record["fmus"]["plant"]["sha256"] in text
    assert record["versions"]["numpy"] in text
    assert parsed.script_sources == [] and "<script" not in text  # no script at all, no network
    assert not any(src.startswith(("http:", "https:", "//")) for src in parsed.images + parsed.links)
    frames = [src for src in parsed.images if src.startswith("data:image/png")]
    assert len(frames) == 1 and _decode_png(frames[0]).size[0] > 300  # the first frame of the robot
    assert "cdpr-cosim animate" in text  # no animation yet: how to make one


def test_report_of_a_failed_run_and_the_report_verb(failed: Path, tmp_path: Path, capsys) -> None:
    text = (failed / "report.html").read_text()
    assert '<span class="status failed">failed</span>' in text and "limits.tilt_max_deg" in text
    assert text.count("data:image/png") == 2  # the first frame and the failure
    assert main(["animate", str(failed), "--out", str(failed / "animation.gif"), "--quiet", "--fps", "10"]) == 0
    out = capsys.readouterr().out
    assert "report.html updated" in out
    assert '<a href="./animation.gif">animation.gif</a>' in (failed / "report.html").read_text()
    assert main(["report", str(failed), "--out", str(tmp_path / "r.html"), "--no-frames"]) == 0
    assert "data:image/png" not in (tmp_path / "r.html").read_text()


def test_an_interrupted_run_gets_no_report(tmp_path: Path) -> None:
    from cdpr_cosim.viz.report import report_run

    results = Results(np.zeros(1), [], np.empty((1, 0)), status="interrupted")
    assert report_run(tmp_path, {}, results) == [] and not (tmp_path / "report.html").exists()


@pytest.mark.skipif(not CHROMIUM.is_file(), reason="Debian's chromium is not installed")
def test_report_in_a_headless_browser(nominal: Path, tmp_path: Path) -> None:
    shot = tmp_path / "shot.png"
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}"]
    url = (nominal / "report.html").resolve().as_uri()
    subprocess.run([str(CHROMIUM), *flags, f"--screenshot={shot}", "--window-size=1100,1400", url],
                   capture_output=True, timeout=120, check=True)
    with Image.open(shot) as image:
        assert image.size == (1100, 1400)
        colors = image.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colors is not None and len(colors) > 200  # text, tables and the embedded frame were drawn
    dom = subprocess.run([str(CHROMIUM), *flags, "--dump-dom", url], capture_output=True, timeout=120, check=True,
                         text=True).stdout
    assert "Provenance (run.json)" in dom and dom.count("<img") >= 1
    _, _, _, data = load(nominal)
    player = animate(data, tmp_path / "p.html", fps=10, t_to=0.2).path
    dom = subprocess.run([str(CHROMIUM), *flags, "--dump-dom", player.resolve().as_uri()], capture_output=True,
                         timeout=120, check=True, text=True).stdout
    assert "frame 1 / 3, t = 0.000 s" in dom  # the player's script ran and showed the first frame


def test_report_of_a_sweep(tmp_path: Path) -> None:
    from cdpr_cosim.studies import load_study, run_sweep
    from cdpr_cosim.studies.executors import SerialExecutor

    result = run_sweep(load_study(ROOT / "tests" / "data" / "short_study.toml"), tmp_path, SerialExecutor())
    path = tmp_path / "report.html"
    assert path in result.files
    parsed = _parse(path)
    text = path.read_text()
    assert "<h1>Step-size study: short_study</h1>" in text and "<h2>Convergence order</h2>" in text
    assert "<h2>Runs</h2>" in text and text.count("<td>sweep</td>") == 8
    assert "Provenance (study.json)" in text and parsed.script_sources == []


# --------------------------------------------------------------------------------------------- formats

def _odd_results() -> Results:
    rng = np.random.default_rng(7)
    data = rng.normal(size=(5, 4)) * 10.0 ** rng.integers(-300, 300, size=(5, 4))
    data[0, 0], data[1, 1], data[2, 2], data[3, 3] = -0.0, np.inf, -np.inf, 5e-324
    columns = ["plant.x", "plant.tension[1]", "noise.plant.tension[1]", "controller.condition_number"]
    return Results(np.arange(5) * 0.001, columns, data)


@pytest.mark.parametrize("fmt", ["mat", "parquet"])
def test_binary_formats_round_trip_bit_for_bit(fmt: str, tmp_path: Path) -> None:
    if fmt == "parquet":
        pytest.importorskip("pyarrow")
    res = _odd_results()
    path = write_results(res, tmp_path, fmt)
    assert path.name == f"results.{fmt}"
    back = read_results(path)
    assert back.columns == res.columns
    assert np.array_equal(_bits(back.data), _bits(res.data)) and np.array_equal(_bits(back.time), _bits(res.time))


def test_mat_names_are_valid_matlab_names_and_keep_the_originals(tmp_path: Path) -> None:
    from scipy.io import loadmat

    res = _odd_results()
    mat = loadmat(write_results(res, tmp_path, "mat"))
    assert matlab_names(res.columns) == ["time", "plant_x", "plant_tension_1", "noise_plant_tension_1",
                                         "controller_condition_number"]
    names = [str(np.asarray(c).ravel()[0]) for c in mat["column_names"].ravel()]
    variables = [str(np.asarray(c).ravel()[0]) for c in mat["variable_names"].ravel()]
    assert names == ["time", *res.columns] and variables == matlab_names(res.columns)
    assert mat["plant_tension_1"].shape == (5, 1)
    assert np.array_equal(_bits(mat["plant_tension_1"].ravel()), _bits(res["plant.tension[1]"]))
    assert matlab_names(["a.b", "a_b", "1x", "_"]) == ["time", "a_b", "a_b_2", "v_1x", "v"]


def test_the_three_formats_of_a_run_hold_the_same_numbers(nominal: Path, tmp_path: Path) -> None:
    """results.mat (scipy.io.loadmat) and results.parquet (pandas) hold results.csv's numbers bit for bit."""
    from scipy.io import loadmat

    csv = read_csv(nominal / "results.csv")
    sc = replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=0.6)
    run_scenario(sc, tmp_path / "mat", plots=False, fmt="mat")
    mat = loadmat(tmp_path / "mat" / "results.mat")
    for column, var in zip(["time", *csv.columns], matlab_names(csv.columns), strict=True):
        expected = csv.time if column == "time" else csv[column]
        assert np.array_equal(_bits(mat[var].ravel()), _bits(expected)), column
    record, results = read_run(tmp_path / "mat")
    assert record["results_file"] == "results.mat" and np.array_equal(_bits(results.data), _bits(csv.data))
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return  # the parquet extra is not installed (its refusal is tested below)
    run_scenario(sc, tmp_path / "pq", plots=False, fmt="parquet")
    _, results = read_run(tmp_path / "pq")
    assert results.columns == csv.columns and np.array_equal(_bits(results.data), _bits(csv.data))
    try:
        import pandas
    except ImportError:
        return
    frame = pandas.read_parquet(tmp_path / "pq" / "results.parquet")
    assert list(frame.columns) == ["time", *csv.columns]
    assert np.array_equal(_bits(frame.to_numpy()), _bits(np.column_stack([csv.time, csv.data])))


def test_replay_and_analyze_read_a_mat_run(tmp_path: Path, capsys) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text((SCENARIOS / "paper_nominal.toml").read_text().replace("stop_time = 20.0", "stop_time = 0.3"))
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--no-plots", "--no-report",
                 "--format", "mat"]) == 0
    assert (out / "results.mat").is_file() and not (out / "results.csv").exists()
    assert not (out / "report.html").exists()
    assert main(["replay", str(out / "run.json"), "--quiet"]) == 0
    assert "replay identical to the recorded run: yes (bit for bit)" in capsys.readouterr().out
    assert (out / "replay" / "results.mat").is_file()
    assert main(["analyze", str(out), "--out", str(tmp_path / "a")]) == 0
    assert "cables 2 and 4" in capsys.readouterr().out


def test_parquet_is_refused_cleanly_without_pyarrow(tmp_path: Path, monkeypatch, capsys) -> None:
    import builtins

    real_import = builtins.__import__

    def no_pyarrow(name, *args, **kwargs):  # noqa: ANN001, ANN202
        if name.startswith("pyarrow"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    out = tmp_path / "o"
    assert main(["run", str(SCENARIOS / "paper_nominal.toml"), "--out", str(out), "--format", "parquet",
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'cdpr-cosim[parquet]'" in err[0] and not out.exists()


# ------------------------------------------------------------------------------------------- bad input

def _one_line_error(capsys, *fragments: str) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cdpr-cosim: error: "), err
    assert all(f in err[0] for f in fragments), (fragments, err[0])


def test_bad_input_is_a_one_line_error(nominal: Path, tmp_path: Path, capsys) -> None:
    # not a run directory
    for verb in ("animate", "report", "analyze"):
        assert main([verb, str(tmp_path / "nowhere")]) == 2
        _one_line_error(capsys, "not a run directory")
    (tmp_path / "empty").mkdir()
    assert main(["animate", str(tmp_path / "empty")]) == 2
    _one_line_error(capsys, "no run.json")
    # a truncated results file (row count and sha256 in run.json), and a results file cut inside a row
    cut = tmp_path / "cut"
    shutil.copytree(nominal, cut)
    text = (cut / "results.csv").read_text()
    (cut / "results.csv").write_text(text[: text.index("\n", len(text) // 2) + 10])  # 10 characters into a row
    for verb in ("animate", "analyze", "report"):
        assert main([verb, str(cut)]) == 2
        _one_line_error(capsys, "results.csv", "truncated")
    record = json.loads((cut / "run.json").read_text())
    del record["results_sha256"], record["rows"]
    (cut / "run.json").write_text(json.dumps(record))
    assert main(["animate", str(cut), "--out", str(tmp_path / "x.gif")]) == 2
    _one_line_error(capsys, "results.csv", "cannot read the results")
    # an unknown format
    assert main(["animate", str(nominal), "--out", str(tmp_path / "a.avi")]) == 2
    _one_line_error(capsys, "unknown animation format '.avi'")
    assert main(["run", str(SCENARIOS / "paper_nominal.toml"), "--out", str(tmp_path / "o"), "--format", "xlsx"]) == 2
    _one_line_error(capsys, "unknown results format 'xlsx'", "csv, mat, parquet")
    assert not (tmp_path / "o").exists()
    with pytest.raises(ResultsFormatError, match="unknown results file type"):
        read_results(tmp_path / "results.xlsx")
    # an unwritable output path (a file where a directory should be)
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["animate", str(nominal), "--out", str(blocker / "a.gif"), "--quiet"]) == 2
    _one_line_error(capsys, "cannot write there")
    assert main(["report", str(nominal), "--out", str(blocker / "r.html")]) == 2
    _one_line_error(capsys, "cannot write")
    # values out of range
    for args, fragment in ((["--fps", "0"], "--fps"), (["--speed", "-1"], "--speed"), (["--from", "9"], "--from"),
                           (["--from", "0.3", "--to", "0.2"], "--to"), (["--magnify", "0"], "--magnify")):
        assert main(["animate", str(nominal), "--out", str(tmp_path / "b.gif"), "--quiet", *args]) == 2
        _one_line_error(capsys, fragment)
    assert not (tmp_path / "b.gif").exists()
    assert not [p for p in os.listdir(tmp_path) if ".tmp" in p or ".probe" in p]


@pytest.mark.parametrize("value", [1e47, math.nan])
def test_a_run_that_diverged_far_out_of_the_room_is_reported(failed: Path, tmp_path: Path, value: float) -> None:
    """The last recorded row of a diverged run may be finite and astronomically far (a tumbling platform at
    1e47 m) or not finite: its frame shows no platform instead of crashing the rasterizer."""
    from cdpr_cosim.viz.report import write_run_report

    record, results, _, _ = load(failed)
    for j, name in enumerate(results.columns):
        if name.startswith("plant."):
            results.data[-1, j] = value
    path = write_run_report(failed, record, results, path=tmp_path / "r.html")
    assert path.read_text().count("data:image/png") == 2


def test_a_file_name_in_the_run_directory_is_never_a_live_scheme(failed: Path, tmp_path: Path) -> None:
    """A file called ``javascript:alert(1)`` beside the results is linked as the relative file it is."""
    from cdpr_cosim.viz.report import write_run_report

    run = tmp_path / "run"
    shutil.copytree(failed, run)
    (run / "javascript:alert(1)").write_text("x")
    text = write_run_report(run, path=tmp_path / "r.html", frames=False).read_text()
    assert 'href="./javascript%3Aalert%281%29"' in text
    assert 'href="javascript:' not in text.lower()


def test_every_results_format_carries_the_units_the_fmus_declare(tmp_path: Path) -> None:
    """run.json's units map, results.mat's column_units and results.parquet's field metadata give each column
    the unit of its variable in the FMU's modelDescription.xml (read here with FMPy, independently)."""
    from fmpy import read_model_description
    from scipy.io import loadmat

    sc = replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=0.05)
    run_scenario(sc, tmp_path / "mat", plots=False, fmt="mat")
    record, results = read_run(tmp_path / "mat")
    declared = {}
    for inst, info in record["fmus"].items():
        for v in read_model_description(info["path"]).modelVariables:
            declared[f"{inst}.{v.name}"] = v.unit or ""
    units = record["units"]
    assert units["time"] == "s" and units["plant.alpha"] == "rad" and units["plant.tension[1]"] == "N"
    assert {c: units[c] for c in results.columns} == {c: declared[c] for c in results.columns}
    mat = loadmat(tmp_path / "mat" / "results.mat", variable_names=["column_names", "column_units"])
    names = [str(np.asarray(c).ravel()[0]) for c in mat["column_names"].ravel()]
    mat_units = [str(np.asarray(c).ravel()[0]) if np.asarray(c).size else "" for c in mat["column_units"].ravel()]
    assert dict(zip(names, mat_units, strict=True)) == units
    assert results.info.units == units  # read back
    try:
        import pyarrow.parquet as pq
    except ImportError:
        return
    run_scenario(sc, tmp_path / "pq", plots=False, fmt="parquet")
    schema = pq.read_schema(tmp_path / "pq" / "results.parquet")
    assert {f.name: f.metadata[b"unit"].decode() for f in schema} == units


def test_a_results_mat_is_read_within_bounds(tmp_path: Path) -> None:
    """Only the table's own variables are loaded (a large unused member costs nothing), and a column longer
    than a run can record is refused from its header, in one line naming the file."""
    import tracemalloc

    from scipy.io import savemat

    res = Results(np.arange(5) * 0.1, ["plant.x"], np.arange(5.0).reshape(5, 1))
    path = write_results(res, tmp_path, "mat")
    content = {"unused": np.zeros((20_000_000, 1)),  # 160 MB of zeros, about 150 kB compressed, stored first
               "time": res.time, "plant_x": res.data[:, 0], "column_names": np.array(["time", "plant.x"], dtype=object),
               "variable_names": np.array(["time", "plant_x"], dtype=object)}
    savemat(path, content, do_compression=True, oned_as="column")
    assert path.stat().st_size < 1_000_000
    tracemalloc.start()
    table = read_results(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert table.columns == ["plant.x"] and np.array_equal(table.data, res.data)
    assert peak < 20_000_000, peak
    from cdpr_cosim.cosim.algorithm import MAX_ROWS

    content.pop("unused")
    content["plant_x"] = np.zeros((MAX_ROWS + 1, 1))  # declared by its header: refused before it is read
    savemat(path, content, do_compression=True, oned_as="column")
    with pytest.raises(ResultsFormatError, match=r"results\.mat: variable 'plant_x' is 2000001x1, not a column"):
        read_results(path)


def test_a_sagging_cable_is_drawn_as_its_curve(tmp_path: Path) -> None:
    """A catenary run (catenary_damped, 0.05 s): each cable is drawn from its anchor to its attachment point as
    the parabola whose largest vertical distance below the chord, at mid-span, is the recorded plant.sag[i];
    a straight cable (sag 0) stays a segment."""
    from cdpr_cosim.viz.scene import CURVE_POINTS, Scene, cable_curve

    sc = replace(load_scenario(SCENARIOS / "catenary_damped.toml"), stop_time=0.05)
    run_scenario(sc, tmp_path, plots=False, report=False)
    _, _, _, data = load(tmp_path)
    assert data.sags is not None and data.sags.min() > 1e-3  # 1.2 .. 43 mm
    scene = Scene(data)
    k = len(data.time) - 1
    scene.draw(k)
    for i, line in enumerate(scene.cables):
        x, y, z = (np.asarray(v) for v in line.get_data_3d())
        assert len(x) == CURVE_POINTS
        a = np.asarray(data.geometry.anchors[i])
        ends = np.array([[x[0], y[0], z[0]], [x[-1], y[-1], z[-1]]])
        mid = np.array([x[CURVE_POINTS // 2], y[CURVE_POINTS // 2], z[CURVE_POINTS // 2]])
        np.testing.assert_allclose(ends[0], a, atol=1e-12)
        chord_mid = ends.mean(axis=0)
        np.testing.assert_allclose(mid[:2], chord_mid[:2], atol=1e-12)
        assert chord_mid[2] - mid[2] == pytest.approx(data.sags[k, i], rel=1e-12)
    straight = cable_curve(np.zeros(3), np.ones(3), 0.0)
    assert straight.shape == (2, 3) and cable_curve(np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.1).shape == (2, 3)
