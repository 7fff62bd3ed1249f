"""The floors of the benchmark and the plant alone: what the FMUs cost without a master around them.

Each case runs in its own subprocess (``run.py --child``): ``case(cfg) -> dict`` with at least ``wall_s``,
``cpu_s`` [s] of the timed part and ``n_steps``, the exchange steps it took. The reduced plans and the direct
fmi2DoStep loops are in ``benchmarks/plans.py`` (the only module that touches the master's internals).
"""

from __future__ import annotations

from benchmarks import plans
from benchmarks.harness import Measure, scenario
from cdpr_cosim.model.closed_loop import rk4_substeps


def case_floor_c(cfg: dict) -> dict:
    """The FMUs' own cost from C: the native plan loop with only DOSTEP and GET operations (``cfg["ops"]``: a
    key of ``plans.FLOOR_OPS``)."""
    cs, plan = plans.system_with_plan(cfg, plans.FLOOR_OPS[cfg["ops"]])
    try:
        m = plans.run_plan(cs, plan)
        return m.as_dict(cs.n_steps) | {"ops": plans.plan_length(cs)}
    finally:
        cs.close()


def case_floor_python(cfg: dict) -> dict:
    """Three ctypes fmi2DoStep calls per step from a Python loop, no get/set, nothing recorded."""
    from cdpr_cosim.system import robot_loop

    cs = robot_loop.build(scenario(cfg))
    cs.initialize()
    try:
        return plans.python_dostep_loop(cs).as_dict(cs.n_steps)
    finally:
        cs.close()


def case_plant_fmu(cfg: dict) -> dict:
    """The plant FMU stepping alone with constant tension: doSteps from the native plan loop (C), or from a
    Python ctypes loop that also reads the 12 states back into a preallocated array (``harness=python``)."""
    cs = plans.plant_alone(cfg)
    try:
        loop = plans.plant_python_loop if cfg.get("harness") == "python" else plans.plant_c_loop
        m, final = loop(cs)
        substeps = rk4_substeps(cs.step, cfg.get("integrator_step", 1e-3))
        return m.as_dict(cs.n_steps) | {"substeps": substeps, "final_pose": [float(v) for v in final[:6]]}
    finally:
        cs.close()


def case_numpy_plant(cfg: dict) -> dict:
    """cdpr_cosim.model.dynamics.rk4_step in a Python loop, constant tension, from the same equilibrium."""
    import numpy as np

    from cdpr_cosim.model.dynamics import rk4_step
    from cdpr_cosim.system import robot_loop

    sc = scenario(cfg)
    eq = robot_loop.start_equilibrium(sc)
    geometry = robot_loop.plant_geometry(sc)
    state = np.concatenate([np.asarray(eq.pose, dtype=float), np.zeros(6)])
    tau = np.asarray(eq.tensions, dtype=float)
    n = round(sc.stop_time / sc.step)
    h = sc.step
    with Measure() as m:
        for _ in range(n):
            state = rk4_step(geometry, state, tau, h)
    return m.as_dict(n) | {"final_pose": [float(v) for v in state[:6]]}
