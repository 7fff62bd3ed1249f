"""Stability of the sampled loop along the whole reference path, and its delay margin (``cdpr-cosim stability
--along-path`` / ``--delay-margin``).

The hold-point analysis (:mod:`cdpr_cosim.analysis.exact`) linearizes the loop where the path comes to rest.
Here the same frozen-time linearization is taken at ``n`` points of the path, t_i evenly spaced from the start
of the move to its end (the hold point): at each, the reference is frozen at its position pos(t_i) (velocity
and acceleration zero), the control law is scheduled there as it schedules when the reference rests at a point
(the sway-damping law: gains at the static equilibrium of its model at pos(t_i); a sampled design made for
the step and coupling analyzed), and the loop is linearized at its fixed point (the plant at rest under the
held command, Newton from the plant's static equilibrium at pos(t_i)). The loop's derivatives
(:class:`~cdpr_cosim.analysis.linearization.LoopDerivatives`: plant A, B and the law's K, for the Jacobi
sampled design also its gain on the held command) give the exchange-step Jacobian at any step H; they do not
depend on H except through a sampled design's gains, which are then redesigned for each H.

Per point and coupling order:

* ``spectral_radius``, ``growth_per_second`` (rho**(1/H)) at the analyzed step H;
* the stability boundary: the largest H with spectral radius <= 1, on the grid :data:`BOUNDARY_GRID` up to
  ``max_step`` (the first unstable grid step, then geometric bisection to a relative width ``rel_tol``);
  ``None`` with ``stable_to_max`` True where every grid step is stable (the boundary lies beyond max_step);
  for a sampled design fixed at one step (``--design-step``) the search starts there and also gives the
  smallest stable step below it (such a design is stable on an interval around its step);
* with ``delay_margin``: the largest measurement delay d (whole exchange steps, the law reading the plant
  state d steps late on top of the coupling's own delay) with spectral radius <= 1 for every delay up to d
  (:meth:`~cdpr_cosim.analysis.linearization.LoopDerivatives.delayed_jacobian`); -1 when the loop is unstable
  without delay.

The worst over the path is the smallest boundary (a point stable to max_step counts as max_step) and the
largest growth per second. A frozen-time analysis is a necessary condition along a moving reference, not a
proof (the gains change and the reference moves); it is checked by simulation in the README.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_cosim.analysis.exact import ALGORITHMS, StabilityError, check_step, fixed_point, loop_map
from cdpr_cosim.analysis.linearization import LoopDerivatives, loop_derivatives
from cdpr_cosim.analysis.modes import growth_per_second
from cdpr_cosim.scenario.schema import Scenario

__all__ = ["BOUNDARY_GRID", "FrozenLoop", "PathStability", "along_path", "path_points", "plot_along_path"]

#: the exchange steps [s] at which the boundary search evaluates the spectral radius before bisecting
BOUNDARY_GRID = (2.5e-4, 5e-4, 1e-3, 1.5e-3, 2e-3, 3e-3, 4e-3, 5e-3, 7e-3, 1e-2, 1.4e-2, 2e-2, 2.8e-2, 4e-2, 5.6e-2,
                 8e-2, 0.1, 0.14, 0.2)
MAX_POINTS = 1000
MAX_DELAY = 1000
_FAILURES = (ValueError, ArithmeticError, np.linalg.LinAlgError)


def path_points(sc: Scenario, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(times (n,) [s], positions (n, 4) [m, rad]): n >= 2 points of the scenario's reference path, evenly spaced
    in time from the start of the move (t_start) to where it comes to rest (the hold point)."""
    from cdpr_cosim.analysis.shaping import move_end_time, reference_function

    f, _ = reference_function(sc)
    times = np.linspace(sc.t_start, move_end_time(sc), n)
    return times, np.array([np.asarray(f(float(t))[0], dtype=float) for t in times])


class FrozenLoop:
    """The loop of scenario ``sc`` linearized with the reference frozen at ``pos`` (4,) [m, rad].

    :meth:`derivatives` (cached): the :class:`LoopDerivatives` at its fixed point for a step H and coupling
    (computed once for a law whose gains do not depend on the step; per (H, coupling) for a sampled design).
    Raises :class:`StabilityError` where the law has no gains or the loop no fixed point there.
    """

    def __init__(self, sc: Scenario, pos: np.ndarray, design_step: float | None = None) -> None:
        self.sc = sc
        self.pos = np.asarray(pos, dtype=float)
        self.sampled = sc.law == "sway-damping" and sc.design == "sampled"
        #: the step a sampled design is made for (None: each analyzed step, as a run at that step designs it)
        self.design_step = design_step if design_step is not None else sc.design_step
        self._cache: dict[tuple, LoopDerivatives] = {}

    def derivatives(self, step: float, algorithm: str) -> LoopDerivatives:
        """The loop's derivatives at the fixed point, for step H = ``step`` [s] and ``algorithm``."""
        from cdpr_cosim.model.equilibrium import require_equilibrium
        from cdpr_cosim.system.robot_loop import plant_geometry

        if not self.sampled:
            key: tuple = ()
        else:
            key = (algorithm,) if self.design_step is not None else (float(step), algorithm)
        d = self._cache.get(key)
        if d is None:
            H = check_step(self.sc, step)
            emap = loop_map(self.sc, H, algorithm if self.sampled else "gauss-seidel", self.pos,
                            design_step=self.design_step)
            try:
                eq = require_equilibrium(plant_geometry(self.sc), *self.pos.tolist())
            except ValueError as exc:
                raise StabilityError(f"no static equilibrium of the plant at {self.pos.tolist()}: {exc}") from None
            fp = fixed_point(emap, eq.pose)
            d = loop_derivatives(emap, fp.z, self.sc.integrator_step)
            self._cache[key] = d
        return d

    def radius(self, step: float, algorithm: str, delay: int = 0) -> float:
        """Spectral radius of the exchange-step Jacobian (with a measurement delay of ``delay`` steps)."""
        J = self.derivatives(step, algorithm).delayed_jacobian(step, algorithm, delay)
        return float(np.abs(np.linalg.eigvals(J)).max())

    def boundary(self, algorithm: str, max_step: float, rel_tol: float = 1e-3) -> dict:
        """{"largest_stable_step", "smallest_unstable_step" [s] or None, "stable_to_max", "smallest_stable_step",
        "note"} (see the module docstring). The search starts at the smallest grid step, or, for a sampled
        design fixed at one step, at that step: such a design is stable on an interval around its step (the
        Jacobi design's gain on the held command, meant for its step, destabilizes the loop at much smaller
        steps), and then ``smallest_stable_step`` is that interval's lower end (bisected likewise; None where
        every grid step below is stable), else None."""
        fixed = self.sampled and self.design_step is not None
        h0 = float(self.design_step) if fixed else BOUNDARY_GRID[0]
        out: dict = {"largest_stable_step": None, "smallest_unstable_step": None, "stable_to_max": False,
                     "smallest_stable_step": None, "note": ""}
        if self.radius(h0, algorithm) > 1.0:
            out.update(smallest_unstable_step=h0, note=(f"unstable at its own design step {h0 * 1e3:g} ms" if fixed
                                                        else f"unstable already at {h0 * 1e3:g} ms"))
            return out
        lo, hi = h0, None
        for h in [h for h in BOUNDARY_GRID if h0 < h < max_step * (1.0 - 1e-12)] + [float(max_step)]:
            if self.radius(h, algorithm) > 1.0:
                hi = h
                break
            lo = h
        if hi is None:
            out.update(stable_to_max=True, note=f"stable at every step up to {max_step * 1e3:g} ms")
        else:
            lo, hi = self._bisect(algorithm, lo, hi, rel_tol)
            out.update(largest_stable_step=lo, smallest_unstable_step=hi)
        if fixed:
            stable, unstable = h0, None
            for h in sorted((h for h in BOUNDARY_GRID if h < h0), reverse=True):
                if self.radius(h, algorithm) > 1.0:
                    unstable = h
                    break
                stable = h
            if unstable is not None:
                out["smallest_stable_step"] = self._bisect(algorithm, unstable, stable, rel_tol, upward=False)[1]
            else:
                out["note"] += f"{'; ' if out['note'] else ''}stable down to {stable * 1e3:g} ms"
        return out

    def _bisect(self, algorithm: str, a: float, b: float, rel_tol: float, upward: bool = True) -> tuple[float, float]:
        """Geometric bisection of [a, b] to a relative width rel_tol: upward, a stable and b unstable (returns
        the last stable and first unstable); else a unstable and b stable (returns the last unstable and the
        first stable)."""
        while b / a > 1.0 + rel_tol:
            mid = math.sqrt(a * b)
            if (self.radius(mid, algorithm) <= 1.0) == upward:
                a = mid
            else:
                b = mid
        return a, b

    def delay_margin(self, step: float, algorithm: str, max_delay: int = 200) -> int:
        """The largest measurement delay d <= max_delay [steps] with spectral radius <= 1 for every delay 0..d;
        -1 when unstable without delay."""
        for d in range(max_delay + 1):
            if self.radius(step, algorithm, d) > 1.0:
                return d - 1
        return max_delay


@dataclass
class PathStability:
    """:func:`along_path`'s result. ``points``: one dict per path point (time [s], position (4,), and per
    coupling its spectral radius, growth per second, boundary, delay margin, or the error there);
    ``worst``: per coupling the worst over the path; step [s], max_step [s], algorithms, design."""

    scenario: str
    step: float
    max_step: float
    algorithms: list[str]
    design: str
    points: list[dict] = field(default_factory=list)
    worst: dict = field(default_factory=dict)
    delay_margin: bool = False

    def to_dict(self) -> dict:
        """JSON-ready dict (stability_along_path.json)."""
        return {"scenario": self.scenario, "step": self.step, "max_step": self.max_step, "design": self.design,
                "algorithms": self.algorithms, "delay_margin": self.delay_margin,
                "how": "frozen-time linearization at each point of the reference path (cdpr_cosim.analysis."
                       "along_path): reference at rest there, the law scheduled there, the loop's fixed point",
                "points": self.points, "worst": self.worst}


def along_path(sc: Scenario, n: int, step: float, algorithms: list[str], *, max_step: float = 0.1,
               delay_margin: bool = False, max_delay: int = 200, boundary: bool = True,
               design_step: float | None = None) -> PathStability:
    """The frozen-time stability of ``sc``'s loop at ``n`` points of its path (see the module docstring) at the
    exchange step ``step`` [s], for each coupling in ``algorithms``; the boundary searched up to ``max_step``
    [s] (skipped without ``boundary``); with ``delay_margin`` the delay margin at ``step`` (up to
    ``max_delay`` steps); ``design_step`` [s]: a sampled design made for that step whatever the step analyzed
    (default: for each step analyzed). Raises StabilityError for bad arguments; a point without a
    linearization gets an ``error`` entry (and the worst says so)."""
    if not (2 <= n <= MAX_POINTS):
        raise StabilityError(f"--points: {n} must be an integer in [2, {MAX_POINTS}]")
    if not (0 <= max_delay <= MAX_DELAY):
        raise StabilityError(f"--max-delay: {max_delay} must be an integer in [0, {MAX_DELAY}]")
    H = check_step(sc, step)
    Hmax = check_step(sc, max_step)
    for alg in algorithms:
        if alg not in ALGORITHMS:
            raise StabilityError(f"--algorithm: unknown coupling order {alg!r} (valid: {', '.join(ALGORITHMS)})")
    times, positions = path_points(sc, n)
    design = sc.design if sc.law == "sway-damping" else "-"
    if design_step is None:
        design_step = sc.design_step
    if design_step is not None:
        if design != "sampled":
            raise StabilityError("--design-step is a setting of the sampled design ([controller] design = \"sampled\")")
        check_step(sc, design_step)
        design = f"sampled for {design_step * 1e3:g} ms"
    out = PathStability(sc.name, H, Hmax, list(algorithms), design, delay_margin=delay_margin)
    for t, pos in zip(times, positions, strict=True):
        loop = FrozenLoop(sc, pos, design_step)
        entry: dict = {"time": float(t), "position": pos.tolist()}
        for alg in algorithms:
            try:
                rho = loop.radius(H, alg)
                res: dict = {"spectral_radius": rho, "growth_per_second": growth_per_second(rho, H)}
                if boundary:
                    res["boundary"] = loop.boundary(alg, Hmax)
                if delay_margin:
                    res["delay_margin_steps"] = loop.delay_margin(H, alg, max_delay)
            except _FAILURES as exc:
                res = {"error": " ".join(str(exc).split()) or type(exc).__name__}
            entry[alg] = res
        out.points.append(entry)
    for alg in algorithms:
        out.worst[alg] = _worst(out.points, alg, Hmax, boundary, delay_margin)
    return out


def _worst(points: list[dict], alg: str, max_step: float, boundary: bool, delay_margin: bool) -> dict:
    bad = [p for p in points if "error" in p[alg]]
    if bad:
        return {"error": f"no linearization at {len(bad)} of {len(points)} points (first at t = "
                         f"{bad[0]['time']:g} s: {bad[0][alg]['error']})"}
    g = max(points, key=lambda p: p[alg]["growth_per_second"])
    w: dict = {"growth_per_second": g[alg]["growth_per_second"], "growth_time": g["time"]}
    if boundary:
        def key(p: dict) -> float:
            b = p[alg]["boundary"]
            if b["stable_to_max"]:
                return max_step
            return b["largest_stable_step"] if b["largest_stable_step"] is not None else 0.0

        b = min(points, key=key)
        w.update(boundary_step=key(b) if not b[alg]["boundary"]["stable_to_max"] else None,
                 boundary_time=b["time"], stable_to_max=bool(b[alg]["boundary"]["stable_to_max"]))
        lows = [p for p in points if p[alg]["boundary"].get("smallest_stable_step") is not None]
        if lows:
            low = max(lows, key=lambda p: p[alg]["boundary"]["smallest_stable_step"])
            w.update(lower_boundary_step=low[alg]["boundary"]["smallest_stable_step"], lower_boundary_time=low["time"])
    if delay_margin:
        d = min(points, key=lambda p: p[alg]["delay_margin_steps"])
        w.update(delay_margin_steps=d[alg]["delay_margin_steps"], delay_margin_time=d["time"])
    return w


def plot_along_path(res: PathStability, path: Path) -> Path:
    """PNG: the stability boundary [ms] against path time per coupling (a point stable to max_step drawn at
    max_step with an upward triangle), the analyzed step as a dashed line; with delay margins a second panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 2 if res.delay_margin else 1
    fig, axes = plt.subplots(panels, 1, figsize=(7.5, 3.4 * panels), squeeze=False, constrained_layout=True)
    ax = axes[0][0]
    t = np.array([p["time"] for p in res.points])
    for alg, color in zip(res.algorithms, ("tab:blue", "tab:orange"), strict=False):
        vals, capped = [], []
        for p in res.points:
            b = p[alg].get("boundary")
            if b is None:
                vals.append(np.nan)
                capped.append(False)
            elif b["stable_to_max"]:
                vals.append(res.max_step * 1e3)
                capped.append(True)
            else:
                vals.append((b["largest_stable_step"] or 0.0) * 1e3)
                capped.append(False)
        v = np.array(vals)
        c = np.array(capped)
        ax.plot(t, v, "-o", color=color, ms=3, label=alg)
        lows = [p[alg].get("boundary", {}).get("smallest_stable_step") for p in res.points]
        if any(x is not None for x in lows):
            ax.plot(t, [np.nan if x is None else x * 1e3 for x in lows], "--", color=color, lw=1,
                    label=f"{alg}: smallest stable step")
        if c.any():
            ax.plot(t[c], v[c], "^", color=color, ms=7, label=f"{alg}: stable to {res.max_step * 1e3:g} ms")
    ax.axhline(res.step * 1e3, color="k", ls="--", lw=1, label=f"analyzed step {res.step * 1e3:g} ms")
    ax.set_yscale("log")
    ax.set_xlabel("path time [s]")
    ax.set_ylabel("largest stable exchange step [ms]")
    ax.set_title(f"{res.scenario} (design {res.design}): stability boundary along the path", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    if res.delay_margin:
        ax = axes[1][0]
        for alg, color in zip(res.algorithms, ("tab:blue", "tab:orange"), strict=False):
            ax.plot(t, [p[alg].get("delay_margin_steps", np.nan) for p in res.points], "-o", color=color, ms=3,
                    label=alg)
        ax.set_xlabel("path time [s]")
        ax.set_ylabel(f"delay margin [steps of {res.step * 1e3:g} ms]")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return Path(path)
