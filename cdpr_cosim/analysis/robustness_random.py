"""Random model errors for a robustness study: the ``[random]`` table, its draws and their census.

A study file may add, after or instead of its ``[[case]]`` list,

    [random]
    draws = 200                          # cases drawn (1..1000 together with the fixed cases)
    seed = 1                             # the draws are a pure function of the table
    payload_mass_scale = [0.8, 1.2]      # uniform in [low, high] (low = high: that value)
    com_depth_scale = [0.8, 1.2]         # uniform in [low, high]
    anchor_offset = 0.02                 # [m] each of the 12 anchor coordinates uniform in [-a, a]

Each draw is a case named ``draw <k>`` (k = 1..draws) and is drawn
in this order from ``numpy.random.default_rng(seed)``: the payload scale, the depth scale, then the 12 anchor
offsets (anchor[1].x, .y, .z, anchor[2].x, ...), so a draw does not depend on the number of draws after it.

The census classifies every case as *holds* (completed with a tilt below 90 deg), *tumbles* (completed with a
larger tilt) or *fails* (the run stopped), with the 95 % Wilson interval of each probability, and counts the cases
that hold and *settle*: within 1 cm of the end point with a residual sway below 0.05 deg after the move (a wrong
model leaves a steady error of millimetres; a sway that does not decay is not holding the platform still).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cdpr_cosim.scenario.validation import ScenarioError, check_keys, expect_integer, expect_number, expect_table
from cdpr_cosim.studies.census_report import wilson_interval

__all__ = ["OUTCOMES", "RandomSpec", "census_lines", "draw_cases", "outcome", "parse_random", "settles"]


class CaseResult(Protocol):
    """What the census reads of a case's result (:class:`cdpr_cosim.analysis.robustness.CaseResult`)."""

    status: str
    max_tilt_deg: float
    final_position_error_m: float
    residual_sway_deg: float


_KEYS = ("draws", "seed", "payload_mass_scale", "com_depth_scale", "anchor_offset")
#: the largest anchor_offset bound [m]: beyond a metre the "model error" is another robot
MAX_ANCHOR_OFFSET = 1.0
#: a case's outcome classes, in the census's order
OUTCOMES = ("holds", "tumbles", "fails")
#: a case that holds also *settles* when it ends within this distance of the end point [m] ...
SETTLED_ERROR_M = 0.01
#: ... and its residual sway after the move (half the peak-to-peak of alpha, beta) is below this [deg]
SETTLED_SWAY_DEG = 0.05


@dataclass(frozen=True)
class RandomSpec:
    """The ``[random]`` table (see the module docstring): ranges (low, high) of the scales, the anchor
    coordinates' bound [m]."""

    draws: int
    seed: int
    payload_mass_scale: tuple[float, float] = (1.0, 1.0)
    com_depth_scale: tuple[float, float] = (1.0, 1.0)
    anchor_offset: float = 0.0


def _scale_range(value: object, where: str, high: float) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(f"{where}: expected [low, high], got {value!r:.60}")
    low = expect_number(value[0], f"{where}[0]", positive=True, high=high)
    top = expect_number(value[1], f"{where}[1]", positive=True, high=high)
    if top < low:
        raise ScenarioError(f"{where}: low {low:g} is above high {top:g}")
    return low, top


def parse_random(value: object, where: str, max_draws: int, max_scale: float) -> RandomSpec:
    """The checked ``[random]`` table; ``where`` names it in errors (``<file>: random``), ``max_draws`` is what
    the fixed cases leave of the study's case limit."""
    table = expect_table(value, where)
    check_keys(table, _KEYS, where)
    for key in ("draws", "seed"):
        if key not in table:
            raise ScenarioError(f"{where}.{key}: required")
    if max_draws < 1:
        raise ScenarioError(f"{where}.draws: the [[case]] list already has the most cases a study may have")
    return RandomSpec(
        draws=expect_integer(table["draws"], f"{where}.draws", 1, max_draws),
        seed=expect_integer(table["seed"], f"{where}.seed", 0),
        payload_mass_scale=_scale_range(table.get("payload_mass_scale", [1.0, 1.0]), f"{where}.payload_mass_scale",
                                        max_scale),
        com_depth_scale=_scale_range(table.get("com_depth_scale", [1.0, 1.0]), f"{where}.com_depth_scale", max_scale),
        anchor_offset=expect_number(table.get("anchor_offset", 0.0), f"{where}.anchor_offset", nonneg=True,
                                    high=MAX_ANCHOR_OFFSET),
    )


def draw_cases(spec: RandomSpec, anchor_names: tuple[str, ...]) -> list[dict]:
    """The spec's ``draws`` cases, each the keyword arguments of a :class:`cdpr_cosim.analysis.robustness.Case`
    (name, payload_mass_scale, com_depth_scale, anchor_offset); ``anchor_names`` the 12 anchor coordinates in
    drawing order."""
    rng = np.random.default_rng(spec.seed)
    cases = []
    for k in range(spec.draws):
        mass = float(rng.uniform(*spec.payload_mass_scale))
        depth = float(rng.uniform(*spec.com_depth_scale))
        offsets = rng.uniform(-spec.anchor_offset, spec.anchor_offset, len(anchor_names))
        cases.append({"name": f"draw {k + 1}", "payload_mass_scale": mass, "com_depth_scale": depth,
                      "anchor_offset": {n: float(d) for n, d in zip(anchor_names, offsets, strict=True)}})
    return cases


def outcome(r: CaseResult) -> str:
    """holds | tumbles | fails (see the module docstring)."""
    if r.status != "completed":
        return "fails"
    return "holds" if r.max_tilt_deg < 90.0 else "tumbles"


def settles(r: CaseResult) -> bool:
    """Holds, ends within :data:`SETTLED_ERROR_M` of the end point and sways less than :data:`SETTLED_SWAY_DEG`
    after the move."""
    return (outcome(r) == "holds" and r.final_position_error_m <= SETTLED_ERROR_M
            and r.residual_sway_deg < SETTLED_SWAY_DEG)


def census_lines(rows: list[CaseResult], title: str) -> list[str]:
    """Markdown lines: each outcome's count, probability and 95 % Wilson interval over ``rows``, and the final
    position error of the cases that hold (median, max)."""
    n = len(rows)
    lines = [f"### {title}: {n} cases", "", "| outcome | cases | probability | 95 % interval |", "|---|---|---|---|"]
    for name in OUTCOMES:
        k = sum(1 for r in rows if outcome(r) == name)
        low, high = wilson_interval(k, n)
        lines.append(f"| {name} | {k} | {k / n:.3f} | [{low:.3f}, {high:.3f}] |")
    settled = sum(1 for r in rows if settles(r))
    low, high = wilson_interval(settled, n)
    lines.append(f"| holds and settles (within {1e3 * SETTLED_ERROR_M:g} mm, residual sway below {SETTLED_SWAY_DEG:g} "
                 f"deg) | {settled} | {settled / n:.3f} | [{low:.3f}, {high:.3f}] |")
    held = [1e3 * r.final_position_error_m for r in rows if outcome(r) == "holds"
            and math.isfinite(r.final_position_error_m)]
    if held:
        lines += ["", f"Final position error of the cases that hold: median {float(np.median(held)):.3f} mm, "
                  f"max {max(held):.3f} mm; within 1 mm: {sum(1 for e in held if e <= 1.0)}, within 1 cm: "
                  f"{sum(1 for e in held if e <= 10.0)}."]
    return lines
