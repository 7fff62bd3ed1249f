"""Side-by-side performance benchmark of the co-simulation master (issue 6).

    python benchmarks/run.py --out FILE.json [--repeats N] [--quick]

Measures, in one run and on the same three FMUs (``cdpr_cosim.fmu.build.fmu_path``), the paper's nominal
scenario (``scenarios/paper_nominal.toml``: 20 s, H = 1 ms, every exchange step recorded) run by

1. our master (``cdpr_cosim.system.build`` + ``initialize`` + ``run``; Gauss-Seidel and Jacobi, engine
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
"""

from __future__ import annotations

import argparse
import ctypes
import datetime
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCENARIO = ROOT / "scenarios" / "paper_nominal.toml"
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
        return {"wall_s": self.wall, "cpu_s": self.cpu, "n_steps": n_steps, "rss_growth_mb": self.rss_growth_mb,
                "traced_peak_mb": self.traced_peak_mb}


# --------------------------------------------------------------------------------------------- the cases
# Each case runs in its own subprocess: case(cfg) -> dict with at least wall_s, cpu_s, n_steps.


def _scenario(cfg: dict):
    from cdpr_cosim.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    changes = {k: cfg[k] for k in ("stop_time", "step", "integrator_step", "algorithm", "engine") if k in cfg}
    return replace(sc, **changes)


def _final_error(xyz) -> float:
    return math.dist([float(v) for v in xyz], TARGET)


def case_ours(cfg: dict) -> dict:
    """Our master: build + initialize (timed apart), then run() with every step recorded."""
    from cdpr_cosim import system

    sc = _scenario(cfg)
    t0 = time.perf_counter()
    cs = system.build(sc)
    cs.initialize()
    build_init = time.perf_counter() - t0
    try:
        with Measure() as m:
            results = cs.run()
    finally:
        cs.close()
    if results.status != "completed":
        raise RuntimeError(f"our master: {results.status}: {results.reason}")
    out = m.as_dict(cs.n_steps)
    out.update(build_init_s=build_init, engine_used=results.info["engine"], rows=len(results.time),
               recorded_columns=len(cs.real_columns) + len(cs.boolean_columns),
               final_xyz=[float(results[f"plant.{v}"][-1]) for v in "xyz"])
    out["final_error_m"] = _final_error(out["final_xyz"])
    return out


def _libcosim_version() -> str:
    from libcosimpy._internal import libcosimc

    class _Version(ctypes.Structure):
        _fields_ = [("major", ctypes.c_int), ("minor", ctypes.c_int), ("patch", ctypes.c_int)]

    fn = libcosimc().cosim_libcosim_version
    fn.restype = _Version
    v = fn()
    return f"{v.major}.{v.minor}.{v.patch}"


def case_libcosim(cfg: dict) -> dict:
    """The same system run by OSP libcosim (fixed-step algorithm), recorded by its time-series observer."""
    import numpy as np
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from cdpr_cosim import system
    from cdpr_cosim.fmu.build import fmu_path

    log_output_level(CosimLogLevel.ERROR)
    sc = _scenario(cfg)
    ns = round(sc.step * 1e9)
    n = round(sc.stop_time / sc.step)
    t0 = time.perf_counter()
    params = system.component_parameters(sc, system.start_equilibrium(sc))
    ex = CosimExecution.from_step_size(ns)
    index, slaves, variables = {}, [], {}
    for inst in system.DEFAULT_ORDER:
        slave = CosimLocalSlave(fmu_path=str(fmu_path(system.FMU_NAMES[inst])), instance_name=inst)
        slaves.append(slave)
        index[inst] = ex.add_local_slave(slave)
        variables[inst] = {v.name.decode(): (v.reference, v.type, v.causality) for v in ex.slave_variables(index[inst])}
    for inst, values in params.items():
        for name, value in values.items():
            ref, vtype, _ = variables[inst][name]
            if vtype != CosimVariableType.REAL.value or not ex.real_initial_value(index[inst], ref, float(value)):
                raise RuntimeError(f"libcosim: cannot set {inst}.{name}")
    output, real = CosimVariableCausality.OUTPUT.value, CosimVariableType.REAL.value
    n_connections = 0
    for dst in system.DEFAULT_ORDER:  # the default wiring: every input from the output of the same name
        for name, (ref, _, causality) in variables[dst].items():
            if causality != CosimVariableCausality.INPUT.value:
                continue
            sources = [s for s in system.DEFAULT_ORDER if s != dst and variables[s].get(name, (0, 0, -1))[2] == output]
            if len(sources) == 1:
                src = sources[0]
                if ex.connect_real_variables(index[src], variables[src][name][0], index[dst], ref) != 0:
                    raise RuntimeError(f"libcosim: cannot connect {src}.{name} -> {dst}.{name}")
                n_connections += 1
    observer = CosimObserver.create_time_series(buffer_size=n + 1)
    ex.add_observer(observer)
    observed = [(inst, name, ref) for inst in system.DEFAULT_ORDER
                for name, (ref, vtype, causality) in variables[inst].items() if causality == output and vtype == real]
    for inst, _, ref in observed:
        if not observer.start_time_series(index[inst], ref, CosimVariableType.REAL):
            raise RuntimeError("libcosim: cannot observe")
    # the first step also initializes the slaves (libcosim does that lazily): untimed, like our initialize()
    if not ex.simulate_until(ns):
        raise RuntimeError("libcosim: first step failed")
    build_init = time.perf_counter() - t0
    threads = len(os.listdir("/proc/self/task")) if os.path.isdir("/proc/self/task") else None
    with Measure() as m:
        ok = ex.simulate_until(n * ns)
    if not ok:
        raise RuntimeError("libcosim: simulate_until failed")

    def series(inst: str, name: str) -> np.ndarray:
        ref = variables[inst][name][0]
        # libcosimpy trims samples whose step number is 0, so fetch step 0 .. n-1 and step n apart
        head = observer.time_series_real_samples(index[inst], ref, 0, n + 1)[2]
        tail = observer.time_series_real_samples(index[inst], ref, n, 1)[2]
        return np.array(list(head[:n]) + list(tail))

    xyz = [series("plant", v) for v in "xyz"]
    out = m.as_dict(n - 1)  # the timed call took steps 2 .. n
    out.update(build_init_s=build_init, connections=n_connections, observed_reals=len(observed),
               rows=len(xyz[0]), final_xyz=[float(a[-1]) for a in xyz],
               observer="time-series observer (in-memory, buffer of n + 1 samples), every Real output",
               libcosim=_libcosim_version(), threads_in_process=threads)
    out["final_error_m"] = _final_error(out["final_xyz"])
    if cfg.get("verify"):  # libcosim's fixed-step algorithm is Jacobi coupling: compare with ours, untimed
        from cdpr_cosim import system as s

        cs = s.build(replace(sc, algorithm="jacobi", engine="native"))
        cs.initialize()
        ours = cs.run()
        cs.close()
        out["max_abs_diff_vs_ours_jacobi_m"] = float(max(np.abs(a - ours[f"plant.{v}"]).max()
                                                         for a, v in zip(xyz, "xyz", strict=True)))
    return out


def case_fmpy_loop(cfg: dict) -> dict:
    """What a user writes first: FMPy FMU2Slave getReal/setReal with lists, doStep, a list of rows."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from cdpr_cosim import system
    from cdpr_cosim.fmu.build import fmu_path

    sc = _scenario(cfg)
    t0 = time.perf_counter()
    params = system.component_parameters(sc, system.start_equilibrium(sc))
    fmus, vr, outs, bool_outs, ins = {}, {}, {}, {}, {}
    for inst in system.DEFAULT_ORDER:
        path = str(fmu_path(system.FMU_NAMES[inst]))
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=inst)
        fmu.instantiate()
        vr[inst] = {v.name: v.valueReference for v in md.modelVariables}
        outs[inst] = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
        bool_outs[inst] = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Boolean"]
        ins[inst] = [v.name for v in md.modelVariables if v.causality == "input"]
        names = list(params[inst])
        fmu.setReal([vr[inst][k] for k in names], [float(params[inst][k]) for k in names])
        fmus[inst] = fmu
    plant, traj, ctrl = fmus["plant"], fmus["trajectory"], fmus["controller"]
    p_out = [vr["plant"][k] for k in outs["plant"]]
    t_out = [vr["trajectory"][k] for k in outs["trajectory"]]
    c_out = [vr["controller"][k] for k in outs["controller"]]
    c_bool = [vr["controller"][k] for k in bool_outs["controller"]]
    # controller inputs by name: from the plant's and the trajectory's outputs of the same name
    from_plant = [k for k in ins["controller"] if k in outs["plant"]]
    from_traj = [k for k in ins["controller"] if k in outs["trajectory"]]
    c_in_p = [vr["controller"][k] for k in from_plant]
    c_in_t = [vr["controller"][k] for k in from_traj]
    p_pick = [outs["plant"].index(k) for k in from_plant]
    t_pick = [outs["trajectory"].index(k) for k in from_traj]
    tension_names = [k for k in ins["plant"] if k in outs["controller"]]
    p_in = [vr["plant"][k] for k in tension_names]
    c_pick = [outs["controller"].index(k) for k in tension_names]
    for fmu in fmus.values():
        fmu.setupExperiment(startTime=0.0, stopTime=sc.stop_time)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    for _ in range(3):  # propagate like the master does before the first step
        yp, yt = plant.getReal(p_out), traj.getReal(t_out)
        ctrl.setReal(c_in_p, [yp[i] for i in p_pick])
        ctrl.setReal(c_in_t, [yt[i] for i in t_pick])
        yc = ctrl.getReal(c_out)
        plant.setReal(p_in, [yc[i] for i in c_pick])
    yp, yt, yc, yb = plant.getReal(p_out), traj.getReal(t_out), ctrl.getReal(c_out), ctrl.getBoolean(c_bool)
    build_init = time.perf_counter() - t0
    H, n = sc.step, round(sc.stop_time / sc.step)
    with Measure() as m:
        rows = []
        for k in range(n):  # Gauss-Seidel: plant, trajectory, controller
            rows.append(yp + yt + yc + yb)
            t = k * H
            plant.setReal(p_in, [yc[i] for i in c_pick])
            plant.doStep(t, H)
            yp = plant.getReal(p_out)
            traj.doStep(t, H)
            yt = traj.getReal(t_out)
            ctrl.setReal(c_in_p, [yp[i] for i in p_pick])
            ctrl.setReal(c_in_t, [yt[i] for i in t_pick])
            ctrl.doStep(t, H)
            yc = ctrl.getReal(c_out)
            yb = ctrl.getBoolean(c_bool)
        rows.append(yp + yt + yc + yb)
    for fmu in fmus.values():
        fmu.terminate()
        fmu.freeInstance()
    out = m.as_dict(n)
    out.update(build_init_s=build_init, rows=len(rows), recorded_columns=len(rows[0]), final_xyz=yp[:3])
    out["final_error_m"] = _final_error(yp[:3])
    return out


def _system_with_plan(cfg: dict, plan_of):
    """A built and initialized closed loop whose native plan is replaced by ``plan_of(cosim)``; returns
    (cosim, NativePlan) with recording reduced to the first and last rows (the floors record nothing)."""
    from cdpr_cosim import system
    from cdpr_cosim.cosim.native import NativePlan
    from cdpr_cosim.cosim.recorder import Recorder

    cs = system.build(_scenario(cfg))
    cs.initialize()
    ops = plan_of(cs)
    cs.plan = lambda: ops
    rec = Recorder(cs.real_columns, cs.boolean_columns, cs.n_steps, cs.n_steps)
    return cs, NativePlan(cs, rec)


def _dostep_ops(cs) -> list[tuple[int, int]]:
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP

    return [(OP_DOSTEP, i) for i in range(len(cs.order))]


def _get_outputs_ops(cs) -> list[tuple[int, int]]:
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP, OP_GET

    return [op for i, name in enumerate(cs.order) for op in [(OP_DOSTEP, i)] + [(OP_GET, b) for b in cs._gets[name]]]


def _fmu_work_ops(cs) -> list[tuple[int, int]]:
    """doStep, then a GetReal of one output per FMU (a block of one variable added to the plan): the cheapest
    call after which every FMU has computed its outputs for the step."""
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP, OP_GET
    from cdpr_cosim.cosim.component import IOBlock

    ops = []
    for i, name in enumerate(cs.order):
        first = cs.blocks[cs._gets[name][0]]
        ops += [(OP_DOSTEP, i), (OP_GET, cs._add_block(IOBlock(cs.components[name], first.names[:1], "Real")))]
    return ops


FLOOR_OPS = {"dostep": _dostep_ops, "fmu_work": _fmu_work_ops, "get_outputs": _get_outputs_ops}


def _run_plan(cs, plan) -> Measure:
    with Measure() as m:
        failure = plan.run(0, cs.n_steps)
    if failure is not None:
        raise RuntimeError(f"native plan failed: {failure}")
    return m


def case_floor_c(cfg: dict) -> dict:
    """The FMUs' own cost from C: the native plan loop with only DOSTEP and GET operations (``cfg["ops"]``: a
    key of FLOOR_OPS)."""
    cs, plan = _system_with_plan(cfg, FLOOR_OPS[cfg["ops"]])
    try:
        m = _run_plan(cs, plan)
        return m.as_dict(cs.n_steps) | {"ops": len(cs.plan())}
    finally:
        cs.close()


def case_floor_python(cfg: dict) -> dict:
    """Three ctypes fmi2DoStep calls per step from a Python loop, no get/set, nothing recorded."""
    from cdpr_cosim import system

    cs = system.build(_scenario(cfg))
    cs.initialize()
    calls = [(cs.components[name]._do_step, cs.components[name].handle) for name in cs.order]
    H, n = cs.step, cs.n_steps
    try:
        with Measure() as m:
            for k in range(n):
                t = k * H
                for fn, handle in calls:
                    if fn(handle, t, H, 1) > 1:
                        raise RuntimeError("fmi2DoStep failed")
        return m.as_dict(n)
    finally:
        cs.close()


def case_numpy_closed_loop(cfg: dict) -> dict:
    """The monolithic NumPy reference of the same closed loop (Gauss-Seidel semantics: no delay)."""
    from cdpr_cosim.model.closed_loop import simulate_sampled

    sc = _scenario(cfg)
    with Measure() as m:
        ref = simulate_sampled(stop_time=sc.stop_time, exchange_step=sc.step, integrator_step=sc.integrator_step)
    n = round(sc.stop_time / sc.step)
    xyz = [float(v) for v in ref.state[-1, :3]]
    return m.as_dict(n) | {"final_xyz": xyz, "final_error_m": _final_error(xyz)}


def _plant_alone(cfg: dict):
    """The plant FMU alone at its start equilibrium, constant equilibrium tensions, initialized; a
    CoSimulation of one component (no connections) to run it through the native plan."""
    from cdpr_cosim import system
    from cdpr_cosim.cosim.algorithm import CoSimulation
    from cdpr_cosim.cosim.component import Component
    from cdpr_cosim.fmu.build import fmu_path

    sc = _scenario(cfg)
    params = system.component_parameters(sc, system.start_equilibrium(sc))["plant"]
    plant = Component("plant", fmu_path("cdpr_plant"))
    plant.set_parameters(params)
    cs = CoSimulation({"plant": plant}, [], sc.step, sc.stop_time, engine="native")
    cs.initialize()
    return cs


def case_plant_fmu(cfg: dict) -> dict:
    """The plant FMU stepping alone with constant tension: doSteps from the native plan loop (C), or from a
    Python ctypes loop that also reads the 12 states back into a preallocated array (``harness=python``)."""
    import numpy as np

    from cdpr_cosim.cosim.algorithm import OP_DOSTEP
    from cdpr_cosim.cosim.component import IOBlock
    from cdpr_cosim.cosim.native import NativePlan
    from cdpr_cosim.cosim.recorder import Recorder

    cs = _plant_alone(cfg)
    plant = cs.components["plant"]
    H, n = cs.step, cs.n_steps
    try:
        if cfg.get("harness") == "python":
            states = IOBlock(plant, ["x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta",
                                     "dgamma"])
            record = np.empty((n, 12))
            step, handle = plant._do_step, plant.handle
            with Measure() as m:
                for k in range(n):
                    if step(handle, k * H, H, 1) > 1 or states.get() > 1:
                        raise RuntimeError("plant step failed")
                    record[k] = states.values
            final = record[-1]
        else:
            cs.plan = lambda: [(OP_DOSTEP, 0)]
            plan = NativePlan(cs, Recorder(cs.real_columns, cs.boolean_columns, n, n))
            m = _run_plan(cs, plan)
            block = IOBlock(plant, ["x", "y", "z", "alpha", "beta", "gamma"])
            block.get()
            final = block.values
        substeps = math.ceil(H / cfg.get("integrator_step", 1e-3) * (1 - 1e-12))
        out = m.as_dict(n) | {"substeps": substeps, "final_pose": [float(v) for v in final[:6]]}
        return out
    finally:
        cs.close()


def case_numpy_plant(cfg: dict) -> dict:
    """cdpr_cosim.model.dynamics.rk4_step in a Python loop, constant tension, from the same equilibrium."""
    import numpy as np

    from cdpr_cosim import system
    from cdpr_cosim.model.dynamics import rk4_step

    sc = _scenario(cfg)
    eq = system.start_equilibrium(sc)
    geometry = system.plant_geometry(sc)
    state = np.concatenate([np.asarray(eq.pose, dtype=float), np.zeros(6)])
    tau = np.asarray(eq.tensions, dtype=float)
    n = round(sc.stop_time / sc.step)
    h = sc.step
    with Measure() as m:
        for _ in range(n):
            state = rk4_step(geometry, state, tau, h)
    return m.as_dict(n) | {"final_pose": [float(v) for v in state[:6]]}


def case_breakdown(cfg: dict) -> dict:
    """Where an exchange step's time goes: each FMU's doStep and its GetReal (output evaluation) in the
    closed loop, from C; fresh systems per variant, variants repeated and interleaved inside this process."""
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP, OP_GET

    names = ["plant", "trajectory", "controller"]
    variants = {}
    for i, name in enumerate(names):
        variants[f"{name}.doStep"] = lambda cs, i=i: [(OP_DOSTEP, i)]
        variants[f"{name}.doStep+get"] = lambda cs, i=i, name=name: [(OP_DOSTEP, i)] + [
            (OP_GET, b) for b in cs._gets[name]]
    times: dict[str, list[float]] = {k: [] for k in variants}
    n_steps = 0
    for _ in range(cfg.get("inner_repeats", 3)):
        for key, ops in variants.items():
            cs, plan = _system_with_plan(cfg, ops)
            try:
                times[key].append(_run_plan(cs, plan).wall / cs.n_steps)
                n_steps = cs.n_steps
            finally:
                cs.close()
    per = {k: statistics.median(v) * 1e6 for k, v in times.items()}
    out = {"n_steps": n_steps, "us_per_step": per, "raw_s_per_step": times}
    out["fmus"] = {name: {"doStep_us": per[f"{name}.doStep"],
                          "getReal_us": per[f"{name}.doStep+get"] - per[f"{name}.doStep"]} for name in names}
    return out


def _linear_fit(x: list[list[float]], y: list[float]) -> dict:
    """Least squares y = c0 + sum c_j x_j; returns coefficients and R^2."""
    import numpy as np

    a = np.column_stack([np.ones(len(y)), np.asarray(x, dtype=float)])
    yv = np.asarray(y, dtype=float)
    coef, *_ = np.linalg.lstsq(a, yv, rcond=None)
    residual = yv - a @ coef
    ss_tot = float(((yv - yv.mean()) ** 2).sum())
    r2 = 1.0 - float((residual ** 2).sum()) / ss_tot if ss_tot > 0 else 1.0
    return {"intercept": float(coef[0]), "slopes": [float(c) for c in coef[1:]], "r2": r2}


def case_substeps(cfg: dict) -> dict:
    """A plant doStep of h = 1 ms against its number of RK4 substeps (integrator_step = h / substeps)."""
    points = []
    for _ in range(cfg.get("inner_repeats", 3)):
        for sub in cfg["substeps"]:
            res = case_plant_fmu({**cfg, "integrator_step": cfg["step"] / sub})
            points.append({"substeps": sub, "us_per_dostep": res["wall_s"] / res["n_steps"] * 1e6,
                           "cpu_us_per_dostep": res["cpu_s"] / res["n_steps"] * 1e6})
    return {"n_steps": round(cfg["stop_time"] / cfg["step"]), "points": points}


def case_linearity(cfg: dict) -> dict:
    """Our master's run() time for every (H, stop time) pair, (a) with one RK4 substep per exchange step
    (integrator_step = H) and (b) with the scenario's integrator_step of 1 ms (ceil(H / 1 ms) substeps)."""
    runs = []
    for _ in range(cfg.get("inner_repeats", 1)):
        for mode in ("one_rk4_per_step", "integrator_1ms"):
            for H in cfg["steps"]:
                for T in cfg["stop_times"]:
                    integ = H if mode == "one_rk4_per_step" else 1e-3
                    res = case_ours({"stop_time": T, "step": H, "integrator_step": integ,
                                     "algorithm": "gauss-seidel", "engine": "native"})
                    n = res["n_steps"]
                    runs.append({"mode": mode, "step": H, "stop_time": T, "n_steps": n,
                                 "rk4_substeps": n * math.ceil(H / integ * (1 - 1e-12)), "wall_s": res["wall_s"],
                                 "cpu_s": res["cpu_s"]})
    return {"n_steps": sum(r["n_steps"] for r in runs), "runs": runs}


def summarize_substeps(children: list[dict]) -> dict:
    """Medians per substep count over every study run, and the fit us_per_dostep = a + b substeps."""
    points = [p for c in children for p in c["points"]]
    subs = sorted({p["substeps"] for p in points})
    out = []
    for sub in subs:
        sel = [p for p in points if p["substeps"] == sub]
        wall = statistics.median(p["us_per_dostep"] for p in sel)
        cpu = statistics.median(p["cpu_us_per_dostep"] for p in sel)
        out.append({"substeps": sub, "us_per_dostep": wall, "cpu_us_per_dostep": cpu,
                    "us_per_rk4_substep": wall / sub, "samples": len(sel)})
    fit = _linear_fit([[p["substeps"]] for p in out], [p["us_per_dostep"] for p in out])
    cfit = _linear_fit([[p["substeps"]] for p in out], [p["cpu_us_per_dostep"] for p in out])
    return {"step": 1e-3, "points": out,
            "fit_us_per_dostep": {"per_substep_us": fit["slopes"][0], "per_dostep_us": fit["intercept"],
                                  "r2": fit["r2"]},
            "fit_cpu_us_per_dostep": {"per_substep_us": cfit["slopes"][0], "per_dostep_us": cfit["intercept"],
                                      "r2": cfit["r2"]}}


def summarize_linearity(children: list[dict]) -> dict:
    """Median wall and CPU time per (mode, H, stop time) over every study run; linear fits of the time in
    the number of exchange steps (all H together), per H in the stop time, and for the 1 ms integrator
    in steps and RK4 substeps together."""
    runs = [r for c in children for r in c["runs"]]
    out = {}
    for mode in ("one_rk4_per_step", "integrator_1ms"):
        keys = sorted({(r["step"], r["stop_time"]) for r in runs if r["mode"] == mode})
        pts = []
        for H, T in keys:
            sel = [r for r in runs if r["mode"] == mode and r["step"] == H and r["stop_time"] == T]
            pts.append({"step": H, "stop_time": T, "n_steps": sel[0]["n_steps"], "rk4_substeps": sel[0]["rk4_substeps"],
                        "wall_s": statistics.median(r["wall_s"] for r in sel),
                        "cpu_s": statistics.median(r["cpu_s"] for r in sel),
                        "min_wall_s": min(r["wall_s"] for r in sel), "samples": len(sel)})
        entry: dict = {"points": pts}
        for key, clock in (("", "wall_s"), ("cpu_", "cpu_s"), ("min_", "min_wall_s")):
            f1 = _linear_fit([[p["n_steps"]] for p in pts], [p[clock] for p in pts])
            entry[f"{key}fit_vs_steps"] = {"us_per_step": f1["slopes"][0] * 1e6, "intercept_ms": f1["intercept"] * 1e3,
                                           "r2": f1["r2"]}
            if mode == "integrator_1ms":
                f2 = _linear_fit([[p["n_steps"], p["rk4_substeps"]] for p in pts], [p[clock] for p in pts])
                entry[f"{key}fit_vs_steps_and_substeps"] = {
                    "us_per_step": f2["slopes"][0] * 1e6, "us_per_rk4_substep": f2["slopes"][1] * 1e6,
                    "intercept_ms": f2["intercept"] * 1e3, "r2": f2["r2"]}
            per_h = {}
            for H in sorted({p["step"] for p in pts}):
                sel = [p for p in pts if p["step"] == H]
                fh = _linear_fit([[p["stop_time"]] for p in sel], [p[clock] for p in sel])
                per_h[f"{H * 1e3:g} ms"] = {"s_per_simulated_s": fh["slopes"][0], "r2": fh["r2"]}
            entry[f"{key}fit_vs_stop_time_per_step"] = per_h
        out[mode] = entry
    return out


CASES = {
    "ours": case_ours, "libcosim": case_libcosim, "fmpy_loop": case_fmpy_loop, "floor_c": case_floor_c,
    "floor_python": case_floor_python, "numpy_closed_loop": case_numpy_closed_loop, "plant_fmu": case_plant_fmu,
    "numpy_plant": case_numpy_plant, "breakdown": case_breakdown, "substeps": case_substeps,
    "linearity": case_linearity,
}


def child(spec: dict) -> dict:
    """Run one case in this (fresh) process; the result also carries the process's peak RSS."""
    if spec.get("tracemalloc"):
        tracemalloc.start()
    result = CASES[spec["case"]](spec["cfg"])
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    return result


# --------------------------------------------------------------------------------------------- the parent

#: the timed cases of the nominal scenario: label -> (case, cfg, description)
def nominal_cases(stop_time: float) -> dict[str, tuple[str, dict, str]]:
    base = {"stop_time": stop_time}
    return {
        "ours_gs_native": ("ours", {**base, "algorithm": "gauss-seidel", "engine": "native"},
                           "our master, Gauss-Seidel, engine native (default)"),
        "ours_jacobi_native": ("ours", {**base, "algorithm": "jacobi", "engine": "native"},
                               "our master, Jacobi, engine native"),
        "ours_gs_python": ("ours", {**base, "algorithm": "gauss-seidel", "engine": "python"},
                           "our master, Gauss-Seidel, engine python"),
        "ours_jacobi_python": ("ours", {**base, "algorithm": "jacobi", "engine": "python"},
                               "our master, Jacobi, engine python"),
        "libcosim": ("libcosim", base, "OSP libcosim (libcosimpy), fixed-step, time-series observer"),
        "fmpy_loop": ("fmpy_loop", base, "FMPy FMU2Slave loop, lists, Gauss-Seidel"),
        "floor_python": ("floor_python", base, "floor: 3 ctypes doSteps per step from Python"),
        "floor_c_fmu_work": ("floor_c", {**base, "ops": "fmu_work"},
                             "floor: FMU work, doStep + GetReal of 1 output per FMU, from C"),
        "floor_c_dostep": ("floor_c", {**base, "ops": "dostep"}, "3 doSteps per step from C (no output computed)"),
        "floor_c_get_outputs": ("floor_c", {**base, "ops": "get_outputs"},
                                "doStep + GetReal of all outputs read, from C"),
        "numpy_closed_loop": ("numpy_closed_loop", base, "NumPy reference closed loop (simulate_sampled)"),
        "plant_fmu_c": ("plant_fmu", base, "plant FMU alone, constant tension, doSteps from C"),
        "plant_fmu_python": ("plant_fmu", {**base, "harness": "python"},
                             "plant FMU alone, ctypes doStep + GetReal(12 states) from Python"),
        "numpy_plant": ("numpy_plant", base, "NumPy rk4_step loop, constant tension"),
    }


def run_child(spec: dict, timeout: float = 1800.0) -> dict:
    env = dict(os.environ)
    env.update(THREAD_ENV)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(spec)],
                          capture_output=True, text=True, env=env, timeout=timeout, cwd=str(ROOT))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
        raise RuntimeError(f"benchmark case {spec['case']} {spec['cfg']} failed (exit {proc.returncode}):\n{tail}")
    return json.loads(lines[-1][len("RESULT "):])


def _median(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return statistics.median(vals) if vals else None


def machine_info() -> dict:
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


def versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("cdpr-cosim", "numpy", "scipy", "fmpy", "libcosimpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    try:
        out["libcosim"] = _libcosim_version()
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


def _fmu_hashes() -> dict:
    from cdpr_cosim import system
    from cdpr_cosim.cosim.component import file_sha256
    from cdpr_cosim.fmu.build import fmu_path

    return {inst: file_sha256(fmu_path(name))[:16] for inst, name in system.FMU_NAMES.items()}


def _sweep_efficiency(quick: bool) -> dict:
    """Issue 4's benchmarks/sweep_efficiency.py with its defaults, when it exists (not in --quick mode)."""
    import tempfile

    script = ROOT / "benchmarks" / "sweep_efficiency.py"
    if not script.is_file():
        return {"available": False, "efficiency": None,
                "note": "benchmarks/sweep_efficiency.py (issue 4) does not exist yet"}
    if quick:
        return {"available": True, "efficiency": None, "note": "not run in --quick mode"}
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep.json"
        proc = subprocess.run([sys.executable, str(script), "--out", str(out)], capture_output=True, text=True,
                              env=env, cwd=str(ROOT), timeout=3600)
        record = json.loads(out.read_text()) if proc.returncode == 0 and out.is_file() else {}
    return {"available": True, "exit_status": proc.returncode, "efficiency": record.get("efficiency"),
            "cpu_bound_efficiency": record.get("cpu_bound_efficiency"), "record": record,
            "stdout_tail": (proc.stdout or proc.stderr).strip().splitlines()[-10:],
            "note": "python benchmarks/sweep_efficiency.py (defaults: 16 runs, H = 2 ms, 1 vs 2 workers, "
                    "median of 5 rounds)"}


def summarize(raw: dict[str, list[dict]], labels: dict[str, tuple[str, dict, str]], sim_time: float) -> dict:
    cases = {}
    for label, (_, _, description) in labels.items():
        runs = raw[label]
        per_step = [r["wall_s"] / r["n_steps"] for r in runs]
        wall = statistics.median(per_step)
        cpu = statistics.median(r["cpu_s"] / r["n_steps"] for r in runs)
        entry = {"description": description, "us_per_step": wall * 1e6, "cpu_us_per_step": cpu * 1e6,
                 "us_per_step_min": min(per_step) * 1e6, "us_per_step_max": max(per_step) * 1e6,
                 "wall_s_for_scenario": wall * round(sim_time / STEP),
                 "real_time_factor": STEP / wall,
                 "peak_rss_mb": _median([r.get("peak_rss_mb") for r in runs]),
                 "run_rss_growth_mb": _median([r.get("rss_growth_mb") for r in runs]),
                 "traced_peak_mb": _median([r.get("traced_peak_mb") for r in runs]),
                 "build_init_s": _median([r.get("build_init_s") for r in runs]),
                 "final_error_m": _median([r.get("final_error_m") for r in runs]),
                 "repeats": len(runs)}
        cases[label] = entry
    ours = cases[OURS]["us_per_step"]
    for entry in cases.values():
        entry["ratio_ours_over_this"] = ours / entry["us_per_step"]
        entry["times_ours"] = entry["us_per_step"] / ours
    return cases


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="JSON file to write (required unless --child)")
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
        saved = json.loads(args.report.read_text())
        saved["targets"] = targets(saved, not saved["quick"])
        print_report(saved)
        return 0
    if args.out is None:
        parser.error("--out FILE.json is required")
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    repeats = 1 if args.quick else args.repeats
    stop_time = 0.2 if args.quick else 20.0
    labels = nominal_cases(stop_time)
    machine = machine_info()
    started = datetime.datetime.now().astimezone()
    print(f"benchmark: {SCENARIO.relative_to(ROOT)}, stop_time {stop_time:g} s, H = 1 ms, {repeats} repeat(s), "
          f"{len(labels)} cases interleaved, one subprocess each", flush=True)
    raw: dict[str, list[dict]] = {k: [] for k in labels}
    extra_raw: dict[str, list[dict]] = {"breakdown": [], "substeps": [], "linearity": []}
    studies = {
        "breakdown": {"stop_time": min(stop_time, 5.0), "inner_repeats": 1 if args.quick else 3},
        "substeps": {"stop_time": min(stop_time, 5.0), "step": 1e-3, "substeps": [1, 2, 4, 10],
                     "inner_repeats": 1 if args.quick else 3},
        "linearity": {"steps": [1e-3, 2e-3] if args.quick else [5e-4, 1e-3, 2e-3, 5e-3],
                      "stop_times": [0.1, 0.2] if args.quick else [5.0, 10.0, 20.0],
                      "inner_repeats": 1 if args.quick else 2},
    }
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
        if args.quick and label not in (OURS, "libcosim", "fmpy_loop"):
            continue
        traced[label] = run_child({"case": case, "cfg": dict(cfg), "tracemalloc": True}).get("traced_peak_mb")
    cases = summarize(raw, labels, stop_time)
    for label, value in traced.items():
        cases[label]["traced_peak_mb"] = value

    def us(label: str) -> float:
        return cases[label]["us_per_step"]

    lib = raw["libcosim"][0]
    # study summaries: medians over the study runs
    breakdown = {name: {k: statistics.median(r["fmus"][name][k] for r in extra_raw["breakdown"])
                        for k in ("doStep_us", "getReal_us")} for name in ("plant", "trajectory", "controller")}
    substeps = summarize_substeps(extra_raw["substeps"])
    lin = summarize_linearity(extra_raw["linearity"])
    sweep = _sweep_efficiency(args.quick)

    def paired(a: str, b: str) -> dict:
        """a's time over b's: the median of the per-round ratios (the two ran one after the other, under the
        same load) and the ratio of the CPU-time medians (blind to time the process spent descheduled)."""
        per_round = [(x["wall_s"] / x["n_steps"]) / (y["wall_s"] / y["n_steps"])
                     for x, y in zip(raw[a], raw[b], strict=True)]
        return {"median_of_per_round_ratios": statistics.median(per_round), "per_round": per_round,
                "cpu_ratio": cases[a]["cpu_us_per_step"] / cases[b]["cpu_us_per_step"]}

    robustness = {
        "ours/libcosim": paired(OURS, "libcosim"), "ours_jacobi/libcosim": paired("ours_jacobi_native", "libcosim"),
        "ours/floor_c_fmu_work": paired(OURS, "floor_c_fmu_work"),
        "ours/floor_c_dostep": paired(OURS, "floor_c_dostep"),
        "ours/floor_c_get_outputs": paired(OURS, "floor_c_get_outputs"),
        "ours/floor_python": paired(OURS, "floor_python"), "ours/fmpy_loop": paired(OURS, "fmpy_loop"),
        "numpy_plant/plant_fmu_c": paired("numpy_plant", "plant_fmu_c"),
        "numpy_closed_loop/ours": paired("numpy_closed_loop", OURS),
    }
    ratio_lib = {"gauss-seidel": us(OURS) / us("libcosim"), "jacobi": us("ours_jacobi_native") / us("libcosim"),
                 "gauss-seidel/python": us("ours_gs_python") / us("libcosim"),
                 "jacobi/python": us("ours_jacobi_python") / us("libcosim")}
    result = {
        "benchmark": "cdpr-cosim issue 6: master vs libcosim vs FMPy loop vs floors vs NumPy",
        "command": "python benchmarks/run.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "date": started.isoformat(timespec="seconds"),
        "quick": args.quick,
        "repeats": repeats,
        "scenario": {"file": str(SCENARIO.relative_to(ROOT)), "stop_time": stop_time, "step": 1e-3,
                     "n_steps": round(stop_time / 1e-3), "integrator_step": 1e-3, "recording": "every exchange step",
                     "recorded_by_ours": raw[OURS][0].get("recorded_columns"),
                     "recorded_by_libcosim": lib.get("observed_reals"),
                     "recorded_by_fmpy_loop": raw["fmpy_loop"][0].get("recorded_columns")},
        "machine": machine | {"load_average_at_end": list(os.getloadavg())},
        "versions": versions(),
        "fmu_sha256_prefix": _fmu_hashes(),
        "environment": dict(THREAD_ENV),
        "conventions": {"us_per_step": "median wall microseconds per exchange step",
                        "real_time_factor": "simulated time / wall time (> 1: faster than real time)",
                        "ratio_vs_X": "our time per step (Gauss-Seidel, native) over X's (< 1: we are faster)",
                        "floor": "ratio_vs_floor uses floor_c_fmu_work: per FMU and step, doStep and one GetReal of "
                                 "one output (the FMUs compute their outputs when read), called from C"},
        "ratio_vs_libcosim": ratio_lib["gauss-seidel"],
        "ratio_vs_libcosim_by_algorithm": ratio_lib,
        "ratio_vs_floor": us(OURS) / us("floor_c_fmu_work"),
        "ratio_vs_dostep_only_floor": us(OURS) / us("floor_c_dostep"),
        "ratio_vs_get_outputs_floor": us(OURS) / us("floor_c_get_outputs"),
        "ratio_vs_floor_python": us(OURS) / us("floor_python"),
        "ratio_vs_fmpy_loop": us(OURS) / us("fmpy_loop"),
        "speedup_vs_fmpy_loop": us("fmpy_loop") / us(OURS),
        "plant_vs_numpy_speedup": us("numpy_plant") / us("plant_fmu_c"),
        "plant_vs_numpy_speedup_python_harness": us("numpy_plant") / us("plant_fmu_python"),
        "closed_loop_vs_numpy_speedup": us("numpy_closed_loop") / us(OURS),
        "libcosim_check": {"final_xyz": lib.get("final_xyz"), "final_error_m": lib.get("final_error_m"),
                           "max_abs_diff_vs_ours_jacobi_m": lib.get("max_abs_diff_vs_ours_jacobi_m"),
                           "observer": lib.get("observer"), "connections": lib.get("connections")},
        "robustness": robustness,
        "cases": cases,
        "per_fmu_breakdown_us": breakdown,
        "plant_substeps": substeps,
        "scaling": lin,
        "sweep_efficiency": sweep,
        "raw": {"cases": raw, "studies": extra_raw, "traced_peak_mb": traced},
    }
    full = stop_time >= 20.0
    result["targets"] = targets(result, full)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print_report(result)
    print(f"wrote {args.out}")
    return 0


def targets(r: dict, full: bool) -> list[dict]:
    """Each target of issue 6 with its figure and whether it is met (final-position checks only for 20 s)."""
    c = r["cases"]
    lin = r["scaling"]["one_rk4_per_step"]["fit_vs_steps"]["r2"]
    out = [
        {"target": "time per exchange step <= libcosim's (ratio <= 1.0)", "figure": r["ratio_vs_libcosim"],
         "met": r["ratio_vs_libcosim"] <= 1.0},
        {"target": "within 2x of the floor (the FMUs' own work: doStep + output evaluation, from C)",
         "figure": r["ratio_vs_floor"], "met": r["ratio_vs_floor"] <= 2.0},
        {"target": "within 2x of the doSteps alone (from C; the controller's law is then never evaluated)",
         "figure": r["ratio_vs_dostep_only_floor"], "met": r["ratio_vs_dostep_only_floor"] <= 2.0,
         "note": "not a floor of this system: the controller computes its law when its outputs are read"},
        {"target": "at least 3x faster than the FMPy loop", "figure": r["speedup_vs_fmpy_loop"],
         "met": r["speedup_vs_fmpy_loop"] >= 3.0},
        {"target": "plant FMU >= 200x faster than NumPy per simulated second (plant alone)",
         "figure": r["plant_vs_numpy_speedup"], "met": r["plant_vs_numpy_speedup"] >= 200.0},
        {"target": "closed loop vs NumPy closed loop (reported, no threshold)",
         "figure": r["closed_loop_vs_numpy_speedup"], "met": None},
        {"target": "cost linear in the number of exchange steps (R^2 of the fit to the wall medians, one RK4 "
                   "substep per step, H in 0.5..5 ms, 5..20 s; reported, no threshold)", "figure": lin, "met": None,
         "note": "R^2 of the CPU-time fit {:.4f}, of the best-of-N fit {:.4f}".format(
             r["scaling"]["one_rk4_per_step"]["cpu_fit_vs_steps"]["r2"],
             r["scaling"]["one_rk4_per_step"]["min_fit_vs_steps"]["r2"])},
    ]
    if full:
        ok = all(c[k]["final_error_m"] is not None and c[k]["final_error_m"] < 1e-3
                 for k in ("ours_gs_native", "ours_jacobi_native", "libcosim", "fmpy_loop"))
        out.append({"target": "every closed loop ends within 1 mm of (2, 2, 1.5)",
                    "figure": max(c[k]["final_error_m"] for k in ("ours_gs_native", "libcosim", "fmpy_loop")),
                    "met": ok})
    sweep = r["sweep_efficiency"]
    eff = sweep.get("efficiency")
    note = sweep.get("note")
    if sweep.get("cpu_bound_efficiency") is not None:
        note = f"{note}; its CPU-bound efficiency {sweep['cpu_bound_efficiency']:.3f}"
    out.append({"target": "sweep of 16 runs on 2 cores at >= 85% parallel efficiency (issue 4's script)",
                "figure": eff, "met": None if eff is None else eff >= 0.85, "note": note})
    return out


def print_report(r: dict) -> None:
    m = r["machine"]
    print(f"\n{m['cpu_model']}, {m['cores']} cores; {r['date']}; {r['command']}")
    print(f"scenario {r['scenario']['file']}: {r['scenario']['stop_time']:g} s, H = 1 ms, "
          f"{r['scenario']['n_steps']} steps, recording every step\n")
    head = f"{'case':22s} {'us/step':>9s} {'cpu us':>8s} {'RTF':>8s} {'x ours':>8s} {'RSS MB':>7s} " \
           f"{'+run MB':>7s} {'py MB':>6s}"
    print(head)
    print("-" * len(head))

    def fmt(v: float | None, spec: str) -> str:
        return format(v, spec) if v is not None else "-"

    for label, c in r["cases"].items():
        print(f"{label:22s} {c['us_per_step']:9.2f} {c['cpu_us_per_step']:8.2f} {fmt(c['real_time_factor'], '8.1f')} "
              f"{c['times_ours']:8.2f} {fmt(c['peak_rss_mb'], '7.1f')} {fmt(c['run_rss_growth_mb'], '7.1f')} "
              f"{fmt(c['traced_peak_mb'], '6.1f')}")
    print("\nper FMU (us per exchange step, from C):",
          ", ".join(f"{k}: doStep {v['doStep_us']:.2f} + GetReal {v['getReal_us']:.2f}"
                    for k, v in r["per_fmu_breakdown_us"].items()))
    ps = r["plant_substeps"]
    print("plant doStep (h = 1 ms) vs RK4 substeps:",
          ", ".join(f"{p['substeps']}: {p['us_per_dostep']:.2f} us" for p in ps["points"]),
          f"-> {ps['fit_us_per_dostep']['per_substep_us']:.3f} us per substep + "
          f"{ps['fit_us_per_dostep']['per_dostep_us']:.3f} us per doStep (R^2 {ps['fit_us_per_dostep']['r2']:.4f})")
    for mode, entry in r["scaling"].items():
        for key, clock in (("", "wall, medians"), ("cpu_", "cpu, medians"), ("min_", "wall, best of")):
            f = entry[f"{key}fit_vs_steps"]
            per_h = ", ".join(f"{h}: {v['r2']:.4f}" for h, v in entry[f"{key}fit_vs_stop_time_per_step"].items())
            print(f"scaling ({mode}, {clock}): {f['us_per_step']:.2f} us per exchange step, intercept "
                  f"{f['intercept_ms']:.2f} ms, R^2 {f['r2']:.5f}; R^2 vs stop time per H: {per_h}")
            if f"{key}fit_vs_steps_and_substeps" in entry:
                f2 = entry[f"{key}fit_vs_steps_and_substeps"]
                print(f"   two-term fit: {f2['us_per_step']:.2f} us/step + {f2['us_per_rk4_substep']:.2f} us/RK4 "
                      f"substep, R^2 {f2['r2']:.5f}")
    lc = r["libcosim_check"]
    print(f"libcosim check: final error {fmt(lc['final_error_m'], '.2e')} m, max |x - ours(Jacobi)| "
          f"{fmt(lc['max_abs_diff_vs_ours_jacobi_m'], '.2e')} m")
    jacobi = r["ratio_vs_libcosim_by_algorithm"]["jacobi"]
    print(f"\nratio_vs_libcosim {r['ratio_vs_libcosim']:.3f} (Jacobi {jacobi:.3f}),"
          f" ratio_vs_floor {r['ratio_vs_floor']:.3f} (doSteps alone {r['ratio_vs_dostep_only_floor']:.3f}, "
          f"doStep + all outputs {r['ratio_vs_get_outputs_floor']:.3f}, "
          f"Python doSteps {r['ratio_vs_floor_python']:.3f}), "
          f"{r['speedup_vs_fmpy_loop']:.1f}x faster than the FMPy loop, plant "
          f"{r['plant_vs_numpy_speedup']:.1f}x NumPy, closed loop {r['closed_loop_vs_numpy_speedup']:.1f}x NumPy")
    print("robustness (median of per-round ratios | CPU-time ratio):",
          "; ".join(f"{k} {v['median_of_per_round_ratios']:.3f} | {v['cpu_ratio']:.3f}"
                    for k, v in r["robustness"].items()))
    print("\ntargets:")
    for t in r["targets"]:
        state = {True: "MET", False: "NOT MET", None: "n/a"}[t["met"]]
        fig = t["figure"]
        print(f"  [{state:7s}] {t['target']}: {fmt(fig, '.4g') if isinstance(fig, float) else fig}"
              + (f" ({t['note']})" if t.get("note") else ""))


if __name__ == "__main__":
    sys.exit(main())
