"""The ``cdpr-cosim`` command line: each verb maps to one library call.

    cdpr-cosim build [--out DIR]                  compile every FMU (cdpr_cosim.fmu.build_all)
    cdpr-cosim run SCENARIO [--out DIR] [--step H] [--seed N] [--algorithm A]
    cdpr-cosim run SYSTEM.ssp [--out DIR] [--stop-time T] [--step H] [--algorithm A]   (cdpr_cosim.ssp.read)
    cdpr-cosim replay RUN_JSON [--out DIR]        rerun a recorded run and compare bit for bit
    cdpr-cosim convert RUN_DIR --out FILE [--degrees]   the results in another format (cdpr_cosim.runs.convert)
    cdpr-cosim export plant|controller|trajectory|winch|drive|plant_elastic --out FILE.fmu [--fmi 2.0|3.0]
                                                  [--param NAME=VALUE ...]
    cdpr-cosim export plant --robot ROBOT.toml --out FILE.fmu   the plant of any robot file (n cables)
    cdpr-cosim export ssp --scenario SCENARIO --out FILE.ssp
    cdpr-cosim sweep STUDY [--out DIR] [--workers N] [--scheduler ADDRESS]   step-size study (studies.run_sweep)
    cdpr-cosim census SCENARIO ... --seeds N [--first S] [--workers N]   noise census (studies.census)
    cdpr-cosim branch SCENARIO --at-times T0:T1:N [--event SPEC]       branching study (studies.branch)
    cdpr-cosim multirate [SCENARIO] [--steps MS,...]   controller at m H against single rate (studies.multirate)
    cdpr-cosim workspace | zero-dynamics | analyze | robustness | sway ...   analysis tools (cdpr_cosim.analysis.cli)
    cdpr-cosim stability SCENARIO [--step H ...] | equilibria X Y Z [GAMMA]   (cdpr_cosim.analysis.stability)
    cdpr-cosim animate RESULTS_DIR | report RESULTS_DIR   3D animation, report.html (cdpr_cosim.viz.cli)
    cdpr-cosim catenary --span DX DZ --rest-length L0 ...   one cable's static catenary (analysis.catenary_cli)
    cdpr-cosim bonds SCENARIO | energy RUN_DIR [--json]      power bonds; a run's energy budget (analysis.energy_cli)
    cdpr-cosim quarter-car CASE [--steps H ...] [--json]     the two-FMU quarter-car vs its closed form

Exit status: 0 success, 2 refused input (one-line message naming the file and key, or the option), 3 a run
that failed (a component error), 4 a run that a [limits] monitor stopped, 130 a run or sweep that was
interrupted (Ctrl-C, SIGTERM; a sweep's workers are killed and reaped), 141 stdout closed by its reader;
results recorded up to a failure or interruption are always written.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import warnings
from pathlib import Path
from typing import NoReturn

from cdpr_cosim.errors import UserError

EXIT_INPUT = 2


def _cmd_build(args: argparse.Namespace) -> int:
    from cdpr_cosim.cache import sigterm_as_interrupt
    from cdpr_cosim.fmu.build import build_all

    with sigterm_as_interrupt(signal.SIG_IGN if args.exiting else None):  # a SIGTERM is a Ctrl-C: the build's
        # temporary files are removed first; once it is done, the process's own command ignores it
        paths = build_all(Path(args.out))
    for path in paths:
        print(path)
    return 0


def _default_out(sc_name: str) -> Path:
    return Path("results") / sc_name


def _report(outcome, sc) -> None:  # noqa: ANN001
    from cdpr_cosim.runs.metrics import format_summary

    res = outcome.results
    for entry in res.info.log:  # what the wiring left to the master (an algebraic self-loop)
        if entry.get("category") == "wiring":
            print(f"cdpr-cosim: warning: {entry['message']}", file=sys.stderr)
    print(f"scenario {sc.name}: {res.status}" + (f" at t = {res.failure_time:g} s: {res.reason}"
                                                 if res.status != "completed" else ""))
    print(format_summary(outcome.summary))
    if outcome.out_dir is not None:
        print(f"results in {outcome.out_dir}/ ({', '.join(p.name for p in outcome.files)})")


def _ssp_options(args: argparse.Namespace, what: str) -> None:
    """Refuse the run options an SSP run does not honour (one line each), rather than ignore them."""
    if args.format != "csv":
        raise UserError(f"{what}: --format {args.format}: an SSP run writes results.csv only")
    if args.animate:
        raise UserError(f"{what}: --animate: an SSP run has no robot the animation could draw (its FMUs are any "
                        "FMUs); animate a scenario's run")


def _run_ssp(args: argparse.Namespace, path: Path, stop_time: float | None, step: float | None,
             algorithm: str | None, engine: str | None, extras: dict | None = None, scenario: Path | None = None,
             name: str | None = None) -> int:
    """Run an SSP package (cdpr_cosim.ssp.read), directly or as a scenario's [system]; prints the outcome."""
    from cdpr_cosim.ssp.run import run_ssp

    ssp_run = run_ssp(path, Path(args.out) if args.out else _default_out(name or path.stem), stop_time, step,
                      algorithm, engine, extras, scenario, exiting=args.exiting)
    res = ssp_run.results
    print(f"{scenario or path}: {res.status}" + (f" at t = {res.failure_time:g} s: {res.reason}"
                                                 if res.status != "completed" else "")
          + f"; {len(res.time)} rows, {ssp_run.settings['algorithm']}, H = {ssp_run.settings['step']:g} s")
    print(f"results in {ssp_run.out_dir}/ ({', '.join(p.name for p in ssp_run.files)})")
    return ssp_run.exit_code


def _cmd_run(args: argparse.Namespace) -> int:
    from cdpr_cosim.runs.run import run_scenario
    from cdpr_cosim.scenario.parse import load_scenario, with_overrides

    if args.scenario.endswith(".ssp"):  # an SSP package (cdpr_cosim.ssp.read)
        if args.seed is not None:
            raise UserError(f"{args.scenario}: --seed: an SSP run has no noise")
        _ssp_options(args, args.scenario)
        extras = {"real_time_factor": args.real_time} if args.real_time is not None else {}
        return _run_ssp(args, Path(args.scenario), args.stop_time, args.step, args.algorithm, args.engine, extras)
    sc = with_overrides(load_scenario(args.scenario), step=args.step, seed=args.seed, algorithm=args.algorithm,
                        engine=args.engine, real_time_factor=args.real_time, stop_time=args.stop_time)
    if sc.system_ssp is not None:  # [system] ssp: an SSP run with the scenario's [run]
        from cdpr_cosim.scenario.coupling import ssp_coupling

        _ssp_options(args, f"{args.scenario} ([system] ssp)")
        return _run_ssp(args, sc.system_ssp, sc.stop_time, sc.step, sc.algorithm, sc.engine, ssp_coupling(sc),
                        sc.source, sc.name)
    out = Path(args.out) if args.out else _default_out(sc.name)
    from cdpr_cosim.runs.results_io import ResultsFormatError, check_format

    try:
        check_format(args.format)
    except ResultsFormatError as exc:
        raise UserError(str(exc)) from None
    from cdpr_cosim.analysis.step_cap import apply_stability_cap

    sc = apply_stability_cap(sc)  # step_control.cap = "stability": the loop's boundary, once, before the run
    outcome = run_scenario(sc, out, progress=not args.quiet, plots=not args.no_plots, fmt=args.format,
                           report=not args.no_report, animate=args.animate, exiting=args.exiting)
    _report(outcome, sc)
    return outcome.exit_code


def _cmd_replay(args: argparse.Namespace) -> int:
    from cdpr_cosim.runs.replay import replay

    verdict = replay(Path(args.run_json), Path(args.out) if args.out else None, progress=not args.quiet)
    if verdict.scenario is not None:  # (an SSP run has no scenario nor summary)
        _report(verdict.outcome, verdict.scenario)
    for line in verdict.differences:
        print(f"  differs: {line}")
    print("replay identical to the recorded run: " + ("yes (bit for bit)" if verdict.identical else "NO"))
    return verdict.outcome.exit_code if verdict.identical else 1


def _cmd_convert(args: argparse.Namespace) -> int:
    from cdpr_cosim.runs.convert import convert_run

    files = convert_run(Path(args.run_dir), Path(args.out), degrees=args.degrees)
    print(f"{', '.join(str(p) for p in files)}" + (" (angles in degrees)" if args.degrees else ""))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from cdpr_cosim.cache import sigterm_as_interrupt

    with sigterm_as_interrupt(signal.SIG_IGN if args.exiting else None):  # as for build
        return _export(args)


def _export(args: argparse.Namespace) -> int:
    if args.target == "ssp":
        from cdpr_cosim.scenario.parse import load_scenario
        from cdpr_cosim.ssp.write import export_ssp

        if not args.scenario:
            raise UserError("export ssp: --scenario SCENARIO is required")
        if args.param or args.fmi != "2.0":
            raise UserError("export ssp: --param and --fmi apply to FMU exports; the SSP holds FMI 2.0 FMUs "
                            "parameterized by the scenario")
        path, warnings = export_ssp(load_scenario(args.scenario), Path(args.out))
        for warning in warnings:
            print(f"cdpr-cosim: note: {warning}", file=sys.stderr)
        print(path)
        return 0
    from cdpr_cosim.fmu.catalog import EXPORT_TARGETS
    from cdpr_cosim.fmu.export import export_fmu, parse_params

    if args.scenario:
        raise UserError(f"export {args.target}: --scenario applies to 'export ssp' only; use --param NAME=VALUE")
    name = EXPORT_TARGETS[args.target]
    robot = spec = None
    if args.robot:
        from cdpr_cosim.fmu.robot_plant import plant_spec
        from cdpr_cosim.scenario.robot import load_robot

        if args.target != "plant":
            raise UserError(f"export {args.target}: --robot applies to 'export plant' only")
        robot = load_robot(args.robot)
        if robot.elastic:  # the elastic-cable plant with the robot's geometry and cables baked in
            return _export_elastic_plant(args, robot)
        spec = plant_spec(robot)
    params = parse_params(args.param, name, spec)
    print(export_fmu(name, Path(args.out), args.fmi, params, robot))
    return 0


def _export_elastic_plant(args: argparse.Namespace, robot) -> int:  # noqa: ANN001 (a scenario.robot.Robot)
    """``export plant --robot FILE`` of a robot with elastic cables: cdpr_plant_elastic with its geometry,
    EA and D (its start values, rest lengths included, at the static equilibrium of its default start)."""
    from cdpr_cosim.fmu.export import export_fmu, parse_params

    if robot.ncables != 4:  # generated for n cables, resting at the robot's start set point
        from cdpr_cosim.fmu.robot_plant import elastic_plant_spec, plant_equilibrium
        from cdpr_cosim.system.drivetrain import elastic_plant_parameters

        spec = elastic_plant_spec(robot.ncables)
        given = parse_params(args.param, "cdpr_plant_elastic", spec)
        geometry = [k for k in given if k in robot.geometry.parameter_names]
        if geometry:
            raise UserError(f"export plant: --param {geometry[0]}: the geometry comes from the robot file "
                            f"{args.robot} (edit it instead of giving --param)")
        step = float(given.get("integrator_step", spec.by_name()["integrator_step"].start))
        params = elastic_plant_parameters(robot.geometry, robot.drivetrain, plant_equilibrium(robot), step)
        params.update(given)
        print(export_fmu("cdpr_plant_elastic", Path(args.out), args.fmi, params, robot, shown=given))
        return 0
    params = dict(robot.geometry.fmu_parameters())
    for i, (ea, d) in enumerate(zip(robot.drivetrain.stiffness, robot.drivetrain.damping, strict=True), start=1):
        params.update({f"stiffness[{i}]": ea, f"damping[{i}]": d})
    if robot.drivetrain.catenary:  # its own static start: rest lengths and alpha, beta (docs/elastic_cables.md)
        from cdpr_cosim.fmu.build import load_spec
        from cdpr_cosim.model.equilibrium import require_equilibrium
        from cdpr_cosim.system.drivetrain import catenary_start

        start = catenary_start(robot.geometry, robot.drivetrain,
                               require_equilibrium(robot.geometry, *load_spec("cdpr_plant_elastic").equilibrium_at))
        params.update(dict(zip(("x0", "y0", "z0", "alpha0", "beta0", "gamma0"), map(float, start.pose), strict=True)))
        for i, (l0, rho) in enumerate(zip(start.rest_lengths, robot.drivetrain.linear_density, strict=True), start=1):
            params.update({f"rest_length[{i}]": float(l0), f"linear_density[{i}]": float(rho)})
    given = parse_params(args.param, "cdpr_plant_elastic")
    params.update(given)
    print(export_fmu("cdpr_plant_elastic", Path(args.out), args.fmi, params, shown=given))
    return 0


def _sigterm(handler):  # noqa: ANN001, ANN202
    """Install ``handler`` for SIGTERM (main thread only; None: leave it); returns the previous one."""
    if handler is None or threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, handler)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from cdpr_cosim.cache import interrupt_handler
    from cdpr_cosim.studies import load_study, run_sweep
    from cdpr_cosim.studies.executors import make_executor

    study = load_study(args.study)
    if args.workers is not None and args.workers < 0:
        raise UserError(f"--workers: must be >= 0 (0 runs in this process), got {args.workers}")
    scheduler = args.scheduler or study.scheduler
    workers = args.workers if args.workers is not None else study.default_workers()
    out = Path(args.out) if args.out else _default_out(study.name)
    executor = make_executor(workers, scheduler)
    # SIGTERM is a Ctrl-C for the whole sweep (run_sweep's own handler gives this one back, not the default
    # action); once the sweep is over, or while an interrupted one stops its workers, the process's own command
    # ignores it: nothing is left to stop, and the cleanup must run to its end
    previous = _sigterm(interrupt_handler)
    after = signal.SIG_IGN if args.exiting else previous
    try:
        result = run_sweep(study, out, executor, progress=not args.quiet, plots=False if args.no_plots else None,
                           keep_runs=True if args.keep_runs else None,
                           boundary=False if args.no_boundary else None)
    except KeyboardInterrupt:
        _sigterm(after)
        executor.close(cancel=True)
        print(f"cdpr-cosim: interrupted; the runs finished so far are in {out / 'sweep.csv'}", file=sys.stderr)
        raise
    finally:
        _sigterm(after)
    executor.close()
    print(f"study {study.name}: {len(result.rows)} runs on {result.executor} in {result.timings['total_s']:.1f} s")
    for fit in result.fits:
        print(f"  {fit['algorithm']} (seed {fit['seed']}): convergence order {fit['order']:.3f} "
              f"({fit['points']} stable steps)")
    for b in result.boundaries:
        if b["found"]:
            print(f"  {b['algorithm']} (seed {b['seed']}): largest stable step "
                  f"{b['largest_stable_step'] * 1e3:.6g} ms (n = {b['n_stable']}), unstable at "
                  f"{b['smallest_unstable_step'] * 1e3:.6g} ms (n = {b['n_unstable']})")
        else:
            print(f"  {b['algorithm']} (seed {b['seed']}): boundary not bracketed: {b['note']}")
    for a in result.asymptotic_boundaries:
        print(f"  {a['algorithm']}: asymptotic boundary (linearized loop): {a['note']}")
    for note in result.notes:
        print(f"  note: {note}")
    if result.errors:
        print(f"  {len(result.errors)} run(s) produced no results (status error): see sweep.csv", file=sys.stderr)
    print(f"results in {out}/ ({', '.join(p.name for p in result.files)})")
    return 3 if result.errors else 0


class Parser(argparse.ArgumentParser):
    """argparse, with a refused option or argument as the one line every refused input gets (exit status 2)."""

    def error(self, message: str) -> NoReturn:
        verb = self.prog.removeprefix("cdpr-cosim").strip()
        self.exit(EXIT_INPUT, f"cdpr-cosim: error: {verb + ': ' if verb else ''}{' '.join(message.split())} "
                  f"(see {self.prog} --help)\n")


def parser() -> argparse.ArgumentParser:
    from cdpr_cosim.cosim.algorithm import ALGORITHMS, ENGINES
    from cdpr_cosim.fmu.catalog import EXPORT_TARGETS
    from cdpr_cosim.scenario.bounds import MAX_TIME
    from cdpr_cosim.scenario.validation import argument
    from cdpr_cosim.studies.executors import MAX_WORKERS

    p = Parser(prog="cdpr-cosim", description="FMI co-simulation of cable-driven parallel robots (3 to 12 cables; "
                                "the paper's 4-cable robot under input-output feedback linearization by default)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("build", help="compile every FMU into a directory")
    b.add_argument("--out", default="build/fmus", help="output directory (default build/fmus)")
    b.set_defaults(func=_cmd_build)

    r = sub.add_parser("run", help="run a scenario file")
    r.add_argument("scenario", help="scenario TOML file (see scenarios/), or an SSP package SYSTEM.ssp")
    r.add_argument("--stop-time", type=argument(positive=True, high=MAX_TIME),
                   help="stop time [s]: a scenario's run.stop_time (through the scenario's checks), or an SSP "
                        "run's (default: the package's)")
    r.add_argument("--out", help="output directory (default results/<scenario name>)")
    r.add_argument("--step", type=argument(positive=True), help="exchange step H [s], overriding the scenario")
    r.add_argument("--seed", type=argument(int, nonneg=True), help="noise seed, overriding the scenario")
    r.add_argument("--algorithm", choices=list(ALGORITHMS), help="coupling order")
    r.add_argument("--engine", choices=list(ENGINES),
                   help="who executes the exchange plan (identical results; native is the fast one)")
    r.add_argument("--real-time", type=argument(positive=True), metavar="F",
                   help="pace the run at F simulated seconds per wall second (overrides [run] real_time_factor)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.add_argument("--format", default="csv", metavar="csv|mat|parquet",
                   help="results file: results.csv (default), results.mat (MATLAB) or results.parquet (pyarrow)")
    r.add_argument("--no-report", action="store_true", help="skip report.html")
    r.add_argument("--animate", action="store_true", help="also write animation.html (a player drawing the robot "
                   "in the browser from the recorded poses at 25 fps; otherwise the report shows the first frame)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)

    cv = sub.add_parser("convert", help="a run's results in another format (.csv, .mat, .parquet), with their "
                        "units, optionally with the angles in degrees")
    cv.add_argument("run_dir", metavar="RUN_DIR", help="a run's output directory (run.json + its results file)")
    cv.add_argument("--out", required=True, help="the file to write; its suffix names the format")
    cv.add_argument("--degrees", action="store_true", help="every column in rad (rad/s, rad/s2) in deg (deg/s, "
                    "deg/s2)")
    cv.set_defaults(func=_cmd_convert)

    rp = sub.add_parser("replay", help="rerun a recorded run.json and check it is bit-identical")
    rp.add_argument("run_json", metavar="RUN_JSON", help="the run.json of a run directory (or the directory)")
    rp.add_argument("--out", help="output directory (default <run dir>/replay)")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    rp.set_defaults(func=_cmd_replay)

    ex = sub.add_parser("export", help="export a standalone FMU (plant, controller, trajectory, winch, drive, "
                        "plant_elastic) or a scenario's closed loop as an SSP package")
    ex.add_argument("target", choices=[*EXPORT_TARGETS, "ssp"])
    ex.add_argument("--out", required=True, help="the FMU file (.fmu) or SSP package (.ssp) to write")
    ex.add_argument("--fmi", choices=["2.0", "3.0"], default="2.0", help="FMI version of an FMU (default 2.0)")
    ex.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="bake a start value into the FMU (repeatable); geometry values also move the "
                    "equilibrium start values")
    ex.add_argument("--scenario", help="scenario TOML file (export ssp)")
    ex.add_argument("--robot", metavar="FILE", help="robot file (robots/*.toml, docs/robots.md): the plant "
                    "generated for that robot's cables and values (export plant)")
    ex.set_defaults(func=_cmd_export)

    sw = sub.add_parser("sweep", help="step-size study: runs over exchange steps and coupling orders, in parallel")
    sw.add_argument("study", help="study TOML file (see scenarios/step_sweep.toml)")
    sw.add_argument("--out", help="output directory (default results/<study name>)")
    sw.add_argument("--workers", type=argument(int, nonneg=True, high=MAX_WORKERS),
                    help="local worker processes (default: the study's, else one per core; 0 runs in this process)")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="run on the dask.distributed cluster at ADDRESS")
    sw.add_argument("--keep-runs", action="store_true", help="also write each run's results.csv under runs/")
    sw.add_argument("--no-boundary", action="store_true", help="skip the bisection for the stability boundary")
    sw.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=_cmd_sweep)

    from cdpr_cosim.studies.census_cli import add_parsers as add_census_parsers  # census

    add_census_parsers(sub)
    from cdpr_cosim.studies.branch_cli import add_parsers as add_branch_parsers  # branch

    add_branch_parsers(sub)
    from cdpr_cosim.studies.multirate import add_parsers as add_multirate_parsers  # multirate

    add_multirate_parsers(sub)
    from cdpr_cosim.analysis.cli import add_parsers  # workspace, zero-dynamics, analyze, robustness, sway

    add_parsers(sub)

    from cdpr_cosim.analysis.stability import add_parsers as add_stability_parsers  # stability, equilibria

    add_stability_parsers(sub)
    from cdpr_cosim.viz.cli import add_parsers as add_viz_parsers  # animate, report

    add_viz_parsers(sub)
    from cdpr_cosim.analysis.catenary_cli import add_parsers as add_catenary_parsers  # catenary
    from cdpr_cosim.analysis.energy_cli import add_parsers as add_energy_parsers  # bonds, energy

    add_catenary_parsers(sub)
    add_energy_parsers(sub)
    from cdpr_cosim.analysis.fk_cli import add_parsers as add_fk_parsers  # fk

    add_fk_parsers(sub)
    from cdpr_cosim.analysis.quarter_car_cli import add_parsers as add_quarter_car_parsers  # quarter-car

    add_quarter_car_parsers(sub)
    return p


#: exit status when stdout was closed early (``cdpr-cosim ... | head``): 128 + SIGPIPE, as a killed pipe writer
EXIT_BROKEN_PIPE = 141


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (see the module docstring; a refused argument, one line
    from argparse: 2). NumPy's floating-point RuntimeWarnings are not printed (a run reports its non-finite
    values itself, and a refusal stays one line); a stdout closed by its reader ends the command quietly
    (status 141). Without ``argv`` (the process's command line), a ``run`` leaves SIGTERM and Ctrl-C ignored once
    its plots are done, and a ``sweep``, ``build`` or ``export`` SIGTERM once it is over, so that the process
    exits with the command's status and never dies of a late signal."""
    if argv is None:  # before any heavy import: a SIGTERM from the first instant is an interruption
        signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    try:
        try:  # --help and usage errors write too: a closed stdout is handled below
            cli = parser()
            _unknown_verb(cli, sys.argv[1:] if argv is None else argv)
            args = cli.parse_args(argv)
        except SystemExit as exc:  # argparse's own exit: --help (0) or a refused argument (2, its line printed)
            return exc.code if isinstance(exc.code, int) else EXIT_INPUT
        args.exiting = argv is None  # the process's own command line: it ends when this returns
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return args.func(args)
    except UserError as exc:
        message = " ".join(str(exc).split())
        print(f"cdpr-cosim: error: {message}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        print("cdpr-cosim: interrupted" + (f" {exc}" if str(exc) else ""), file=sys.stderr)
        return 130
    except BrokenPipeError:
        _discard_stdout()
        return EXIT_BROKEN_PIPE


def _unknown_verb(cli: argparse.ArgumentParser, argv: list[str]) -> None:
    """Refuse a mistyped command with the one it probably meant (argparse lists them all)."""
    from cdpr_cosim.scenario.validation import did_you_mean

    verbs = next(a.choices for a in cli._actions if isinstance(a, argparse._SubParsersAction))
    first = next((a for a in argv if not a.startswith("-")), None)
    if first is not None and first not in verbs and argv and argv[0] == first:
        raise UserError(f"unknown command '{first}'{did_you_mean(first, verbs)} (commands: {', '.join(verbs)}; "
                        "see cdpr-cosim --help)")


def _sigterm_as_interrupt(signum: int, frame: object) -> NoReturn:
    """SIGTERM until a command installs its own handler: the interruption a Ctrl-C is (exit 130, one line)."""
    raise KeyboardInterrupt("(SIGTERM)")


def _discard_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush on exit does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
