"""The control law of a scenario's ``[controller]``: ``law``, the sway-damping law's ``design`` (and
``design_step``) and its on-line ``identify`` settings, each checked against the others and the coupling."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from cdpr_cosim.model.sway_damping import DESIGNS, LAWS
from cdpr_cosim.scenario.bounds import MIN_TIME
from cdpr_cosim.scenario.identify import parse_identify
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.scenario.validation import expect_number as _number
from cdpr_cosim.scenario.validation import expect_string as _string

if TYPE_CHECKING:
    from cdpr_cosim.scenario.schema import Scenario


def parse_law(sc: Scenario, ctrl: dict, where: Callable[[str], str]) -> None:
    """Set ``sc.law``, ``sc.design``, ``sc.design_step`` and ``sc.identify`` from the ``[controller]`` table
    ``ctrl`` (its keys already checked); ScenarioError (one line) for a setting of another law or design, or
    identification under a coupling other than Gauss-Seidel. Needs ``sc.algorithm``."""
    sc.law = _string(ctrl.get("law", sc.law), where("controller.law"), LAWS)
    sc.design = _string(ctrl.get("design", sc.design), where("controller.design"), DESIGNS)
    if sc.design != "continuous" and sc.law != "sway-damping":
        raise ScenarioError(f"{where('controller.design')}: \"{sc.design}\" is a design of law = \"sway-damping\", "
                            f"not of \"{sc.law}\"")
    if "design_step" in ctrl:
        if sc.design != "sampled":
            raise ScenarioError(f"{where('controller.design_step')}: a setting of design = \"sampled\"")
        sc.design_step = _number(ctrl["design_step"], where("controller.design_step"), positive=True, low=MIN_TIME,
                                 high=10.0)
    if "identify" in ctrl:
        sc.identify = parse_identify(ctrl["identify"], where("controller.identify"))
        if sc.identify.enabled and sc.law != "sway-damping":
            raise ScenarioError(f"{where('controller.identify')}: identification is a setting of law = "
                                f"\"sway-damping\", not of \"{sc.law}\"")
        if sc.identify.enabled and sc.algorithm != "gauss-seidel":
            raise ScenarioError(f"{where('controller.identify')}: identification needs algorithm = "
                                f"\"gauss-seidel\" (it takes the command it computes for a state to act over the "
                                f"step from it; {sc.algorithm}'s one-step delay breaks that)")
