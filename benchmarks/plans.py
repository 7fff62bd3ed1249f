"""Every piece of the benchmark that reaches into the master's internals (``cdpr_cosim/cosim/``): the reduced
exchange plans of the floors and of the per-FMU breakdown, the plant-alone system, and the Python loops that
call an FMU's fmi2DoStep directly. When the master's core changes, this is the one module to port; the
cases elsewhere use only its public API (``cdpr_cosim.system.build``, ``initialize()``, ``run()``,
``close()``, ``n_steps``, ``step``, ``real_columns``, ``boolean_columns``, the results' columns and ``info``).

Master internals used here, exactly:

- ``cdpr_cosim.cosim.algorithm``: ``OP_DOSTEP``, ``OP_GET`` (operation codes of an exchange plan: a list of
  ``(op, index)`` pairs, index = position of the component in ``order`` for DOSTEP, of the block in ``blocks``
  for GET), and ``CoSimulation(components, connections, step, stop_time, engine=...)``;
- on a ``CoSimulation`` ``cs``: ``cs.plan()`` (the plan of one exchange step, replaced here by an instance
  attribute ``cs.plan = lambda: ops``), ``cs._gets[name]`` (indices in ``cs.blocks`` of the GET blocks of
  component ``name``), ``cs.blocks[i].names``, ``cs._add_block(block)`` (appends an IOBlock, returns its
  index), ``cs.components[name]``, ``cs.order`` (component names in plan order);
- ``cdpr_cosim.cosim.component``: ``Component(name, fmu_path)``, ``Component.set_parameters(dict)``,
  ``Component._do_step`` (the raw ctypes ``fmi2DoStep(handle, t, h, noSetFMUStatePriorToCurrentPoint)``),
  ``Component.handle`` (the ``fmi2Component``), ``IOBlock(component, names, type_name="Real")`` with
  ``.get()`` (one fmi2GetReal, returns the fmi2Status) and ``.values`` (the float64 array it fills);
- ``cdpr_cosim.cosim.native``: ``NativePlan(cs, recorder)`` (``cs.plan()`` in C structures) and
  ``NativePlan.run(k0, k1)`` (steps k0 .. k1 - 1 in C; None, or the failure);
- ``cdpr_cosim.cosim.recorder``: ``Recorder(real_columns, boolean_columns, n_steps, every)``.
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
    """A built and initialized closed loop whose native plan is replaced by ``plan_of(cosim)``; returns
    (cosim, NativePlan) with recording reduced to the first and last rows (the floors record nothing)."""
    from cdpr_cosim import system
    from cdpr_cosim.cosim.native import NativePlan
    from cdpr_cosim.cosim.recorder import Recorder

    cs = system.build(scenario(cfg))
    cs.initialize()
    ops = plan_of(cs)
    cs.plan = lambda: ops
    rec = Recorder(cs.real_columns, cs.boolean_columns, cs.n_steps, cs.n_steps)
    return cs, NativePlan(cs, rec)


def plan_length(cs: Any) -> int:
    """The number of operations in one exchange step of ``cs``'s plan."""
    return len(cs.plan())


def _dostep_ops(cs: Any) -> list[tuple[int, int]]:
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP

    return [(OP_DOSTEP, i) for i in range(len(cs.order))]


def _get_outputs_ops(cs: Any) -> list[tuple[int, int]]:
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP, OP_GET

    return [op for i, name in enumerate(cs.order) for op in [(OP_DOSTEP, i)] + [(OP_GET, b) for b in cs._gets[name]]]


def _fmu_work_ops(cs: Any) -> list[tuple[int, int]]:
    """doStep, then a GetReal of one output per FMU (a block of one variable added to the plan): the cheapest
    call after which every FMU has computed its outputs for the step."""
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP, OP_GET
    from cdpr_cosim.cosim.component import IOBlock

    ops = []
    for i, name in enumerate(cs.order):
        first = cs.blocks[cs._gets[name][0]]
        ops += [(OP_DOSTEP, i), (OP_GET, cs._add_block(IOBlock(cs.components[name], first.names[:1], "Real")))]
    return ops


#: the floors' plans: every FMU's doStep alone; plus a GetReal of one output; plus the GetReals of all the
#: outputs the master reads
FLOOR_OPS: dict[str, PlanOf] = {"dostep": _dostep_ops, "fmu_work": _fmu_work_ops, "get_outputs": _get_outputs_ops}


def breakdown_variants(names: list[str]) -> dict[str, PlanOf]:
    """Per component ``name`` of the closed loop (in plan order): ``"name.doStep"``, its doStep alone, and
    ``"name.doStep+get"``, its doStep and the GetReals of all its outputs the master reads."""
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP, OP_GET

    variants: dict[str, PlanOf] = {}
    for i, name in enumerate(names):
        variants[f"{name}.doStep"] = lambda cs, i=i: [(OP_DOSTEP, i)]
        variants[f"{name}.doStep+get"] = lambda cs, i=i, name=name: [(OP_DOSTEP, i)] + [
            (OP_GET, b) for b in cs._gets[name]]
    return variants


def run_plan(cs: Any, plan: Any) -> Measure:
    """Run every exchange step of ``plan`` (a NativePlan of ``cs``) from C, measured."""
    with Measure() as m:
        failure = plan.run(0, cs.n_steps)
    if failure is not None:
        raise RuntimeError(f"native plan failed: {failure}")
    return m


def python_dostep_loop(cs: Any) -> Measure:
    """Every exchange step of an initialized ``cs``: each component's ctypes fmi2DoStep called from a Python
    loop, no get/set, nothing recorded; measured."""
    calls = [(cs.components[name]._do_step, cs.components[name].handle) for name in cs.order]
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
    from cdpr_cosim import system
    from cdpr_cosim.cosim.algorithm import CoSimulation
    from cdpr_cosim.cosim.component import Component
    from cdpr_cosim.fmu.build import fmu_path

    sc = scenario(cfg)
    params = system.component_parameters(sc, system.start_equilibrium(sc))["plant"]
    plant = Component("plant", fmu_path("cdpr_plant"))
    plant.set_parameters(params)
    cs = CoSimulation({"plant": plant}, [], sc.step, sc.stop_time, engine="native")
    cs.initialize()
    return cs


def plant_c_loop(cs: Any) -> tuple[Measure, Any]:
    """The plant of :func:`plant_alone` stepped by the native plan loop (C), doSteps only; the measure and the
    final pose (6 values: x, y, z [m], alpha, beta, gamma [rad])."""
    from cdpr_cosim.cosim.algorithm import OP_DOSTEP
    from cdpr_cosim.cosim.component import IOBlock
    from cdpr_cosim.cosim.native import NativePlan
    from cdpr_cosim.cosim.recorder import Recorder

    plant, n = cs.components["plant"], cs.n_steps
    cs.plan = lambda: [(OP_DOSTEP, 0)]
    plan = NativePlan(cs, Recorder(cs.real_columns, cs.boolean_columns, n, n))
    m = run_plan(cs, plan)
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
    step, handle = plant._do_step, plant.handle
    with Measure() as m:
        for k in range(n):
            if step(handle, k * H, H, 1) > 1 or states.get() > 1:
                raise RuntimeError("plant step failed")
            record[k] = states.values
    return m, record[-1]

