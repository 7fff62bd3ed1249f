"""The benchmark's report: the summaries of the raw results (medians per case, the studies' fits), the
record written as JSON (:func:`assemble`), the performance targets and the printed report.

Conventions: ``us_per_step`` is microseconds per exchange step (median over the repeats); the real-time factor
is simulated time over wall time (> 1: faster than real time); ``ratio_vs_X`` is our time over X's time.
"""

from __future__ import annotations

import statistics
from typing import Any

from benchmarks.harness import OURS, ROOT, SCENARIO, STEP, THREAD_ENV


def _linear_fit(x: list[list[float]], y: list[float]) -> dict:
    """Least squares y = c0 + sum c_j x_j; returns coefficients and R^2."""
    import numpy as np

    a = np.column_stack([np.ones(len(y)), np.asarray(x, dtype=float)])
    yv = np.asarray(y, dtype=float)
    coef, *_ = np.linalg.lstsq(a, yv, rcond=None)
    residual = yv - a @ coef
    ss_tot = float(((yv - yv.mean()) ** 2).sum())
    r2 = 1.0 - float((residual ** 2).sum()) / ss_tot if ss_tot > 0 else 1.0
    return {"intercept": float(coef[0]), "slopes": [float(c) for c in coef[1:]], "r2": r2}


def _median(values: list[float | None]) -> float | None:
    """The median of the values that are not None (None if there are none)."""
    vals = [v for v in values if v is not None]
    return statistics.median(vals) if vals else None


def summarize(raw: dict[str, list[dict]], labels: dict[str, tuple[str, dict, str]], sim_time: float) -> dict:
    """Per labelled case: median wall and CPU microseconds per exchange step over its runs, their spread, the
    real-time factor, the wall time for the scenario of ``sim_time`` [s], memory [MB], build + initialize
    time [s], final error [m], and the case's time against ours (``ratio_ours_over_this``, ``times_ours``)."""
    cases = {}
    for label, (_, _, description) in labels.items():
        runs = raw[label]
        per_step = [r["wall_s"] / r["n_steps"] for r in runs]
        wall = statistics.median(per_step)
        cpu = statistics.median(r["cpu_s"] / r["n_steps"] for r in runs)
        entry = {"description": description, "us_per_step": wall * 1e6, "cpu_us_per_step": cpu * 1e6,
                 "us_per_step_min": min(per_step) * 1e6, "us_per_step_max": max(per_step) * 1e6,
                 "wall_s_for_scenario": wall * round(sim_time / STEP),
                 "real_time_factor": STEP / wall,
                 "peak_rss_mb": _median([r.get("peak_rss_mb") for r in runs]),
                 "run_rss_growth_mb": _median([r.get("rss_growth_mb") for r in runs]),
                 "traced_peak_mb": _median([r.get("traced_peak_mb") for r in runs]),
                 "build_init_s": _median([r.get("build_init_s") for r in runs]),
                 "final_error_m": _median([r.get("final_error_m") for r in runs]),
                 "repeats": len(runs)}
        cases[label] = entry
    ours = cases[OURS]["us_per_step"]
    for entry in cases.values():
        entry["ratio_ours_over_this"] = ours / entry["us_per_step"]
        entry["times_ours"] = entry["us_per_step"] / ours
    return cases


def summarize_substeps(children: list[dict]) -> dict:
    """Medians per substep count over every study run, and the fit us_per_dostep = a + b substeps."""
    points = [p for c in children for p in c["points"]]
    subs = sorted({p["substeps"] for p in points})
    out = []
    for sub in subs:
        sel = [p for p in points if p["substeps"] == sub]
        wall = statistics.median(p["us_per_dostep"] for p in sel)
        cpu = statistics.median(p["cpu_us_per_dostep"] for p in sel)
        out.append({"substeps": sub, "us_per_dostep": wall, "cpu_us_per_dostep": cpu,
                    "us_per_rk4_substep": wall / sub, "samples": len(sel)})
    fit = _linear_fit([[p["substeps"]] for p in out], [p["us_per_dostep"] for p in out])
    cfit = _linear_fit([[p["substeps"]] for p in out], [p["cpu_us_per_dostep"] for p in out])
    return {"step": 1e-3, "points": out,
            "fit_us_per_dostep": {"per_substep_us": fit["slopes"][0], "per_dostep_us": fit["intercept"],
                                  "r2": fit["r2"]},
            "fit_cpu_us_per_dostep": {"per_substep_us": cfit["slopes"][0], "per_dostep_us": cfit["intercept"],
                                      "r2": cfit["r2"]}}


def summarize_linearity(children: list[dict]) -> dict:
    """Median wall and CPU time per (mode, H, stop time) over every study run; linear fits of the time in
    the number of exchange steps (all H together), per H in the stop time, and for the 1 ms integrator
    in steps and RK4 substeps together."""
    runs = [r for c in children for r in c["runs"]]
    out = {}
    for mode in ("one_rk4_per_step", "integrator_1ms"):
        keys = sorted({(r["step"], r["stop_time"]) for r in runs if r["mode"] == mode})
        pts = []
        for H, T in keys:
            sel = [r for r in runs if r["mode"] == mode and r["step"] == H and r["stop_time"] == T]
            pts.append({"step": H, "stop_time": T, "n_steps": sel[0]["n_steps"], "rk4_substeps": sel[0]["rk4_substeps"],
                        "wall_s": statistics.median(r["wall_s"] for r in sel),
                        "cpu_s": statistics.median(r["cpu_s"] for r in sel),
                        "min_wall_s": min(r["wall_s"] for r in sel), "samples": len(sel)})
        entry: dict = {"points": pts}
        for key, clock in (("", "wall_s"), ("cpu_", "cpu_s"), ("min_", "min_wall_s")):
            f1 = _linear_fit([[p["n_steps"]] for p in pts], [p[clock] for p in pts])
            entry[f"{key}fit_vs_steps"] = {"us_per_step": f1["slopes"][0] * 1e6, "intercept_ms": f1["intercept"] * 1e3,
                                           "r2": f1["r2"]}
            if mode == "integrator_1ms":
                f2 = _linear_fit([[p["n_steps"], p["rk4_substeps"]] for p in pts], [p[clock] for p in pts])
                entry[f"{key}fit_vs_steps_and_substeps"] = {
                    "us_per_step": f2["slopes"][0] * 1e6, "us_per_rk4_substep": f2["slopes"][1] * 1e6,
                    "intercept_ms": f2["intercept"] * 1e3, "r2": f2["r2"]}
            per_h = {}
            for H in sorted({p["step"] for p in pts}):
                sel = [p for p in pts if p["step"] == H]
                fh = _linear_fit([[p["stop_time"]] for p in sel], [p[clock] for p in sel])
                per_h[f"{H * 1e3:g} ms"] = {"s_per_simulated_s": fh["slopes"][0], "r2": fh["r2"]}
            entry[f"{key}fit_vs_stop_time_per_step"] = per_h
        out[mode] = entry
    return out


def assemble(raw: dict[str, list[dict]], extra_raw: dict[str, list[dict]], traced: dict[str, Any],
             labels: dict[str, tuple[str, dict, str]], *, command: str, date: str, quick: bool, repeats: int,
             stop_time: float, machine: dict, versions: dict, fmu_hashes: dict, sweep: dict) -> dict:
    """The benchmark's record (the JSON file) from the raw results of ``harness.measure_interleaved`` and
    what the parent found out about the run (``date``: ISO 8601; ``stop_time`` [s]); targets included."""
    cases = summarize(raw, labels, stop_time)
    for label, value in traced.items():
        cases[label]["traced_peak_mb"] = value

    def us(label: str) -> float:
        return cases[label]["us_per_step"]

    lib = raw["libcosim"][0]
    # study summaries: medians over the study runs
    breakdown = {name: {k: statistics.median(r["fmus"][name][k] for r in extra_raw["breakdown"])
                        for k in ("doStep_us", "getReal_us")} for name in extra_raw["breakdown"][0]["fmus"]}
    substeps = summarize_substeps(extra_raw["substeps"])
    lin = summarize_linearity(extra_raw["linearity"])

    def paired(a: str, b: str) -> dict:
        """a's time over b's: the median of the per-round ratios (the two ran one after the other, under the
        same load) and the ratio of the CPU-time medians (blind to time the process spent descheduled)."""
        per_round = [(x["wall_s"] / x["n_steps"]) / (y["wall_s"] / y["n_steps"])
                     for x, y in zip(raw[a], raw[b], strict=True)]
        return {"median_of_per_round_ratios": statistics.median(per_round), "per_round": per_round,
                "cpu_ratio": cases[a]["cpu_us_per_step"] / cases[b]["cpu_us_per_step"]}

    robustness = {
        "ours/libcosim": paired(OURS, "libcosim"), "ours_jacobi/libcosim": paired("ours_jacobi_native", "libcosim"),
        "ours/floor_c_fmu_work": paired(OURS, "floor_c_fmu_work"),
        "ours_fmi3/floor_c_fmu_work_fmi3": paired("ours_gs_native_fmi3", "floor_c_fmu_work_fmi3"),
        "ours/floor_c_dostep": paired(OURS, "floor_c_dostep"),
        "ours/floor_c_get_outputs": paired(OURS, "floor_c_get_outputs"),
        "ours/floor_python": paired(OURS, "floor_python"), "ours/fmpy_loop": paired(OURS, "fmpy_loop"),
        "numpy_plant/plant_fmu_c": paired("numpy_plant", "plant_fmu_c"),
        "numpy_closed_loop/ours": paired("numpy_closed_loop", OURS),
        "plant_elastic/plant_fmu_c": paired("plant_elastic_fmu_c", "plant_fmu_c"),
        "ours_winch/ours": paired("ours_gs_native_winch", OURS),
    }
    ratio_lib = {"gauss-seidel": us(OURS) / us("libcosim"), "jacobi": us("ours_jacobi_native") / us("libcosim"),
                 "gauss-seidel/python": us("ours_gs_python") / us("libcosim"),
                 "jacobi/python": us("ours_jacobi_python") / us("libcosim")}
    result = {
        "benchmark": "cdpr-cosim performance: master vs libcosim vs FMPy loop vs floors vs NumPy",
        "command": command,
        "date": date,
        "quick": quick,
        "repeats": repeats,
        "scenario": {"file": str(SCENARIO.relative_to(ROOT)), "stop_time": stop_time, "step": 1e-3,
                     "n_steps": round(stop_time / 1e-3), "integrator_step": 1e-3, "recording": "every exchange step",
                     "recorded_by_ours": raw[OURS][0].get("recorded_columns"),
                     "recorded_by_libcosim": lib.get("observed_reals"),
                     "recorded_by_fmpy_loop": raw["fmpy_loop"][0].get("recorded_columns")},
        "machine": machine,
        "versions": versions,
        "fmu_sha256_prefix": fmu_hashes,
        "environment": dict(THREAD_ENV),
        "conventions": {"us_per_step": "median wall microseconds per exchange step",
                        "real_time_factor": "simulated time / wall time (> 1: faster than real time)",
                        "ratio_vs_X": "our time per step (Gauss-Seidel, native) over X's (< 1: we are faster)",
                        "floor": "ratio_vs_floor uses floor_c_fmu_work: per FMU and step, doStep and one GetReal of "
                                 "one output (the FMUs compute their outputs when read), called from C"},
        "ratio_vs_libcosim": ratio_lib["gauss-seidel"],
        "ratio_vs_libcosim_by_algorithm": ratio_lib,
        "ratio_vs_floor": us(OURS) / us("floor_c_fmu_work"),
        "ratio_vs_floor_fmi3": us("ours_gs_native_fmi3") / us("floor_c_fmu_work_fmi3"),
        "fmi3_over_fmi2": us("ours_gs_native_fmi3") / us(OURS),
        "ratio_vs_dostep_only_floor": us(OURS) / us("floor_c_dostep"),
        "ratio_vs_get_outputs_floor": us(OURS) / us("floor_c_get_outputs"),
        "ratio_vs_floor_python": us(OURS) / us("floor_python"),
        "ratio_vs_fmpy_loop": us(OURS) / us("fmpy_loop"),
        "speedup_vs_fmpy_loop": us("fmpy_loop") / us(OURS),
        "plant_vs_numpy_speedup": us("numpy_plant") / us("plant_fmu_c"),
        "plant_vs_numpy_speedup_python_harness": us("numpy_plant") / us("plant_fmu_python"),
        "closed_loop_vs_numpy_speedup": us("numpy_closed_loop") / us(OURS),
        "elastic_plant_over_rigid": us("plant_elastic_fmu_c") / us("plant_fmu_c"),
        "winch_loop_over_rigid_loop": us("ours_gs_native_winch") / us(OURS),
        "libcosim_check": {"final_xyz": lib.get("final_xyz"), "final_error_m": lib.get("final_error_m"),
                           "max_abs_diff_vs_ours_jacobi_m": lib.get("max_abs_diff_vs_ours_jacobi_m"),
                           "observer": lib.get("observer"), "connections": lib.get("connections")},
        "robustness": robustness,
        "cases": cases,
        "per_fmu_breakdown_us": breakdown,
        "plant_substeps": substeps,
        "scaling": lin,
        "sweep_efficiency": sweep,
        "raw": {"cases": raw, "studies": extra_raw, "traced_peak_mb": traced},
    }
    result["targets"] = targets(result, stop_time >= 20.0)
    return result


def targets(r: dict, full: bool) -> list[dict]:
    """Each performance target with its figure and whether it is met (final-position checks only for 20 s)."""
    c = r["cases"]
    lin = r["scaling"]["one_rk4_per_step"]["fit_vs_steps"]["r2"]
    out = [
        {"target": "time per exchange step <= libcosim's (ratio <= 1.0)", "figure": r["ratio_vs_libcosim"],
         "met": r["ratio_vs_libcosim"] <= 1.0},
        {"target": "within 2x of the floor (the FMUs' own work: doStep + output evaluation, from C)",
         "figure": r["ratio_vs_floor"], "met": r["ratio_vs_floor"] <= 2.0},
        {"target": "FMI 3.0 system: within 2x of its floor (doStep + one GetFloat64 per FMU, from C)",
         "figure": r.get("ratio_vs_floor_fmi3"), "met": None if r.get("ratio_vs_floor_fmi3") is None
         else r["ratio_vs_floor_fmi3"] <= 2.0},
        {"target": "within 2x of the doSteps alone (from C; the controller's law is then never evaluated)",
         "figure": r["ratio_vs_dostep_only_floor"], "met": r["ratio_vs_dostep_only_floor"] <= 2.0,
         "note": "not a floor of this system: the controller computes its law when its outputs are read"},
        {"target": "at least 3x faster than the FMPy loop", "figure": r["speedup_vs_fmpy_loop"],
         "met": r["speedup_vs_fmpy_loop"] >= 3.0},
        {"target": "plant FMU >= 200x faster than NumPy per simulated second (plant alone)",
         "figure": r["plant_vs_numpy_speedup"], "met": r["plant_vs_numpy_speedup"] >= 200.0},
        {"target": "elastic-cable plant within 2x of the rigid plant per simulated second (plant alone, RK4 at "
                   "0.5 ms against 1 ms: the step each needs)", "figure": r.get("elastic_plant_over_rigid"),
         "met": None if r.get("elastic_plant_over_rigid") is None else r["elastic_plant_over_rigid"] <= 2.0},
        {"target": "the robot as it is built (11 FMUs) against the rigid loop (3 FMUs), per step (reported, no "
                   "threshold)", "figure": r.get("winch_loop_over_rigid_loop"), "met": None},
        {"target": "closed loop vs NumPy closed loop (reported, no threshold)",
         "figure": r["closed_loop_vs_numpy_speedup"], "met": None},
        {"target": "cost linear in the number of exchange steps (R^2 of the fit to the wall medians, one RK4 "
                   "substep per step, H in 0.5..5 ms, 5..20 s; reported, no threshold)", "figure": lin, "met": None,
         "note": "R^2 of the CPU-time fit {:.4f}, of the best-of-N fit {:.4f}".format(
             r["scaling"]["one_rk4_per_step"]["cpu_fit_vs_steps"]["r2"],
             r["scaling"]["one_rk4_per_step"]["min_fit_vs_steps"]["r2"])},
    ]
    if full:
        ok = all(c[k]["final_error_m"] is not None and c[k]["final_error_m"] < 1e-3
                 for k in ("ours_gs_native", "ours_jacobi_native", "libcosim", "fmpy_loop"))
        out.append({"target": "every closed loop ends within 1 mm of (2, 2, 1.5)",
                    "figure": max(c[k]["final_error_m"] for k in ("ours_gs_native", "libcosim", "fmpy_loop")),
                    "met": ok})
    sweep = r["sweep_efficiency"]
    eff = sweep.get("efficiency")
    note = sweep.get("note")
    if sweep.get("cpu_bound_efficiency") is not None:
        note = f"{note}; its CPU-bound efficiency {sweep['cpu_bound_efficiency']:.3f}"
    out.append({"target": "sweep of 16 runs on 2 cores at >= 85% parallel efficiency (benchmarks/sweep_efficiency.py)",
                "figure": eff, "met": None if eff is None else eff >= 0.85, "note": note})
    return out


def print_report(r: dict) -> None:
    """Print the record ``r`` (as :func:`assemble` makes it) as a table of the cases, the studies' figures,
    the ratios and the targets."""
    m = r["machine"]
    print(f"\n{m['cpu_model']}, {m['cores']} cores; {r['date']}; {r['command']}")
    print(f"scenario {r['scenario']['file']}: {r['scenario']['stop_time']:g} s, H = 1 ms, "
          f"{r['scenario']['n_steps']} steps, recording every step\n")
    head = f"{'case':22s} {'us/step':>9s} {'cpu us':>8s} {'RTF':>8s} {'x ours':>8s} {'RSS MB':>7s} " \
           f"{'+run MB':>7s} {'py MB':>6s}"
    print(head)
    print("-" * len(head))

    def fmt(v: float | None, spec: str) -> str:
        return format(v, spec) if v is not None else "-"

    for label, c in r["cases"].items():
        print(f"{label:22s} {c['us_per_step']:9.2f} {c['cpu_us_per_step']:8.2f} {fmt(c['real_time_factor'], '8.1f')} "
              f"{c['times_ours']:8.2f} {fmt(c['peak_rss_mb'], '7.1f')} {fmt(c['run_rss_growth_mb'], '7.1f')} "
              f"{fmt(c['traced_peak_mb'], '6.1f')}")
    print("\nper FMU (us per exchange step, from C):",
          ", ".join(f"{k}: doStep {v['doStep_us']:.2f} + GetReal {v['getReal_us']:.2f}"
                    for k, v in r["per_fmu_breakdown_us"].items()))
    ps = r["plant_substeps"]
    print("plant doStep (h = 1 ms) vs RK4 substeps:",
          ", ".join(f"{p['substeps']}: {p['us_per_dostep']:.2f} us" for p in ps["points"]),
          f"-> {ps['fit_us_per_dostep']['per_substep_us']:.3f} us per substep + "
          f"{ps['fit_us_per_dostep']['per_dostep_us']:.3f} us per doStep (R^2 {ps['fit_us_per_dostep']['r2']:.4f})")
    for mode, entry in r["scaling"].items():
        for key, clock in (("", "wall, medians"), ("cpu_", "cpu, medians"), ("min_", "wall, best of")):
            f = entry[f"{key}fit_vs_steps"]
            per_h = ", ".join(f"{h}: {v['r2']:.4f}" for h, v in entry[f"{key}fit_vs_stop_time_per_step"].items())
            print(f"scaling ({mode}, {clock}): {f['us_per_step']:.2f} us per exchange step, intercept "
                  f"{f['intercept_ms']:.2f} ms, R^2 {f['r2']:.5f}; R^2 vs stop time per H: {per_h}")
            if f"{key}fit_vs_steps_and_substeps" in entry:
                f2 = entry[f"{key}fit_vs_steps_and_substeps"]
                print(f"   two-term fit: {f2['us_per_step']:.2f} us/step + {f2['us_per_rk4_substep']:.2f} us/RK4 "
                      f"substep, R^2 {f2['r2']:.5f}")
    lc = r["libcosim_check"]
    print(f"libcosim check: final error {fmt(lc['final_error_m'], '.2e')} m, max |x - ours(Jacobi)| "
          f"{fmt(lc['max_abs_diff_vs_ours_jacobi_m'], '.2e')} m")
    jacobi = r["ratio_vs_libcosim_by_algorithm"]["jacobi"]
    print(f"\nratio_vs_libcosim {r['ratio_vs_libcosim']:.3f} (Jacobi {jacobi:.3f}),"
          f" ratio_vs_floor {r['ratio_vs_floor']:.3f} (doSteps alone {r['ratio_vs_dostep_only_floor']:.3f}, "
          f"doStep + all outputs {r['ratio_vs_get_outputs_floor']:.3f}, "
          f"Python doSteps {r['ratio_vs_floor_python']:.3f}), "
          f"FMI 3.0 system: ratio_vs_floor {r.get('ratio_vs_floor_fmi3', float('nan')):.3f} "
          f"({r.get('fmi3_over_fmi2', float('nan')):.3f}x the FMI 2.0 system's time), "
          f"{r['speedup_vs_fmpy_loop']:.1f}x faster than the FMPy loop, plant "
          f"{r['plant_vs_numpy_speedup']:.1f}x NumPy, closed loop {r['closed_loop_vs_numpy_speedup']:.1f}x NumPy")
    print("robustness (median of per-round ratios | CPU-time ratio):",
          "; ".join(f"{k} {v['median_of_per_round_ratios']:.3f} | {v['cpu_ratio']:.3f}"
                    for k, v in r["robustness"].items()))
    print("\ntargets:")
    for t in r["targets"]:
        state = {True: "MET", False: "NOT MET", None: "n/a"}[t["met"]]
        fig = t["figure"]
        print(f"  [{state:7s}] {t['target']}: {fmt(fig, '.4g') if isinstance(fig, float) else fig}"
              + (f" ({t['note']})" if t.get("note") else ""))
