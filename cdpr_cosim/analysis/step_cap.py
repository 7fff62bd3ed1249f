"""The stability cap of an adaptive exchange step: ``[run] step_control = { ..., cap = "stability" }``.

Before the run, the loop's exchange-step stability boundary is computed once with the analysis of
``cdpr-cosim stability`` for the scenario's coupling (``[run] algorithm``), and max_step is lowered to
``cap_safety`` (default 0.8) times it (:meth:`cdpr_cosim.cosim.step_control.StepControl.capped`):

- **the winch loop** (elastic cables, winches, drives: :mod:`cdpr_cosim.analysis.winch_loop`): the largest
  stable step of the whole loop identified through the scenario's FMUs (impulses into the winches' tension
  inputs, ERA: :func:`~cdpr_cosim.analysis.winch_loop.analyze`), at the start of the path (t = 0, the
  reference at rest there) and at the hold point, searched from max_step down (halved until stable, then
  bisected to :data:`WINCH_REL_TOL`: only the steps the controller may take matter, and the large ones are
  the cheap ones); the boundary is the smaller of the two (on winch_damped the start's, 1.51 ms Gauss-Seidel /
  0.92 ms Jacobi, against 1.98 / 1.53 ms at the hold), max_step itself where the loop is stable there.
  Catenary cables and ``[[instance]]`` entries are refused (the analysis does not model them).
- **the rigid loop** (the paper's 4-cable robot: :mod:`cdpr_cosim.analysis.along_path`): the exact frozen-time
  linearization at :data:`PATH_POINTS` points of the path, the smallest boundary over them (searched up to
  :data:`SEARCH_MAX` s; a loop stable to there is capped at it). The paper's law, which no step stabilizes at
  the hold point (README, "How stable is the co-simulation at step H?"), is refused: there is no boundary.

A frozen-time or fixed-step boundary is a necessary condition, not a proof for a step that changes from step
to step: hence the margin. Where the analysis does not apply, ``cap = "stability"`` fails the run's setup with
one line (StabilityError). The boundary of one scenario is computed once per process (:func:`stability_boundary`
keeps it by the scenario's content).
"""

from __future__ import annotations

import dataclasses
import json
import math

from cdpr_cosim.analysis.exact import StabilityError
from cdpr_cosim.cosim.step_control import StepControlError
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError

__all__ = ["PATH_POINTS", "SEARCH_MAX", "WINCH_REL_TOL", "apply_stability_cap", "stability_boundary"]

#: points of the path at which the rigid loop is linearized
PATH_POINTS = 21
#: the largest step [s] the rigid loop's boundary search tries
SEARCH_MAX = 0.1
#: the winch loop's bisection: to this relative width (each step tried is 17 co-simulations of 2.5 s)
WINCH_REL_TOL = 0.03
_BOUNDARIES: dict[str, dict] = {}


def _key(sc: Scenario) -> str:
    from cdpr_cosim.scenario.parse import scenario_to_dict

    data = scenario_to_dict(sc)
    control = data.get("run", {}).pop("step_control", None)
    bounds = [] if sc.step_control is None else [sc.step_control.min_step, sc.step_control.max_step]
    return json.dumps([data, bounds, control is not None], sort_keys=True, default=str)


def stability_boundary(sc: Scenario) -> dict:
    """{"boundary_s": the loop's stability boundary [s], "loop": "winch" | "rigid", "algorithm", "where": the
    point that sets it, "how": the analysis, in words} for scenario ``sc`` at its coupling (module docstring).
    StabilityError (one line) where the analysis does not apply or finds no stable step."""
    key = _key(sc)
    if key not in _BOUNDARIES:
        fixed = dataclasses.replace(sc, step_control=None)  # the analysis runs the loop at fixed steps
        control = sc.step_control
        _BOUNDARIES[key] = (_winch_boundary(fixed, control.max_step, control.min_step)
                            if sc.robot is not None and sc.robot.elastic else _rigid_boundary(fixed))
    return dict(_BOUNDARIES[key])


def _winch_boundary(sc: Scenario, max_step: float, min_step: float) -> dict:
    from cdpr_cosim.analysis.winch_loop import analyze, check_supported

    check_supported(sc, "identify", "master")
    found = []
    for at, where in ((0.0, "the start (t = 0)"), (None, "the hold point")):
        def stable(h: float, at: float | None = at) -> bool:
            return analyze(sc, h, sc.algorithm, at).spectral_radius <= 1.0

        hi = max_step
        if stable(hi):
            found.append((hi, None, where))
            continue
        lo = hi / 2
        while not stable(lo):
            if lo < min_step:
                raise StabilityError(f"the winch loop at {where} is unstable at every step down to {lo:.3g} s, below "
                                     "min_step (with the paper's law no step is asymptotically stable): there is no "
                                     "boundary to cap at")
            lo, hi = lo / 2, lo
        while hi / lo > 1.0 + WINCH_REL_TOL:
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if stable(mid) else (lo, mid)
        found.append((lo, hi, where))
    lo, hi, where = min(found, key=lambda f: f[0])
    return {"boundary_s": lo, "smallest_unstable_s": hi, "loop": "winch", "algorithm": sc.algorithm, "where": where,
            "stable_at_max_step": hi is None,
            "how": "the whole winch loop identified through the scenario's FMUs (cdpr-cosim stability --method "
                   "identify) at the start and the hold point, from max_step halved until stable, then bisected "
                   f"to {WINCH_REL_TOL:.0%}; the smaller (max_step where stable there)"}


def _rigid_boundary(sc: Scenario) -> dict:
    from cdpr_cosim.analysis.along_path import along_path

    if sc.instances:
        raise StabilityError("the stability analysis linearizes the paper's loop of a rigid plant, trajectory and "
                             "controller; this scenario's [[instance]] entries are not modelled")
    if sc.robot is not None and sc.robot.ncables != 4:
        raise StabilityError(f"the rigid loop's linearization is the paper's 4-cable loop; this robot has "
                             f"{sc.robot.ncables} cables")
    res = along_path(sc, PATH_POINTS, sc.step, [sc.algorithm], max_step=SEARCH_MAX)
    worst = res.worst[sc.algorithm]
    if "error" in worst:
        raise StabilityError(f"the rigid loop's linearization failed: {worst['error']}")
    if worst["stable_to_max"]:
        boundary = SEARCH_MAX
    elif not worst["boundary_step"]:
        raise StabilityError(f"the loop is not asymptotically stable at any step (unstable already at the "
                             f"smallest step tried, at t = {worst['boundary_time']:g} s of the path; the paper's "
                             "law is at every step): there is no boundary to cap at")
    else:
        boundary = worst["boundary_step"]
    return {"boundary_s": boundary, "loop": "rigid", "algorithm": sc.algorithm,
            "where": f"the path at t = {worst['boundary_time']:g} s", "stable_to_search_max": worst["stable_to_max"],
            "how": f"the exact frozen-time linearization at {PATH_POINTS} points of the path (cdpr-cosim stability "
                   "--along-path), the smallest boundary"}


def apply_stability_cap(sc: Scenario) -> Scenario:
    """``sc`` itself, or with ``step_control.cap = "stability"`` a copy whose step control has max_step capped
    at cap_safety x :func:`stability_boundary`; ScenarioError (one line naming the file and the key) where it
    cannot."""
    control = sc.step_control
    if control is None or control.cap != "stability" or control.cap_record is not None:
        return sc
    where = f"{sc.source or '<scenario>'}: run.step_control.cap"
    try:
        capped = control.capped(stability_boundary(sc))
    except StabilityError as exc:
        raise ScenarioError(f"{where}: \"stability\": {exc}") from None
    except StepControlError as exc:
        raise ScenarioError(f"{sc.source or '<scenario>'}: {exc}") from None
    return dataclasses.replace(sc, step_control=capped)
