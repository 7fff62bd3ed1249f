"""The analysis verbs of the ``cdpr-cosim`` command line (registered by :func:`add_parsers`):

    cdpr-cosim workspace [--preset NAME ... | --robot FILE] [--compare] [--z Z] [--gamma G] [--spacing S]
                         [--stability-spacing S] [--out DIR]
    cdpr-cosim workspace ... --holdable      (adds the layer "where each law can hold the platform")
    cdpr-cosim zero-dynamics X Y Z [GAMMA] [--preset NAME | --robot FILE] [--no-check] [--amplitude DEG]
    cdpr-cosim closed-loop-modes X Y Z [GAMMA] [--preset NAME | --robot FILE] [--law paper|sway-damping|both]
                                 [--step H]
(``--robot``: a 4-cable robot file, docs/robots.md, instead of a preset.)
    cdpr-cosim analyze RESULTS_DIR [--out DIR] [--clearance M]
    cdpr-cosim robustness STUDY.toml [--out DIR] [--law paper|sway-damping|both]
    cdpr-cosim sway SCENARIO [SCENARIO ...] [--out DIR] [--window S] [--law paper|sway-damping|both] [--seed N]

Bad input raises a :class:`cdpr_cosim.errors.UserError` (one line, exit status 2).
"""

from __future__ import annotations

import argparse
import inspect
import math
from pathlib import Path

import numpy as np

from cdpr_cosim.errors import UserError
from cdpr_cosim.runs.output_dir import prepare_directory
from cdpr_cosim.scenario.validation import add_set_point_arguments, angle_argument, argument

#: at most this many grid points in a workspace map (each one an equilibrium solve)
MAX_WORKSPACE_POINTS = 250_000
#: [s] the longest simulated free sway of zero-dynamics (its output grid is 1 ms)
MAX_FREE_SWAY = 600.0


def _preset(name: str):  # noqa: ANN202
    from cdpr_cosim.model.geometry import PRESET_NAMES, preset

    if name not in PRESET_NAMES:
        raise UserError(f"--preset: unknown geometry preset '{name}' (valid: {', '.join(PRESET_NAMES)})")
    return preset(name)


def _geometry(args: argparse.Namespace, what: str):  # noqa: ANN202
    """The geometry of ``--robot`` (a 4-cable robot file) or of ``--preset``."""
    if getattr(args, "robot", None):
        from cdpr_cosim.scenario.robot import four_cable_geometry

        return four_cable_geometry(args.robot, what)
    return _preset(args.preset)


def _cmd_workspace(args: argparse.Namespace) -> int:
    from cdpr_cosim.analysis.workspace import plot_workspace, workspace, write_csv

    if args.robot and (args.preset or args.compare):
        raise UserError("workspace: --robot replaces --preset and --compare")
    names = args.preset or (["radial", "crossed"] if args.compare else ["crossed"])
    if args.compare and len(names) == 1:
        names = ["radial", "crossed"] if names[0] == "crossed" else [names[0], "crossed"]
    geoms = {name: _preset(name) for name in names}
    if args.robot:
        robot = _geometry(args, "workspace")
        names, geoms = [robot.name], {robot.name: robot}
    height = max(float(g.room[2]) for g in geoms.values())
    if not 0.0 < args.z < height or not args.spacing > 0.0:
        raise UserError(f"--z must be inside the room (0..{height:g} m) and --spacing > 0, got {args.z}, "
                        f"{args.spacing}")
    if not (math.isfinite(args.stability_spacing) and args.stability_spacing >= 0.0):
        raise UserError(f"--stability-spacing must be >= 0 m (0: no layer), got {args.stability_spacing}")
    layer = args.stability_spacing or None
    margin = inspect.signature(workspace).parameters["margin"].default  # the map's grid: workspace()'s own
    for name in names:
        room = geoms[name].room
        per_axis = [math.floor((size - 2 * margin + 1e-9) / args.spacing) + 1 for size in room[:2]]
        if min(per_axis) < 2:
            raise UserError(f"--spacing {args.spacing:g} m: fewer than 2 grid points across the {room[0]:g} m x "
                            f"{room[1]:g} m room (--spacing <= {min(room[:2]) - 2 * margin:g} m)")
        points = math.prod(per_axis)
        if points > MAX_WORKSPACE_POINTS:
            raise UserError(f"--spacing {args.spacing:g} m: {points} grid points in the {room[0]:g} m x {room[1]:g} m "
                            f"room; at most {MAX_WORKSPACE_POINTS} (--spacing >= "
                            f"{max(room[:2]) / (math.sqrt(MAX_WORKSPACE_POINTS) - 1):.3g} m)")
    out = prepare_directory(Path(args.out))
    maps = []
    for name in names:
        ws = workspace(geoms[name], z=args.z, gamma=math.radians(args.gamma), spacing=args.spacing,
                       stability_spacing=layer)
        maps.append(ws)
        path = write_csv(ws, out / f"workspace_{name}_z{args.z:g}.csv")
        diag = [ws.feasible[j, i] for j, y in enumerate(ws.ys) for i, x in enumerate(ws.xs) if abs(x - y) < 1e-9]
        feas = ws.feasible
        print(f"{name}, z = {args.z:g} m, gamma = {args.gamma:g} deg: {feas.sum()} of {feas.size} grid points "
              f"feasible ({100 * ws.feasible_fraction:.1f}%); on x = y: {sum(diag)} of {len(diag)}; "
              f"min tension margin {np.nanmin(np.where(feas, ws.tension_margin, np.nan), initial=np.nan):.1f} N, "
              f"condition number {np.nanmin(np.where(feas, ws.condition_number, np.nan), initial=np.nan):.3g}"
              f"..{np.nanmax(np.where(feas, ws.condition_number, np.nan), initial=np.nan):.3g} -> {path}")
        if ws.unstable_distance_deg is not None:
            d = ws.unstable_distance_deg[ws.stability_grid & feas]
            print(f"  tilt from the hold point to the nearest unstable equilibrium, {d.size} points every "
                  f"{ws.stability_stride * args.spacing:g} m: {np.nanmin(d, initial=np.nan):.3g}.."
                  f"{np.nanmax(d, initial=np.nan):.3g} deg; {int(np.sum(d == 0.0))} where the hold point itself is "
                  f"unstable, {int(np.sum(np.isnan(d)))} without an unstable one found")
    png = plot_workspace(maps, out / f"workspace_{'_'.join(names)}_z{args.z:g}.png",
                         np.array([[1.0, 1.0], [2.0, 2.0]]))
    print(f"map: {png}")
    if args.holdable:
        _holdable(maps, [geoms[name] for name in names], names, out, args.z)
    return 0


def _holdable(maps: list, geometries: list, names: list[str], out: Path, z: float) -> None:
    """The layer "where each law can hold the platform" of every map: print, CSV and PNG."""
    import csv

    from cdpr_cosim.analysis.closed_loop_modes import STABLE_TOL, holdable, plot_holdable

    for name, geom, ws in zip(names, geometries, maps, strict=True):
        layers = holdable(geom, ws)
        n_feas = int(ws.feasible.sum())
        for law, maxre in layers.items():
            ok = ws.feasible & (maxre <= STABLE_TOL)
            margin = ws.feasible & (maxre < -0.5)
            print(f"{name}, z = {z:g} m, law {law}: linearized closed loop stable at {int(ok.sum())} of {n_feas} "
                  f"feasible points ({100 * ok.sum() / max(n_feas, 1):.1f}%), every mode below -0.5 1/s at "
                  f"{int(margin.sum())} ({100 * margin.sum() / max(n_feas, 1):.1f}%)")
        path = out / f"holdable_{name}_z{z:g}.csv"
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["x", "y", "z", *(f"max_real_{law}" for law in layers)])
            for j, y in enumerate(ws.ys):
                for i, x in enumerate(ws.xs):
                    if ws.feasible[j, i]:
                        w.writerow([f"{x:.6g}", f"{y:.6g}", z, *(f"{m[j, i]:.6g}" for m in layers.values())])
        png = plot_holdable(ws, layers, out / f"holdable_{name}_z{z:g}.png", np.array([[1.0, 1.0], [2.0, 2.0]]))
        print(f"holdable layer: {png}, {path}")


def _laws(choice: str) -> tuple[str, ...]:
    from cdpr_cosim.model.sway_damping import LAWS

    return LAWS if choice == "both" else (choice,)


def _cmd_closed_loop_modes(args: argparse.Namespace) -> int:
    from cdpr_cosim.analysis.closed_loop_modes import closed_loop_modes
    from cdpr_cosim.model.sway_damping import ScheduleError

    geom = _geometry(args, "closed-loop-modes")
    if args.step is not None and not args.step > 0.0:
        raise UserError(f"--step must be > 0, got {args.step}")
    for law in _laws(args.law):
        try:
            m = closed_loop_modes(geom, args.x, args.y, args.z, args.gamma, law, step=args.step)
        except (ValueError, ScheduleError) as exc:
            raise UserError(str(exc)) from None
        print(f"law {law}, set point (x, y, z, gamma) = ({args.x:g}, {args.y:g}, {args.z:g}, {args.gamma:g}), "
              f"geometry {geom.name}: largest real part {m.max_real:+.4g} 1/s "
              f"({'stable' if m.max_real < 0 else 'not asymptotically stable'})")
        print("  continuous closed loop [1/s]: " + ", ".join(f"{w.real:+.4g}{w.imag:+.4g}j" for w in m.eigenvalues))
        if m.sampled_eigenvalues is not None:
            print(f"  sampled, H = {args.step:g} s (log(mu) / H) [1/s]: " +
                  ", ".join(f"{w.real:+.4g}{w.imag:+.4g}j" for w in m.sampled_eigenvalues) +
                  f"; largest real part {m.sampled_eigenvalues.real.max():+.4g}")
    return 0


def _cmd_zero_dynamics(args: argparse.Namespace) -> int:
    from cdpr_cosim.analysis.zero_dynamics import free_sway, zero_dynamics
    from cdpr_cosim.model.equilibrium import EquilibriumError

    geom = _geometry(args, "zero-dynamics")
    try:
        zd = zero_dynamics(geom, args.x, args.y, args.z, args.gamma)
    except EquilibriumError as exc:
        raise UserError(str(exc)) from None
    eq = zd.equilibrium
    print(f"set point (x, y, z, gamma) = ({args.x:g}, {args.y:g}, {args.z:g}, {args.gamma:g}), geometry "
          f"{geom.name}: equilibrium alpha = {math.degrees(eq.pose[3]):.4f} deg, beta = "
          f"{math.degrees(eq.pose[4]):.4f} deg, tensions {', '.join(f'{t:.1f}' for t in eq.tensions)} N; "
          f"decoupling condition number {zd.condition_number:.4g}")
    print("eigenvalues of the zero dynamics (alpha, beta, dalpha, dbeta) [1/s]: " +
          ", ".join(f"{w.real:+.3e}{w.imag:+.6f}j" for w in zd.eigenvalues))
    for m in range(2):
        line = (f"mode {m + 1}: {zd.frequencies_hz[m]:.4f} Hz, damping ratio {zd.damping_ratios[m]:.2e}, "
                f"shape (alpha, beta) = ({zd.mode_shapes[m, 0]:+.3f}, {zd.mode_shapes[m, 1]:+.3f})")
        if not args.no_check:
            fs = free_sway(geom, zd, m, amplitude=math.radians(args.amplitude), duration=args.duration)
            err = 100.0 * (fs.frequency_hz / zd.frequencies_hz[m] - 1.0)
            line += (f"; simulated free sway ({args.amplitude:g} deg, {args.duration:g} s, closed loop): "
                     f"{fs.frequency_hz:.4f} Hz ({err:+.2f}%), amplitude ratio end/start {fs.decay_ratio:.3f}")
        print(line)
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from cdpr_cosim.analysis.interference import analyze_dir

    try:
        analysis, files = analyze_dir(Path(args.results_dir), Path(args.out) if args.out else None,
                                      clearance=args.clearance)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    s = analysis.summary()
    c = analysis.closest
    print(f"max condition number {s['max_condition_number']:.4g}; min tension margin applied "
          f"{s['min_margin_applied_N']:.2f} N, commanded {s['min_margin_commanded_N']:.2f} N; max tilt "
          f"{s['max_tilt_deg']:.2f} deg")
    if c:
        print(f"min cable-cable distance {1000 * c['distance']:.3g} mm: cables {c['cables'][0]} and {c['cables'][1]} "
              f"at t = {c['time']:.3f} s, {c['from_attachment_a']:.3f} m / {c['from_attachment_b']:.3f} m from "
              f"their attachment points; per pair [mm]: " +
              ", ".join(f"{k} {1000 * v:.3g}" for k, v in c["pair_min"].items()))
    for w in analysis.warnings:
        print(f"WARNING: {w}")
    print("files: " + ", ".join(str(f) for f in files))
    return 0


def _cmd_robustness(args: argparse.Namespace) -> int:
    from cdpr_cosim.analysis.robustness import load_study, run_study

    study = load_study(args.study)
    out = Path(args.out) if args.out else Path("results") / study.name
    if args.identify:
        from dataclasses import replace

        from cdpr_cosim.scenario.identify import parse_identify

        if (args.law or study.scenario.law) == "paper":
            raise UserError("--identify: identification is a setting of the sway-damping law; add --law sway-damping "
                            "or --law both")
        identify = parse_identify(True, "--identify")  # what the scenario key identify = true means
        study = replace(study, scenario=replace(study.scenario, identify=identify))
    if args.law is None:
        _, files = run_study(study, out)
        print((out / "robustness.md").read_text())
    elif args.law != "both":
        _, files = run_study(study, out, law=args.law)
        print((out / "robustness.md").read_text())
    else:
        from cdpr_cosim.analysis.robustness import compare_laws

        files = compare_laws(study, out)
        print((out / "robustness_laws.md").read_text())
    print("files: " + ", ".join(str(f) for f in files))
    return 0


def _cmd_sway(args: argparse.Namespace) -> int:
    from cdpr_cosim.analysis.shaping import compare_sway
    from cdpr_cosim.scenario.parse import load_scenario

    scenarios = [load_scenario(p) for p in args.scenarios]
    if args.seed is not None:
        from cdpr_cosim.scenario.parse import with_overrides

        scenarios = [with_overrides(sc, seed=args.seed) for sc in scenarios]
    if args.law is not None:
        import dataclasses

        scenarios = [dataclasses.replace(sc, law=law, name=f"{sc.name} ({law})" if args.law == "both" else sc.name)
                     for sc in scenarios for law in _laws(args.law)]
    out = Path(args.out) if args.out else Path("results") / ("sway_" + "_".join(s.name for s in scenarios))
    _, files = compare_sway(scenarios, out, window=args.window)
    print((out / "sway.md").read_text())
    print("files: " + ", ".join(str(f) for f in files))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register the analysis verbs on the main parser's subcommands."""
    from cdpr_cosim.model.geometry import PRESET_NAMES
    from cdpr_cosim.scenario.bounds import MIN_TIME

    w = sub.add_parser("workspace", help="static equilibrium workspace map at a height z (PNG + CSV)")
    w.add_argument("--preset", action="append", choices=list(PRESET_NAMES),
                   help="geometry preset (give twice to compare; default crossed)")
    w.add_argument("--compare", action="store_true", help="radial and crossed side by side")
    w.add_argument("--robot", metavar="FILE", help="a 4-cable robot file (docs/robots.md) instead of a preset")
    w.add_argument("--z", type=argument(), default=1.25, help="height of the combined CoM [m] (default 1.25)")
    w.add_argument("--gamma", type=angle_argument("deg"), default=0.0,
                   help="yaw [deg; or with a suffix: 0.5rad, 30deg] (default 0)")
    w.add_argument("--spacing", type=argument(positive=True), default=0.125, help="grid spacing [m] (default 0.125)")
    w.add_argument("--stability-spacing", type=argument(low=0.0), default=0.25, metavar="S",
                   help="spacing [m] of the layer 'tilt distance from the hold point to the nearest unstable "
                   "equilibrium' (every k-th grid point, the feasible ones; default 0.25; 0: no layer)")
    w.add_argument("--out", default="results/workspace", help="output directory (default results/workspace)")
    w.add_argument("--holdable", action="store_true",
                   help="add the layer where each control law holds the platform (linearized closed loop stable)")
    w.set_defaults(func=_cmd_workspace)

    z = sub.add_parser("zero-dynamics", help="sway modes (zero dynamics) at a set point, checked by simulation")
    add_set_point_arguments(z)
    z.add_argument("--preset", default="crossed", choices=list(PRESET_NAMES))
    z.add_argument("--robot", metavar="FILE", help="a 4-cable robot file (docs/robots.md) instead of a preset")
    z.add_argument("--no-check", action="store_true", help="skip the simulated free sway")
    z.add_argument("--amplitude", type=argument(positive=True, high=45.0), default=0.05,
                   help="free-sway amplitude [deg] (default 0.05)")
    z.add_argument("--duration", type=argument(positive=True, high=MAX_FREE_SWAY), default=6.0,
                   help=f"free-sway duration [s] (default 6, at most {MAX_FREE_SWAY:g})")
    z.set_defaults(func=_cmd_zero_dynamics)

    law_choices = ["paper", "sway-damping", "both"]
    c = sub.add_parser("closed-loop-modes", help="eigenvalues of the linearized closed loop at a set point, per law")
    add_set_point_arguments(c)
    c.add_argument("--preset", default="crossed", choices=list(PRESET_NAMES))
    c.add_argument("--robot", metavar="FILE", help="a 4-cable robot file (docs/robots.md) instead of a preset")
    c.add_argument("--law", default="both", choices=law_choices, help="control law (default both)")
    c.add_argument("--step", type=argument(positive=True, low=MIN_TIME, high=1e6),
                   help="also the sampled loop with this exchange step [s] (zero-order hold)")
    c.set_defaults(func=_cmd_closed_loop_modes)

    a = sub.add_parser("analyze", help="condition number, tension margins and cable interference of a run")
    a.add_argument("results_dir", help="a run's output directory (results.csv + run.json)")
    a.add_argument("--out", help="output directory (default RESULTS_DIR)")
    a.add_argument("--clearance", type=argument(positive=True, high=10.0), default=0.01,
                   help="warn below this cable-cable distance [m]")
    a.set_defaults(func=_cmd_analyze)

    r = sub.add_parser("robustness", help="run a robustness study (controller model != plant)")
    r.add_argument("study", help="study TOML (see scenarios/robustness.toml)")
    r.add_argument("--out", help="output directory (default results/<study name>)")
    r.add_argument("--law", choices=law_choices,
                   help="control law of every case (default: the base scenario's); both: a side-by-side table")
    r.add_argument("--identify", action="store_true",
                   help="the sway-damping law identifies its model on line (fits at 2, 4, 6, 8 s; "
                        "docs/sway_damping.md)")
    r.set_defaults(func=_cmd_robustness)

    s = sub.add_parser("sway", help="compare the residual sway of scenarios (e.g. with and without shaping)")
    s.add_argument("scenarios", nargs="+", help="scenario TOML files")
    s.add_argument("--out", help="output directory (default results/sway_<names>)")
    s.add_argument("--window", type=argument(positive=True, high=1e6), default=1.0,
                   help="comparison window after the moves [s] (default 1)")
    s.add_argument("--law", choices=law_choices,
                   help="run every scenario with this control law (both: once with each, side by side)")
    s.add_argument("--seed", type=argument(int, nonneg=True),
                   help="noise seed of every scenario (default: each scenario's)")
    s.set_defaults(func=_cmd_sway)
