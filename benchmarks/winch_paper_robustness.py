"""The paper's law through the drives (scenarios/winch_paper.toml) under the model errors users meet: the
controller's platform mass off by +-10 % (``[controller.model] mass``: the plant keeps the robot file's) and the
cables' axial stiffness EA off by +-50 % from the robot file's (the plant's cables; the drives keep their gains,
tuned for EA = 1e6 N), with and without the paper's noise on the motor torques (scenarios/winch_paper_noise.toml,
one seed).

    PYTHONPATH=. CDPR_COSIM_CACHE=... python -m benchmarks.winch_paper_robustness [--seed 0] [--step 0.001]

For each case: the run's status (and failure time), final position error [mm], applied tensions [N], the sway
(max over alpha, beta of peak-to-peak / 2, deg) over 10..15 s and over the last 5 s (growing when the second is
larger), and whether the census's criteria hold (final error <= 1 mm, sway over the last 5 s < 0.05 deg).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.errors import run_command
from cdpr_cosim.scenario.schema import Scenario

ROOT = Path(__file__).resolve().parent.parent


def cases(base: Scenario) -> list[tuple[str, object]]:
    """(label, scenario) of every model error of the study, from the scenario ``base``."""
    from cdpr_cosim.system.robot_loop import plant_geometry

    mass = plant_geometry(base).mass
    out = [("nominal", base)]
    for f in (0.9, 1.1):
        out.append((f"controller mass x{f:g}", dataclasses.replace(base, controller_model={**base.controller_model,
                                                                                        "mass": f * mass})))
    dt = base.robot.drivetrain
    for f in (0.5, 1.5):
        robot = dataclasses.replace(base.robot, drivetrain=dataclasses.replace(
            dt, stiffness=tuple(f * v for v in dt.stiffness)))
        out.append((f"cable EA x{f:g}", dataclasses.replace(base, robot=robot)))
    return out


def sway(res: Results, t0: float, t1: float) -> float:
    """max over alpha, beta of (peak-to-peak) / 2 over t0 <= t < t1 [deg]; nan without such rows."""
    t = np.asarray(res.time)
    keep = (t >= t0) & (t < t1)
    if keep.sum() < 2:
        return math.nan
    return max(math.degrees(float(np.ptp(np.asarray(res[f"plant.{a}"])[keep])) / 2.0) for a in ("alpha", "beta"))


def main() -> None:
    from cdpr_cosim.runs.run import StopFlag, simulate
    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.studies.census_runner import CensusCriteria, census_row

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--step", type=float, default=None, help="exchange step [s] (default the scenarios')")
    args = ap.parse_args()
    criteria = CensusCriteria()
    print("| case | noise | status | final error [mm] | tensions [N] | sway 10..15 s [deg] | sway 15..20 s [deg] "
          "| ends well |")
    print("|---|---|---|---|---|---|---|---|")
    for name, noise in (("winch_paper.toml", "none"), ("winch_paper_noise.toml", f"seed {args.seed}")):
        base = load_scenario(ROOT / "scenarios" / name)
        base = dataclasses.replace(base, seed=args.seed)
        if args.step is not None:
            base = dataclasses.replace(base, step=args.step)
        for label, sc in cases(base):
            with StopFlag() as flag:
                res = simulate(sc, stop_flag=flag)
            row = census_row(res, sc, criteria)
            status = row["status"]
            if status != "completed":
                status += f" at {row['failure_time_s']:.2f} s"
            err = row["final_position_error_m"]
            print(f"| {label} | {noise} | {status} | {1e3 * err:.3g} | {row['tension_applied_min_N']:.1f} .. "
                  f"{row['tension_applied_max_N']:.1f} | {sway(res, 10.0, 15.0):.3g} | {sway(res, 15.0, 20.0):.3g} | "
                  f"{'yes' if row['outcome'] == 'ends well' else 'no'} |", flush=True)


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/winch_paper_robustness.py"))
