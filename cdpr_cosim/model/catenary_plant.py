"""The platform on catenary cables: NumPy reference of the FMU ``cdpr_plant_elastic`` with ``linear_density[i]
> 0`` (fmus/plant_elastic, docs/elastic_cables.md "Catenary cables"), and its static start.

Cable i with the linear density rho_i > 0 [kg/m] is the quasi-static elastic catenary of
:mod:`cdpr_cosim.model.catenary` from its platform attachment point q_i = p + R b_i (the catenary's lower end A)
to its anchor a_i (the upper end B): span DX = |(a_i - q_i)_xy| [m], height DZ = (a_i - q_i)_z [m], rest length
l0_i [m], stiffness EA_i [N], weight rho_i g per rest length [N/m]. Its force on the platform is the catenary's
end force at A, f_i = H e_h + V_lower e_z [N] (e_h the unit horizontal vector from q_i towards a_i), which is
not along the chord, plus the damping force d_i u_i along the chord u_i while the chord L_i exceeds l0_i (as in
the straight law), d_i = max(D_i (dL_i/dt - dl0_i/dt) / l0_i, -f_i . u_i) [N] (the damping never makes the
cable push along its chord), 0 otherwise. A cable with rho_i = 0 is the
straight Kelvin-Voigt cable of :mod:`cdpr_cosim.model.elastic`, f_i = tau_i u_i. The platform obeys
M Xdd + N = w, w = sum_i [f_i ; (R b_i) x f_i] [N, N m]. Each cable's Newton is warm-started from its previous
solution (H, V_lower), as in the FMU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from . import elastic as el
from .catenary import solve_catenary
from .dynamics import bias_vector, cable_lengths, mass_matrix, rotation
from .equilibrium_n import setpoint_indices
from .geometry import Geometry

__all__ = ["CatenaryCables", "CatenaryEquilibrium", "cable_forces", "forward_dynamics_wrench", "rk4_step",
           "simulate", "state_rate", "static_equilibrium"]


@dataclass(frozen=True)
class CatenaryCables:
    """The cables' stiffness ``EA`` (n,) [N], damping ``D`` (n,) [N s] and linear density ``rho`` (n,) [kg/m]
    (0: a straight massless cable)."""

    EA: np.ndarray
    D: np.ndarray
    rho: np.ndarray

    @staticmethod
    def uniform(n: int, EA: float, D: float, rho: float) -> CatenaryCables:
        """n equal cables of stiffness EA [N], damping D [N s] and linear density rho [kg/m]."""
        return CatenaryCables(np.full(n, float(EA)), np.full(n, float(D)), np.full(n, float(rho)))


def cable_forces(geom: Geometry, cables: CatenaryCables, state: ArrayLike, l0: ArrayLike, l0d: ArrayLike,
                 warm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cables' forces on the platform (n, 3) [N], base frame, their magnitudes (n,) [N] and sags (n,) [m] of
    ``state`` (12,) under the rest lengths l0 (n,) [m] and rates l0d (n,) [m/s]. ``warm`` (n, 2): each catenary's
    (H, V_lower) warm start [N], NaN for none; updated in place with the new solutions."""
    s = np.asarray(state, dtype=float)
    l0, l0d = np.asarray(l0, dtype=float), np.asarray(l0d, dtype=float)
    L, Ld = el.cable_length_rates(geom, s[:6], s[6:])
    kv = el.tensions(el.Cables(cables.EA, cables.D), L, Ld, l0, l0d)
    R = rotation(s[3:6])
    r = geom.attach @ R.T
    d = geom.anchors - s[:3] - r
    n = geom.ncables
    forces, tau, sag = np.empty((n, 3)), np.empty(n), np.zeros(n)
    for i in range(n):
        u = d[i] / L[i]
        if cables.rho[i] > 0.0:
            span = float(np.sqrt(d[i, 0] ** 2 + d[i, 1] ** 2))
            w0 = None if warm is None or not np.isfinite(warm[i]).all() else tuple(warm[i])
            c = solve_catenary(span, float(d[i, 2]), float(l0[i]), float(cables.EA[i]), float(cables.rho[i]),
                               geom.g, warm=w0)
            if warm is not None:
                warm[i] = (c.H, c.V_lower)
            f = np.array([c.H * d[i, 0] / span if span > 0 else 0.0, c.H * d[i, 1] / span if span > 0 else 0.0,
                          c.V_lower])
            damp = cables.D[i] * (Ld[i] - l0d[i]) / l0[i] if L[i] > l0[i] else 0.0  # taut only, as straight
            damp = max(damp, -float(f @ u))
            f = f + damp * u
            sag[i] = c.sag
        else:
            f = kv[i] * u
        forces[i] = f
        tau[i] = float(np.sqrt(f @ f))
    return forces, tau, sag


def platform_wrench(geom: Geometry, X: ArrayLike, forces: np.ndarray) -> np.ndarray:
    """The wrench (6,) [N, N m] of the cable forces (n, 3) [N] on the platform at the pose X (6,): their sum and
    their moments (R b_i) x f_i about the CoM."""
    r = geom.attach @ rotation(np.asarray(X, dtype=float)[3:]).T
    return np.concatenate((forces.sum(axis=0), np.cross(r, forces).sum(axis=0)))


def forward_dynamics_wrench(geom: Geometry, X: ArrayLike, Xd: ArrayLike, wrench: ArrayLike) -> np.ndarray:
    """Xdd = M^-1 (wrench - N) (6,) [m/s^2, rad/s^2] under a platform wrench (6,) [N, N m] (about the CoM)."""
    return np.linalg.solve(mass_matrix(geom, X), np.asarray(wrench, dtype=float) - bias_vector(geom, X, Xd))


def state_rate(geom: Geometry, cables: CatenaryCables, state: ArrayLike, l0: ArrayLike, l0d: ArrayLike,
               warm: np.ndarray | None = None) -> np.ndarray:
    """ds/dt = [Xd, Xdd] (12,) of state (12,) under the rest lengths l0 (n,) [m] and rates l0d (n,) [m/s]."""
    s = np.asarray(state, dtype=float)
    forces, _, _ = cable_forces(geom, cables, s, l0, l0d, warm)
    return np.concatenate((s[6:], forward_dynamics_wrench(geom, s[:6], s[6:], platform_wrench(geom, s[:6],
                                                                                                 forces))))


def rk4_step(geom: Geometry, cables: CatenaryCables, state: ArrayLike, l0: ArrayLike, l0d: ArrayLike, t0: float,
             dt: float, warm: np.ndarray | None = None) -> np.ndarray:
    """One RK4 step of length dt [s] from ``state`` at t0 [s] after the instant the rest lengths ``l0`` [m] refer
    to (the stages see l0 + l0d (t0 + c dt), c = 0, 1/2, 1/2, 1), as :func:`cdpr_cosim.model.elastic.rk4_step`."""
    s = np.asarray(state, dtype=float)
    l0, l0d = np.asarray(l0, dtype=float), np.asarray(l0d, dtype=float)
    k1 = state_rate(geom, cables, s, l0 + l0d * t0, l0d, warm)
    k2 = state_rate(geom, cables, s + 0.5 * dt * k1, l0 + l0d * (t0 + 0.5 * dt), l0d, warm)
    k3 = state_rate(geom, cables, s + 0.5 * dt * k2, l0 + l0d * (t0 + 0.5 * dt), l0d, warm)
    k4 = state_rate(geom, cables, s + dt * k3, l0 + l0d * (t0 + dt), l0d, warm)
    return s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def simulate(geom: Geometry, cables: CatenaryCables, state0: ArrayLike, h: float, l0: ArrayLike, l0d: ArrayLike,
             integrator_step: float) -> np.ndarray:
    """The states (K, 12) after each of K communication steps of length h [s] from ``state0`` (12,), the rest
    lengths ``l0`` (K, n) [m] and rates ``l0d`` (K, n) [m/s] set at the start of each step."""
    l0 = np.atleast_2d(np.asarray(l0, dtype=float))
    l0d = np.atleast_2d(np.asarray(l0d, dtype=float))
    n = el.substeps(h, integrator_step)
    dt = h / n
    s = np.asarray(state0, dtype=float)
    warm = np.full((geom.ncables, 2), np.nan)
    out = np.empty((l0.shape[0], 12))
    for k in range(l0.shape[0]):
        for j in range(n):
            s = rk4_step(geom, cables, s, l0[k], l0d[k], 0.0 + j * dt, dt, warm)
        out[k] = s
    return out


@dataclass(frozen=True)
class CatenaryEquilibrium:
    """The static start of the catenary plant: ``pose`` (6,) [m, rad] (x, y, z, gamma as asked, alpha and beta
    solved), ``rest_lengths`` (n,) [m], the force magnitudes at the platform ``tensions`` (n,) [N], the sags
    (n,) [m] and the largest residual force or moment ``residual`` [N or N m]."""

    pose: np.ndarray
    rest_lengths: np.ndarray
    tensions: np.ndarray
    sags: np.ndarray
    residual: float


def static_equilibrium(geom: Geometry, cables: CatenaryCables, pose: ArrayLike, tensions: ArrayLike,
                       iterations: int = 60) -> CatenaryEquilibrium:
    """The rest lengths l0 (n,) and the free angles at which the platform rests at the rest of ``pose`` (6,) on
    the catenary cables: the 6 equations w(l0, angles) = [0, 0, m g, 0, 0, 0] solved by Gauss-Newton (least
    squares, the smallest change, where the unknowns outnumber them) with a central-difference Jacobian, from the
    rigid equilibrium's ``pose`` and ``tensions`` (n,) [N] and the straight elastic rest lengths EA L / (EA + T).
    The free angles are those the rigid set point of an n-cable robot leaves free (setpoint_indices): alpha, beta
    for 4 cables (x, y, z, gamma held), alpha, beta, gamma for 3, alpha for 5, none for 6 and more (the whole
    pose held, n rest lengths for 6 equations).

    Raises:
        ValueError: no equilibrium to 1e-9 N within ``iterations`` steps.
    """
    X0 = np.array(pose, dtype=float)
    n = geom.ncables
    free = [k for k in range(6) if k not in setpoint_indices(n)]
    L = cable_lengths(geom, X0)
    z = np.concatenate((el.equilibrium_rest_lengths(cables.EA, L, tensions), X0[free]))
    m = len(free)
    target = np.array([0.0, 0.0, geom.mass * geom.g, 0.0, 0.0, 0.0])
    warm = np.full((n, 2), np.nan)

    def residual(v: np.ndarray) -> np.ndarray:
        X = X0.copy()
        X[free] = v[n:]
        state = np.concatenate((X, np.zeros(6)))
        forces, _, _ = cable_forces(geom, cables, state, v[:n], np.zeros(n), warm)
        return platform_wrench(geom, X, forces) - target

    f = residual(z)
    scale = np.concatenate((np.full(n, 1e-7), np.full(m, 1e-7)))
    for _ in range(iterations):
        if np.abs(f).max() < 1e-13 * max(1.0, target[2]):
            break
        J = np.empty((6, n + m))
        for k in range(n + m):
            e = np.zeros(n + m)
            e[k] = scale[k]
            J[:, k] = (residual(z + e) - residual(z - e)) / (2.0 * scale[k])
        step = z - np.linalg.lstsq(J, f, rcond=None)[0]
        f_step = residual(step)
        if not np.abs(f_step).max() < np.abs(f).max():
            break  # at the rounding floor
        z, f = step, f_step
    res = float(np.abs(f).max())
    if not res < 1e-9 * max(1.0, target[2]):
        raise ValueError(f"no static equilibrium of the catenary cables at {X0[:3]} (residual {res:.3g} N)")
    X = X0.copy()
    X[free] = z[n:]
    _, tau, sag = cable_forces(geom, cables, np.concatenate((X, np.zeros(6))), z[:n], np.zeros(n))
    return CatenaryEquilibrium(X, z[:n].copy(), tau, sag, res)
