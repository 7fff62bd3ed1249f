"""Coupling variants of a sweep: a coupling order with an input extrapolation, ``"jacobi+linear"``, as one value of
``[steps] algorithms`` (so the extrapolation is a sweep axis: each variant has its own rows, fits, boundary
and curve on the plots). A plain order (``"jacobi"``) keeps the scenario's own ``[run] extrapolation``.
"""

from __future__ import annotations

from cdpr_cosim.cosim.algorithm import ALGORITHMS
from cdpr_cosim.cosim.plan import EXTRAPOLATIONS
from cdpr_cosim.scenario.parse import with_overrides
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError

#: every variant a sweep accepts, in a stable order
VARIANTS = (*ALGORITHMS, *(f"{a}+{x}" for a in ALGORITHMS for x in EXTRAPOLATIONS))


def split_variant(variant: str) -> tuple[str, str | None]:
    """``"jacobi+linear"`` -> ``("jacobi", "linear")``; ``"jacobi"`` -> ``("jacobi", None)`` (ValueError for
    anything else)."""
    if variant not in VARIANTS:
        raise ValueError(f"coupling variant {variant!r} is not one of {', '.join(VARIANTS)}")
    algorithm, _, extrapolation = variant.partition("+")
    return algorithm, extrapolation or None


def variant_scenario(sc: Scenario, step: float, seed: int | None, variant: str) -> Scenario:
    """The scenario at ``step`` with ``seed`` and the variant's coupling order and extrapolation, through the
    scenario's own checks (:func:`~cdpr_cosim.scenario.parse.with_overrides`; ScenarioError)."""
    algorithm, extrapolation = split_variant(variant)
    try:
        return with_overrides(sc, step=step, seed=seed, algorithm=algorithm, extrapolation=extrapolation)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
