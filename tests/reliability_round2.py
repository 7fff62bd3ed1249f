"""The rows of tests/reliability_table.py for the families of round two (see its docstring): every member
generated, each tried in a forked child or in this process, and counted as clean, crashed, lost or silently
accepted. ``quick`` samples every family (a minute or two) instead of trying every member."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fuzz_cases import NASTY, classify, key_name, key_paths, mutate, prepare_parent, run_in_child, write_toml
from proc_tree import alive, descendants
from reliability_families import ENV, FAMILIES, ROOT, Verdict, counts
from silent_server import silent_server

Row = tuple[str, int, int, int, int | None, int | None]


def _row(name: str, verdicts: list[Verdict], lost: bool = True) -> Row:
    tried, clean, crashed, n_lost, silent = counts(verdicts)
    for v in verdicts:
        if v.outcome != "clean":
            print(f"  {name}: {v.outcome}: {v.member}: {v.detail[:200]}", file=sys.stderr)
    return (name, tried, clean, crashed, n_lost if lost else None, silent)


# ------------------------------------------------------------------------------------------ high 1

def scenario_keys(quick: bool) -> list[Row]:
    """Parse every key x nasty value; run the accepted ones in both engines; replay edited run.json files."""
    cases = [(b, p, v) for b, p in key_paths() for v in NASTY]
    parsed, accepted = [], []
    for base, path, value in cases:
        kind, detail = classify(base, path, value)
        member = f"{base} {key_name(path)} = {value!r:.30}"
        outcome = {"refused": "clean", "accepted": "clean", "silent": "silent"}.get(kind, "crashed")
        parsed.append(Verdict(member, outcome, detail))
        if kind == "accepted":
            accepted.append((base, path, value))
    rows = [_row("scenario keys x nasty values: parse (both engines' bounds)", parsed, lost=False)]
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        chosen = random.Random(18).sample(accepted, 12) if quick else accepted
        for n, (base, path, value) in enumerate(chosen):
            for engine in ("native", "python"):
                data = json.loads(json.dumps(mutate(base, path, value)))
                data["run"]["engine"] = engine
                file = write_toml(data, Path(tmp) / f"{n}-{engine}.toml")
                code, err = run_in_child(["run", str(file), "--out", str(Path(tmp) / f"o{n}-{engine}"), "--quiet",
                                          "--no-plots", "--no-report"])
                member = f"{engine}: {base} {key_name(path)} = {value!r:.30}"
                bad = code < 0 or "Traceback" in err or code not in (0, 2, 3, 4) or \
                    (code == 2 and len(err.strip().splitlines()) != 1)
                runs.append(Verdict(member, "crashed" if bad else "clean", f"status {code}: {err[-200:]}"))
                shutil.rmtree(Path(tmp) / f"o{n}-{engine}", ignore_errors=True)
        rows.append(_row("accepted scenario mutations run in both engines", runs, lost=False))
        rows.append(_row("edited run.json (every key x nasty value) given to replay", _replays(Path(tmp), quick)))
    return rows


def _replays(tmp: Path, quick: bool) -> list[Verdict]:
    src = write_toml(mutate("quintic", ("run", "stop_time"), 0.01), tmp / "base.toml")
    code, err = run_in_child(["run", str(src), "--out", str(tmp / "run"), "--quiet", "--no-plots", "--no-report"])
    assert code == 0, err
    record = json.loads((tmp / "run" / "run.json").read_text())
    csv = (tmp / "run" / "results.csv").read_bytes()
    keys = [p for b, p in key_paths() if b == "quintic"]
    values = [v for v in NASTY if not (isinstance(v, float) and math.isnan(v))] + [math.nan]
    c_integers = [p for p in keys if p[-1] in ("record_every", "seed")]
    few = [2**31, 2**64 + 1, 10**400, 1e308, 5e-324, math.inf, True, "x", {"a": 1}, -1]
    cases = [(p, v) for p in c_integers for v in values] + [(p, v) for p in keys if p not in c_integers for v in few]
    if quick:
        cases = [c for c in cases if c[0][-1] in ("record_every", "seed")] + random.Random(18).sample(cases, 10)
    out = []
    for n, (path, value) in enumerate(cases):
        edited = json.loads(json.dumps(record))
        node = edited["scenario"]["effective"]
        for p in path[:-1]:
            node = node.setdefault(p, {}) if isinstance(node, dict) else node[min(p, len(node) - 1)]
        if isinstance(node, list):
            node[min(path[-1], len(node) - 1)] = value
        else:
            node[path[-1]] = value
        d = tmp / f"r{n}"
        d.mkdir()
        (d / "run.json").write_text(json.dumps(edited))
        (d / "results.csv").write_bytes(csv)
        code, err = run_in_child(["replay", str(d / "run.json"), "--out", str(d / "rp"), "--quiet"])
        lines = err.strip().splitlines()
        bad = code < 0 or "Traceback" in err or code not in (0, 1, 2, 3, 4) or (code == 2 and len(lines) != 1)
        out.append(Verdict(f"{key_name(path)} = {value!r:.30}", "crashed" if bad else "clean", err[-200:]))
        shutil.rmtree(d, ignore_errors=True)
    return out


# ------------------------------------------------------------------------------------------ high 3

def fmu_cache(quick: bool) -> list[Row]:
    """Damage every cached FMU (and the native loop) in every way; the next use rebuilds, a run completes."""
    from unittest import mock

    from cdpr_cosim.cache import verified
    from cdpr_cosim.cosim import native
    from cdpr_cosim.fmu.build import fmu_path

    damages = {"empty": lambda b: b"", "truncated": lambda b: b[: len(b) // 3], "cut-22": lambda b: b[:-22],
               "garbage": lambda b: os.urandom(len(b)), "text": lambda b: b"not an FMU\n" * 100}
    out = []
    with tempfile.TemporaryDirectory() as tmp, mock.patch.dict(os.environ, {"CDPR_COSIM_CACHE": str(Path(tmp) / "c")}):
        names = ["cdpr_trajectory"] if quick else ["cdpr_plant", "cdpr_controller", "cdpr_trajectory"]
        for name in names:
            for fmi in ("2.0", "3.0"):
                good = fmu_path(name, fmi_version=fmi)
                data = good.read_bytes()
                for dname, damage in damages.items():
                    good.write_bytes(damage(data))
                    try:
                        again = fmu_path(name, fmi_version=fmi)
                        ok = again.read_bytes() == data and verified(again)
                        out.append(Verdict(f"{name} {fmi} {dname}", "clean" if ok else "lost"))
                    except Exception as exc:  # noqa: BLE001 (counted)
                        out.append(Verdict(f"{name} {fmi} {dname}", "crashed", f"{type(exc).__name__}: {exc}"))
        library = native._build()
        if library is not None:
            data = library.read_bytes()
            for dname, damage in damages.items():
                library.write_bytes(damage(data))
                rebuilt = native._build()
                ok = rebuilt is not None and rebuilt.read_bytes() == data and verified(rebuilt)
                out.append(Verdict(f"native loop {dname}", "clean" if ok else "lost"))
        scenario = Path(tmp) / "s.toml"
        scenario.write_text("[run]\nstop_time = 0.05\nengine = 'native'\n")
        reference = None
        for dname, damage in list(damages.items())[: 2 if quick else None]:
            for entry in (Path(tmp) / "c").glob("*"):
                if entry.suffix in (".fmu", ".so"):
                    entry.write_bytes(damage(entry.read_bytes()))
            proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "run", str(scenario), "--out",
                                   str(Path(tmp) / dname), "--quiet", "--no-plots", "--no-report"], capture_output=True,
                                  text=True, env={**ENV, "CDPR_COSIM_CACHE": str(Path(tmp) / "c")}, cwd=ROOT,
                                  timeout=600)
            csv = (Path(tmp) / dname / "results.csv").read_bytes() if proc.returncode == 0 else None
            reference = reference or csv
            if proc.returncode < 0 or "Traceback" in proc.stderr:
                out.append(Verdict(f"run after every entry {dname}", "crashed", proc.stderr[-200:]))
            else:
                out.append(Verdict(f"run after every entry {dname}", "clean" if csv and csv == reference else "lost",
                                   proc.stderr[-200:]))
    return [_row("a damaged FMU cache (every FMU, both FMI versions, the native loop)", out)]


# ------------------------------------------------------------------------------------------ medium 7

def sweeps(quick: bool) -> list[Row]:
    """SIGTERM to a worker and to the sweep at several moments; a silent scheduler; studies that run away."""
    from cdpr_cosim.studies.rows import read_rows

    out: list[Verdict] = []
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        (t / "move.toml").write_text("[run]\nstop_time = 8.0\nstep = 0.0005\nengine = 'python'\n"
                                     "[trajectory]\nend = [1.2, 1.2, 1.1, 0.0]\nduration = 2.0\n")
        study = t / "study.toml"
        study.write_text("[study]\nname = 'sig'\nscenario = 'move.toml'\nreference = 'finest'\nworkers = 2\n"
                         "[steps]\nvalues = [0.0005, 0.001, 0.002, 0.004]\n[stability]\nboundary = false\n"
                         "[plots]\nenabled = false\n")
        serial = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "sweep", str(study), "--out", str(t / "ref"),
                                 "--quiet", "--workers", "0"], capture_output=True, text=True, env=ENV, cwd=ROOT,
                                timeout=900)
        reference = {r["step"]: r for r in read_rows(t / "ref" / "sweep.csv")} if serial.returncode == 0 else {}
        for target in ("worker", "every worker", "a worker twice", "sweep"):
            quick_delays = {"worker": [1.0], "every worker": [0.0], "sweep": [1.0]}
            for delay in (quick_delays.get(target, []) if quick else [0.0, 0.5, 1.5, 3.0]):
                out.append(_signal_sweep(t, study, target, delay, reference))
        _, port = silent_server()
        t0 = time.monotonic()
        code, err = run_in_child(["sweep", str(study), "--out", str(t / "dask"), "--scheduler",
                                  f"tcp://127.0.0.1:{port}"], timeout=60)
        ok = code == 2 and "no answer within" in err and time.monotonic() - t0 < 30
        out.append(Verdict("a scheduler that never answers", "clean" if ok else "crashed", err[-200:]))
        scenario = t / "base.toml"
        scenario.write_text("[run]\nstop_time = 1.0\n[[noise]]\ninputs = 'plant.tension'\npower = 1e-6\n"
                            "sample_time = 0.001\n")
        runaway = ["count = 100000000", "count = 1e8", "values = [" + ", ".join(["0.001"] * 1001) + "]",
                   "values = [0.001]\nseeds = [18446744073709551617]", "values = [0.001]\nseeds = " +
                   str(list(range(101)))]
        for n, steps in enumerate(runaway[:2] if quick else runaway):
            path = t / f"runaway{n}.toml"
            path.write_text(f"[study]\nscenario = 'base.toml'\nreference = 'finest'\n[steps]\nmin = 0.001\n"
                            f"max = 0.1\n{steps}\n" if "count" in steps else
                            f"[study]\nscenario = 'base.toml'\nreference = 'finest'\n[steps]\n{steps}\n")
            t0 = time.monotonic()
            code, err = run_in_child(["sweep", str(path), "--out", str(t / "r")], timeout=60)
            ok = code == 2 and len(err.strip().splitlines()) == 1 and time.monotonic() - t0 < 20
            out.append(Verdict(f"study {steps[:30]}", "clean" if ok else ("silent" if code == 0 else "crashed"),
                               err[-200:]))
    return [_row("sweeps: SIGTERM to a worker / the sweep, a silent scheduler, runaway studies", out)]


def _same_row(a: dict, b: dict) -> bool:
    """Two sweep rows equal but for their timings and FMU hashes (NaN equal to NaN: a completed run's
    failure_time_s is NaN, and NaN != NaN would call every such row different)."""
    from cdpr_cosim.studies.rows import TIMING_COLUMNS

    def key(row: dict) -> dict:
        return {k: repr(v) for k, v in row.items() if k not in (*TIMING_COLUMNS, "fmus_sha256")}

    return key(a) == key(b)


def _workers(pid: int) -> list[int]:
    """The pool workers of a sweep ``pid`` (children of its forkserver: never the forkserver itself)."""
    family = descendants(pid)
    servers = [p for p in family if "forkserver" in Path(f"/proc/{p}/cmdline").read_text(errors="replace")]
    return sorted(p for p in servers if any(p in descendants(s) for s in servers))


def _signal_sweep(t: Path, study: Path, target: str, delay: float, reference: dict) -> Verdict:
    """SIGTERM ``delay`` s after the sweep's workers started: to one worker, to every worker at once, to a
    worker and 1 s later to a worker again (the rerun, say), or to the sweep itself."""
    from cdpr_cosim.studies.rows import read_rows

    out = t / f"{target}-{delay}".replace(" ", "-")
    proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", "sweep", str(study), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(_workers(proc.pid)) < 2 and proc.poll() is None:
        time.sleep(0.02)
    time.sleep(delay)
    family = descendants(proc.pid)
    member = f"SIGTERM to {'the ' if target in ('worker', 'sweep') else ''}{target} {delay} s after the workers started"
    if target == "sweep":
        proc.send_signal(signal.SIGTERM)
    else:
        for round_ in range(2 if target == "a worker twice" else 1):
            if round_:
                time.sleep(1.0)
                family += [p for p in descendants(proc.pid) if p not in family]
            workers = _workers(proc.pid)
            for pid in (workers if target == "every worker" else workers[-1:]):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=600)
    time.sleep(2)
    left = [p for p in family if alive(p)]
    if proc.returncode < 0 or "Traceback" in err or left:
        return Verdict(member, "crashed", f"status {proc.returncode}, left {left}: {err[-200:]}")
    rows = {r["step"]: r for r in read_rows(out / "sweep.csv")} if (out / "sweep.csv").is_file() else {}
    same = all(_same_row(rows[h], reference[h]) for h in rows if h in reference)
    if target != "sweep":
        ok = proc.returncode == 0 and sorted(rows) == sorted(reference) and same and (out / "study.json").is_file()
        return Verdict(member, "clean" if ok else "lost", f"status {proc.returncode}: {err[-200:]}")
    if proc.returncode == 0:  # the sweep was done before the signal came: it must be whole
        ok = sorted(rows) == sorted(reference) and same and (out / "study.json").is_file()
        return Verdict(member, "clean" if ok else "lost", f"finished first: {err[-200:]}")
    ok = proc.returncode == 130 and same and not (out / "study.json").exists()
    return Verdict(member, "clean" if ok else "lost", f"status {proc.returncode}: {err[-200:]}")


# ------------------------------------------------------------------------------------------ medium 10, 11

def exports(quick: bool) -> list[Row]:
    """export --param values a scenario refuses (both FMI versions), export ssp with broken FMUs."""
    from test_reliability_export import REFUSED

    from cdpr_cosim.fmu.export import ExportError, export_fmu, parse_params

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for fmu, param, fragment in (REFUSED[::4] if quick else REFUSED):
            for fmi in ("2.0", "3.0"):
                target = Path(tmp) / f"{fmu}-{fmi}.fmu"
                try:
                    export_fmu(fmu, target, fmi, parse_params([param], fmu))
                    out.append(Verdict(f"{fmu} {fmi} {param}", "silent"))
                except ExportError as exc:
                    ok = fragment in str(exc) and "\n" not in str(exc) and not target.exists()
                    out.append(Verdict(f"{fmu} {fmi} {param}", "clean" if ok else "crashed", str(exc)))
                except Exception as exc:  # noqa: BLE001 (counted)
                    out.append(Verdict(f"{fmu} {fmi} {param}", "crashed", f"{type(exc).__name__}: {exc}"))
        from cdpr_cosim.fmu.build import fmu_path

        for inst, name in (("plant", "cdpr_plant"), ("controller", "cdpr_controller"),
                           ("trajectory", "cdpr_trajectory"))[: 1 if quick else None]:
            data = fmu_path(name).read_bytes()
            for dname, content in (("truncated", data[:3000]), ("text", b"hello"), ("empty", b"")):
                bad = Path(tmp) / f"{inst}-{dname}.fmu"
                bad.write_bytes(content)
                scenario = Path(tmp) / f"{inst}-{dname}.toml"
                scenario.write_text(f'[run]\nstop_time = 1.0\n[fmus]\n{inst} = "{bad}"\n')
                code, err = run_in_child(["export", "ssp", "--scenario", str(scenario), "--out",
                                          str(Path(tmp) / "x.ssp")])
                lines = err.strip().splitlines()
                ok = code == 2 and len(lines) == 1 and f"fmus.{inst}" in lines[0] and not (Path(tmp) / "x.ssp").exists()
                out.append(Verdict(f"export ssp, {inst} {dname}", "clean" if ok else "crashed", err[-200:]))
    return [_row("export: --param values a scenario refuses, export ssp with a broken FMU", out, lost=False)]


def fmi3_instantiated(quick: bool) -> list[Row]:
    """Every start value of every FMI 3.0 FMU read in state Instantiated; a calculated variable refused there."""
    import shutil as sh

    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave

    from cdpr_cosim.fmu.build import fmu_path

    out = []
    for name in ("cdpr_plant", "cdpr_controller", "cdpr_trajectory"):
        archive = fmu_path(name, fmi_version="3.0")
        md = read_model_description(str(archive))
        unzipped = extract(str(archive))
        try:
            fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName="probe")
            fmu.instantiate()
            for var in md.modelVariables:
                if var.type != "Float64" or var.causality == "independent":
                    continue
                n = math.prod(int(d.start) for d in var.dimensions) if var.dimensions else 1
                readable = var.causality in ("parameter", "input")
                try:
                    values = fmu.getFloat64([var.valueReference], n)
                    start = var.start.split() if isinstance(var.start, str) else [var.start]
                    ok = readable and values == [float(v) for v in start]
                    out.append(Verdict(f"{name}.{var.name}", "clean" if ok else "silent"))
                except FMICallException:
                    out.append(Verdict(f"{name}.{var.name}", "crashed" if readable else "clean"))
            fmu.freeInstance()
        finally:
            sh.rmtree(unzipped, ignore_errors=True)
    return [_row("FMI 3.0: every variable read in state Instantiated (start values only)", out, lost=False)]


def low_families(quick: bool) -> list[Row]:
    rows = []
    for name, family in FAMILIES.items():
        with tempfile.TemporaryDirectory() as tmp:
            try:
                verdicts = family(Path(tmp), quick)
            except Exception as exc:  # noqa: BLE001 (counted)
                verdicts = [Verdict(name, "crashed", f"{type(exc).__name__}: {exc}")]
        rows.append(_row(name, verdicts))
    return rows


def round2_rows(quick: bool) -> list[Row]:
    """Every row of the families of round two."""
    prepare_parent()
    rows: list[Row] = []
    for part in (scenario_keys, fmu_cache, sweeps, exports, fmi3_instantiated, low_families):
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            rows += part(quick)
        print(f"  ({part.__name__}: {time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return rows
