"""The families of hostile inputs (round two), each with many generated members, for
tests/test_reliability_low.py (a sample of every family; all of them under ``-m slow``) and
tests/reliability_table.py (all of them).

Every family is a function ``family(tmp, quick) -> list[Verdict]``: one verdict per member tried, ``clean``
(refused with one line, exit 2, or handled as documented), ``crashed`` (a signal, a traceback, an exit status
that means neither), ``lost`` (results that were complete before are gone or changed) or ``silent`` (nonsense
accepted without a word). Members run ``cdpr_cosim.cli.main`` in a forked child (tests/fuzz_cases.py), so a
crash of native code, a hang (an alarm ends the child) or a leaked traceback is seen, not suffered.
"""

from __future__ import annotations

import contextlib
import copy
import errno
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fuzz_cases import run_in_child

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


@dataclass(frozen=True)
class Verdict:
    member: str
    outcome: str  # clean | crashed | lost | silent
    detail: str = ""


def _refused(member: str, code: int, err: str, fragment: str = "") -> Verdict:
    """A member that must be refused: exit 2, exactly one line on stderr (containing ``fragment``), no
    traceback, no warning."""
    lines = err.strip().splitlines()
    if code < 0 or "Traceback" in err or code not in (0, 1, 2, 3, 4):
        return Verdict(member, "crashed", f"status {code}: {err.strip()[-300:]}")
    if code != 2:
        return Verdict(member, "silent", f"status {code}: {err.strip()[-300:]}")
    if len(lines) != 1 or fragment not in lines[0] or not lines[0].startswith("cdpr-cosim: error: "):
        return Verdict(member, "crashed", f"not one clean line: {err.strip()[-300:]}")
    return Verdict(member, "clean")


def _handled(member: str, code: int, err: str, allowed: tuple[int, ...] = (0, 1, 2, 3, 4)) -> Verdict:
    """A member that may run or be refused, but never crash: an allowed status, no traceback, no warning, and a
    refusal (exit 2) of one line."""
    lines = err.strip().splitlines()
    if code < 0 or "Traceback" in err or code not in allowed:
        return Verdict(member, "crashed", f"status {code}: {err.strip()[-300:]}")
    if "Warning" in err:
        return Verdict(member, "crashed", f"a warning leaked: {err.strip()[-300:]}")
    if code == 2 and len(lines) != 1:
        return Verdict(member, "crashed", f"not one line: {err.strip()[-300:]}")
    return Verdict(member, "clean")


def _sample(items: list, quick: bool, n: int = 6) -> list:
    """Every item, or (quick) an evenly spread sample of n."""
    if not quick or len(items) <= n:
        return items
    step = len(items) / n
    return [items[int(k * step)] for k in range(n)]


def _base_run(tmp: Path) -> Path:
    """A complete short run (0.05 s) in ``tmp/base``, made once."""
    base = tmp / "base"
    if not (base / "run.json").is_file():
        (tmp / "base.toml").write_text("[run]\nstop_time = 0.05\n")
        code, err = run_in_child(["run", str(tmp / "base.toml"), "--out", str(base), "--quiet", "--no-plots",
                                  "--no-report"])
        assert code == 0, err
    return base


def _study(tmp: Path, scenario: Path) -> Path:
    path = tmp / "study.toml"
    path.write_text(f"[study]\nscenario = '{scenario}'\nreference = 'finest'\nworkers = 0\n[steps]\n"
                    "values = [0.01]\n[stability]\nboundary = false\n[plots]\nenabled = false\n")
    return path


def _robustness(tmp: Path, scenario: Path) -> Path:
    path = tmp / "robust.toml"
    path.write_text(f"[study]\nscenario = '{scenario}'\n[[case]]\nname = 'a'\n")
    return path


# ------------------------------------------------------------------------------------------ user files

ENCODINGS: dict[str, Callable[[str], bytes]] = {
    "utf-16": lambda t: t.encode("utf-16"),
    "utf-16-le-bom": lambda t: b"\xff\xfe" + t.encode("utf-16-le"),
    "utf-16-be-bom": lambda t: b"\xfe\xff" + t.encode("utf-16-be"),
    "utf-16-le-no-bom": lambda t: t.encode("utf-16-le"),
    "utf-32": lambda t: t.encode("utf-32"),
    "latin-1": lambda t: (t.rstrip("\n") + "\n# caf\u00e9 \u00e0 l'ancre\n").encode("latin-1"),
    "cp1252-quotes": lambda t: t.encode("cp1252") + "# \u201cquoted\u201d\n".encode("cp1252"),
    "binary": lambda t: bytes(range(256)) * 4,
    "cut-multibyte": lambda t: t.encode() + "# \u00e9".encode()[:-1],
    "nul-bytes": lambda t: t.encode().replace(b"\n", b"\n\x00", 1),
}
TEXT = "[run]\nstop_time = 0.05\n"


def _loaders(tmp: Path) -> list[tuple[str, Callable[[Path], list[str]], str]]:
    """(verb, argv for a user file at a path, what the file is) of every command that reads a user file."""
    good = tmp / "good.toml"
    good.write_text(TEXT)
    return [
        ("run", lambda p: ["run", str(p), "--out", str(tmp / "o"), "--quiet", "--no-plots"], "scenario"),
        ("sweep", lambda p: ["sweep", str(p), "--out", str(tmp / "o"), "--quiet"], "study"),
        ("robustness", lambda p: ["robustness", str(p), "--out", str(tmp / "o")], "study"),
        ("stability", lambda p: ["stability", str(p), "--out", str(tmp / "o")], "scenario"),
        ("sway", lambda p: ["sway", str(p), "--out", str(tmp / "o")], "scenario"),
        ("export-ssp", lambda p: ["export", "ssp", "--scenario", str(p), "--out", str(tmp / "o.ssp")], "scenario"),
        ("replay", lambda p: ["replay", str(p), "--out", str(tmp / "o")], "run.json"),
    ]


def encodings(tmp: Path, quick: bool) -> list[Verdict]:
    """Scenario, study and robustness files and run.json in encodings other than UTF-8."""
    out = []
    for verb, argv, _what in _sample(_loaders(tmp), quick, 3):
        for name, encode in _sample(list(ENCODINGS.items()), quick, 4):
            path = tmp / f"{verb}-{name}.toml"
            path.write_bytes(encode(TEXT if verb != "replay" else '{"status": "completed"}'))
            code, err = run_in_child(argv(path), timeout=60)
            out.append(_refused(f"{verb} {name}", code, err, str(path)))
    return out


def nesting(tmp: Path, quick: bool) -> list[Verdict]:
    """Arrays, inline tables and table headers nested 100 to 100000 deep, in TOML and in run.json."""
    out = []
    shapes = {
        "array": lambda d: "[run]\nstop_time = " + "[" * d + "1" + "]" * d + "\n",
        "inline-table": lambda d: "run = " + "{a = " * d + "1" + "}" * d + "\n",
        "header": lambda d: "[" + ".".join(["a"] * d) + "]\n",
        "dotted-key": lambda d: ".".join(["a"] * d) + " = 1\n",
    }
    depths = [100, 1000, 10000, 100000]
    for verb, argv, _what in _sample(_loaders(tmp)[:3], quick, 2):
        for shape, text in _sample(list(shapes.items()), quick, 2):
            for depth in _sample(depths, quick, 2):
                path = tmp / f"{verb}-{shape}-{depth}.toml"
                path.write_text(text(depth))
                code, err = run_in_child(argv(path), timeout=60)
                out.append(_refused(f"{verb} {shape} {depth}", code, err, str(path)))
    base = _base_run(tmp)
    for depth in _sample(depths, quick, 2):
        d = tmp / f"deep-json-{depth}"
        shutil.copytree(base, d, dirs_exist_ok=True)
        (d / "run.json").write_text("[" * depth + "]" * depth)
        for verb in (["replay", str(d / "run.json"), "--out", str(d / "r")], ["analyze", str(d)]):
            code, err = run_in_child(verb, timeout=60)
            out.append(_refused(f"{verb[0]} json {depth}", code, err))
    return out


def special_files(tmp: Path, quick: bool) -> list[Verdict]:
    """A FIFO, devices, a directory, a dangling symlink given where a user file is read."""
    fifo = tmp / "fifo.toml"
    if not fifo.exists():
        os.mkfifo(fifo)
    (tmp / "adir.toml").mkdir(exist_ok=True)
    dangling = tmp / "dangling.toml"
    if not dangling.is_symlink():
        dangling.symlink_to(tmp / "nowhere.toml")
    specials = [fifo, Path("/dev/zero"), Path("/dev/urandom"), Path("/dev/null"), tmp / "adir.toml", dangling]
    out = []
    for verb, argv, _what in _sample(_loaders(tmp), quick, 3):
        for path in _sample(specials, quick, 3):
            code, err = run_in_child(argv(path), timeout=30)  # a FIFO read would block: the alarm ends it
            out.append(_refused(f"{verb} {path.name}", code, err, str(path)))
    base = _base_run(tmp)
    for path in _sample(specials[:3], quick, 2):
        d = tmp / f"special-run-{path.name}"
        shutil.copytree(base, d, dirs_exist_ok=True)
        (d / "run.json").unlink()
        (d / "run.json").symlink_to(path)
        code, err = run_in_child(["analyze", str(d)], timeout=30)
        out.append(_refused(f"analyze run.json -> {path.name}", code, err))
    return out


def _record_mutations(record: dict) -> list[tuple[str, str]]:
    text = json.dumps(record)
    out = [("empty", ""), ("truncated", text[: len(text) // 2]), ("list", "[]"), ("null", "null"),
           ("bigint", '{"rows": ' + "9" * 5000 + "}"), ("nan-rows", text.replace('"rows": ', '"rows": NaN, "x": '))]
    for key in sorted(record):
        r = copy.deepcopy(record)
        del r[key]
        out.append((f"del-{key}", json.dumps(r)))
        for value in (None, 1, "x", [], {}, 2**64, -1, 1e308, True):
            r = copy.deepcopy(record)
            r[key] = value
            out.append((f"{key}={value!r}", json.dumps(r)))
    for key in ("file", "name", "effective"):
        for value in (None, 1, [], {}, "x"):
            r = copy.deepcopy(record)
            r["scenario"][key] = value
            out.append((f"scenario.{key}={value!r}", json.dumps(r)))
    for inst in record["fmus"]:
        for value in (None, 1, [], {}, {"path": 1}, {"path": "/nonexistent.fmu", "sha256": "x"}):
            r = copy.deepcopy(record)
            r["fmus"][inst] = value
            out.append((f"fmus.{inst}={value!r}", json.dumps(r)))
    return out


def _csv_mutations(csv: bytes) -> list[tuple[str, bytes]]:
    lines = csv.split(b"\n")
    return [("empty", b""), ("truncated", csv[: len(csv) // 2]), ("header-only", lines[0] + b"\n"),
            ("garbage", bytes(range(256)) * 8), ("text", csv.replace(b"0.0", b"abc", 5)),
            ("nan", csv.replace(b"0.0", b"nan", 5)), ("inf", csv.replace(b"0.0", b"inf", 5)),
            ("utf16", csv.decode().encode("utf-16")), ("short-row", b"\n".join(lines[:3] + [b"1,2"] + lines[4:])),
            ("extra-col", b"\n".join([lines[0] + b",extra"] + lines[1:])),
            ("dup-header", b"\n".join([lines[0].replace(b"plant.x", b"plant.y")] + lines[1:])),
            ("huge-number", csv.replace(b"0.0", b"1e999", 3)), ("no-newline", csv.rstrip(b"\n")),
            ("crlf", csv.replace(b"\n", b"\r\n"))]


def malformed_runs(tmp: Path, quick: bool) -> list[Verdict]:
    """run.json and results.csv damaged in every entry and many ways, given to replay, analyze and report.
    The run directory the damaged copy came from must stay intact (nothing writes into it)."""
    base = _base_run(tmp)
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in base.iterdir() if p.is_file()}
    record = json.loads((base / "run.json").read_text())
    cases = [("json", m, c.encode()) for m, c in _record_mutations(record)]
    cases += [("csv", m, c) for m, c in _csv_mutations((base / "results.csv").read_bytes())]
    out = []
    for n, (kind, member, content) in enumerate(_sample(cases, quick, 10)):
        d = tmp / f"mal-{n}"
        shutil.copytree(base, d, dirs_exist_ok=True)
        (d / ("run.json" if kind == "json" else "results.csv")).write_bytes(content)
        for verb in (["replay", str(d / "run.json"), "--out", str(d / "rp"), "--quiet"],
                     ["analyze", str(d), "--out", str(d / "an")], ["report", str(d), "--no-frames"]):
            code, err = run_in_child(verb, timeout=120)
            out.append(_handled(f"{verb[0]} {kind} {member}", code, err))
        shutil.rmtree(d, ignore_errors=True)
    after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in base.iterdir() if p.is_file()}
    if after != before:
        out.append(Verdict("the run the copies came from", "lost", f"{before} -> {after}"))
    return out


# ------------------------------------------------------------------------------------------ the command line

#: (argv before the value, option) of every number option or argument; "{tmp}" is filled in
NUMBER_OPTIONS = [
    ("workspace --spacing", ["workspace", "--out", "{tmp}/w", "--spacing"]),
    ("workspace --z", ["workspace", "--out", "{tmp}/w", "--z"]),
    ("workspace --gamma", ["workspace", "--out", "{tmp}/w", "--gamma"]),
    ("zero-dynamics x", ["zero-dynamics"]),
    ("zero-dynamics --duration", ["zero-dynamics", "1", "1", "1", "--duration"]),
    ("zero-dynamics --amplitude", ["zero-dynamics", "1", "1", "1", "--amplitude"]),
    ("analyze --clearance", ["analyze", "{base}", "--out", "{tmp}/a", "--clearance"]),
    ("sway --window", ["sway", "{scenario}", "--out", "{tmp}/s", "--window"]),
    ("sweep --workers", ["sweep", "{study}", "--out", "{tmp}/sw", "--workers"]),
    ("run --step", ["run", "{scenario}", "--out", "{tmp}/r", "--no-plots", "--step"]),
    ("run --seed", ["run", "{scenario}", "--out", "{tmp}/r", "--no-plots", "--seed"]),
    ("equilibria x", ["equilibria"]),
    ("stability --step", ["stability", "{scenario}", "--out", "{tmp}/st", "--step"]),
    ("animate --fps", ["animate", "{base}", "--out", "{tmp}/a.html", "--fps"]),
    ("animate --speed", ["animate", "{base}", "--out", "{tmp}/a.html", "--speed"]),
    ("animate --magnify", ["animate", "{base}", "--out", "{tmp}/a.html", "--magnify"]),
    ("closed-loop-modes --step", ["closed-loop-modes", "1", "1", "1", "--step"]),
]
BAD_NUMBERS = ["nan", "inf", "-inf", "0", "-1", "1e308", "-1e308", "x", "", "1e-400", "0x10", "18446744073709551617"]
#: values that a member may accept (a zero seed, a zero --workers: in this process, a tiny step refused later...)
ACCEPTABLE = {("run --seed", "0"), ("sweep --workers", "0"), ("workspace --gamma", "0"), ("workspace --gamma", "-1"),
              ("zero-dynamics x", "0"), ("zero-dynamics x", "-1"), ("equilibria x", "0"), ("equilibria x", "-1"),
              ("animate --fps", "1e-400"), ("run --seed", "18446744073709551617"), ("workspace --gamma", "1e-400"),
              ("zero-dynamics x", "1e-400"), ("equilibria x", "1e-400"),
              ("sweep --workers", "18446744073709551617")}


def cli_numbers(tmp: Path, quick: bool) -> list[Verdict]:
    """Non-finite, non-positive, huge and malformed numbers for every number option of the command line."""
    base = _base_run(tmp)
    scenario = tmp / "base.toml"
    study = _study(tmp, scenario)
    fill = {"{tmp}": str(tmp), "{base}": str(base), "{scenario}": str(scenario), "{study}": str(study)}
    out = []
    for name, prefix in _sample(NUMBER_OPTIONS, quick, 5):
        for value in _sample(BAD_NUMBERS, quick, 4):
            argv = [fill.get(a, a.replace("{tmp}", str(tmp))) for a in prefix] + [value]
            if name in ("zero-dynamics x", "equilibria x"):
                argv += ["1", "1"]
            code, err = run_in_child(argv, timeout=120)
            if (name, value) in ACCEPTABLE:
                out.append(_handled(f"{name} {value!r}", code, err))
            else:
                out.append(_refused(f"{name} {value!r}", code, err))
    return out


def resources(tmp: Path, quick: bool) -> list[Verdict]:
    """Requests that would take gigabytes or hours: refused within seconds."""
    long_run = tmp / "long.toml"
    long_run.write_text("[run]\nstop_time = 1000000.0\nstep = 0.001\n")
    members = [
        ("workspace --spacing 1e-4", ["workspace", "--out", str(tmp / "w"), "--spacing", "1e-4"]),
        ("workspace --spacing 1e-3", ["workspace", "--out", str(tmp / "w"), "--spacing", "1e-3"]),
        ("workspace --spacing 5e-3", ["workspace", "--out", str(tmp / "w"), "--spacing", "5e-3"]),
        ("zero-dynamics --duration 1e9", ["zero-dynamics", "1", "1", "1", "--duration", "1e9"]),
        ("zero-dynamics --duration 1e5", ["zero-dynamics", "1", "1", "1", "--duration", "1e5"]),
        ("run 1e9 steps", ["run", str(long_run), "--out", str(tmp / "r"), "--no-plots"]),
        ("run --step 1e-9", ["run", str(tmp / "base.toml"), "--out", str(tmp / "r"), "--no-plots", "--step", "1e-9"]),
    ]
    (tmp / "base.toml").write_text("[run]\nstop_time = 0.05\n")
    for count in ("100000000", "1000000", "1001"):
        path = tmp / f"study-{count}.toml"
        path.write_text(f"[study]\nscenario = 'base.toml'\nreference = 'finest'\n[steps]\nmin = 0.001\nmax = 0.05\n"
                        f"count = {count}\n")
        members.append((f"sweep count {count}", ["sweep", str(path), "--out", str(tmp / "s")]))
    out = []
    for name, argv in _sample(members, quick, 4):
        t0 = time.monotonic()
        code, err = run_in_child(argv, timeout=60)
        verdict = _refused(name, code, err)
        if verdict.outcome == "clean" and time.monotonic() - t0 > 30:
            verdict = Verdict(name, "crashed", f"took {time.monotonic() - t0:.0f} s to refuse")
        out.append(verdict)
    return out


def broken_pipe(tmp: Path, quick: bool) -> list[Verdict]:
    """stdout closed by its reader before the command writes (``cdpr-cosim ... | head -c 0``): a quiet end,
    141 (or 0 where argparse itself drops the output of --help), no traceback."""
    (tmp / "base.toml").write_text("[run]\nstop_time = 0.05\n")
    members = [("run", ["run", str(tmp / "base.toml"), "--out", str(tmp / "r"), "--quiet", "--no-plots"]),
               ("zero-dynamics", ["zero-dynamics", "1", "1", "1", "--no-check"]),
               ("equilibria", ["equilibria", "1", "1", "1"]),
               ("workspace", ["workspace", "--out", str(tmp / "w"), "--spacing", "0.5"]),
               ("build --help", ["build", "--help"])]
    out = []
    for name, argv in _sample(members, quick, 3):
        read, write = os.pipe()
        os.close(read)  # nobody will ever read
        proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", *argv], stdout=write, stderr=subprocess.PIPE,
                              text=True, env=ENV, cwd=ROOT, timeout=300)
        os.close(write)
        ok = proc.returncode in (0, 141) and "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
        out.append(Verdict(name, "clean" if ok else "crashed", f"status {proc.returncode}: {proc.stderr[-300:]}"))
    return out


#: when a plotting member sends its SIGTERM: seconds after the commit (run.json in place), or a burst of them
PLOT_SIGNALS: list[float | str] = [0.0, 0.002, "burst", 0.01, 0.05, 0.2, 0.5, 1.0, 1.5, 2.0, 3.0]


def plotting_sigterm(tmp: Path, quick: bool) -> list[Verdict]:
    """SIGTERM right after the commit, while the plots of a complete run are drawn, after them (as the process
    ends), or every 5 ms from the commit on: exit 130 with a message, or 0 when the plots were done first; never
    death by the signal; the run's files intact."""
    (tmp / "plot.toml").write_text("[run]\nstop_time = 2.0\n")
    out = []
    for when in _sample(PLOT_SIGNALS, quick, 4):
        member = f"SIGTERM {when} s after the commit" if when != "burst" else "SIGTERM every 5 ms from the commit on"
        d = tmp / f"plots-{when}"
        proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", "run", str(tmp / "plot.toml"), "--out",
                                 str(d), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=ENV, cwd=ROOT)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (d / "run.json").is_file() and proc.poll() is None:
            time.sleep(0.001)
        if when == "burst":
            while proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGTERM)
                time.sleep(0.005)
        else:
            time.sleep(when)
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        try:
            record = json.loads((d / "run.json").read_text())
            intact = hashlib.sha256((d / "results.csv").read_bytes()).hexdigest() == record["results_sha256"]
        except (OSError, ValueError, KeyError):
            intact = False
        if not intact:
            out.append(Verdict(member, "lost", err[-300:]))
        elif proc.returncode == 0:  # the plots were done before the signal came: nothing to interrupt
            out.append(Verdict(member, "clean", "finished first"))
        else:
            ok = proc.returncode == 130 and "results in" in err and "are complete" in err and "Traceback" not in err
            out.append(Verdict(member, "clean" if ok else "crashed", f"status {proc.returncode}: {err[-300:]}"))
    return out


#: (verb, signal) of the multi-run family: commands that run several co-simulations in turn
STUDY_SIGNALS = [(verb, sig) for verb in ("robustness", "sway", "multirate") for sig in ("SIGTERM", "SIGINT")]


def study_signals(tmp: Path, quick: bool) -> list[Verdict]:
    """SIGTERM or Ctrl-C 4 s into a command that runs several co-simulations in turn: it ends (exit 130, one line,
    no traceback), never goes on with the next run; a robustness study writes the tables of the cases done,
    saying so."""
    (tmp / "sig-long.toml").write_text("[run]\nstop_time = 9000.0\nrecord_every = 100\n[trajectory]\n"
                                       "duration = 2.0\nend = [1.2, 1.2, 1.1, 0.0]\n")
    (tmp / "sig-short.toml").write_text("[run]\nstop_time = 2.0\n[trajectory]\nduration = 2.0\n"
                                        "end = [1.2, 1.2, 1.1, 0.0]\n")
    (tmp / "sig-study.toml").write_text("[study]\nname = 'sig'\nscenario = 'sig-short.toml'\n[random]\n"
                                        "draws = 300\nseed = 1\npayload_mass_scale = [0.9, 1.1]\n")
    out = []
    for verb, name in _sample(STUDY_SIGNALS, quick, 4):
        d = tmp / f"sig-{verb}-{name}"
        args = {"robustness": [str(tmp / "sig-study.toml")], "sway": [str(tmp / "sig-long.toml")] * 2,
                "multirate": [str(tmp / "sig-long.toml"), "--steps", "2"]}[verb]
        proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", verb, *args, "--out", str(d)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
        time.sleep(4.0)
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(getattr(signal, name))
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            out.append(Verdict(f"{name} to {verb}", "silent", "went on for 2 minutes after the signal"))
            continue
        lines = err.strip().splitlines()
        ok = proc.returncode == 130 and "Traceback" not in err and lines and lines[-1].startswith(
            "cdpr-cosim: interrupted")
        member = f"{name} to {verb}"
        if verb == "robustness" and ok and "the tables in" in err:
            md = d / "robustness.md"
            if not (md.is_file() and "**Interrupted (" in md.read_text()):
                out.append(Verdict(member, "lost", "the tables of the cases done are missing"))
                continue
        out.append(Verdict(member, "clean" if ok else "crashed", f"status {proc.returncode}: {err[-300:]}"))
    return out


# ------------------------------------------------------------------------------------------ in this process

#: stand-in compilers (sh scripts) for the full-disk family: each writes its temporary files where gcc does
#: ($TMPDIR), then fails as a compiler on a full disk does, dies outright, or (slow) waits to be interrupted
FAKE_COMPILERS = {
    "the compiler, its disk full": 'echo "cc1: fatal error: cannot write: No space left on device" >&2\nexit 1\n',
    "the compiler, killed": "kill -9 $$\n",
    "slow": 'touch "$CDPR_TEST_MARK"\nsleep 60 &\nwait\n',
}


def _fake_compiler(tmp: Path, kind: str) -> Path:
    path = tmp / f"fake-cc-{kind.split()[-1]}"
    path.write_text('#!/bin/sh\nt="${TMPDIR:-/tmp}"\necho partial > "$t/ccFAKE$$.s"\necho partial > "$t/ccFAKE$$.o"\n'
                    + FAKE_COMPILERS[kind])
    path.chmod(0o755)
    return path


def _leftovers(*dirs: Path) -> list[str]:
    """Every entry under ``dirs`` that a build may not leave: anything at all but sealed cache entries."""
    left = []
    for d in dirs:
        for p in sorted(d.rglob("*")) if d.is_dir() else []:
            sealed = p.suffix in (".fmu", ".so") and p.with_name(p.name + ".sha256").is_file()
            if not sealed and not (p.name.endswith(".sha256") and p.with_name(p.name[:-7]).is_file()):
                left.append(str(p.relative_to(d.parent)))
    return left


def full_disk(tmp: Path, quick: bool) -> list[Verdict]:
    """ENOSPC at every kind of write of an export (FMU and SSP), a build, the FMU cache and the native loop's
    build: zip writes, flushes, copies, text files, renames, the private build directory itself, and the
    compiler (failing for a full disk, or killed, with its .s and .o files written). Then a SIGTERM to
    ``build`` and ``export`` while the compiler runs. Every one: a one-line error (the native loop: no library,
    the Python engine is used), nothing where the output goes, nothing left in the cache, in the temporary
    directory (a private one, so that other processes' files in /tmp cannot be taken for ours) or anywhere."""
    import tempfile
    import zipfile
    from pathlib import Path as _Path
    from unittest import mock

    from cdpr_cosim.cosim import native
    from cdpr_cosim.errors import UserError
    from cdpr_cosim.fmu.build import build_fmu, fmu_path
    from cdpr_cosim.fmu.export import export_fmu
    from cdpr_cosim.scenario.schema import Scenario
    from cdpr_cosim.ssp.write import export_ssp

    calls = []

    def enospc(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        calls.append(1)
        raise OSError(errno.ENOSPC, "No space left on device")

    targets: dict[str, tuple[object, str] | str] = {
        "zip write": (zipfile.ZipFile, "writestr"),
        "fsync": (os, "fsync"),
        "copy of a source": (shutil, "copyfile"),
        "a text file": (_Path, "write_text"),
        "the rename into place": (os, "replace"),
        "the build directory": (tempfile, "mkdtemp"),
        "the compiler, its disk full": "cc",
        "the compiler, killed": "cc",
    }
    actions: dict[str, Callable[[Path], object]] = {
        "export": lambda out: export_fmu("cdpr_trajectory", out / "t.fmu"),
        "export 3.0": lambda out: export_fmu("cdpr_controller", out / "c.fmu", "3.0"),
        "build": lambda out: build_fmu("cdpr_trajectory", out / "t.fmu"),
        "cache": lambda out: fmu_path("cdpr_trajectory"),
        "native loop": lambda out: native._build(),
        "export ssp": lambda out: export_ssp(Scenario(stop_time=1.0), out / "s.ssp"),
    }
    out = []
    members = [(t, a) for t in targets for a in actions if a != "export ssp" or isinstance(targets[t], str)]
    for n, (tname, aname) in enumerate(_sample(members, quick, 6)):
        d, cache, scratch = tmp / f"disk-{n}", tmp / f"cache-{n}", tmp / f"scratch-{n}"
        for x in (d, scratch):
            x.mkdir()
        member = f"{aname}, ENOSPC at {tname}"
        target = targets[tname]
        calls.clear()
        env = {"CDPR_COSIM_CACHE": str(cache), "TMPDIR": str(scratch)}
        with contextlib.ExitStack() as stack:
            if isinstance(target, str):
                env["CC"] = str(_fake_compiler(tmp, tname))
            stack.enter_context(mock.patch.dict(os.environ, env))
            stack.enter_context(mock.patch.object(tempfile, "tempdir", str(scratch)))
            if not isinstance(target, str):
                stack.enter_context(mock.patch.object(*target, enospc))
            try:
                value = actions[aname](d)
                if aname == "native loop" and value is None:
                    verdict = Verdict(member, "clean", "no native loop (the Python engine)")
                elif not calls and not isinstance(target, str):  # that write is not part of this action
                    verdict = Verdict(member, "clean", f"not reached: {value}")
                else:
                    verdict = Verdict(member, "silent", f"no error: {value}")
            except UserError as exc:
                verdict = Verdict(member, "clean" if "\n" not in str(exc) else "crashed", str(exc))
            except Exception as exc:  # noqa: BLE001 (counted)
                verdict = Verdict(member, "crashed", f"{type(exc).__name__}: {exc}")
        left = _leftovers(d, cache, scratch)
        if left and verdict.outcome == "clean":
            verdict = Verdict(member, "crashed", f"left behind: {left}")
        out.append(verdict)
    for n, verb in enumerate(_sample(["build", "export", "export 3.0", "export ssp"], quick, 2)):
        out.append(_sigterm_mid_build(tmp / f"term-{n}", verb))
    return out


def _default_sigterm() -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _sigterm_mid_build(tmp: Path, verb: str) -> Verdict:
    """SIGTERM to ``cdpr-cosim build`` / ``export`` while its compiler runs (a stand-in that has written its
    temporary files and waits, in a child of its own): exit 130 with one line, nothing left anywhere, no
    compiler process left running."""
    tmp.mkdir()
    d, cache, scratch = tmp / "out", tmp / "cache", tmp / "scratch"
    scratch.mkdir()
    mark = tmp / "compiler-started"
    argv = {"build": ["build", "--out", str(d)],
            "export": ["export", "trajectory", "--out", str(d / "t.fmu")],
            "export 3.0": ["export", "controller", "--fmi", "3.0", "--out", str(d / "c.fmu")],
            "export ssp": ["export", "ssp", "--scenario", str(tmp / "s.toml"), "--out", str(d / "s.ssp")]}[verb]
    (tmp / "s.toml").write_text("[run]\nstop_time = 1.0\n")
    env = {**ENV, "CC": str(_fake_compiler(tmp, "slow")), "CDPR_COSIM_CACHE": str(cache), "TMPDIR": str(scratch),
           "CDPR_TEST_MARK": str(mark)}
    proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
                            preexec_fn=_default_sigterm)  # whatever this process's own disposition is
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not mark.exists() and proc.poll() is None:
        time.sleep(0.01)
    time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        return Verdict(f"SIGTERM to {verb} mid-compile", "crashed", "still running 60 s after the SIGTERM")
    member = f"SIGTERM to {verb} mid-compile"
    lines = err.strip().splitlines()
    if proc.returncode != 130 or "Traceback" in err or len(lines) != 1 or "interrupted" not in lines[0]:
        return Verdict(member, "crashed", f"status {proc.returncode}: {err[-300:]}")
    time.sleep(0.5)
    running = [p for p in Path("/proc").iterdir() if p.name.isdigit() and _environ_has(p, str(mark))]
    left = _leftovers(d, cache, scratch)
    if left or running:
        return Verdict(member, "crashed", f"left behind: {left}, processes {[p.name for p in running]}")
    return Verdict(member, "clean")


def _environ_has(proc_dir: Path, text: str) -> bool:
    try:
        return text.encode() in (proc_dir / "environ").read_bytes()
    except OSError:
        return False


def self_loops(tmp: Path, quick: bool) -> list[Verdict]:
    """[[connection]] entries that feed an output back into an input of the same instance: an algebraic loop
    (an output that depends directly on the input) must be warned about, on stderr and in run.json's log."""
    loops = [(f"controller.tension[{i}]", f"controller.{v}", True) for i in (1, 4) for v in ("x", "vz", "gamma")]
    loops += [("plant.x", "plant.tension[1]", False), ("plant.z", "plant.tension[4]", False)]
    out = []
    for n, (src, dst, algebraic) in enumerate(_sample(loops, quick, 3)):
        path = tmp / f"loop-{n}.toml"
        path.write_text(f"[run]\nstop_time = 0.05\n[[connection]]\nfrom = '{src}'\nto = '{dst}'\n")
        code, err = run_in_child(["run", str(path), "--out", str(tmp / f"loop-{n}"), "--quiet", "--no-plots",
                                  "--no-report"], timeout=120)
        if code < 0 or "Traceback" in err:
            out.append(Verdict(f"{src} -> {dst}", "crashed", err[-300:]))
            continue
        try:
            log = json.loads((tmp / f"loop-{n}" / "run.json").read_text())["log"]
        except (OSError, ValueError, KeyError):
            log = []
        warned = "algebraic self-loop" in err and any(e.get("category") == "wiring" for e in log)
        if algebraic:
            out.append(Verdict(f"{src} -> {dst}", "clean" if warned else "silent", err[-300:]))
        else:
            out.append(Verdict(f"{src} -> {dst} (through the state)", "clean" if not warned else "crashed", err))
    return out


NAMES = ["../../../../tmp/x", "..", ".", "a/b", "a\\b", "x\u0000y", " x", "x ", "x" * 300, "\u00e9" * 150,
         "line\nbreak", "tab\tname", "", "   ", "/abs", "~/x"]


def names(tmp: Path, quick: bool) -> list[Verdict]:
    """Every name that becomes a directory (run.name, study.name, a robustness study's name) under one rule."""
    (tmp / "base.toml").write_text("[run]\nstop_time = 0.05\n")
    out = []
    for name in _sample(NAMES, quick, 5):
        quoted = json.dumps(name)  # a TOML basic string is a JSON string
        files = [("run.name", tmp / "n-run.toml", f"[run]\nname = {quoted}\nstop_time = 0.05\n", "run"),
                 ("study.name", tmp / "n-study.toml", f"[study]\nname = {quoted}\nscenario = 'base.toml'\n"
                  "reference = 'finest'\n[steps]\nvalues = [0.01]\n", "sweep"),
                 ("robustness study.name", tmp / "n-rob.toml", f"[study]\nname = {quoted}\nscenario = 'base.toml'\n"
                  "[[case]]\nname = 'a'\n", "robustness")]
        for key, path, text, verb in files:
            path.write_text(text)
            # no --out: the name makes the path (results/<name> under tmp, if it were ever accepted)
            code, err = run_in_child([verb, str(path)], timeout=60, cwd=tmp)
            out.append(_refused(f"{key} {name[:20]!r}", code, err, "name"))
    return out


FAMILIES: dict[str, Callable[[Path, bool], list[Verdict]]] = {
    "user files in other encodings (UTF-16, Latin-1, binary ...)": encodings,
    "user files nested 100 to 100000 deep (TOML, run.json)": nesting,
    "a FIFO, a device, a directory or a dangling link as a user file": special_files,
    "malformed run.json / results.csv to replay, analyze, report": malformed_runs,
    "non-finite, non-positive, huge numbers on the command line": cli_numbers,
    "requests of gigabytes or hours (workspace, zero-dynamics, sweeps)": resources,
    "a broken stdout pipe": broken_pipe,
    "SIGTERM while the plots are drawn": plotting_sigterm,
    "SIGTERM or Ctrl-C to a command of several runs (robustness, sway, multirate)": study_signals,
    "a full disk (ENOSPC) during export, build, the FMU cache": full_disk,
    "algebraic self-loops in [[connection]]": self_loops,
    "names that become paths (run, study, robustness)": names,
}


def counts(verdicts: list[Verdict]) -> tuple[int, int, int, int, int]:
    """(tried, clean, crashed, lost, silent)."""
    c = {k: sum(v.outcome == k for v in verdicts) for k in ("clean", "crashed", "lost", "silent")}
    return len(verdicts), c["clean"], c["crashed"], c["lost"], c["silent"]

