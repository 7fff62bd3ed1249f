"""The cost of the sensing chain per exchange step: each FMU's fmi2DoStep alone and the whole loop,
from the native plan loop (C), on scenarios/sensed_damped.toml and, for the loop without sensing,
scenarios/damped_noise.toml (the same move, law and force noise; the controller reads the plant).

    PYTHONPATH=. CDPR_COSIM_CACHE=... python -m benchmarks.sensing_cost [--stop-time 5] [--repeats 3]

Prints microseconds per exchange step (the best of the repeats, CPU time of the process) and the ratios against
the plant's own doStep. The estimator's step is one EKF step (prediction with a 15-column forward-difference
Jacobian, 12 RK4 steps of the model more than the plant's one, and the update).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cdpr_cosim.errors import run_command

ROOT = Path(__file__).resolve().parent.parent


def _loop(path: Path, stop_time: float):  # noqa: ANN202 (a CoSimulation)
    import dataclasses

    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.system import robot_loop

    sc = dataclasses.replace(load_scenario(path), stop_time=stop_time)
    cs = robot_loop.build(sc)
    cs.initialize()
    return cs


def _per_step(path: Path, stop_time: float, ops_of, repeats: int) -> float:  # noqa: ANN001
    """Best CPU microseconds per exchange step of the plan ``ops_of(cs)`` (None: the whole plan)."""
    from benchmarks.harness import Measure
    from cdpr_cosim.cosim.native import NativeEngine

    best = float("inf")
    for _ in range(repeats):
        cs = _loop(path, stop_time)
        try:
            if ops_of is not None:
                cs.plan = cs.plan.with_ops(ops_of(cs))
            engine = NativeEngine(cs.plan, cs.recorder(every=cs.n_steps))
            with Measure() as m:
                failure = engine.run_raw(0, cs.n_steps)
            if failure is not None:
                raise RuntimeError(f"{path.name}: native plan failed: {failure}")
            best = min(best, m.cpu / cs.n_steps * 1e6)
        finally:
            cs.close()
    return best


def main(argv: list[str] | None = None) -> int:
    from cdpr_cosim.cosim.plan import OP_DOSTEP

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stop-time", type=float, default=5.0, help="simulated seconds per measurement (default 5)")
    p.add_argument("--repeats", type=int, default=3, help="repeats, the best kept (default 3)")
    args = p.parse_args(argv)
    sensed = ROOT / "scenarios" / "sensed_damped.toml"
    plain = ROOT / "scenarios" / "damped_noise.toml"
    cs = _loop(sensed, 0.01)
    order = list(cs.plan.order)
    cs.close()
    rows = {}
    for name in order:
        k = order.index(name)
        rows[f"{name} doStep"] = _per_step(sensed, args.stop_time, lambda cs, k=k: [(OP_DOSTEP, k)], args.repeats)
    rows["sensed loop (sensed_damped)"] = _per_step(sensed, args.stop_time, None, args.repeats)
    rows["loop without sensing (damped_noise)"] = _per_step(plain, args.stop_time, None, args.repeats)
    plant = rows["plant doStep"]
    print(f"cost per exchange step (1 ms), CPU us, best of {args.repeats} x {args.stop_time:g} s; ratio to the "
          "plant's doStep")
    for label, us in rows.items():
        print(f"  {label:<38} {us:9.2f} us   {us / plant:7.2f} x")
    print(f"  sensed loop / loop without sensing: "
          f"{rows['sensed loop (sensed_damped)'] / rows['loop without sensing (damped_noise)']:.2f} x")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python -m benchmarks.sensing_cost"))
