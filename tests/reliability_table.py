"""Regenerate the reliability table: bad inputs tried per category, how many were refused (or
handled) cleanly, how many crashed, how many lost results.

    PYTHONPATH=. python tests/reliability_table.py [--quick] [--mutations N]

Categories:
- bad scenario files (tests/reliability_cases.py): each through ``python -m cdpr_cosim.cli run`` in a child
  process (``--quick``: cli.main in this process); clean = exit status 2, one line on stderr naming the file
  and the key, no traceback, no results directory; crashed = a traceback, a signal or another exit status.
- generated scenario mutations (hypothesis, tests/test_properties.py's strategy): clean = ScenarioError
  naming the file and the section, or a scenario that is valid; crashed = any other exception.
- component failures during a run (the faulty test FMU, monitors, retry), both engines: clean = the expected
  status, exit code, reason and failure time; lost results = results.csv / run.json missing, inconsistent,
  or not equal to the undisturbed run up to the failure.
- interruptions: SIGTERM and SIGINT sent to a child ``cdpr-cosim run`` at several moments; clean = exit 130,
  run.json 'interrupted', results.csv complete up to failure_time, no temporary files.
- a sweep with one failing and one interrupted run: lost results = another run's row missing or different
  from the undisturbed sweep.
- FMU API misuse, Python (pytest: test_misuse_all_fmus.py, test_fmu_api_misuse.py, the call-sequence
  properties) and C under AddressSanitizer + UBSan (.ci/sanitize.sh): clean = the expected status and log line.

The families of round two (a category each, every member generated):
- every scenario key x integers near 2**31, 2**63, 2**64, huge, tiny, subnormal floats, NaN, infinities,
  booleans, strings, nested tables (tests/fuzz_cases.py): parsed (clean = a one-line refusal naming the key,
  or accepted within the documented bounds; silent = accepted out of bounds), every accepted one run in both
  engines (clean = no signal, no traceback), and set in an edited run.json given to replay;
- a damaged FMU cache (truncated, garbage, unsealed entries): rebuilt, the run completes bit for bit;
- sweeps under signals (SIGTERM to a worker, to every worker, to a worker twice, to the sweep), a silent
  scheduler, studies that would run away;
- export --param values a scenario refuses, export ssp with a broken FMU; FMI 3.0 start values in state
  Instantiated;
- the low families of tests/reliability_families.py: user files in other encodings, nested deeply, FIFOs
  and devices; malformed run.json and results files; bad numbers and huge requests on the command line; a
  broken stdout pipe; SIGTERM at the commit, while plotting, after it, in bursts; a full disk at every kind of
  write, a compiler that fails or is killed, SIGTERM mid-compile (nothing may be left anywhere, the
  temporary directory a private one); algebraic self-loops; names that become paths.
The families of round three (:data:`ROUND3`): each a set of pytest cases of hostile inputs (SSP
packages and results files beyond their bounds, census journals changed by hand, identification under
couplings it cannot work with, stability of couplings it does not model, derived robot quantities, options
an SSP run ignored, special output paths, early signals); a case that passes is a member handled cleanly.
A sixth column counts silent acceptances (nonsense accepted without a word); "-" where none is possible.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import hashlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

from reliability_cases import CASES, faulty_fmu, fmu_dir_for_cases, materialize  # noqa: E402

ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
#: category, tried, clean, crashed, lost, silently accepted (None: not applicable)
Row = tuple[str, int, int, int, int | None, int | None]


def _bad_file(case, tmp: Path, fmu_dir: Path, quick: bool) -> tuple[bool, bool]:
    """(refused cleanly, crashed) for one bad scenario file."""
    path = materialize(case, tmp / case.id, fmu_dir)
    out = tmp / case.id / "out"
    if quick:
        from cdpr_cosim.cli import main

        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                code = main(["run", str(path), "--out", str(out), "--quiet", "--no-plots"])
        except BaseException:  # noqa: BLE001 (counted)
            return False, True
        stderr = err.getvalue()
    else:
        proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "run", str(path), "--out", str(out), "--quiet",
                               "--no-plots"], capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=300)
        code, stderr = proc.returncode, proc.stderr
        if code < 0 or "Traceback" in stderr:
            return False, True
    lines = stderr.strip().splitlines()
    clean = (code == 2 and len(lines) == 1 and lines[0].startswith(f"cdpr-cosim: error: {path}: ")
             and all(f in lines[0] for f in case.fragments) and not out.exists())
    return clean, code not in (2,)


def bad_files(quick: bool) -> Row:
    fmu_dir = fmu_dir_for_cases()
    with tempfile.TemporaryDirectory() as tmp:
        with cf.ThreadPoolExecutor(1 if quick else 2) as pool:
            outcomes = list(pool.map(lambda c: _bad_file(c, Path(tmp), fmu_dir, quick), CASES))
    by_category: dict[str, list] = {}
    for case, outcome in zip(CASES, outcomes, strict=True):
        by_category.setdefault(case.category, []).append(outcome)
        if not outcome[0]:
            print(f"  not clean: {case.id}", file=sys.stderr)
    return [(f"scenario files: {cat}", len(v), sum(c for c, _ in v), sum(x for _, x in v), None,
             sum(not c and not x for c, x in v)) for cat, v in by_category.items()]


def mutations(n: int) -> Row:
    from hypothesis import HealthCheck, given, settings
    from test_properties import mutations as strategy

    from cdpr_cosim.scenario.parse import parse_scenario
    from cdpr_cosim.scenario.validation import ScenarioError

    counts = {"tried": 0, "clean": 0, "crashed": 0, "silent": 0}

    @settings(max_examples=n, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(strategy())
    def probe(case: tuple) -> None:
        data, _kind, certainly, path = case
        counts["tried"] += 1
        try:
            parse_scenario(data, "gen.toml")
            counts["clean"] += not certainly
            counts["silent"] += certainly
        except ScenarioError as exc:
            msg = str(exc)
            counts["clean"] += msg.startswith("gen.toml: ") and "\n" not in msg and str(path[0]) in msg
        except Exception:  # noqa: BLE001 (counted)
            counts["crashed"] += 1

    probe()
    return ("generated scenario mutations (hypothesis)", counts["tried"], counts["clean"], counts["crashed"], None,
            counts["silent"])


def _failure_cases() -> list[tuple[str, object, str, int, float | None]]:
    """(id, scenario, expected status, expected exit code, expected failure time) of the run failures."""
    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.scenario.schema import NoiseEntry, Scenario

    t = 0.25
    cases = []
    for engine in ("native", "python"):
        base = Scenario(stop_time=0.5, engine=engine)
        for mode, t_fail in (("discard", t), ("error", t), ("fatal", t), ("get_error", t - 1e-3), ("nan", t - 1e-3),
                             ("inf", t - 1e-3)):
            cases.append((f"{mode}-{engine}", replace(base, fmus={"trajectory": faulty_fmu(mode, t)}), "failed", 3,
                          t_fail))
        cases.append((f"room-{engine}", replace(base, stop_time=3.0, room_limit=True,
                                               fmus={"trajectory": faulty_fmu("offset", t, value=5.0)}), "failed", 4,
                      None))
        cases.append((f"tilt-{engine}", replace(base, stop_time=2.0, tilt_max_deg=20.0,
                                               noise=[NoiseEntry(("plant.tension",), 10.0, 0.001, 3)]), "failed", 4,
                      None))
        cases.append((f"singular-{engine}", replace(load_scenario(ROOT / "scenarios" / "radial_degenerate.toml"),
                                                    engine=engine, stop_on_singular=True), "failed", 4, None))
        cases.append((f"saturation-{engine}", replace(base, stop_time=6.0, tension_max=255.0, stop_on_saturation=True),
                      "failed", 4, None))
        cases.append((f"flip-{engine}", replace(base, stop_time=5.0, noise=[NoiseEntry(("plant.tension",), 100.0,
                                                                                       0.001, None)]), "failed", 3,
                      None))
    cases.append(("retry-ok", Scenario(stop_time=0.5, on_discard="retry", min_step=1e-4,
                                       fmus={"trajectory": faulty_fmu("discard_large", t, max_step=3e-4)}),
                  "completed", 0, None))
    cases.append(("retry-exhausted", Scenario(stop_time=0.5, on_discard="retry", min_step=2.5e-4,
                                              fmus={"trajectory": faulty_fmu("discard", t)}), "failed", 3, t))
    return cases


def run_failures() -> Row:
    from cdpr_cosim.cosim.recorder import read_csv
    from cdpr_cosim.runs.run import run_scenario, simulate

    tried = clean = crashed = lost = 0
    with tempfile.TemporaryDirectory() as tmp:
        for cid, sc, status, code, t_fail in _failure_cases():
            tried += 1
            out = Path(tmp) / cid
            try:
                outcome = run_scenario(sc, out, plots=False)
                res = outcome.results
                ok = res.status == status and outcome.exit_code == code and (status == "completed" or res.reason)
                if t_fail is not None:
                    ok = ok and abs(res.failure_time - t_fail) < 1e-9
                record = json.loads((out / "run.json").read_text())
                csv = read_csv(out / "results.csv")
                intact = (record["status"] == res.status and record["rows"] == len(csv.time) == len(res.time)
                          and np.array_equal(csv.data, res.data)
                          and hashlib.sha256((out / "results.csv").read_bytes()).hexdigest()
                          == record["results_sha256"])
                if res.status != "completed":
                    intact = intact and abs(csv.time[-1] - record["failure_time"]) < 1e-9
                    healthy = simulate(replace(sc, fmus={}, room_limit=False, tilt_max_deg=None,
                                                     stop_on_singular=False, stop_on_saturation=False,
                                                     stop_time=max(0.5, res.failure_time + sc.step),
                                                     on_discard="stop"))
                    n = len(res.time)
                    if "trajectory" not in sc.fmus or res.failure_time <= 0.25:  # the fault changes nothing before
                        intact = intact and np.array_equal(res.data[:n], healthy.data[:n])
                clean += bool(ok)
                lost += not intact
                if not (ok and intact):
                    print(f"  not clean: {cid}: {res.status} {res.reason}", file=sys.stderr)
            except Exception as exc:  # noqa: BLE001 (counted)
                crashed += 1
                print(f"  crashed: {cid}: {type(exc).__name__}: {exc}", file=sys.stderr)
    return ("component failures during a run", tried, clean, crashed, lost, None)


#: long enough that the signal always finds the loop running (the native engine does 600 s in about a second)
LONG = '[run]\nname = "long"\nstop_time = 6000.0\nstep = 0.001\nrecord_every = 100\n'


def _interrupt(sig: int, delay: float, tmp: Path) -> tuple[bool, bool, bool]:
    """(clean, crashed, lost) of one child run sent ``sig`` ``delay`` s after its SIGTERM handler is up."""
    from cdpr_cosim.cosim.recorder import read_csv

    d = tmp / f"{signal.Signals(sig).name}-{delay}"
    d.mkdir()
    (d / "long.toml").write_text(LONG)
    out = d / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", "run", str(d / "long.toml"), "--out", str(out),
                             "--quiet", "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV,
                            cwd=ROOT)
    status = Path(f"/proc/{proc.pid}/status")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        caught = next((ln.split()[1] for ln in status.read_text().splitlines() if ln.startswith("SigCgt:")), "0")
        if int(caught, 16) & (1 << (signal.SIGTERM - 1)):
            break
        time.sleep(0.05)
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    crashed = proc.returncode < 0 or b"Traceback" in err
    try:
        record = json.loads((out / "run.json").read_text())
        csv = read_csv(out / "results.csv")
        intact = (record["rows"] == len(csv.time) and record["failure_time"] is not None
                  and abs(csv.time[-1] - record["failure_time"]) < 1e-9
                  and hashlib.sha256((out / "results.csv").read_bytes()).hexdigest() == record["results_sha256"]
                  and sorted(p.name for p in out.iterdir()) == ["results.csv", "run.json", "summary.txt"])
        clean = proc.returncode == 130 and record["status"] == "interrupted" and intact
    except (OSError, ValueError, KeyError, IndexError):
        intact = clean = False
    return clean, crashed, not intact


def interruptions() -> Row:
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [(sig, delay) for sig in (signal.SIGTERM, signal.SIGINT) for delay in (0.0, 0.5, 1.5)]
        with cf.ThreadPoolExecutor(2) as pool:
            outcomes = list(pool.map(lambda j: _interrupt(j[0], j[1], Path(tmp)), jobs))
    return ("interruptions (SIGTERM, SIGINT) of cdpr-cosim run", len(jobs), sum(o[0] for o in outcomes),
            sum(o[1] for o in outcomes), sum(o[2] for o in outcomes), None)


def sweep() -> Row:
    from test_reliability_sweep import FAILING, INTERRUPTED, STEPS, _comparable, _equal, _study

    import cdpr_cosim.runs.run as run_module
    from cdpr_cosim.studies.executors import SerialExecutor
    from cdpr_cosim.studies.sweep import run_sweep

    real = run_module.simulate

    def simulate(sc, progress=False, stop_flag=None):  # noqa: ANN001, ANN202
        if sc.step != INTERRUPTED:
            return real(sc, progress, stop_flag)
        with run_module.StopFlag() as flag:
            os.kill(os.getpid(), signal.SIGTERM)
            return real(sc, progress, flag)

    try:
        with tempfile.TemporaryDirectory() as tmp:
            first = run_sweep(_study(1e9), Path(tmp) / "a", executor=SerialExecutor())
            undisturbed = {r["step"]: r for r in first.rows}
            run_module.simulate = simulate
            try:
                rows = {r["step"]: r for r in run_sweep(_study(0.25), Path(tmp) / "b", executor=SerialExecutor()).rows}
            finally:
                run_module.simulate = real
    except Exception as exc:  # noqa: BLE001 (counted)
        print(f"  sweep crashed: {exc}", file=sys.stderr)
        return ("sweep with a failing and an interrupted run", len(STEPS), 0, 1, len(STEPS) - 2, None)
    clean = int(rows.get(FAILING, {}).get("status") == "failed") + int(INTERRUPTED not in rows)
    others = [h for h in STEPS if h not in (FAILING, INTERRUPTED)]
    lost = sum(not (h in rows and _equal(_comparable(rows[h]), _comparable(undisturbed[h]))) for h in others)
    return ("sweep with a failing and an interrupted run", len(STEPS), clean + len(others) - lost, 0, lost, None)


def misuse_python() -> Row:
    files = ["tests/test_misuse_all_fmus.py", "tests/test_fmu_api_misuse.py",
             "tests/test_properties.py::test_random_call_sequences_follow_the_state_machine"]
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *files],
                          capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=1200)
    tail = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
    counts = {k: int(v) for v, k in re.findall(r"(\d+) (passed|failed|error|skipped)", tail)}
    tried = sum(counts.get(k, 0) for k in ("passed", "failed", "error"))
    return ("FMU API misuse, Python (pytest cases, 4 FMUs)", tried, counts.get("passed", 0), int(proc.returncode < 0),
            None, None)


def misuse_c() -> Row:
    proc = subprocess.run(["bash", str(ROOT / ".ci" / "sanitize.sh"), sys.executable], capture_output=True, text=True,
                          cwd=ROOT, timeout=1200)
    found = re.findall(r"(\w+): (\d+) checks, (\d+) failed", proc.stdout)
    tried = sum(int(n) for _, n, _ in found)
    failed = sum(int(f) for _, _, f in found)
    crashed = 0 if proc.returncode == 0 else max(1, 3 - len(found))
    return ("FMU API misuse, C under ASan + UBSan (calls, 4 FMUs)", tried, tried - failed, crashed, None, None)


#: the families of round three: each a set of pytest cases, every case a hostile input refused in one
#: line or handled as documented; (category, pytest arguments)
ROUND3 = (
    ("SSP packages and results files beyond their bounds, refused ones in the cache",
     ["tests/test_reliability_archives.py", "tests/test_viz.py", "-k", "archive or bounds or unused or refused or "
      "streaming or bound or recently"]),
    ("census journals changed by hand, not UTF-8, a directory; SIGKILL; a changed robot; pacing",
     ["tests/test_census.py", "-k", "journal or sigkill or robot_file or pace or other_arguments"]),
    ("identification under Jacobi, extrapolation, an SSP package", ["tests/test_reliability_premises.py"]),
    ("stability of a coupling it does not model", ["tests/test_reliability_stability_scope.py"]),
    ("derived robot quantities beyond a parameter's bounds", ["tests/test_robots_files.py", "-k", "combine"]),
    ("options an SSP run ignored, empty scheduler, export values, special --out paths, NaN times",
     ["tests/test_reliability_low_round3.py"]),
    ("SIGTERM from the first instant", ["tests/test_reliability_interrupt.py", "-k", "first_instant"]),
)


def round3_rows() -> list[Row]:
    """One row per family of :data:`ROUND3`: its pytest cases tried, passed (clean), and a crash of pytest."""
    rows = []
    for category, args in ROUND3:
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args],
                              capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=1200)
        tail = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
        counted = {k: int(v) for v, k in re.findall(r"(\d+) (passed|failed|error|skipped)", tail)}
        tried = sum(counted.get(k, 0) for k in ("passed", "failed", "error"))
        rows.append((category, tried, counted.get("passed", 0), int(proc.returncode < 0), None, None))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="bad scenario files in this process, not via the CLI; "
                        "the families of round two sampled")
    parser.add_argument("--mutations", type=int, default=500, help="generated scenario mutations (default 500)")
    args = parser.parse_args()
    rows: list[Row] = []
    t0 = time.perf_counter()
    rows += bad_files(args.quick)
    rows.append(mutations(args.mutations))
    rows.append(run_failures())
    rows.append(interruptions())
    rows.append(sweep())
    rows.append(misuse_python())
    rows.append(misuse_c())
    from reliability_round2 import round2_rows  # the families of round two

    rows += round2_rows(args.quick)
    rows += round3_rows()
    width = max(len(r[0]) for r in rows)
    header = (f"| {'category':<{width}} | tried | refused / handled cleanly | crashed | lost results | "
              "accepted silently |")
    print(header)
    print("|" + "-" * (width + 2) + "|------:|--------------------------:|--------:|-------------:|"
          "------------------:|")
    for cat, tried, clean, crashed, lost, silent in rows:
        print(f"| {cat:<{width}} | {tried:5d} | {clean:25d} | {crashed:7d} | {'-' if lost is None else lost:>12} | "
              f"{'-' if silent is None else silent:>17} |")
    total = [sum(r[i] for r in rows) for i in (1, 2, 3)]
    print(f"| {'total':<{width}} | {total[0]:5d} | {total[1]:25d} | {total[2]:7d} | "
          f"{sum(r[4] or 0 for r in rows):>12} | {sum(r[5] or 0 for r in rows):>17} |")
    print(f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)


if __name__ == "__main__":
    main()
