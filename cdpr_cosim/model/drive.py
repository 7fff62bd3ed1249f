"""NumPy reference of the drive FMU ``cdpr_drive`` (fmus/drive/): one cable's tension loop, and the exact
analysis of that loop on a winch (:mod:`cdpr_cosim.model.winch`) pulling an elastic cable to a fixed point.

The law (docs/drive.md), with r drum radius, n gear ratio, T_c the commanded and T the measured tension [N],
w the drum speed [rad/s] (positive paying out), Ldot the chord's rate [m/s] and I the tension error's integral
[N s], summed over communication steps of length H by the rectangle rule::

    n tau = (1 + Kp) r T_c - Kp r T + Ki r I + Kd (r w - Ldot) - J Lddot / r - c w - Cf tanh(w / w_eps)

with J the winch's inertia (drum side) and Lddot the chord's acceleration (the backward difference of Ldot over
the previous step: with the chord held, as in the analyses below, it is 0).

The loop analysis linearizes winch and cable about a tension T0 held at rest: the drum's speed dynamics
``J w' = r T - n tau - c w - Cf tanh(w / w_eps)`` (friction linearized at w = 0: slope c + Cf / w_eps), the
cable ``T = T0 + k (L - l0)`` with ``k = EA / l0`` and ``l0' = r w`` (the chord held, L fixed, no cable
damping). Held over each communication step (the drive is sampled), the loop is a linear discrete-time system
whose eigenvalues per step say whether, and how fast, a tension error decays (:func:`sampled_loop`). Without
sampling, and with the friction feed-forward equal to the winch's friction (it cancels), the loop is
``e'' + (r Kd / J) e' + (k r^2 (1 + Kp) / J) e = 0`` plus the integrator (:func:`continuous_loop`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from cdpr_cosim.model.winch import WinchParams

__all__ = ["DriveParams", "continuous_loop", "coupled_loop", "coupled_loop_matrix", "delayed_loop_matrix",
           "motor_torque", "sampled_loop"]


@dataclass(frozen=True)
class DriveParams:
    """The drive FMU's parameters (names and defaults as in fmus/drive/variables.toml)."""

    drum_radius: float = 0.05  #: [m]
    gear_ratio: float = 10.0  #: [1]
    viscous_friction: float = 0.02  #: compensated, drum side [N m s/rad]
    coulomb_friction: float = 0.3  #: compensated, drum side [N m]
    coulomb_speed: float = 0.05  #: [rad/s]
    tension_gain: float = 1.0  #: Kp [1]
    integral_gain: float = 5.0  #: Ki [1/s]
    stretch_damping: float = 150.0  #: Kd [N s]
    inertia: float = 0.011  #: the winch's inertia, drum side [kg m^2] (0: no inertia feed-forward)


def motor_torque(p: DriveParams, tension_command: float, tension: float, drum_speed: float,
                 cable_length_rate: float, integral: float, chord_acceleration: float = 0.0) -> float:
    """The motor torque [N m, motor side, positive reeling in] of the law above (``chord_acceleration``
    [m/s^2]: the FMU's backward difference of ``cable_length_rate``)."""
    r, w, kp = p.drum_radius, drum_speed, p.tension_gain
    drum = (1.0 + kp) * r * tension_command - kp * r * tension + p.integral_gain * r * integral \
        + p.stretch_damping * (r * w - cable_length_rate) - p.inertia * chord_acceleration / r \
        - p.viscous_friction * w - p.coulomb_friction * math.tanh(w / p.coulomb_speed)
    return drum / p.gear_ratio


def _friction_slope(viscous: float, coulomb: float, speed: float) -> float:
    """d/dw of c w + Cf tanh(w / w_eps) at w = 0 [N m s/rad]."""
    return viscous + coulomb / speed


def _feedback(drive: DriveParams) -> np.ndarray:
    """``u = K [e, w, I]`` of the law, the chord held (Ldot = 0), its friction compensation linearized; the
    integral ``I' = -e``."""
    r = drive.drum_radius
    slope = _friction_slope(drive.viscous_friction, drive.coulomb_friction, drive.coulomb_speed)
    return np.array([-drive.tension_gain * r, drive.stretch_damping * r - slope, drive.integral_gain * r])


def _to_tension(winch: WinchParams, stiffness: float, damping: float) -> np.ndarray:
    """The map from the state [s, w, I] (drum angle from rest [rad], drum speed, integral) to [e, w, I]: the
    cable's tension error ``e = -k r s - c r w`` (k = EA / l0 [N/m], c = D / l0 [N s/m]; the chord held)."""
    r = winch.drum_radius
    return np.array([[-stiffness * r, -damping * r, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def _winch_rate(winch: WinchParams) -> np.ndarray:
    """``[s, w]' = A [s, w] + b F`` of the drum alone under a drum torque F [N m] (friction linearized)."""
    J = winch.inertia
    slope = _friction_slope(winch.viscous_friction, winch.coulomb_friction, winch.coulomb_speed)
    return np.array([[0.0, 1.0, 0.0], [0.0, -slope / J, 1.0 / J], [0.0, 0.0, 0.0]])


def continuous_loop(drive: DriveParams, winch: WinchParams, stiffness: float, damping: float = 0.0) -> np.ndarray:
    """The eigenvalues [1/s] of the unsampled loop (state s, w, I), for a cable of axial stiffness
    ``stiffness`` = EA / l0 [N/m] and damping ``damping`` = D / l0 [N s/m] held at both ends (the chord
    fixed)."""
    r = winch.drum_radius
    T = _to_tension(winch, stiffness, damping)
    A = _winch_rate(winch)
    K = _feedback(drive)
    F = (np.array([r, 0.0, 0.0]) - K) @ T  # the drum torque beyond the balance, in terms of [s, w, I]
    closed = np.zeros((3, 3))
    closed[0, 1] = 1.0
    closed[1] = F / winch.inertia
    closed[1, 1] += A[1, 1]
    closed[2] = -T[0]
    return np.linalg.eigvals(closed)


def _step_maps(winch: WinchParams, step: float) -> tuple[float, float, float, float]:
    """Over one step with the drum torque F held: ``s_k+1 - s_k = a w_k + b F``, ``w_k+1 = c w_k + d F``."""
    E = expm(_winch_rate(winch) * step)
    return E[0, 1], E[0, 2], E[1, 1], E[1, 2]


def sampled_loop(drive: DriveParams, winch: WinchParams, stiffness: float, step: float,
                 damping: float = 0.0) -> np.ndarray:
    """The eigenvalues (per communication step) of the loop with the law sampled and held over ``step`` [s]:
    the winch and the cable integrated together exactly over the step (zero-order hold of the drive's torque),
    the integral summed by the rectangle rule. Their largest modulus below 1 means a tension error decays by
    that factor per step."""
    r, J = winch.drum_radius, winch.inertia
    T = _to_tension(winch, stiffness, damping)
    K = _feedback(drive)
    # continuous [s, w]: J w' = r e - u - f'(0) w with e = -k r s - c r w inside the plant; u held
    A = _winch_rate(winch)
    M = np.zeros((3, 3))
    M[0, 1] = 1.0
    M[1, :2] = [-stiffness * r * r / J, A[1, 1] - damping * r * r / J]
    M[1, 2] = -1.0 / J
    E = expm(M * step)
    u = K @ T  # u_k in terms of [s, w, I]
    closed = np.zeros((3, 3))
    closed[:2, :] = np.column_stack([E[:2, :2], np.zeros(2)]) + np.outer(E[:2, 2], u)
    closed[2] = -step * T[0]
    closed[2, 2] += 1.0
    return np.linalg.eigvals(closed)


def coupled_loop(drive: DriveParams, winch: WinchParams, stiffness: float, step: float,
                 damping: float = 0.0, delayed: bool = False) -> np.ndarray:
    """The eigenvalues (per communication step) of :func:`coupled_loop_matrix`, or with ``delayed`` of
    :func:`delayed_loop_matrix` (Jacobi)."""
    matrix = delayed_loop_matrix if delayed else coupled_loop_matrix
    return np.linalg.eigvals(matrix(drive, winch, stiffness, step, damping))


def delayed_loop_matrix(drive: DriveParams, winch: WinchParams, stiffness: float, step: float,
                        damping: float = 0.0) -> np.ndarray:
    """:func:`coupled_loop_matrix` with the drive's torque one exchange late, as Jacobi coupling delivers it:
    the winch applies over [t_k, t_k+1] the torque the drive computed from its inputs of t_k-1 (they are set
    after its output is read) and its integral of t_k, while it sees the tension of t_k. State ``[s_k, w_k, I_k,
    s_k-1, w_k-1, I_k-1]`` (drum angle from rest [rad], speed, the drive's integral)."""
    r = winch.drum_radius
    T = _to_tension(winch, stiffness, damping)
    a, b, c, d = _step_maps(winch, step)
    tension = np.array([r, 0.0, 0.0]) @ T  # r e_k in terms of [s, w, I]
    u = _feedback(drive) @ T  # u in terms of [s, w, I]: s and w one step late, I current
    now, late = np.array([0.0, 0.0, u[2]]), np.array([u[0], u[1], 0.0])
    tension, torque = tension - now, late
    closed = np.zeros((6, 6))
    closed[0, :3] = b * tension
    closed[0, 3:] = -b * torque
    closed[0, 0] += 1.0
    closed[0, 1] += a
    closed[1, :3] = d * tension
    closed[1, 3:] = -d * torque
    closed[1, 1] += c
    closed[2, :3] = -step * T[0]
    closed[2, 2] += 1.0
    closed[3:, :3] = np.eye(3)
    return closed


def coupled_loop_matrix(drive: DriveParams, winch: WinchParams, stiffness: float, step: float,
                        damping: float = 0.0) -> np.ndarray:
    """The loop's state map per communication step, ``x_k+1 = Phi x_k`` with ``x = [e, w, I]`` (N, rad/s,
    N s), as co-simulation closes it between a drive, a winch and a cable in another component (the plant):
    over each step the drive's torque *and* the cable's tension are held at their values at the step's start
    (the winch FMU sees its tension input held), the winch integrates its drum exactly, and the cable's tension
    at the next exchange follows the drum's angle and speed there, ``e = -k r s - c r w`` (k = ``stiffness``
    = EA / l0, c = ``damping`` = D / l0). The same linearization as :func:`sampled_loop`."""
    r = winch.drum_radius
    T = _to_tension(winch, stiffness, damping)
    a, b, c, d = _step_maps(winch, step)
    F = (np.array([r, 0.0, 0.0]) - _feedback(drive)) @ T  # the held drum torque, in terms of [s, w, I]
    closed = np.zeros((3, 3))  # in [s, w, I]
    closed[0] = b * F
    closed[0, 0] += 1.0
    closed[0, 1] += a
    closed[1] = d * F
    closed[1, 1] += c
    closed[2] = -step * T[0]
    closed[2, 2] += 1.0
    return T @ closed @ np.linalg.inv(T)
