"""The ``catenary`` verb of the ``cdpr-cosim`` command line (registered by :func:`add_parsers`):

    cdpr-cosim catenary --span DX DZ --rest-length L0 --stiffness EA --linear-density RHO [--gravity G] [--json]

The static elastic catenary of one cable (:func:`cdpr_cosim.model.catenary.solve_catenary`, docs/catenary.md):
H, the vertical forces and the tensions at both ends, the stretched length and the sag, with units; ``--json``
prints them as one JSON object. Bad input or no solution: one line naming the option, exit status 2.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

from cdpr_cosim.errors import UserError
from cdpr_cosim.scenario.validation import argument

#: the option of each parameter of solve_catenary, for its errors
OPTIONS = {"span": "--span", "height": "--span", "rest_length": "--rest-length", "stiffness": "--stiffness",
           "linear_density": "--linear-density", "gravity": "--gravity"}
#: the printed fields: (name, label, unit)
FIELDS = (("H", "horizontal force H", "N"), ("V_lower", "vertical force at the lower end V_lower", "N"),
          ("V_upper", "vertical force at the upper end V_upper", "N"), ("T_lower", "tension at the lower end", "N"),
          ("T_upper", "tension at the upper end", "N"), ("stretched_length", "stretched length", "m"),
          ("sag", "sag (largest vertical distance below the chord)", "m"),
          ("sag_x", "horizontal distance of the sag from the lower end", "m"))


def _cmd_catenary(args: argparse.Namespace) -> int:
    from cdpr_cosim.model.catenary import CatenaryError, solve_catenary

    span, height = args.span
    if span < 0.0:
        raise UserError(f"--span: the horizontal span DX must be >= 0 m, got {span:g}")
    try:
        result = solve_catenary(span, height, args.rest_length, args.stiffness, args.linear_density, args.gravity)
    except CatenaryError as exc:
        option = OPTIONS.get(exc.parameter)
        message = str(exc).removeprefix(f"{exc.parameter}: ")
        raise UserError(f"{option}: {message}" if option else f"catenary: no solution: {message}") from None
    values = asdict(result)
    if args.json:
        print(json.dumps({"span": span, "height": height, "rest_length": args.rest_length,
                          "stiffness": args.stiffness, "linear_density": args.linear_density,
                          "gravity": args.gravity, **values}))
        return 0
    print(f"catenary: DX = {span:g} m, DZ = {height:g} m, L0 = {args.rest_length:g} m, EA = {args.stiffness:g} N, "
          f"rho = {args.linear_density:g} kg/m, g = {args.gravity:g} m/s^2 ({result.iterations} Newton iterations)")
    width = max(len(label) for _, label, _ in FIELDS)
    for name, label, unit in FIELDS:
        if name == "sag" and span == 0.0:  # a vertical chord: the depth of the lowest point (docs/catenary.md)
            label = "sag (depth of the lowest point below the lower end)"
        print(f"  {label:<{width}}  {values[name]:.10g} {unit}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``catenary`` on the command line's sub-parsers."""
    p = sub.add_parser("catenary", help="static elastic catenary of one cable (Irvine): forces, stretch, sag")
    p.add_argument("--span", nargs=2, type=argument(), required=True, metavar=("DX", "DZ"),
                   help="horizontal span DX >= 0 [m] and height DZ of the upper end above the lower [m]")
    p.add_argument("--rest-length", type=argument(positive=True), required=True, metavar="L0",
                   help="unstretched length [m]")
    p.add_argument("--stiffness", type=argument(positive=True), required=True, metavar="EA",
                   help="axial stiffness EA [N]")
    p.add_argument("--linear-density", type=argument(nonneg=True), required=True, metavar="RHO",
                   help="mass per unit unstretched length [kg/m]")
    p.add_argument("--gravity", type=argument(nonneg=True), default=9.81, metavar="G",
                   help="gravitational acceleration [m/s^2] (default 9.81)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_catenary)
