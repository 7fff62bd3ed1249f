"""The ``cdpr-cosim census`` verb (:func:`cdpr_cosim.studies.census.run_census`).

    cdpr-cosim census SCENARIO [SCENARIO ...] --seeds N [--first S] [--workers W] [--scheduler ADDRESS]
                      [--out DIR] [--position-tolerance MM] [--sway-tolerance DEG] [--sway-window S]
                      [--tilt-limit DEG] [--no-plots] [--quiet]

Exit status: 0, 2 for a refused input (one line), 3 when some runs produced no result (see census.json),
130 when interrupted (the finished runs stay in the journal; the same command resumes).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _cmd_census(args: argparse.Namespace) -> int:
    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.studies.census import run_census
    from cdpr_cosim.studies.census_runner import OUTCOMES
    from cdpr_cosim.studies.executors import make_executor

    scenarios = [load_scenario(p) for p in args.scenarios]
    for sc in scenarios:  # run_census does not pace (the rows are the same): say so
        if sc.real_time_factor is not None:
            print(f"cdpr-cosim: note: {sc.source}: [run] real_time_factor = {sc.real_time_factor:g} is not applied "
                  "to the census's runs (they run as fast as they can; the rows are the same)", file=sys.stderr)
    criteria = criteria_from_args(args)
    out = Path(args.out) if args.out else Path("results") / ("census_" + "_".join(sc.name for sc in scenarios))
    from cdpr_cosim.studies.census import check_census

    check_census(scenarios, args.seeds, args.first)  # before any worker starts
    executor = make_executor(args.workers, args.scheduler)
    try:
        result = run_census(scenarios, args.seeds, out, args.first, criteria, executor, progress=not args.quiet,
                            plots=not args.no_plots)
    except KeyboardInterrupt:
        print(f"cdpr-cosim: interrupted; the runs finished so far are in {out / 'census_rows.csv'} (the same "
              "command resumes)", file=sys.stderr)
        raise
    except BaseException:  # a refused input (another census in --out, an infeasible start): no worker left behind
        executor.close(cancel=True)
        raise
    executor.close()
    print(f"census of seeds {args.first}..{args.first + args.seeds - 1}: {result.ran} runs on {result.executor} in "
          f"{result.wall_time_s:.1f} s ({len(result.rows) - result.ran} from the journal)")
    for name, s in result.summaries.items():
        parts = []
        for o in OUTCOMES:
            c = s["classes"][o]
            parts.append(f"{o} {c['count']} ({c['probability']:.3f} [{c['interval95'][0]:.3f}, "
                         f"{c['interval95'][1]:.3f}])")
        print(f"  {name}: " + ", ".join(parts))
    if result.errors:
        print(f"  {len(result.errors)} run(s) produced no result: see census.json", file=sys.stderr)
    print(f"results in {out}/ ({', '.join(p.name for p in result.files)})")
    return 3 if result.errors else 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``census`` on the command line's subparsers."""
    from cdpr_cosim.scenario.validation import argument
    from cdpr_cosim.studies.census import MAX_CENSUS_SEEDS
    from cdpr_cosim.studies.executors import MAX_WORKERS

    c = sub.add_parser("census", help="run scenarios over N noise seeds: the probability of each outcome with "
                       "its 95 %% interval")
    c.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario TOML file(s) with [[noise]]; "
                   "several are reported side by side")
    c.add_argument("--seeds", required=True, type=argument(int, positive=True, high=MAX_CENSUS_SEEDS),
                   help="number of seeds N")
    c.add_argument("--first", default=0, type=argument(int, nonneg=True), help="first seed S (default 0)")
    c.add_argument("--workers", type=argument(int, nonneg=True, high=MAX_WORKERS),
                   help="local worker processes (default one per core; 0 runs in this process)")
    c.add_argument("--scheduler", metavar="ADDRESS", help="run on the dask.distributed cluster at ADDRESS")
    c.add_argument("--out", help="output directory (default results/census_<scenario names>)")
    add_criteria_arguments(c)
    c.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=_cmd_census)


def add_criteria_arguments(c: argparse.ArgumentParser) -> None:
    """The options of :class:`~cdpr_cosim.studies.census_runner.CensusCriteria` (``census``, ``branch``)."""
    from cdpr_cosim.scenario.validation import argument

    c.add_argument("--position-tolerance", type=argument(positive=True), default=1.0, metavar="MM",
                   help="ends well: final position error at most this [mm] (default 1)")
    c.add_argument("--sway-tolerance", type=argument(positive=True), default=0.05, metavar="DEG",
                   help="ends well: residual sway over the window below this [deg] (default 0.05)")
    c.add_argument("--sway-window", type=argument(positive=True), default=5.0, metavar="S",
                   help="the residual sway is measured over the last S seconds of the run (default 5)")
    c.add_argument("--tilt-limit", type=argument(positive=True), default=90.0, metavar="DEG",
                   help="ends well: tilt never beyond this [deg] (default 90)")
    c.add_argument("--limit-time", type=argument(nonneg=True), default=0.1, metavar="S",
                   help="ends well: at most S seconds with a commanded tension at a limit after the first "
                        "second (default 0.1)")


def criteria_from_args(args: argparse.Namespace):  # noqa: ANN201
    """The :class:`~cdpr_cosim.studies.census_runner.CensusCriteria` of the options (tolerances in mm)."""
    from cdpr_cosim.studies.census_runner import CensusCriteria

    return CensusCriteria(args.position_tolerance * 1e-3, args.sway_tolerance, args.sway_window, args.tilt_limit,
                          args.limit_time)
