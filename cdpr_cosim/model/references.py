"""Reference trajectories of the outputs y = (x, y, z, gamma) and the input shapers applied to them.

The NumPy counterpart of the trajectory FMU: the quintic rest-to-rest move of the paper
(:func:`quintic_reference`, and :func:`quintic_reference_at` on Python floats for one time), the FMU's other
path kinds (:func:`path_reference`: via points, circle; :func:`circle_frame`), the ZV/ZVD/ZVDD input shapers
(:func:`shaper_impulses`) and the shaped reference sum_j A_j q(t - t_j) (:func:`shaped_reference`).

Conventions: a reference is a function t -> (pos, vel, acc) (:data:`ReferenceFunction`) of the 4-vector
q = (x, y, z, gamma) [m, m, m, rad] and its first two time derivatives [m/s, rad/s; m/s^2, rad/s^2]. A scalar
t [s] gives three (4,) arrays, an (n,) array of times three (n, 4) arrays. Every path is at rest (zero
velocity and acceleration) before t_start and after t_start + duration (plus the last shaper delay).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from .validation import finite_vector, positive_float

__all__ = [
    "DEFAULT_DURATION",
    "DEFAULT_END",
    "DEFAULT_START",
    "ReferenceFunction",
    "circle_frame",
    "path_reference",
    "quintic_reference",
    "quintic_reference_at",
    "shaped_reference",
    "shaper_impulses",
]

#: Paper scenario: start (x, y, z, gamma) [m, m, m, rad].
DEFAULT_START = (1.0, 1.0, 1.0, 0.0)
#: Paper scenario: end (x, y, z, gamma) [m, m, m, rad].
DEFAULT_END = (2.0, 2.0, 1.5, 0.0)
#: Paper scenario: duration of the move [s].
DEFAULT_DURATION = 10.0

#: A reference t -> (pos, vel, acc) of the outputs (x, y, z, gamma), as :func:`quintic_reference` returns.
ReferenceFunction = Callable[[ArrayLike], tuple[np.ndarray, np.ndarray, np.ndarray]]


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
    q0 = finite_vector(start4, 4, "start4")
    dq = finite_vector(end4, 4, "end4") - q0
    t_arr = np.asarray(t, dtype=float)
    if t_arr.ndim > 1:
        raise ValueError(f"t must be a scalar or a 1-d array, got shape {t_arr.shape}")
    u = np.clip((t_arr - float(t_start)) / duration, 0.0, 1.0)[..., None]
    s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
    ds = u * u * (30.0 + u * (-60.0 + 30.0 * u)) / duration
    dds = u * (60.0 + u * (-180.0 + 120.0 * u)) / (duration * duration)
    return q0 + dq * s, dq * ds, dq * dds


def quintic_reference_at(
    t: float, q0: Sequence[float], dq: Sequence[float], t_start: float, duration: float
) -> tuple[list[float], list[float], list[float]]:
    """:func:`quintic_reference` at one time t [s], on Python floats (for an ODE right-hand side).

    ``q0`` is the start (x, y, z, gamma) and ``dq`` = end - start (4 floats each, not checked); ``duration``
    must be > 0. Returns (pos, vel, acc) as three lists of 4 floats.
    """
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
    duration = positive_float(duration, "duration")
    q0 = finite_vector(start4, 4, "start4")
    q1 = finite_vector(end4, 4, "end4")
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
