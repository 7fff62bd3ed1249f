"""The winch loop's linear stability boundary (cdpr_cosim.analysis.winch_loop, the identify route of
``cdpr-cosim stability``) against the cables' stiffness, at the start or the hold of scenarios/winch_damped.toml.

    PYTHONPATH=. CDPR_COSIM_CACHE=... python -m benchmarks.winch_stability [--at 0|hold] [--algorithm A ...]
                                                                          [--ea EA ...] [--rel-tol 0.01]

For each EA [N] (default the robot file's; every cable's, with D = 0.002 EA as robots/paper_elastic.toml has it,
D = 2000 N s at EA = 1e6 N) and coupling: the largest stable and the smallest unstable exchange step of the
whole loop (bisection to --rel-tol), the stiffest cable's EA / l0 at the pose, the platform's first axial and
highest cable mode (drums locked), that cable's drum mode, and the one-cable map's first unstable step
(cdpr_cosim.model.drive.coupled_loop, chord held). A markdown table on stdout. Each boundary takes 8..12
identifications (5 co-simulations of 2.5 s each).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from cdpr_cosim.errors import run_command

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    from cdpr_cosim.analysis.exact import hold_reference
    from cdpr_cosim.analysis.winch_loop import cable_modes, largest_stable_step
    from cdpr_cosim.scenario.parse import load_scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "winch_damped.toml"))
    ap.add_argument("--at", default="0", help="'hold' or a time [s] where the reference rests (default 0)")
    ap.add_argument("--algorithm", action="append", choices=["gauss-seidel", "jacobi"])
    ap.add_argument("--ea", type=float, nargs="+", help="every cable's EA [N] (default the robot file's)")
    ap.add_argument("--rel-tol", type=float, default=1e-2)
    ap.add_argument("--lo", type=float, default=2.5e-4, help="the bisection's first step [s], doubled until unstable")
    args = ap.parse_args()
    base = load_scenario(args.scenario)
    at = None if args.at == "hold" else float(args.at)
    print("| EA [N] | coupling | largest stable step [ms] | smallest unstable [ms] | stiffest EA / l0 [N/m] | "
          "first axial mode [Hz] | highest cable mode [Hz] | its drum mode [Hz] | one-cable map [ms] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for ea in args.ea or [None]:
        sc = base
        if ea is not None:
            dt = base.robot.drivetrain
            n = len(dt.stiffness)
            robot = dataclasses.replace(base.robot, drivetrain=dataclasses.replace(
                dt, stiffness=(ea,) * n, damping=(0.002 * ea,) * n))
            sc = dataclasses.replace(base, robot=robot)
        m = cable_modes(sc, sc.start if at == 0.0 else hold_reference(sc))
        i = int(np.argmax(m.stiffness))
        for alg in args.algorithm or ["gauss-seidel", "jacobi"]:
            lo, hi = largest_stable_step(sc, alg, at, lo=args.lo, rel_tol=args.rel_tol)
            one = (m.boundary_gs if alg == "gauss-seidel" else m.boundary_jacobi)[i]
            print(f"| {sc.robot.drivetrain.stiffness[0]:.3g} | {alg} | {lo * 1e3:.4g} | {hi * 1e3:.4g} | "
                  f"{m.stiffness[i]:.3g} | {m.first_axial_hz:.3g} | {m.platform_hz[-1]:.3g} | {m.drum_hz[i]:.3g} | "
                  f"{one * 1e3:.3g} |", flush=True)


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python -m benchmarks.winch_stability"))
