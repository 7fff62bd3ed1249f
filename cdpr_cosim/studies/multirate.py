"""Multi-rate against single rate: the controller sampled at m H while the plant and the trajectory exchange at
H, against the single-rate runs at H and at m H, both couplings; prints a Markdown table.

    cdpr-cosim multirate [SCENARIO] [--steps 2,5,10] [--engine auto] [--out DIR]
    (or python -m cdpr_cosim.studies.multirate with the same arguments)

The scenario (default ``scenarios/paper_nominal.toml``) gives the base step H (its ``[run] step``); the
controller steps are in milliseconds. Every row is one run of :func:`cdpr_cosim.runs.run.simulate`.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from cdpr_cosim.errors import UserError, run_command

if TYPE_CHECKING:
    from cdpr_cosim.scenario.schema import Scenario

#: the columns of the table: (summary key, header, scale)
COLUMNS = (("max_tracking_error_m", "max tracking error [mm]", 1e3),
           ("rms_tracking_error_m", "rms tracking error [mm]", 1e3),
           ("residual_sway_deg", "residual sway [deg]", 1.0),
           ("max_tilt_deg", "max tilt [deg]", 1.0))


def multirate_rows(sc: Scenario, controller_steps_ms: list[float], algorithms: tuple[str, ...] = ("gauss-seidel",
                   "jacobi")) -> list[dict]:
    """One row per (coupling, controller step, kind): ``kind`` "multi-rate" (controller at that step, the rest
    at the scenario's step) or "single-rate" (everything at that step); the base single-rate run first. A
    SIGTERM or Ctrl-C ends the whole study (KeyboardInterrupt), not only the run it arrives in."""
    from cdpr_cosim.runs.metrics import summarize
    from cdpr_cosim.runs.run import StopFlag, simulate_series
    from cdpr_cosim.scenario.parse import with_overrides

    cases = []
    for algorithm in algorithms:
        base = with_overrides(sc, algorithm=algorithm)
        cases.append((algorithm, "single-rate", base.step, base))
        for ms in controller_steps_ms:
            h = ms * 1e-3
            multi = replace(base, component_steps={"controller": h})
            multi = with_overrides(multi)  # the same checks as a file (whole multiples)
            cases += [(algorithm, "multi-rate", h, multi), (algorithm, "single-rate", h, with_overrides(base, step=h))]
    rows = []
    with StopFlag() as flag:  # one for all the runs
        series = zip(cases, simulate_series([c[3] for c in cases], flag), strict=False)  # stops with the runs
        for (algorithm, kind, h, case), results in series:
            summary = summarize(results, case)
            rows.append({"algorithm": algorithm, "controller_step_ms": h * 1e3, "plant_step_ms": case.step * 1e3,
                         "kind": kind, "status": results.status,
                         **{key: summary.get(key, float("nan")) for key, _, _ in COLUMNS}})
    if len(rows) < len(cases):
        raise KeyboardInterrupt(f"({flag.signal_name}) in run {len(rows) + 1} of {len(cases)}; nothing written")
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


MAX_CONTROLLER_STEPS = 20


def _steps_ms(text: str) -> list[float]:
    """``--steps``: comma-separated controller steps [ms], each finite and > 0, at most 20 of them."""
    from cdpr_cosim.scenario.validation import argument

    items = text.split(",")
    if len(items) > MAX_CONTROLLER_STEPS:
        raise argparse.ArgumentTypeError(f"at most {MAX_CONTROLLER_STEPS} steps, got {len(items)}")
    step = argument(positive=True)
    return [step(item) for item in items]


def _cmd_multirate(args: argparse.Namespace) -> int:
    from cdpr_cosim.runs.output_dir import prepare_directory
    from cdpr_cosim.scenario.parse import load_scenario, with_overrides

    sc = with_overrides(load_scenario(args.scenario), engine=args.engine)
    out = prepare_directory(Path(args.out)) if args.out else None
    table = markdown(multirate_rows(sc, args.steps))
    print(table)
    if out is not None:
        (out / "multirate.md").write_text(f"# Multi-rate against single rate: {sc.name}\n\n{table}\n")
        print(f"results in {out}/ (multirate.md)")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``multirate`` on the command line's subparsers."""
    m = sub.add_parser("multirate", help="the controller sampled at m H, the plant at H, against single-rate runs")
    _arguments(m)


def _arguments(m: argparse.ArgumentParser) -> None:
    m.add_argument("scenario", nargs="?", default=str(Path(__file__).resolve().parents[2] / "scenarios" /
                                                       "paper_nominal.toml"),
                   help="scenario TOML (default scenarios/paper_nominal.toml); its [run] step is the plant's")
    m.add_argument("--steps", type=_steps_ms, default=[2.0, 5.0, 10.0], metavar="MS,MS,...",
                   help="controller steps [ms], whole multiples of the scenario's step (default 2,5,10)")
    m.add_argument("--engine", default=None, choices=("auto", "native", "python"), help="engine override")
    m.add_argument("--out", help="also write multirate.md into this directory")
    m.set_defaults(func=_cmd_multirate)


def main(argv: list[str] | None = None) -> int:
    """``python -m cdpr_cosim.studies.multirate``: the ``cdpr-cosim multirate`` verb's arguments and output."""
    parser = argparse.ArgumentParser(prog="python -m cdpr_cosim.studies.multirate", description=__doc__.split("\n")[0])
    _arguments(parser)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UserError as exc:
        print(f"multirate: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python -m cdpr_cosim.studies.multirate"))
