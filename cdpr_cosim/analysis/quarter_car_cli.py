"""The ``quarter-car`` verb of the ``cdpr-cosim`` command line (registered by :func:`add_parsers`):

    cdpr-cosim quarter-car CASE [--steps H ...] [--json]

runs the quarter-car case file (scenarios/quarter_car.toml; :mod:`cdpr_cosim.analysis.quarter_car`) in the
master and prints its error against the closed form and its bond's energy residual. With ``--steps`` it runs
the study instead: every step, Jacobi and Gauss-Seidel, without and with ``correction = "energy"``, as a
Markdown table. A bad case file is one line, exit status 2.
"""

from __future__ import annotations

import argparse
import json

COLUMNS = ("algorithm", "correction", "step", "steps", "status", "error_m", "bond_residual_J",
           "max_bond_residual_J", "energy_drift_J", "wall_time_s", "engine")


def _cmd_quarter_car(args: argparse.Namespace) -> int:
    from cdpr_cosim.analysis.quarter_car import load_case, run_case, study
    from cdpr_cosim.errors import UserError

    case = load_case(args.case)
    if args.steps:
        if any(not 0 < h <= case.stop_time for h in args.steps):
            raise UserError(f"quarter-car: --steps: every step must be in (0, stop_time = {case.stop_time:g}] s")
        rows = study(case, args.steps)
    else:
        rows = [{k: v for k, v in run_case(case).items() if k in COLUMNS}]
    if args.json:
        print(json.dumps([{k: r[k] for k in COLUMNS} for r in rows], indent=1))
        return 0
    print(f"{args.case}: quarter-car, {case.stop_time:g} s, error against the closed form (expm), bond residual "
          "= wheel's bond_work - chassis'")
    print("| coupling | correction | H [s] | steps | error [m] | residual at the end [J] | max abs residual [J] | "
          "wall [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['algorithm']} | {r['correction']} | {r['step']:g} | {r['steps']} | {r['error_m']:.4g} | "
              f"{r['bond_residual_J']:+.4g} | {r['max_bond_residual_J']:.4g} | {r['wall_time_s']:.3f} |")
    return 0 if all(r["status"] == "completed" for r in rows) else 3  # 3: a run that failed (cli.py)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``quarter-car``."""
    q = sub.add_parser("quarter-car", help="the two-FMU quarter-car against its closed form (error, bond energy "
                                           "residual; --steps: the coupling study)")
    q.add_argument("case", help="a quarter-car case file (scenarios/quarter_car.toml)")
    q.add_argument("--steps", nargs="+", type=float, metavar="H", help="run the study over these exchange steps [s]")
    q.add_argument("--json", action="store_true", help="rows as JSON")
    q.set_defaults(func=_cmd_quarter_car)


__all__ = ["add_parsers"]
