"""Side-by-side performance benchmark of the co-simulation master.

    python benchmarks/run.py [--out FILE.json] [--repeats N] [--quick]

Measures, in one run and on the same three FMUs (``cdpr_cosim.fmu.build.fmu_path``), the paper's nominal
scenario (``scenarios/paper_nominal.toml``: 20 s, H = 1 ms, every exchange step recorded) run by

1. our master (``cdpr_cosim.system.robot_loop.build`` + ``initialize`` + ``run``; Gauss-Seidel and Jacobi, engine
   ``native`` and engine ``python``): only ``run()`` is timed, build + initialize is reported separately;
2. OSP libcosim through libcosimpy: the same FMUs, connections and start values, fixed step 1 ms, every Real
   output recorded at every step by libcosim's in-memory time-series observer;
3. a straightforward FMPy ``FMU2Slave`` loop (getReal / setReal with Python lists, doStep), recording into a
   Python list;
4. floors, all with the plan loop in C: ``floor_c_fmu_work``, the floor the ratio uses: each FMU's doStep
   and one GetReal of one of its outputs per step, no data exchanged, nothing recorded. That is the FMUs'
   own work: the controller's law is evaluated when its outputs are read (an FMI output with direct
   feedthrough), and so are the plant's cable lengths and the trajectory's reference; the single value read
   is what makes each FMU compute them. Reported beside it: the doSteps alone (``floor_c_dostep``: the
   controller then never computes its law), doStep plus GetReal of all the outputs the master reads
   (``floor_c_get_outputs``), and three ctypes ``fmi2DoStep`` calls per step from Python (``floor_python``);
5. the monolithic NumPy reference loop ``cdpr_cosim.model.closed_loop.simulate_sampled``,

plus the plant alone (C loop over its doStep with constant tension vs ``rk4_step`` in a NumPy loop), the
cost of a plant doStep against its number of RK4 substeps, where an exchange step's time goes per FMU, and
how the master's total cost scales with the number of exchange steps.

Every measurement runs in a fresh subprocess (so that its peak RSS is its own), the cases interleaved
(A B C ... A B C ...) so that machine noise hits them alike; the figures are medians over the repeats.
Every subprocess gets OPENBLAS_NUM_THREADS=1 (and the like): otherwise the BLAS thread pools that NumPy and
SciPy start for the equilibrium solver spin on the machine's cores during the timed loop.

Conventions: times are wall-clock seconds (``time.perf_counter``) unless named cpu (user + system time of
the process, all threads); ``us_per_step`` is microseconds per exchange step; the real-time factor is
simulated time over wall time (> 1: faster than real time); ``ratio_vs_X`` is our time over X's time.

Modules: ``harness.py`` (measuring, the subprocesses, the interleaved repeats, machine and versions),
``cases.py`` (which cases and studies run, and what a subprocess runs; the cases themselves in
``cases_closed_loop.py`` and ``cases_floor.py``), ``plans.py`` (all that touches the master's internals:
the floors' reduced plans, the plant-alone system), ``report.py`` (summaries, targets, the printed report).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import harness  # noqa: E402
from benchmarks.cases import child, nominal_cases, studies  # noqa: E402
from benchmarks.report import assemble, print_report, targets  # noqa: E402
from cdpr_cosim.errors import run_command  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module's docstring); 0 on success."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="JSON file to write the result to (default: print the report only)")
    parser.add_argument("--repeats", type=int, default=5, help="repeats of every case (default 5)")
    parser.add_argument("--quick", action="store_true", help="a tiny horizon and 1 repeat: checks the machinery")
    parser.add_argument("--report", type=Path, metavar="FILE.json",
                        help="print the report of a saved result again (targets re-evaluated), measure nothing")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        result = child(json.loads(args.child))
        print("RESULT " + json.dumps(result), flush=True)
        return 0
    if args.report:
        try:
            saved = json.loads(args.report.read_text())
        except (OSError, ValueError) as exc:
            parser.error(f"--report {args.report}: cannot read the saved result ({exc})")
        saved["targets"] = targets(saved, not saved["quick"])
        print_report(saved)
        return 0
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    repeats = 1 if args.quick else args.repeats
    stop_time = 0.2 if args.quick else 20.0
    labels = nominal_cases(stop_time)
    machine = harness.machine_info()
    started = datetime.datetime.now().astimezone()
    print(f"benchmark: {harness.SCENARIO.relative_to(ROOT)}, stop_time {stop_time:g} s, H = 1 ms, {repeats} "
          f"repeat(s), {len(labels)} cases interleaved, one subprocess each", flush=True)
    raw, extra_raw, traced = harness.measure_interleaved(labels, studies(stop_time, args.quick), repeats, args.quick)
    sweep = harness.sweep_efficiency(args.quick)
    result = assemble(
        raw, extra_raw, traced, labels,
        command="python benchmarks/run.py " + " ".join(sys.argv[1:] if argv is None else argv),
        date=started.isoformat(timespec="seconds"), quick=args.quick, repeats=repeats, stop_time=stop_time,
        machine=machine | {"load_average_at_end": list(os.getloadavg())}, versions=harness.versions(),
        fmu_hashes=harness.fmu_hashes(), sweep=sweep)
    print_report(result)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/run.py"))
