"""The benchmark's harness: its settings, how a block is measured, how a case runs in a fresh subprocess, the
interleaved repeats, and what the record says of the machine and the software.

Shared by ``benchmarks/run.py`` (every case through :func:`run_child`, measured by :class:`Measure`) and
``benchmarks/sweep_efficiency.py`` (its runs measured by :class:`Measure`, the machine by :func:`machine_info`).
Nothing here touches the master's internals (those are in ``benchmarks/plans.py``).

Conventions: times are wall-clock seconds (``time.perf_counter``) unless named cpu (user + system time of the
process, all threads); memory in MB (2**20 bytes).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
#: the script every case's subprocess runs (``run.py --child SPEC``)
ENTRY = ROOT / "benchmarks" / "run.py"
SCENARIO = ROOT / "scenarios" / "paper_nominal.toml"
#: where the nominal scenario's platform ends [m]
TARGET = (2.0, 2.0, 1.5)
#: default configuration, the one the headline ratios use
OURS = "ours_gs_native"
STEP = 1e-3  # the nominal scenario's exchange step [s]
THREAD_ENV = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}

# --------------------------------------------------------------------------------------------- measuring


def _status_kb(field: str) -> int | None:
    """A ``Vm*`` field of /proc/self/status in kB (None where there is no /proc)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS mark (VmHWM) to the current RSS (Linux: ``5`` > /proc/self/clear_refs)."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


class Measure:
    """Times a block: wall and CPU seconds, the block's peak RSS growth [MB] and, while tracemalloc traces,
    the peak of Python-side allocations during the block [MB]."""

    def __enter__(self) -> Measure:
        self.tracing = tracemalloc.is_tracing()
        if self.tracing:
            tracemalloc.reset_peak()
            self._traced0 = tracemalloc.get_traced_memory()[0]
        self._hwm_reset = _reset_peak_rss()
        self._rss0 = _status_kb("VmRSS")
        self._ru0 = resource.getrusage(resource.RUSAGE_SELF)
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall = time.perf_counter() - self._t0
        ru = resource.getrusage(resource.RUSAGE_SELF)
        self.cpu = (ru.ru_utime - self._ru0.ru_utime) + (ru.ru_stime - self._ru0.ru_stime)
        hwm = _status_kb("VmHWM")
        self.rss_growth_mb = (hwm - self._rss0) / 1024 if self._hwm_reset and hwm and self._rss0 else None
        self.traced_peak_mb = ((tracemalloc.get_traced_memory()[1] - self._traced0) / 2**20
                               if self.tracing else None)

    def as_dict(self, n_steps: int) -> dict:
        """The figures of a case: ``wall_s``, ``cpu_s`` [s] for ``n_steps`` exchange steps, and the memory [MB]."""
        return {"wall_s": self.wall, "cpu_s": self.cpu, "n_steps": n_steps, "rss_growth_mb": self.rss_growth_mb,
                "traced_peak_mb": self.traced_peak_mb}


def scenario(cfg: dict) -> Any:
    """The nominal scenario with the case's changes (``stop_time``, ``step``, ``integrator_step`` [s],
    ``algorithm``, ``engine``: those of the keys that ``cfg`` has; ``fmi = "3.0"``: the FMI 3.0 builds of the
    three FMUs; ``scenario_file``: another scenario instead of the nominal one, e.g. a robot file's)."""
    from cdpr_cosim.scenario.parse import load_scenario

    sc = load_scenario(cfg.get("scenario_file", SCENARIO))
    changes = {k: cfg[k] for k in ("stop_time", "step", "integrator_step", "algorithm", "engine") if k in cfg}
    if cfg.get("fmi", "2.0") != "2.0":
        from cdpr_cosim.fmu.build import fmu_path
        from cdpr_cosim.system.robot_loop import FMU_NAMES

        changes["fmus"] = {inst: fmu_path(name, fmi_version=cfg["fmi"]) for inst, name in FMU_NAMES.items()}
    return replace(sc, **changes)


def final_error(xyz: Any) -> float:
    """Distance [m] of a final position (x, y, z) [m] from the scenario's target."""
    return math.dist([float(v) for v in xyz], TARGET)


# --------------------------------------------------------------------------------------------- subprocesses


def child_env(limit_threads: bool) -> dict[str, str]:
    """This process's environment with the repository first on PYTHONPATH and, if ``limit_threads``, the BLAS
    and OpenMP thread pools at one thread (:data:`THREAD_ENV`)."""
    env = dict(os.environ)
    if limit_threads:
        env.update(THREAD_ENV)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


def run_child(spec: dict, timeout: float = 1800.0) -> dict:
    """Run one case (``spec``: ``{"case": name, "cfg": {...}, "tracemalloc": bool}``) in a fresh subprocess
    of ``run.py --child``; its result dict, read from the subprocess's last ``RESULT`` line."""
    proc = subprocess.run([sys.executable, str(ENTRY), "--child", json.dumps(spec)],
                          capture_output=True, text=True, env=child_env(True), timeout=timeout, cwd=str(ROOT))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
        raise RuntimeError(f"benchmark case {spec['case']} {spec['cfg']} failed (exit {proc.returncode}):\n{tail}")
    return json.loads(lines[-1][len("RESULT "):])


def measure_interleaved(labels: dict[str, tuple[str, dict, str]], studies: dict[str, dict], repeats: int,
                        quick: bool) -> tuple[dict[str, list[dict]], dict[str, list[dict]], dict[str, Any]]:
    """Every labelled case and every study, ``repeats`` times, interleaved (A B C ... A B C ...), one fresh
    subprocess each; the substep study at most 3 times. Then one more untimed pass of the cases under
    tracemalloc (in ``quick`` mode only ours, libcosim and the FMPy loop). Returns the raw results per
    label, per study, and the traced Python-allocation peaks [MB] per label."""
    raw: dict[str, list[dict]] = {k: [] for k in labels}
    extra_raw: dict[str, list[dict]] = {name: [] for name in studies}
    for rep in range(repeats):
        for label, (case, cfg, _) in labels.items():
            spec = {"case": case, "cfg": dict(cfg, verify=(rep == 0))}
            result = run_child(spec)
            raw[label].append(result)
            print(f"  [{rep + 1}/{repeats}] {label:20s} {result['wall_s'] / result['n_steps'] * 1e6:9.2f} us/step",
                  flush=True)
        for name, cfg in studies.items():
            if name != "substeps" or rep < 3:
                extra_raw[name].append(run_child({"case": name, "cfg": cfg}))
                print(f"  [{rep + 1}/{repeats}] study {name} done", flush=True)
    # Python-side allocation peaks: one more untimed pass of every case under tracemalloc
    traced = {}
    for label, (case, cfg, _) in labels.items():
        if quick and label not in (OURS, "libcosim", "fmpy_loop"):
            continue
        traced[label] = run_child({"case": case, "cfg": dict(cfg), "tracemalloc": True}).get("traced_peak_mb")
    return raw, extra_raw, traced


def sweep_efficiency(quick: bool) -> dict:
    """benchmarks/sweep_efficiency.py with its defaults, when it exists (not in --quick mode)."""
    script = ROOT / "benchmarks" / "sweep_efficiency.py"
    if not script.is_file():
        return {"available": False, "efficiency": None,
                "note": "benchmarks/sweep_efficiency.py does not exist yet"}
    if quick:
        return {"available": True, "efficiency": None, "note": "not run in --quick mode"}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep.json"
        proc = subprocess.run([sys.executable, str(script), "--out", str(out)], capture_output=True, text=True,
                              env=child_env(False), cwd=str(ROOT), timeout=3600)
        record = json.loads(out.read_text()) if proc.returncode == 0 and out.is_file() else {}
    return {"available": True, "exit_status": proc.returncode, "efficiency": record.get("efficiency"),
            "cpu_bound_efficiency": record.get("cpu_bound_efficiency"), "record": record,
            "stdout_tail": (proc.stdout or proc.stderr).strip().splitlines()[-10:],
            "note": "python benchmarks/sweep_efficiency.py (defaults: 16 runs, H = 2 ms, 1 vs 2 workers, "
                    "median of 5 rounds)"}


# --------------------------------------------------------------------------------------------- machine, versions


def machine_info() -> dict:
    """CPU model, core counts, memory [GB], OS, Python and the load average now."""
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        cpu = platform.processor() or "unknown"
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    try:
        mem_kb = int(next(ln for ln in open("/proc/meminfo") if ln.startswith("MemTotal")).split()[1])
    except (OSError, StopIteration):
        mem_kb = 0
    return {"cpu_model": cpu, "cores": os.cpu_count(), "usable_cores": usable, "memory_gb": round(mem_kb / 2**20, 1),
            "system": platform.platform(), "python": platform.python_version(),
            "load_average_at_start": list(os.getloadavg())}


def libcosim_version() -> str:
    """The version of the libcosim library that libcosimpy loads ("major.minor.patch")."""
    from libcosimpy._internal import libcosimc

    class _Version(ctypes.Structure):
        _fields_ = [("major", ctypes.c_int), ("minor", ctypes.c_int), ("patch", ctypes.c_int)]

    fn = libcosimc().cosim_libcosim_version
    fn.restype = _Version
    v = fn()
    return f"{v.major}.{v.minor}.{v.patch}"


def versions() -> dict:
    """Versions of the packages measured, of libcosim, of the C compiler, and the git commit (None: unknown)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("cdpr-cosim", "numpy", "scipy", "fmpy", "libcosimpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    try:
        out["libcosim"] = libcosim_version()
    except Exception as exc:  # noqa: BLE001 - report, do not fail
        out["libcosim"] = f"unavailable ({exc})"
    cc = os.environ.get("CC", "cc")
    try:
        out["cc"] = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        out["cc"] = None
    try:
        out["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                           cwd=ROOT).stdout.strip() or None
    except OSError:
        out["git_commit"] = None
    return out


def fmu_hashes() -> dict:
    """The first 16 hex digits of the SHA-256 of each FMU archive measured, by instance name."""
    from cdpr_cosim.fmu.build import fmu_path
    from cdpr_cosim.system import robot_loop

    return {inst: hashlib.sha256(Path(fmu_path(name)).read_bytes()).hexdigest()[:16]
            for inst, name in robot_loop.FMU_NAMES.items()}
