"""The ``cdpr-cosim branch`` verb (:func:`cdpr_cosim.studies.branch.run_study`).

    cdpr-cosim branch SCENARIO --at-times T0:T1:N [--event SPEC ...] [--workers W] [--scheduler ADDRESS]
                      [--out DIR] [--resume] [--position-tolerance MM] [--sway-tolerance DEG]
                      [--sway-window S] [--tilt-limit DEG] [--limit-time S] [--no-plots] [--quiet]

Exit status: 0, 2 for a refused input (one line), 3 when some branches produced no result (see study.json),
130 when interrupted (the finished branches stay in the journal; the same command with --resume goes on).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_SOME_FAILED = 3


def _cmd_branch(args: argparse.Namespace) -> int:
    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.studies.branch import BranchError, check_study, run_study
    from cdpr_cosim.studies.census_cli import criteria_from_args
    from cdpr_cosim.studies.executors import make_executor

    sc = load_scenario(args.scenario)
    study = check_study(sc, args.at_times, args.event or [])
    out = Path(args.out) if args.out else Path("results") / f"branch_{sc.name}"
    if (out / "branch_rows.csv").exists() and not args.resume:
        raise BranchError(f"{out}: holds a branching study already: give --resume to go on with it, or another --out")
    criteria = criteria_from_args(args)
    executor = make_executor(args.workers, args.scheduler)
    try:
        result = run_study(study, out, criteria, executor, progress=not args.quiet, plots=not args.no_plots)
    except KeyboardInterrupt:
        print(f"cdpr-cosim: interrupted; the branches finished so far are in {out / 'branch_rows.csv'} (the same "
              "command with --resume goes on)", file=sys.stderr)
        raise
    except BaseException:
        executor.close(cancel=True)
        raise
    executor.close()
    s = result.summary["survives"]
    t0, t1, n = study.requested
    print(f"branching study of {sc.name}: {n} branch times in {t0:g}..{t1:g} s ("
          f"{'; '.join(e.action for e in study.events)}), {result.ran} run on {result.executor} in "
          f"{result.wall_time_s:.1f} s, {result.cpu_s:.1f} s of CPU in the jobs ({len(result.rows) - result.ran} from "
          f"the journal; {', '.join(result.modes)})")
    print(f"  survives (runs to {sc.stop_time:g} s): {s['count']} of {result.summary['branches']} = "
          f"{s['fraction']:.3f} [{s['interval95'][0]:.3f}, {s['interval95'][1]:.3f}] (95 % Wilson)")
    for name, c in result.summary["outcomes"].items():
        print(f"  {name}: {c['count']} ({c['probability']:.3f} [{c['interval95'][0]:.3f}, {c['interval95'][1]:.3f}])")
    print(f"  files in {result.out_dir}: {', '.join(p.name for p in result.files)}")
    if result.errors:
        print(f"  {len(result.errors)} branch(es) produced no result: see study.json", file=sys.stderr)
        return EXIT_SOME_FAILED
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``branch`` on the command line's subparsers."""
    from cdpr_cosim.scenario.validation import argument
    from cdpr_cosim.studies.census_cli import add_criteria_arguments
    from cdpr_cosim.studies.executors import MAX_WORKERS

    c = sub.add_parser("branch", help="branching study: an event at N times, each branch run from the trunk's "
                       "saved FMU states; outcome fractions with 95 %% intervals")
    c.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    c.add_argument("--at-times", required=True, metavar="T0:T1:N",
                   help="N branch times from T0 to T1 s inclusive, each snapped to the nearest exchange point")
    c.add_argument("--event", action="append", metavar="SPEC",
                   help="a branch event: an [[event]] table's TOML keys without the trigger, e.g. 'break_cable = "
                        "3' (repeatable; added to the scenario's events). Default: the scenario's one time event")
    c.add_argument("--workers", type=argument(int, nonneg=True, high=MAX_WORKERS),
                   help="local worker processes (default one per core; 0 runs in this process)")
    c.add_argument("--scheduler", metavar="ADDRESS", help="run on the dask.distributed cluster at ADDRESS")
    c.add_argument("--out", help="output directory (default results/branch_<scenario name>)")
    c.add_argument("--resume", action="store_true", help="go on with the study in --out (its journal)")
    add_criteria_arguments(c)
    c.add_argument("--no-plots", action="store_true", help="skip the PNG figure")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=_cmd_branch)
