"""The platform on elastic cables: NumPy reference of the FMU ``cdpr_plant_elastic`` (fmus/plant_elastic,
docs/elastic_cables.md).

Straight, massless, unilateral Kelvin-Voigt cables whose rest lengths l0 come from winches. With the chord
length L_i = |a_i - (p + R b_i)| [m] and its rate dL_i/dt [m/s], cable i pulls

    tau_i = max(0, (EA_i (L_i - l0_i) + D_i (dL_i/dt - dl0_i/dt)) / l0_i)   [N],  0 when L_i <= l0_i (slack),

along the rigid model's unit vector u_i (from the attachment point towards the anchor), so that the platform
obeys the rigid model's M Xdd + N = J^T tau (:mod:`cdpr_cosim.model.dynamics`, used here, not copied).
dL_i/dt = -(J^T column i) . [v ; omega] = -u_i . (v + omega x R b_i), omega = E(theta) theta_dot.

Shapes: pose ``X`` (6,), its rate ``Xd`` (6,), ``state = [X, Xd]`` (12,); per-cable arrays (n,). Over one
communication step the rest lengths are extrapolated linearly, l0(t) = l0 + l0dot (t - t_k), inside the step,
and a step is split into equal RK4 substeps no longer than the integrator step, as the FMU does (same order of
operations, so that the two agree to rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .dynamics import euler_rate_matrix, forward_dynamics, kinetic_energy, potential_energy, rotation, wrench_matrix
from .geometry import Geometry

__all__ = ["Cables", "cable_length_rates", "elastic_energy", "equilibrium_rest_lengths", "rk4_step", "simulate",
           "state_rate", "substeps", "tensions", "total_energy"]


@dataclass(frozen=True)
class Cables:
    """The cables' axial stiffness ``EA`` (n,) [N] and damping ``D`` (n,) [N s]."""

    EA: np.ndarray
    D: np.ndarray

    @staticmethod
    def uniform(n: int, EA: float, D: float) -> Cables:
        """n equal cables of stiffness EA [N] and damping D [N s]."""
        return Cables(np.full(n, float(EA)), np.full(n, float(D)))


def cable_length_rates(geom: Geometry, X: ArrayLike, Xd: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Chord lengths L (n,) [m] and their rates dL/dt (n,) [m/s] of the pose X (6,) moving at Xd (6,)."""
    X = np.asarray(X, dtype=float)
    Xd = np.asarray(Xd, dtype=float)
    JT = wrench_matrix(geom, X)
    twist = np.concatenate((Xd[:3], euler_rate_matrix(X[3:]) @ Xd[3:]))  # [v ; omega]
    d = geom.anchors - X[:3] - geom.attach @ rotation(X[3:]).T
    return np.sqrt(np.einsum("ij,ij->i", d, d)), -(twist @ JT)


def tensions(cables: Cables, L: ArrayLike, Ld: ArrayLike, l0: ArrayLike, l0d: ArrayLike) -> np.ndarray:
    """The Kelvin-Voigt tensions (n,) [N] from the chords L [m], their rates Ld [m/s], the rest lengths l0 (> 0)
    [m] and their rates l0d [m/s]; 0 for a slack cable (L <= l0) or a negative damped expression."""
    L, Ld, l0, l0d = (np.asarray(a, dtype=float) for a in (L, Ld, l0, l0d))
    T = (cables.EA * (L - l0) + cables.D * (Ld - l0d)) / l0
    return np.where((L > l0) & (T > 0.0), T, 0.0)


def state_rate(geom: Geometry, cables: Cables, state: ArrayLike, l0: ArrayLike, l0d: ArrayLike) -> np.ndarray:
    """ds/dt = [Xd, Xdd] (12,) of state (12,) under the rest lengths l0 (n,) [m] and their rates l0d (n,) [m/s]."""
    s = np.asarray(state, dtype=float)
    L, Ld = cable_length_rates(geom, s[:6], s[6:])
    out = np.empty(12)
    out[:6] = s[6:]
    out[6:] = forward_dynamics(geom, s[:6], s[6:], tensions(cables, L, Ld, l0, l0d))
    return out


def rk4_step(geom: Geometry, cables: Cables, state: ArrayLike, l0: ArrayLike, l0d: ArrayLike, t0: float,
             dt: float) -> np.ndarray:
    """One RK4 step of length dt [s] from ``state`` at t0 [s] after the instant the rest lengths ``l0`` (n,) [m]
    refer to; the stages see l0 + l0d (t0 + c dt), c = 0, 1/2, 1/2, 1 (the FMU's order of operations)."""
    s = np.asarray(state, dtype=float)
    l0 = np.asarray(l0, dtype=float)
    l0d = np.asarray(l0d, dtype=float)
    k1 = state_rate(geom, cables, s, l0 + l0d * t0, l0d)
    k2 = state_rate(geom, cables, s + 0.5 * dt * k1, l0 + l0d * (t0 + 0.5 * dt), l0d)
    k3 = state_rate(geom, cables, s + 0.5 * dt * k2, l0 + l0d * (t0 + 0.5 * dt), l0d)
    k4 = state_rate(geom, cables, s + dt * k3, l0 + l0d * (t0 + dt), l0d)
    return s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def substeps(h: float, integrator_step: float) -> int:
    """The number of equal RK4 substeps of a communication step h [s] (none longer than integrator_step [s])."""
    return max(1, math.ceil(h / integrator_step * (1.0 - 1e-12)))


def simulate(geom: Geometry, cables: Cables, state0: ArrayLike, h: float, l0: ArrayLike, l0d: ArrayLike,
             integrator_step: float) -> np.ndarray:
    """The states (K, 12) after each of K communication steps of length h [s] from ``state0`` (12,), the rest
    lengths ``l0`` (K, n) [m] and rates ``l0d`` (K, n) [m/s] set at the start of each step."""
    l0 = np.atleast_2d(np.asarray(l0, dtype=float))
    l0d = np.atleast_2d(np.asarray(l0d, dtype=float))
    n = substeps(h, integrator_step)
    dt = h / n
    s = np.asarray(state0, dtype=float)
    out = np.empty((l0.shape[0], 12))
    for k in range(l0.shape[0]):
        for j in range(n):
            s = rk4_step(geom, cables, s, l0[k], l0d[k], 0.0 + j * dt, dt)
        out[k] = s
    return out


def elastic_energy(cables: Cables, L: ArrayLike, l0: ArrayLike) -> float:
    """The cables' strain energy sum over taut cables of EA (L - l0)^2 / (2 l0) [J] (the potential of the
    elastic part of the tension law)."""
    L, l0 = np.asarray(L, dtype=float), np.asarray(l0, dtype=float)
    stretch = np.maximum(L - l0, 0.0)
    return float(np.sum(cables.EA * stretch**2 / (2.0 * l0)))


def total_energy(geom: Geometry, cables: Cables, state: ArrayLike, l0: ArrayLike) -> float:
    """Kinetic + gravitational + elastic energy [J] of ``state`` (12,) with the rest lengths ``l0`` (n,) [m]."""
    s = np.asarray(state, dtype=float)
    L, _ = cable_length_rates(geom, s[:6], s[6:])
    return kinetic_energy(geom, s[:6], s[6:]) + potential_energy(geom, s[:6]) + elastic_energy(cables, L, l0)


def equilibrium_rest_lengths(EA: ArrayLike, L: ArrayLike, T: ArrayLike) -> np.ndarray:
    """The rest lengths EA L / (EA + T) (n,) [m] at which chords L [m] pull the tensions T [N]."""
    EA, L, T = (np.asarray(a, dtype=float) for a in (EA, L, T))
    return EA * L / (EA + T)
