"""The coupling keys of a scenario's ``[run]``: component steps (multi-rate), input extrapolation, the power
bonds' energy correction (``correction = "energy"``, :mod:`cdpr_cosim.cosim.correction`) and real-time pacing;
parsed here so that :mod:`cdpr_cosim.scenario` stays short. The semantics are in docs/scenarios.md
("Multi-rate, extrapolation, real time") and :mod:`cdpr_cosim.cosim.plan`.

Each check raises :class:`~cdpr_cosim.scenario.validation.ScenarioError` with a one-line message naming the file and
the key, like the rest of the schema.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from cdpr_cosim.cosim.connections import Connection
from cdpr_cosim.cosim.plan import EXTRAPOLATIONS, MAX_RATE
from cdpr_cosim.cosim.step_control import StepControlError, step_control_from_table
from cdpr_cosim.scenario.bounds import MAX_TIME, MIN_TIME
from cdpr_cosim.scenario.validation import ScenarioError, check_keys, shown
from cdpr_cosim.scenario.validation import expect_number as _number
from cdpr_cosim.scenario.validation import expect_string as _string
from cdpr_cosim.scenario.validation import expect_table as _table
from cdpr_cosim.timegrid import whole_multiple

if TYPE_CHECKING:
    from cdpr_cosim.scenario.schema import Scenario

#: the keys of [run] parsed here
COUPLING_RUN_KEYS = ("component_steps", "extrapolation", "real_time_factor", "step_control", "correction")
#: the choices of ``[run] correction`` (cosim.correction.CORRECTIONS)
CORRECTIONS = ("none", "energy")
#: the range of a real-time factor (simulated seconds per wall second)
REAL_TIME_RANGE = (1e-3, 1e6)


def parse_component_steps(sc: Scenario, run: dict, instances: tuple[str, ...], where: Callable[[str], str]) -> None:
    """``[run] component_steps = { controller = 0.01 }``: a component's own step [s], a whole multiple (>= 1)
    of ``run.step`` that divides ``run.stop_time``; sets ``sc.component_steps`` (only the steps > run.step).
    Needs sc.step, sc.stop_time and sc.on_discard."""
    table = _table(run.get("component_steps", {}), where("run.component_steps"))
    steps: dict[str, float] = {}
    for name, value in table.items():
        key = where(f"run.component_steps.{name}")
        if name not in instances:
            raise ScenarioError(f"{key}: no component '{name}' (known: {', '.join(instances)})")
        h = _number(value, key, positive=True, low=MIN_TIME, high=MAX_TIME)
        m = whole_multiple(h, sc.step)
        if m is None:
            raise ScenarioError(f"{key}: {h:g} s is not a whole multiple (>= 1) of the exchange step run.step = "
                                f"{sc.step:g} s")
        if m > MAX_RATE:
            raise ScenarioError(f"{key}: {h:g} s is {m} exchange steps; at most {MAX_RATE} are allowed")
        if whole_multiple(sc.stop_time, h) is None:
            raise ScenarioError(f"{key}: the stop time {sc.stop_time:g} s is not a whole multiple of {h:g} s")
        if m > 1:
            steps[name] = h
    if steps and sc.on_discard == "retry":
        raise ScenarioError(f"{where('run.component_steps')}: on_discard = \"retry\" cannot redo the steps of "
                            "components with their own step: use on_discard = \"stop\"")
    sc.component_steps = steps


def extrapolation_name(value: Any, where: str) -> str:
    """An extrapolation: ``"hold"``, ``"linear"`` or ``"quadratic"``, or its order 0, 1 or 2."""
    if isinstance(value, int) and not isinstance(value, bool):
        names = {order: name for name, order in EXTRAPOLATIONS.items()}
        if value not in names:
            raise ScenarioError(f"{where}: extrapolation order {shown(value)} is out of range (0 hold, 1 linear, "
                                "2 quadratic)")
        return names[value]
    return _string(value, where, tuple(EXTRAPOLATIONS))


def parse_extrapolation(sc: Scenario, run: dict, where: Callable[[str], str]) -> None:
    """``[run] extrapolation``: the default of every connection (hold); sets ``sc.extrapolation``. Needs
    sc.on_discard and sc.component_steps."""
    sc.extrapolation = extrapolation_name(run.get("extrapolation", "hold"), where("run.extrapolation"))
    check_extrapolation(sc, sc.extrapolation, where("run.extrapolation"))
    parse_correction(sc, run, where)


def parse_correction(sc: Scenario, run: dict, where: Callable[[str], str]) -> None:
    """``[run] correction``: "none" (default) or "energy", the power bonds' energy-conserving input correction
    (the Python engine; refused with engine = "native", on_discard = "retry" and component steps; a wiring
    without a power bond is refused when the run is built); sets ``sc.correction``."""
    key = where("run.correction")
    sc.correction = _string(run.get("correction", "none"), key, CORRECTIONS)
    if sc.correction == "none":
        return
    if sc.engine == "native":
        raise ScenarioError(f"{key}: \"{sc.correction}\" runs in the Python engine: use engine = \"auto\" or "
                            "\"python\"")
    if sc.on_discard == "retry":
        raise ScenarioError(f"{key}: on_discard = \"retry\" cannot redo corrected steps: use on_discard = \"stop\"")
    if sc.component_steps:
        raise ScenarioError(f"{key}: \"{sc.correction}\" is not combined with run.component_steps (multi-rate)")


def check_extrapolation(sc: Scenario, name: str, where: str) -> None:
    """An extrapolation other than hold needs on_discard = "stop" and no component step of its own."""
    if name == "hold":
        return
    if sc.on_discard == "retry":
        raise ScenarioError(f"{where}: on_discard = \"retry\" cannot redo steps with extrapolated inputs: use "
                            "on_discard = \"stop\"")
    if sc.component_steps:
        raise ScenarioError(f"{where}: \"{name}\" is not combined with run.component_steps (multi-rate): the "
                            "components with their own step exchange by hold")


def extrapolation_orders(sc: Scenario, connections: list) -> dict[tuple[str, str], int]:  # noqa: ANN001
    """The extrapolation order of every input the ``connections`` (:class:`~cdpr_cosim.cosim.connections.
    Connection`) feed that does not hold: its ``[[connection]]`` entry's, else ``[run] extrapolation``."""
    orders = {}
    for conn in connections:
        name = sc.connection_extrapolation.get(f"{conn.dst}.{conn.dst_var}", sc.extrapolation)
        if EXTRAPOLATIONS[name]:
            orders[(conn.dst, conn.dst_var)] = EXTRAPOLATIONS[name]
    return orders


def parse_real_time(sc: Scenario, run: dict, where: Callable[[str], str]) -> None:
    """``[run] real_time_factor``: pace the run at that many simulated seconds per wall second (off by
    default); sets ``sc.real_time_factor``."""
    if "real_time_factor" in run:
        sc.real_time_factor = _number(run["real_time_factor"], where("run.real_time_factor"), positive=True,
                                      low=REAL_TIME_RANGE[0], high=REAL_TIME_RANGE[1])


def parse_step_control(sc: Scenario, run: dict, where: Callable[[str], str]) -> None:
    """``[run] step_control = { method = "ecco" | "error", ... }``: an adaptive exchange step
    (:mod:`cdpr_cosim.cosim.step_control`: the keys, defaults and what it is not combined with); sets
    ``sc.step_control``. Needs sc.step and sc.system_ssp; the rest is checked when the run is built."""
    if "step_control" not in run:
        return
    try:
        sc.step_control = step_control_from_table(run["step_control"], sc.step, where("run.step_control"))
    except StepControlError as exc:
        raise ScenarioError(str(exc)) from None
    if sc.system_ssp is not None:
        raise ScenarioError(f"{where('run.step_control')}: not for an SSP system ([system] ssp)")


def component_rates(sc: Scenario) -> dict[str, int]:
    """Each component's own step as a whole number of exchange steps (only those > 1)."""
    rates = {name: whole_multiple(h, sc.step) for name, h in sc.component_steps.items()}
    return {name: m for name, m in rates.items() if m is not None and m > 1}


def coupling_to_dict(sc: Scenario) -> dict[str, Any]:
    """The coupling keys of ``[run]`` in canonical form (only those that differ from the defaults)."""
    out: dict[str, Any] = {"component_steps": dict(sc.component_steps)} if sc.component_steps else {}
    if sc.extrapolation != "hold":
        out["extrapolation"] = sc.extrapolation
    if sc.real_time_factor is not None:
        out["real_time_factor"] = sc.real_time_factor
    if sc.step_control is not None:
        out["step_control"] = sc.step_control.table()
    if sc.correction != "none":
        out["correction"] = sc.correction
    return out


def ssp_coupling(sc: Scenario) -> dict[str, Any]:
    """The coupling keys of an SSP scenario for :func:`~cdpr_cosim.ssp.run.run_ssp` (its ``extras``, recorded
    in run.json's settings); only those that differ from the defaults. ``correction`` is refused (ScenarioError):
    an SSP run has no power-bond correction."""
    if sc.correction != "none":
        raise ScenarioError(f"{sc.source or '<scenario>'}: run.correction: not for an SSP system (the master's "
                            "power-bond correction needs the bonds of the project's own wiring)")
    out: dict[str, Any] = {}
    if sc.component_steps:
        out["component_steps"] = dict(sc.component_steps)
    if sc.extrapolation != "hold":
        out["extrapolation"] = sc.extrapolation
    if sc.real_time_factor is not None:
        out["real_time_factor"] = sc.real_time_factor
    return out


def coupling_arguments(extras: dict, step: float, n_steps: int, names: list[str], connections: list[Connection],
                       where: str) -> dict[str, Any]:
    """The CoSimulation keywords (rates, extrapolation, real_time_factor) of an SSP run's ``extras``, checked
    (an edited run.json too): ScenarioError naming ``where`` and the key."""
    check_keys(extras, ("component_steps", "extrapolation", "real_time_factor"), where)
    rates = {}
    for name, h in _table(extras.get("component_steps", {}), f"{where}.component_steps").items():
        key = f"{where}.component_steps.{name}"
        if name not in names:
            raise ScenarioError(f"{key}: no component '{name}' (known: {', '.join(names)})")
        m = whole_multiple(_number(h, key, positive=True), step)
        if m is None or m > MAX_RATE or n_steps % m:
            raise ScenarioError(f"{key}: {h:g} s must be a whole multiple of the step {step:g} s (at most "
                                f"{MAX_RATE}) that divides the run's {n_steps} exchange steps")
        if m > 1:
            rates[name] = m
    extrapolation = _string(extras.get("extrapolation", "hold"), f"{where}.extrapolation",
                                  tuple(EXTRAPOLATIONS))
    if rates and extrapolation != "hold":
        raise ScenarioError(f"{where}.extrapolation: \"{extrapolation}\" is not combined with component_steps")
    order = EXTRAPOLATIONS[extrapolation]
    factor = extras.get("real_time_factor")
    if factor is not None:
        factor = _number(factor, f"{where}.real_time_factor", low=REAL_TIME_RANGE[0], high=REAL_TIME_RANGE[1])
    return {"rates": rates, "extrapolation": {(c.dst, c.dst_var): order for c in connections} if order else {},
            "real_time_factor": factor}
