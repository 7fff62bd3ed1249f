"""Coupling variants of a sweep: a coupling order with an input extrapolation, ``"jacobi+linear"``, with an adaptive
step control, ``"gauss-seidel+ecco"`` / ``"gauss-seidel+error"``, or with the power bonds' energy correction at the
fixed step, ``"gauss-seidel+energy"`` (:mod:`cdpr_cosim.cosim.correction`), as one value of ``[steps] algorithms``
(so the extrapolation, the step control and the correction are sweep axes: each variant has its own rows, fits,
boundary and curve on the plots). A plain order (``"jacobi"``) keeps the scenario's own ``[run] extrapolation`` and
runs at the fixed step. With a step control the sweep's step is the initial step, and min_step, max_step are the
defaults (step / 10, step * 10) unless the scenario's own ``[run] step_control`` sets them
(:mod:`cdpr_cosim.cosim.step_control`); the row's ``n_steps`` is then the nominal stop_time / step, not the number
of steps the controller took (summary.txt's ``steps_accepted`` of a kept run says that).
"""

from __future__ import annotations

from cdpr_cosim.cosim.algorithm import ALGORITHMS
from cdpr_cosim.cosim.correction import CORRECTIONS
from cdpr_cosim.cosim.plan import EXTRAPOLATIONS
from cdpr_cosim.cosim.step_control import METHODS, StepControlError, step_control_from_table
from cdpr_cosim.scenario.parse import with_overrides
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError

#: the corrections a variant can name (all but "none")
VARIANT_CORRECTIONS = tuple(c for c in CORRECTIONS if c != "none")
#: every variant a sweep accepts, in a stable order
VARIANTS = (*ALGORITHMS, *(f"{a}+{x}" for a in ALGORITHMS for x in EXTRAPOLATIONS),
            *(f"{a}+{m}" for a in ALGORITHMS for m in METHODS),
            *(f"{a}+{c}" for a in ALGORITHMS for c in VARIANT_CORRECTIONS))


def split_variant(variant: str) -> tuple[str, str | None]:
    """``"jacobi+linear"`` -> ``("jacobi", "linear")``; ``"jacobi"`` and ``"jacobi+ecco"`` -> ``("jacobi",
    None)`` (the extrapolation; ValueError for anything else)."""
    if variant not in VARIANTS:
        raise ValueError(f"coupling variant {variant!r} is not one of {', '.join(VARIANTS)}")
    algorithm, _, extrapolation = variant.partition("+")
    return algorithm, (extrapolation if extrapolation in EXTRAPOLATIONS else None)


def variant_method(variant: str) -> str | None:
    """The step-control method of a variant: ``"jacobi+ecco"`` -> ``"ecco"``; None for a fixed step."""
    method = variant.partition("+")[2]
    return method if method in METHODS else None


def variant_correction(variant: str) -> str | None:
    """The input correction of a variant: ``"jacobi+energy"`` -> ``"energy"``; None for the others."""
    correction = variant.partition("+")[2]
    return correction if correction in VARIANT_CORRECTIONS else None


def variant_scenario(sc: Scenario, step: float, seed: int | None, variant: str) -> Scenario:
    """The scenario at ``step`` with ``seed`` and the variant's coupling order, extrapolation and step control,
    through the scenario's own checks (:func:`~cdpr_cosim.scenario.parse.with_overrides`; ScenarioError). A
    plain or extrapolating variant runs at the fixed step even where the scenario has a step control; a
    correcting variant runs at the fixed step with that correction (the others keep the scenario's own)."""
    algorithm, extrapolation = split_variant(variant)
    correction = variant_correction(variant)
    where = f"{sc.source or '<scenario>'}: run.engine"
    if correction is not None and sc.engine == "native":
        raise ScenarioError(f"{where}: 'native' cannot run the variant {variant} (the correction runs in Python): "
                            "use engine \"auto\" or \"python\"")
    try:
        out = with_overrides(sc, step=step, seed=seed, algorithm=algorithm, extrapolation=extrapolation,
                             correction=correction)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    method = variant_method(variant)
    if method is None:
        out.step_control = None
        return out
    own = {} if sc.step_control is None else {k: v for k, v in sc.step_control.table().items()
                                              if k not in ("initial_step", "min_step", "max_step")}
    try:
        out.step_control = step_control_from_table({**own, "method": method}, step,
                                                   f"{sc.source or '<scenario>'}: run.step_control (variant {variant})")
    except StepControlError as exc:
        raise ScenarioError(str(exc)) from None
    if out.engine == "native":
        raise ScenarioError(f"{where}: 'native' cannot run the variant {variant} (the adaptive loop runs in "
                            "Python): use engine \"auto\" or \"python\"")
    return out
