"""What scenario events cost the master loop.

    python benchmarks/events_cost.py [--repeats N]

Runs the paper's nominal scenario (20 s, H = 1 ms, 20000 exchange steps) with engine native and engine python,
each with: no event; one time event at 5 s (a bias of 0.0 on plant.x: the connection goes through the event
path, the numbers do not change); and one condition that never holds (``plant.z < -1``), which stays armed to the
end: the native engine checks it in C after every row; and one that never holds on an input column
(``plant.tension[3] > 1e9``), which the master checks in Python by running the engine one exchange step per call
for the whole run. Prints the stepping loop's
wall time per exchange step (``RunInfo.wall_time`` / steps, median of the repeats) and checks that every variant
gives the rows of the run without events (a bias of 0.0 and a condition that never holds change nothing).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import tomllib
from pathlib import Path

import numpy as np

from cdpr_cosim.errors import run_command
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {
    "no event": [],
    "time event (bias 0.0 at 5 s)": [{"at": 5.0, "bias": {"plant.x": 0.0}}],
    "armed condition (never holds)": [{"when": "plant.z < -1", "stop": True}],
    "armed condition on an input": [{"when": "plant.tension[3] > 1e9", "stop": True}],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    base = tomllib.loads((ROOT / "scenarios" / "paper_nominal.toml").read_text())
    scenarios = {}
    for engine in ("native", "python"):
        for label, events in VARIANTS.items():
            data = copy.deepcopy(base)
            data["run"]["engine"] = engine
            if events:
                data["event"] = events
            scenarios[engine, label] = parse_scenario(data, "paper_nominal.toml")
    simulate(scenarios["native", "no event"])  # warm-up: FMUs built and loaded, the native loop compiled
    times: dict[tuple[str, str], list[float]] = {key: [] for key in scenarios}
    reference = None
    for _ in range(args.repeats):  # interleaved, so that the machine's load hits every variant alike
        for key, sc in scenarios.items():
            res = simulate(sc)
            times[key].append(res.info.wall_time / res.info.steps_done)
            outputs = np.column_stack([res[c] for c in res.columns if c.startswith("plant.")])
            if reference is None:
                reference = outputs
            assert np.array_equal(outputs, reference), f"{key}: other rows"
    for (engine, label), t in times.items():
        print(f"{engine:6s}  {label:32s} {statistics.median(t) * 1e6:6.2f} us per exchange step")

if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/events_cost.py"))
