"""What the controller does when it learns that a cable is lost (docs/recovery.md): the ``[controller]`` keys
``on_cable_loss`` ("ignore" | "redistribute" | "descend"), ``cable_loss_delay`` and the descent's
``descent_speed`` / ``descent_z``, and the controller FMU parameters they give (docs/recovery.md).

A scenario's ``break_cable = i`` event sets the plant's ``cable_broken[i]`` and the controller's input
``cable_lost[i]`` at the same exchange point (:mod:`cdpr_cosim.cosim.events`); the controller acts on it
``cable_loss_delay`` seconds later, or ignores it (``"ignore"``, the default: every earlier result unchanged).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.scenario.validation import expect_number as _number
from cdpr_cosim.scenario.validation import expect_string as _string

#: the strategies, by scenario name; the controller FMU parameter ``on_cable_loss`` (:data:`CODES`)
STRATEGIES = ("ignore", "redistribute", "descend")
CODES = {"ignore": 0.0, "redistribute": 1.0, "descend": 1.0}
#: the [controller] keys of this module
RECOVERY_KEYS = ("on_cable_loss", "cable_loss_delay", "descent_speed", "descent_z", "descent_hold")
#: what the descent holds besides z, by scenario name; the FMU parameter ``descent_hold`` is the index
HOLDS = ("position", "level")


@dataclass(frozen=True)
class RecoverySettings:
    """``strategy`` one of :data:`STRATEGIES`; ``delay`` [s] the detection delay; ``descent_speed`` [m/s] and
    ``descent_z`` [m] the controlled descent's reference speed and final height, ``descent_hold`` what it holds
    besides z (:data:`HOLDS`: x and y, or the platform level; strategy "descend")."""

    strategy: str = "ignore"
    delay: float = 0.0
    descent_speed: float = 0.2
    descent_z: float = 0.3
    descent_hold: str = "position"

    def fmu_parameters(self) -> dict[str, float]:
        """The controller FMU's parameters (none for "ignore": the FMU's defaults, the results as they were)."""
        if self.strategy == "ignore":
            return {}
        out = {"on_cable_loss": CODES[self.strategy], "cable_loss_delay": self.delay}
        if self.strategy == "descend":
            out.update({"descent_speed": self.descent_speed, "descent_z": self.descent_z,
                        "descent_hold": float(HOLDS.index(self.descent_hold))})
        return out

    def to_dict(self) -> dict[str, float | str]:
        """The scenario keys (empty for the default)."""
        if self.strategy == "ignore":
            return {}
        out: dict[str, float | str] = {"on_cable_loss": self.strategy, "cable_loss_delay": self.delay}
        if self.strategy == "descend":
            out.update({"descent_speed": self.descent_speed, "descent_z": self.descent_z,
                        "descent_hold": self.descent_hold})
        return out


def parse_recovery(ctrl: Mapping, where: Callable[[str], str], ncables: int, law: str) -> RecoverySettings:
    """The recovery settings of the ``[controller]`` table ``ctrl`` (its keys already checked) of a scenario whose
    robot has ``ncables`` cables and whose controller runs ``law``; ScenarioError (one line) for a strategy that
    controller does not have, or a setting of another strategy."""
    strategy = _string(ctrl.get("on_cable_loss", "ignore"), where("controller.on_cable_loss"), STRATEGIES)
    if strategy == "redistribute" and ncables == 4:
        raise ScenarioError(f"{where('controller.on_cable_loss')}: \"{strategy}\" needs a robot whose controller "
                            "has cables to spare (the generated controller, n != 4 cables); the 4-cable robot "
                            "has \"descend\"")
    if strategy == "descend" and (ncables != 4 or law != "paper"):
        raise ScenarioError(f"{where('controller.on_cable_loss')}: \"descend\" is a strategy of the 4-cable robot's "
                            f"controller with law = \"paper\" (this scenario: {ncables} cables, law \"{law}\")")
    if strategy == "ignore" and "cable_loss_delay" in ctrl:
        raise ScenarioError(f"{where('controller.cable_loss_delay')}: a setting of on_cable_loss = \"redistribute\" "
                            "or \"descend\"")
    for key in ("descent_speed", "descent_z", "descent_hold"):
        if key in ctrl and strategy != "descend":
            raise ScenarioError(f"{where('controller.' + key)}: a setting of on_cable_loss = \"descend\"")
    defaults = RecoverySettings()
    delay = _number(ctrl.get("cable_loss_delay", 0.0), where("controller.cable_loss_delay"), nonneg=True,
                    high=1e6)
    speed = _number(ctrl.get("descent_speed", defaults.descent_speed), where("controller.descent_speed"),
                    positive=True, high=100.0)
    z = _number(ctrl.get("descent_z", defaults.descent_z), where("controller.descent_z"), low=-1e3, high=1e3)
    hold = _string(ctrl.get("descent_hold", defaults.descent_hold), where("controller.descent_hold"), HOLDS)
    return RecoverySettings(strategy, delay, speed, z, hold)
