"""What the linearized loop predicts for a step-size sweep: the growth per second of each (step, coupling order)
and the asymptotic stability boundary, beside the runs' finite-horizon verdicts.

:class:`LinearPredictions` linearizes the loop at the hold point at the end of the scenario's path (the
reference model of the project's FMUs, :mod:`cdpr_cosim.analysis.exact`): the fixed point and the plant's
and the control law's derivatives there once (they do not depend on the step), then the exchange-step
Jacobian at each distinct (step, coupling order) from them
(:class:`~cdpr_cosim.analysis.linearization.LoopDerivatives`: the Jacobian
:func:`cdpr_cosim.analysis.exact.analyze` differentiates from the whole map, without its cost), kept: the
prediction ignores the noise, so every seed of a step shares it. Each sweep row gets

* ``predicted_growth_per_s``: rho**(1/H), the factor per second by which the slowest-decaying (or fastest-
  growing) perturbation of the loop at the hold point changes [-]; > 1: no asymptotic stability;
* ``predicted_growth_note``: empty, or why there is no prediction (NaN): no fixed point there, an unusable step.

:meth:`LinearPredictions.boundary` is :func:`~cdpr_cosim.analysis.exact.asymptotic_boundary` on the sweep's
steps (the largest H with spectral radius <= 1, refined by bisection on the linearization), from the same
cache; where no step is asymptotically stable it says so.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from cdpr_cosim.analysis.modes import growth_per_second
from cdpr_cosim.scenario.schema import Scenario

__all__ = ["COLUMNS", "LinearPredictions"]

#: the columns a sweep row gets from the linearization
COLUMNS = ("predicted_growth_per_s", "predicted_growth_note")

_FAILURES = (ValueError, ArithmeticError)  # StabilityError is a ValueError; the model raises these at a singularity


def _key(step: float, algorithm: str) -> tuple[float, str]:
    return (float(step), algorithm)


class LinearPredictions:
    """Spectral radius and growth per second at the hold point of ``scenario``, per (step, coupling order).

    ``entries`` maps (step [s], algorithm) to {"spectral_radius", "growth_per_second", "note"}; ``seconds``
    is the time spent computing them [s]; ``derivatives`` the loop's derivatives at the fixed point (None
    before the first entry, or where there is no fixed point: ``failure`` says why; a sampled design of the
    sway-damping law has its own per (step, coupling), as each run designs its gains for its step).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.entries: dict[tuple[float, str], dict] = {}
        self.seconds = 0.0
        self.derivatives = None
        self.failure = ""

    def _derivatives(self, step: float):  # noqa: ANN202
        """The loop's derivatives at the fixed point, taken once at the scenario's own step (not at whichever
        step is asked first: the fixed point's last bits would then depend on the order of the runs)."""
        from cdpr_cosim.analysis.exact import operating_point
        from cdpr_cosim.analysis.linearization import loop_derivatives

        if self.derivatives is None and not self.failure:
            try:
                emap, fp = operating_point(self.scenario, self.scenario.step, "gauss-seidel")
                self.derivatives = loop_derivatives(emap, fp.z, self.scenario.integrator_step)
            except _FAILURES as exc:
                self.failure = " ".join(str(exc).split()) or type(exc).__name__
        return self.derivatives

    def _sampled(self) -> bool:
        return self.scenario.law == "sway-damping" and self.scenario.design == "sampled"

    def _sampled_derivatives(self, step: float, algorithm: str):  # noqa: ANN202
        """A sampled design's derivatives: its gains depend on the step it is designed for (each run's own step,
        or ``[controller] design_step``) and on the coupling, so they are taken per (step, coupling)."""
        from cdpr_cosim.analysis.exact import operating_point
        from cdpr_cosim.analysis.linearization import loop_derivatives

        key = (step if self.scenario.design_step is None else None, algorithm)
        cache = self.__dict__.setdefault("_per_design", {})
        if key not in cache:
            emap, fp = operating_point(self.scenario, step, algorithm)
            cache[key] = loop_derivatives(emap, fp.z, self.scenario.integrator_step)
        return cache[key]

    def get(self, step: float, algorithm: str) -> dict:
        """The entry of (step, algorithm), computed on first use."""
        import time

        import numpy as np

        from cdpr_cosim.analysis.exact import ALGORITHMS, check_step

        key = _key(step, algorithm)
        entry = self.entries.get(key)
        if entry is None:
            t0 = time.perf_counter()
            try:
                if "+" in algorithm:
                    raise ValueError("the linearized loop models held inputs only, at a fixed step, not the "
                                     f"variant's {algorithm.partition('+')[2]}")
                if self.scenario.robot is not None and self.scenario.robot.ncables != 4:
                    raise ValueError("the linearized loop models the paper's 4-cable robot and controller only")
                if self.scenario.instances or (self.scenario.robot is not None and self.scenario.robot.elastic):
                    raise ValueError("the linearized loop models the paper's rigid plant, trajectory and controller "
                                     "only, not elastic cables with winches and drives or further instances")
                if algorithm not in ALGORITHMS:
                    raise ValueError(f"unknown coupling order {algorithm!r}")
                H = check_step(self.scenario, key[0])
                derivatives = self._sampled_derivatives(H, algorithm) if self._sampled() else self._derivatives(H)
                if derivatives is None:
                    raise ValueError(self.failure)
                rho = float(np.abs(np.linalg.eigvals(derivatives.jacobian(H, algorithm))).max())
                entry = {"spectral_radius": rho, "growth_per_second": growth_per_second(rho, H), "note": ""}
            except _FAILURES as exc:
                entry = {"spectral_radius": math.nan, "growth_per_second": math.nan,
                         "note": " ".join(str(exc).split()) or type(exc).__name__}
            self.entries[key] = entry
            self.seconds += time.perf_counter() - t0
        return entry

    def compute(self, pairs: Iterable[tuple[float, str]]) -> None:
        """Compute the entries of every (step, algorithm) in ``pairs`` not yet known (in sorted order)."""
        for step, algorithm in sorted({_key(h, a) for h, a in pairs}):
            self.get(step, algorithm)

    def fill(self, row: dict) -> bool:
        """Set the row's :data:`COLUMNS` from a known entry; False (row untouched) when it is not known yet."""
        entry = self.entries.get(_key(row["step"], row["algorithm"]))
        if entry is None:
            return False
        row["predicted_growth_per_s"] = entry["growth_per_second"]
        row["predicted_growth_note"] = entry["note"]
        return True

    def boundary(self, algorithm: str, steps: Iterable[float], rel_tol: float = 1e-4) -> dict:
        """The asymptotic boundary of ``algorithm`` on ``steps`` (see the module docstring): the dict of
        :func:`~cdpr_cosim.analysis.exact.asymptotic_boundary` with ``algorithm``, the bisection's
        ``evaluations`` and, where it could not be found, ``found`` False and the reason as ``note``."""
        from cdpr_cosim.analysis.exact import StabilityError, asymptotic_boundary

        grid = sorted({float(h) for h in steps})
        before = len(self.entries)

        def radius(h: float) -> float:
            entry = self.get(h, algorithm)
            if entry["note"]:
                raise StabilityError(f"at H = {h:g} s: {entry['note']}")
            return entry["spectral_radius"]

        try:
            out = asymptotic_boundary(self.scenario, algorithm, grid, rel_tol, radius=radius)
        except StabilityError as exc:
            out = {"found": False, "largest_stable_step": None, "smallest_unstable_step": None,
                   "spectral_radius": {}, "note": f"no linearization: {exc}"}
        out = {"algorithm": algorithm, **out, "relative_tolerance": rel_tol,
               "evaluations": len(self.entries) - before}
        out["spectral_radius"] = [[h, r] for h, r in out["spectral_radius"].items()]
        if out["found"]:
            out["note"] = (f"spectral radius <= 1 up to {out['largest_stable_step'] * 1e3:.6g} ms, > 1 from "
                           f"{out['smallest_unstable_step'] * 1e3:.6g} ms (bisection on the linearization, "
                           f"relative width {rel_tol:g})")
        return out

    def along_path(self, algorithm: str, steps: Iterable[float], points: int) -> dict:
        """The worst boundary over ``points`` points of the path (:func:`cdpr_cosim.analysis.along_path.
        along_path`, searched up to the largest of ``steps``): {"points", "largest_stable_step" [s] or None,
        "time" [s] where it is smallest, "stable_to_max", "note"}."""
        from cdpr_cosim.analysis.along_path import along_path

        grid = sorted({float(h) for h in steps})
        try:
            res = along_path(self.scenario, points, grid[0], [algorithm], max_step=grid[-1])
        except _FAILURES as exc:
            return {"points": points, "largest_stable_step": None, "time": None, "stable_to_max": False,
                    "note": f"no linearization: {' '.join(str(exc).split())}"}
        w = res.worst[algorithm]
        if "error" in w:
            return {"points": points, "largest_stable_step": None, "time": None, "stable_to_max": False,
                    "note": w["error"]}
        note = (f"stable at every point up to {grid[-1] * 1e3:g} ms" if w["stable_to_max"] else
                f"smallest at t = {w['boundary_time']:g} s")
        return {"points": points, "largest_stable_step": w["boundary_step"], "time": w["boundary_time"],
                "stable_to_max": w["stable_to_max"], "note": note}

    def describe(self) -> dict:
        """study.json's description of the predicted growth (the sweep's ``linearization``)."""
        out = {"how": "the Jacobian of one exchange step of the sampled loop at its fixed point, the hold point at "
                      "the end of the path (cdpr_cosim.analysis.exact), composed from the plant's and the control "
                      "law's derivatives there (cdpr_cosim.analysis.linearization), growth per second rho**(1/H); "
                      "once per distinct (step, coupling order), noise left out; held inputs only (a coupling "
                      "variant with extrapolation has no prediction)",
               "columns": ["predicted_growth_per_s", "predicted_growth_note"], "evaluations": len(self.entries),
               "seconds": self.seconds}
        if self.scenario.fmus:
            out["model"] = ("the NumPy reference model of the project's FMUs, not the scenario's own FMU files: "
                            "cdpr-cosim stability --method identify measures those")
        return out
