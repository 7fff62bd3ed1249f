"""Robustness study: the controller's model differs from the plant (payload mass, CoM depth, anchor errors).

A study file (TOML) names a base scenario and a list of cases; each case perturbs the **controller's copy**
of the model (``[controller].model`` of the scenario, FMU parameter names; the plant keeps the true model):

    [study]
    name = "robustness"
    scenario = "paper_nominal.toml"     # the base scenario, relative to the study file
    description = "..."

    [[case]]
    name = "payload +20%"
    payload_mass_scale = 1.2            # the controller believes the payload is 1.2 x heavier
    com_depth_scale = 1.0               # scales the depths below the attachment plane (platform CoM, payload)
    anchor_offset = { "anchor[2].x" = 0.03 }   # [m] added to the controller's anchor coordinates
    model = { }                         # further FMU parameters for the controller's model, verbatim

    [random]                            # optional: cases drawn at random (cdpr_cosim.analysis.robustness_random)
    draws = 200
    seed = 1
    payload_mass_scale = [0.8, 1.2]
    com_depth_scale = [0.8, 1.2]
    anchor_offset = 0.02                # [m] bound of each anchor coordinate's error

Payload mass and CoM depth change the combined mass, the combined CoM (so the attach[i].z values) and the
inertia: the controller's model is rebuilt with :func:`cdpr_cosim.model.geometry.build_geometry` from the
preset's plate-and-payload description. Every case runs as a co-simulation (:func:`cdpr_cosim.runs.run.simulate`).
A study with drawn cases also writes ``robustness_draws.csv`` (each case's errors) and a census of the outcomes
(holds / tumbles / fails with 95 % intervals) in its tables; its figure then shows the outcomes over the drawn
errors instead of one time series per case.
"""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from cdpr_cosim.analysis.robustness_random import RandomSpec, census_lines, draw_cases, outcome, parse_random
from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.model import geometry as geo
from cdpr_cosim.model.sway_identify import IdentifySettings
from cdpr_cosim.runs.output_dir import prepare_directory
from cdpr_cosim.scenario.bounds import MAX_LENGTH, check_model_parameter
from cdpr_cosim.scenario.parse import checked_model, load_scenario
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError, expect_name, expect_number, expect_string, read_toml

__all__ = ["Case", "Study", "controller_model", "load_study", "run_study"]

_CASE_KEYS = ("name", "payload_mass_scale", "com_depth_scale", "anchor_offset", "model")
_STUDY_KEYS = ("name", "scenario", "description")
_ANCHOR_NAMES = tuple(n for n in geo.FMU_PARAMETER_NAMES if n.startswith("anchor["))


@dataclass(frozen=True)
class Case:
    """One perturbation of the controller's model (see the module docstring)."""

    name: str
    payload_mass_scale: float = 1.0
    com_depth_scale: float = 1.0
    anchor_offset: dict[str, float] = field(default_factory=dict)
    model: dict[str, float] = field(default_factory=dict)


@dataclass
class Study:
    name: str
    description: str
    scenario: Scenario
    cases: list[Case]
    source: Path | None = None
    #: the ``[random]`` table when the study draws cases (they follow the fixed ones in ``cases``)
    random: RandomSpec | None = None


#: at most this many cases in a study, and a scale of the payload mass or the depths within (0, MAX_SCALE]
MAX_CASES = 1000
MAX_SCALE = 1e3
#: a study with more cases keeps no per-case time series (memory) and plots the outcomes instead
MAX_PLOTTED_CASES = 20


def _num(value: object, where: str, positive: bool = False) -> float:
    if positive:
        return expect_number(value, where, positive=True, high=MAX_SCALE)
    return expect_number(value, where, low=-MAX_LENGTH, high=MAX_LENGTH)


def load_study(path: str | Path) -> Study:
    """Read and validate a robustness study file; errors are :class:`ScenarioError` naming file and key. Each
    case's controller model goes through the scenario's checks of ``[controller].model`` (ranges, a positive
    definite inertia)."""
    path = Path(path)
    data = read_toml(path, "study")
    for key in data:
        if key not in ("study", "case", "random"):
            raise ScenarioError(f"{path}: {key}: unknown section (allowed: study, case, random)")
    study = data.get("study", {})
    if not isinstance(study, dict):
        raise ScenarioError(f"{path}: study: expected a table")
    for key in study:
        if key not in _STUDY_KEYS:
            raise ScenarioError(f"{path}: study.{key}: unknown key (allowed: {', '.join(_STUDY_KEYS)})")
    if "scenario" not in study or not isinstance(study["scenario"], str):
        raise ScenarioError(f"{path}: study.scenario: required, the base scenario file")
    base = load_scenario(path.parent / study["scenario"])
    if base.robot_file is not None:
        raise ScenarioError(f"{path}: study.scenario: its cases rebuild the paper's presets; a scenario with a "
                            "[robot] file is not supported by robustness studies yet")
    if base.geometry_parameters:
        raise ScenarioError(f"{path}: study.scenario: the base scenario overrides geometry parameters; the study "
                            "rebuilds the controller's model from the preset and needs a plain preset plant")
    cases = []
    raw_cases = data.get("case", [])
    if not isinstance(raw_cases, list) or not (raw_cases or "random" in data):
        raise ScenarioError(f"{path}: case: give at least one [[case]] or a [random] table")
    if len(raw_cases) > MAX_CASES:
        raise ScenarioError(f"{path}: case: {len(raw_cases)} cases; at most {MAX_CASES}")
    spec = None
    if "random" in data:
        spec = parse_random(data["random"], f"{path}: random", MAX_CASES - len(raw_cases), MAX_SCALE)
    for n, entry in enumerate(raw_cases):
        where = f"{path}: case[{n}]"
        if not isinstance(entry, dict):
            raise ScenarioError(f"{where}: expected a table")
        for key in entry:
            if key not in _CASE_KEYS:
                raise ScenarioError(f"{where}.{key}: unknown key (allowed: {', '.join(_CASE_KEYS)})")
        offsets = entry.get("anchor_offset", {})
        model = entry.get("model", {})
        for key, table, allowed in (("anchor_offset", offsets, _ANCHOR_NAMES), ("model", model,
                                                                              geo.FMU_PARAMETER_NAMES)):
            if not isinstance(table, dict):
                raise ScenarioError(f"{where}.{key}: expected a table")
            for name in table:
                if name not in allowed:
                    raise ScenarioError(f"{where}.{key}.{name}: unknown parameter (allowed: {', '.join(allowed)})")
        case = Case(
            name=expect_string(entry.get("name", f"case {n}"), f"{where}.name"),
            payload_mass_scale=_num(entry.get("payload_mass_scale", 1.0), f"{where}.payload_mass_scale", True),
            com_depth_scale=_num(entry.get("com_depth_scale", 1.0), f"{where}.com_depth_scale", True),
            anchor_offset={k: _num(v, f"{where}.anchor_offset.{k}") for k, v in offsets.items()},
            model={k: check_model_parameter(k, v, f"{where}.model.{k}") for k, v in model.items()},
        )
        _check_model(base, case, f"{where} (the controller's model it gives)")
        cases.append(case)
    if spec is not None:
        for drawn in draw_cases(spec, _ANCHOR_NAMES):
            case = Case(**drawn)
            _check_model(base, case, f"{path}: random, {case.name} (the controller's model it gives)")
            cases.append(case)
    return Study(expect_name(study.get("name", path.stem), f"{path}: study.name"),
                 expect_string(study.get("description", ""), f"{path}: study.description"), base, cases, path,
                 spec)


def _check_model(base: Scenario, case: Case, where: str) -> None:
    """Refuse a case whose controller model the scenario's checks of ``[controller].model`` refuse (without
    parsing the base scenario again for every case)."""
    checked_model(base, controller_model(base.preset, case), f"{where}: controller.model")


def controller_model(preset_name: str, case: Case) -> dict[str, float]:
    """The controller's model parameters (FMU names) for a case: the preset rebuilt with the payload mass
    and the depths (platform CoM, payload) scaled, anchors offset, then ``case.model`` applied."""
    mapping = geo.PRESET_MAPPINGS[preset_name]
    g = geo.build_geometry(
        preset_name, anchors=geo.PRESET_ANCHORS, corners=geo.PRESET_CORNERS, cable_to_corner=mapping,
        platform_mass=10.0, platform_com_depth=0.2 * case.com_depth_scale, plate_size=0.5,
        payload_mass=20.0 * case.payload_mass_scale, payload_depth=0.4 * case.com_depth_scale, room=geo.DEFAULT_ROOM)
    params = g.fmu_parameters()
    for name, delta in case.anchor_offset.items():
        params[name] += delta
    params.update(case.model)
    return params


@dataclass(frozen=True)
class CaseResult:
    """Metrics of one case (tracking errors [m], margins [N], tilt and sway [deg], saturation [s])."""

    name: str
    status: str
    max_tracking_error_m: float
    rms_tracking_error_m: float
    final_position_error_m: float
    min_tension_margin_N: float
    max_tilt_deg: float
    residual_sway_deg: float
    saturation_time_s: float
    failure_time_s: float = math.nan
    results: Results | None = None


_COLUMNS = ("case", "status", "failure_time_s", "max_tracking_error_m", "rms_tracking_error_m",
            "final_position_error_m", "min_tension_margin_N", "max_tilt_deg", "residual_sway_deg", "saturation_time_s")


def _metrics(name: str, results: Results, sc: Scenario) -> CaseResult:
    from cdpr_cosim.runs.metrics import summarize

    m = summarize(results, sc)
    columns = [f"plant.tension[{i}]" for i in range(1, 5)]
    margin = math.nan  # a run that failed in its initialization has no rows
    if len(results.time) and all(c in results for c in columns):
        T = results.stack(columns)
        margin = float(np.nanmin(np.minimum(T - sc.tension_min, sc.tension_max - T)))
    return CaseResult(name, results.status, float(m["max_tracking_error_m"]), float(m["rms_tracking_error_m"]),
                      float(m["final_position_error_m"]), margin, float(m["max_tilt_deg"]),
                      float(m["residual_sway_deg"]), float(m["saturation_time_s"]),
                      float(results.failure_time) if results.failure_time is not None else math.nan, results)


def run_study(study: Study, out_dir: Path | None = None, law: str | None = None) -> tuple[list[CaseResult],
                                                                                         list[Path]]:
    """Run every case (serially; each is one co-simulation of a fraction of a second) and write
    ``robustness.csv``, ``robustness.md`` and ``robustness.png`` (and ``robustness_draws.csv`` for drawn cases)
    into ``out_dir`` when given. ``law`` (``"paper"`` | ``"sway-damping"``) replaces the base scenario's control
    law. A SIGTERM or Ctrl-C ends the study after the case it arrives in (that case is not counted): the tables
    of the cases done are written, saying so, and KeyboardInterrupt is raised (the command exits with 130)."""
    from cdpr_cosim.runs.run import StopFlag, simulate_series

    if out_dir is not None:
        out_dir = prepare_directory(Path(out_dir))  # before the runs: a bad --out is refused at once
    rows = []
    base = study.scenario if law is None else replace(study.scenario, law=law)
    if base.law == "paper":  # identification is the sway-damping law's
        base = replace(base, identify=IdentifySettings())
    keep = len(study.cases) <= MAX_PLOTTED_CASES
    total = len(study.cases)
    scenarios = [replace(base, controller_model=controller_model(study.scenario.preset, case),
                         name=f"{study.name}: {case.name}") for case in study.cases]
    with StopFlag() as flag:  # one for the whole study: a signal ends it after the case it arrives in
        series = zip(study.cases, scenarios, simulate_series(scenarios, flag), strict=False)  # stops with the runs
        for k, (case, sc, results) in enumerate(series):
            row = _metrics(case.name, results, sc)
            rows.append(row if keep else replace(row, results=None))
            if not keep and (k + 1) % max(1, total // 10) == 0:
                print(f"robustness{f' ({law})' if law else ''}: {k + 1} of {total} cases", file=sys.stderr,
                      flush=True)
        stopped = len(rows) < total
        if stopped:
            study = _first_cases(study, len(rows))
        files: list[Path] = []
        if out_dir is not None and rows:  # a signal now is held off until the files are written
            files = _write_tables(study, rows, out_dir / "robustness",
                                  f"Interrupted ({flag.signal_name}) after {len(rows)} of {total} cases: these "
                                  "tables cover those." if stopped else None,
                                  law_label(base) if base.identify.enabled else None)
            files.append((_plot if keep else _plot_draws)(study, rows, out_dir / "robustness.png"))
            if study.random is not None:
                files.append(_write_draws(study, out_dir / "robustness_draws.csv"))
    if stopped:
        where = f"; the tables in {out_dir} cover those" if files else ""
        raise KeyboardInterrupt(f"({flag.signal_name or 'stop requested'}) after {len(rows)} of {total} "
                                f"cases{where}")
    return rows, files


def _first_cases(study: Study, n: int) -> Study:
    """The study cut to its first ``n`` cases (an interrupted study's tables); its draws, if any, counted anew."""
    fixed = len(study.cases) - (study.random.draws if study.random is not None else 0)
    spec = study.random
    if spec is not None:
        spec = replace(spec, draws=n - fixed) if n > fixed else None
    return replace(study, cases=study.cases[:n], random=spec)


def _write_draws(study: Study, path: Path) -> Path:
    """Each case's model errors: the two scales and the 12 anchor offsets [m] (0 where the case has none)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "payload_mass_scale", "com_depth_scale", *_ANCHOR_NAMES])
        for c in study.cases:
            w.writerow([c.name, c.payload_mass_scale, c.com_depth_scale,
                        *(c.anchor_offset.get(n, 0.0) for n in _ANCHOR_NAMES)])
    return path


def _values(r: CaseResult) -> list:
    return [r.name, r.status, r.failure_time_s, r.max_tracking_error_m, r.rms_tracking_error_m,
            r.final_position_error_m, r.min_tension_margin_N, r.max_tilt_deg, r.residual_sway_deg, r.saturation_time_s]


def law_label(sc: Scenario, law: str | None = None) -> str:
    """The control law ``law`` (default the scenario's) of a run of ``sc`` as the tables name it: ``paper``,
    ``sway-damping`` or ``sway-damping + identification`` (the scenario's identification applies to the
    sway-damping law only; :func:`run_study` drops it for the paper's)."""
    law = sc.law if law is None else law
    return law + (" + identification" if law != "paper" and sc.identify.enabled else "")


def _write_tables(study: Study, rows: list[CaseResult], stem: Path, note: str | None = None,
                  law: str | None = None) -> list[Path]:
    with open(stem.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(_COLUMNS)
        for r in rows:
            w.writerow(_values(r))
    described = study.description + (f"{'' if study.description.endswith('.') else '.'} Control law: {law}."
                                      if law else "")
    lines = [f"# {study.name}", "", described, "",
             "| case | status | max tracking error [mm] | RMS [mm] | final error [mm] | min tension margin [N] | "
             "max tilt [deg] | residual sway [deg] | saturated [s] |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        status = r.status + (f" at {r.failure_time_s:.2f} s" if math.isfinite(r.failure_time_s) else "")
        diverged = r.status != "completed"
        tilt = f"{r.max_tilt_deg:.2f}"
        if not math.isfinite(r.max_tilt_deg):
            tilt = "-"  # no rows: it failed in its initialization
        elif diverged and not r.max_tilt_deg < 90:
            tilt = ">90 (diverged)"
        sway = "-" if diverged else f"{r.residual_sway_deg:.4f}"
        lines.append(f"| {r.name} | {status} | {1e3 * r.max_tracking_error_m:.3f} | "
                     f"{1e3 * r.rms_tracking_error_m:.3f} | {1e3 * r.final_position_error_m:.3f} | "
                     f"{r.min_tension_margin_N:.1f} | {tilt} | {sway} | {r.saturation_time_s:.3f} |")
    lines += ["", "Min tension margin: distance of the applied tensions to the nearest limit (0: saturated). "
              "A failed run stopped when the plant reached an Euler-angle singularity or a non-finite state; "
              "its metrics cover the rows up to then."]
    if study.random is not None:
        lines = lines[:4] + _census(study, rows) + [""] + lines[4:]
    if note:
        lines = lines[:2] + [f"**{note}**", ""] + lines[2:]
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    return [stem.with_suffix(".csv"), stem.with_suffix(".md")]


def _census(study: Study, rows: list[CaseResult]) -> list[str]:
    """The census lines of the drawn cases (and of the fixed ones when there are any)."""
    spec = study.random
    assert spec is not None
    drawn = rows[len(rows) - spec.draws:]
    lines = [f"Drawn model errors (seed {spec.seed}): payload mass x U{list(spec.payload_mass_scale)}, CoM depth x "
             f"U{list(spec.com_depth_scale)}, each anchor coordinate + U[-{spec.anchor_offset:g}, "
             f"{spec.anchor_offset:g}] m.", "", *census_lines(drawn, "drawn cases")]
    if len(drawn) < len(rows):
        lines += ["", *census_lines(rows[:len(rows) - spec.draws], "fixed cases")]
    return lines


def _plot_draws(study: Study, rows: list[CaseResult], path: Path) -> Path:
    """The outcomes over the model errors: payload scale against depth scale, and the largest anchor error
    against the final position error, one marker per case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {"holds": "C2", "tumbles": "C1", "fails": "C3"}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    scales_vary = len({(c.payload_mass_scale, c.com_depth_scale) for c in study.cases}) > 1
    groups = {}  # outcome -> the largest anchor coordinate error [mm] of each of its cases
    for name in colors:
        pick = [(c, r) for c, r in zip(study.cases, rows, strict=True) if outcome(r) == name]
        groups[name] = [1e3 * max((abs(v) for v in c.anchor_offset.values()), default=0.0) for c, _ in pick]
        if not pick:
            continue
        label = f"{name} ({len(pick)})"
        if scales_vary:
            axes[0].scatter([c.payload_mass_scale for c, _ in pick], [c.com_depth_scale for c, _ in pick], s=12,
                            color=colors[name], label=label)
        err = [1e3 * r.final_position_error_m if name == "holds" else 1e3 for _, r in pick]
        axes[1].scatter(groups[name], np.maximum(np.nan_to_num(err, nan=1e3), 1e-6), s=12, color=colors[name],
                        label=label)
    if scales_vary:
        axes[0].set_xlabel("payload mass scale of the controller's model")
        axes[0].set_ylabel("CoM depth scale")
    else:  # the payload is the same in every case: the outcomes over the anchor errors
        axes[0].hist([groups[n] for n in colors], bins=12, stacked=True, color=list(colors.values()),
                     label=[f"{n} ({len(groups[n])})" for n in colors])
        axes[0].set_xlabel("largest anchor coordinate error [mm]")
        axes[0].set_ylabel("cases")
    axes[1].set_xlabel("largest anchor coordinate error [mm]")
    axes[1].set_ylabel("final position error [mm] (not holding: 1000)")
    axes[1].set_yscale("log")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(f"{study.name}: outcome per case ({len(rows)} cases)", fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _plot(study: Study, rows: list[CaseResult], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), constrained_layout=True,
                             gridspec_kw={"width_ratios": [2.2, 1, 1]})
    for r in rows:
        res = r.results
        if res is None or not len(res.time):  # none kept, or failed in its initialization
            continue
        err = np.linalg.norm(res.stack([f"plant.{c}" for c in "xyz"]) - res.stack([f"trajectory.{c}_des"
                                                                                   for c in "xyz"]), axis=1)
        axes[0].semilogy(res.time, np.maximum(err, 1e-9) * 1e3, lw=0.9, label=r.name)
    axes[0].set_xlabel("time [s]")
    axes[0].set_ylabel("position tracking error [mm]")
    if axes[0].get_lines():  # outside the curves: below the axes
        axes[0].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, frameon=False)
    axes[0].grid(alpha=0.3, which="both")
    names = [f"{r.name} (failed at {r.failure_time_s:.2f} s)" if r.status == "failed" else r.name for r in rows]
    ypos = np.arange(len(rows))
    errors = np.array([1e3 * r.max_tracking_error_m for r in rows])
    shown = np.where(np.isfinite(errors) & (errors > 0), errors, np.nan)
    failed = np.array([r.status != "completed" for r in rows])
    axes[1].barh(ypos, np.nan_to_num(shown, nan=0.0), color=np.where(failed, "C3", "C0"),
                 hatch=None, edgecolor="none")
    for y in ypos[failed]:  # a failed run's error is that of its blown-up rows: marked, not read as a size
        axes[1].barh(y, np.nan_to_num(shown[y], nan=0.0), color="none", edgecolor="k", hatch="//", lw=0)
    if np.nanmax(shown, initial=0.0) > 0:  # completed rows (um to mm) beside failed ones (m): a log axis shows both
        axes[1].set_xscale("log")
    axes[1].set_xlabel("max tracking error [mm], log\n(red, hatched: failed)")
    axes[2].barh(ypos, [r.min_tension_margin_N for r in rows], color=["C2" if r.min_tension_margin_N > 0 else "C3"
                                                                      for r in rows])
    axes[2].set_xlabel("min tension margin [N]")
    for ax in axes[1:]:
        ax.set_yticks(ypos, names, fontsize=7)
        ax.invert_yaxis()
        ax.grid(alpha=0.3, axis="x")
    axes[2].set_yticklabels([])
    fig.suptitle(f"{study.name}: the controller's model differs from the plant", fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def compare_laws(study: Study, out_dir: Path) -> list[Path]:
    """The study with each control law (:data:`cdpr_cosim.model.sway_damping.LAWS`), each law's tables and plot
    in ``out_dir/<law>/``, and a side-by-side table ``out_dir/robustness_laws.md`` (and ``.csv``)."""
    from cdpr_cosim.model.sway_damping import LAWS

    out_dir = Path(out_dir)
    results, files = {}, []
    for law in LAWS:
        results[law], law_files = run_study(study, out_dir / law, law=law)
        files += law_files

    names = {law: law_label(study.scenario, law) for law in LAWS}

    def cells(r: CaseResult) -> list[str]:
        held = outcome(r) == "holds"
        status = r.status + (f" at {r.failure_time_s:.2f} s" if math.isfinite(r.failure_time_s) else "")
        if outcome(r) == "tumbles":
            status += " (tumbled)"
        tilt = f"{r.max_tilt_deg:.2f}" if held else (">90" if math.isfinite(r.max_tilt_deg) else "-")
        return [status, f"{1e3 * r.final_position_error_m:.3f}" if held else "-",
                f"{r.residual_sway_deg:.4f}" if held else "-", tilt]

    head = ["case"] + [f"{names[law]}: {c}" for law in LAWS
                       for c in ("status", "final error [mm]", "residual sway [deg]", "max tilt [deg]")]
    lines = [f"# {study.name}: the two control laws", "", study.description, ""]
    if study.random is not None:
        for law in LAWS:
            lines += [f"## {names[law]}", "", *_census(study, results[law]), ""]
        lines += _cross_table(study, results) + [""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    with open(out_dir / "robustness_laws.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for k, case in enumerate(study.cases):
            row = [case.name] + [c for law in LAWS for c in cells(results[law][k])]
            w.writerow(row)
            lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Residual sway: half the peak-to-peak of alpha, beta after the move; tumbled: completed with a tilt "
              "beyond 90 deg. Per-law details in the subdirectories."]
    (out_dir / "robustness_laws.md").write_text("\n".join(lines) + "\n")
    return [*files, out_dir / "robustness_laws.md", out_dir / "robustness_laws.csv"]


def _cross_table(study: Study, results: dict[str, list[CaseResult]]) -> list[str]:
    """How many drawn cases each pair of laws holds (both, only one, neither); two laws."""
    spec = study.random
    assert spec is not None
    first, second = results
    label = {law: law_label(study.scenario, law) for law in results}
    pairs = [(outcome(a) == "holds", outcome(b) == "holds")
             for a, b in zip(results[first][-spec.draws:], results[second][-spec.draws:], strict=True)]
    cells = [("both hold", (True, True)), (f"only {label[first]} holds", (True, False)),
             (f"only {label[second]} holds", (False, True)), ("neither holds", (False, False))]
    return [f"### the drawn cases, law by law: {spec.draws} cases", "", "| | cases |", "|---|---|",
            *(f"| {name} | {pairs.count(key)} |" for name, key in cells)]
