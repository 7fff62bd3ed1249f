"""What an adaptive exchange step costs per step: ``[run] step_control`` against the fixed step.

    python benchmarks/step_control_cost.py [--repeats N] [--stop-time T]

Runs scenarios/winch_paper.toml (Gauss-Seidel, the first ``T`` = 2 s by default) at the fixed H = 1 ms in the
native and the Python engine, and with ``step_control`` ecco and error (rtol 1e-3, max_step 1 ms) in both
engines (the native one runs both loops whole in C: plan.c's cdpr_plan_ecco and cdpr_plan_error), and at the
fixed H = 0.25 ms in the native engine (steps as short as most of error control's, which the elastic plant
integrates in one sub-step of its 0.5 ms integrator step, as it does those: the per-step work of the FMUs
alike), interleaved, ``N`` = 3 times. Prints the stepping loop's wall time per macro step (``RunInfo.wall_time``
over accepted + rejected steps; median of the repeats) and its ratio to the fixed-step Python engine's and the
native engine's, and the process's CPU time per macro step of the same loop (the smallest of the repeats, and
its ratio to the fixed-step Python engine's and to the fixed-step run of the same engine, the issue's "within
1.5x"): on a machine shared with other work the wall time is mostly waiting for a core, the CPU time is the
loop's own.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from cdpr_cosim.errors import run_command
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, scenario_to_dict
from cdpr_cosim.system import robot_loop

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "winch_paper.toml"
VARIANTS = {
    "fixed, native": ("native", None),
    "fixed, python": ("python", None),
    "ecco, python": ("python", {"method": "ecco", "rtol": 1e-3, "max_step": 0.001}),
    "error, python": ("python", {"method": "error", "rtol": 1e-3, "max_step": 0.001}),
    "ecco, native": ("native", {"method": "ecco", "rtol": 1e-3, "max_step": 0.001}),
    "error, native": ("native", {"method": "error", "rtol": 1e-3, "max_step": 0.001}),
    "fixed 0.25 ms, native": ("native", 0.00025),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--stop-time", type=float, default=2.0)
    args = parser.parse_args()
    scenarios = {}
    for label, (engine, control) in VARIANTS.items():
        data = scenario_to_dict(load_scenario(SCENARIO))
        data["run"].update(engine=engine, stop_time=args.stop_time)
        if isinstance(control, float):
            data["run"]["step"] = control
        elif control is not None:
            data["run"]["step_control"] = control
        scenarios[label] = parse_scenario(data, str(SCENARIO), SCENARIO.parent)
    simulate(scenarios["fixed, native"])  # warm-up: FMUs built and loaded, the native loop compiled
    times: dict[str, list[float]] = {key: [] for key in scenarios}
    cpu: dict[str, list[float]] = {key: [] for key in scenarios}
    steps: dict[str, int] = {}
    for _ in range(args.repeats):  # interleaved, so that the machine's load hits every variant alike
        for key, sc in scenarios.items():
            cs = robot_loop.build(sc)
            try:
                cs.initialize()
                start = time.process_time()
                res = cs.run()
                used = time.process_time() - start
            finally:
                cs.close()
            record = res.info.step_control or {}
            n = res.info.steps_done + int(record.get("rejected", 0))
            steps[key] = n
            times[key].append(res.info.wall_time / n)
            cpu[key].append(used / n)
    median = {key: statistics.median(v) for key, v in times.items()}
    least = {key: min(v) for key, v in cpu.items()}
    print(f"{'variant':21s} {'macro steps':>11s} {'us/step':>9s} {'/ fixed python':>15s} {'/ fixed native':>15s} "
          f"{'cpu us/step':>12s} {'cpu / python':>13s} {'cpu / fixed same engine':>24s}")
    for key in scenarios:
        same = "fixed, native" if key.endswith("native") else "fixed, python"
        print(f"{key:21s} {steps[key]:11d} {median[key] * 1e6:9.1f} {median[key] / median['fixed, python']:15.2f} "
              f"{median[key] / median['fixed, native']:15.2f} {least[key] * 1e6:12.1f} "
              f"{least[key] / least['fixed, python']:13.2f} {least[key] / least[same]:24.2f}")
    print(f"cpu per macro step of error, native / fixed 0.25 ms, native: "
          f"{least['error, native'] / least['fixed 0.25 ms, native']:.2f}")


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/step_control_cost.py"))
