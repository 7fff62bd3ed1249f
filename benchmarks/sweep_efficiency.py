"""Parallel efficiency of step-size sweeps on this machine: the same runs on 1 worker process and on 2.

    PYTHONPATH=. python benchmarks/sweep_efficiency.py [--runs 16] [--step 0.002] [--rounds 5]
                                                      [--scenario FILE] [--out FILE.json]

Runs ``--runs`` identical sweep jobs (:func:`cdpr_cosim.studies.sweep.run_job`: the scenario at exchange step
``--step``, Gauss-Seidel) through :class:`cdpr_cosim.studies.executors.LocalExecutor` with 1 and with 2
workers. The workers are started and have imported the package before the clock starts (a warm-up job per
worker: one run of the job, which also fills the worker's per-process caches of extracted FMUs and start
equilibria), so the times are those of the runs and their fan-out, not of interpreter start-up. Identical jobs
keep the load balanced, so the efficiency E = T1 / (2 T2) measures the machine and the executor, not the
mix of step sizes. The machine is shared: the load average before and after is reported with the times,
and the two measurements alternate ``--rounds`` times (1 worker, 2 workers, 1 worker, ...): the efficiency
reported is the median over the rounds of each round's T1 / (2 T2), so that a burst of load from elsewhere
spoils one round, not the figure. Every round's figures are kept in the JSON. A run's wall and CPU time are
measured, and the machine described, as ``benchmarks/run.py`` does (``benchmarks/harness.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.harness import SCENARIO, Measure, machine_info  # noqa: E402
from cdpr_cosim.errors import run_command  # noqa: E402
from cdpr_cosim.scenario.parse import load_scenario  # noqa: E402
from cdpr_cosim.studies.executors import LocalExecutor  # noqa: E402
from cdpr_cosim.studies.study import parse_study  # noqa: E402
from cdpr_cosim.studies.sweep import run_job, sweep_jobs  # noqa: E402


def cpu_timed_run(job) -> tuple[str, str, float, float]:  # noqa: ANN001
    """In a worker: run one job; (status, reason, wall time [s], CPU time of this process [s])."""
    with Measure() as m:
        out = run_job(job)
    return out.row["status"], out.row["reason"], m.wall, m.cpu


def warm_up(job) -> int:  # noqa: ANN001
    """In a worker: one run of the job (imports, FMU extraction, the start equilibrium: what a worker does once
    per sweep), then a pause that keeps this worker busy so that the next warm-up goes to another; its pid."""
    run_job(job)
    time.sleep(0.2)
    return os.getpid()


def timed(jobs: list, workers: int) -> tuple[float, list[float], list[float]]:
    """Wall time [s] of all jobs on ``workers`` warm worker processes, and each run's own wall and CPU time [s]."""
    ex = LocalExecutor(workers)
    try:
        warm: set[int] = set()
        for _ in range(20 * workers):  # until every worker process has done a run
            for _ in range(workers):
                ex.submit(warm_up, jobs[0])
            while ex.pending:
                _, pid, error = ex.next_done()
                if error is not None:
                    raise RuntimeError(f"a warm-up run failed: {error}")
                warm.add(pid)
            if len(warm) >= workers:
                break
        else:
            raise RuntimeError(f"only {len(warm)} of {workers} worker processes could be warmed up")
        t0 = time.perf_counter()
        for job in jobs:
            ex.submit(cpu_timed_run, job)
        wall, cpu = [], []
        while ex.pending:
            _, out, error = ex.next_done()
            if error is not None or out[0] != "completed":
                raise RuntimeError(f"a benchmark run failed: {error or out[1]}")
            wall.append(out[2])
            cpu.append(out[3])
        return time.perf_counter() - t0, wall, cpu
    finally:
        ex.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=16)
    p.add_argument("--step", type=float, default=0.002, help="exchange step of every run [s] (default 0.002)")
    p.add_argument("--rounds", type=int, default=5, help="alternations of the 1- and 2-worker measurement")
    p.add_argument("--scenario", default=str(SCENARIO))
    p.add_argument("--out", help="write the figures as JSON to this file")
    args = p.parse_args(argv)
    if args.runs < 1 or args.rounds < 1 or not args.step > 0:
        p.error("--runs and --rounds must be >= 1 and --step > 0")

    sc = load_scenario(args.scenario)
    study = parse_study({"steps": {"values": [args.step], "algorithms": ["gauss-seidel"]}}, "<benchmark>",
                        scenario=sc)
    jobs = sweep_jobs(study) * args.runs
    machine = machine_info()  # before the rounds: its load average is the one before them
    load_before = machine["load_average_at_start"]
    rounds = []
    for _ in range(args.rounds):
        t1, runs1, cpu1 = timed(jobs, 1)
        t2, runs2, cpu2 = timed(jobs, 2)
        rounds.append({
            "t1_s": t1, "t2_s": t2, "speedup": t1 / t2, "efficiency": t1 / (2.0 * t2),
            "mean_run_s_1_worker": sum(runs1) / len(runs1), "mean_run_s_2_workers": sum(runs2) / len(runs2),
            "mean_run_cpu_s_1_worker": sum(cpu1) / len(cpu1), "mean_run_cpu_s_2_workers": sum(cpu2) / len(cpu2),
            # the efficiency the runs' own CPU time allows (1 if the two workers do not slow each other down):
            # on a shared machine the wall-clock efficiency also measures everybody else's load
            "cpu_bound_efficiency": (sum(cpu1) / len(cpu1)) / (sum(cpu2) / len(cpu2)),
        })
    load_after = os.getloadavg()
    median = statistics.median(r["efficiency"] for r in rounds)
    middle = min(rounds, key=lambda r: abs(r["efficiency"] - median))  # the round the median comes from
    record = {
        "benchmark": "sweep_efficiency",
        "scenario": str(args.scenario), "step_s": args.step, "runs": args.runs, "rounds": args.rounds,
        **{k: middle[k] for k in ("t1_s", "t2_s", "speedup", "mean_run_s_1_worker", "mean_run_s_2_workers",
                                  "mean_run_cpu_s_1_worker", "mean_run_cpu_s_2_workers")},
        "efficiency": median,
        "cpu_bound_efficiency": statistics.median(r["cpu_bound_efficiency"] for r in rounds),
        "per_round": rounds,
        "cpu_count": machine["cores"], "load_average_before": load_before, "load_average_after": load_after,
        "machine": machine["system"], "python": machine["python"],
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    print(f"{args.runs} runs of {Path(args.scenario).name} at H = {args.step:g} s on {machine['cores']} cores, "
          f"{args.rounds} rounds (load average {load_before[0]:.2f} before, {load_after[0]:.2f} after)")
    for k, r in enumerate(rounds, start=1):
        print(f"  round {k}: 1 worker {r['t1_s']:6.2f} s (mean run {r['mean_run_s_1_worker']:.3f} s), 2 workers "
              f"{r['t2_s']:6.2f} s (mean run {r['mean_run_s_2_workers']:.3f} s): efficiency {r['efficiency']:.3f} "
              f"(CPU time per run, 1 vs 2 workers: {r['cpu_bound_efficiency']:.3f})")
    print(f"  parallel efficiency T1 / (2 T2), median of the rounds: {median:.3f} "
          f"(CPU-bound: {record['cpu_bound_efficiency']:.3f})")
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
        print(f"  written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/sweep_efficiency.py"))
