"""The power bonds' energy correction on the robot as it is built: bond residual and error against a fine reference.

    PYTHONPATH=. python benchmarks/energy_correction.py [--scenario scenarios/winch_paper.toml ...]
        [--steps 0.0002 0.0005 0.001] [--stop-time 4] [--reference-step 0.0001] [--out FILE.json]

For each scenario: a reference run at ``--reference-step`` (Gauss-Seidel, no correction), then every step of
``--steps`` with Jacobi and Gauss-Seidel, each without and with ``[run] correction = "energy"``
(:mod:`cdpr_cosim.cosim.correction`), all over ``--stop-time`` seconds. Per run: ``error_mm``, the largest
distance of the platform's position (plant.x, y, z) from the reference's at the reference's rows common to both
grids; ``residual_J``, the sum over the bonds of the residual at the end (the energy the coupling created, > 0,
or destroyed, < 0: :mod:`cdpr_cosim.analysis.bond_audit`); ``abs_residual_J``, the sum of its magnitudes;
``max_residual_J``, the largest magnitude any bond's cumulative residual reaches; the wall time. The rows are
printed as a Markdown table and, with ``--out``, written as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cdpr_cosim.analysis.bond_audit import audit, bond_records  # noqa: E402
from cdpr_cosim.errors import run_command  # noqa: E402
from cdpr_cosim.scenario.parse import parse_scenario  # noqa: E402
from cdpr_cosim.system.robot_loop import build  # noqa: E402

POSITION = ("plant.x", "plant.y", "plant.z")


def scenario(path: Path, step: float, stop_time: float, algorithm: str, correction: str):  # noqa: ANN201
    """The scenario file with these ``[run]`` keys, validated as a file with them would be."""
    data = tomllib.loads(path.read_text())
    data.setdefault("run", {}).update(step=step, stop_time=stop_time, algorithm=algorithm, correction=correction)
    sc = parse_scenario(data, str(path), path.parent)
    sc.source = path
    return sc


def run(path: Path, step: float, stop_time: float, algorithm: str, correction: str) -> dict:
    """One run: its results' position columns, the audit of its bonds, its wall time [s] and engine."""
    cosim = build(scenario(path, step, stop_time, algorithm, correction))
    try:
        cosim.initialize()
        wall = time.perf_counter()
        res = cosim.run()
        wall = time.perf_counter() - wall
        records = bond_records(cosim.wiring_bonds, res.columns)
    finally:
        cosim.close()
    audited = audit(res, records)
    return {"time": np.asarray(res.time), "position": np.column_stack([res[c] for c in POSITION]),
            "residual_J": float(sum(a.residual for a in audited)),
            "abs_residual_J": float(sum(abs(a.residual) for a in audited)),
            "max_residual_J": float(max(np.abs(a.cumulative).max() for a in audited)),
            "status": res.status, "wall_time_s": wall, "engine": res.info.engine}


def error_mm(r: dict, ref: dict, ratio: int) -> float:
    """The largest distance [mm] between the run's positions and the reference's at the run's rows (the
    reference's every ``ratio``-th row)."""
    n = min(len(r["time"]), (len(ref["time"]) - 1) // ratio + 1)
    d = r["position"][:n] - ref["position"][::ratio][:n]
    return float(np.sqrt((d * d).sum(axis=1)).max() * 1e3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", nargs="+", default=["scenarios/winch_paper.toml", "scenarios/winch_damped.toml"])
    ap.add_argument("--steps", nargs="+", type=float, default=[0.0002, 0.0005, 0.001])
    ap.add_argument("--stop-time", type=float, default=4.0)
    ap.add_argument("--reference-step", type=float, default=1e-4)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    rows = []
    print("| scenario | coupling | H [ms] | correction | error [mm] | residual [mJ] | sum abs residual [mJ] | "
          "max abs cumulative [mJ] | wall [s] | status |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.scenario:
        path = (ROOT / name) if not Path(name).is_absolute() else Path(name)
        ref = run(path, args.reference_step, args.stop_time, "gauss-seidel", "none")
        for h in args.steps:
            ratio = int(round(h / args.reference_step))
            if abs(ratio * args.reference_step - h) > 1e-9 * h:
                raise SystemExit(f"--steps: {h:g} s is not a whole multiple of the reference step "
                                 f"{args.reference_step:g} s")
            for algorithm in ("gauss-seidel", "jacobi"):
                for correction in ("none", "energy"):
                    r = run(path, h, args.stop_time, algorithm, correction)
                    row = {"scenario": path.name, "algorithm": algorithm, "step": h, "correction": correction,
                           "error_mm": error_mm(r, ref, ratio), **{k: r[k] for k in (
                               "residual_J", "abs_residual_J", "max_residual_J", "wall_time_s", "status", "engine")}}
                    rows.append(row)
                    print(f"| {path.stem} | {algorithm} | {h * 1e3:g} | {correction} | {row['error_mm']:.4g} | "
                          f"{row['residual_J'] * 1e3:+.4g} | {row['abs_residual_J'] * 1e3:.4g} | "
                          f"{row['max_residual_J'] * 1e3:.4g} | {row['wall_time_s']:.2f} | {row['status']} |",
                          flush=True)
    if args.out:
        args.out.write_text(json.dumps({"stop_time": args.stop_time, "reference_step": args.reference_step,
                                        "rows": rows}, indent=1))


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/energy_correction.py"))
