"""The scenario section ``[sensing]``: sensors and a state estimator between the plant and the controller
(docs/sensing.md).

    [sensing]
    enabled = true              # default false: the loop as it always was, bit for bit
    seed = 3                    # the sensors' noise seed (default: the run's seed)
    sensors = { imu_latency = 1, encoder_counts_per_turn = 4096 }   # cdpr_sensors parameters
    estimator = { use_accel = 1 }                                    # cdpr_estimator parameters
    model_input = "command"     # what drives the estimator's model: "command" (default) or "load_cell"

With it the loop is plant -> sensors -> estimator -> controller: the sensors read the plant's true state and the
tensions it applies (the controller's command plus the force noise of any ``[[noise]]`` on ``plant.tension``,
mirrored), the estimator fuses their readings with its model driven by the controller's commanded tensions (or the
load cells'), and the controller reads the estimator's 12 pose and rate signals
instead of the plant's. Any rigid robot (the paper's, any robot file of 3 to 12 cables without elastic cables:
for n != 4 both FMUs are generated for its n cables, cdpr_cosim.fmu.robot_sensing), and the 4-cable robot on
straight elastic cables with winches (the encoders count the drums' angles, the estimator stretches the rest
lengths they read by the cables' tension: :func:`cdpr_cosim.system.robot_loop.describe`); catenary cables and
elastic robots of other than 4 cables are refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cdpr_cosim.scenario.validation import (
    ScenarioError,
    check_keys,
    did_you_mean,
    expect_boolean,
    expect_integer,
    expect_number,
    expect_string,
    expect_table,
)

__all__ = ["SENSING_INSTANCES", "SensingSettings", "parse_sensing", "sensing_to_dict"]

#: the instances ``[sensing]`` adds, in their Gauss-Seidel places after the plant
SENSING_INSTANCES = ("sensors", "estimator")
#: what drives the estimator's model: the controller's commanded tensions (known at once, exactly) or the load
#: cells' readings (offset, noise, a sample late)
MODEL_INPUTS = ("command", "load_cell")
#: a seed is a whole number the FMU's double holds exactly
MAX_SENSOR_SEED = 2 ** 53


@dataclass(frozen=True)
class SensingSettings:
    """``[sensing]``: on or off, the sensors' seed (None: the run's), parameter overrides of the two FMUs."""

    enabled: bool = False
    seed: int | None = None
    sensors: dict[str, float] = field(default_factory=dict)
    estimator: dict[str, float] = field(default_factory=dict)
    model_input: str = "command"


def _parameters(value: Any, where: str, fmu: str, ncables: int) -> dict[str, float]:
    """Parameter overrides of the FMU ``fmu`` as generated for ``ncables`` cables: each a parameter of it (not a
    geometry one: those are the robot's) within its declared min and max."""
    from cdpr_cosim.fmu.build import load_spec
    from cdpr_cosim.model.geometry import fmu_parameter_names

    geometry = set(fmu_parameter_names(ncables))
    table = expect_table(value, where)
    variables = {v.name: v for v in load_spec(fmu, ncables).variables if v.causality == "parameter"}
    out = {}
    for key, raw in table.items():
        var = variables.get(str(key))
        if var is None or var.name in geometry:
            own = sorted(n for n in variables if n not in geometry)
            raise ScenarioError(f"{where}.{key}: not a parameter of {fmu}{did_you_mean(str(key), own)} "
                                f"(its own: {', '.join(own)})")
        low = var.min if var.min is not None else -1e300
        high = var.max if var.max is not None else 1e300
        out[var.name] = expect_number(raw, f"{where}.{key}", low=low, high=high)
    return out


def parse_sensing(value: Any, where: str, ncables: int = 4) -> SensingSettings:
    """The ``[sensing]`` table of a robot with ``ncables`` cables (its per-cable parameters ``stiffness[1..n]``, ...);
    ScenarioError naming ``where`` and the key otherwise (an unknown FMU parameter, or one outside its declared
    range, too; whole-number and positivity checks are the FMUs', at initialization)."""
    table = expect_table(value, where)
    check_keys(table, ("enabled", "seed", "sensors", "estimator", "model_input"), where)
    seed = table.get("seed")
    return SensingSettings(
        enabled=expect_boolean(table.get("enabled", False), f"{where}.enabled"),
        seed=None if seed is None else expect_integer(seed, f"{where}.seed", 0, MAX_SENSOR_SEED),
        sensors=_parameters(table.get("sensors", {}), f"{where}.sensors", "cdpr_sensors", ncables),
        estimator=_parameters(table.get("estimator", {}), f"{where}.estimator", "cdpr_estimator", ncables),
        model_input=expect_string(table.get("model_input", "command"), f"{where}.model_input", MODEL_INPUTS))


def sensing_to_dict(s: SensingSettings) -> dict[str, Any]:
    """The section in the form :func:`parse_sensing` reads back to equal settings."""
    return {"enabled": s.enabled, **({"seed": s.seed} if s.seed is not None else {}), "sensors": dict(s.sensors),
            "estimator": dict(s.estimator), "model_input": s.model_input}


def check_sensing(s: SensingSettings, ncables: int, elastic: bool, where: str, catenary: bool = False) -> None:
    """Sensing is built for the rigid robots (any number of cables the plant has, 3..12) and for the 4-cable robot
    on straight elastic cables with winches (the encoders on the drums): ScenarioError naming ``where`` otherwise
    (catenary cables; elastic cables of another robot)."""
    if s.enabled and (catenary or (elastic and ncables != 4)):
        raise ScenarioError(f"{where}: the sensors and the estimator are built for rigid robots of 3 to 12 cables "
                            "and for the 4-cable robot on straight elastic cables with winches (this one has "
                            f"{ncables} {'catenary' if catenary else 'elastic'} cables)")
