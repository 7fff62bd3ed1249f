"""The plants' cost per simulated second, side by side: the rigid plant against the elastic-cable plant (and the
catenary plant, and CoGiRo's 8-cable rigid and catenary plants), each alone at its start equilibrium, its
inputs held, stepped from C by the native plan loop (``benchmarks/run.py``'s ``plant_fmu`` case).

    python benchmarks/plant_cost.py [--repeats N] [--stop-time T] [--out FILE.json]

Every measurement runs in a fresh subprocess, the cases interleaved (A B C ... A B C ...) so that machine
noise hits them alike; the figures are medians over the repeats, the ratios the medians of the per-round
ratios (each round's cases ran back to back), in wall time and in the process's cpu time (user + system:
less disturbed when other jobs share the machine). The exchange step is 1 ms for all; the rigid plants integrate
with one RK4 step of 1 ms (their default), the elastic and catenary plants with two of 0.5 ms (the step their
scenarios use: winch_damped.toml, catenary_damped.toml, cogiro_catenary.toml).
"""

from __future__ import annotations

import argparse
import datetime
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import harness  # noqa: E402
from cdpr_cosim.errors import run_command  # noqa: E402

SCENARIOS = ROOT / "scenarios"


def cases(stop_time: float) -> dict[str, tuple[str, dict, str]]:
    """label -> (case, cfg, description), as benchmarks/cases.py's nominal cases."""
    base = {"stop_time": stop_time}
    return {
        "plant_fmu_c": ("plant_fmu", base, "rigid plant, paper's robot (RK4 1 ms)"),
        "plant_elastic_fmu_c": ("plant_fmu", {**base, "scenario_file": str(SCENARIOS / "winch_damped.toml"),
                                              "integrator_step": 5e-4},
                                "elastic-cable plant, paper_elastic (RK4 0.5 ms)"),
        "plant_catenary_fmu_c": ("plant_fmu", {**base, "scenario_file": str(SCENARIOS / "catenary_damped.toml"),
                                               "integrator_step": 5e-4},
                                 "catenary plant, paper_catenary (RK4 0.5 ms)"),
        "plant_cogiro_fmu_c": ("plant_fmu", {**base, "scenario_file": str(SCENARIOS / "robot_cogiro_8.toml")},
                               "rigid plant, CoGiRo 8 cables (RK4 1 ms)"),
        "plant_cogiro_catenary_fmu_c": ("plant_fmu", {**base, "scenario_file": str(SCENARIOS /
                                                                                   "cogiro_catenary.toml"),
                                                      "integrator_step": 5e-4},
                                        "catenary plant, CoGiRo 8 cables (RK4 0.5 ms)"),
    }


def baseline_cases(fmu: Path, stop_time: float) -> dict[str, tuple[str, dict, str]]:
    """The elastic and catenary cases of the paper's robot with the plant FMU ``fmu`` instead of this tree's."""
    import tempfile

    out = {}
    for label, name in (("baseline_elastic_fmu_c", "winch_damped"), ("baseline_catenary_fmu_c", "catenary_damped")):
        text = (SCENARIOS / f"{name}.toml").read_text().replace('"../robots/', f'"{ROOT / "robots"}/')
        path = Path(tempfile.mkdtemp()) / f"{name}_baseline.toml"
        path.write_text(f'{text}\n[fmus]\nplant = "{fmu}"\n')
        out[label] = ("plant_fmu", {"stop_time": stop_time, "scenario_file": str(path), "integrator_step": 5e-4},
                      f"{label.split('_')[1]} plant of {fmu.name} (RK4 0.5 ms)")
    return out


#: (numerator, denominator) of the ratios reported
RATIOS = (("plant_elastic_fmu_c", "plant_fmu_c"), ("plant_catenary_fmu_c", "plant_fmu_c"),
          ("plant_cogiro_catenary_fmu_c", "plant_cogiro_fmu_c"))


#: the ratios of a run with --baseline
BASELINE_RATIOS = (("baseline_elastic_fmu_c", "plant_fmu_c"), ("baseline_catenary_fmu_c", "plant_fmu_c"),
                   ("plant_elastic_fmu_c", "baseline_elastic_fmu_c"),
                   ("plant_catenary_fmu_c", "baseline_catenary_fmu_c"))


def summarize(raw: dict[str, list[dict]], labels: dict[str, tuple[str, dict, str]]) -> dict:
    """Median us per exchange step (wall, cpu) per case and the paired ratios."""
    def us(result: dict, key: str = "wall_s") -> float:
        return result[key] / result["n_steps"] * 1e6

    out = {"cases": {}, "ratios": {}}
    for label, results in raw.items():
        out["cases"][label] = {"description": labels[label][2], "us_per_step": statistics.median(map(us, results)),
                               "cpu_us_per_step": statistics.median(us(r, "cpu_s") for r in results),
                               "per_round_us": [us(r) for r in results]}
    for a, b in RATIOS + (BASELINE_RATIOS if "baseline_elastic_fmu_c" in raw else ()):
        per_round = [us(x) / us(y) for x, y in zip(raw[a], raw[b], strict=True)]
        per_round_cpu = [us(x, "cpu_s") / us(y, "cpu_s") for x, y in zip(raw[a], raw[b], strict=True)]
        out["ratios"][f"{a}/{b}"] = {"median_of_per_round_ratios": statistics.median(per_round),
                                     "ratio_of_medians": out["cases"][a]["us_per_step"] /
                                     out["cases"][b]["us_per_step"], "per_round": per_round,
                                     "cpu_median_of_per_round_ratios": statistics.median(per_round_cpu),
                                     "cpu_per_round": per_round_cpu}
    return out


def print_summary(summary: dict) -> None:
    print(f"\n{'case':30s} {'us/step':>9s} {'cpu us/step':>12s}  description")
    for label, c in summary["cases"].items():
        print(f"{label:30s} {c['us_per_step']:9.3f} {c['cpu_us_per_step']:12.3f}  {c['description']}")
    print(f"\n{'ratio (per simulated second)':50s} {'wall: median/round':>18s} {'of medians':>11s} "
          f"{'cpu: median/round':>18s}")
    for name, r in summary["ratios"].items():
        print(f"{name:50s} {r['median_of_per_round_ratios']:18.3f} {r['ratio_of_medians']:11.3f} "
              f"{r['cpu_median_of_per_round_ratios']:18.3f}")


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module's docstring); 0 on success."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="rounds of every case (default 7)")
    parser.add_argument("--stop-time", type=float, default=20.0, help="simulated seconds per case (default 20)")
    parser.add_argument("--out", type=Path, help="JSON file to write")
    parser.add_argument("--baseline", type=Path, metavar="FILE.fmu",
                        help="an elastic-cable plant FMU to measure beside this tree's (e.g. an older build, for an "
                             "A/B of the same cases in the same rounds)")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.stop_time > 0:
        parser.error("--repeats must be >= 1 and --stop-time > 0")
    labels = cases(args.stop_time)
    if args.baseline is not None:
        labels.update(baseline_cases(args.baseline.resolve(), args.stop_time))
    started = datetime.datetime.now().astimezone()
    print(f"plant cost: {len(labels)} cases, {args.stop_time:g} s each, H = 1 ms, {args.repeats} rounds", flush=True)
    raw, _, _ = harness.measure_interleaved(labels, {}, args.repeats, quick=True)
    summary = summarize(raw, labels)
    print_summary(summary)
    if args.out is not None:
        record = {"benchmark": "plants' cost per simulated second (benchmarks/plant_cost.py)",
                  "command": "python benchmarks/plant_cost.py " + " ".join(sys.argv[1:] if argv is None else argv),
                  "date": started.isoformat(timespec="seconds"), "stop_time": args.stop_time,
                  "repeats": args.repeats, "machine": harness.machine_info(), "fmu_sha256_prefix": harness.fmu_hashes(),
                  **summary, "raw": raw}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/plant_cost.py"))
