"""The ``cdpr-cosim`` command line: each verb maps to one library call.

    cdpr-cosim build [--out DIR]                  compile every FMU (cdpr_cosim.fmu.build_all)
    cdpr-cosim run SCENARIO [--out DIR] [--step H] [--seed N] [--algorithm A]
    cdpr-cosim replay RUN_JSON [--out DIR]        rerun a recorded run and compare bit for bit

Exit status: 0 success, 2 refused input (one-line message naming the file and key), 3 a run that failed,
130 a run that was interrupted; results recorded up to a failure or interruption are always written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

EXIT_INPUT = 2


class UserError(Exception):
    """A mistake in what the user gave us: reported as one line, exit status 2."""


def _cmd_build(args: argparse.Namespace) -> int:
    from cdpr_cosim.fmu.build import build_all

    for path in build_all(Path(args.out)):
        print(path)
    return 0


def _default_out(sc_name: str) -> Path:
    return Path("results") / sc_name


def _report(outcome, sc) -> None:  # noqa: ANN001
    from cdpr_cosim.metrics import format_summary

    res = outcome.results
    print(f"scenario {sc.name}: {res.status}" + (f" at t = {res.failure_time:g} s: {res.reason}"
                                                 if res.status != "completed" else ""))
    print(format_summary(outcome.summary))
    if outcome.out_dir is not None:
        print(f"results in {outcome.out_dir}/ ({', '.join(p.name for p in outcome.files)})")


def _cmd_run(args: argparse.Namespace) -> int:
    from cdpr_cosim.run import run_scenario
    from cdpr_cosim.scenario import load_scenario, with_overrides

    sc = with_overrides(load_scenario(args.scenario), step=args.step, seed=args.seed, algorithm=args.algorithm,
                        engine=args.engine)
    out = Path(args.out) if args.out else _default_out(sc.name)
    outcome = run_scenario(sc, out, progress=not args.quiet, plots=not args.no_plots)
    _report(outcome, sc)
    return outcome.exit_code


def _cmd_replay(args: argparse.Namespace) -> int:
    from cdpr_cosim.cosim.component import file_sha256
    from cdpr_cosim.cosim.recorder import read_csv
    from cdpr_cosim.run import run_scenario, scenario_from_record

    path = Path(args.run_json)
    try:
        record = json.loads(path.read_text())
        sc = scenario_from_record(record)
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        raise UserError(f"{path}: not a run.json of cdpr-cosim ({exc})") from None
    for inst, fmu in sc.fmus.items():
        if not fmu.is_file() or file_sha256(fmu) != record["fmus"][inst]["sha256"]:
            raise UserError(f"{path}: fmus.{inst}: the recorded FMU {fmu} is missing or has changed "
                            "(its sha256 differs), so the run cannot be replayed exactly")
    out = Path(args.out) if args.out else path.parent / "replay"
    outcome = run_scenario(sc, out, progress=not args.quiet, plots=False)
    _report(outcome, sc)
    original = path.parent / "results.csv"
    if original.is_file():
        old, new = read_csv(original), read_csv(out / "results.csv")
        same = old.columns == new.columns and np.array_equal(old.data, new.data, equal_nan=True) \
            and np.array_equal(old.time, new.time)
        print("replay identical to the recorded run: " + ("yes (bit for bit)" if same else "NO"))
        if not same:
            return 1
    return outcome.exit_code


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cdpr-cosim", description="FMI co-simulation of a 4-cable-driven parallel "
                                "robot under input-output feedback linearization")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("build", help="compile every FMU into a directory")
    b.add_argument("--out", default="build/fmus", help="output directory (default build/fmus)")
    b.set_defaults(func=_cmd_build)

    r = sub.add_parser("run", help="run a scenario file")
    r.add_argument("scenario", help="scenario TOML file (see scenarios/)")
    r.add_argument("--out", help="output directory (default results/<scenario name>)")
    r.add_argument("--step", type=float, help="exchange step H [s], overriding the scenario")
    r.add_argument("--seed", type=int, help="noise seed, overriding the scenario")
    r.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], help="coupling order")
    r.add_argument("--engine", choices=["auto", "native", "python"],
                   help="who executes the exchange plan (identical results; native is the fast one)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)

    rp = sub.add_parser("replay", help="rerun a recorded run.json and check it is bit-identical")
    rp.add_argument("run_json")
    rp.add_argument("--out", help="output directory (default <run dir>/replay)")
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=_cmd_replay)
    return p


def _user_errors() -> tuple[type[BaseException], ...]:
    from cdpr_cosim.cosim.connections import WiringError
    from cdpr_cosim.cosim.noise import NoiseSpecError
    from cdpr_cosim.fmu.build import BuildError
    from cdpr_cosim.model.equilibrium import EquilibriumError
    from cdpr_cosim.scenario import ScenarioError

    return (UserError, ScenarioError, WiringError, NoiseSpecError, EquilibriumError, BuildError)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except _user_errors() as exc:
        message = str(exc).strip()
        print(f"cdpr-cosim: error: {message}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("cdpr-cosim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
