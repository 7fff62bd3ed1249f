"""The quarter-car in OSP libcosim (fixed step and ECCO) beside our master, against the closed form.

    PYTHONPATH=. python benchmarks/ecco_libcosim.py [--case scenarios/quarter_car.toml] [--steps 0.001 0.005]
        [--tolerances 1e-3 1e-4 1e-5] [--out FILE.json]

The same two FMUs (``cdpr_quarter_chassis``, ``cdpr_quarter_wheel``, the case's parameters), the same bond
(the suspension force chassis -> wheel, the wheel velocity back), the same stop time:

- libcosim's fixed-step algorithm (``CosimExecution.from_step_size``: Jacobi) at every step of ``--steps``;
- libcosim's ECCO (``CosimAlgorithm.create_ecco_algorithm`` with ``EccoParams``) with the bond declared by
  ``add_power_bond``, from the first of ``--steps``, the step bounded to [1e-4, 0.05] s, at every tolerance of
  ``--tolerances`` (absolute and relative both): the controller's other parameters set to libcosim's own test
  values (``LIBCOSIM_CONTROLLER``: safety 0.99, change rates 0.2 .. 1.5, gains 0.2 / 0.15, our step_control's
  defaults too), and once at the first tolerance with libcosimpy 0.0.6's ``EccoParams`` defaults (safety 0.8,
  change rates 0.01 .. 0.2: the step can only shrink, docs/quarter_car.md);
- our master: Jacobi and Gauss-Seidel, fixed step, without and with ``correction = "energy"``
  (:mod:`cdpr_cosim.analysis.quarter_car`), and ECCO (``step_control``, Jacobi as libcosim) with the same
  bounds, tolerances and controller parameters (or the case file's own ``[run] step_control``).

Per run: the exchange steps taken (the adaptive runs: with their smallest and largest step), the error (the
largest |x - x_exact| of both masses' positions at the run's exchange points [m]), the bond's energy residual
at the end (the wheel's bond_work minus the chassis', both the FMUs' own integrals [J]), the wall time of the
stepping loop. libcosim's ECCO does not shorten its last step: it ends past the stop time (the note says where).
Printed as a Markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import fmpy
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cdpr_cosim.analysis.quarter_car import INSTANCES, QuarterCar, closed_form, load_case, run_case  # noqa: E402
from cdpr_cosim.errors import UserError, run_command  # noqa: E402
from cdpr_cosim.fmu.build import fmu_path  # noqa: E402

#: observed (and so exposed for getting: ECCO reads the bond's inputs too, which a connection does not expose)
OBSERVED = {"chassis": ("chassis_position", "bond_work", "suspension_force", "wheel_velocity"),
            "wheel": ("wheel_position", "bond_work", "wheel_velocity", "suspension_force")}
#: the ECCO controller's parameters other than the tolerances and bounds: libcosim's own tests' values
#: (tests/ecco_algorithm_test.cpp), which our step_control's defaults are; libcosimpy 0.0.6's EccoParams
#: defaults differ (safety_factor 0.8, min_change_rate 0.01, max_change_rate 0.2)
LIBCOSIM_CONTROLLER = {"safety_factor": 0.99, "min_change_rate": 0.2, "max_change_rate": 1.5, "p_gain": 0.2,
                       "i_gain": 0.15}
#: our step_control's names of the same parameters
OURS = {"safety_factor": "safety", "min_change_rate": "min_change_rate", "max_change_rate": "max_change_rate",
        "p_gain": "p_gain", "i_gain": "i_gain", "abs_tolerance": "atol", "rel_tolerance": "rtol",
        "min_step_size": "min_step", "max_step_size": "max_step"}
#: the bond: (force side, its force output, its velocity input), (velocity side, its velocity output, its force input)
BOND = (("chassis", "suspension_force", "wheel_velocity"), ("wheel", "wheel_velocity", "suspension_force"))


def libcosim_execution(step: float, ecco: dict | None = None) -> tuple:
    """A libcosim execution (its log at errors only) and its algorithm: fixed step ``step`` [s] (algorithm None),
    or ECCO with ``ecco`` (EccoParams' fields, the rest libcosimpy's defaults) from ``step``."""
    from libcosimpy.CosimAlgorithm import CosimAlgorithm, EccoParams
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    if ecco is None:
        return CosimExecution.from_step_size(step_size=round(step * 1e9)), None
    algorithm = CosimAlgorithm.create_ecco_algorithm(EccoParams(step_size=step, **ecco))
    return CosimExecution.from_algorithm(algorithm), algorithm


def read_series(observer: object, slave: int, ref: int, n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """The times [s] and values of a Real variable that a time-series ``observer`` recorded for ``slave``, from
    step 0 (at most ``n_max`` samples)."""
    # libcosimpy trims at step numbers equal to 0: read step 0 and the rest apart (tests/test_importers.py)
    _, steps0, first = observer.time_series_real_samples(slave, ref, from_step=0, sample_count=2)
    times, steps, rest = observer.time_series_real_samples(slave, ref, from_step=1, sample_count=n_max)
    assert list(steps0) == [0] and list(steps) == list(range(1, len(steps) + 1))
    t = np.array([0.0] + [x * 1e-9 if isinstance(x, int) else float(x) for x in times])
    return t, np.array(list(first) + list(rest))


def libcosim_run(case: QuarterCar, step: float, ecco: dict | None = None) -> dict:
    """The case in libcosim: fixed step ``step`` [s], or ECCO with ``ecco`` (EccoParams' fields) from ``step``."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    p = case.parameters()
    ex, algorithm = libcosim_execution(step, ecco)
    index, vr = {}, {}
    for inst, name in INSTANCES.items():
        path = fmu_path(name)
        index[inst] = ex.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=inst))
        vr[inst] = {v.name: v.valueReference for v in fmpy.read_model_description(str(path)).modelVariables}
        for key, value in getattr(case, inst).items():
            assert ex.real_initial_value(index[inst], vr[inst][key], float(value))
    (a, fa, wa), (b, vb, gb) = BOND
    assert ex.connect_real_variables(index[a], vr[a][fa], index[b], vr[b][gb]) == 0
    assert ex.connect_real_variables(index[b], vr[b][vb], index[a], vr[a][wa]) == 0
    if algorithm is not None:
        status = algorithm.add_power_bond(index[a], vr[a][fa], vr[a][wa], index[b], vr[b][vb], vr[b][gb])
        assert status == 0, "libcosim refused the power bond"
    n_max = int(case.stop_time / 1e-4) + 10  # the smallest step ECCO may take (main: min_step_size)
    observer = CosimObserver.create_time_series(buffer_size=n_max)
    ex.add_observer(observer)
    for inst, names in OBSERVED.items():
        for name in names:
            assert observer.start_time_series(index[inst], vr[inst][name], CosimVariableType.REAL)
    wall = time.perf_counter()
    assert ex.simulate_until(target_time=round(case.stop_time * 1e9))
    wall = time.perf_counter() - wall
    series = {}
    for inst, names in OBSERVED.items():
        for name in names:
            t, series[f"{inst}.{name}"] = read_series(observer, index[inst], vr[inst][name], n_max)
    exact = closed_form(t, p)
    error = max(np.abs(series["chassis.chassis_position"] - exact[:, 0]).max(),
                np.abs(series["wheel.wheel_position"] - exact[:, 2]).max())
    return {"steps": len(t) - 1, "error_m": float(error), "wall_time_s": wall, "final_time": float(t[-1]),
            "bond_residual_J": float(series["wheel.bond_work"][-1] - series["chassis.bond_work"][-1]),
            **(step_range(t) if ecco is not None else {})}


def step_range(t: np.ndarray) -> dict:
    """The smallest and largest exchange step [s] of the exchange times ``t`` (steps + 1,) [s]."""
    h = np.diff(np.asarray(t, dtype=float))
    return {"min_h": float(h.min()), "max_h": float(h.max())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", type=Path, default=ROOT / "scenarios" / "quarter_car.toml")
    ap.add_argument("--steps", nargs="+", type=float, default=[0.001, 0.005])
    ap.add_argument("--tolerances", nargs="+", type=float, default=[1e-3, 1e-4, 1e-5])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    case = load_case(args.case)
    bounds = {"min_step_size": 1e-4, "max_step_size": 0.05}
    rows = []

    def emit(tool: str, method: str, h: float | str, r: dict | None, note: str = "") -> None:
        kept = {k: v for k, v in (r or {}).items() if not isinstance(v, np.ndarray)}
        row = {"tool": tool, "method": method, "step": h, **kept, "note": note}
        rows.append(row)
        if r is None:
            print(f"| {tool} | {method} | {h} | - | - | - | - | {note} |", flush=True)
            return
        if "min_h" in r:
            h = f"{r['min_h'] * 1e3:.3g} .. {r['max_h'] * 1e3:.3g} ms"
        print(f"| {tool} | {method} | {h} | {r['steps']} | {r['error_m']:.3e} | {r['bond_residual_J']:+.3e} | "
              f"{r['wall_time_s']:.3f} | {note} |", flush=True)

    print(f"quarter-car {args.case}, {case.stop_time:g} s; error against the closed form")
    print("| tool | method | H | steps | error [m] | bond residual [J] | wall [s] | note |")
    print("|---|---|---|---|---|---|---|---|")
    for h in args.steps:
        emit("libcosim", "fixed (Jacobi)", h, libcosim_run(case, h))
        for algorithm in ("jacobi", "gauss-seidel"):
            for correction in ("none", "energy"):
                r = run_case(dataclasses.replace(case, step=h, algorithm=algorithm, correction=correction,
                                                 step_control=None))
                emit("cdpr-cosim", f"{algorithm}" + (" + energy correction" if correction == "energy" else ""), h,
                     r, "" if r["status"] == "completed" else r["status"])
    h0, tol0 = args.steps[0], args.tolerances[0]
    r = libcosim_run(case, h0, {"abs_tolerance": tol0, "rel_tolerance": tol0, **bounds})
    emit("libcosim", "ECCO, libcosimpy's EccoParams defaults", h0, r,
         f"tolerance {tol0:g}, from {h0:g} s, ends at {r['final_time']:.6g} s")
    for tol in args.tolerances:
        params = {"abs_tolerance": tol, "rel_tolerance": tol, **bounds, **LIBCOSIM_CONTROLLER}
        r = libcosim_run(case, h0, params)
        emit("libcosim", "ECCO", h0, r, f"tolerance {tol:g}, from {h0:g} s, ends at {r['final_time']:.6g} s")
        control = case.step_control or {"method": "ecco", **{OURS[k]: v for k, v in params.items()}}
        try:
            r = run_case(dataclasses.replace(case, step=h0, algorithm="jacobi", step_control=control))
            r.update(step_range(r["time"]))
            emit("cdpr-cosim", "ECCO (step_control, Jacobi)", h0, r, f"tolerance {tol:g}, from {h0:g} s")
        except UserError as exc:
            emit("cdpr-cosim", "ECCO (step_control)", "-", None, str(exc))
    if args.out:
        args.out.write_text(json.dumps({"case": str(args.case), "rows": rows}, indent=1, default=str))


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/ecco_libcosim.py"))
