"""The cost of a noise census on this machine, against the sweep path it replaces, and its memory in N.

    PYTHONPATH=. python benchmarks/census.py [--seeds 1000] [--small 200] [--old-runs 100] [--workers 2]
                                             [--scenario scenarios/paper_noise.toml] [--out FILE.json]

1. Per-run cost in one process (:class:`~cdpr_cosim.studies.census_runner.CensusSession`, 50 seeds): the
   whole run (FMU states restored, plan compiled with the seed's noise, initialization, stepping) and its
   stepping alone (the engine's own clock), and the metrics; wall and CPU time.
2. ``cdpr-cosim census SCENARIO --seeds N --workers W`` for N = ``--small`` and N = ``--seeds``, each in a
   fresh process: wall time (worker start-up included), seeds per second, the workers' CPU time (what the
   census costs on idle cores, whatever else the machine runs), and the peak RSS (VmHWM) of the parent and
   of each worker, to show that memory does not grow with N.
3. The sweep path a census used to be (:func:`cdpr_cosim.studies.jobs.run_job`, one fresh run per seed, as
   ``cdpr-cosim sweep`` with a ``seeds`` axis runs them) for ``--old-runs`` seeds on the same W workers: its
   time per run, and the ratio to the census's; and the ``cdpr-cosim sweep`` command itself with such a
   study (one step, ``--old-runs`` seeds, no boundary search, no plots), process start included.

The machine may be shared: the load average before and after is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.harness import Measure, machine_info  # noqa: E402
from cdpr_cosim.errors import run_command  # noqa: E402
from cdpr_cosim.scenario.parse import load_scenario  # noqa: E402

PAPER_NOISE = ROOT / "scenarios" / "paper_noise.toml"
#: the target bound on the census's CPU over its runs' stepping CPU (1000 seeds of paper_noise.toml, 2 cores)
TARGET_RATIO = 1.15


def _hwm_kb() -> int:
    """This process's peak RSS (VmHWM) [kB]."""
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))


def worker_hwm(_: object) -> tuple[int, int, float]:
    """In a worker: (pid, peak RSS [kB], CPU time of the process so far [s]), after a pause that keeps this
    worker busy so that the next probe goes to another."""
    time.sleep(0.3)
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return os.getpid(), _hwm_kb(), ru.ru_utime + ru.ru_stime


def _forkserver_pid() -> int | None:
    """The pid of this process's multiprocessing forkserver (a child whose command line runs forkserver.main)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rpartition(")")[2].split()[1])
            cmdline = (entry / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == os.getpid() and b"forkserver" in cmdline:
            return int(entry.name)
    return None


def _cpu_ticks(pid: int) -> tuple[float, float]:
    """(own CPU, reaped children's CPU) [s] of process ``pid`` (utime + stime, cutime + cstime)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    tick = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / tick, (int(fields[13]) + int(fields[14])) / tick


def child(scenario: str, seeds: int, workers: int) -> dict:
    """One census in this (fresh) process: wall time, the peak RSS of this process and of each worker, the CPU
    of every process of the census, and the stepping time of its runs (as the runs measured it).

    The workers' CPU is counted twice over: each worker's own CPU when the census ends (``getrusage`` in the
    worker: start-up included, from its fork on), and, after the pool is shut down, what the forkserver reaped
    (their whole lives, exit included) plus the forkserver's own CPU (the imports it preloads for them once)."""
    from cdpr_cosim.studies.census import run_census
    from cdpr_cosim.studies.executors import LocalExecutor

    class Counting(LocalExecutor):
        """A local executor that adds up the stepping time of the rows coming back."""

        stepping_s = stepping_cpu_s = 0.0
        runs = 0

        def next_done(self):  # noqa: ANN202
            ticket, value, error = super().next_done()
            for row in value if isinstance(value, list) else ():
                self.stepping_s += row["stepping_s"] or 0.0
                self.stepping_cpu_s += row["stepping_cpu_s"] or 0.0
                self.runs += 1
            return ticket, value, error

    executor = Counting(workers)
    t_cpu = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = run_census([load_scenario(scenario)], seeds, Path(tmp), executor=executor, plots=False)
        wall = time.perf_counter() - t0
        parent_cpu = time.process_time() - t_cpu
        for _ in range(workers):
            executor.submit(worker_hwm, None)
        peaks, cpu = {}, {}
        while executor.pending:
            _, (pid, kb, seconds), error = executor.next_done()
            peaks[pid], cpu[pid] = kb, seconds
        server = _forkserver_pid()
        executor.close()
    fs_own = fs_children = math.nan
    if server is not None:
        time.sleep(0.5)  # the forkserver reaps its workers on SIGCHLD
        fs_own, fs_children = _cpu_ticks(server)
    counts = {o: c["count"] for o, c in next(iter(result.summaries.values()))["classes"].items()}
    return {"seeds": seeds, "wall_s": wall, "census_wall_s": result.wall_time_s, "outcomes": counts,
            "workers_cpu_s": sum(cpu.values()), "parent_cpu_s": parent_cpu, "forkserver_cpu_s": fs_own,
            "workers_lifetime_cpu_s": fs_children, "stepping_s": executor.stepping_s,
            "stepping_cpu_s": executor.stepping_cpu_s, "runs_counted": executor.runs,
            "parent_peak_rss_mb": _hwm_kb() / 1024,
            "worker_peak_rss_mb": sorted(v / 1024 for v in peaks.values())}


def per_run(scenario: str, seeds: int = 50) -> dict:
    """Per-run cost in this process: whole run, stepping alone, metrics [ms] (wall) and CPU per run [ms]."""
    from cdpr_cosim.studies.census_runner import CensusCriteria, CensusSession, census_row

    sc = load_scenario(scenario)
    session = CensusSession(sc)
    session.run(0)  # warm-up: the native executor loaded
    run_s = step_s = step_cpu_s = metrics_s = 0.0
    with Measure() as m:
        for seed in range(seeds):
            t0 = time.perf_counter()
            res = session.run(seed)
            t1 = time.perf_counter()
            census_row(res, sc, CensusCriteria())
            metrics_s += time.perf_counter() - t1
            run_s += t1 - t0
            step_s += res.info.wall_time or 0.0
            step_cpu_s += res.info.cpu_time or 0.0
    session.close()
    return {"runs": seeds, "run_ms": 1e3 * run_s / seeds, "stepping_ms": 1e3 * step_s / seeds,
            "stepping_cpu_ms": 1e3 * step_cpu_s / seeds,
            "metrics_ms": 1e3 * metrics_s / seeds, "wall_ms": 1e3 * m.wall / seeds, "cpu_ms": 1e3 * m.cpu / seeds}


def worker_life(scenario: str, runs: int) -> dict:
    """One census worker's whole life in this fresh process, as a local worker lives it but with timers: the
    interpreter's start and the imports (a forked worker finds them done by the forkserver, once per census),
    the session (FMUs loaded and instantiated, start equilibrium, saved states, native executor), then ``runs``
    seeds through :func:`~cdpr_cosim.studies.census_runner.run_chunk` in jobs of 8; every phase's CPU time of
    this thread [ms per run]: noise, plan reseed, state restore, initialization, stepping (the loop's own
    clock), the rest of ``run()`` (recorder, engine, results), metrics, the job's own work."""
    t_start = time.thread_time() - time.process_time()  # the process's CPU so far: its start and module imports
    import dataclasses

    from cdpr_cosim.cosim import algorithm
    from cdpr_cosim.studies import census_runner as runner
    from cdpr_cosim.studies.census import prepared_scenario

    t_imports = time.thread_time()
    sc, built, _ = prepared_scenario(dataclasses.replace(load_scenario(scenario), real_time_factor=None))
    t_parent = time.thread_time()  # what the census's parent does (not a worker's): parse, build, equilibrium
    spent = dict.fromkeys(("noise", "reseed", "session_run", "initialize", "run", "stepping", "metrics"), 0.0)

    def timed(key, fn):  # noqa: ANN001, ANN202
        def wrapper(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            t0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[key] += time.thread_time() - t0
        return wrapper

    algorithm.noise_injections = timed("noise", algorithm.noise_injections)
    algorithm.CoSimulation.reseed = timed("reseed", algorithm.CoSimulation.reseed)
    algorithm.CoSimulation.initialize = timed("initialize", algorithm.CoSimulation.initialize)
    plain_run = algorithm.CoSimulation.run

    def run(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        t0 = time.thread_time()
        results = plain_run(self, *args, **kwargs)
        spent["run"] += time.thread_time() - t0
        spent["stepping"] += results.info.cpu_time or 0.0
        return results

    algorithm.CoSimulation.run = run
    runner.CensusSession.run = timed("session_run", runner.CensusSession.run)
    runner.census_row = timed("metrics", runner.census_row)
    criteria = runner.CensusCriteria()
    t0 = time.thread_time()
    runner.run_chunk(runner.CensusJob(0, sc, (0,), criteria, built))  # the session is built for this first seed
    first = time.thread_time() - t0
    spent_first = dict(spent)
    spent = dict.fromkeys(spent, 0.0)
    t0 = time.thread_time()
    for k in range(1, runs + 1, 8):
        runner.run_chunk(runner.CensusJob(0, sc, tuple(range(k, min(runs + 1, k + 8))), criteria, built))
    total = time.thread_time() - t0
    session_build = first - spent_first["session_run"] - spent_first["metrics"]
    ms = {"noise": spent["noise"], "plan_reseed": spent["reseed"] - spent["noise"],
          "state_restore_and_log": spent["session_run"] - spent["reseed"] - spent["initialize"] - spent["run"],
          "initialize": spent["initialize"], "stepping": spent["stepping"],
          "run_rest": spent["run"] - spent["stepping"], "metrics": spent["metrics"],
          "job_rest": total - spent["session_run"] - spent["metrics"]}
    ms = {k: 1e3 * v / runs for k, v in ms.items()}
    return {"runs": runs, "imports_ms": 1e3 * (t_imports - t_start), "parent_prepare_ms": 1e3 * (t_parent - t_imports),
            "session_build_ms": 1e3 * session_build, "first_run_ms": 1e3 * (first - session_build),
            "per_run_ms": ms, "per_run_total_ms": 1e3 * total / runs}


def print_breakdown(life: dict, workers: int, seeds: int) -> None:
    """The worker's life as a table: start-up once, then every ms per run beside the stepping."""
    per = life["per_run_ms"]
    step = per["stepping"]
    print(f"one worker's life ({life['runs']} runs of CPU, this thread): imports {life['imports_ms']:.0f} ms (in the "
          f"forkserver, once per census), session {life['session_build_ms']:.0f} ms, first run "
          f"{life['first_run_ms']:.0f} ms; per run {life['per_run_total_ms']:.2f} ms:")
    for key, value in per.items():
        print(f"  {key:22s} {value:7.3f} ms  ({100 * value / step:5.1f} % of the stepping)")
    startup = (life["imports_ms"] + workers * life["session_build_ms"]) / seeds
    total = life["per_run_total_ms"] + startup
    print(f"  start-up per run for {seeds} seeds on {workers} workers: {startup:.3f} ms; in all {total:.2f} ms per "
          f"run, {total / step:.3f}x the stepping")


def old_path(scenario: str, runs: int, workers: int) -> dict:
    """The sweep path: one fresh run per seed (run_job) on ``workers`` local processes, pool start included."""
    from cdpr_cosim.studies.executors import LocalExecutor
    from cdpr_cosim.studies.study import parse_study
    from cdpr_cosim.studies.sweep import run_job, sweep_jobs

    sc = load_scenario(scenario)
    study = parse_study({"study": {"reference": "finest"},
                         "steps": {"values": [sc.step], "algorithms": [sc.algorithm], "seeds": list(range(runs))}},
                        "<benchmark>", scenario=sc)
    jobs = sweep_jobs(study)
    t0 = time.perf_counter()
    executor = LocalExecutor(workers)
    for job in jobs:
        executor.submit(run_job, job)
    while executor.pending:
        executor.next_done()
    wall = time.perf_counter() - t0
    for _ in range(workers):
        executor.submit(worker_hwm, None)
    cpu = {}
    while executor.pending:
        _, (pid, _, seconds), _ = executor.next_done()
        cpu[pid] = seconds
    executor.close()
    return {"runs": len(jobs), "wall_s": wall, "per_run_s": wall / len(jobs), "workers_cpu_s": sum(cpu.values()),
            "cpu_per_run_s": sum(cpu.values()) / len(jobs)}


def sweep_command(scenario: str, runs: int, workers: int) -> dict:
    """``cdpr-cosim sweep`` of a study with one step and a ``seeds`` axis of ``runs`` seeds (no boundary search,
    no plots), in a fresh process: the command a census used to be."""
    sc = load_scenario(scenario)
    with tempfile.TemporaryDirectory() as tmp:
        study = Path(tmp) / "seeds.toml"
        study.write_text(f'[study]\nname = "seeds"\nscenario = "{Path(scenario).resolve()}"\nreference = "finest"\n'
                         f'[steps]\nvalues = [{sc.step!r}]\nseeds = {list(range(runs))}\n')
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "sweep", str(study), "--out", str(Path(tmp) / "out"),
                        "--workers", str(workers), "--no-boundary", "--no-plots", "--quiet"], check=True, cwd=ROOT,
                       capture_output=True)
        wall = time.perf_counter() - t0
    return {"runs": runs, "wall_s": wall, "per_run_s": wall / runs}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=1000)
    p.add_argument("--small", type=int, default=200, help="the smaller N of the memory comparison")
    p.add_argument("--old-runs", type=int, default=100, help="seeds run through the sweep path (at most 100)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--scenario", default=str(PAPER_NOISE))
    p.add_argument("--out", help="write the figures as JSON to this file")
    p.add_argument("--breakdown", type=int, metavar="RUNS",
                   help="only profile one worker's life over RUNS runs (a fresh process) and print where its CPU goes")
    p.add_argument("--child", type=int, help=argparse.SUPPRESS)
    p.add_argument("--life", type=int, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.scenario, args.child, args.workers)))
        return 0
    if args.life:
        print(json.dumps(worker_life(args.scenario, args.life)))
        return 0
    if args.breakdown:
        out = subprocess.run([sys.executable, __file__, "--life", str(args.breakdown), "--scenario", args.scenario],
                             capture_output=True, text=True, check=True, cwd=ROOT)
        life = json.loads(out.stdout.strip().splitlines()[-1])
        print_breakdown(life, args.workers, args.seeds)
        if args.out:
            Path(args.out).write_text(json.dumps({"benchmark": "census worker life", "scenario": args.scenario,
                                                  "life": life, "load_average": os.getloadavg()}, indent=2) + "\n")
        return 0
    machine = machine_info()
    load_before = os.getloadavg()
    single = per_run(args.scenario)
    print(f"per run in one process ({single['runs']} seeds of {Path(args.scenario).name}): {single['run_ms']:.1f} ms "
          f"(stepping {single['stepping_ms']:.1f} ms, CPU {single['stepping_cpu_ms']:.1f} ms), metrics "
          f"{single['metrics_ms']:.1f} ms; CPU {single['cpu_ms']:.1f} ms per run")
    censuses = []
    for n in (args.small, args.seeds):
        out = subprocess.run([sys.executable, __file__, "--child", str(n), "--workers", str(args.workers),
                              "--scenario", args.scenario], capture_output=True, text=True, check=True, cwd=ROOT)
        record = json.loads(out.stdout.strip().splitlines()[-1])
        censuses.append(record)
        print(f"census of {n} seeds on {args.workers} workers: {record['wall_s']:.1f} s, "
              f"{n / record['wall_s']:.1f} seeds/s, {1e3 * record['wall_s'] / n:.1f} ms per run; peak RSS "
              f"parent {record['parent_peak_rss_mb']:.0f} MB, workers "
              f"{', '.join(f'{v:.0f}' for v in record['worker_peak_rss_mb'])} MB; workers' CPU "
              f"{record['workers_cpu_s']:.1f} s ({1e3 * record['workers_cpu_s'] / n:.1f} ms per run, start-up "
              f"included: {record['workers_cpu_s'] / args.workers:.1f} s on {args.workers} idle cores); "
              f"{record['outcomes']}")
        total = record["workers_lifetime_cpu_s"] + record["forkserver_cpu_s"]
        print(f"  the runs' own stepping: {1e3 * record['stepping_cpu_s'] / n:.1f} ms CPU per run "
              f"({1e3 * record['stepping_s'] / n:.1f} ms wall); the workers' whole lives (fork to exit, as the "
              f"forkserver reaped them) {record['workers_lifetime_cpu_s']:.2f} s + the forkserver's preload "
              f"{record['forkserver_cpu_s']:.2f} s = {1e3 * total / n:.1f} ms per run: "
              f"{total / record['stepping_cpu_s']:.3f}x the stepping CPU "
              f"({record['workers_cpu_s'] / record['stepping_cpu_s']:.3f}x counting the workers' "
              f"own CPU at the end only; {total / record['stepping_s']:.3f}x the stepping wall); parent "
              f"{record['parent_cpu_s']:.1f} s CPU")
    big = censuses[-1]
    whole = (big["workers_lifetime_cpu_s"] + big["forkserver_cpu_s"]) / big["stepping_cpu_s"]
    print(f"RATIO census/stepping for {big['seeds']} seeds on {args.workers} workers: {whole:.3f} (target <= "
          f"{TARGET_RATIO}; {big['workers_cpu_s'] / big['stepping_cpu_s']:.3f} counting the workers' own CPU at the "
          f"end only), load average {os.getloadavg()[0]:.2f} on {machine['cores']} cores. Numerator: every CPU second "
          "of the census's worker processes from fork to exit (as the forkserver reaped them) plus the forkserver's "
          "own (the imports it preloads for them). Denominator: the same runs' stepping, each run's CPU time of its "
          "stepping loop as the engine clocks it (RunInfo.cpu_time: thread CPU time around the exchange steps, "
          "recording every row included), summed over the rows that came back.")
    old = old_path(args.scenario, args.old_runs, args.workers)
    ratio = old["per_run_s"] / (big["wall_s"] / big["seeds"])
    cpu_ratio = old["cpu_per_run_s"] / (big["workers_cpu_s"] / big["seeds"])
    print(f"sweep path ({old['runs']} seeds, fresh run each, {args.workers} workers): {old['per_run_s'] * 1e3:.1f} ms "
          f"per run, {old['per_run_s'] * args.seeds:.0f} s for {args.seeds} seeds: the census is {ratio:.1f}x faster; "
          f"workers' CPU {old['cpu_per_run_s'] * 1e3:.1f} ms per run, {cpu_ratio:.1f}x the census's")
    command = sweep_command(args.scenario, args.old_runs, args.workers)
    command_ratio = command["per_run_s"] / (big["wall_s"] / big["seeds"])
    print(f"cdpr-cosim sweep with a seeds axis ({command['runs']} seeds, {args.workers} workers, process start "
          f"included): {command['wall_s']:.1f} s, {command['per_run_s'] * 1e3:.1f} ms per run, "
          f"{command['per_run_s'] * args.seeds:.0f} s for {args.seeds} seeds: the census is "
          f"{command_ratio:.1f}x faster")
    load_after = os.getloadavg()
    print(f"load average {load_before[0]:.2f} before, {load_after[0]:.2f} after, on {machine['cores']} cores")
    if args.out:
        record = {"benchmark": "census", "scenario": args.scenario, "workers": args.workers, "per_run": single,
                  "censuses": censuses, "sweep_path": old, "speedup": ratio, "cpu_speedup": cpu_ratio,
                  "sweep_command": command, "speedup_over_sweep_command": command_ratio,
                  "load_average_before": load_before,
                  "load_average_after": load_after, "machine": machine["system"], "cores": machine["cores"],
                  "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/census.py"))
