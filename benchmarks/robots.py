"""The master's cost per exchange step for any robot, side by side with its FMUs' own work.

    python benchmarks/robots.py [SCENARIO ...] [--repeats N] [--stop-time T] [--out FILE.json]

For each scenario (default: the paper's nominal move and the library robots' scenarios
``scenarios/robot_*.toml``), in fresh subprocesses and interleaved (A B C ... A B C ...) like
``benchmarks/run.py``: our master's ``run()`` (native engine, every step recorded) and the floor of the same
system (each FMU's doStep and one GetReal of one output per step from the C plan loop, nothing exchanged or
recorded: ``benchmarks/plans.py``). Prints microseconds per exchange step (medians) and the ratio
ours / floor, the figure the performance target is about, for every robot: the n-cable plant and controller cost
more per step than the paper's, and the master's share should not grow with them.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import harness  # noqa: E402
from cdpr_cosim.errors import run_command  # noqa: E402

DEFAULT_SCENARIOS = [ROOT / "scenarios" / "paper_nominal.toml", *sorted((ROOT / "scenarios").glob("robot_*.toml"))]


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module's docstring); 0 on success, 2 for a bad argument."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenarios", nargs="*", type=Path, help="scenario files (default: nominal + robot_*.toml)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats of every case (default 3)")
    parser.add_argument("--stop-time", type=float, default=5.0, help="simulated seconds per case (default 5)")
    parser.add_argument("--out", type=Path, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not 0.0 < args.stop_time <= 100.0:
        parser.error("--repeats must be >= 1 and --stop-time in (0, 100] s")
    files = [p.resolve() for p in (args.scenarios or DEFAULT_SCENARIOS)]
    for path in files:
        if not path.is_file():
            parser.error(f"{path}: no such scenario file")
    labels = {}
    for path in files:
        base = {"scenario_file": str(path), "stop_time": args.stop_time, "engine": "native"}
        labels[f"ours:{path.stem}"] = ("ours", base, f"our master on {path.name}")
        labels[f"floor:{path.stem}"] = ("floor_c", {**base, "ops": "fmu_work"}, f"FMUs' own work, {path.name}")
    print(f"benchmark of {len(files)} scenarios, {args.stop_time:g} s each, {args.repeats} repeat(s), interleaved",
          flush=True)
    raw, _, _ = harness.measure_interleaved(labels, {}, args.repeats, quick=True)
    rows = []
    for path in files:
        ours = statistics.median(r["wall_s"] / r["n_steps"] for r in raw[f"ours:{path.stem}"]) * 1e6
        floor = statistics.median(r["wall_s"] / r["n_steps"] for r in raw[f"floor:{path.stem}"]) * 1e6
        rows.append({"scenario": path.name, "ours_us_per_step": ours, "floor_us_per_step": floor,
                     "ratio_ours_vs_floor": ours / floor})
    print(f"\n{'scenario':32s} {'ours [us/step]':>15s} {'FMU work [us/step]':>19s} {'ratio':>7s}")
    for r in rows:
        print(f"{r['scenario']:32s} {r['ours_us_per_step']:15.2f} {r['floor_us_per_step']:19.2f} "
              f"{r['ratio_ours_vs_floor']:7.3f}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"command": "python benchmarks/robots.py " + " ".join(sys.argv[1:]),
                                        "machine": harness.machine_info(), "rows": rows}, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/robots.py"))
