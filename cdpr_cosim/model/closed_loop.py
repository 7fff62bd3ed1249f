"""Monolithic NumPy/SciPy simulation of the paper's closed loop (reference solution and co-simulation oracle).

The loop (paper sections 4-5, DESIGN.md): a quintic rest-to-rest reference for the outputs
y = (x, y, z, gamma), the input-output feedback-linearizing controller (paper eqs. 14, 17-19)

    v = ydd_des + kd (yd_des - yd) + kp (y_des - y),   tau = A^-1 (v - f),   tau <- clip(tau, t_min, t_max)

with (A, f) the decoupling of :func:`cdpr_cosim.model.dynamics.decoupling` (y'' = f + A tau), and the plant
M Xdd + N = J^T max(tau, 0).

Two ways to run it:

* :func:`simulate_sampled` - what a co-simulation does: the controller is evaluated at the communication
  points t_k = k H, its tensions are held over [t_k, t_k+1) (zero-order hold, optionally one or more steps
  late, optionally with additive noise), and the plant is integrated over each interval with classic RK4 in
  ceil(H / integrator_step) equal substeps, exactly like the plant FMU. This is the oracle of the FMU
  co-simulation.
* :func:`simulate_continuous` - the control evaluated continuously inside the ODE right-hand side,
  integrated with :func:`scipy.integrate.solve_ivp` (DOP853, tight tolerances): the reference solution
  against which step-size errors are measured.

Units: SI throughout (m, rad, s, N). State ``s = [X, Xd]`` (12,) with X = [x, y, z, alpha, beta, gamma];
outputs/reference 4-vectors are ordered (x, y, z, gamma).

Speed: the loops use a fused pure-Python kernel of the plant dynamics and of the decoupling (scalar float
arithmetic, no small-array NumPy overhead). It reproduces :func:`~cdpr_cosim.model.dynamics.state_derivative`,
:func:`~cdpr_cosim.model.dynamics.rk4_step` and :func:`~cdpr_cosim.model.dynamics.decoupling` to rounding
(tested in ``tests/test_closed_loop_reference.py``). :func:`control_law` itself calls
:func:`~cdpr_cosim.model.dynamics.decoupling`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import solve_ivp

from .dynamics import decoupling
from .equilibrium import require_equilibrium
from .geometry import Geometry, preset
from .sway_damping import LAWS, SwayDampingLaw, SwayDampingSettings

__all__ = [
    "CONDITION_NUMBER_CAP",
    "DEFAULT_END",
    "DEFAULT_POLES",
    "DEFAULT_START",
    "ClosedLoopError",
    "ClosedLoopResult",
    "control_law",
    "gains_from_poles",
    "initial_equilibrium_state",
    "circle_frame",
    "path_reference",
    "quintic_reference",
    "shaped_reference",
    "shaper_impulses",
    "simulate_continuous",
    "simulate_sampled",
]

#: Paper scenario: start (x, y, z, gamma) [m, m, m, rad].
DEFAULT_START = (1.0, 1.0, 1.0, 0.0)
#: Paper scenario: end (x, y, z, gamma) [m, m, m, rad].
DEFAULT_END = (2.0, 2.0, 1.5, 0.0)
#: Two real closed-loop poles per output (x, y, z, gamma) [1/s]: a double pole at -10 (kp = 100, kd = 20).
DEFAULT_POLES = ((-10.0, -10.0),) * 4
#: Reported condition numbers are capped at this value (a singular matrix reports it instead of inf).
CONDITION_NUMBER_CAP = 1e16

_OUT = (0, 1, 2, 5)  # indices of y = (x, y, z, gamma) in X
_MIN_CABLE_LENGTH = 1e-12  # as cdpr_cosim.model.dynamics: shorter cables have no direction


#: A reference t -> (pos, vel, acc) of the outputs (x, y, z, gamma), as :func:`quintic_reference` returns.
ReferenceFunction = Callable[[ArrayLike], tuple[np.ndarray, np.ndarray, np.ndarray]]


class ClosedLoopError(RuntimeError):
    """The closed-loop simulation cannot continue (non-finite state, Euler-angle singularity, zero-length
    cable, integrator failure); the message says when and why."""


# --------------------------------------------------------------------------------------------------------------
# Reference trajectory
# --------------------------------------------------------------------------------------------------------------


def quintic_reference(
    t: ArrayLike, start4: ArrayLike, end4: ArrayLike, t_start: float, duration: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic rest-to-rest reference for q = (x, y, z, gamma) and its first two time derivatives.

    s(u) = 10 u^3 - 15 u^4 + 6 u^5 with u = clip((t - t_start) / duration, 0, 1);
    q = q0 + (q1 - q0) s, q' = (q1 - q0) s'(u) / duration, q'' = (q1 - q0) s''(u) / duration^2. The reference
    holds start4 for t <= t_start and end4 for t >= t_start + duration (velocity, acceleration zero there).

    Args:
        t: time [s], a scalar or an array of shape (n,).
        start4, end4: (4,) start and end (x, y, z, gamma) [m, m, m, rad].
        t_start: start time of the move [s].
        duration: duration of the move [s], > 0.

    Returns:
        (pos, vel, acc), each (4,) for a scalar t or (n, 4) for an array t [m, m/s, m/s^2; rad, rad/s, rad/s^2].
    """
    duration = float(duration)
    if not duration > 0.0 or not math.isfinite(duration):
        raise ValueError(f"duration must be finite and > 0, got {duration}")
    q0 = _vec(start4, 4, "start4")
    dq = _vec(end4, 4, "end4") - q0
    t_arr = np.asarray(t, dtype=float)
    if t_arr.ndim > 1:
        raise ValueError(f"t must be a scalar or a 1-d array, got shape {t_arr.shape}")
    u = np.clip((t_arr - float(t_start)) / duration, 0.0, 1.0)[..., None]
    s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
    ds = u * u * (30.0 + u * (-60.0 + 30.0 * u)) / duration
    dds = u * (60.0 + u * (-180.0 + 120.0 * u)) / (duration * duration)
    return q0 + dq * s, dq * ds, dq * dds


def _quintic_scalar(
    t: float, q0: Sequence[float], dq: Sequence[float], t_start: float, duration: float
) -> tuple[list[float], list[float], list[float]]:
    """:func:`quintic_reference` at one time, on Python floats (for the ODE right-hand side)."""
    u = (t - t_start) / duration
    if u <= 0.0:
        s = ds = dds = 0.0
    elif u >= 1.0:
        s, ds, dds = 1.0, 0.0, 0.0
    else:
        s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
        ds = u * u * (30.0 + u * (-60.0 + 30.0 * u)) / duration
        dds = u * (60.0 + u * (-180.0 + 120.0 * u)) / (duration * duration)
    return (
        [a + d * s for a, d in zip(q0, dq, strict=True)],
        [d * ds for d in dq],
        [d * dds for d in dq],
    )


def shaper_impulses(
    frequencies: Sequence[float], dampings: Sequence[float] | None = None, orders: Sequence[int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Impulses (amplitudes, delays [s]) of an input shaper cancelling one or more lightly damped modes.

    Mode k (natural frequency ``frequencies[k]`` [Hz], damping ratio ``dampings[k]`` in [0, 1), default 0)
    gets a ZV shaper convolved ``orders[k]`` times with itself (1 ZV, 2 ZVD, 3 ZVDD; default 1): impulses
    1 / (1 + K) at 0 and K / (1 + K) at half the damped period, K = exp(-zeta pi / sqrt(1 - zeta^2)). The
    modes' shapers are convolved; impulses at coinciding delays are merged. A frequency of 0 means no shaper
    for that mode. The amplitudes are positive and sum to 1. Same rule as the trajectory FMU's
    ``shaper_frequency1/2``, ``shaper_damping1/2``, ``shaper_order1/2``.

    Returns:
        (amplitudes (n,), delays (n,) [s]) sorted by delay; ``([1.0], [0.0])`` without any shaper.
    """
    freqs = [float(f) for f in frequencies]
    zetas = [0.0] * len(freqs) if dampings is None else [float(z) for z in dampings]
    ords = [1] * len(freqs) if orders is None else [int(o) for o in orders]
    if len(zetas) != len(freqs) or len(ords) != len(freqs):
        raise ValueError("frequencies, dampings and orders must have the same length")
    amp, delay = [1.0], [0.0]
    for f, zeta, order in zip(freqs, zetas, ords, strict=True):
        if not (math.isfinite(f) and f >= 0.0) or not (0.0 <= zeta < 1.0) or order not in (1, 2, 3):
            raise ValueError(f"need frequency >= 0, 0 <= damping < 1 and order 1..3, got {f}, {zeta}, {order}")
        if f == 0.0:
            continue
        root = math.sqrt(1.0 - zeta * zeta)
        K = math.exp(-zeta * math.pi / root)
        half = 1.0 / (2.0 * f * root)
        a0, a1 = 1.0 / (1.0 + K), K / (1.0 + K)
        for _ in range(order):
            na: list[float] = []
            nd: list[float] = []
            for a, d in zip(amp, delay, strict=True):
                for ca, cd in ((a * a0, d), (a * a1, d + half)):
                    for q, dq in enumerate(nd):
                        if abs(dq - cd) <= 1e-12 * (1.0 + cd):
                            na[q] += ca
                            break
                    else:
                        na.append(ca)
                        nd.append(cd)
            amp, delay = na, nd
    order_idx = np.argsort(delay, kind="stable")
    return np.asarray(amp)[order_idx], np.asarray(delay)[order_idx]


def path_reference(
    t: ArrayLike,
    start4: ArrayLike,
    end4: ArrayLike,
    t_start: float,
    duration: float,
    *,
    path: str = "quintic",
    via: ArrayLike | None = None,
    circle_center: Sequence[float] = (2.5, 2.5),
    circle_turns: float = 1.0,
    circle_axis: Sequence[float] = (0.0, 0.0, 1.0),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The trajectory FMU's unshaped path kinds for q = (x, y, z, gamma) and its first two derivatives.

    ``path = "quintic"``: :func:`quintic_reference`. ``"via"``: through the via points ``via`` (m, 5) rows
    [x, y, z, gamma, t] (t after t_start, increasing in (0, duration)): quintic Hermite segments between the
    knots start, via..., end (reached at t_start + duration) with zero acceleration at every knot, zero
    velocity at start and end, velocity (q[k+1] - q[k-1]) / (t[k+1] - t[k-1]) at a via point. ``"circle"``:
    a circle through the start point in the plane normal to ``circle_axis`` (default vertical axis: a
    horizontal circle) about the axis through ``circle_center`` ((x, y) or (x, y, z) [m]), angle 2 pi
    ``circle_turns`` s(u) from the start point (s the quintic of :func:`quintic_reference`), plus
    (z_end - z_start) s(u) along z; gamma from start to end with s(u) (end4's x, y are not used).

    Returns:
        (pos, vel, acc), each (4,) for a scalar t or (n, 4) for an array t.
    """
    if path == "quintic":
        return quintic_reference(t, start4, end4, t_start, duration)
    duration = _positive(duration, "duration")
    q0 = _vec(start4, 4, "start4")
    q1 = _vec(end4, 4, "end4")
    t_arr = np.asarray(t, dtype=float)
    scalar = t_arr.ndim == 0
    tt = np.atleast_1d(t_arr)
    pos, vel, acc = np.empty((tt.size, 4)), np.empty((tt.size, 4)), np.empty((tt.size, 4))
    if path == "circle":
        s, ds, dds = (a[:, 0] for a in quintic_reference(tt, np.zeros(4), np.ones(4), t_start, duration))
        centre, u_vec, v_vec, rad = circle_frame(q0[:3], circle_center, circle_axis)
        k = 2.0 * math.pi * float(circle_turns)
        th, dth, ddth = k * s, k * ds, k * dds
        ct, st = np.cos(th)[:, None], np.sin(th)[:, None]
        radial, tangent = ct * u_vec + st * v_vec, -st * u_vec + ct * v_vec
        pos[:, :3] = centre + rad * radial
        vel[:, :3] = rad * dth[:, None] * tangent
        acc[:, :3] = rad * (ddth[:, None] * tangent - (dth * dth)[:, None] * radial)
        dz = q1[2] - q0[2]
        pos[:, 2] += dz * s
        vel[:, 2] += dz * ds
        acc[:, 2] += dz * dds
        d = q1[3] - q0[3]
        pos[:, 3], vel[:, 3], acc[:, 3] = q0[3] + d * s, d * ds, d * dds
    elif path == "via":
        pts = np.zeros((0, 5)) if via is None else np.array(via, dtype=float).reshape(-1, 5)
        times = np.concatenate(([0.0], pts[:, 4], [duration])) + float(t_start)
        if np.any(np.diff(times) <= 0.0):
            raise ValueError("via-point times must increase strictly within (0, duration)")
        knots = np.vstack((q0, pts[:, :4], q1))
        vk = np.zeros_like(knots)
        vk[1:-1] = (knots[2:] - knots[:-2]) / (times[2:] - times[:-2])[:, None]
        seg = np.clip(np.searchsorted(times, tt, side="right") - 1, 0, len(times) - 2)
        T = (times[seg + 1] - times[seg])[:, None]
        u = np.clip((tt - times[seg]) / T[:, 0], 0.0, 1.0)[:, None]
        u2, u3 = u * u, u * u * u
        h2 = u3 * (10.0 + u * (-15.0 + 6.0 * u))
        dh2 = u2 * (30.0 + u * (-60.0 + 30.0 * u))
        ddh2 = u * (60.0 + u * (-180.0 + 120.0 * u))
        h1 = u + u3 * (-6.0 + u * (8.0 - 3.0 * u))
        dh1 = 1.0 + u2 * (-18.0 + u * (32.0 - 15.0 * u))
        ddh1 = u * (-36.0 + u * (96.0 - 60.0 * u))
        h3 = u3 * (-4.0 + u * (7.0 - 3.0 * u))
        dh3 = u2 * (-12.0 + u * (28.0 - 15.0 * u))
        ddh3 = u * (-24.0 + u * (84.0 - 60.0 * u))
        p0, p1, v0, v1 = knots[seg], knots[seg + 1], vk[seg], vk[seg + 1]
        d = p1 - p0
        pos[:] = p0 + d * h2 + T * (v0 * h1 + v1 * h3)
        vel[:] = d * dh2 / T + v0 * dh1 + v1 * dh3
        acc[:] = d * ddh2 / (T * T) + (v0 * ddh1 + v1 * ddh3) / T
        before, after = tt <= times[0], tt >= times[-1]
        pos[before], pos[after] = q0, q1
        vel[before | after] = 0.0
        acc[before | after] = 0.0
    else:
        raise ValueError(f"unknown path kind {path!r}; valid: quintic, via, circle")
    if scalar:
        return pos[0], vel[0], acc[0]
    return pos, vel, acc


def circle_frame(
    start: Sequence[float], center: Sequence[float], axis: Sequence[float] = (0.0, 0.0, 1.0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The frame of the circle path: (centre (3,) in the start point's plane, u (3,) unit vector centre ->
    start, v = n x u (3,), radius [m]); ``center`` is (x, y) (z taken from ``start``) or (x, y, z) on the
    circle's axis, ``axis`` its direction n. Raises ValueError for a zero axis or radius."""
    p = np.asarray(start, dtype=float)[:3]
    c = np.asarray(center, dtype=float)
    c = np.array([c[0], c[1], p[2]]) if c.size == 2 else c[:3].copy()
    n = np.asarray(axis, dtype=float)
    if not np.linalg.norm(n) > 0.0:
        raise ValueError("circle_axis must not be zero")
    n = n / np.linalg.norm(n)
    d = p - c
    c = c + (d @ n) * n
    d = p - c
    rad = float(np.linalg.norm(d))
    if not rad > 1e-12:
        raise ValueError("the circle has radius 0: the start point lies on its axis")
    u = d / rad
    return c, u, np.cross(n, u), rad


def shaped_reference(
    t: ArrayLike,
    start4: ArrayLike,
    end4: ArrayLike,
    t_start: float,
    duration: float,
    impulses: tuple[ArrayLike, ArrayLike],
    **path_kwargs: object,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An input-shaped reference: sum_j A_j q(t - t_j) and its exact first two derivatives.

    q is :func:`path_reference` (``path_kwargs`` select the path kind; default the quintic of
    :func:`quintic_reference`), (A_j, t_j [s]) the ``impulses`` of :func:`shaper_impulses`. With amplitudes
    summing to 1 the shaped path starts and ends where q does, the end delayed by the last t_j.

    Returns:
        (pos, vel, acc), each (4,) for a scalar t or (n, 4) for an array t.
    """
    amp, delay = (np.asarray(a, dtype=float).ravel() for a in impulses)
    if amp.shape != delay.shape or amp.size == 0:
        raise ValueError("impulses must be two equal-length, non-empty sequences (amplitudes, delays)")
    t_arr = np.asarray(t, dtype=float)
    pos = vel = acc = None
    for a, d in zip(amp.tolist(), delay.tolist(), strict=True):
        p, v, c = path_reference(t_arr - d, start4, end4, t_start, duration, **path_kwargs)  # type: ignore[arg-type]
        pos, vel, acc = (a * p, a * v, a * c) if pos is None else (pos + a * p, vel + a * v, acc + a * c)
    assert pos is not None and vel is not None and acc is not None
    return pos, vel, acc


# --------------------------------------------------------------------------------------------------------------
# Controller
# --------------------------------------------------------------------------------------------------------------


def gains_from_poles(poles: ArrayLike = DEFAULT_POLES) -> tuple[np.ndarray, np.ndarray]:
    """Gains (kp, kd), each (4,), placing the two poles p1, p2 of every output's error dynamics.

    e'' + kd e' + kp e = 0 has the characteristic polynomial (s - p1)(s - p2): kp = p1 p2 [1/s^2],
    kd = -(p1 + p2) [1/s]. ``poles`` is (4, 2), one row per output (x, y, z, gamma), or anything that
    broadcasts to it (a pair for all outputs, or one value for a double pole everywhere). Each pair must be
    real or complex conjugate, so that the gains are real.
    """
    p = np.broadcast_to(np.asarray(poles, dtype=complex), (4, 2))
    if not np.all(np.isfinite(p)):
        raise ValueError("poles must be finite")
    kp = p[:, 0] * p[:, 1]
    kd = -(p[:, 0] + p[:, 1])
    scale = np.maximum(1.0, np.abs(p).max(axis=1))
    if np.any(np.abs(kp.imag) > 1e-12 * scale**2) or np.any(np.abs(kd.imag) > 1e-12 * scale):
        raise ValueError(f"each pair of poles must be real or complex conjugate, got {p.tolist()}")
    return np.ascontiguousarray(kp.real), np.ascontiguousarray(kd.real)


def _solve_tensions(
    A: np.ndarray, b: np.ndarray, tension_min: float, tension_max: float, max_condition_number: float
) -> tuple[np.ndarray, float, bool, bool]:
    """tau = A^-1 b clipped to [tension_min, tension_max]; the truncated pseudo-inverse if A is near-singular.

    Returns (tau (4,), 2-norm condition number capped at CONDITION_NUMBER_CAP, saturated, singular).
    """
    try:
        sv = np.linalg.svd(A, compute_uv=False)
    except np.linalg.LinAlgError as exc:  # non-finite A
        raise ValueError(f"the decoupling matrix is not finite: {A.tolist()}") from exc
    smax, smin = float(sv[0]), float(sv[-1])
    cond = smax / smin if smin > 0.0 else math.inf
    if not cond < CONDITION_NUMBER_CAP:  # also NaN
        cond = CONDITION_NUMBER_CAP
    singular = not cond <= max_condition_number
    tau = None
    if not singular:
        try:
            tau = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            singular = True
    if singular:
        U, sv, Vt = np.linalg.svd(A)
        keep = (sv > 0.0) & (sv >= sv[0] / max_condition_number)
        tau = Vt[keep].T @ ((U[:, keep].T @ b) / sv[keep])
    assert tau is not None
    saturated = singular or bool(np.any(tau < tension_min) or np.any(tau > tension_max))
    return np.clip(tau, tension_min, tension_max), cond, saturated, singular


def control_law(
    geom: Geometry,
    X: ArrayLike,
    Xd: ArrayLike,
    pos: ArrayLike,
    vel: ArrayLike,
    acc: ArrayLike,
    poles: ArrayLike = DEFAULT_POLES,
    tension_min: float = 1.0,
    tension_max: float = 500.0,
    max_condition_number: float = 1e6,
) -> tuple[np.ndarray, float, bool, bool]:
    """Input-output feedback-linearizing control law (paper eqs. 14, 17-19).

    v_k = acc_k + kd_k (vel_k - yd_k) + kp_k (pos_k - y_k) for the outputs y = (x, y, z, gamma), gains from
    :func:`gains_from_poles`; tau = A^-1 (v - f) with (A, f) = ``decoupling(geom, X, Xd)``; then clipped to
    [tension_min, tension_max]. If A is near-singular (2-norm condition number > max_condition_number, or the
    solve fails) the truncated pseudo-inverse is used instead (singular values below
    sigma_max / max_condition_number dropped) and the command is flagged singular and saturated.

    Args:
        geom: the controller's model of the robot (may differ from the plant's).
        X, Xd: (6,) measured pose [m, rad] and its rate [m/s, rad/s].
        pos, vel, acc: (4,) reference (x, y, z, gamma) and its first two derivatives.
        poles: (4, 2) closed-loop poles per output [1/s] (see :func:`gains_from_poles`).
        tension_min, tension_max: tension limits [N].
        max_condition_number: largest condition number of A solved directly.

    Returns:
        (tau (4,) [N], condition number of A (capped at 1e16), saturated, singular).
    """
    kp, kd = gains_from_poles(poles)
    X = _vec(X, 6, "X")
    Xd = _vec(Xd, 6, "Xd")
    pos, vel, acc = _vec(pos, 4, "pos"), _vec(vel, 4, "vel"), _vec(acc, 4, "acc")
    _check_limits(tension_min, tension_max, max_condition_number)
    A, f = decoupling(geom, X, Xd)
    y, yd = X[list(_OUT)], Xd[list(_OUT)]
    v = acc + kd * (vel - yd) + kp * (pos - y)
    return _solve_tensions(A, v - f, float(tension_min), float(tension_max), float(max_condition_number))


# --------------------------------------------------------------------------------------------------------------
# Fused pure-Python kernels (the hot loops)
# --------------------------------------------------------------------------------------------------------------

_Rhs = Callable[[Sequence[float], Sequence[float]], tuple[float, ...]]
_Dec = Callable[[Sequence[float]], tuple[list[list[float]], list[float]]]


def _geometry_constants(geom: Geometry) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...], tuple[float, ...]]:
    cables = tuple(tuple(float(v) for v in (*a, *b)) for a, b in zip(geom.anchors, geom.attach, strict=True))
    inertia = tuple(float(v) for v in geom.inertia.ravel())
    inv = tuple(float(v) for v in np.linalg.inv(geom.inertia).ravel())
    return cables, inertia, inv


def _make_plant_rhs(geom: Geometry) -> _Rhs:
    """rhs(s, tau) -> ds/dt (12-tuple) of M Xdd + N = J^T tau, tau used as given (the caller clamps).

    Same equations as :func:`cdpr_cosim.model.dynamics.state_derivative`, written as Euler's equations in
    the body frame: I_b wb' = R^T m - wb x I_b wb, omega' = R wb', E thetadd = omega' - Edot thetad.
    """
    cables, (i00, i01, i02, i10, i11, i12, i20, i21, i22), inv = _geometry_constants(geom)
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = inv
    m, g = geom.mass, geom.g
    sin, cos, sqrt = math.sin, math.cos, math.sqrt

    def rhs(s: Sequence[float], tau: Sequence[float]) -> tuple[float, ...]:
        x, y, z, a, b, c, xd, yd, zd, ad, bd, cd = s
        sa, ca, sb, cb, sc, cc = sin(a), cos(a), sin(b), cos(b), sin(c), cos(c)
        r00, r01, r02 = cb * cc, cc * sa * sb - ca * sc, ca * cc * sb + sa * sc
        r10, r11, r12 = cb * sc, ca * cc + sa * sb * sc, -cc * sa + ca * sb * sc
        r20, r21, r22 = -sb, cb * sa, ca * cb
        fx = fy = fz = mx = my = mz = 0.0
        for (px, py, pz, bx, by, bz), t in zip(cables, tau, strict=True):
            rx = r00 * bx + r01 * by + r02 * bz
            ry = r10 * bx + r11 * by + r12 * bz
            rz = r20 * bx + r21 * by + r22 * bz
            dx, dy, dz = px - x - rx, py - y - ry, pz - z - rz
            L = sqrt(dx * dx + dy * dy + dz * dz)
            if L <= _MIN_CABLE_LENGTH:
                raise ValueError("a cable has zero length: its direction, and the wrench matrix, are undefined")
            k = t / L
            ux, uy, uz = dx * k, dy * k, dz * k
            fx += ux
            fy += uy
            fz += uz
            mx += ry * uz - rz * uy
            my += rz * ux - rx * uz
            mz += rx * uy - ry * ux
        # angular velocity, base frame (omega = E thetad) and body frame (R^T omega)
        w0, w1, w2 = cb * cc * ad - sc * bd, cb * sc * ad + cc * bd, cd - sb * ad
        wb0 = r00 * w0 + r10 * w1 + r20 * w2
        wb1 = r01 * w0 + r11 * w1 + r21 * w2
        wb2 = r02 * w0 + r12 * w1 + r22 * w2
        h0 = i00 * wb0 + i01 * wb1 + i02 * wb2
        h1 = i10 * wb0 + i11 * wb1 + i12 * wb2
        h2 = i20 * wb0 + i21 * wb1 + i22 * wb2
        q0 = r00 * mx + r10 * my + r20 * mz - (wb1 * h2 - wb2 * h1)
        q1 = r01 * mx + r11 * my + r21 * mz - (wb2 * h0 - wb0 * h2)
        q2 = r02 * mx + r12 * my + r22 * mz - (wb0 * h1 - wb1 * h0)
        p0 = j00 * q0 + j01 * q1 + j02 * q2
        p1 = j10 * q0 + j11 * q1 + j12 * q2
        p2 = j20 * q0 + j21 * q1 + j22 * q2
        # E thetadd = omega' - Edot thetad
        e0 = r00 * p0 + r01 * p1 + r02 * p2 - ((-sb * bd * cc - cb * sc * cd) * ad - cc * cd * bd)
        e1 = r10 * p0 + r11 * p1 + r12 * p2 - ((-sb * bd * sc + cb * cc * cd) * ad - sc * cd * bd)
        e2 = r20 * p0 + r21 * p1 + r22 * p2 + cb * bd * ad
        add = (cc * e0 + sc * e1) / cb
        return (xd, yd, zd, ad, bd, cd, fx / m, fy / m, fz / m - g, add, cc * e1 - sc * e0, e2 + sb * add)

    return rhs


def _make_decoupling(geom: Geometry) -> _Dec:
    """dec(s) -> (A as 4 rows of 4 floats, f as 4 floats): y'' = f + A tau for y = (x, y, z, gamma).

    Same as :func:`cdpr_cosim.model.dynamics.decoupling`. The gamma row of M_rot^-1 = E^-1 I_P^-1 is
    e_g^T I_P^-1 with e_g = (sb cc / cb, sb sc / cb, 1) the gamma row of E^-1.
    """
    cables, (i00, i01, i02, i10, i11, i12, i20, i21, i22), inv = _geometry_constants(geom)
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = inv
    m, g = geom.mass, geom.g
    sin, cos, sqrt = math.sin, math.cos, math.sqrt

    def dec(s: Sequence[float]) -> tuple[list[list[float]], list[float]]:
        x, y, z, a, b, c, xd, yd, zd, ad, bd, cd = s
        sa, ca, sb, cb, sc, cc = sin(a), cos(a), sin(b), cos(b), sin(c), cos(c)
        r00, r01, r02 = cb * cc, cc * sa * sb - ca * sc, ca * cc * sb + sa * sc
        r10, r11, r12 = cb * sc, ca * cc + sa * sb * sc, -cc * sa + ca * sb * sc
        r20, r21, r22 = -sb, cb * sa, ca * cb
        # k = I_P^-1 e_g = R I_b^-1 R^T e_g (body frame: kb = I_b^-1 R^T e_g)
        g0, g1 = sb * cc / cb, sb * sc / cb
        eb0 = r00 * g0 + r10 * g1 + r20
        eb1 = r01 * g0 + r11 * g1 + r21
        eb2 = r02 * g0 + r12 * g1 + r22
        kb0 = j00 * eb0 + j01 * eb1 + j02 * eb2
        kb1 = j10 * eb0 + j11 * eb1 + j12 * eb2
        kb2 = j20 * eb0 + j21 * eb1 + j22 * eb2
        k0 = r00 * kb0 + r01 * kb1 + r02 * kb2
        k1 = r10 * kb0 + r11 * kb1 + r12 * kb2
        k2 = r20 * kb0 + r21 * kb1 + r22 * kb2
        row_x, row_y, row_z, row_g = [], [], [], []
        for px, py, pz, bx, by, bz in cables:
            rx = r00 * bx + r01 * by + r02 * bz
            ry = r10 * bx + r11 * by + r12 * bz
            rz = r20 * bx + r21 * by + r22 * bz
            dx, dy, dz = px - x - rx, py - y - ry, pz - z - rz
            L = sqrt(dx * dx + dy * dy + dz * dz)
            if L <= _MIN_CABLE_LENGTH:
                raise ValueError("a cable has zero length: its direction, and the wrench matrix, are undefined")
            ux, uy, uz = dx / L, dy / L, dz / L
            row_x.append(ux / m)
            row_y.append(uy / m)
            row_z.append(uz / m)
            row_g.append(k0 * (ry * uz - rz * uy) + k1 * (rz * ux - rx * uz) + k2 * (rx * uy - ry * ux))
        # f_gamma = -e_g . (Edot thetad + I_P^-1 (omega x I_P omega)); the last term is kb . (wb x I_b wb)
        w0, w1, w2 = cb * cc * ad - sc * bd, cb * sc * ad + cc * bd, cd - sb * ad
        wb0 = r00 * w0 + r10 * w1 + r20 * w2
        wb1 = r01 * w0 + r11 * w1 + r21 * w2
        wb2 = r02 * w0 + r12 * w1 + r22 * w2
        h0 = i00 * wb0 + i01 * wb1 + i02 * wb2
        h1 = i10 * wb0 + i11 * wb1 + i12 * wb2
        h2 = i20 * wb0 + i21 * wb1 + i22 * wb2
        edt0 = (-sb * bd * cc - cb * sc * cd) * ad - cc * cd * bd
        edt1 = (-sb * bd * sc + cb * cc * cd) * ad - sc * cd * bd
        edt2 = -cb * bd * ad
        f_g = -(
            g0 * edt0
            + g1 * edt1
            + edt2
            + kb0 * (wb1 * h2 - wb2 * h1)
            + kb1 * (wb2 * h0 - wb0 * h2)
            + kb2 * (wb0 * h1 - wb1 * h0)
        )
        return [row_x, row_y, row_z, row_g], [0.0, 0.0, -g, f_g]

    return dec


def _rk4(rhs: _Rhs, s: list[float], tau: Sequence[float], h: float) -> list[float]:
    """One classic RK4 step of length h with tau held constant (same update as the model's rk4_step)."""
    h2 = 0.5 * h
    k1 = rhs(s, tau)
    k2 = rhs([a + h2 * b for a, b in zip(s, k1, strict=True)], tau)
    k3 = rhs([a + h2 * b for a, b in zip(s, k2, strict=True)], tau)
    k4 = rhs([a + h * b for a, b in zip(s, k3, strict=True)], tau)
    h6 = h / 6.0
    return [a + h6 * (p + 2.0 * (q + r) + w) for a, p, q, r, w in zip(s, k1, k2, k3, k4, strict=True)]


class _Controller:
    """The control law on Python floats, with the decoupling of the controller's geometry."""

    def __init__(
        self,
        geom: Geometry,
        poles: ArrayLike,
        tension_min: float,
        tension_max: float,
        max_condition_number: float,
    ) -> None:
        _check_limits(tension_min, tension_max, max_condition_number)
        kp, kd = gains_from_poles(poles)
        self.kp, self.kd = kp.tolist(), kd.tolist()
        self.tmin, self.tmax, self.maxcond = float(tension_min), float(tension_max), float(max_condition_number)
        self.dec = _make_decoupling(geom)

    def __call__(
        self, s: Sequence[float], pos: Sequence[float], vel: Sequence[float], acc: Sequence[float]
    ) -> tuple[np.ndarray, float, bool, bool]:
        A, f = self.dec(s)
        kp, kd = self.kp, self.kd
        b = [acc[i] + kd[i] * (vel[i] - s[6 + j]) + kp[i] * (pos[i] - s[j]) - f[i] for i, j in enumerate(_OUT)]
        return _solve_tensions(np.array(A), np.array(b), self.tmin, self.tmax, self.maxcond)


# --------------------------------------------------------------------------------------------------------------
# Simulations
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """Result of :func:`simulate_sampled` or :func:`simulate_continuous` on the grid t_k = k H, k = 0..n.

    Attributes:
        time: (n+1,) t_k [s].
        state: (n+1, 12) plant state [X, Xd] at t_k [m, rad, m/s, rad/s].
        reference_pos, reference_vel, reference_acc: (n+1, 4) reference (x, y, z, gamma) and its
            derivatives at t_k.
        tension_cmd: (n+1, 4) controller command computed at t_k from state[k] and the reference at t_k
            (after saturation) [N]; the last row is computed at t_n.
        tension_applied: (n, 4) tension given to the plant over [t_k, t_k+1) [N]: the (possibly delayed)
            command plus noise, before the plant clamps negative values to 0. In continuous mode the applied
            tension varies inside the interval; this row is its value at t_k.
        condition_number: (n+1,) 2-norm condition number of the decoupling matrix at t_k (capped at 1e16).
        saturated: (n+1,) the command at t_k was clipped (or computed with the pseudo-inverse).
        singular: (n+1,) the decoupling matrix at t_k was near-singular (pseudo-inverse used).
        mode: ``"sampled"`` or ``"continuous"``.
        step: the exchange step H (sampled) or the output step (continuous) [s].
    """

    time: np.ndarray
    state: np.ndarray
    reference_pos: np.ndarray
    reference_vel: np.ndarray
    reference_acc: np.ndarray
    tension_cmd: np.ndarray
    tension_applied: np.ndarray
    condition_number: np.ndarray
    saturated: np.ndarray
    singular: np.ndarray
    mode: str
    step: float

    @property
    def output(self) -> np.ndarray:
        """(n+1, 4) the controlled outputs y = (x, y, z, gamma) [m, rad]."""
        return self.state[:, list(_OUT)]

    @property
    def tracking_error(self) -> np.ndarray:
        """(n+1, 4) e = y_des - y [m, rad]."""
        return self.reference_pos - self.output


def initial_equilibrium_state(geom: Geometry, start4: ArrayLike = DEFAULT_START) -> np.ndarray:
    """(12,) the static equilibrium at start4 = (x, y, z, gamma) with zero rates (alpha, beta from
    :func:`~cdpr_cosim.model.equilibrium.require_equilibrium`, which raises if it is infeasible)."""
    q = _vec(start4, 4, "start4")
    eq = require_equilibrium(geom, float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    return np.concatenate((eq.pose, np.zeros(6)))


def simulate_sampled(
    geom: Geometry | None = None,
    *,
    start: ArrayLike = DEFAULT_START,
    end: ArrayLike = DEFAULT_END,
    t_start: float = 0.0,
    duration: float = 10.0,
    stop_time: float = 20.0,
    exchange_step: float = 1e-3,
    integrator_step: float = 1e-3,
    poles: ArrayLike = DEFAULT_POLES,
    tension_min: float = 1.0,
    tension_max: float = 500.0,
    max_condition_number: float = 1e6,
    controller_geometry: Geometry | None = None,
    delay_steps: int = 0,
    tension_noise: ArrayLike | None = None,
    initial_state: ArrayLike | None = None,
    reference: ReferenceFunction | None = None,
    law: str = "paper",
    law_settings: SwayDampingSettings | None = None,
) -> ClosedLoopResult:
    """The sampled closed loop, as a co-simulation with exchange step H = ``exchange_step`` runs it.

    At t_k = k H (k = 0..n, n = stop_time / H, which must be an integer) the controller (:func:`control_law`
    with ``controller_geometry``) is evaluated from the plant state at t_k and the quintic reference
    (:func:`quintic_reference`) at t_k. Over [t_k, t_k+1) the plant receives the command computed at
    t_(k - delay_steps) (at t_0 while k < delay_steps; delay_steps = 1 is the Jacobi co-simulation's
    one-step delay) plus ``tension_noise[k]``, held constant; it clamps negative tensions to 0 and is
    integrated with classic RK4 in ceil(H / integrator_step) equal substeps (as the plant FMU does).

    Args:
        geom: the plant's geometry (default: ``preset()``).
        start, end: (4,) start and end (x, y, z, gamma) of the move [m, rad].
        t_start, duration: start time and duration of the move [s].
        stop_time: end of the simulation [s], an integer multiple of exchange_step.
        exchange_step: H [s]. integrator_step: the plant's largest RK4 step [s].
        poles, tension_min, tension_max, max_condition_number: controller settings (:func:`control_law`).
        controller_geometry: the controller's model (default: the plant's ``geom``).
        delay_steps: 0 or more exchange steps of command delay.
        tension_noise: optional (n, 4) [N] added to the applied tension over each interval.
        initial_state: optional (12,) initial [X, Xd]; default the static equilibrium at ``start`` (plant
            geometry) with zero rates.
        reference: optional function t -> (pos, vel, acc) (t an (n,) array, results (n, 4)) replacing the
            quintic, e.g. a :func:`shaped_reference` or :func:`path_reference` with its arguments bound.
        law: ``"paper"`` (:func:`control_law`) or ``"sway-damping"``
            (:class:`~cdpr_cosim.model.sway_damping.SwayDampingLaw` with ``law_settings``, default
            :class:`~cdpr_cosim.model.sway_damping.SwayDampingSettings`; ``poles`` and
            ``max_condition_number`` are not used by it): the controller FMU's ``law`` 0 or 1.

    Returns:
        :class:`ClosedLoopResult` with ``mode = "sampled"``.

    Raises:
        ValueError: bad arguments; EquilibriumError: no feasible equilibrium at the start;
        ClosedLoopError: the state becomes non-finite or undefined.
    """
    H = _positive(exchange_step, "exchange_step")
    hi = _positive(integrator_step, "integrator_step")
    n = _n_steps(stop_time, H)
    delay = int(delay_steps)
    if delay != delay_steps or delay < 0:
        raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps}")
    noise = _noise(tension_noise, n)
    substeps = max(1, math.ceil(H / hi * (1.0 - 1e-12)))  # the plant FMU's rule
    dt = H / substeps
    s0, ctrl, rhs = _setup_loop(
        geom, controller_geometry, start, initial_state, poles, tension_min, tension_max, max_condition_number
    )
    if law != "paper":
        ctrl = _sway_law(law, geom, controller_geometry, law_settings, tension_min, tension_max)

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
                s = _rk4(rhs, s, u, dt)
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
    duration: float = 10.0,
    stop_time: float = 20.0,
    output_step: float = 1e-3,
    poles: ArrayLike = DEFAULT_POLES,
    tension_min: float = 1.0,
    tension_max: float = 500.0,
    max_condition_number: float = 1e6,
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
        :class:`ClosedLoopResult` with ``mode = "continuous"``.
    """
    H = _positive(output_step, "output_step")
    n = _n_steps(stop_time, H)
    noise = _noise(tension_noise, n)
    duration = _positive(duration, "duration")
    t_start = float(t_start)
    s0, ctrl, rhs = _setup_loop(
        geom, controller_geometry, start, initial_state, poles, tension_min, tension_max, max_condition_number
    )
    q0 = _vec(start, 4, "start")
    dq = (_vec(end, 4, "end") - q0).tolist()
    q0l = q0.tolist()
    time = np.arange(n + 1) * H
    t_end = float(time[-1])

    def fun_for(w: Sequence[float] | None) -> Callable[[float, np.ndarray], np.ndarray]:
        def fun(t: float, y: np.ndarray) -> np.ndarray:
            s = y.tolist()
            if reference is None:
                pos, vel, acc = _quintic_scalar(t, q0l, dq, t_start, duration)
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
) -> tuple[np.ndarray, _Controller, _Rhs]:
    """The initial state, the controller and the plant right-hand side of a closed-loop simulation.

    ``geom`` defaults to ``preset()`` and ``controller_geometry`` to ``geom``. The initial state (12,) is
    ``initial_state`` or, when it is None, the static equilibrium at ``start`` (plant geometry) with zero rates.

    Raises:
        ValueError: a bad initial state or controller setting; EquilibriumError: no feasible equilibrium.
    """
    geom = preset() if geom is None else geom
    ctrl_geom = geom if controller_geometry is None else controller_geometry
    s0 = initial_equilibrium_state(geom, start) if initial_state is None else _vec(initial_state, 12, "initial_state")
    ctrl = _Controller(ctrl_geom, poles, tension_min, tension_max, max_condition_number)
    return s0, ctrl, _make_plant_rhs(geom)


def _sway_law(law: str, geom: Geometry | None, controller_geometry: Geometry | None,
              settings: SwayDampingSettings | None, tension_min: float, tension_max: float) -> SwayDampingLaw:
    """The sway-damping law object for a sampled loop (``law`` must be one of the controller's laws)."""
    if law not in LAWS:
        raise ValueError(f"unknown control law {law!r}; valid: {', '.join(LAWS)}")
    geom = preset() if geom is None else geom
    return SwayDampingLaw(geom if controller_geometry is None else controller_geometry, settings, tension_min,
                          tension_max)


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


# --------------------------------------------------------------------------------------------------------------
# Argument checks
# --------------------------------------------------------------------------------------------------------------


def _vec(a: ArrayLike, n: int, what: str) -> np.ndarray:
    arr = np.array(a, dtype=float, copy=True)
    if arr.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    return arr


def _positive(value: float, what: str) -> float:
    v = float(value)
    if not (v > 0.0 and math.isfinite(v)):
        raise ValueError(f"{what} must be finite and > 0, got {value}")
    return v


def _n_steps(stop_time: float, step: float) -> int:
    stop = float(stop_time)
    if not (stop > 0.0 and math.isfinite(stop)):
        raise ValueError(f"stop_time must be finite and > 0, got {stop_time}")
    n = round(stop / step)
    if n < 1 or abs(n * step - stop) > 1e-9 * step * max(1.0, n):
        raise ValueError(f"stop_time = {stop_time} s must be an integer multiple of the step {step} s")
    return n


def _check_limits(tension_min: float, tension_max: float, max_condition_number: float) -> None:
    lo, hi, mc = float(tension_min), float(tension_max), float(max_condition_number)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"need finite tension_min <= tension_max, got {tension_min}, {tension_max}")
    if not mc >= 1.0:
        raise ValueError(f"max_condition_number must be >= 1, got {max_condition_number}")


def _noise(tension_noise: ArrayLike | None, n: int) -> np.ndarray | None:
    if tension_noise is None:
        return None
    w = np.array(tension_noise, dtype=float, copy=True)
    if w.shape != (n, 4):
        raise ValueError(f"tension_noise must have shape ({n}, 4) (one row per exchange interval), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("tension_noise must be finite")
    return w
