"""Convergence order and stability boundary of a step-size sweep, from its rows.

:func:`fit_order` fits e = C H^p (or e = C (H^p - h^p) against a reference run of step h) by least squares in
log-log; :func:`fit_orders` does it per coupling order and seed over the sweep's stable runs in the fit range.
:class:`Bisection` narrows the largest stable step on the grid H = T / n (n integer, so that every step divides
the stop time T), over the n that :func:`admissible_n` allows.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from cdpr_cosim.studies.study import Study
from cdpr_cosim.timegrid import whole_ratio


def fit_order(steps: list[float], errors: list[float], reference_step: float = 0.0) -> dict:
    """Convergence order p of errors e ~ C H^p (least squares in log-log).

    With ``reference_step`` h > 0 (the reference is itself a run with step h, whose own error is in every
    deviation) the model is e = C (H^p - h^p), fitted by nonlinear least squares on log e; with h = 0 a
    straight line through (log H, log e). Only points with H > h and finite e > 0 count.

    Returns ``{"order", "constant", "points", "min_step", "max_step", "max_log10_residual"}`` (order nan
    with fewer than two points).
    """
    pts = sorted((h, e) for h, e in zip(steps, errors, strict=True)
                 if h > reference_step * (1 + 1e-9) and math.isfinite(e) and e > 0)
    out = {"order": math.nan, "constant": math.nan, "points": len(pts), "min_step": math.nan,
           "max_step": math.nan, "max_log10_residual": math.nan}
    if len(pts) < 2:
        return out
    H = np.array([p[0] for p in pts])
    E = np.array([p[1] for p in pts])
    slope, intercept = np.polyfit(np.log(H), np.log(E), 1)
    p, logc = float(slope), float(intercept)
    if reference_step > 0:
        from scipy.optimize import least_squares

        h = reference_step

        def resid(theta: np.ndarray) -> np.ndarray:
            q, lc = theta
            gap = np.maximum(H**q - h**q, 1e-300)
            return lc + np.log(gap) - np.log(E)

        # the straight line's slope starts the fit, moved into the bounds (errors that do not shrink with H, as
        # a design made for each step gives, have a slope <= 0: least_squares refuses a start outside them)
        sol = least_squares(resid, x0=[min(max(p, 0.05), 10.0), logc], bounds=([0.05, -np.inf], [10.0, np.inf]))
        p, logc = float(sol.x[0]), float(sol.x[1])
        model = np.exp(logc) * (H**p - h**p)
    else:
        model = np.exp(logc) * H**p
    out.update(order=p, constant=math.exp(logc), min_step=float(H[0]), max_step=float(H[-1]),
               max_log10_residual=float(np.max(np.abs(np.log10(E) - np.log10(model)))))
    return out


def _default_fit_range(rows: list[dict]) -> tuple[float, float]:
    unstable = [r["step"] for r in rows if not r["stable"] and r["status"] != "error"]
    return 0.0, (min(unstable) / 4.0 if unstable else math.inf)


def fit_orders(study: Study, rows: list[dict], h_ref: float) -> list[dict]:
    """One :func:`fit_order` per coupling order and seed of the sweep rows, over the stable runs in the study's
    fit range (default: steps up to a quarter of the smallest unstable one); ``h_ref``: the finest step."""
    fits = []
    seeds = sorted({r["seed"] for r in rows})
    for alg in study.algorithms:
        for seed in seeds:
            group = [r for r in rows if r["phase"] == "sweep" and r["algorithm"] == alg and r["seed"] == seed]
            if not group:
                continue
            lo, hi = _default_fit_range(group)
            lo = study.fit_min_step if study.fit_min_step is not None else lo
            hi = study.fit_max_step if study.fit_max_step is not None else hi
            use = [r for r in group if r["stable"] and lo * (1 - 1e-9) <= r["step"] <= hi * (1 + 1e-9)]
            ref_step = h_ref if study.reference == "finest" else 0.0
            fit = fit_order([r["step"] for r in use], [r["max_reference_deviation_m"] for r in use], ref_step)
            fit.update(algorithm=alg, seed=seed, range=[lo, hi if math.isfinite(hi) else None],
                       quantity="max_reference_deviation_m")
            fits.append(fit)
    return fits


class Bisection:
    """Bisection for the largest stable step on the grid H = T / n (n integer, ``admissible(n)``).

    Starts from a stable n_s and an unstable n_u < n_s (a larger step). Each probe is the admissible n in
    the middle of the bracket; it stops when no admissible n lies strictly inside, or when the bracket's
    relative width n_s / n_u - 1 is at most ``tolerance``.
    """

    def __init__(self, stop_time: float, n_stable: int, n_unstable: int, admissible: Callable[[int], bool],
                 tolerance: float = 0.0) -> None:
        if not n_unstable < n_stable:
            raise ValueError("the unstable step must be larger than the stable one (fewer steps)")
        self.T = stop_time
        self.n_stable, self.n_unstable = n_stable, n_unstable
        self.tolerance = tolerance
        self._candidates = [n for n in range(n_unstable + 1, n_stable) if admissible(n)]
        self.probes: list[tuple[int, bool]] = []

    def next_n(self) -> int | None:
        """The next n to try, or None when the bracket is final."""
        if self.n_stable / self.n_unstable - 1.0 <= self.tolerance:
            return None
        inside = [n for n in self._candidates if self.n_unstable < n < self.n_stable]
        return inside[len(inside) // 2] if inside else None

    def record(self, n: int, stable: bool) -> None:
        self.probes.append((n, stable))
        if stable:
            self.n_stable = min(self.n_stable, n)
        else:
            self.n_unstable = max(self.n_unstable, n)

    @property
    def largest_stable_step(self) -> float:
        return self.T / self.n_stable

    @property
    def smallest_unstable_step(self) -> float:
        return self.T / self.n_unstable


def admissible_n(stop_time: float, sample_times: list[float]) -> Callable[[int], bool]:
    """n is admissible when H = T / n divides every noise sample time (s n / T is an integer)."""

    def ok(n: int) -> bool:
        return all(whole_ratio(s * n / stop_time) is not None for s in sample_times)

    return ok
