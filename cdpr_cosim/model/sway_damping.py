"""The sway-damping control law: a full-state LQR on the plant's linearization, scheduled along the path.

NumPy reference of the controller FMU's ``law = 1`` (``fmus/controller/sway_damping.c``); the paper's law is
``law = 0`` (:func:`cdpr_cosim.model.closed_loop.control_law`).

The paper's input-output linearization inverts the decoupling matrix A(X) of the *measured* state and leaves
alpha, beta to the zero dynamics, which are undamped on the diagonal x = y and unstable off it; near the
paper's end point A(X) is also close to singular (condition number ~900 at rest, and singular a fraction of a
degree of tilt away), so any sway or noise is amplified into large tension swings. This law instead commands

    tau = tau_ff - K (s - s_ref),   then clipped to [tension_min, tension_max]

* ``s_ref`` (12,): the reference state. Position and yaw (and their rates) from the trajectory; the tilt is
  the static-equilibrium tilt at the reference point, to first order about the current set point:
  (alpha, beta)_ref = tilt_s + G (pos - point_s), its rate G vel (G the (2, 4) gradient of the equilibrium
  tilt along the equilibria, by the implicit-function theorem).
* ``tau_ff`` (4,): the least-squares tensions for the reference state's accelerations (:func:`feedforward`),
  evaluated on the smooth reference, never on the measured state, and without inverting the decoupling matrix
  (near-singular close to the paper's end point, and singular on the way there for some wrong models); at rest
  on the set point it equals the equilibrium tensions.
* ``K`` (4, 12): the LQR gain of the plant linearized at the static equilibrium of the set point, tensions as
  inputs: A_p = d(ds/dt)/ds, B_p = d(ds/dt)/dtau by central differences. Cost: the integral of
  sum_i (e_i / scale_i)^2 + (|dtau|^2 + kappa (v . dtau)^2) / tension_scale^2, with e = s - s_ref, one scale
  per state (position, yaw, tilt, their rates) and v the weakest input direction (the cables' internal force,
  ``internal_penalty`` kappa, see :func:`lqr_gain`); ``decay`` sigma shifts the design to A_p + sigma I, so
  every closed-loop eigenvalue of A_p - B_p K has a real part below -sigma. Solved on the scaled problem (unit
  weights).

Scheduling (the FMU's doStep): the set point (point_s, tilt_s, tensions, G, K) is recomputed for the
reference set before the step when it has moved by more than ``schedule_distance`` [m] in x, y or z or
``schedule_angle`` [rad] in gamma from point_s, or when the reference is at rest (all four reference
velocities zero) anywhere other than point_s; the Newton solve for the equilibrium starts from the
extrapolated tilt (the first one, at initialization, from the measured tilt), and a root more than
:data:`MAX_TILT_JUMP` from it is refused (another branch of equilibria). Between recomputations the law is a
fixed linear state feedback around the extrapolated reference. The defaults of :class:`SwayDampingSettings`
are the FMU parameters' (README, "A law that holds the platform", says how they were chosen).

Units: SI (m, rad, s, N). States ``s = [X, Xd]`` (12,), X = [x, y, z, alpha, beta, gamma]; 4-vectors of the
reference are (x, y, z, gamma).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike

from .dynamics import forward_dynamics, wrench_matrix
from .geometry import Geometry
from .sway_design import ScheduleError, dare_doubling, lqr_gain, lqr_gain_sampled
from .sway_identify import IdentifySettings, ModelIdentifier, corrected_geometry

__all__ = [
    "DESIGNS",
    "DESIGN_COUPLINGS",
    "LAWS",
    "LAW_CODES",
    "MAX_TILT_JUMP",
    "Schedule",
    "ScheduleError",
    "SwayDampingLaw",
    "SwayDampingSettings",
    "compute_schedule",
    "equilibrium",
    "feedforward",
    "dare_doubling",
    "lqr_gain",
    "lqr_gain_sampled",
    "plant_linearization",
    "reference_state",
    "tilt_gradient",
]

#: The controller FMU's laws, by scenario name; the FMU parameter ``law`` is the index.
LAWS = ("paper", "sway-damping")
#: scenario name -> value of the FMU parameter ``law``
LAW_CODES = {name: float(code) for code, name in enumerate(LAWS)}
#: the designs of the sway-damping law's gains (``[controller] design``); the FMU parameter ``design`` is the index
DESIGNS = ("continuous", "sampled")
#: the couplings a sampled design is made for; the FMU parameter ``design_coupling`` is the index
DESIGN_COUPLINGS = ("gauss-seidel", "jacobi")

_NEWTON_ITERATIONS = 50
_NEWTON_TILT_STEP = 0.1  # largest Newton step of alpha, beta [rad]
_NEWTON_TOL = 1e-11  # converged when max |J^T tau - w| <= this times m g
_ACCEPT_TOL = 1e-9  # and accepted when the final residual is below this times m g
_FD_TILT = 1e-6  # central-difference step of the tilt columns of the Newton Jacobian [rad]
_FD_POINT = 1e-5  # step of the set point for the tilt gradient [m, rad]
_FD_STATE = 1e-5  # relative step of the plant linearization: h = _FD_STATE (1 + |value|)
#: largest change of the equilibrium tilt from its extrapolated guess that a schedule update accepts [rad]
MAX_TILT_JUMP = 0.02


@dataclass(frozen=True)
class SwayDampingSettings:
    """Design weights and scheduling of the sway-damping law (the controller FMU's parameters of the same
    names, ``lqr_*`` and ``schedule_*``).

    Attributes:
        position_scale: tolerated x, y, z error [m]. yaw_scale: gamma [rad]. tilt_scale: alpha, beta [rad].
        velocity_scale [m/s], yaw_rate_scale [rad/s], tilt_rate_scale [rad/s]: the same for the rates.
        tension_scale: tolerated tension correction [N]. The LQR weights are 1 / scale^2.
        internal_penalty: kappa >= 0, the extra cost factor of a tension correction along the weakest input
            direction (the cables' internal force, see :func:`lqr_gain`).
        decay: sigma [1/s] >= 0, every closed-loop eigenvalue of the design has real part < -sigma.
        schedule_distance [m], schedule_angle [rad]: how far the reference moves before the gains are
            recomputed (see the module docstring).
        design: ``"continuous"`` (the continuous-time LQR, :func:`lqr_gain`) or ``"sampled"`` (the discrete LQR
            of the loop sampled at ``design_step``, :func:`lqr_gain_sampled`).
        design_step: the exchange step H [s] of the sampled design (> 0 with design = "sampled", else unused).
        design_coupling: ``"gauss-seidel"`` (zero-order hold) or ``"jacobi"`` (the one-step delay of the command
            as a state of the design; the law then holds its last command, see :class:`SwayDampingLaw`).
    """

    position_scale: float = 3e-4
    yaw_scale: float = 3e-4
    tilt_scale: float = 2e-3
    velocity_scale: float = 1e-2
    yaw_rate_scale: float = 1e-2
    tilt_rate_scale: float = 5e-2
    tension_scale: float = 10.0
    internal_penalty: float = 1.0
    decay: float = 0.3
    schedule_distance: float = 0.01
    schedule_angle: float = 0.01
    design: str = "continuous"
    design_step: float = 0.0
    design_coupling: str = "gauss-seidel"

    def __post_init__(self) -> None:
        if self.design not in DESIGNS:
            raise ValueError(f"sway-damping setting design must be one of {', '.join(DESIGNS)}, got {self.design!r}")
        if self.design_coupling not in DESIGN_COUPLINGS:
            raise ValueError(f"sway-damping setting design_coupling must be one of {', '.join(DESIGN_COUPLINGS)}, "
                             f"got {self.design_coupling!r}")
        step = float(self.design_step)
        if self.design == "sampled" and not (0.0 < step <= 10.0):
            raise ValueError(f"sway-damping setting design_step must be in (0, 10] s for the sampled design, "
                             f"got {step}")
        for f in fields(self):
            if f.name.startswith("design"):
                continue
            value = float(getattr(self, f.name))
            nonneg = f.name in ("decay", "internal_penalty")
            if not ((value >= 0.0 if nonneg else value > 0.0) and math.isfinite(value)):
                raise ValueError(f"sway-damping setting {f.name} must be finite and {'>= 0' if nonneg else '> 0'}, "
                                 f"got {value}")

    @property
    def state_scales(self) -> np.ndarray:
        """(12,) the scales of [x, y, z, alpha, beta, gamma, vx, vy, vz, dalpha, dbeta, dgamma]."""
        p, y, t = self.position_scale, self.yaw_scale, self.tilt_scale
        v, yr, tr = self.velocity_scale, self.yaw_rate_scale, self.tilt_rate_scale
        return np.array([p, p, p, t, t, y, v, v, v, tr, tr, yr])

    def fmu_parameters(self) -> dict[str, float]:
        """The controller FMU's parameters for these settings (``law`` = 1 included)."""
        out = {"law": LAW_CODES["sway-damping"]}
        for f in fields(self):
            if f.name.startswith("design"):
                continue
            name = f.name if f.name.startswith("schedule_") else f"lqr_{f.name}"
            out[name] = float(getattr(self, f.name))
        if self.design != "continuous":  # the continuous design's parameters stay the FMU's defaults
            out.update(design=float(DESIGNS.index(self.design)), design_step=float(self.design_step),
                       design_coupling=float(DESIGN_COUPLINGS.index(self.design_coupling)))
        return out

    @property
    def delayed(self) -> bool:
        """The sampled design of the Jacobi coupling (the held command is a state of the design)."""
        return self.design == "sampled" and self.design_coupling == "jacobi"


@dataclass(frozen=True, eq=False)
class Schedule:
    """The law's data for one set point.

    Attributes:
        point: (4,) the set point (x, y, z, gamma) [m, rad].
        tilt: (2,) its static-equilibrium (alpha, beta) [rad].
        tension: (4,) its equilibrium tensions [N].
        gradient: (2, 4) d(alpha, beta) / d(x, y, z, gamma) along the equilibria [rad/m, 1].
        gain: (4, 12) the LQR gain K [N per unit of state].
        plant_a, plant_b: (12, 12), (12, 4) the plant's linearization there (tension inputs).
        held_gain: (4, 4) K_u, the gain on the held command's deviation from the feedforward [-] (the sampled
            design of the Jacobi coupling; zeros otherwise).
    """

    point: np.ndarray
    tilt: np.ndarray
    tension: np.ndarray
    gradient: np.ndarray
    gain: np.ndarray
    plant_a: np.ndarray
    plant_b: np.ndarray
    held_gain: np.ndarray = field(default_factory=lambda: np.zeros((4, 4)))

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """(12, 12) A_p - B_p K: the linearized closed loop at the set point (continuous control)."""
        return self.plant_a - self.plant_b @ self.gain


def _wrench_residual(geom: Geometry, point: np.ndarray, u: np.ndarray) -> np.ndarray:
    """F = J^T(X) tau - [0, 0, m g, 0, 0, 0] (6,) for u = (alpha, beta, tau_1..4) at the set point."""
    X = np.array([point[0], point[1], point[2], u[0], u[1], point[3]])
    F = wrench_matrix(geom, X) @ u[2:]
    F[2] -= geom.mass * geom.g
    return F


def _newton_jacobian(geom: Geometry, point: np.ndarray, u: np.ndarray) -> np.ndarray:
    """dF/du (6, 6): the wrench matrix for the tensions, central differences for alpha, beta."""
    J = np.empty((6, 6))
    J[:, 2:] = wrench_matrix(geom, np.array([point[0], point[1], point[2], u[0], u[1], point[3]]))
    for k in range(2):
        up, um = u.copy(), u.copy()
        up[k] += _FD_TILT
        um[k] -= _FD_TILT
        J[:, k] = (_wrench_residual(geom, point, up) - _wrench_residual(geom, point, um)) / (2.0 * _FD_TILT)
    return J


def equilibrium(geom: Geometry, point: ArrayLike, guess: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The static equilibrium at ``point`` = (x, y, z, gamma) nearest the tilt ``guess`` (alpha, beta) [rad].

    Newton's method on J^T(X) tau = [0, 0, m g, 0, 0, 0] for the 6 unknowns (alpha, beta, tau), started from
    the guess with the least-squares tensions there; tilt steps limited to 0.1 rad. Tensions are not checked
    against limits (the law only needs the root). Returns ((2,) tilt [rad], (4,) tensions [N]).

    Raises:
        ScheduleError: no convergence, or the root leaves |alpha|, |beta| < pi / 2.
    """
    p = np.asarray(point, dtype=float)
    u = np.zeros(6)
    u[:2] = np.asarray(guess, dtype=float)
    mg = geom.mass * geom.g
    try:
        W = wrench_matrix(geom, np.array([p[0], p[1], p[2], u[0], u[1], p[3]]))
        w = np.array([0.0, 0.0, mg, 0.0, 0.0, 0.0])
        u[2:] = np.linalg.solve(W.T @ W, W.T @ w)
        for _ in range(_NEWTON_ITERATIONS):
            F = _wrench_residual(geom, p, u)
            if not np.max(np.abs(F)) > _NEWTON_TOL * mg:
                break
            du = np.linalg.solve(_newton_jacobian(geom, p, u), F)
            du[:2] = np.clip(du[:2], -_NEWTON_TILT_STEP, _NEWTON_TILT_STEP)
            u = u - du
        F = _wrench_residual(geom, p, u)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ScheduleError(f"no static equilibrium found at {p.tolist()}: {exc}") from None
    if not (np.all(np.isfinite(u)) and np.max(np.abs(F)) <= _ACCEPT_TOL * mg and np.all(np.abs(u[:2]) < 0.5 * math.pi)):
        raise ScheduleError(f"no static equilibrium found at {p.tolist()} near the tilt {np.asarray(guess).tolist()}")
    return u[:2].copy(), u[2:].copy()


def tilt_gradient(geom: Geometry, point: ArrayLike, tilt: ArrayLike, tension: ArrayLike) -> np.ndarray:
    """(2, 4) d(alpha, beta) / d(x, y, z, gamma) along the equilibria at the root (tilt, tension) of
    ``point``: -[dF/du]^-1 dF/dpoint (implicit-function theorem), dF/dpoint by central differences."""
    p = np.asarray(point, dtype=float)
    u = np.concatenate((np.asarray(tilt, dtype=float), np.asarray(tension, dtype=float)))
    Jp = np.empty((6, 4))
    for k in range(4):
        pp, pm = p.copy(), p.copy()
        pp[k] += _FD_POINT
        pm[k] -= _FD_POINT
        Jp[:, k] = (_wrench_residual(geom, pp, u) - _wrench_residual(geom, pm, u)) / (2.0 * _FD_POINT)
    return -np.linalg.solve(_newton_jacobian(geom, p, u), Jp)[:2]


def plant_linearization(geom: Geometry, X: ArrayLike, tension: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The plant's linearization at the pose X (6,) at rest under the tensions (4,): (A (12, 12), B (12, 4))
    of ds/dt = [Xd; Xdd(X, Xd, tau)]. Rows 0..5 are exact ([0 I] and 0); rows 6..11 by central differences
    of :func:`~cdpr_cosim.model.dynamics.forward_dynamics` with steps 1e-5 (1 + |value|)."""
    s0 = np.concatenate((np.asarray(X, dtype=float), np.zeros(6)))
    t0 = np.asarray(tension, dtype=float)
    A = np.zeros((12, 12))
    B = np.zeros((12, 4))
    A[:6, 6:] = np.eye(6)
    for k in range(12):
        h = _FD_STATE * (1.0 + abs(s0[k]))
        sp, sm = s0.copy(), s0.copy()
        sp[k] += h
        sm[k] -= h
        A[6:, k] = (forward_dynamics(geom, sp[:6], sp[6:], t0) - forward_dynamics(geom, sm[:6], sm[6:], t0)) / (2 * h)
    for k in range(4):
        h = _FD_STATE * (1.0 + abs(t0[k]))
        tp, tm = t0.copy(), t0.copy()
        tp[k] += h
        tm[k] -= h
        B[6:, k] = (forward_dynamics(geom, s0[:6], s0[6:], tp) - forward_dynamics(geom, s0[:6], s0[6:], tm)) / (2 * h)
    return A, B


def compute_schedule(geom: Geometry, point: ArrayLike, guess: ArrayLike, settings: SwayDampingSettings) -> Schedule:
    """The law's :class:`Schedule` at the set point ``point`` (x, y, z, gamma), its equilibrium found from the
    tilt ``guess`` (alpha, beta). Raises :class:`ScheduleError`."""
    p = np.asarray(point, dtype=float)
    tilt, tension = equilibrium(geom, p, guess)
    try:
        G = tilt_gradient(geom, p, tilt, tension)
        X = np.array([p[0], p[1], p[2], tilt[0], tilt[1], p[3]])
        A, B = plant_linearization(geom, X, tension)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ScheduleError(f"the model is undefined at the set point {p.tolist()}: {exc}") from None
    if settings.design == "sampled":
        K, Ku = lqr_gain_sampled(A, B, settings)
    else:
        K, Ku = lqr_gain(A, B, settings), np.zeros((4, 4))
    return Schedule(point=p.copy(), tilt=tilt, tension=tension, gradient=G, gain=K, plant_a=A, plant_b=B,
                    held_gain=Ku)


def reference_state(schedule: Schedule, pos: ArrayLike, vel: ArrayLike) -> np.ndarray:
    """(12,) s_ref for the reference position ``pos`` and velocity ``vel`` (each (x, y, z, gamma)): the tilt
    extrapolated from the schedule's equilibrium along its gradient."""
    pos = np.asarray(pos, dtype=float)
    vel = np.asarray(vel, dtype=float)
    tilt = schedule.tilt + schedule.gradient @ (pos - schedule.point)
    rate = schedule.gradient @ vel
    return np.array([pos[0], pos[1], pos[2], tilt[0], tilt[1], pos[3],
                     vel[0], vel[1], vel[2], rate[0], rate[1], vel[3]])


def feedforward(geom: Geometry, schedule: Schedule, s_ref: ArrayLike, acc: ArrayLike) -> tuple[np.ndarray | None,
                                                                                                   float]:
    """The feedforward tensions for the reference state ``s_ref`` (12,) and the reference accelerations ``acc``
    (x, y, z, gamma): the least-squares tensions min |Phi tau + phi - Xdd_ref| over the six generalized
    accelerations, with Xdd = Phi tau + phi at s_ref (affine in tau: phi = Xdd(0), Phi e_k = Xdd(e_k) - phi, by
    :func:`~cdpr_cosim.model.dynamics.forward_dynamics`) and Xdd_ref = (acc_xyz, G acc, acc_gamma), solved by
    the normal equations. At rest on the set point it gives the equilibrium tensions.

    Returns (tau_ff (4,) or None when the dynamics are undefined at s_ref, the 2-norm condition number of the
    decoupling matrix (rows x, y, z, gamma of Phi) there, capped at 1e16)."""
    s_ref = np.asarray(s_ref, dtype=float)
    acc = np.asarray(acc, dtype=float)
    xdd_ref = np.concatenate((acc[:3], schedule.gradient @ acc, acc[3:]))
    try:
        phi = forward_dynamics(geom, s_ref[:6], s_ref[6:], np.zeros(4))
        Phi = np.column_stack([forward_dynamics(geom, s_ref[:6], s_ref[6:], e) - phi for e in np.eye(4)])
        tau = np.linalg.solve(Phi.T @ Phi, Phi.T @ (xdd_ref - phi))
    except (ValueError, np.linalg.LinAlgError):
        return None, 1e16
    sv = np.linalg.svd(Phi[[0, 1, 2, 5]], compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    return tau, cond if cond < 1e16 else 1e16


class SwayDampingLaw:
    """The sway-damping law with the controller FMU's semantics (a stateful sampled controller).

    :meth:`start` is the FMU's initialization (the first schedule, at the reference, its equilibrium searched
    from the measured tilt); :meth:`output` the tensions at a communication point (a pure function of the
    inputs and the current schedule); :meth:`advance` the doStep that may recompute the schedule for the
    inputs set before it. Calling the object does them in the order of the Gauss-Seidel co-simulation (plant,
    trajectory, controller: the controller's inputs for t_k are set, it steps to t_k, then its outputs are
    read), with the signature of the paper law's controller in :mod:`cdpr_cosim.model.closed_loop`: start
    then output at the first call, advance then output at every later one.

    Args:
        geom: the controller's model of the robot.
        settings: design weights and scheduling.
        tension_min, tension_max: tension limits [N].
    """

    def __init__(self, geom: Geometry, settings: SwayDampingSettings | None = None, tension_min: float = 1.0,
                 tension_max: float = 500.0, *, identify: IdentifySettings | None = None,
                 step: float | None = None) -> None:
        if not (math.isfinite(tension_min) and math.isfinite(tension_max) and tension_min < tension_max):
            raise ValueError(f"need finite tension_min < tension_max, got {tension_min}, {tension_max}")
        self.geom = geom
        self.settings = settings or SwayDampingSettings()
        self.tension_min, self.tension_max = float(tension_min), float(tension_max)
        self.schedule: Schedule | None = None
        #: number of schedules computed so far
        self.count = 0
        #: the on-line identification of the model (None: off), see :mod:`cdpr_cosim.model.sway_identify`
        self.identifier: ModelIdentifier | None = None
        if identify is not None and identify.enabled:
            if step is None or not (math.isfinite(step) and step > 0.0):
                raise ValueError(f"identification needs the exchange step (> 0 s), got {step!r}")
            self.identifier = ModelIdentifier(geom, identify)
        self.step = step
        self._calls = 0
        #: the Jacobi sampled design's held command (its last output; None before the first call)
        self._held: np.ndarray | None = None
        if identify is not None and identify.enabled and self.settings.delayed:
            raise ValueError("identification needs the Gauss-Seidel design (the Jacobi design's delay breaks it)")

    def start(self, s: ArrayLike, pos: ArrayLike) -> None:
        """Initialization: the schedule at the reference ``pos`` from the measured tilt s[3:5]."""
        s = np.asarray(s, dtype=float)
        self.schedule = compute_schedule(self.geom, pos, s[3:5], self.settings)
        self.count = 1

    def needs_update(self, pos: ArrayLike, vel: ArrayLike) -> bool:
        """Whether :meth:`advance` recomputes the schedule for this reference (see the module docstring)."""
        assert self.schedule is not None
        d = np.abs(np.asarray(pos, dtype=float) - self.schedule.point)
        far = max(d[0], d[1], d[2]) > self.settings.schedule_distance or d[3] > self.settings.schedule_angle
        at_rest = not any(float(v) != 0.0 for v in vel)
        return bool(far or (at_rest and np.any(d > 0.0)))

    def advance(self, pos: ArrayLike, vel: ArrayLike) -> None:
        """The doStep: recompute the schedule at ``pos`` when :meth:`needs_update`. A failure keeps the old one,
        and so does a root whose tilt is more than :data:`MAX_TILT_JUMP` from the extrapolated guess (another
        branch of equilibria: the model's branch folds or ends there)."""
        if self.schedule is None or not self.needs_update(pos, vel):
            return
        sc = self.schedule
        guess = sc.tilt + sc.gradient @ (np.asarray(pos, dtype=float) - sc.point)
        try:
            new = compute_schedule(self.geom, pos, guess, self.settings)
        except ScheduleError:
            return
        if np.max(np.abs(new.tilt - guess)) <= MAX_TILT_JUMP:  # else another branch: keep the platform's
            self.schedule = new
            self.count += 1

    def output(self, s: ArrayLike, pos: ArrayLike, vel: ArrayLike, acc: ArrayLike,
               held: ArrayLike | None = None) -> tuple[np.ndarray, float, bool, bool]:
        """Tensions at a communication point: (tau (4,) [N] clipped to the limits, condition number of the
        decoupling matrix at s_ref (a diagnostic, capped at 1e16), saturated, singular). ``held`` (4,) [N]: the
        command the plant holds over the current step, for the Jacobi sampled design (minus K_u (held -
        tau_ff) is added; None: nothing)."""
        tau, cond, singular = self.unclipped(s, pos, vel, acc, held)
        clipped = bool(np.any(~(tau >= self.tension_min)) or np.any(tau > self.tension_max))
        tau = np.where(tau >= self.tension_min, np.minimum(tau, self.tension_max), self.tension_min)
        return tau, cond, singular or clipped, singular

    def unclipped(self, s: ArrayLike, pos: ArrayLike, vel: ArrayLike, acc: ArrayLike,
                  held: ArrayLike | None = None) -> tuple[np.ndarray, float, bool]:
        """(tau (4,) [N] before the limits, condition number, singular) of :meth:`output`."""
        assert self.schedule is not None, "start() first"
        sc = self.schedule
        s = np.asarray(s, dtype=float)
        s_ref = reference_state(sc, pos, vel)
        tau_ff, cond = feedforward(self.geom, sc, s_ref, acc)
        singular = tau_ff is None
        if tau_ff is None:
            tau_ff = sc.tension.copy()
        tau = tau_ff - sc.gain @ (s - s_ref)
        if held is not None:
            tau = tau - sc.held_gain @ (np.asarray(held, dtype=float) - tau_ff)
        return tau, cond, singular

    def refit(self, t: float, pos: ArrayLike) -> None:
        """Identification due at t [s]: fit the model to the samples so far and, when the fit is admissible and
        the corrected model has gains at the reference ``pos``, use both (else keep model and gains)."""
        assert self.identifier is not None and self.schedule is not None
        theta = self.identifier.identify(t)
        if theta is None:
            return
        geom = corrected_geometry(self.identifier.geom, theta)
        try:
            schedule = compute_schedule(geom, pos, self.schedule.tilt, self.settings)
        except ScheduleError:
            return
        self.geom, self.schedule = geom, schedule
        self.count += 1
        self.identifier.accept(theta)

    def __call__(self, s: Sequence[float], pos: Sequence[float], vel: Sequence[float],
                 acc: Sequence[float]) -> tuple[np.ndarray, float, bool, bool]:
        ident = self.identifier
        if ident is not None and self.schedule is not None:
            assert self.step is not None
            t = self._calls * self.step
            ident.record(np.asarray(s, dtype=float), self.step, t)
            if ident.due(t):
                self.refit(t, pos)
        self._calls += 1
        if self.schedule is None:
            self.start(s, pos)
        else:
            self.advance(pos, vel)
        if self.settings.delayed:  # the Jacobi design: the command held over this step is the previous output
            out = self.output(s, pos, vel, acc, self._held)
            self._held = out[0].copy()
        else:
            out = self.output(s, pos, vel, acc)
        if ident is not None:
            ident.commanded(np.asarray(s, dtype=float), out[0])
        return out
