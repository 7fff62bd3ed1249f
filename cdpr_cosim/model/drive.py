"""NumPy reference of the drive FMU ``cdpr_drive`` (fmus/drive/): one cable's tension loop, and the exact
analysis of that loop on a winch (:mod:`cdpr_cosim.model.winch`) pulling an elastic cable to a fixed point.

The law (docs/drive.md), with r drum radius, n gear ratio, T_c the commanded and T the measured tension [N],
w the drum speed [rad/s] (positive paying out), Ldot the chord's rate [m/s] and I the tension error's integral
[N s], summed over communication steps of length H by the rectangle rule::

    n tau = (1 + Kp) r T_c - Kp r T + Ki r I + Kd (r w - Ldot) - c w - Cf tanh(w / w_eps)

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

__all__ = ["DriveParams", "continuous_loop", "coupled_loop", "coupled_loop_matrix", "motor_torque", "sampled_loop"]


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


def motor_torque(p: DriveParams, tension_command: float, tension: float, drum_speed: float,
                 cable_length_rate: float, integral: float) -> float:
    """The motor torque [N m, motor side, positive reeling in] of the law above."""
    r, w, kp = p.drum_radius, drum_speed, p.tension_gain
    drum = (1.0 + kp) * r * tension_command - kp * r * tension + p.integral_gain * r * integral \
        + p.stretch_damping * (r * w - cable_length_rate) \
        - p.viscous_friction * w - p.coulomb_friction * math.tanh(w / p.coulomb_speed)
    return drum / p.gear_ratio


def _friction_slope(viscous: float, coulomb: float, speed: float) -> float:
    """d/dw of c w + Cf tanh(w / w_eps) at w = 0 [N m s/rad]."""
    return viscous + coulomb / speed


def _continuous_matrices(winch: WinchParams, stiffness: float) -> tuple[np.ndarray, np.ndarray]:
    """Winch and cable about rest, state [e = T - T_c, w] (N, rad/s): ``x' = A x + B u`` with the drum torque
    ``u = n tau - r T_c`` beyond the static balance; the winch's friction linearized at w = 0."""
    r, J = winch.drum_radius, winch.inertia
    slope = _friction_slope(winch.viscous_friction, winch.coulomb_friction, winch.coulomb_speed)
    A = np.array([[0.0, -stiffness * r], [r / J, -slope / J]])  # e' = -k r w ; J w' = r e - u - f'(0) w
    B = np.array([[0.0], [-1.0 / J]])
    return A, B


def _feedback(drive: DriveParams) -> np.ndarray:
    """``u = K [e, w, I]`` of the law, the chord held (Ldot = 0), its friction compensation linearized; the
    integral ``I' = -e``."""
    r = drive.drum_radius
    slope = _friction_slope(drive.viscous_friction, drive.coulomb_friction, drive.coulomb_speed)
    return np.array([[-drive.tension_gain * r, drive.stretch_damping * r - slope, drive.integral_gain * r]])


def continuous_loop(drive: DriveParams, winch: WinchParams, stiffness: float) -> np.ndarray:
    """The eigenvalues [1/s] of the unsampled loop (state e, w, I), for a cable of axial stiffness
    ``stiffness`` = EA / l0 [N/m] held at both ends (the chord fixed)."""
    A, B = _continuous_matrices(winch, stiffness)
    K = _feedback(drive)
    closed = np.zeros((3, 3))
    closed[:2, :2] = A + B @ K[:, :2]
    closed[:2, 2:] = B @ K[:, 2:]
    closed[2, 0] = -1.0
    return np.linalg.eigvals(closed)


def sampled_loop(drive: DriveParams, winch: WinchParams, stiffness: float, step: float) -> np.ndarray:
    """The eigenvalues (per communication step) of the loop with the law sampled and held over ``step`` [s]:
    the winch and cable integrated exactly over the step (zero-order hold of u), the integral summed by the
    rectangle rule. Their largest modulus below 1 means a tension error decays by that factor per step."""
    A, B = _continuous_matrices(winch, stiffness)
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = A, B
    E = expm(M * step)
    Ad, Bd = E[:2, :2], E[:2, 2:]
    K = _feedback(drive)
    closed = np.zeros((3, 3))
    closed[:2, :2] = Ad + Bd @ K[:, :2]
    closed[:2, 2:] = Bd @ K[:, 2:]
    closed[2, :] = [-step, 0.0, 1.0]
    return np.linalg.eigvals(closed)


def coupled_loop(drive: DriveParams, winch: WinchParams, stiffness: float, step: float) -> np.ndarray:
    """The eigenvalues (per communication step) of :func:`coupled_loop_matrix`."""
    return np.linalg.eigvals(coupled_loop_matrix(drive, winch, stiffness, step))


def coupled_loop_matrix(drive: DriveParams, winch: WinchParams, stiffness: float, step: float) -> np.ndarray:
    """The loop's state map per communication step, ``x_k+1 = Phi x_k`` with ``x = [e, w, I]`` (N, rad/s,
    N s), as co-simulation closes it between a drive, a winch and a cable in another component (the plant):
    over each step the drive's torque *and* the cable's tension are held at their values at the step's start
    (the winch FMU sees its tension input held), the winch integrates its drum exactly, and the cable's tension
    at the next exchange follows the rest length paid out, ``e_k+1 = e_k - k r (theta_k+1 - theta_k)``. The
    same linearization as :func:`sampled_loop`."""
    r, J = winch.drum_radius, winch.inertia
    slope = _friction_slope(winch.viscous_friction, winch.coulomb_friction, winch.coulomb_speed)
    # [theta, w]' = [[0, 1], [0, -slope/J]] [theta, w] + [0, 1/J] F, F = r e_k - u_k held
    M = np.array([[0.0, 1.0, 0.0], [0.0, -slope / J, 1.0 / J], [0.0, 0.0, 0.0]])
    E = expm(M * step)
    dtheta_w, dtheta_f = E[0, 1], E[0, 2]  # theta_k+1 - theta_k = dtheta_w w_k + dtheta_f F
    w_w, w_f = E[1, 1], E[1, 2]
    K = _feedback(drive)[0]
    F = np.array([r, 0.0, 0.0]) - K  # F = r e - K [e, w, I]
    closed = np.zeros((3, 3))
    closed[1] = w_f * F
    closed[1, 1] += w_w
    closed[0] = -stiffness * r * dtheta_f * F
    closed[0, 0] += 1.0
    closed[0, 1] += -stiffness * r * dtheta_w
    closed[2] = [-step, 0.0, 1.0]
    return closed
