"""Rigid-body dynamics of the CDPR with n cables (NumPy reference of paper eqs. 1-8; the paper has n = 4).

Conventions (docs/model.md), used by every function here:

* Pose ``X = [x, y, z, alpha, beta, gamma]`` (m, m, m, rad, rad, rad), shape (6,): position p of the
  combined centre of mass (CoM) in the base frame (z up) and Euler angles theta = [alpha, beta, gamma].
* ``R = Rz(gamma) Ry(beta) Rx(alpha)`` (paper eq. 2) maps body-frame vectors to the base frame.
* Angular velocity in the base frame ``omega = E(theta) theta_dot`` (paper eq. 5).
* ``Xd`` (6,) is the time derivative of X (m/s and rad/s: Euler-angle rates, not omega); ``Xdd`` (6,) its
  second derivative.
* Equations of motion ``M(X) Xdd + N(X, Xd) = J^T tau`` (paper eqs. 1, 6, 8) with
  ``M = blockdiag(m I3, I_P E)``, ``I_P = R I_body R^T`` the inertia about the combined CoM in the base
  frame, ``N = [m g e_z ; I_P Edot theta_dot + omega x (I_P omega)]`` and the wrench matrix ``J^T`` (6, n)
  whose column i is ``[u_i ; (R b_i) x u_i]``, u_i the unit vector from the attachment point p + R b_i to
  the anchor a_i.
* ``tau`` (n,) cable tensions [N], n = ``geom.ncables``. They are used as given (negative values push)
  everywhere except in :func:`state_derivative` and :func:`rk4_step`, which clamp negative tensions to zero
  (cables only pull).
* ``state = [X, Xd]``, shape (12,).

M is singular at cos(beta) = 0 (the Euler-angle singularity); functions that solve with M raise
``numpy.linalg.LinAlgError`` there.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .geometry import Geometry

__all__ = [
    "MIN_CABLE_LENGTH",
    "OUTPUT_INDICES",
    "ZERO_LENGTH_CABLE_ERROR",
    "bias_vector",
    "cable_lengths",
    "cable_vectors",
    "decoupling",
    "euler_rate_matrix",
    "euler_rate_matrix_dot",
    "forward_dynamics",
    "kinetic_energy",
    "mass_matrix",
    "potential_energy",
    "rk4_step",
    "rotation",
    "state_derivative",
    "wrench_from_cables",
    "wrench_matrix",
]

#: Indices in X (and in Xd) of the controlled outputs y = (x, y, z, gamma): the rows that the selection S of
#: :func:`decoupling` keeps.
OUTPUT_INDICES = (0, 1, 2, 5)
#: A cable shorter than this [m] has no direction: the wrench matrix is undefined there (ValueError).
MIN_CABLE_LENGTH = 1e-12
#: The message of the ValueError raised for a cable not longer than :data:`MIN_CABLE_LENGTH`.
ZERO_LENGTH_CABLE_ERROR = "a cable has zero length: its direction, and the wrench matrix, are undefined"


def rotation(theta: ArrayLike) -> np.ndarray:
    """Rotation matrix R = Rz(gamma) Ry(beta) Rx(alpha) (paper eq. 2), shape (3, 3).

    Args:
        theta: Euler angles [alpha, beta, gamma] [rad], shape (3,).
    """
    a, b, c = float(theta[0]), float(theta[1]), float(theta[2])  # type: ignore[index]
    sa, ca = math.sin(a), math.cos(a)
    sb, cb = math.sin(b), math.cos(b)
    sc, cc = math.sin(c), math.cos(c)
    return np.array(
        [
            [cb * cc, cc * sa * sb - ca * sc, ca * cc * sb + sa * sc],
            [cb * sc, ca * cc + sa * sb * sc, -cc * sa + ca * sb * sc],
            [-sb, cb * sa, ca * cb],
        ]
    )


def tilt_angle(pose: ArrayLike) -> np.ndarray:
    """Angle [rad] between the platform's z axis and the vertical, 0..pi, for each row of ``pose`` (k x 6): what
    Euler angles that wrap around do not say (a spinning platform)."""
    return np.array([np.arccos(np.clip(rotation(X[3:])[2, 2], -1.0, 1.0)) for X in np.atleast_2d(pose)])


def euler_rate_matrix(theta: ArrayLike) -> np.ndarray:
    """E(theta) of paper eq. 5, shape (3, 3): omega (base frame, rad/s) = E theta_dot.

    Args:
        theta: Euler angles [alpha, beta, gamma] [rad], shape (3,). E does not depend on alpha.
    """
    b, c = float(theta[1]), float(theta[2])  # type: ignore[index]
    sb, cb = math.sin(b), math.cos(b)
    sc, cc = math.sin(c), math.cos(c)
    return np.array([[cb * cc, -sc, 0.0], [cb * sc, cc, 0.0], [-sb, 0.0, 1.0]])


def euler_rate_matrix_dot(theta: ArrayLike, theta_dot: ArrayLike) -> np.ndarray:
    """Time derivative dE/dt of :func:`euler_rate_matrix`, shape (3, 3) [1/s].

    Args:
        theta: Euler angles [alpha, beta, gamma] [rad], shape (3,).
        theta_dot: Euler-angle rates [rad/s], shape (3,).
    """
    b, c = float(theta[1]), float(theta[2])  # type: ignore[index]
    bd, cd = float(theta_dot[1]), float(theta_dot[2])  # type: ignore[index]
    sb, cb = math.sin(b), math.cos(b)
    sc, cc = math.sin(c), math.cos(c)
    return np.array(
        [
            [-sb * bd * cc - cb * sc * cd, -cc * cd, 0.0],
            [-sb * bd * sc + cb * cc * cd, -sc * cd, 0.0],
            [-cb * bd, 0.0, 0.0],
        ]
    )


def cable_vectors(geom: Geometry, X: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotated attachment vectors r_i = R b_i (n, 3) [m], cable lengths L (n,) [m] and unit vectors u_i (n, 3)
    from the attachment points to the anchors, for the pose X (6,) and its rotation R = ``rotation(X[3:])``."""
    r = geom.attach @ R.T
    d = geom.anchors - X[:3] - r
    L = np.sqrt(np.einsum("ij,ij->i", d, d))
    return r, L, d / L[:, None]


def cable_lengths(geom: Geometry, X: ArrayLike) -> np.ndarray:
    """Cable lengths L_i = |a_i - p - R b_i| [m], shape (n,), for the pose X (6,)."""
    X = np.asarray(X, dtype=float)
    R = rotation(X[3:])
    return cable_vectors(geom, X, R)[1]


def wrench_from_cables(r: np.ndarray, L: np.ndarray, u: np.ndarray) -> np.ndarray:
    """J^T (6, n) from r_i = R b_i, the lengths and the unit vectors of :func:`cable_vectors` (see
    :func:`wrench_matrix`). Raises ``ValueError`` if a cable has zero length."""
    if L.min() <= MIN_CABLE_LENGTH:
        raise ValueError(ZERO_LENGTH_CABLE_ERROR)
    JT = np.empty((6, L.shape[0]))
    JT[:3] = u.T
    rx, ry, rz = r[:, 0], r[:, 1], r[:, 2]
    ux, uy, uz = u[:, 0], u[:, 1], u[:, 2]
    JT[3] = ry * uz - rz * uy
    JT[4] = rz * ux - rx * uz
    JT[5] = rx * uy - ry * ux
    return JT


def wrench_matrix(geom: Geometry, X: ArrayLike) -> np.ndarray:
    """Wrench matrix J^T(X), shape (6, n).

    Column i is [u_i ; (R b_i) x u_i]: the force [N] and the moment about the combined CoM [N m], both in
    the base frame, of a unit tension in cable i. u_i is the unit vector from the attachment point
    p + R b_i to the anchor a_i. Raises ``ValueError`` if a cable has zero length.
    """
    X = np.asarray(X, dtype=float)
    R = rotation(X[3:])
    return wrench_from_cables(*cable_vectors(geom, X, R))


def mass_matrix(geom: Geometry, X: ArrayLike) -> np.ndarray:
    """Generalized mass matrix M(X) = blockdiag(m I3, I_P E), shape (6, 6) [kg, kg m^2].

    I_P = R I_body R^T is the inertia about the combined CoM in the base frame. M is not symmetric.
    """
    X = np.asarray(X, dtype=float)
    R = rotation(X[3:])
    M = np.zeros((6, 6))
    M[0, 0] = M[1, 1] = M[2, 2] = geom.mass
    M[3:, 3:] = (R @ geom.inertia @ R.T) @ euler_rate_matrix(X[3:])
    return M


def _bias(
    geom: Geometry, R: np.ndarray, E: np.ndarray, X: np.ndarray, Xd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """N (6,) and the rotational mass block I_P E (3, 3) for the given R and E."""
    I_P = R @ geom.inertia @ R.T
    thd = Xd[3:]
    w = E @ thd
    Iw = I_P @ w
    N = np.empty(6)
    N[0] = N[1] = 0.0
    N[2] = geom.mass * geom.g
    gyro = np.array([w[1] * Iw[2] - w[2] * Iw[1], w[2] * Iw[0] - w[0] * Iw[2], w[0] * Iw[1] - w[1] * Iw[0]])
    N[3:] = I_P @ (euler_rate_matrix_dot(X[3:], thd) @ thd) + gyro
    return N, I_P @ E


def bias_vector(geom: Geometry, X: ArrayLike, Xd: ArrayLike) -> np.ndarray:
    """Bias vector N(X, Xd) = [m g e_z ; I_P Edot theta_dot + omega x (I_P omega)], shape (6,) [N, N m].

    Gravity enters with a plus sign because it is moved to the left-hand side: M Xdd + N = J^T tau.
    """
    X = np.asarray(X, dtype=float)
    Xd = np.asarray(Xd, dtype=float)
    R = rotation(X[3:])
    return _bias(geom, R, euler_rate_matrix(X[3:]), X, Xd)[0]


def _forward(geom: Geometry, X: np.ndarray, Xd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Fast path of :func:`forward_dynamics` (tensions as given).

    Same equations, fewer small-array operations: J^T tau is accumulated without forming J^T, and the
    rotational block is solved as E theta_dd = I_P^-1 (sum_i r_i x f_i - omega x I_P omega) - Edot theta_dot
    with I_P^-1 = R I_body^-1 R^T and the closed-form inverse of E. Tested against M Xdd + N = J^T tau.
    """
    a, b, c = float(X[3]), float(X[4]), float(X[5])
    sa, ca = math.sin(a), math.cos(a)
    sb, cb = math.sin(b), math.cos(b)
    sc, cc = math.sin(c), math.cos(c)
    R = np.array(
        [
            [cb * cc, cc * sa * sb - ca * sc, ca * cc * sb + sa * sc],
            [cb * sc, ca * cc + sa * sb * sc, -cc * sa + ca * sb * sc],
            [-sb, cb * sa, ca * cb],
        ]
    )
    r = geom.attach @ R.T
    d = geom.anchors - X[:3] - r
    L = np.sqrt(np.einsum("ij,ij->i", d, d))
    if L.min() <= MIN_CABLE_LENGTH:
        raise ValueError(ZERO_LENGTH_CABLE_ERROR)
    f = d * (tau / L)[:, None]  # cable force vectors (n, 3) [N]
    (s00, s01, s02), (s10, s11, s12), (s20, s21, s22) = (r.T @ f).tolist()  # sum_i r_i f_i^T
    ad, bd, cd = float(Xd[3]), float(Xd[4]), float(Xd[5])
    w0, w1, w2 = cb * cc * ad - sc * bd, cb * sc * ad + cc * bd, cd - sb * ad  # omega = E theta_dot
    Iw0, Iw1, Iw2 = (R @ (geom.inertia @ (R.T @ np.array([w0, w1, w2])))).tolist()  # I_P omega
    # moment sum_i r_i x f_i (the axial vector of S) minus the gyroscopic term omega x I_P omega
    q = np.array(
        [
            s12 - s21 - (w1 * Iw2 - w2 * Iw1),
            s20 - s02 - (w2 * Iw0 - w0 * Iw2),
            s01 - s10 - (w0 * Iw1 - w1 * Iw0),
        ]
    )
    inv = geom.inertia_inverse
    qb = R.T @ q
    qb = inv @ qb if inv is not None else np.linalg.solve(geom.inertia, qb)
    q0, q1, q2 = (R @ qb).tolist()  # I_P^-1 (moment - omega x I_P omega) = E theta_dd + Edot theta_dot
    # subtract Edot theta_dot, then apply E^-1 in closed form
    q0 -= (-sb * bd * cc - cb * sc * cd) * ad - cc * cd * bd
    q1 -= (-sb * bd * sc + cb * cc * cd) * ad - sc * cd * bd
    q2 += cb * bd * ad
    if cb == 0.0:
        raise np.linalg.LinAlgError("Euler-angle singularity: cos(beta) = 0")
    add = (cc * q0 + sc * q1) / cb
    Xdd = np.empty(6)
    Xdd[:3] = f.sum(axis=0) / geom.mass
    Xdd[2] -= geom.g
    Xdd[3] = add
    Xdd[4] = cc * q1 - sc * q0
    Xdd[5] = q2 + sb * add
    return Xdd


def forward_dynamics(geom: Geometry, X: ArrayLike, Xd: ArrayLike, tau: ArrayLike) -> np.ndarray:
    """Generalized accelerations Xdd = M^-1 (J^T tau - N), shape (6,) [m/s^2, rad/s^2].

    Args:
        geom: the geometry.
        X: pose (6,). Xd: its rate (6,). tau: cable tensions (n,) [N], used as given (no clamping).
    """
    return _forward(
        geom, np.asarray(X, dtype=float), np.asarray(Xd, dtype=float), np.asarray(tau, dtype=float)
    )


def decoupling(geom: Geometry, X: ArrayLike, Xd: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Input-output decoupling of the outputs y = (x, y, z, gamma) (paper eqs. 13, 17).

    Returns ``(A, f)`` with y_ddot = f + A tau: A = S M^-1 J^T, shape (4, 4) [m/s^2/N, rad/s^2/N], and
    f = -S M^-1 N, shape (4,) [m/s^2, rad/s^2]; S selects rows 0, 1, 2, 5 of X. The paper's 4-cable robot
    only (ValueError for another number of cables).
    """
    if geom.ncables != 4:
        raise ValueError(f"the (x, y, z, gamma) decoupling needs 4 cables; {geom.name} has {geom.ncables}")
    X = np.asarray(X, dtype=float)
    Xd = np.asarray(Xd, dtype=float)
    R = rotation(X[3:])
    JT = wrench_from_cables(*cable_vectors(geom, X, R))
    N, IE = _bias(geom, R, euler_rate_matrix(X[3:]), X, Xd)
    rot = np.linalg.solve(IE, np.column_stack((JT[3:], N[3:])))  # (3, 5): M_rot^-1 [J^T_rot, N_rot]
    A = np.empty((4, 4))
    f = np.empty(4)
    A[:3] = JT[:3] / geom.mass
    f[:3] = -N[:3] / geom.mass
    A[3] = rot[2, :4]
    f[3] = -rot[2, 4]
    return A, f


def state_derivative(geom: Geometry, state: ArrayLike, tau: ArrayLike) -> np.ndarray:
    """Time derivative of state = [X, Xd] (12,): returns [Xd, Xdd] (12,).

    Negative tensions are clamped to zero (cables only pull); tau (n,) [N].
    """
    state = np.asarray(state, dtype=float)
    tau = np.maximum(np.asarray(tau, dtype=float), 0.0)
    out = np.empty(12)
    out[:6] = state[6:]
    out[6:] = _forward(geom, state[:6], state[6:], tau)
    return out


def rk4_step(geom: Geometry, state: ArrayLike, tau: ArrayLike, h: float) -> np.ndarray:
    """One classic fourth-order Runge-Kutta step of length h [s] with tau (n,) [N] held constant.

    Same right-hand side as :func:`state_derivative` (negative tensions clamped to zero). Returns the new
    state (12,).
    """
    s = np.asarray(state, dtype=float)
    tau = np.maximum(np.asarray(tau, dtype=float), 0.0)

    def rhs(y: np.ndarray) -> np.ndarray:
        out = np.empty(12)
        out[:6] = y[6:]
        out[6:] = _forward(geom, y[:6], y[6:], tau)
        return out

    k1 = rhs(s)
    k2 = rhs(s + (0.5 * h) * k1)
    k3 = rhs(s + (0.5 * h) * k2)
    k4 = rhs(s + h * k3)
    return s + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def kinetic_energy(geom: Geometry, X: ArrayLike, Xd: ArrayLike) -> float:
    """Kinetic energy 0.5 m |p_dot|^2 + 0.5 omega^T I_P omega [J]."""
    X = np.asarray(X, dtype=float)
    Xd = np.asarray(Xd, dtype=float)
    R = rotation(X[3:])
    w = euler_rate_matrix(X[3:]) @ Xd[3:]
    wb = R.T @ w  # body-frame angular velocity: omega^T I_P omega = wb^T I_body wb
    v = Xd[:3]
    return float(0.5 * geom.mass * (v @ v) + 0.5 * (wb @ geom.inertia @ wb))


def potential_energy(geom: Geometry, X: ArrayLike) -> float:
    """Gravitational potential energy m g z [J] (zero at z = 0, the floor)."""
    return float(geom.mass * geom.g * float(np.asarray(X, dtype=float)[2]))
