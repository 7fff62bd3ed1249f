"""The ``animate``, ``report`` and ``robot`` verbs of the command line (registered by :func:`add_parsers`):

    cdpr-cosim animate RESULTS_DIR [--out FILE.gif|FILE.html|FILE.mp4] [--fps N] [--speed X]
                       [--from T0] [--to T1] [--magnify K] [--quiet]
    cdpr-cosim report RESULTS_DIR [--out FILE.html] [--no-frames]
    cdpr-cosim robot ROBOT.toml [--out FILE.png] [--setpoint NAME]   a robot file: summary and 3D picture

Bad input (not a run directory, a truncated results file, an unknown format, an unwritable output path)
raises :class:`cdpr_cosim.cli.UserError`: one line, exit status 2.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def _user_error(message: str) -> Exception:
    from cdpr_cosim.errors import UserError

    return UserError(message)


def load(run_dir: Path):  # noqa: ANN201
    """(run.json, results, scenario, RunData) of a run directory; a user error when it is not one or when the
    pose was not recorded."""
    from cdpr_cosim.runs.record import scenario_from_record
    from cdpr_cosim.runs.results_io import ResultsFormatError, read_run
    from cdpr_cosim.scenario.validation import ScenarioError
    from cdpr_cosim.system import robot_loop
    from cdpr_cosim.viz.scene import RunData

    try:
        record, results = read_run(run_dir)
        sc = scenario_from_record(record)
        data = RunData.from_results(results, robot_loop.plant_geometry(sc), sc.tension_min, sc.tension_max, sc.name,
                                    sc.stop_time)
    except ResultsFormatError as exc:
        raise _user_error(str(exc)) from None
    except (ScenarioError, KeyError, TypeError) as exc:
        raise _user_error(f"{run_dir}/run.json: not a run.json of cdpr-cosim ({exc})") from None
    except ValueError as exc:
        raise _user_error(f"{run_dir}: {exc}") from None
    return record, results, sc, data


def _cmd_animate(args: argparse.Namespace) -> int:
    from cdpr_cosim.viz.animate import AnimationError, animate, output_format

    run_dir = Path(args.results_dir)
    out = Path(args.out) if args.out else run_dir / "animation.gif"
    try:
        output_format(out)  # an unknown suffix is refused before the results are read
    except AnimationError as exc:
        raise _user_error(str(exc)) from None
    record, results, sc, data = load(run_dir)
    try:
        result = animate(data, out, fps=args.fps, speed=args.speed, t_from=args.t_from, t_to=args.t_to,
                         magnify=args.magnify, progress=not args.quiet)
    except AnimationError as exc:
        raise _user_error(str(exc)) from None
    for note in result.notes:
        print(f"cdpr-cosim: note: {note}")
    print(result.describe())
    if out.resolve().parent == run_dir.resolve() and (run_dir / "report.html").is_file():
        from cdpr_cosim.viz.report import write_run_report

        t = time.perf_counter()
        write_run_report(run_dir, record, results)
        print(f"{run_dir / 'report.html'} updated (links the animation) in {time.perf_counter() - t:.1f} s")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from cdpr_cosim.viz.report import write_run_report

    run_dir = Path(args.results_dir)
    record, results, _, _ = load(run_dir)
    t = time.perf_counter()
    try:
        path = write_run_report(run_dir, record, results, frames=not args.no_frames,
                                path=Path(args.out) if args.out else None)
    except OSError as exc:
        raise _user_error(f"{args.out or run_dir / 'report.html'}: cannot write ({exc.strerror or exc})") from None
    print(f"{path} ({path.stat().st_size / 1e6:.2f} MB) in {time.perf_counter() - t:.1f} s")
    return 0


#: the picture formats `robot --out` writes (matplotlib's, by suffix)
PICTURE_SUFFIXES = (".png", ".svg", ".pdf", ".jpg", ".jpeg", ".webp", ".tif", ".tiff", ".eps")


def _cmd_robot(args: argparse.Namespace) -> int:
    from cdpr_cosim.model.equilibrium_n import equilibrium_at
    from cdpr_cosim.scenario.robot import load_robot
    from cdpr_cosim.viz.robot_figure import robot_figure

    robot = load_robot(args.robot)
    if args.setpoint is not None and args.setpoint not in robot.setpoints:
        raise _user_error(f"--setpoint {args.setpoint}: {args.robot} has the set points "
                          f"{', '.join(robot.setpoints) or '(none)'}")
    geom = robot.geometry
    print(f"{robot.name}: {robot.ncables} cables, moving mass {geom.mass:g} kg, inertia about the combined CoM "
          f"diag({', '.join(f'{v:.4g}' for v in np.diag(geom.inertia))}) kg m^2, g = {geom.g:g} m/s^2, room "
          f"{' x '.join(f'{v:g}' for v in geom.room)} m, tensions {geom.tension_min:g}..{geom.tension_max:g} N")
    print(f"  source: {robot.source or '(not given)'}")
    for name, point in robot.setpoints.items():
        eq = equilibrium_at(geom, point)
        shown = ", ".join(f"{c} = {v:g}" for c, v in zip(robot.coordinates, point, strict=True))
        state = (f"equilibrium, pose ({', '.join(f'{v:.4g}' for v in eq.pose)}), tensions "
                 f"{', '.join(f'{t:.1f}' for t in eq.tensions)} N" if eq.feasible else f"infeasible: {eq.reason}")
        print(f"  set point {name} ({shown}): {state}")
        if eq.feasible and robot.drivetrain.catenary:
            print(f"    {_catenary_start_line(robot, eq)}")
    out = Path(args.out) if args.out else Path("results") / "robots" / f"{robot.name}.png"
    if out.suffix.lower() not in PICTURE_SUFFIXES:
        raise _user_error(f"--out {out}: a picture file ends in one of {', '.join(PICTURE_SUFFIXES)}")
    try:
        print(f"picture: {robot_figure(robot, out, args.setpoint)}")
    except OSError as exc:
        raise _user_error(f"{out}: cannot write ({exc.strerror or exc})") from None
    return 0


def _catenary_start_line(robot, eq) -> str:  # noqa: ANN001 (a scenario.robot.Robot, a model Equilibrium)
    """The catenary cables' static start at a set point's rigid equilibrium ``eq`` (as the system starts the
    plant there, cdpr_cosim.model.catenary_plant.static_equilibrium): pose, rest lengths, tensions at the
    platform, sags; or why there is none."""
    from cdpr_cosim.model.catenary_plant import CatenaryCables, static_equilibrium

    train = robot.drivetrain
    cables = CatenaryCables(*(np.asarray(v, dtype=float) for v in (train.stiffness, train.damping,
                                                                   train.linear_density)))
    try:
        start = static_equilibrium(robot.geometry, cables, eq.pose, eq.tensions)
    except ValueError as exc:
        return f"catenary cables: no static start ({exc})"
    return (f"catenary cables: pose ({', '.join(f'{v:.4g}' for v in start.pose)}), rest lengths "
            f"{', '.join(f'{v:.5f}' for v in start.rest_lengths)} m, tensions "
            f"{', '.join(f'{v:.1f}' for v in start.tensions)} N, sags "
            f"{', '.join(f'{v * 1e3:.1f}' for v in start.sags)} mm")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``animate``, ``report`` and ``robot`` on the main parser's subcommands."""
    from cdpr_cosim.scenario.validation import argument

    a = sub.add_parser("animate", help="3D animation of a run (GIF, self-contained HTML player, MP4 with ffmpeg)")
    a.add_argument("results_dir", help="a run's output directory (run.json + results)")
    a.add_argument("--out", help="FILE.gif, FILE.html or FILE.mp4 (default RESULTS_DIR/animation.gif)")
    a.add_argument("--fps", type=argument(positive=True, high=1000.0), default=25.0,
                   help="frames per second of video (default 25)")
    a.add_argument("--speed", type=argument(positive=True, high=1e6), default=1.0,
                   help="seconds of the run per second of video (default 1: real time)")
    a.add_argument("--from", dest="t_from", type=argument(), metavar="T0",
                   help="start time [s] (default the first row)")
    a.add_argument("--to", dest="t_to", type=argument(), metavar="T1", help="end time [s] (default the last row)")
    a.add_argument("--magnify", type=argument(positive=True, high=1e6), default=1.0, metavar="K",
                   help="draw the sway (alpha, beta) K times larger, stated on every frame (default 1)")
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    a.set_defaults(func=_cmd_animate)

    r = sub.add_parser("report", help="(re)write a run's self-contained report.html")
    r.add_argument("results_dir", help="a run's output directory (run.json + results)")
    r.add_argument("--out", help="the HTML file (default RESULTS_DIR/report.html)")
    r.add_argument("--no-frames", action="store_true", help="no frames of the robot (faster)")
    r.set_defaults(func=_cmd_report)

    rb = sub.add_parser("robot", help="a robot file (docs/robots.md): its summary, set points, and a 3D picture")
    rb.add_argument("robot", help="the robot file (robots/*.toml)")
    rb.add_argument("--out", help="the PNG (default results/robots/<name>.png)")
    rb.add_argument("--setpoint", help="the set point drawn (default start, else the first)")
    rb.set_defaults(func=_cmd_robot)
