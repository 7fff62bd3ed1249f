"""The paper's closed loop in NumPy/SciPy: the reference solution and the co-simulation oracle.

The loop (paper sections 4-5): a reference for the outputs y = (x, y, z, gamma) (default the quintic
rest-to-rest move of :func:`~cdpr_cosim.model.references.quintic_reference`), the input-output
feedback-linearizing controller of :mod:`cdpr_cosim.model.control_law`

    v = ydd_des + kd (yd_des - yd) + kp (y_des - y),   tau = A^-1 (v - f),   tau <- clip(tau, t_min, t_max)

with (A, f) the decoupling of :func:`cdpr_cosim.model.dynamics.decoupling` (y'' = f + A tau), and the plant
M Xdd + N = J^T max(tau, 0).

Two ways to run it:

* :func:`simulate_sampled` - what a co-simulation does: the controller is evaluated at the communication
  points t_k = k H, its tensions are held over [t_k, t_k+1) (zero-order hold, optionally one or more steps
  late, optionally with additive noise), and the plant is integrated over each interval with classic RK4 in
  :func:`rk4_substeps` equal substeps, exactly like the plant FMU. This is the oracle of the FMU
  co-simulation.
* :func:`simulate_continuous` - the control evaluated continuously inside the ODE right-hand side,
  integrated with :func:`scipy.integrate.solve_ivp` (DOP853, tight tolerances): the reference solution
  against which step-size errors are measured.

Units: SI throughout (m, rad, s, N). State ``s = [X, Xd]`` (12,) with X = [x, y, z, alpha, beta, gamma];
outputs/reference 4-vectors are ordered (x, y, z, gamma) (indices
:data:`~cdpr_cosim.model.dynamics.OUTPUT_INDICES` of X). Results are sampled on the grid t_k = k H,
k = 0..n (:class:`~cdpr_cosim.model.closed_loop_result.ClosedLoopResult`).

Speed: both loops run the fused pure-Python kernels of :mod:`cdpr_cosim.model.fused_kernels` (plant
right-hand side, RK4 step, and the decoupling inside
:class:`~cdpr_cosim.model.control_law.FusedController`), which reproduce the NumPy model to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import solve_ivp

from .closed_loop_result import ClosedLoopResult
from .control_law import (
    DEFAULT_MAX_CONDITION_NUMBER,
    DEFAULT_POLES,
    DEFAULT_TENSION_MAX,
    DEFAULT_TENSION_MIN,
    FusedController,
)
from .equilibrium import require_equilibrium
from .fused_kernels import PlantRhs, fused_rk4_step, make_plant_rhs
from .geometry import Geometry, preset
from .references import (
    DEFAULT_DURATION,
    DEFAULT_END,
    DEFAULT_START,
    ReferenceFunction,
    quintic_reference,
    quintic_reference_at,
)
from .sway_damping import LAWS, SwayDampingLaw, SwayDampingSettings
from .sway_identify import IdentifySettings
from .validation import finite_vector, positive_float, step_count, tension_noise_rows

__all__ = [
    "DEFAULT_STOP_TIME",
    "ClosedLoopError",
    "initial_equilibrium_state",
    "rk4_substeps",
    "simulate_continuous",
    "simulate_sampled",
]

#: Paper scenario: end of the simulation [s].
DEFAULT_STOP_TIME = 20.0


def rk4_substeps(exchange_step: float, integrator_step: float) -> int:
    """The plant FMU's rule: ceil(H / integrator_step) equal RK4 substeps per exchange step H (at least 1),
    with a relative slack of 1e-12 so that H an integer multiple of integrator_step up to rounding gives that
    integer. Both steps [s] > 0."""
    return max(1, math.ceil(exchange_step / integrator_step * (1.0 - 1e-12)))


class ClosedLoopError(RuntimeError):
    """The closed-loop simulation cannot continue (non-finite state, Euler-angle singularity, zero-length
    cable, integrator failure); the message says when and why."""


def initial_equilibrium_state(geom: Geometry, start4: ArrayLike = DEFAULT_START) -> np.ndarray:
    """(12,) the static equilibrium at start4 = (x, y, z, gamma) with zero rates (alpha, beta from
    :func:`~cdpr_cosim.model.equilibrium.require_equilibrium`, which raises if it is infeasible)."""
    q = finite_vector(start4, 4, "start4")
    eq = require_equilibrium(geom, float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    return np.concatenate((eq.pose, np.zeros(6)))


def simulate_sampled(
    geom: Geometry | None = None,
    *,
    start: ArrayLike = DEFAULT_START,
    end: ArrayLike = DEFAULT_END,
    t_start: float = 0.0,
    duration: float = DEFAULT_DURATION,
    stop_time: float = DEFAULT_STOP_TIME,
    exchange_step: float = 1e-3,
    integrator_step: float = 1e-3,
    poles: ArrayLike = DEFAULT_POLES,
    tension_min: float = DEFAULT_TENSION_MIN,
    tension_max: float = DEFAULT_TENSION_MAX,
    max_condition_number: float = DEFAULT_MAX_CONDITION_NUMBER,
    controller_geometry: Geometry | None = None,
    delay_steps: int = 0,
    tension_noise: ArrayLike | None = None,
    initial_state: ArrayLike | None = None,
    reference: ReferenceFunction | None = None,
    law: str = "paper",
    law_settings: SwayDampingSettings | None = None,
    identify: IdentifySettings | None = None,
) -> ClosedLoopResult:
    """The sampled closed loop, as a co-simulation with exchange step H = ``exchange_step`` runs it.

    At t_k = k H (k = 0..n, n = stop_time / H, which must be an integer) the controller
    (:func:`~cdpr_cosim.model.control_law.control_law` with ``controller_geometry``) is evaluated from the
    plant state at t_k and the quintic reference (:func:`~cdpr_cosim.model.references.quintic_reference`) at
    t_k. Over [t_k, t_k+1) the plant receives the command computed at t_(k - delay_steps) (at t_0 while
    k < delay_steps; delay_steps = 1 is the Jacobi co-simulation's one-step delay) plus ``tension_noise[k]``,
    held constant; it clamps negative tensions to 0 and is integrated with classic RK4 in
    :func:`rk4_substeps` equal substeps (as the plant FMU does).

    Args:
        geom: the plant's geometry (default: ``preset()``).
        start, end: (4,) start and end (x, y, z, gamma) of the move [m, rad].
        t_start, duration: start time and duration of the move [s].
        stop_time: end of the simulation [s], an integer multiple of exchange_step.
        exchange_step: H [s]. integrator_step: the plant's largest RK4 step [s].
        poles, tension_min, tension_max, max_condition_number: controller settings
            (:func:`~cdpr_cosim.model.control_law.control_law`).
        controller_geometry: the controller's model (default: the plant's ``geom``).
        delay_steps: 0 or more exchange steps of command delay.
        tension_noise: optional (n, 4) [N] added to the applied tension over each interval.
        initial_state: optional (12,) initial [X, Xd]; default the static equilibrium at ``start`` (plant
            geometry) with zero rates.
        reference: optional function t -> (pos, vel, acc) (t an (n,) array, results (n, 4)) replacing the
            quintic, e.g. a :func:`~cdpr_cosim.model.references.shaped_reference` or
            :func:`~cdpr_cosim.model.references.path_reference` with its arguments bound.
        law: ``"paper"`` (:func:`control_law`) or ``"sway-damping"``
            (:class:`~cdpr_cosim.model.sway_damping.SwayDampingLaw` with ``law_settings``, default
            :class:`~cdpr_cosim.model.sway_damping.SwayDampingSettings`; ``poles`` and
            ``max_condition_number`` are not used by it): the controller FMU's ``law`` 0 or 1.
        identify: the sway-damping law's on-line identification of its model
            (:class:`~cdpr_cosim.model.sway_identify.IdentifySettings`; default off).

    Returns:
        :class:`~cdpr_cosim.model.closed_loop_result.ClosedLoopResult` with ``mode = "sampled"``.

    Raises:
        ValueError: bad arguments; EquilibriumError: no feasible equilibrium at the start;
        ClosedLoopError: the state becomes non-finite or undefined.
    """
    H = positive_float(exchange_step, "exchange_step")
    hi = positive_float(integrator_step, "integrator_step")
    n = step_count(stop_time, H)
    delay = int(delay_steps)
    if delay != delay_steps or delay < 0:
        raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps}")
    noise = tension_noise_rows(tension_noise, n)
    substeps = rk4_substeps(H, hi)
    dt = H / substeps
    s0, ctrl, rhs = _setup_loop(
        geom, controller_geometry, start, initial_state, poles, tension_min, tension_max, max_condition_number
    )
    if law != "paper":
        ctrl = _sway_law(law, geom, controller_geometry, law_settings, tension_min, tension_max, identify, H)
    elif identify is not None and identify.enabled:
        raise ValueError("identification is a setting of the sway-damping law, not of the paper's law")

    time = np.arange(n + 1) * H
    ref = _reference_on_grid(time, reference, start, end, t_start, duration)
    rp, rv, ra = (r.tolist() for r in ref)
    noise_rows = noise.tolist() if noise is not None else None

    state = np.empty((n + 1, 12))
    applied = np.empty((n, 4))
    cmd, cond, sat, sing = diag = _empty_diagnostics(n)
    cmd_rows: list[list[float]] = []
    s = s0.tolist()
    for k in range(n + 1):
        state[k] = s
        try:
            tau, cond[k], sat[k], sing[k] = ctrl(s, rp[k], rv[k], ra[k])
        except (ValueError, ZeroDivisionError) as exc:
            raise ClosedLoopError(f"t = {time[k]:.9g} s: the control law is undefined: {exc}") from exc
        cmd[k] = tau
        cmd_rows.append(tau.tolist())
        if k == n:
            break
        u = cmd_rows[max(k - delay, 0)]
        if noise_rows is not None:
            u = [a + w for a, w in zip(u, noise_rows[k], strict=True)]
        applied[k] = u
        u = [x if x > 0.0 else 0.0 for x in u]
        try:
            for _ in range(substeps):
                s = fused_rk4_step(rhs, s, u, dt)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise ClosedLoopError(f"the plant step from t = {time[k]:.9g} s failed: {exc}") from exc
        if not all(map(math.isfinite, s)):
            raise ClosedLoopError(f"the plant state became non-finite in the step from t = {time[k]:.9g} s")
    return _result("sampled", H, time, state, ref, diag, applied)


def simulate_continuous(
    geom: Geometry | None = None,
    *,
    start: ArrayLike = DEFAULT_START,
    end: ArrayLike = DEFAULT_END,
    t_start: float = 0.0,
    duration: float = DEFAULT_DURATION,
    stop_time: float = DEFAULT_STOP_TIME,
    output_step: float = 1e-3,
    poles: ArrayLike = DEFAULT_POLES,
    tension_min: float = DEFAULT_TENSION_MIN,
    tension_max: float = DEFAULT_TENSION_MAX,
    max_condition_number: float = DEFAULT_MAX_CONDITION_NUMBER,
    controller_geometry: Geometry | None = None,
    tension_noise: ArrayLike | None = None,
    initial_state: ArrayLike | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "DOP853",
    reference: ReferenceFunction | None = None,
    breakpoints: Sequence[float] = (),
) -> ClosedLoopResult:
    """The continuous closed loop: the control law evaluated inside the ODE right-hand side.

    Same loop and arguments as :func:`simulate_sampled` (the output grid t_k = k ``output_step``), but the
    controller acts continuously on the current state and reference: the limit H -> 0 of the sampled loop.
    Integrated with :func:`scipy.integrate.solve_ivp` (``method``, ``rtol``, ``atol``), restarted at the
    kinks of the reference (t_start, t_start + duration) and, with ``tension_noise`` (n, 4) held over each
    output interval, at every output point (much slower). Grid values between restarts come from the
    solver's dense output. The diagnostics (tension_cmd, condition_number, ...) are the control law
    evaluated at the grid points. ``reference`` (as in :func:`simulate_sampled`, also called with a scalar
    t, then returning (4,) arrays) replaces the quintic; ``breakpoints`` [s] are extra restart times (its
    kinks, e.g. the shifted ends of a shaped reference).

    Returns:
        :class:`~cdpr_cosim.model.closed_loop_result.ClosedLoopResult` with ``mode = "continuous"``.
    """
    H = positive_float(output_step, "output_step")
    n = step_count(stop_time, H)
    noise = tension_noise_rows(tension_noise, n)
    duration = positive_float(duration, "duration")
    t_start = float(t_start)
    s0, ctrl, rhs = _setup_loop(
        geom, controller_geometry, start, initial_state, poles, tension_min, tension_max, max_condition_number
    )
    q0 = finite_vector(start, 4, "start")
    dq = (finite_vector(end, 4, "end") - q0).tolist()
    q0l = q0.tolist()
    time = np.arange(n + 1) * H
    t_end = float(time[-1])

    def fun_for(w: Sequence[float] | None) -> Callable[[float, np.ndarray], np.ndarray]:
        def fun(t: float, y: np.ndarray) -> np.ndarray:
            s = y.tolist()
            if reference is None:
                pos, vel, acc = quintic_reference_at(t, q0l, dq, t_start, duration)
            else:
                pos, vel, acc = (np.asarray(a, dtype=float).tolist() for a in reference(t))
            tau = ctrl(s, pos, vel, acc)[0].tolist()
            if w is not None:
                tau = [a + b for a, b in zip(tau, w, strict=True)]
            return np.array(rhs(s, [x if x > 0.0 else 0.0 for x in tau]))

        return fun

    # segments between restarts: (t_a, t_b, noise row)
    if noise is None:
        kinks = (t_start, t_start + duration, *(float(b) for b in breakpoints))
        cuts = sorted({0.0, t_end, *(c for c in kinks if 0.0 < c < t_end)})
        segments = [(a, b, None) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    else:
        segments = [(float(time[k]), float(time[k + 1]), noise[k].tolist()) for k in range(n)]

    state = np.empty((n + 1, 12))
    state[0] = s0
    s = s0
    k = 1  # next grid point to fill
    for ta, tb, w in segments:
        try:
            sol = solve_ivp(fun_for(w), (ta, tb), s, method=method, rtol=rtol, atol=atol, dense_output=True)
        except (ValueError, ZeroDivisionError, OverflowError) as exc:
            raise ClosedLoopError(f"the integration over [{ta:.9g}, {tb:.9g}] s failed: {exc}") from exc
        if not sol.success:
            raise ClosedLoopError(f"the integration over [{ta:.9g}, {tb:.9g}] s failed: {sol.message}")
        s = sol.y[:, -1]
        if not np.all(np.isfinite(s)):
            raise ClosedLoopError(f"the state became non-finite in [{ta:.9g}, {tb:.9g}] s")
        j = k
        while j <= n and time[j] < tb - 1e-9 * H:
            j += 1
        if j > k:
            state[k:j] = sol.sol(time[k:j]).T
        if j <= n and abs(time[j] - tb) <= 1e-9 * H:
            state[j] = s
            j += 1
        k = j

    ref = _reference_on_grid(time, reference, start, end, t_start, duration)
    cmd, cond, sat, sing = diag = _empty_diagnostics(n)
    rp, rv, ra = (r.tolist() for r in ref)
    for i, row in enumerate(state.tolist()):
        cmd[i], cond[i], sat[i], sing[i] = ctrl(row, rp[i], rv[i], ra[i])
    applied = cmd[:-1] + (noise if noise is not None else 0.0)
    return _result("continuous", H, time, state, ref, diag, applied)


# --------------------------------------------------------------------------------------------------------------
# Pieces shared by the two simulations
# --------------------------------------------------------------------------------------------------------------

_Diagnostics = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _setup_loop(
    geom: Geometry | None,
    controller_geometry: Geometry | None,
    start: ArrayLike,
    initial_state: ArrayLike | None,
    poles: ArrayLike,
    tension_min: float,
    tension_max: float,
    max_condition_number: float,
) -> tuple[np.ndarray, FusedController, PlantRhs]:
    """The initial state, the controller and the plant right-hand side of a closed-loop simulation.

    ``geom`` defaults to ``preset()`` and ``controller_geometry`` to ``geom``. The initial state (12,) is
    ``initial_state`` or, when it is None, the static equilibrium at ``start`` (plant geometry) with zero rates.

    Raises:
        ValueError: a bad initial state or controller setting; EquilibriumError: no feasible equilibrium.
    """
    geom = preset() if geom is None else geom
    ctrl_geom = geom if controller_geometry is None else controller_geometry
    if initial_state is None:
        s0 = initial_equilibrium_state(geom, start)
    else:
        s0 = finite_vector(initial_state, 12, "initial_state")
    ctrl = FusedController(ctrl_geom, poles, tension_min, tension_max, max_condition_number)
    return s0, ctrl, make_plant_rhs(geom)


def _sway_law(law: str, geom: Geometry | None, controller_geometry: Geometry | None,
              settings: SwayDampingSettings | None, tension_min: float, tension_max: float,
              identify: IdentifySettings | None = None, step: float | None = None) -> SwayDampingLaw:
    """The sway-damping law object for a sampled loop of exchange step ``step`` [s] (``law`` must be one of
    the controller's laws)."""
    if law not in LAWS:
        raise ValueError(f"unknown control law {law!r}; valid: {', '.join(LAWS)}")
    geom = preset() if geom is None else geom
    return SwayDampingLaw(geom if controller_geometry is None else controller_geometry, settings, tension_min,
                          tension_max, identify=identify, step=step)


def _reference_on_grid(
    time: np.ndarray,
    reference: ReferenceFunction | None,
    start: ArrayLike,
    end: ArrayLike,
    t_start: float,
    duration: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pos, vel, acc), each (n+1, 4), of ``reference`` (default: the quintic from start to end) at ``time``."""
    if reference is None:
        return quintic_reference(time, start, end, t_start, duration)
    pos, vel, acc = (np.asarray(a, dtype=float) for a in reference(time))
    return pos, vel, acc


def _empty_diagnostics(n: int) -> _Diagnostics:
    """Uninitialized (tension_cmd (n+1, 4), condition_number (n+1,), saturated, singular (n+1,) bool)."""
    return np.empty((n + 1, 4)), np.empty(n + 1), np.empty(n + 1, dtype=bool), np.empty(n + 1, dtype=bool)


def _result(
    mode: str,
    step: float,
    time: np.ndarray,
    state: np.ndarray,
    ref: tuple[np.ndarray, np.ndarray, np.ndarray],
    diag: _Diagnostics,
    applied: np.ndarray,
) -> ClosedLoopResult:
    """Bundle a simulation's arrays: ``ref`` as from :func:`_reference_on_grid`, ``diag`` as from
    :func:`_empty_diagnostics` (filled)."""
    (pos, vel, acc), (cmd, cond, sat, sing) = ref, diag
    return ClosedLoopResult(time=time, state=state, reference_pos=pos, reference_vel=vel, reference_acc=acc,
                            tension_cmd=cmd, tension_applied=applied, condition_number=cond, saturated=sat,
                            singular=sing, mode=mode, step=step)
