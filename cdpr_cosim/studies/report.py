"""The files of a finished study: sweep.csv (final), sweep.md, study.json and the PNG figures."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from cdpr_cosim.cosim.recorder import atomic_write_text
from cdpr_cosim.runs.metrics import scaled_or_text
from cdpr_cosim.studies.rows import SweepResult, write_rows
from cdpr_cosim.studies.study import Study


def _f(value: float, scale: float = 1.0, digits: int = 4) -> str:
    value = scaled_or_text(value, scale)
    if isinstance(value, str):
        return value
    if value != 0 and not 1e-3 <= abs(value) < 1e5:
        return f"{value:.3g}"
    return f"{value:.{digits}g}"


def _ms(step: float) -> str:
    return f"{step * 1e3:.6g}"


def _escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def criteria_text(result: SweepResult) -> str:
    c = result.study.criteria
    text = ("completed without an FMU error, every recorded value finite, "
            f"|alpha|, |beta| <= {c.tilt_limit_deg:g} deg, "
            f"and settled: over the last {c.settle_window:g} s the position within {c.settle_tolerance * 1e3:g} mm "
            f"of the end point {tuple(result.study.scenario.end[:3])} m, gamma within {c.gamma_tolerance:g} rad, "
            "and no tension command saturated")
    if c.taut:
        text += f"; every cable taut (tension > 0 N) over the last {c.settle_window:g} s"
    if c.max_sway_growth is not None:
        text += f"; the residual sway may grow at most x{c.max_sway_growth:g} over the hold"
    return text


def markdown(result: SweepResult) -> str:
    """sweep.md: what was run and how, the fitted orders, the boundaries, one table row per run."""
    st, sc = result.study, result.study.scenario
    multi_seed = len({r["seed"] for r in result.rows}) > 1
    n_sweep = sum(r["phase"] == "sweep" for r in result.rows)
    n_boundary = sum(r["phase"] == "boundary" for r in result.rows)
    t = result.timings
    lines = [f"# Step-size study: {st.name}", ""]
    if st.description:
        lines += [st.description, ""]
    lines += [
        f"- scenario: `{st.scenario_path}` ({sc.name}: stop time {sc.stop_time:g} s, move "
        f"{tuple(sc.start)} -> {tuple(sc.end)} in {sc.duration:g} s from t = {sc.t_start:g} s)",
        f"- steps: {st.steps_note}: {', '.join(_ms(h) for h in st.steps)} ms",
        f"- coupling orders: {', '.join(st.algorithms)}"
        + (f"; noise seeds: {', '.join(str(s) for s in sorted({r['seed'] for r in result.rows}))}" if multi_seed
           else ""),
        f"- reference: {result.reference.get('how', result.reference.get('kind'))}",
        f"- stable means: {criteria_text(result)}",
        f"- executor: {result.executor}; {n_sweep} sweep runs + {n_boundary} bisection runs; wall time "
        f"{t.get('total_s', math.nan):.1f} s (sweep and reference {t.get('sweep_s', math.nan):.1f} s, "
        f"bisection {t.get('boundary_s', math.nan):.1f} s, reruns for the trajectory plots "
        f"{t.get('plots_runs_s', math.nan):.1f} s)",
        "",
        "## Convergence order",
        "",
        "Least squares on log(max deviation from the reference) vs log(step), stable runs in the fit range "
        + ("(model e = C (H^p - h^p), h the reference step)" if st.reference == "finest" else "(model e = C H^p)")
        + ".",
        "",
        "| coupling | seed | order p | C [m/s^p] | points | steps used [ms] | max log10 residual |",
        "|---|---|---|---|---|---|---|",
    ]
    for f in result.fits:
        used = f"{_ms(f['min_step'])} .. {_ms(f['max_step'])}" if math.isfinite(f["min_step"]) else "none"
        lines.append(f"| {f['algorithm']} | {f['seed']} | {_f(f['order'])} | {_f(f['constant'])} | {f['points']} "
                     f"| {used} | {_f(f['max_log10_residual'], digits=2)} |")
    lines += ["", "## Stability boundary", "",
              "Largest stable exchange step, bracketed by the sweep and refined by bisection on the integer number "
              f"of steps n (H = T / n with T = {sc.stop_time:g} s, so that every step divides the stop time).", "",
              "| coupling | seed | largest stable step [ms] | n | smallest unstable step [ms] | n | bisection runs "
              "| note | why the step above is unstable |",
              "|---|---|---|---|---|---|---|---|---|"]
    for b in result.boundaries:
        lines.append(f"| {b['algorithm']} | {b['seed']} | {_ms(b['largest_stable_step'])} | {b['n_stable'] or ''} "
                     f"| {_ms(b['smallest_unstable_step'])} | {b['n_unstable'] or ''} | {b['runs']} "
                     f"| {_escape(b['note'])} | {_escape(b['unstable_reason'])} |")
    if not result.boundaries:
        lines.append("| (not searched) | | | | | | | | |")
    lines += asymptotic_lines(result)
    lines += ["", "## Runs", "",
              "Errors: max over the run of |y - y_des| per output (x, y, z in mm, gamma in mrad), the RMS of the "
              "position error norm, the max deviation of the position from the reference. Tilt: the range of "
              "alpha and beta. Sway: residual sway after the move (half peak-to-peak) and its growth over the hold.",
              "",
              "| phase | coupling | " + ("seed | " if multi_seed else "") + "step [ms] | stable | max err x/y/z [mm] "
              "| max err gamma [mrad] | rms err [mm] | max dev. from ref. [mm] | tension range [N] | at limit [s] "
              "| alpha range [deg] | beta range [deg] | sway [deg] | sway growth | predicted growth/s | max cond. "
              "| wall [s] | reason |",
              "|" + "---|" * (19 if multi_seed else 18)]
    for r in result.rows:
        cells = [r["phase"], r["algorithm"]] + ([str(r["seed"])] if multi_seed else []) + [
            _ms(r["step"]), "yes" if r["stable"] else "**no**",
            " / ".join(_f(r[f"max_err_{q}_m"], 1e3, 3) for q in "xyz"), _f(r["max_err_gamma_rad"], 1e3, 3),
            _f(r["rms_tracking_error_m"], 1e3, 3), _f(r["max_reference_deviation_m"], 1e3, 3),
            f"{_f(r['tension_applied_min_N'])} .. {_f(r['tension_applied_max_N'])}", _f(r["time_at_tension_limit_s"]),
            f"{_f(r['alpha_min_deg'], digits=3)} .. {_f(r['alpha_max_deg'], digits=3)}",
            f"{_f(r['beta_min_deg'], digits=3)} .. {_f(r['beta_max_deg'], digits=3)}",
            _f(r["residual_sway_deg"], digits=3), _f(r["sway_growth"], digits=3),
            _f(r.get("predicted_growth_per_s", math.nan), digits=6),
            _f(r["max_condition_number"], digits=3),
            _f(r["wall_time_s"], digits=2), _escape(r["reason"])]
        lines.append("| " + " | ".join(cells) + " |")
    if result.notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in result.notes]
    return "\n".join(lines) + "\n"


def asymptotic_lines(result: SweepResult) -> list[str]:
    """sweep.md's comparison of the two boundaries per coupling order: the finite-horizon one of the runs and
    the asymptotic one of the linearized loop (empty when the boundary was not searched)."""
    if not result.asymptotic_boundaries:
        return []
    lines = ["", "Beside it the asymptotic boundary: the largest step whose loop, linearized at the hold point, has "
             "spectral radius <= 1 (perturbations do not grow however long the hold), by bisection on the "
             "linearization (`cdpr-cosim stability`); `predicted growth/s` in the table of runs is that loop's "
             "growth per second at the run's step. The finite-horizon boundary is where a run still settles "
             "within its horizon and tolerance: a step between the two settles although a perturbation of its hold "
             "grows, too slowly for the criterion to see.",
             "", "| coupling | finite-horizon: largest stable step [ms] | asymptotic: largest stable step [ms] "
             "| asymptotic: smallest unstable step [ms] | note |", "|---|---|---|---|---|"]
    for a in result.asymptotic_boundaries:
        finite = [b for b in result.boundaries if b["algorithm"] == a["algorithm"]]
        horizon = ", ".join(_ms(b["largest_stable_step"]) for b in finite) or "-"
        stable = _ms(a["largest_stable_step"]) if a["found"] else "none" if a["smallest_unstable_step"] else "-"
        unstable = _ms(a["smallest_unstable_step"]) if a["smallest_unstable_step"] else "-"
        lines.append(f"| {a['algorithm']} | {horizon} | {stable} | {unstable} | {_escape(a['note'])} |")
    along = [a for a in result.asymptotic_boundaries if "along_path" in a]
    if along:
        lines += ["", f"Along the path (`[stability] along_path_points`): the same linearization at "
                  f"{along[0]['along_path']['points']} points of the reference path, the law scheduled at each "
                  "(`cdpr-cosim stability --along-path`); the worst over the path beside the hold point's.",
                  "", "| coupling | hold point: largest stable step [ms] | along the path, worst: largest stable "
                  "step [ms] | note |", "|---|---|---|---|"]
        for a in along:
            p = a["along_path"]
            hold = _ms(a["largest_stable_step"]) if a["found"] else "-"
            worst = (f"> {_ms(max(result.study.steps))}" if p["stable_to_max"] else
                     _ms(p["largest_stable_step"]) if p["largest_stable_step"] is not None else "-")
            lines.append(f"| {a['algorithm']} | {hold} | {worst} | {_escape(p['note'])} |")
    return lines


def study_inputs(st: Study) -> dict:
    """What the study's runs depended on, by content: the base scenario's digest (its canonical form, its robot
    file's and [system] SSP package's bytes; :func:`~cdpr_cosim.runs.record.scenario_digest`) and its robot
    file's SHA-256; the FMUs' are in every row (``fmus_sha256``)."""
    from cdpr_cosim.runs.record import scenario_digest

    sc = st.scenario
    robot = {"robot": {"file": str(sc.robot_file), "sha256": sc.robot.sha256}} if sc.robot is not None else {}
    return {"scenario_digest": scenario_digest(sc), **robot}


def summary_record(result: SweepResult) -> dict:
    """study.json: the study's settings, the reference, fits, boundaries, timings and notes."""
    from cdpr_cosim.runs.record import package_versions

    st = result.study
    return {
        "study": {"name": st.name, "file": str(st.source) if st.source else None, "description": st.description,
                  "scenario": str(st.scenario_path), "steps": st.steps, "steps_note": st.steps_note,
                  "algorithms": st.algorithms, "seeds": sorted({r["seed"] for r in result.rows}),
                  "criteria": vars(st.criteria), "boundary_tolerance": st.boundary_tolerance},
        "inputs": study_inputs(st),
        "reference": result.reference,
        "fits": result.fits,
        "boundaries": result.boundaries,
        "asymptotic_boundaries": result.asymptotic_boundaries,
        "linearization": result.linearization,
        "runs": {"sweep": sum(r["phase"] == "sweep" for r in result.rows),
                 "boundary": sum(r["phase"] == "boundary" for r in result.rows),
                 "stable": sum(bool(r["stable"]) for r in result.rows),
                 "errors": len(result.errors)},
        "executor": result.executor,
        "timings_s": result.timings,
        "notes": result.notes,
        "versions": package_versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def write_outputs(result: SweepResult, plots: bool = True) -> list[Path]:
    """Write sweep.csv, sweep.md, study.json, (with ``plots``) the figures, and report.html (all of it on one
    self-contained page, :func:`cdpr_cosim.viz.report.write_sweep_report`) into ``result.out_dir``."""
    out = Path(result.out_dir)
    files = [out / "sweep.csv", out / "sweep.md", out / "study.json"]
    write_rows(result.rows, files[0])
    atomic_write_text(files[1], markdown(result))
    atomic_write_text(files[2], json.dumps(summary_record(result), indent=2, default=str, allow_nan=True) + "\n")
    if plots and result.rows:
        from cdpr_cosim.studies.plots import plot_error_vs_step, plot_margins_vs_step

        sc = result.study.scenario
        files.append(plot_error_vs_step(result.rows, result.fits, result.boundaries, out / "error_vs_step.png",
                                        result.study.name))
        files.append(plot_margins_vs_step(result.rows, out / "margins_vs_step.png", sc.tension_min, sc.tension_max,
                                          result.study.criteria.tilt_limit_deg, result.study.name))
        hold = sc.stop_time - (sc.t_start + sc.duration)
        if hold > 0 and any(math.isfinite(r.get("predicted_growth_per_s", math.nan)) for r in result.rows):
            from cdpr_cosim.studies.plots import plot_growth_vs_step

            files.append(plot_growth_vs_step(result.rows, result.boundaries, result.asymptotic_boundaries,
                                             out / "growth_vs_step.png", 0.75 * hold, result.study.name))
        if result.trajectories:
            from cdpr_cosim.runs.plots import plot_comparison

            files += plot_comparison(result.trajectories, out, stem="trajectories")
    from cdpr_cosim.viz.report import write_sweep_report

    files.append(write_sweep_report(result, files))
    return files
