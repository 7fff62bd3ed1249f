"""Multi-rate against single rate: the controller sampled at m H while the plant and the trajectory exchange at
H, against the single-rate runs at H and at m H, both couplings; prints a Markdown table.

    python -m cdpr_cosim.studies.multirate [SCENARIO] [--steps 2,5,10] [--engine auto]

The scenario (default ``scenarios/paper_nominal.toml``) gives the base step H (its ``[run] step``); the
controller steps are in milliseconds. Every row is one run of :func:`cdpr_cosim.run.simulate`.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from cdpr_cosim.errors import UserError
from cdpr_cosim.metrics import summarize
from cdpr_cosim.run import simulate
from cdpr_cosim.scenario import Scenario, load_scenario, with_overrides

#: the columns of the table: (summary key, header, scale)
COLUMNS = (("max_tracking_error_m", "max tracking error [mm]", 1e3),
           ("rms_tracking_error_m", "rms tracking error [mm]", 1e3),
           ("residual_sway_deg", "residual sway [deg]", 1.0),
           ("max_tilt_deg", "max tilt [deg]", 1.0))


def multirate_rows(sc: Scenario, controller_steps_ms: list[float], algorithms: tuple[str, ...] = ("gauss-seidel",
                   "jacobi")) -> list[dict]:
    """One row per (coupling, controller step, kind): ``kind`` "multi-rate" (controller at that step, the rest
    at the scenario's step) or "single-rate" (everything at that step); the base single-rate run first."""
    rows = []
    for algorithm in algorithms:
        base = with_overrides(sc, algorithm=algorithm)
        cases = [("single-rate", base.step, base)]
        for ms in controller_steps_ms:
            h = ms * 1e-3
            multi = replace(base, component_steps={"controller": h})
            multi = with_overrides(multi)  # the same checks as a file (whole multiples)
            cases += [("multi-rate", h, multi), ("single-rate", h, with_overrides(base, step=h))]
        for kind, h, case in cases:
            results = simulate(case)
            summary = summarize(results, case)
            rows.append({"algorithm": algorithm, "controller_step_ms": h * 1e3, "plant_step_ms": case.step * 1e3,
                         "kind": kind, "status": results.status,
                         **{key: summary.get(key, float("nan")) for key, _, _ in COLUMNS}})
    return rows


def markdown(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    head = ["coupling", "controller step [ms]", "plant step [ms]", "status"] + [h for _, h, _ in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["algorithm"], f"{r['controller_step_ms']:g}", f"{r['plant_step_ms']:g}", r["status"]]
        for key, _, scale in COLUMNS:
            value = r[key]
            cells.append(f"{value * scale:.4g}" if isinstance(value, float) else str(value))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cdpr_cosim.studies.multirate", description=__doc__.split("\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(Path(__file__).resolve().parents[2] / "scenarios" /
                                                            "paper_nominal.toml"))
    parser.add_argument("--steps", default="2,5,10", help="controller steps [ms], comma-separated")
    parser.add_argument("--engine", default=None, help="engine override")
    args = parser.parse_args(argv)
    try:
        steps = [float(s) for s in args.steps.split(",")]
        sc = with_overrides(load_scenario(args.scenario), engine=args.engine)
        print(markdown(multirate_rows(sc, steps)))
    except (UserError, ValueError) as exc:
        print(f"multirate: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
