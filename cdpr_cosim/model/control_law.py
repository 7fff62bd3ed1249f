"""The input-output feedback-linearizing control law of the closed loop (paper eqs. 14, 17-19).

For the outputs y = (x, y, z, gamma) (indices :data:`~cdpr_cosim.model.dynamics.OUTPUT_INDICES` of X) and a
reference (pos, vel, acc):

    v = acc + kd (vel - yd) + kp (pos - y),   tau = A^-1 (v - f),   tau <- clip(tau, tension_min, tension_max)

with (A, f) the decoupling y'' = f + A tau of :func:`cdpr_cosim.model.dynamics.decoupling` and the gains
(kp, kd) placing two poles per output (:func:`gains_from_poles`). A near-singular A (condition number above
``max_condition_number``) is inverted with the truncated pseudo-inverse instead (:func:`solve_tensions`).

:func:`control_law` is the NumPy form (one call per state, with argument checks); :class:`FusedController`
is the same law on Python floats with the fused decoupling kernel, what the simulators of
:mod:`cdpr_cosim.model.closed_loop` call at every step. Units: SI (m, rad, s, N); poles [1/s], kp [1/s^2],
kd [1/s].
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from cdpr_cosim.errors import UserError

from .dynamics import OUTPUT_INDICES, decoupling
from .fused_kernels import make_decoupling
from .geometry import Geometry
from .validation import check_controller_limits, finite_vector

__all__ = [
    "CONDITION_NUMBER_CAP",
    "DEFAULT_MAX_CONDITION_NUMBER",
    "DEFAULT_POLES",
    "DEFAULT_TENSION_MAX",
    "DEFAULT_TENSION_MIN",
    "FusedController",
    "control_law",
    "gains_from_poles",
    "solve_tensions",
    "SingularDecouplingError",
    "require_regular_decoupling",
]

#: Two real closed-loop poles per output (x, y, z, gamma) [1/s]: a double pole at -10 (kp = 100, kd = 20).
DEFAULT_POLES = ((-10.0, -10.0),) * 4
#: Default tension limits of the controller [N].
DEFAULT_TENSION_MIN = 1.0
DEFAULT_TENSION_MAX = 500.0
#: Default largest condition number of the decoupling matrix that is solved directly.
DEFAULT_MAX_CONDITION_NUMBER = 1e6
#: Reported condition numbers are capped at this value (a singular matrix reports it instead of inf). The
#: controller FMU's C core caps at the same value (``CDPR_COND_CAP`` in ``fmus/common/cdpr_model.h``).
CONDITION_NUMBER_CAP = 1e16


class SingularDecouplingError(UserError, ValueError):
    """The decoupling matrix is singular at a pose: the linearizing law (A^-1) and its linearization are
    undefined there; the message names the pose and the condition number."""


def require_regular_decoupling(geom: Geometry, pose: ArrayLike,
                               max_condition_number: float = DEFAULT_MAX_CONDITION_NUMBER) -> float:
    """The 2-norm condition number of the decoupling matrix A at ``pose`` (6,) [m, rad] at rest; raises
    :class:`SingularDecouplingError` above ``max_condition_number`` (the law's default: where the controller
    stops inverting A). A linearization of the law there differentiates across the singularity (the
    perturbed states invert A, the base state does not) and its eigenvalues are rounding noise."""
    X = np.asarray(pose, dtype=float)
    sv = np.linalg.svd(decoupling(geom, X, np.zeros(6))[0], compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    if not cond <= max_condition_number:
        where = ", ".join(f"{v:.6g}" for v in X)
        raise SingularDecouplingError(
            f"the decoupling matrix is singular at the pose (x, y, z, alpha, beta, gamma) = ({where}) "
            f"(condition number {'>= ' if not cond < CONDITION_NUMBER_CAP else ''}"
            f"{min(cond, CONDITION_NUMBER_CAP):.3g} > {max_condition_number:.3g}): the "
            f"linearizing law and its zero dynamics are undefined there")
    return cond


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


def solve_tensions(
    A: np.ndarray, b: np.ndarray, tension_min: float, tension_max: float, max_condition_number: float
) -> tuple[np.ndarray, float, bool, bool]:
    """tau = A^-1 b clipped to [tension_min, tension_max]; the truncated pseudo-inverse if A is near-singular.

    Returns (tau (4,) [N], 2-norm condition number of A capped at :data:`CONDITION_NUMBER_CAP`, saturated,
    singular). Raises ``ValueError`` if A is not finite.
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
    tension_min: float = DEFAULT_TENSION_MIN,
    tension_max: float = DEFAULT_TENSION_MAX,
    max_condition_number: float = DEFAULT_MAX_CONDITION_NUMBER,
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
        (tau (4,) [N], condition number of A (capped at :data:`CONDITION_NUMBER_CAP`), saturated, singular).
    """
    kp, kd = gains_from_poles(poles)
    X = finite_vector(X, 6, "X")
    Xd = finite_vector(Xd, 6, "Xd")
    pos, vel, acc = finite_vector(pos, 4, "pos"), finite_vector(vel, 4, "vel"), finite_vector(acc, 4, "acc")
    check_controller_limits(tension_min, tension_max, max_condition_number)
    A, f = decoupling(geom, X, Xd)
    y, yd = X[list(OUTPUT_INDICES)], Xd[list(OUTPUT_INDICES)]
    v = acc + kd * (vel - yd) + kp * (pos - y)
    return solve_tensions(A, v - f, float(tension_min), float(tension_max), float(max_condition_number))



class FusedController:
    """:func:`control_law` on Python floats, with the fused decoupling kernel of the controller's geometry.

    ``FusedController(geom, poles, tension_min, tension_max, max_condition_number)`` checks and binds the
    settings once; calling it with the state s (12 floats) and the reference pos, vel, acc (4 floats each)
    returns what :func:`control_law` returns (to rounding: the decoupling comes from
    :func:`~cdpr_cosim.model.fused_kernels.make_decoupling`).
    """

    def __init__(
        self,
        geom: Geometry,
        poles: ArrayLike,
        tension_min: float,
        tension_max: float,
        max_condition_number: float,
    ) -> None:
        check_controller_limits(tension_min, tension_max, max_condition_number)
        kp, kd = gains_from_poles(poles)
        self.kp, self.kd = kp.tolist(), kd.tolist()
        self.tmin, self.tmax, self.maxcond = float(tension_min), float(tension_max), float(max_condition_number)
        self.dec = make_decoupling(geom)

    def __call__(
        self, s: Sequence[float], pos: Sequence[float], vel: Sequence[float], acc: Sequence[float]
    ) -> tuple[np.ndarray, float, bool, bool]:
        A, f = self.dec(s)
        kp, kd = self.kp, self.kd
        b = [
            acc[i] + kd[i] * (vel[i] - s[6 + j]) + kp[i] * (pos[i] - s[j]) - f[i]
            for i, j in enumerate(OUTPUT_INDICES)
        ]
        return solve_tensions(np.array(A), np.array(b), self.tmin, self.tmax, self.maxcond)
