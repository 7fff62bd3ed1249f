"""Fixed against adaptive exchange steps on one scenario: error and bond energy residual against the number of
exchange steps (``[run] step_control``, :mod:`cdpr_cosim.cosim.step_control`).

Every run is measured against a fine fixed-step reference (Gauss-Seidel, H = ``reference_step``, 0.1 ms by
default): ``max_deviation_m``, the largest distance of the platform's position from the reference's over the run's
rows (:func:`~cdpr_cosim.studies.metrics.reference_deviation`), and ``bond_residual_abs_J``, the sum over the power
bonds of |velocity side's work - force side's| at the end (:mod:`cdpr_cosim.analysis.bond_audit`). The variants:
fixed Gauss-Seidel and fixed Jacobi at the given steps, the same with the power bonds' energy correction (``[run]
correction = "energy"``, :mod:`cdpr_cosim.cosim.correction`; Python engine) at the given steps, ``ecco`` and
``error`` (Gauss-Seidel) at the given relative tolerances with the given ``max_step``. ``steps`` counts the
exchange steps accepted (the rows after the first); ``rejected`` those retaken; ``wall_s`` and ``cpu_s`` the
stepping loop's wall and CPU (thread) time and ``us_per_step`` the CPU time over the steps taken (accepted +
rejected), in the engine named (CPU time: on a shared machine less disturbed by the other processes than the wall
time).

    python -m cdpr_cosim.studies.step_control_study scenarios/winch_paper.toml --stop-time 2 --out DIR
                                                   [--max-step H] [--cap] [--ecco RTOL ...] [--error RTOL ...]
                                                   [--engine auto|python]

writes DIR/step_control.csv, DIR/step_control.md (the table) and DIR/step_control.png: deviation and residual
against the number of exchange steps (equal steps), and deviation against the CPU time (equal cost; each run in the
engine its row names: ``--engine python`` runs the fixed and adaptive rows in Python too, as the corrected rows
are).
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdpr_cosim.analysis.bond_audit import audit
from cdpr_cosim.analysis.step_cap import apply_stability_cap
from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.errors import run_command
from cdpr_cosim.runs.metrics import POSITION
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, scenario_to_dict
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.studies.metrics import reference_deviation

COLUMNS = ("variant", "setting", "steps", "rejected", "status", "max_deviation_m", "bond_residual_abs_J",
           "wall_s", "cpu_s", "us_per_step", "engine")


@dataclass
class StudySettings:
    """The study's grid: fixed steps [s] per coupling order, without and with the energy correction, tolerances
    per method, the adaptive max_step [s] and min_step [s], the reference step [s], the stop time [s] (None: the
    scenario's), the engine of the fixed-step and adaptive runs (``auto``: native where it can be built; the
    corrected runs are Python's) and whether the
    adaptive runs are capped at the loop's stability boundary (``cap``)."""

    gauss_seidel: tuple[float, ...] = (0.002, 0.0016, 0.00125, 0.001, 0.0005, 0.00025)
    jacobi: tuple[float, ...] = (0.0005, 0.00025, 0.000125)
    corrected_gauss_seidel: tuple[float, ...] = (0.00125, 0.001, 0.0005, 0.00025)
    corrected_jacobi: tuple[float, ...] = (0.0005, 0.00025)
    ecco: tuple[float, ...] = (3e-2, 1e-2, 3e-3, 1e-3)
    error: tuple[float, ...] = (3e-2, 1e-2, 3e-3, 1e-3)
    max_step: float = 0.002
    min_step: float = 1e-5
    reference_step: float = 1e-4
    stop_time: float | None = None
    fixed_engine: str = "auto"
    #: the adaptive runs with ``cap = "stability"`` (max_step capped at 0.8 x the loop's boundary)
    cap: bool = False


def _scenario(path: Path, stop_time: float | None, step: float, algorithm: str, engine: str,
              control: dict | None = None, correction: str = "none"):  # noqa: ANN202
    data = scenario_to_dict(load_scenario(path))
    run = data["run"]
    run.update(step=step, algorithm=algorithm, engine=engine, correction=correction)
    if stop_time is not None:
        run["stop_time"] = stop_time
    run.pop("step_control", None)
    if control is not None:
        run["step_control"] = control
    return apply_stability_cap(parse_scenario(data, str(path), Path(path).parent))


def bond_residual_abs(results: Results) -> float:
    """Sum over the audited bonds of |residual| at the end [J] (nan without one)."""
    audited = audit(results, results.info.bonds)
    return float(sum(abs(a.residual) for a in audited)) if audited else math.nan


def measure(results: Results, reference: Results, variant: str, setting: float) -> dict:
    """One row of the table (module docstring)."""
    record = results.info.step_control or {}
    steps = max(len(results.time) - 1, 0)
    rejected = int(record.get("rejected", 0))
    pos = results.stack(list(POSITION)) if all(c in results for c in POSITION) else np.empty((0, 3))
    deviation = reference_deviation(results.time, pos, reference.time, reference.stack(list(POSITION)))
    wall = results.info.wall_time or math.nan
    cpu = results.info.cpu_time or math.nan
    return {"variant": variant, "setting": setting, "steps": steps, "rejected": rejected, "status": results.status,
            "max_deviation_m": deviation, "bond_residual_abs_J": bond_residual_abs(results), "wall_s": wall,
            "cpu_s": cpu, "us_per_step": 1e6 * cpu / max(steps + rejected, 1), "engine": results.info.engine}


def run_study(path: Path, s: StudySettings, progress: bool = True) -> list[dict]:
    """The rows of the study on the scenario at ``path`` (module docstring), in the order run."""
    reference = simulate(_scenario(path, s.stop_time, s.reference_step, "gauss-seidel", s.fixed_engine))
    if reference.status != "completed":
        raise ScenarioError(f"{path}: the reference at H = {s.reference_step:g} s did not complete: "
                            f"{reference.reason}")
    jobs: list[tuple[str, float, str, float, str, dict | None, str]] = []
    jobs += [("fixed gauss-seidel", h, "gauss-seidel", h, s.fixed_engine, None, "none") for h in s.gauss_seidel]
    jobs += [("fixed jacobi", h, "jacobi", h, s.fixed_engine, None, "none") for h in s.jacobi]
    jobs += [("corrected gauss-seidel", h, "gauss-seidel", h, "python", None, "energy")
             for h in s.corrected_gauss_seidel]
    jobs += [("corrected jacobi", h, "jacobi", h, "python", None, "energy") for h in s.corrected_jacobi]
    for method, tolerances in (("ecco", s.ecco), ("error", s.error)):
        jobs += [(f"{method} (gauss-seidel{', stability cap' if s.cap else ''})", tol, "gauss-seidel",
                  s.max_step / 2, s.fixed_engine, {"method": method, "rtol": tol, "max_step": s.max_step,
                                             "min_step": s.min_step, **({"cap": "stability"} if s.cap else {})},
                  "none")
                 for tol in tolerances]
    rows = []
    for variant, setting, algorithm, step, engine, control, correction in jobs:
        results = simulate(_scenario(path, s.stop_time, step, algorithm, engine, control, correction))
        rows.append(measure(results, reference, variant, setting))
        if progress:
            r = rows[-1]
            print(f"{variant:22s} {setting:9.3g}  steps {r['steps']:7d}  rejected {r['rejected']:5d}  "
                  f"dev {r['max_deviation_m']:.3e} m  residual {r['bond_residual_abs_J']:.3e} J  "
                  f"{r['us_per_step']:.1f} us/step ({r['engine']})  {r['status']}", flush=True)
    return rows


def write_table(rows: list[dict], out: Path) -> None:
    """step_control.csv (repr-exact) and step_control.md (a Markdown table) in ``out``."""
    with open(out / "step_control.csv", "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in COLUMNS])
    lines = ["| variant | H or rtol | steps | rejected | max deviation [mm] | sum abs bond residual [mJ] | "
             "CPU us/step (engine) | status |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fixed = r["variant"].startswith(("fixed", "corrected"))
        setting = f"{r['setting'] * 1e3:g} ms" if fixed else f"{r['setting']:g}"
        lines.append(f"| {r['variant']} | {setting} | {r['steps']} | {r['rejected']} | "
                     f"{r['max_deviation_m'] * 1e3:.4g} | {r['bond_residual_abs_J'] * 1e3:.4g} | "
                     f"{r['us_per_step']:.1f} ({r['engine']}) | {r['status']} |")
    (out / "step_control.md").write_text("\n".join(lines) + "\n")


def plot_study(rows: list[dict], path: Path, title: str) -> Path:
    """Deviation and bond residual against the number of exchange steps, and deviation against the CPU time,
    one curve per variant (log-log)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    fig = Figure(figsize=(14.0, 4.4), dpi=110)
    axes = fig.subplots(1, 3, gridspec_kw={"left": 0.06, "right": 0.99, "bottom": 0.13, "top": 0.88,
                                           "wspace": 0.28})
    markers = {"fixed gauss-seidel": "o-", "fixed jacobi": "s-", "corrected gauss-seidel": "o--",
               "corrected jacobi": "s--", "ecco (gauss-seidel)": "^-", "error (gauss-seidel)": "v-"}
    for variant in dict.fromkeys(r["variant"] for r in rows):
        sel = sorted((r for r in rows if r["variant"] == variant and r["status"] == "completed"),
                     key=lambda r: r["steps"])
        n = [r["steps"] for r in sel]
        axes[0].loglog(n, [r["max_deviation_m"] * 1e3 for r in sel], markers.get(variant, "x-"), label=variant)
        axes[1].loglog(n, [r["bond_residual_abs_J"] * 1e3 for r in sel], markers.get(variant, "x-"),
                       label=variant)
        engines = "/".join(sorted({r["engine"] for r in sel}))
        timed = sorted(sel, key=lambda r: r["cpu_s"])
        axes[2].loglog([r["cpu_s"] for r in timed], [r["max_deviation_m"] * 1e3 for r in timed],
                       markers.get(variant, "x-"), label=f"{variant} ({engines})")
    axes[0].set_ylabel("max position deviation from the reference [mm]")
    axes[1].set_ylabel("sum over bonds of |energy residual| [mJ]")
    axes[2].set_ylabel("max position deviation from the reference [mm]")
    for ax in axes:
        ax.set_xlabel("exchange steps")
        ax.grid(True, which="both", alpha=0.3)
    axes[2].set_xlabel("CPU time of the stepping loop [s] (engine in the legend)")
    axes[2].xaxis.set_minor_formatter(NullFormatter())
    axes[2].legend(fontsize=7)
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.savefig(path)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cdpr_cosim.studies.step_control_study", description=__doc__.split(
        "\n")[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--stop-time", type=float, default=None)
    ap.add_argument("--max-step", type=float, default=StudySettings.max_step)
    ap.add_argument("--engine", dest="fixed_engine", choices=("auto", "python"), default="auto",
                    help="the engine of the fixed-step and adaptive rows (auto: native where it builds; python: the "
                         "engine of the corrected rows, which run in Python, for the comparison at equal cost)")
    ap.add_argument("--cap", action="store_true", help="the adaptive runs with step_control.cap = \"stability\"")
    ap.add_argument("--ecco", type=float, nargs="*", default=StudySettings.ecco, help="ecco's rtol values")
    ap.add_argument("--error", type=float, nargs="*", default=StudySettings.error, help="error's rtol values")
    args = ap.parse_args(argv)
    s = StudySettings(stop_time=args.stop_time, max_step=args.max_step, fixed_engine=args.fixed_engine, cap=args.cap,
                      ecco=tuple(args.ecco), error=tuple(args.error))
    args.out.mkdir(parents=True, exist_ok=True)
    rows = run_study(args.scenario, s)
    write_table(rows, args.out)
    stop = f"{s.stop_time:g} s" if s.stop_time is not None else "the whole run"
    plot_study(rows, args.out / "step_control.png", f"{args.scenario.name}, {stop}: fixed against adaptive steps "
               f"(reference: Gauss-Seidel, H = {s.reference_step * 1e3:g} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python -m cdpr_cosim.studies.step_control_study"))
