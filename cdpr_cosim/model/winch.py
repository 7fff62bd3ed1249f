"""Independent reference of the winch drive FMU ``cdpr_winch`` (fmus/winch/cdpr_winch.c, docs/winch.md).

One cable's drum, gearbox and servo motor on one rigid shaft. The state is
``s = [theta, w, motor_work, friction_loss]``: drum angle [rad] and speed [rad/s] (positive paying cable out),
the motor's work [J] and the friction's dissipated energy [J] since the start::

    J w' = r T - n tau - c w - Cf tanh(w / w_eps),     J = n^2 J_motor + J_drum   [kg m^2]
    motor_work'    = -n tau w          (applied motor torque times the motor speed -n w)
    friction_loss' = (c w + Cf tanh(w / w_eps)) w

with ``tau`` the motor torque [N m, motor side, positive reeling in] clipped to ``[-torque_max, torque_max]``
and ``T`` the cable tension at the drum [N]. ``rest_length = rest_length_start + r theta`` [m],
``rest_length_rate = r w`` [m/s].

The same equations as the C code, written independently, with the same classical RK4 and the same substeps
(a communication step ``h`` split into ``ceil(h / integrator_step * (1 - 1e-12))`` equal substeps), inputs
held over the communication step. The arithmetic is scalar Python floats in the C code's operation order and
``math.tanh`` (the C library's), so the two agree to rounding (in practice bit for bit).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["WinchParams", "WinchRun", "applied_torque", "rk4_step", "simulate", "state_rate", "substeps"]

#: the state vector's names, in order (the FMU's outputs of the same names)
STATE_NAMES = ("drum_angle", "drum_speed", "motor_work", "friction_loss")


@dataclass(frozen=True)
class WinchParams:
    """The winch's parameters (SI units; the FMU's defaults, justified in docs/winch.md)."""

    drum_radius: float = 0.05  #: [m]
    gear_ratio: float = 10.0  #: motor speed / drum speed [1]
    motor_inertia: float = 1e-4  #: rotor inertia, motor side [kg m^2]
    drum_inertia: float = 1e-3  #: drum inertia, drum side [kg m^2]
    viscous_friction: float = 0.02  #: drum side [N m s/rad]
    coulomb_friction: float = 0.3  #: drum side [N m]
    coulomb_speed: float = 0.05  #: width of the tanh smoothing [rad/s]
    torque_max: float = 3.8  #: largest |motor torque|, motor side [N m]
    rest_length_start: float = 2.0  #: [m]
    integrator_step: float = 1e-4  #: largest RK4 substep [s]

    @property
    def inertia(self) -> float:
        """The inertia on the drum shaft, ``gear_ratio^2 * motor_inertia + drum_inertia`` [kg m^2]."""
        return self.gear_ratio * self.gear_ratio * self.motor_inertia + self.drum_inertia


def applied_torque(p: WinchParams, motor_torque: float) -> tuple[float, bool]:
    """The applied motor torque [N m] (``motor_torque`` clipped to ``[-torque_max, torque_max]``) and whether it
    was clipped (the FMU's ``saturated``)."""
    limit = p.torque_max
    tau = limit if motor_torque > limit else -limit if motor_torque < -limit else motor_torque
    return tau, abs(motor_torque) > limit


def state_rate(p: WinchParams, tension: float, tau: float, s: Sequence[float]) -> list[float]:
    """ds/dt of ``s = [theta, w, motor_work, friction_loss]`` under ``tension`` [N] and the applied torque ``tau``
    [N m]: ``[w, w', motor power, friction power]`` (rad/s, rad/s^2, W, W)."""
    w = s[1]
    friction = p.viscous_friction * w + p.coulomb_friction * math.tanh(w / p.coulomb_speed)
    return [w, (p.drum_radius * tension - p.gear_ratio * tau - friction) / p.inertia, -p.gear_ratio * tau * w,
            friction * w]


def rk4_step(p: WinchParams, tension: float, tau: float, s: Sequence[float], dt: float) -> list[float]:
    """One classical RK4 step of length ``dt`` [s] of the state ``s`` under constant inputs."""
    k1 = state_rate(p, tension, tau, s)
    k2 = state_rate(p, tension, tau, [s[k] + 0.5 * dt * k1[k] for k in range(4)])
    k3 = state_rate(p, tension, tau, [s[k] + 0.5 * dt * k2[k] for k in range(4)])
    k4 = state_rate(p, tension, tau, [s[k] + dt * k3[k] for k in range(4)])
    return [s[k] + dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]) for k in range(4)]


def substeps(h: float, integrator_step: float) -> int:
    """The number of equal RK4 substeps of a communication step ``h`` [s] (at least 1; none longer than
    ``integrator_step`` but for a relative 1e-12, so that h = k * integrator_step takes k)."""
    return max(1, math.ceil(h / integrator_step * (1.0 - 1e-12)))


@dataclass
class WinchRun:
    """A run of :func:`simulate`: one row per communication point, the start included.

    ``time`` [s]; ``state`` (n+1, 4): theta [rad], w [rad/s], motor_work [J], friction_loss [J];
    ``rest_length`` [m], ``rest_length_rate`` [m/s]; ``applied`` [N m] and ``saturated`` of the inputs held
    over the step that starts at each row (the last row: of the last inputs).
    """

    time: np.ndarray
    state: np.ndarray
    rest_length: np.ndarray
    rest_length_rate: np.ndarray
    applied: np.ndarray
    saturated: np.ndarray


def simulate(p: WinchParams, h: float, motor_torque: Sequence[float], tension: Sequence[float]) -> WinchRun:
    """Run ``len(motor_torque)`` communication steps of ``h`` [s] from rest (theta = w = 0), step k with the
    inputs ``motor_torque[k]`` [N m] and ``tension[k]`` [N] held (zero-order hold), as the FMU does."""
    if len(motor_torque) != len(tension):
        raise ValueError(f"motor_torque and tension differ in length ({len(motor_torque)}, {len(tension)})")
    n = substeps(h, p.integrator_step)
    dt = h / n
    s = [0.0, 0.0, 0.0, 0.0]
    states, applied, saturated = [list(s)], [], []
    for torque, tens in zip(motor_torque, tension, strict=True):
        tau, sat = applied_torque(p, float(torque))
        applied.append(tau)
        saturated.append(sat)
        for _ in range(n):
            s = rk4_step(p, float(tens), tau, s, dt)
        states.append(list(s))
    if applied:
        applied.append(applied[-1])
        saturated.append(saturated[-1])
    state = np.array(states)
    return WinchRun(time=h * np.arange(len(states)), state=state,
                    rest_length=p.rest_length_start + p.drum_radius * state[:, 0],
                    rest_length_rate=p.drum_radius * state[:, 1], applied=np.array(applied),
                    saturated=np.array(saturated, dtype=bool))
