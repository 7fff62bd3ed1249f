"""Exact linearized stability of the co-simulation at exchange step H (NumPy reference model).

At exchange step H the co-simulated loop (plant, controller, trajectory) is a discrete-time system: the
state at the exchange point t_k determines the one at t_k+1. :class:`ExchangeMap` is that map, computed
as the FMUs compute it:

* the plant is integrated over H with the tensions max(u, 0) held, classic RK4 in
  n = max(1, ceil(H / integrator_step)) equal substeps (the plant FMU's doStep rule), by the same fused
  kernel as :func:`~cdpr_cosim.model.closed_loop.simulate_sampled`;
* the control law (:func:`~cdpr_cosim.model.control_law.control_law`, the controller's geometry, the
  scenario's poles and limits) is evaluated at the exchange point with the reference there, and held.

The map's state z (units m, rad, m/s, rad/s; N for commands):

* Gauss-Seidel (sampled control with zero-order hold): z = s = [X, Xd], shape (12,);
  z_k+1 = Phi(s_k, kappa(s_k)).
* Jacobi (one-step delay): z = [s, u], shape (16,), u (4,) [N] the command the plant applies over
  [t_k, t_k+1), computed from s_k-1: z_k+1 = [Phi(s_k, u_k), kappa(s_k)].

The reference is frozen at its value at the linearization point (a hold: position fixed, rates zero), so
the map is autonomous and has fixed points: the plant at rest, s* = [X*, 0], with its accelerations zero
under u* = kappa(s*) (:func:`fixed_point`, Newton on those 6 equations, then the map's residual
|Phi(z*) - z*| is checked). Its Jacobian (:func:`jacobian`) is taken by central differences; the same at
twice and half the step bound its error. :func:`analyze` gives the spectral radius rho, the growth per second
rho**(1/H) (> 1: perturbations grow) and the modes: each eigenvalue lambda as its continuous equivalent
s = log(lambda) / H (frequency |Im s| / 2 pi, growth per second exp(Re s), damping ratio -Re s / |s|),
with its shape in (alpha, beta) for sway modes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from cdpr_cosim.analysis.modes import STATE_NAMES, describe_modes, growth_per_second
from cdpr_cosim.cosim.algorithm import ALGORITHMS
from cdpr_cosim.errors import UserError
from cdpr_cosim.model.closed_loop import ClosedLoopError, simulate_sampled
from cdpr_cosim.model.control_law import FusedController
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.fused_kernels import fused_rk4_step, make_plant_rhs
from cdpr_cosim.model.geometry import Geometry
from cdpr_cosim.scenario.schema import Scenario

__all__ = ["ALGORITHMS", "ExchangeMap", "FixedPoint", "HeldSwayDamping", "Stability", "StabilityError", "analyze",
           "asymptotic_boundary", "check_step", "fixed_point", "hold_reference", "jacobian", "loop_map",
           "operating_point", "predicted_growth"]

FD_STEP = 2e-6  # relative central-difference step of the Jacobian (checked against twice and half of it)
FIXED_POINT_TOL = 1e-10  # largest accepted map residual |Phi(z*) - z*| (m, rad, m/s, rad/s, N)


class StabilityError(UserError, ValueError):
    """The analysis cannot be done as asked (bad step or time, no fixed point there); one-line message."""


@dataclass(frozen=True, eq=False)
class ExchangeMap:
    """One exchange step of the sampled loop with the reference frozen at (pos, vel, acc) (each (4,)).

    ``__call__(z)`` maps z (12,) (Gauss-Seidel) or (16,) (Jacobi) to the next exchange point's z.
    """

    algorithm: str
    step: float
    substeps: int
    controller: Callable
    rhs: Callable
    pos: tuple[float, ...]
    vel: tuple[float, ...]
    acc: tuple[float, ...]

    @property
    def dim(self) -> int:
        """12 (Gauss-Seidel) or 16 (Jacobi: the held command is a state)."""
        return 12 if self.algorithm == "gauss-seidel" else 16

    @property
    def held_input(self) -> bool:
        """The control law also reads the command held over the step (the Jacobi sampled design)."""
        return bool(getattr(self.controller, "delayed", False))

    def command(self, s: Sequence[float], held: Sequence[float] | None = None) -> tuple[np.ndarray, bool, bool]:
        """(tau (4,) [N], saturated, singular) of the control law at the plant state s (12,); for a law with a
        :attr:`held_input`, ``held`` (4,) [N] is the command held over the step (None: the command that
        holds itself at s, the rest value)."""
        if self.held_input:
            tau, _, sat, sing = self.controller(list(s), self.pos, self.vel, self.acc, held)
        else:
            tau, _, sat, sing = self.controller(list(s), self.pos, self.vel, self.acc)
        return tau, bool(sat), bool(sing)

    def plant(self, s: Sequence[float], u: Sequence[float]) -> list[float]:
        """The plant state (12,) after H from s (12,) with the tensions u (4,) [N] held (clamped at 0)."""
        uu = [x if x > 0.0 else 0.0 for x in u]
        st = list(s)
        dt = self.step / self.substeps
        for _ in range(self.substeps):
            st = fused_rk4_step(self.rhs, st, uu, dt)
        return st

    def __call__(self, z: Sequence[float]) -> np.ndarray:
        z = [float(v) for v in z]
        if self.algorithm == "gauss-seidel":
            return np.array(self.plant(z, self.command(z)[0]))
        s, u = z[:12], z[12:]
        return np.concatenate((self.plant(s, u), self.command(s, u if self.held_input else None)[0]))


def _substeps(step: float, integrator_step: float) -> int:
    return max(1, math.ceil(step / integrator_step * (1.0 - 1e-12)))  # the plant FMU's rule


def _poles(sc: Scenario) -> list[tuple[float, float]]:
    return [sc.poles[q] for q in ("x", "y", "z", "gamma")]


def check_step(sc: Scenario, step: float) -> float:
    """``step`` as a float if it is a usable exchange step H [s] for ``sc``; StabilityError otherwise."""
    H = float(step)
    if not (H > 0.0 and math.isfinite(H)):
        raise StabilityError(f"--step: the exchange step must be finite and > 0 s, got {step}")
    if _substeps(H, sc.integrator_step) > 10_000:
        raise StabilityError(f"--step: {H:g} s is more than 10000 RK4 steps of plant.integrator_step = "
                             f"{sc.integrator_step:g} s")
    return H


class HeldSwayDamping:
    """The sway-damping law (``[controller] law = "sway-damping"``) while the reference holds at ``pos``: its
    schedule (gains, set point) computed once at ``pos``, as the controller FMU computes it when the reference
    comes to rest there (from the static equilibrium's tilt of the controller's model), then a fixed state
    feedback. Called like :class:`~cdpr_cosim.model.control_law.FusedController`; with the Jacobi sampled
    design (``settings``, :attr:`delayed`) also with the command held over the step."""

    def __init__(self, geometry: Geometry, pos: Sequence[float], tension_min: float, tension_max: float,
                 settings: object | None = None) -> None:
        from cdpr_cosim.model.sway_damping import SwayDampingLaw

        self.law = SwayDampingLaw(geometry, settings, tension_min, tension_max)  # type: ignore[arg-type]
        self.delayed = self.law.settings.delayed
        eq = require_equilibrium(geometry, *[float(v) for v in pos])
        self.law.start([*eq.pose.tolist(), *([0.0] * 6)], pos)

    def __call__(self, s: Sequence[float], pos: Sequence[float], vel: Sequence[float],
                 acc: Sequence[float], held: Sequence[float] | None = None) -> tuple[np.ndarray, float, bool, bool]:
        if not self.delayed:
            return self.law.output(s, pos, vel, acc)
        if held is None:  # the command u that holds itself: u = c - K_u (u - tau_ff), affine in u
            c, _, _ = self.law.unclipped(s, pos, vel, acc)
            ff = self.law.unclipped(s, pos, vel, acc, c)[0] - c  # = -K_u (c - tau_ff)
            Ku = self.law.schedule.held_gain
            held = c + np.linalg.solve(np.eye(4) + Ku, ff)  # u - c = -K_u (u - c) - K_u (c - tau_ff)
        return self.law.output(s, pos, vel, acc, held)


def loop_map(sc: Scenario, step: float, algorithm: str, pos: Sequence[float], vel: Sequence[float] = (0.0,) * 4,
             acc: Sequence[float] = (0.0,) * 4, design_step: float | None = None) -> ExchangeMap:
    """The :class:`ExchangeMap` of scenario ``sc`` at step H = ``step`` [s] and coupling ``algorithm``,
    the reference frozen at pos, vel, acc (4,) [m, rad; per s; per s^2] (scenario geometry, poles, limits,
    control law: the paper's, or the sway-damping law held at ``pos``, :class:`HeldSwayDamping`; a sampled
    design (``[controller] design``) is made for ``algorithm`` and ``design_step`` [s], default the scenario's
    ``[controller] design_step``, else H: the run steps at the step it is designed for)."""
    from cdpr_cosim.system.robot_loop import controller_geometry, plant_geometry, sway_settings

    if algorithm not in ALGORITHMS:
        raise StabilityError(f"--algorithm: unknown coupling order {algorithm!r} (valid: {', '.join(ALGORITHMS)})")
    H = check_step(sc, step)
    if sc.law == "paper":
        ctrl = FusedController(controller_geometry(sc), _poles(sc), sc.tension_min, sc.tension_max,
                               sc.max_condition_number)
    else:
        try:
            ctrl = HeldSwayDamping(controller_geometry(sc), pos, sc.tension_min, sc.tension_max,
                                   sway_settings(sc, design_step if design_step is not None else
                                                 sc.design_step if sc.design_step is not None else H, algorithm))
        except ValueError as exc:  # ScheduleError, EquilibriumError
            raise StabilityError(f"the {sc.law} law has no gains at the reference {_fmt(np.asarray(pos))}: "
                                 f"{exc}") from None
    return ExchangeMap(algorithm, H, _substeps(H, sc.integrator_step), ctrl, make_plant_rhs(plant_geometry(sc)),
                       tuple(map(float, pos)), tuple(map(float, vel)), tuple(map(float, acc)))


# ------------------------------------------------------------------------------------------------ fixed point

@dataclass(frozen=True)
class FixedPoint:
    """A fixed point z* of an :class:`ExchangeMap`.

    Attributes:
        z: (12,) or (16,) the fixed point (the plant at rest; for Jacobi the held command u* appended).
        residual: max |Phi(z*) - z*| (m, rad, m/s, rad/s, N).
        acceleration_residual: max |Xdd| at z* [m/s^2, rad/s^2] after Newton.
        saturated, singular: the control law clipped the command / used the pseudo-inverse at z*.
        guess_distance: max |X* - X_guess| over the pose [m, rad] (how far Newton moved the starting pose).
    """

    z: np.ndarray
    residual: float
    acceleration_residual: float
    saturated: bool
    singular: bool
    guess_distance: float


def fixed_point(emap: ExchangeMap, guess: Sequence[float], *, max_iter: int = 30) -> FixedPoint:
    """The fixed point of ``emap`` nearest the pose ``guess`` (6,) [m, rad] (or a state (12,)).

    Newton (Jacobian by central differences, step 1e-7) on the 6 accelerations Xdd(X, 0, kappa(X, 0)) = 0
    of the plant at rest under the held command, then the map residual |Phi(z*) - z*| is checked against
    FIXED_POINT_TOL. Raises StabilityError when Newton does not converge or the residual is too large.
    """
    X = np.array(guess, dtype=float)[:6]
    X0 = X.copy()
    zero6 = [0.0] * 6

    def accel(Xv: np.ndarray) -> np.ndarray:
        s = [*Xv.tolist(), *zero6]
        u = [x if x > 0.0 else 0.0 for x in emap.command(s)[0].tolist()]
        return np.array(emap.rhs(s, u)[6:])

    try:
        G = accel(X)
        best = (float(np.max(np.abs(G))), X.copy())
        for _ in range(max_iter):
            if best[0] < 1e-13:
                break
            J = np.empty((6, 6))
            for j in range(6):
                e = np.zeros(6)
                e[j] = 1e-7
                J[:, j] = (accel(X + e) - accel(X - e)) / 2e-7
            X = X - np.linalg.solve(J, G)
            G = accel(X)
            r = float(np.max(np.abs(G)))
            if not math.isfinite(r):
                break
            if r < best[0]:
                best = (r, X.copy())
            elif r > 1e3 * best[0]:
                break
    except (ValueError, ZeroDivisionError, OverflowError, np.linalg.LinAlgError, ClosedLoopError) as exc:
        why = "Newton's Jacobian is singular" if isinstance(exc, np.linalg.LinAlgError) else str(exc)
        raise StabilityError(f"the sampled loop has no fixed point near the pose {_fmt(X0)}: {why}"
                             f"{_saturation_note(emap, X0)}") from None
    acc_res, X = best
    s = [*X.tolist(), *zero6]
    u, sat, sing = emap.command(s)
    z = np.array(s if emap.dim == 12 else [*s, *u.tolist()])
    try:
        res = float(np.max(np.abs(emap(z) - z)))
    except (ValueError, ZeroDivisionError, OverflowError, ClosedLoopError) as exc:
        raise StabilityError(f"the sampled loop has no fixed point near the pose {_fmt(X0)}: {exc}") from None
    if not res <= FIXED_POINT_TOL:
        raise StabilityError(f"the sampled loop has no fixed point near the pose {_fmt(X0)}: Newton stopped at "
                             f"|Xdd| = {acc_res:.3g}, map residual {res:.3g} > {FIXED_POINT_TOL:g}"
                             f"{_saturation_note(emap, X0)}")
    return FixedPoint(z, res, acc_res, sat, sing, float(np.max(np.abs(X - X0))))


def _saturation_note(emap: ExchangeMap, X: np.ndarray) -> str:
    try:
        tau, sat, sing = emap.command([*np.asarray(X, dtype=float).tolist(), *([0.0] * 6)])
    except (ValueError, ZeroDivisionError, OverflowError):
        return ""
    if sing:
        return " (the decoupling matrix is near-singular there)"
    return f" (the control law saturates there: commands {_fmt(tau)} N)" if sat else ""


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.6g}" for x in np.asarray(v).tolist()) + ")"


# ------------------------------------------------------------------------------------------------ Jacobian

def _scales(emap: ExchangeMap, z: np.ndarray) -> np.ndarray:
    """Per-component scale of the difference steps: 1 for the state (m, rad, m/s, rad/s), max(1, |u|) [N]."""
    sc = np.ones(emap.dim)
    if emap.dim == 16:
        sc[12:] = np.maximum(1.0, np.abs(z[12:]))
    return sc


def _central(emap: ExchangeMap, z: np.ndarray, h: np.ndarray) -> np.ndarray:
    J = np.empty((emap.dim, emap.dim))
    for j in range(emap.dim):
        e = np.zeros(emap.dim)
        e[j] = h[j]
        J[:, j] = (emap(z + e) - emap(z - e)) / (2.0 * h[j])
    return J


def jacobian(emap: ExchangeMap, z: np.ndarray, delta: float = FD_STEP,
             check: bool = True) -> tuple[np.ndarray, list[np.ndarray]]:
    """(J, [J_2, J_half]): central-difference Jacobians (dim, dim) of ``emap`` at z with the steps
    delta * scale (scale 1 for the state, max(1, |u|) for a command), twice and half of that (the list is
    empty without ``check``).

    J's truncation error is O(delta^2): a third of |J - J_2|; its rounding error, about eps |Phi| / delta,
    is half of J_half's. The stated error of any quantity computed from J is the larger of its changes
    when J is replaced by J_2 or J_half (an upper estimate of both).
    """
    h = delta * _scales(emap, z)
    return _central(emap, z, h), [_central(emap, z, 2.0 * h), _central(emap, z, 0.5 * h)] if check else []


# ------------------------------------------------------------------------------------------------ analysis

@dataclass
class Stability:
    """The exact linearized stability of one (step, coupling order) at one fixed point.

    Attributes:
        step: H [s]. algorithm: ``gauss-seidel`` or ``jacobi``. time: the linearization time [s] (None: hold).
        fixed: the :class:`FixedPoint`. jacobian: (dim, dim) at fd_step; jacobian_error: max |J - J'| over
            J' the Jacobians at twice and half the step (:func:`jacobian`).
        spectral_radius: max |lambda| of J [-]; growth_per_second: rho**(1/H), the factor per second [-].
        spectral_radius_error, growth_per_second_error: max |value(J) - value(J')| over the same J'.
        modes: :func:`describe_modes` of J. notes: remarks (saturation at the fixed point, ...).
    """

    step: float
    algorithm: str
    time: float | None
    fixed: FixedPoint
    jacobian: np.ndarray
    jacobian_error: float
    spectral_radius: float
    spectral_radius_error: float
    growth_per_second: float
    growth_per_second_error: float
    modes: list[dict]
    fd_step: float = FD_STEP
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-ready dict (the entries of stability.json)."""
        return {"step": self.step, "algorithm": self.algorithm, "method": "exact",
                "at": "hold" if self.time is None else self.time,
                "spectral_radius": self.spectral_radius, "growth_per_second": self.growth_per_second,
                "asymptotically_stable": bool(self.spectral_radius < 1.0),
                "error": {"finite_difference_steps": [self.fd_step, 2.0 * self.fd_step, 0.5 * self.fd_step],
                          "jacobian_max_abs_difference": self.jacobian_error,
                          "jacobian_max_abs": float(np.max(np.abs(self.jacobian))),
                          "spectral_radius": self.spectral_radius_error,
                          "growth_per_second": self.growth_per_second_error},
                "fixed_point": {"state": dict(zip(STATE_NAMES, self.fixed.z[:12].tolist(), strict=True)),
                                "command_N": self.fixed.z[12:].tolist() if self.fixed.z.size > 12 else None,
                                "map_residual": self.fixed.residual,
                                "acceleration_residual": self.fixed.acceleration_residual,
                                "saturated": self.fixed.saturated, "singular": self.fixed.singular,
                                "distance_from_guess": self.fixed.guess_distance},
                "modes": self.modes, "notes": self.notes}


def hold_reference(sc: Scenario) -> np.ndarray:
    """(4,) the reference (x, y, z, gamma) [m, rad] where the scenario's (shaped) path comes to rest."""
    from cdpr_cosim.analysis.shaping import move_end_time, reference_function

    f, _ = reference_function(sc)
    return np.asarray(f(move_end_time(sc))[0], dtype=float)


def operating_point(sc: Scenario, step: float, algorithm: str,
                    at: float | None = None, design_step: float | None = None) -> tuple[ExchangeMap, FixedPoint]:
    """The map of scenario ``sc`` at step H = ``step`` [s] and coupling ``algorithm`` (:func:`loop_map`, the
    reference frozen) and its fixed point: at the hold point (``at`` None), or the one Newton reaches from
    the state of the reference loop (:func:`simulate_sampled`, same step and coupling) at the last exchange
    point at or before ``at`` [s]. StabilityError for a time outside the run, a reference still moving
    there, or no fixed point. ``design_step`` [s]: the step a sampled design is made for (default H)."""
    from cdpr_cosim.analysis.shaping import reference_function
    from cdpr_cosim.system.robot_loop import controller_geometry, plant_geometry, sway_settings

    if at is None:
        pos = hold_reference(sc)
        emap = loop_map(sc, step, algorithm, pos, design_step=design_step)
        eq = require_equilibrium(plant_geometry(sc), *pos.tolist())
        return emap, fixed_point(emap, eq.pose)
    if not (math.isfinite(at) and 0.0 <= at <= sc.stop_time):
        raise StabilityError(f"--at: t = {at:g} s is outside the run [0, {sc.stop_time:g}] s")
    f, _ = reference_function(sc)
    k = int(math.floor(at / step + 1e-9))
    t = k * step
    pos, vel, acc = (np.asarray(a, dtype=float) for a in f(t))
    if max(np.abs(vel).max(), np.abs(acc).max()) > 1e-12:
        raise StabilityError(f"--at: the reference is still moving at t = {t:g} s, so the loop has no fixed point "
                             "there; choose a time where it holds (before the move starts or after it ends)")
    emap = loop_map(sc, step, algorithm, pos, design_step=design_step)
    if k == 0:
        from cdpr_cosim.model.closed_loop import initial_equilibrium_state

        guess = initial_equilibrium_state(plant_geometry(sc), sc.start)
    else:
        try:
            res = simulate_sampled(plant_geometry(sc), start=sc.start, end=sc.end, t_start=sc.t_start,
                                   duration=sc.duration, stop_time=t, exchange_step=step,
                                   integrator_step=sc.integrator_step, poles=_poles(sc), tension_min=sc.tension_min,
                                   tension_max=sc.tension_max, max_condition_number=sc.max_condition_number,
                                   controller_geometry=controller_geometry(sc),
                                   delay_steps=0 if algorithm == "gauss-seidel" else 1, reference=f, law=sc.law,
                                   law_settings=None if sc.law == "paper" else
                                   sway_settings(sc, design_step if design_step is not None else
                                                 sc.design_step if sc.design_step is not None else step, algorithm))
        except ClosedLoopError as exc:
            raise StabilityError(f"--at {at:g}: the reference loop fails before that time: {exc}") from None
        guess = res.state[-1]
    return emap, fixed_point(emap, guess)


def analyze(sc: Scenario, step: float, algorithm: str, at: float | None = None,
            delta: float = FD_STEP, check: bool = True, design_step: float | None = None) -> Stability:
    """Exact linearized stability of scenario ``sc`` at step H = ``step`` [s], coupling ``algorithm``, at the
    hold point (``at`` None) or at the time ``at`` [s] (see :func:`operating_point`; ``design_step`` [s]: the
    step a sampled design is made for, default H). Without ``check`` the
    Jacobian is taken once (a third of the cost) and the errors are NaN."""
    H = check_step(sc, step)
    emap, fp = operating_point(sc, H, algorithm, at, design_step)
    J, others = jacobian(emap, fp.z, delta, check)
    lam, V = np.linalg.eig(J)
    share = None
    if emap.dim == 16:  # |Phi_u u| / |Phi_s s| per eigenvector
        share = np.linalg.norm(J[:12, 12:] @ V[12:], axis=0) / np.maximum(np.linalg.norm(J[:12, :12] @ V[:12], axis=0),
                                                                          1e-300)
    rho = float(np.abs(lam).max())
    rhos = [float(np.abs(np.linalg.eigvals(Jo)).max()) for Jo in others]
    notes = []
    if fp.saturated or fp.singular:
        notes.append("the control law saturates at the fixed point: the map is not smooth there if a tension sits "
                     "exactly at a limit")
    if sc.noise:
        notes.append("the scenario's noise is left out: this is the deterministic loop")
    return Stability(step=H, algorithm=algorithm, time=at, fixed=fp, jacobian=J,
                     jacobian_error=max((float(np.max(np.abs(J - Jo))) for Jo in others), default=math.nan),
                     spectral_radius=rho, spectral_radius_error=max((abs(rho - r) for r in rhos), default=math.nan),
                     growth_per_second=growth_per_second(rho, H),
                     growth_per_second_error=max((abs(growth_per_second(rho, H) - growth_per_second(r, H))
                                                  for r in rhos), default=math.nan),
                     modes=describe_modes(lam, V, H, share), fd_step=delta, notes=notes)


def predicted_growth(scenario: Scenario, step: float, algorithm: str) -> float:
    """Growth per second rho**(1/H) of the linearized loop at the scenario's hold point [-] (for the sweep).

    Raises StabilityError (a ValueError) when the loop has no fixed point there or the step is unusable.
    """
    return analyze(scenario, step, algorithm, check=False).growth_per_second


def asymptotic_boundary(scenario: Scenario, algorithm: str, steps: Sequence[float], rel_tol: float = 1e-4,
                        radius: Callable[[float], float] | None = None) -> dict:
    """The largest exchange step [s] whose linearized loop has spectral radius <= 1 (for the sweep).

    The spectral radius at the hold point is evaluated at ``steps``; between the largest stable one below
    the first unstable one and that unstable one, bisection (geometric) until their ratio is within
    1 + rel_tol. Assumes one transition. Returns {"found", "largest_stable_step", "smallest_unstable_step",
    "spectral_radius" (at the steps, ascending), "note"}; found is False, with a note, when the smallest
    step is already unstable (no step is asymptotically stable) or every step is stable. ``radius(H)``
    gives the spectral radius at step H (default :func:`analyze` without the error check; a caller with
    a cache passes its own). Raises StabilityError where the loop has no fixed point.
    """
    if radius is None:
        def radius(h: float) -> float:
            return analyze(scenario, h, algorithm, check=False).spectral_radius

    grid = sorted(float(h) for h in steps)
    rhos = [radius(h) for h in grid]
    out: dict = {"found": False, "largest_stable_step": None, "smallest_unstable_step": None,
                 "spectral_radius": dict(zip(grid, rhos, strict=True)), "note": ""}
    bad = [i for i, r in enumerate(rhos) if r > 1.0]
    if not bad:
        out["note"] = f"every step up to {grid[-1]:g} s is asymptotically stable"
        return out
    if bad[0] == 0:
        g = growth_per_second(rhos[0], grid[0])
        out["note"] = (f"no step is asymptotically stable: already at {grid[0]:g} s the spectral radius is "
                       f"{rhos[0]:.10g} (growth x{g:.6g} per second)")
        out["smallest_unstable_step"] = grid[0]
        return out
    lo, hi = grid[bad[0] - 1], grid[bad[0]]
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(mid) <= 1.0 else (lo, mid)
    out.update(found=True, largest_stable_step=lo, smallest_unstable_step=hi)
    return out
