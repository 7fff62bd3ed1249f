"""The closed-loop cases of the benchmark: the nominal scenario run by our master, by OSP libcosim, by a
straightforward FMPy loop, and by the monolithic NumPy reference.

Each case runs in its own subprocess (``run.py --child``): ``case(cfg) -> dict`` with at least ``wall_s``,
``cpu_s`` [s] of the timed part and ``n_steps``, the exchange steps it took; ``final_xyz`` [m] and
``final_error_m`` [m], the final position and its distance from the target. ``cfg``: the scenario's changes
(see :func:`benchmarks.harness.scenario`) and, for libcosim, ``verify`` (compare with ours, untimed).
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

from benchmarks.harness import Measure, final_error, libcosim_version, scenario


def case_ours(cfg: dict) -> dict:
    """Our master: build + initialize (timed apart), then run() with every step recorded."""
    from cdpr_cosim.system import robot_loop

    sc = scenario(cfg)
    t0 = time.perf_counter()
    cs = robot_loop.build(sc)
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
    out.update(build_init_s=build_init, engine_used=results.info.engine, rows=len(results.time),
               recorded_columns=len(cs.real_columns) + len(cs.boolean_columns),
               final_xyz=[float(results[f"plant.{v}"][-1]) for v in "xyz"])
    out["final_error_m"] = final_error(out["final_xyz"])
    return out


def case_libcosim(cfg: dict) -> dict:
    """The same system run by OSP libcosim (fixed-step algorithm), recorded by its time-series observer."""
    import numpy as np
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from cdpr_cosim.fmu.build import fmu_path
    from cdpr_cosim.system import robot_loop

    log_output_level(CosimLogLevel.ERROR)
    sc = scenario(cfg)
    ns = round(sc.step * 1e9)
    n = round(sc.stop_time / sc.step)
    t0 = time.perf_counter()
    params = robot_loop.component_parameters(sc, robot_loop.start_equilibrium(sc))
    ex = CosimExecution.from_step_size(ns)
    index, slaves, variables = {}, [], {}
    for inst in robot_loop.DEFAULT_ORDER:
        slave = CosimLocalSlave(fmu_path=str(fmu_path(robot_loop.FMU_NAMES[inst])), instance_name=inst)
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
    for dst in robot_loop.DEFAULT_ORDER:  # the default wiring: every input from the output of the same name
        for name, (ref, _, causality) in variables[dst].items():
            if causality != CosimVariableCausality.INPUT.value:
                continue
            sources = [s for s in robot_loop.DEFAULT_ORDER
                       if s != dst and variables[s].get(name, (0, 0, -1))[2] == output]
            if len(sources) == 1:
                src = sources[0]
                if ex.connect_real_variables(index[src], variables[src][name][0], index[dst], ref) != 0:
                    raise RuntimeError(f"libcosim: cannot connect {src}.{name} -> {dst}.{name}")
                n_connections += 1
    observer = CosimObserver.create_time_series(buffer_size=n + 1)
    ex.add_observer(observer)
    observed = [(inst, name, ref) for inst in robot_loop.DEFAULT_ORDER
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
               libcosim=libcosim_version(), threads_in_process=threads)
    out["final_error_m"] = final_error(out["final_xyz"])
    if cfg.get("verify"):  # libcosim's fixed-step algorithm is Jacobi coupling: compare with ours, untimed
        from cdpr_cosim.system import robot_loop as s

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

    from cdpr_cosim.fmu.build import fmu_path
    from cdpr_cosim.system import robot_loop

    sc = scenario(cfg)
    t0 = time.perf_counter()
    params = robot_loop.component_parameters(sc, robot_loop.start_equilibrium(sc))
    fmus, vr, outs, bool_outs, ins = {}, {}, {}, {}, {}
    for inst in robot_loop.DEFAULT_ORDER:
        path = str(fmu_path(robot_loop.FMU_NAMES[inst]))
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
    out["final_error_m"] = final_error(yp[:3])
    return out


def case_numpy_closed_loop(cfg: dict) -> dict:
    """The monolithic NumPy reference of the same closed loop (Gauss-Seidel semantics: no delay)."""
    from cdpr_cosim.model.closed_loop import simulate_sampled

    sc = scenario(cfg)
    with Measure() as m:
        ref = simulate_sampled(stop_time=sc.stop_time, exchange_step=sc.step, integrator_step=sc.integrator_step)
    n = round(sc.stop_time / sc.step)
    xyz = [float(v) for v in ref.state[-1, :3]]
    return m.as_dict(n) | {"final_xyz": xyz, "final_error_m": final_error(xyz)}
