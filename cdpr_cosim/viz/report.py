"""report.html: one self-contained page per run and per sweep (inline CSS, images as data URIs, no script, no
network), readable offline in any browser.

A run's page (:func:`write_run_report`, written by ``cdpr-cosim run`` beside results and rebuilt by
``cdpr-cosim report RESULTS_DIR``): the status (and why a run failed), the summary of metrics, the warnings of
``analyze`` (cable interference, condition number, tension margins, tilt), frames of the robot (the first
one, and the last one of a run that did not complete, with the failure marked) with links to the animation
files of the directory or the command that makes one, the figures of the directory (forces, position,
orientation, diagnostics, analysis), the scenario (its file and the effective values), and run.json's
provenance (FMU hashes, versions, seeds, machine, command, timing).

A sweep's page (:func:`write_sweep_report`, written by ``cdpr-cosim sweep``): sweep.md as HTML (settings,
convergence orders, stability boundary, one row per run), the figures, the warnings of ``analyze`` and the last
frame of the runs overlaid in the trajectory plots, the study file and study.json's provenance.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
import time
from pathlib import Path

from cdpr_cosim.cosim.recorder import Results, atomic_write_text

RUN_FIGURES = ("forces.png", "position.png", "orientation.png", "diagnostics.png", "analysis.png")
ANIMATION_NAMES = ("animation.html", "animation.gif", "animation.mp4")
MAX_WARNINGS_SHOWN = 8  # the rest behind a <details> element

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0 auto; max-width: 1100px;
       padding: 1em 1.5em 3em; color: #1d1d1f; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ddd; padding-bottom: 0.2em;
     margin-top: 1.6em; font-size: 1.25em; }
.status { display: inline-block; padding: 0.15em 0.6em; border-radius: 0.4em; color: white; font-weight: 600; }
.completed { background: #2e7d32; } .failed { background: #c62828; } .interrupted { background: #ef6c00; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
td, th { border: 1px solid #ddd; padding: 0.2em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.wide { overflow-x: auto; } .wide table { font-size: 0.78em; } .wide td { max-width: 26em; }
pre { background: #f6f8fa; padding: 0.8em; overflow-x: auto; font-size: 0.85em; border-radius: 0.3em; }
code { background: #f6f8fa; padding: 0 0.2em; border-radius: 0.2em; }
img { max-width: 100%; height: auto; border: 1px solid #e3e3e3; }
.figures { display: grid; grid-template-columns: repeat(auto-fit, minmax(460px, 1fr)); gap: 0.8em; }
figure { margin: 0; } figcaption { color: #555; font-size: 0.85em; }
ul.warnings li { color: #8a4b00; } .muted { color: #666; } footer { margin-top: 3em; color: #777; font-size: 0.8em; }
"""


def _e(value: object) -> str:
    return html.escape(str(value))


def _file_link(name: str) -> str:
    """A link to the file ``name`` beside the page: a relative URL whatever the name holds (a name such as
    ``javascript:alert(1)`` is a file here, never a scheme), its text escaped."""
    from urllib.parse import quote

    return f'<a href="./{_e(quote(name))}">{_e(name)}</a>'


def data_uri(png: bytes, mime: str = "image/png") -> str:
    """``data:`` URI of an image's bytes."""
    return f"data:{mime};base64," + base64.b64encode(png).decode("ascii")


def _img(png: bytes, alt: str, caption: str = "") -> str:
    cap = f"<figcaption>{_e(caption)}</figcaption>" if caption else ""
    return f'<figure><img src="{data_uri(png)}" alt="{_e(alt)}">{cap}</figure>'


def _page(title: str, body: list[str]) -> str:
    created = time.strftime("%Y-%m-%d %H:%M:%S %z")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<meta name=\"generator\" content=\"cdpr-cosim\"><title>{_e(title)}</title><style>{CSS}</style>"
            "</head><body>\n" + "\n".join(body) +
            f"\n<footer>written by cdpr-cosim on {_e(created)}; self-contained (no network).</footer>"
            "\n</body></html>\n")


def _kv_table(rows: list[tuple[str, object]]) -> str:
    cells = "".join(f"<tr><th>{_e(k)}</th><td>{v if isinstance(v, _Raw) else _e(v)}</td></tr>" for k, v in rows)
    return f"<table>{cells}</table>"


class _Raw(str):
    """Already escaped HTML."""


def _summary_table(summary: dict) -> str:
    from cdpr_cosim.runs.metrics import FIELDS, scaled_or_text

    rows = []
    for key, label, unit, scale in FIELDS:
        if key in ("status", "reason") or key not in summary:
            continue
        value = summary[key]
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        value = scaled_or_text(value, scale)
        text = value if isinstance(value, str) else f"{value:.6g}" if "time" in key else f"{value:.4g}"
        rows.append(f"<tr><th>{_e(label)}</th><td class=\"num\">{_e(text)}</td><td>{_e(unit)}</td></tr>")
    return "<table>" + "".join(rows) + "</table>" if rows else "<p class=\"muted\">no metrics</p>"


def _warnings(warnings: list[str] | None, note: str = "") -> str:
    if warnings is None:
        return f"<p class=\"muted\">not analyzed{': ' + _e(note) if note else ''}</p>"
    if not warnings:
        return "<p>none: no cable interference, condition number, tension margin or tilt warning.</p>"
    items = [f"<li>{_e(w)}</li>" for w in warnings]
    head = "<ul class=\"warnings\">" + "".join(items[:MAX_WARNINGS_SHOWN]) + "</ul>"
    if len(items) <= MAX_WARNINGS_SHOWN:
        return head
    return head + (f"<details><summary>{len(items) - MAX_WARNINGS_SHOWN} more</summary><ul class=\"warnings\">"
                   + "".join(items[MAX_WARNINGS_SHOWN:]) + "</ul></details>")


def _json_block(data: object) -> str:
    return f"<pre>{_e(json.dumps(data, indent=2, default=str))}</pre>"


def _scenario_section(record: dict) -> list[str]:
    sc = record.get("scenario", {})
    out = ["<h2>Scenario</h2>"]
    source = sc.get("file")
    if source:
        out.append(f"<p>file <code>{_e(source)}</code></p>")
        try:
            out.append(f"<pre>{_e(Path(source).read_text())}</pre>")
        except (OSError, UnicodeDecodeError):
            out.append("<p class=\"muted\">(the file is not readable from here; the effective values follow)</p>")
    out.append("<details open><summary>effective values (the file with the command line's overrides, as run)"
               "</summary>" + _json_block(sc.get("effective", {})) + "</details>")
    return out


def _provenance(record: dict) -> list[str]:
    fmus = record.get("fmus", {})
    rows: list[tuple[str, object]] = [
        ("status", record.get("status")),
        ("stopped by", record.get("stopped_by") or "-"),
        ("created", record.get("created")),
        ("command", " ".join(str(a) for a in record.get("command", []))),
        ("seeds", json.dumps(record.get("seeds", {}))),
        ("exchange steps done", record.get("steps_done")),
        ("rows recorded", record.get("rows")),
        ("wall time of the stepping loop", f"{record.get('wall_time_s') or float('nan'):.3f} s"),
        ("results file", f"{record.get('results_file', 'results.csv')} (sha256 {record.get('results_sha256')})"),
        ("retried steps", len(record.get("retries", []))),
        ("FMU log messages", len(record.get("log", []))),
    ]
    rows += [(f"FMU {inst}", _Raw(f"<code>{_e(info.get('path'))}</code><br>sha256 <code>{_e(info.get('sha256'))}"
                                  "</code>")) for inst, info in fmus.items()]
    rows += [(f"version {k}", v) for k, v in record.get("versions", {}).items()]
    rows += [(f"machine {k}", v or "-") for k, v in record.get("machine", {}).items()]
    return ["<h2>Provenance (run.json)</h2>", _kv_table(rows)]


def _status_line(status: str, reason: str, failure_time: object) -> str:
    text = f'<span class="status {_e(status)}">{_e(status)}</span>'
    if status != "completed":
        when = f" at t = {failure_time:g} s" if isinstance(failure_time, int | float) else ""
        text += f" {_e(when)}: {_e(reason)}"
    return f"<p>{text}</p>"


def _frames_section(data, out_dir: Path, frames: list[tuple[str, bytes]]) -> list[str]:  # noqa: ANN001
    out = ["<h2>The robot</h2>"]
    animations = [name for name in ANIMATION_NAMES if (out_dir / name).is_file()]
    if frames:
        out.append("<div class=\"figures\">" + "".join(_img(png, caption, caption) for caption, png in frames)
                   + "</div>")
    if animations:
        out.append("<p>animation: " + ", ".join(_file_link(n) for n in animations) + "</p>")
    else:
        out.append(f"<p class=\"muted\">animate it with <code>cdpr-cosim animate {_e(out_dir)} --out "
                   f"{_e(out_dir / 'animation.html')}</code> (or .gif, .mp4; <code>--magnify K</code> enlarges the "
                   "sway)</p>")
    return out


def run_frames(data, dpi: int = 80) -> list[tuple[str, bytes]]:  # noqa: ANN001
    """The frames a run's page shows: the first row, and the last one for a run that did not complete."""
    from cdpr_cosim.viz.scene import Scene

    scene = Scene(data, dpi=dpi)
    frames = [(f"t = {data.time[0]:g} s (first frame)", scene.png(0, failed_here=False))]
    if data.status != "completed":
        frames.append((f"t = {data.end_time:g} s: {data.status} (last recorded frame)", scene.png(len(data.time) - 1)))
    return frames


def write_run_report(out_dir: Path, record: dict | None = None, results: Results | None = None,
                     warnings: list[str] | None = None, analyze: bool = True, frames: bool = True,
                     path: Path | None = None) -> Path:
    """Write ``out_dir/report.html`` (or ``path``) for the run in ``out_dir``; returns its path.

    ``record`` (run.json) and ``results`` are read from ``out_dir`` when not given; ``warnings`` are those of
    ``analyze`` (computed here with ``analyze`` when not given); ``frames``: draw the robot (first frame, and the
    last one of a partial run). A missing piece (no pose recorded, no figures) is said on the page, never an
    error; a directory that is not a run raises :class:`cdpr_cosim.runs.results_io.ResultsFormatError`.
    """
    from cdpr_cosim.runs.record import scenario_from_record
    from cdpr_cosim.runs.results_io import read_run
    from cdpr_cosim.system import robot_loop

    out_dir = Path(out_dir)
    if record is None or results is None:
        record, results = read_run(out_dir)
    sc = scenario_from_record(record)
    status = str(record.get("status", results.status))
    body = [f"<h1>Run {_e(sc.name)}</h1>"]
    if sc.description:
        body.append(f"<p>{_e(sc.description)}</p>")
    body.append(_status_line(status, str(record.get("reason") or ""), record.get("failure_time")))
    summary = record.get("summary")
    if summary is None:
        from cdpr_cosim.runs.metrics import summarize

        summary = summarize(results, sc)
    body += ["<h2>Summary</h2>", _summary_table(summary)]

    data, note = None, ""
    try:
        data = _run_data(record, results)
    except ValueError as exc:
        note = str(exc)
    if warnings is None and analyze and data is not None:
        from cdpr_cosim.analysis.interference import analyze_run

        warnings = analyze_run(results, robot_loop.plant_geometry(sc), sc.tension_min, sc.tension_max).warnings
    body += ["<h2>Warnings (analyze)</h2>", _warnings(warnings, note or "run `cdpr-cosim analyze` on it")]
    if data is not None:
        body += _frames_section(data, out_dir, run_frames(data) if frames else [])
    else:
        body += ["<h2>The robot</h2>", f"<p class=\"muted\">no frame: {_e(note)}</p>"]
    figures = [(name, (out_dir / name).read_bytes()) for name in RUN_FIGURES if (out_dir / name).is_file()]
    body.append("<h2>Figures</h2>")
    if figures:
        body.append("<div class=\"figures\">" + "".join(_img(png, name, name) for name, png in figures) + "</div>")
    else:
        body.append("<p class=\"muted\">no figures in the directory (run without --no-plots to draw them)</p>")
    body += _scenario_section(record)
    body += _provenance(record)
    files = sorted(p.name for p in out_dir.iterdir() if p.is_file() and not p.name.startswith("."))
    body += ["<h2>Files</h2>", "<p>" + ", ".join(_file_link(n) for n in files) + "</p>"]
    path = Path(path) if path is not None else out_dir / "report.html"
    atomic_write_text(path, _page(f"cdpr-cosim run {sc.name}", body))
    return path


# ----------------------------------------------------------------------------------------------- sweeps

def _inline(text: str) -> str:
    """Markdown inline code and bold of an escaped line."""
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", text)


def markdown_html(md: str) -> str:
    """The small Markdown of sweep.md as HTML: headings, bullet lists, pipe tables, paragraphs."""
    out: list[str] = []
    lines = md.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
        elif line.startswith("#"):
            level = min(len(line) - len(line.lstrip("#")), 4)
            out.append(f"<h{level}>{_inline(_e(line.lstrip('#').strip()))}</h{level}>")
            i += 1
        elif line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(_e(lines[i][2:]))}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
        elif line.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append(lines[i])
                i += 1

            def cells(row: str) -> list[str]:
                parts = re.split(r"(?<!\\)\|", row.strip())[1:-1]
                return [p.strip().replace("\\|", "|") for p in parts]

            head, body_rows = cells(rows[0]), [cells(r) for r in rows[2:]]
            table = "<tr>" + "".join(f"<th>{_inline(_e(c))}</th>" for c in head) + "</tr>"
            table += "".join("<tr>" + "".join(f"<td>{_inline(_e(c))}</td>" for c in r) + "</tr>" for r in body_rows)
            out.append(f"<div class=\"wide\"><table>{table}</table></div>")
        else:
            para = []
            while i < len(lines) and lines[i].strip() and not lines[i].startswith(("#", "- ", "|")):
                para.append(lines[i])
                i += 1
            out.append(f"<p>{_inline(_e(' '.join(para)))}</p>")
    return "\n".join(out)


def write_sweep_report(result, files: list[Path], frames: bool = True, max_frames: int = 4) -> Path:  # noqa: ANN001
    """Write ``report.html`` into the sweep's directory (``result``: a
    :class:`cdpr_cosim.studies.sweep.SweepResult` whose sweep.md, study.json and figures are written)."""
    from cdpr_cosim.analysis.interference import analyze_run
    from cdpr_cosim.system import robot_loop
    from cdpr_cosim.viz.scene import RunData, Scene

    out = Path(result.out_dir)
    st, sc = result.study, result.study.scenario
    md = (out / "sweep.md").read_text() if (out / "sweep.md").is_file() else f"# Step-size study {st.name}\n"
    head, sep, runs = md.partition("\n## Runs")  # the figures go before the long table of runs
    body = [markdown_html(head)]
    figures = [p for p in files if p.suffix == ".png" and p.is_file()]
    body.append("<h2>Figures</h2>")
    if figures:
        body.append("<div class=\"figures\">" + "".join(_img(p.read_bytes(), p.name, p.name) for p in figures)
                    + "</div>")
    else:
        body.append("<p class=\"muted\">no figures (plots disabled)</p>")
    if result.trajectories:
        body.append("<h2>The runs overlaid in the trajectory plots</h2>")
        geometry = robot_loop.plant_geometry(sc)
        shown = []
        for label, res in result.trajectories.items():
            try:
                warnings = analyze_run(res, geometry, sc.tension_min, sc.tension_max).warnings
            except (ValueError, KeyError):
                warnings = None
            body.append(f"<h3>{_e(label)}: {_e(res.status)}</h3>" + _warnings(warnings, "no pose recorded"))
            if frames and len(shown) < max_frames and len(res.time) and "plant.x" in res:
                try:
                    data = RunData.from_results(res, geometry, sc.tension_min, sc.tension_max, label, sc.stop_time)
                except ValueError:
                    continue
                shown.append((f"{label}: last frame, t = {data.end_time:g} s ({res.status})",
                              Scene(data, dpi=70).png(len(data.time) - 1)))
        if shown:
            body.append("<div class=\"figures\">" + "".join(_img(png, c, c) for c, png in shown) + "</div>")
            body.append(f"<p class=\"muted\">to watch one of them: <code>cdpr-cosim run {_e(st.scenario_path)} "
                        "--step H --algorithm A [--seed N]</code> with its step, coupling order and seed, then "
                        "<code>cdpr-cosim animate</code> on the run's directory</p>")
    if sep:
        body.append(markdown_html(sep + runs))
    body.append("<h2>Study file</h2>")
    if st.source:
        body.append(f"<p><code>{_e(st.source)}</code></p>")
        try:
            body.append(f"<pre>{_e(Path(st.source).read_text())}</pre>")
        except (OSError, UnicodeDecodeError):
            pass
    if (out / "study.json").is_file():
        try:
            record = json.loads((out / "study.json").read_text())
        except json.JSONDecodeError:
            record = {}
        body.append("<h2>Provenance (study.json)</h2>")
        body.append(_kv_table([("executor", record.get("executor")), ("created", record.get("created"))]
                              + [(f"time {k}", f"{v:.2f} s") for k, v in record.get("timings_s", {}).items()
                                 if isinstance(v, int | float)]
                              + [(f"version {k}", v) for k, v in record.get("versions", {}).items()]))
    names = sorted(p.name for p in out.iterdir() if p.is_file() and not p.name.startswith("."))
    body += ["<h2>Files</h2>", "<p>" + ", ".join(_file_link(n) for n in names) + "</p>"]
    path = out / "report.html"
    atomic_write_text(path, _page(f"cdpr-cosim sweep {st.name}", body))
    return path


def report_run(out_dir: Path, record: dict, results: Results, report: bool = True, animate: bool = False,
               progress: bool = False) -> list[Path]:
    """What ``cdpr-cosim run`` writes after the results: with ``animate`` the run's ``animation.html`` (every
    frame at 25 fps), with ``report`` its ``report.html``; nothing for an interrupted run (a stop request means
    stop now). Returns the files written. Nothing here can lose the results (already written): a failure is
    reported on stderr as a warning and the file is left out."""
    import sys

    out_dir = Path(out_dir)
    files: list[Path] = []
    if results.status == "interrupted":  # a stop request means stop now: `cdpr-cosim report DIR` writes it later
        if progress:
            print(f"cdpr-cosim: the run was interrupted: no report.html (cdpr-cosim report {out_dir} writes it)",
                  file=sys.stderr)
        return files
    if animate:
        from cdpr_cosim.viz.animate import AnimationError
        from cdpr_cosim.viz.animate import animate as make_animation

        try:
            data = _run_data(record, results)
            made = make_animation(data, out_dir / "animation.html", progress=progress)
            files.append(made.path)
            if progress:
                print(f"cdpr-cosim: {made.describe()}", file=sys.stderr)
        except (AnimationError, ValueError) as exc:
            print(f"cdpr-cosim: warning: no animation: {exc}", file=sys.stderr)
    if report:
        t = time.perf_counter()
        try:
            files.append(write_run_report(out_dir, record, results))
        except (OSError, ValueError) as exc:
            print(f"cdpr-cosim: warning: report.html not written: {exc}", file=sys.stderr)
        else:
            if progress:
                print(f"cdpr-cosim: report.html written in {time.perf_counter() - t:.2f} s", file=sys.stderr)
    return files


def _run_data(record: dict, results: Results):  # noqa: ANN202
    from cdpr_cosim.runs.record import scenario_from_record
    from cdpr_cosim.system import robot_loop
    from cdpr_cosim.viz.scene import RunData

    sc = scenario_from_record(record)
    return RunData.from_results(results, robot_loop.plant_geometry(sc), sc.tension_min, sc.tension_max, sc.name,
                                sc.stop_time)
