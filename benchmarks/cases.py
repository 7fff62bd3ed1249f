"""The benchmark's cases and studies: which ones the parent runs with which configuration, the studies (the
per-FMU breakdown, the plant's cost against its RK4 substeps, the scaling in the number of exchange steps),
and :func:`child`, what a case's subprocess runs.

Each case and study runs in its own subprocess (``run.py --child SPEC``): ``case(cfg) -> dict`` with at least
``wall_s``, ``cpu_s`` [s] and ``n_steps``. The closed-loop cases are in ``cases_closed_loop.py``, the floors
and the plant alone in ``cases_floor.py``.
"""

from __future__ import annotations

import resource
import statistics
import tracemalloc
from collections.abc import Callable

from benchmarks import plans
from benchmarks.cases_closed_loop import case_fmpy_loop, case_libcosim, case_numpy_closed_loop, case_ours
from benchmarks.cases_floor import case_floor_c, case_floor_python, case_numpy_plant, case_plant_fmu
from benchmarks.harness import ROOT
from cdpr_cosim.model.closed_loop import rk4_substeps

#: the closed loop's components, in plan order (Gauss-Seidel)
COMPONENTS = ["plant", "trajectory", "controller"]


def case_breakdown(cfg: dict) -> dict:
    """Where an exchange step's time goes: each FMU's doStep and its GetReal (output evaluation) in the
    closed loop, from C; fresh systems per variant, variants repeated and interleaved inside this process."""
    names = COMPONENTS
    variants = plans.breakdown_variants(names)
    times: dict[str, list[float]] = {k: [] for k in variants}
    n_steps = 0
    for _ in range(cfg.get("inner_repeats", 3)):
        for key, ops in variants.items():
            cs, plan = plans.system_with_plan(cfg, ops)
            try:
                times[key].append(plans.run_plan(cs, plan).wall / cs.n_steps)
                n_steps = cs.n_steps
            finally:
                cs.close()
    per = {k: statistics.median(v) * 1e6 for k, v in times.items()}
    out = {"n_steps": n_steps, "us_per_step": per, "raw_s_per_step": times}
    out["fmus"] = {name: {"doStep_us": per[f"{name}.doStep"],
                          "getReal_us": per[f"{name}.doStep+get"] - per[f"{name}.doStep"]} for name in names}
    return out


def case_substeps(cfg: dict) -> dict:
    """A plant doStep of h = 1 ms against its number of RK4 substeps (integrator_step = h / substeps)."""
    points = []
    for _ in range(cfg.get("inner_repeats", 3)):
        for sub in cfg["substeps"]:
            res = case_plant_fmu({**cfg, "integrator_step": cfg["step"] / sub})
            points.append({"substeps": sub, "us_per_dostep": res["wall_s"] / res["n_steps"] * 1e6,
                           "cpu_us_per_dostep": res["cpu_s"] / res["n_steps"] * 1e6})
    return {"n_steps": round(cfg["stop_time"] / cfg["step"]), "points": points}


def case_linearity(cfg: dict) -> dict:
    """Our master's run() time for every (H, stop time) pair, (a) with one RK4 substep per exchange step
    (integrator_step = H) and (b) with the scenario's integrator_step of 1 ms (ceil(H / 1 ms) substeps)."""
    runs = []
    for _ in range(cfg.get("inner_repeats", 1)):
        for mode in ("one_rk4_per_step", "integrator_1ms"):
            for H in cfg["steps"]:
                for T in cfg["stop_times"]:
                    integ = H if mode == "one_rk4_per_step" else 1e-3
                    res = case_ours({"stop_time": T, "step": H, "integrator_step": integ,
                                     "algorithm": "gauss-seidel", "engine": "native"})
                    n = res["n_steps"]
                    runs.append({"mode": mode, "step": H, "stop_time": T, "n_steps": n,
                                 "rk4_substeps": n * rk4_substeps(H, integ), "wall_s": res["wall_s"],
                                 "cpu_s": res["cpu_s"]})
    return {"n_steps": sum(r["n_steps"] for r in runs), "runs": runs}


CASES: dict[str, Callable[[dict], dict]] = {
    "ours": case_ours, "libcosim": case_libcosim, "fmpy_loop": case_fmpy_loop, "floor_c": case_floor_c,
    "floor_python": case_floor_python, "numpy_closed_loop": case_numpy_closed_loop, "plant_fmu": case_plant_fmu,
    "numpy_plant": case_numpy_plant, "breakdown": case_breakdown, "substeps": case_substeps,
    "linearity": case_linearity,
}


def child(spec: dict) -> dict:
    """Run one case in this (fresh) process; the result also carries the process's peak RSS."""
    if spec.get("tracemalloc"):
        tracemalloc.start()
    result = CASES[spec["case"]](spec["cfg"])
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    return result


SCENARIOS = ROOT / "scenarios"


def nominal_cases(stop_time: float) -> dict[str, tuple[str, dict, str]]:
    """The timed cases of the nominal scenario over ``stop_time`` [s]: label -> (case, cfg, description)."""
    base = {"stop_time": stop_time}
    return {
        "ours_gs_native": ("ours", {**base, "algorithm": "gauss-seidel", "engine": "native"},
                           "our master, Gauss-Seidel, engine native (default)"),
        "ours_jacobi_native": ("ours", {**base, "algorithm": "jacobi", "engine": "native"},
                               "our master, Jacobi, engine native"),
        "ours_gs_python": ("ours", {**base, "algorithm": "gauss-seidel", "engine": "python"},
                           "our master, Gauss-Seidel, engine python"),
        "ours_jacobi_python": ("ours", {**base, "algorithm": "jacobi", "engine": "python"},
                               "our master, Jacobi, engine python"),
        "ours_gs_native_fmi3": ("ours", {**base, "algorithm": "gauss-seidel", "engine": "native", "fmi": "3.0"},
                                "our master, Gauss-Seidel, engine native, the three FMUs as FMI 3.0"),
        "ours_gs_native_sway": ("ours", {**base, "scenario_file": str(SCENARIOS / "damped_nominal.toml")},
                                "our master, Gauss-Seidel, native, the sway-damping law (damped_nominal.toml)"),
        "ours_gs_native_identify": ("ours", {**base, "scenario_file": str(SCENARIOS / "identify_wrong_model.toml")},
                                    "our master, Gauss-Seidel, native, the sway-damping law with a wrong model "
                                    "that it identifies at 2 s and 4 s (identify_wrong_model.toml)"),
        "ours_gs_native_winch": ("ours", {**base, "scenario_file": str(SCENARIOS / "winch_damped.toml"),
                                          "integrator_step": 5e-4},
                                 "our master, Gauss-Seidel, native, the robot as it is built: elastic-cable plant, 4 "
                                 "drives, 4 winches, trajectory, sway-damping controller (winch_damped.toml, 11 FMUs)"),
        "libcosim": ("libcosim", base, "OSP libcosim (libcosimpy), fixed-step, time-series observer"),
        "fmpy_loop": ("fmpy_loop", base, "FMPy FMU2Slave loop, lists, Gauss-Seidel"),
        "floor_python": ("floor_python", base, "floor: 3 ctypes doSteps per step from Python"),
        "floor_c_fmu_work": ("floor_c", {**base, "ops": "fmu_work"},
                             "floor: FMU work, doStep + GetReal of 1 output per FMU, from C"),
        "floor_c_fmu_work_fmi3": ("floor_c", {**base, "ops": "fmu_work", "fmi": "3.0"},
                                  "floor of the FMI 3.0 system: doStep + GetFloat64 of 1 output per FMU, from C"),
        "floor_c_dostep": ("floor_c", {**base, "ops": "dostep"}, "3 doSteps per step from C (no output computed)"),
        "floor_c_get_outputs": ("floor_c", {**base, "ops": "get_outputs"},
                                "doStep + GetReal of all outputs read, from C"),
        "numpy_closed_loop": ("numpy_closed_loop", base, "NumPy reference closed loop (simulate_sampled)"),
        "plant_fmu_c": ("plant_fmu", base, "plant FMU alone, constant tension, doSteps from C"),
        "plant_elastic_fmu_c": ("plant_fmu", {**base, "scenario_file": str(SCENARIOS / "winch_damped.toml"),
                                              "integrator_step": 5e-4},
                                "the elastic-cable plant FMU alone, its rest lengths held, doSteps from C (RK4 at "
                                "0.5 ms, as the winch scenarios)"),
        "plant_fmu_python": ("plant_fmu", {**base, "harness": "python"},
                             "plant FMU alone, ctypes doStep + GetReal(12 states) from Python"),
        "numpy_plant": ("numpy_plant", base, "NumPy rk4_step loop, constant tension"),
    }


def studies(stop_time: float, quick: bool) -> dict[str, dict]:
    """The studies' configurations (study name -> cfg), for a nominal horizon of ``stop_time`` [s]."""
    return {
        "breakdown": {"stop_time": min(stop_time, 5.0), "inner_repeats": 1 if quick else 3},
        "substeps": {"stop_time": min(stop_time, 5.0), "step": 1e-3, "substeps": [1, 2, 4, 10],
                     "inner_repeats": 1 if quick else 3},
        "linearity": {"steps": [1e-3, 2e-3] if quick else [5e-4, 1e-3, 2e-3, 5e-3],
                      "stop_times": [0.1, 0.2] if quick else [5.0, 10.0, 20.0],
                      "inner_repeats": 1 if quick else 2},
    }
