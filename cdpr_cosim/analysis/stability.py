"""The ``stability`` and ``equilibria`` verbs of the ``cdpr-cosim`` command line (registered by :func:`add_parsers`):

    cdpr-cosim stability SCENARIO [--step H ...] [--algorithm gauss-seidel|jacobi ...] [--at hold|TIME]
                         [--method exact|identify] [--experiment master|reference] [--out DIR]
                         [--along-path [--points N] [--max-step H]] [--delay-margin [--max-delay D]]
    cdpr-cosim equilibria X Y Z [GAMMA] [--preset NAME | --robot FILE] [--out DIR]

``stability`` writes ``DIR/stability.json`` (default DIR results/stability_<scenario>): one entry per step
and coupling order (both orders unless --algorithm is given; the scenario's step unless --step is) with
``spectral_radius``, ``growth_per_second`` and ``modes`` (:mod:`cdpr_cosim.analysis.exact`, or
:mod:`cdpr_cosim.analysis.identify` on impulse responses of the scenario's FMUs run by the master, by default,
or of the NumPy reference loop with ``--experiment reference``), and prints a table; with ``--along-path``
and/or ``--delay-margin`` ``DIR/stability_along_path.json`` and ``.png`` (:mod:`cdpr_cosim.analysis.along_path`).
For a robot with elastic cables, winches and drives the whole loop of its FMUs is identified
(:mod:`cdpr_cosim.analysis.winch_loop`, ``--method identify`` only) and stability.json gains ``cable_modes``.
``equilibria`` prints every static equilibrium at the set point (:mod:`cdpr_cosim.analysis.equilibria`) and, with --out,
writes ``DIR/equilibria.json``. Bad input (a non-positive step, a time outside the run, no fixed point
there, a non-finite set point) raises :class:`cdpr_cosim.errors.UserError`: one line, exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from typing import Any

from cdpr_cosim.errors import UserError

__all__ = ["add_parsers", "equilibria_main", "stability_main"]


def _finite(obj: Any) -> Any:
    """``obj`` with non-finite floats replaced by None (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def _write_json(path: Path, data: dict) -> Path:
    """``data`` as ``path`` (in the ``--out`` directory, checked and created as every verb's), atomically."""
    from cdpr_cosim.runs.output_dir import prepare_directory

    path = prepare_directory(path.parent) / path.name
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(json.dumps(_finite(data), indent=2) + "\n")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"--out {path.parent}: cannot write {path.name} ({exc.strerror or exc})") from None
    return path


def _parse_at(text: str) -> float | None:
    if text == "hold":
        return None
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"--at: expected 'hold' or a time in seconds, got {text!r}") from None
    if not math.isfinite(value):
        raise UserError(f"--at: the time must be finite, got {text!r}")
    return value


def _dominant(modes: list[dict]) -> str:
    if not modes:
        return "-"
    m = modes[0]
    f = m.get("frequency_hz")
    kind = m.get("kind") or "mode"
    if kind == "output":
        kind = f"output {m.get('output')}"
    return f"{kind}, {f:.4g} Hz" if f is not None else kind


def unmodelled_coupling(sc: Any) -> str:
    """What of the scenario's coupling the linearized loop leaves out, in words ("" when nothing): component
    steps of their own (multi-rate) and input extrapolation."""
    parts = []
    rates = {name: step for name, step in sc.component_steps.items() if step != sc.step}
    if rates:
        parts.append("[run] component_steps (" + ", ".join(f"{n} {h:g} s" for n, h in rates.items()) + ")")
    extrapolated = {to: e for to, e in sc.connection_extrapolation.items() if e != "hold"}
    if sc.extrapolation != "hold":
        parts.append(f"[run] extrapolation = \"{sc.extrapolation}\"")
    if extrapolated:
        parts.append("extrapolated connections (" + ", ".join(f"{to} {e}" for to, e in extrapolated.items()) + ")")
    return " and ".join(parts)


def stability_main(args: argparse.Namespace) -> int:
    """``cdpr-cosim stability``: args.scenario, args.step (list or None), args.algorithm (list or None),
    args.at ('hold' or a time [s]), args.method ('exact' or 'identify'), args.experiment ('master' or
    'reference', for identify), args.out (dir or None)."""
    from cdpr_cosim.analysis import exact, identify
    from cdpr_cosim.scenario.parse import load_scenario

    sc = load_scenario(args.scenario)
    along = getattr(args, "along_path", False) or getattr(args, "delay_margin", False)
    winch = sc.robot is not None and sc.robot.elastic
    if winch:
        if along:
            raise UserError(f"{args.scenario}: --along-path / --delay-margin use the exact linearization of the rigid "
                            "loop; the winch loop (elastic cables, winches, drives) is identified at one point")
        from cdpr_cosim.analysis.winch_loop import check_supported

        try:
            check_supported(sc, args.method if args.method is not None else "identify", args.experiment)
        except exact.StabilityError as exc:
            raise UserError(f"{args.scenario}: {exc}") from None
        args.method = "identify"
    elif sc.instances:
        raise UserError(f"{args.scenario}: stability linearizes the paper's loop of a rigid plant, trajectory and "
                        "controller; this scenario has further instances ([[instance]] entries), which it does not "
                        "model")
    if args.method is None:
        args.method = "exact"
    unmodelled = unmodelled_coupling(sc)
    if unmodelled:
        raise UserError(f"{args.scenario}: stability linearizes the single-rate loop with held inputs; this "
                        f"scenario has {unmodelled}, which it does not model (run the scenario, or a step-size "
                        "sweep of it, to see what they do)")
    steps = list(args.step) if args.step else [sc.step]
    algorithms = list(dict.fromkeys(args.algorithm)) if args.algorithm else list(exact.ALGORITHMS)
    at = _parse_at(args.at)
    from cdpr_cosim.scenario.parse import MAX_SUBSTEPS_PER_STEP

    for step in steps:  # the scenario's own bound on the plant's RK4 steps per exchange step
        if step / sc.integrator_step > MAX_SUBSTEPS_PER_STEP:
            raise UserError(f"{args.scenario}: --step {step:g} s: more than {MAX_SUBSTEPS_PER_STEP} RK4 steps of "
                            f"plant.integrator_step = {sc.integrator_step:g} s per exchange step")
    design_step = getattr(args, "design_step", None)
    if design_step is not None and args.method != "exact":
        raise UserError(f"{args.scenario}: --design-step is for the exact linearization (--method identify runs "
                        "the FMUs, whose design follows their step)")
    if design_step is not None and not (sc.law == "sway-damping" and sc.design == "sampled"):
        raise UserError(f"{args.scenario}: --design-step is a setting of the sampled design ([controller] design = "
                        "\"sampled\")")
    if along:
        return _along_path_main(args, sc, steps, algorithms)
    try:
        for step in steps:
            exact.check_step(sc, step)
        results = []
        for step in steps:
            for alg in algorithms:
                if args.method == "exact":
                    entry = exact.analyze(sc, step, alg, at, design_step=design_step).to_dict()
                elif winch:
                    from cdpr_cosim.analysis import winch_loop

                    entry = winch_loop.analyze(sc, step, alg, at).to_dict()
                    entry.update(algorithm=alg, at="hold" if at is None else at)
                else:
                    entry = identify.analyze(sc, step, alg, at, experiment=args.experiment).to_dict()
                    entry.update(algorithm=alg, at="hold" if at is None else at)
                results.append(entry)
    except exact.StabilityError as exc:
        raise UserError(f"{args.scenario}: {exc}") from None
    out = Path(args.out) if args.out else Path("results") / f"stability_{sc.name}"
    method = args.method if args.method == "exact" else f"identify ({args.experiment} experiment)"
    extra = {}
    if winch:
        from cdpr_cosim.analysis.winch_loop import cable_modes

        try:
            modes = cable_modes(sc, exact.hold_reference(sc) if at is None else exact.operating_point(
                sc, steps[0], algorithms[0], at)[0].pos)
        except ValueError as exc:  # StabilityError, EquilibriumError
            raise UserError(f"{args.scenario}: the cable modes: {exc}") from None
        extra["cable_modes"] = modes.to_dict()
        method += ", the winch loop: impulses into winch<i>.tension"
    path = _write_json(out / "stability.json", {"scenario": sc.name, "source": str(sc.source), "method": args.method,
                                                **({"experiment": args.experiment} if args.method == "identify"
                                                   else {}),
                                                "at": "hold" if at is None else at, "results": results, **extra})
    where = "the hold point" if at is None else f"t = {at:g} s"
    if sc.law == "sway-damping" and sc.design == "sampled":
        method += (f", sampled design for {design_step * 1e3:g} ms" if design_step is not None else
                   ", sampled design for each step")
    print(f"scenario {sc.name}: linearized loop at {where}, method {method}")
    print(f"{'step [ms]':>10} {'coupling':>13} {'spectral radius':>17} {'growth/s':>10} {'error':>9}  dominant mode")
    for r in results:
        err = r.get("error", {}).get("growth_per_second")
        err_text = f"{err:.1e}" if err is not None else "-"
        print(f"{r['step'] * 1e3:>10.6g} {r['algorithm']:>13} {r['spectral_radius']:>17.10f} "
              f"{r['growth_per_second']:>10.6g} {err_text:>9}  {_dominant(r['modes'])}")
    if winch:
        _print_cable_modes(extra["cable_modes"])
    print(f"results in {path}")
    return 0


def _print_cable_modes(m: dict) -> None:
    """The winch loop's cable modes (:func:`cdpr_cosim.analysis.winch_loop.cable_modes`) as lines."""
    ms = ", ".join(f"{1e3 * v:.3g}" for v in m["one_cable_boundary_s"]["gauss-seidel"])
    mj = ", ".join(f"{1e3 * v:.3g}" for v in m["one_cable_boundary_s"]["jacobi"])
    print(f"platform on its cables (drums locked): modes {', '.join(f'{f:.3g}' for f in m['platform_modes_hz'])} Hz; "
          f"the axial (stiffness) modes from {m['first_axial_mode_hz']:.4g} Hz (the first axial cable mode) to "
          f"{m['platform_modes_hz'][-1]:.4g} Hz (the stiffest cable's)")
    print(f"each drum on its cable (platform held): {', '.join(f'{f:.4g}' for f in m['drum_mode_hz'])} Hz "
          f"(EA / l0 = {', '.join(f'{k:.3g}' for k in m['stiffness_EA_over_l0_N_per_m'])} N/m)")
    print(f"one cable's exchange map (cdpr_cosim.model.drive.coupled_loop, chord held): first unstable step "
          f"{ms} ms (Gauss-Seidel), {mj} ms (Jacobi)")


def _along_path_main(args: argparse.Namespace, sc: Any, steps: list[float], algorithms: list[str]) -> int:
    """``stability --along-path`` / ``--delay-margin``: DIR/stability_along_path.json and
    DIR/stability_along_path.png (:mod:`cdpr_cosim.analysis.along_path`), and a table."""
    from cdpr_cosim.analysis.along_path import along_path, plot_along_path
    from cdpr_cosim.analysis.exact import StabilityError

    if len(steps) != 1:
        raise UserError(f"{args.scenario}: --along-path takes one --step (the step analyzed), got {len(steps)}")
    if args.at != "hold":
        raise UserError(f"{args.scenario}: --along-path analyzes every point of the path; --at {args.at} is for "
                        "one point")
    if args.method != "exact":
        raise UserError(f"{args.scenario}: --along-path uses the exact linearization, not --method {args.method}")
    if sc.robot is not None and sc.robot.ncables != 4:
        raise UserError(f"{args.scenario}: --along-path linearizes the paper's 4-cable loop; this robot has "
                        f"{sc.robot.ncables} cables")
    try:
        res = along_path(sc, args.points, steps[0], algorithms, max_step=args.max_step,
                         delay_margin=args.delay_margin, max_delay=args.max_delay, boundary=args.along_path,
                         design_step=getattr(args, "design_step", None))
    except StabilityError as exc:
        raise UserError(f"{args.scenario}: {exc}") from None
    out = Path(args.out) if args.out else Path("results") / f"stability_{sc.name}"
    path = _write_json(out / "stability_along_path.json", {"source": str(sc.source), **res.to_dict()})
    figure = plot_along_path(res, out / "stability_along_path.png") if args.along_path or args.delay_margin else None
    design = f", design {res.design}" if res.design != "-" else ""
    print(f"scenario {sc.name}: the linearized loop at {len(res.points)} points of the path (law {sc.law}{design}), "
          f"step {res.step * 1e3:g} ms")
    head = f"{'t [s]':>7} {'position':>24}"
    for alg in algorithms:
        head += f" | {alg + ' growth/s':>21}"
        if args.along_path:
            head += f" {'boundary [ms]':>15}"
        if args.delay_margin:
            head += f" {'delay [steps]':>13}"
    print(head)
    for p in res.points:
        line = f"{p['time']:>7.3f} {'(' + ', '.join(f'{v:.3f}' for v in p['position'][:3]) + ')':>24}"
        for alg in algorithms:
            r = p[alg]
            if "error" in r:
                line += f" | error: {r['error']}"
                continue
            line += f" | {r['growth_per_second']:>21.6g}"
            if args.along_path:
                b = r["boundary"]
                text = (f"> {res.max_step * 1e3:g}" if b["stable_to_max"] else
                        f"{b['largest_stable_step'] * 1e3:.4g}" if b["largest_stable_step"] is not None else
                        f"unstable at {b['smallest_unstable_step'] * 1e3:g}")
                if b.get("smallest_stable_step") is not None:
                    text = f"{b['smallest_stable_step'] * 1e3:.4g}..{text}"
                line += f" {text:>15}"
            if args.delay_margin:
                line += f" {r['delay_margin_steps']:>13d}"
        print(line)
    for alg in algorithms:
        w = res.worst[alg]
        if "error" in w:
            print(f"worst over the path, {alg}: {w['error']}")
            continue
        text = f"worst over the path, {alg}: growth {w['growth_per_second']:.6g}/s at t = {w['growth_time']:g} s"
        if args.along_path:
            text += (f"; every point stable to {res.max_step * 1e3:g} ms" if w["stable_to_max"] else
                     f"; boundary {w['boundary_step'] * 1e3:.4g} ms at t = {w['boundary_time']:g} s")
            if "lower_boundary_step" in w:
                text += (f", stable only from {w['lower_boundary_step'] * 1e3:.4g} ms (at t = "
                         f"{w['lower_boundary_time']:g} s)")
        if args.delay_margin:
            text += f"; delay margin {w['delay_margin_steps']} steps at t = {w['delay_margin_time']:g} s"
        print(text)
    print(f"results in {path}" + (f", figure {figure}" if figure else ""))
    return 0


def equilibria_main(args: argparse.Namespace) -> int:
    """``cdpr-cosim equilibria``: args.x, args.y, args.z [m], args.gamma [rad], args.preset, args.out."""
    from cdpr_cosim.analysis.equilibria import equilibria
    from cdpr_cosim.model.geometry import preset
    from cdpr_cosim.scenario.robot import four_cable_geometry

    geom = four_cable_geometry(args.robot, "equilibria") if args.robot else preset(args.preset)
    values = (args.x, args.y, args.z, args.gamma)
    if not all(math.isfinite(v) for v in values):
        raise UserError(f"equilibria: the set point must be finite, got {values}")
    res = equilibria(geom, *values)
    print(f"set point (x, y, z, gamma) = ({args.x:g}, {args.y:g}, {args.z:g}, {args.gamma:g}), geometry {geom.name}: "
          f"{len(res.points)} static equilibria")
    print(f"{'#':>2} {'alpha [deg]':>12} {'beta [deg]':>11}  {'tensions [N]':<30} {'feasible':>8}  "
          f"{'zero dynamics':<16} eigenvalues [1/s]")
    for i, q in enumerate(res.points):
        if all(map(math.isfinite, q.eigenvalues.real)):
            scale = max(abs(w) for w in q.eigenvalues)
            eig = ", ".join(f"{(w.real if abs(w.real) > 1e-9 * scale else 0.0):+.3g}{w.imag:+.4g}j"
                            for w in q.eigenvalues)
        else:
            eig = "-"
        mark = " (hold point)" if i == res.hold else ""
        print(f"{i:>2} {math.degrees(q.alpha):>12.4f} {math.degrees(q.beta):>11.4f}  "
              f"{', '.join(f'{t:.1f}' for t in q.tensions):<30} {('yes' if q.feasible else 'no'):>8}  "
              f"{q.stability:<16} {eig}{mark}")
    if res.hold is None:
        print("no feasible equilibrium: no hold point")
    elif res.nearest_unstable is None:
        print("no unstable equilibrium found")
    else:
        q = res.points[res.nearest_unstable]
        print(f"nearest unstable equilibrium to the hold point: #{res.nearest_unstable} ({q.stability}, "
              f"{'feasible' if q.feasible else 'infeasible'}), {res.distance_deg:.4f} deg of tilt away")
    if args.out:
        print(f"results in {_write_json(Path(args.out) / 'equilibria.json', res.to_dict())}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``stability`` and ``equilibria`` on the main parser's subcommands."""
    from cdpr_cosim.analysis.identify import EXPERIMENTS
    from cdpr_cosim.cosim.algorithm import ALGORITHMS
    from cdpr_cosim.model.geometry import PRESET_NAMES
    from cdpr_cosim.scenario.bounds import MIN_TIME
    from cdpr_cosim.scenario.validation import add_set_point_arguments, argument

    s = sub.add_parser("stability", help="exact linearized stability (modes, growth per second) of the co-simulated "
                       "loop at exchange step H")
    s.add_argument("scenario", help="scenario TOML file")
    s.add_argument("--step", type=argument(positive=True, low=MIN_TIME, high=1e6), nargs="+", metavar="H",
                   help="exchange step(s) [s] (default the scenario's)")
    s.add_argument("--algorithm", action="append", choices=list(ALGORITHMS),
                   help="coupling order (repeatable; default both)")
    s.add_argument("--at", default="hold", metavar="hold|TIME",
                   help="linearize at the hold point at the end of the path (default) or at the fixed point near "
                   "the loop's state at TIME [s]")
    s.add_argument("--method", choices=["exact", "identify"], default=None,
                   help="exact: Jacobian of the exchange-step map (default); identify: ERA on impulse responses "
                   "(the only method, and the default, for a winch loop: elastic cables, winches, drives)")
    s.add_argument("--experiment", choices=list(EXPERIMENTS), default="master",
                   help="with --method identify: impulses into the connections of the scenario's FMUs run by the "
                   "co-simulation master (default), or into the NumPy reference loop")
    s.add_argument("--along-path", action="store_true",
                   help="the frozen-time linearization at --points points of the reference path: growth per second "
                   "at the step and the stability boundary at each, the worst over the path, a figure")
    s.add_argument("--points", type=int, default=21, metavar="N", help="points of the path (default 21)")
    s.add_argument("--max-step", type=argument(positive=True, low=MIN_TIME, high=10.0), default=0.1, metavar="H",
                   help="with --along-path: the largest step [s] the boundary search tries (default 0.1)")
    s.add_argument("--delay-margin", action="store_true",
                   help="at the points of the path: the largest measurement delay (whole exchange steps) the loop "
                   "tolerates")
    s.add_argument("--max-delay", type=int, default=200, metavar="D",
                   help="with --delay-margin: the largest delay tried [steps] (default 200)")
    s.add_argument("--design-step", type=argument(positive=True, low=MIN_TIME, high=10.0), metavar="H",
                   help="a sampled design made for this step [s] whatever the step analyzed (default: for each "
                   "step analyzed, as a run at that step designs it)")
    s.add_argument("--out", help="output directory (default results/stability_<scenario name>)")
    s.set_defaults(func=stability_main)

    e = sub.add_parser("equilibria", help="every static equilibrium at a set point, with the stability of the zero "
                       "dynamics there")
    add_set_point_arguments(e)
    e.add_argument("--preset", default="crossed", choices=list(PRESET_NAMES))
    e.add_argument("--robot", metavar="FILE", help="a 4-cable robot file (docs/robots.md) instead of a preset")
    e.add_argument("--out", help="also write DIR/equilibria.json")
    e.set_defaults(func=equilibria_main)
