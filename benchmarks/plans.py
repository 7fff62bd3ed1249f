"""The benchmark's reduced exchange plans (the floors, the per-FMU breakdown), the plant-alone system and the
Python loops that call an FMU's fmi2DoStep directly; built only through the master's public API:

- ``cdpr_cosim.cosim.plan``: ``OP_DOSTEP``, ``OP_GET`` and the plan of a ``CoSimulation`` (``cs.plan``):
  ``reads[name]`` (block indices of a component's output reads), ``blocks``, ``add_block(block)``,
  ``with_ops(ops)`` (the same buffers with other operations per exchange step), ``order``, ``components``;
- ``cdpr_cosim.cosim.native.NativeEngine(plan, recorder)`` and its ``run_raw(k0, k1)`` (steps in C, the failure
  or None); ``CoSimulation.recorder(every)``;
- ``cdpr_cosim.cosim.component``: ``Component``, ``IOBlock``, a component's ``io_block(names)`` (FMI 2.0 or
  3.0), and an FMI 2.0 component's ``dll.fmi2DoStep`` and ``handle``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from benchmarks.harness import Measure, scenario

#: a reduced plan, built from an initialized closed loop: cosim -> [(op, index), ...]
PlanOf = Callable[[Any], list[tuple[int, int]]]

#: the plant's 12 states, as the plant FMU names its outputs (position [m], angles [rad], their rates)
PLANT_STATES = ["x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma"]


def system_with_plan(cfg: dict, plan_of: PlanOf) -> tuple[Any, Any]:
    """A built and initialized closed loop and a native engine for the reduced plan ``plan_of(cosim)``;
    returns (cosim, engine) with recording reduced to the first and last rows (the floors record nothing)."""
    from cdpr_cosim.cosim.native import NativeEngine
    from cdpr_cosim.system import robot_loop

    cs = robot_loop.build(scenario(cfg))
    cs.initialize()
    cs.plan = cs.plan.with_ops(plan_of(cs))
    return cs, NativeEngine(cs.plan, cs.recorder(every=cs.n_steps))


def plan_length(cs: Any) -> int:
    """The number of operations in one exchange step of ``cs``'s plan."""
    return len(cs.plan.ops)


def _dostep_ops(cs: Any) -> list[tuple[int, int]]:
    from cdpr_cosim.cosim.plan import OP_DOSTEP

    return [(OP_DOSTEP, i) for i in range(len(cs.plan.order))]


def _get_outputs_ops(cs: Any) -> list[tuple[int, int]]:
    from cdpr_cosim.cosim.plan import OP_DOSTEP, OP_GET

    return [op for i, name in enumerate(cs.plan.order)
            for op in [(OP_DOSTEP, i)] + [(OP_GET, b) for b in cs.plan.reads[name]]]


def _fmu_work_ops(cs: Any) -> list[tuple[int, int]]:
    """doStep, then a GetReal of one output per FMU (a block of one variable added to the plan): the cheapest
    call after which every FMU has computed its outputs for the step."""
    from cdpr_cosim.cosim.plan import OP_DOSTEP, OP_GET

    ops = []
    plan = cs.plan
    for i, name in enumerate(plan.order):
        first = plan.blocks[plan.reads[name][0]]
        ops += [(OP_DOSTEP, i), (OP_GET, plan.add_block(cs.components[name].io_block(first.names[:1], "Real")))]
    return ops


#: the floors' plans: every FMU's doStep alone; plus a GetReal of one output; plus the GetReals of all the
#: outputs the master reads
FLOOR_OPS: dict[str, PlanOf] = {"dostep": _dostep_ops, "fmu_work": _fmu_work_ops, "get_outputs": _get_outputs_ops}


def breakdown_variants(names: list[str]) -> dict[str, PlanOf]:
    """Per component ``name`` of the closed loop (in plan order): ``"name.doStep"``, its doStep alone, and
    ``"name.doStep+get"``, its doStep and the GetReals of all its outputs the master reads."""
    from cdpr_cosim.cosim.plan import OP_DOSTEP, OP_GET

    variants: dict[str, PlanOf] = {}
    for i, name in enumerate(names):
        variants[f"{name}.doStep"] = lambda cs, i=i: [(OP_DOSTEP, i)]
        variants[f"{name}.doStep+get"] = lambda cs, i=i, name=name: [(OP_DOSTEP, i)] + [
            (OP_GET, b) for b in cs.plan.reads[name]]
    return variants


def run_plan(cs: Any, engine: Any) -> Measure:
    """Run every exchange step of ``engine`` (a NativeEngine of ``cs``'s plan) from C, measured."""
    with Measure() as m:
        failure = engine.run_raw(0, cs.n_steps)
    if failure is not None:
        raise RuntimeError(f"native plan failed: {failure}")
    return m


def python_dostep_loop(cs: Any) -> Measure:
    """Every exchange step of an initialized ``cs``: each component's ctypes fmi2DoStep called from a Python
    loop, no get/set, nothing recorded; measured."""
    calls = [(c.dll.fmi2DoStep, c.handle) for c in cs.plan.components]
    H, n = cs.step, cs.n_steps
    with Measure() as m:
        for k in range(n):
            t = k * H
            for fn, handle in calls:
                if fn(handle, t, H, 1) > 1:
                    raise RuntimeError("fmi2DoStep failed")
    return m


def plant_alone(cfg: dict) -> Any:
    """The plant FMU alone at its start equilibrium, constant equilibrium tensions, initialized; a
    CoSimulation of one component (no connections) to run it through the native plan."""
    from cdpr_cosim.cosim.algorithm import CoSimulation
    from cdpr_cosim.cosim.component import Component
    from cdpr_cosim.system import robot_loop

    sc = scenario(cfg)
    eq = robot_loop.start_equilibrium(sc)
    params = robot_loop.component_parameters(sc, eq)["plant"]
    plant = Component("plant", robot_loop.fmu_files(sc, eq)["plant"])  # the rigid or the elastic-cable plant
    plant.set_parameters(params)
    cs = CoSimulation({"plant": plant}, [], sc.step, sc.stop_time, engine="native")
    cs.initialize()
    return cs


def plant_c_loop(cs: Any) -> tuple[Measure, Any]:
    """The plant of :func:`plant_alone` stepped by the native plan loop (C), doSteps only; the measure and the
    final pose (6 values: x, y, z [m], alpha, beta, gamma [rad])."""
    from cdpr_cosim.cosim.component import IOBlock
    from cdpr_cosim.cosim.native import NativeEngine
    from cdpr_cosim.cosim.plan import OP_DOSTEP

    plant, n = cs.components["plant"], cs.n_steps
    cs.plan = cs.plan.with_ops([(OP_DOSTEP, 0)])
    m = run_plan(cs, NativeEngine(cs.plan, cs.recorder(every=n)))
    block = IOBlock(plant, PLANT_STATES[:6])
    block.get()
    return m, block.values


def plant_python_loop(cs: Any) -> tuple[Measure, Any]:
    """The plant of :func:`plant_alone` stepped from a Python ctypes loop that also reads the 12 states back
    into a preallocated array after each doStep; the measure and the final states (12 values)."""
    import numpy as np

    from cdpr_cosim.cosim.component import IOBlock

    plant = cs.components["plant"]
    H, n = cs.step, cs.n_steps
    states = IOBlock(plant, PLANT_STATES)
    record = np.empty((n, 12))
    step, handle = plant.dll.fmi2DoStep, plant.handle
    with Measure() as m:
        for k in range(n):
            if step(handle, k * H, H, 1) > 1 or states.get() > 1:
                raise RuntimeError("plant step failed")
            record[k] = states.values
    return m, record[-1]

