"""The energy budget of a run of the robot as it is built (elastic cables, winches, drives), from its results.

Per cable i the model's own forces give, exactly,

    d/dt (KE + PE)            = - sum_i T_i Ldot_i                     (the cables' pull on the platform)
    d/dt (J_i w_i^2 / 2)      = T_i l0dot_i + P_motor,i - P_friction,i  (the drum: cable, motor, friction)

so that ``W_motor - W_friction = d(KE + PE + sum J w^2 / 2) + W_cables`` with ``W_cables = int sum T (Ldot -
l0dot) dt``, the work the platform and the drums do on the cables: their strain energy
``U = sum EA (L - l0)^2 / (2 l0)`` (taut cables), the damper's dissipation ``int D (Ldot - l0dot)^2 / l0 dt``, and
the energy the paid-out cable carries, ``int T_el eps l0dot / 2 dt`` (the strain eps = (L - l0) / l0 of the
unstretched cable a winch pays out: a lumped model's bookkeeping term).

In co-simulation each side sees its own tension: the plant the tension of its current state, each winch the one
exchanged at the step's start, held. The budget closes to the error that makes (the coupling's energy
residual) plus the quadrature of the recorded rows (trapezoids, O(H^2)): :func:`budget` states it.
Motor work and friction loss are the winches' own integrals (their outputs); the rest is integrated here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.model.dynamics import kinetic_energy, potential_energy
from cdpr_cosim.model.geometry import Geometry

__all__ = ["EnergyBudget", "budget"]


@dataclass(frozen=True)
class EnergyBudget:
    """The terms of the budget from the first to the last recorded row [J] (see the module docstring)."""

    motor_work: float
    friction_loss: float
    platform_energy_change: float  #: KE + PE
    drum_kinetic_change: float  #: sum J w^2 / 2
    strain_energy_change: float  #: U
    damper_dissipation: float
    paid_out_strain: float  #: int T_el eps l0dot / 2
    #: motor - friction - (every change and loss above): what the coupling and the quadrature leave
    residual: float

    def as_dict(self) -> dict[str, float]:
        return dict(vars(self))


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def budget(results: Results, geometry: Geometry, stiffness: np.ndarray, damping: np.ndarray,
           inertia: np.ndarray) -> EnergyBudget:
    """The budget of ``results`` (columns of the plant ``plant.*``, its ``cable_length[i]``,
    ``cable_length_rate[i]``, and the winches ``winch<i>.*``) for the robot ``geometry`` with cable
    stiffness EA (n,) [N], damping D (n,) [N s] and winch inertias J (n,) [kg m^2, drum side]."""
    t = np.asarray(results.time, dtype=float)
    n = geometry.ncables
    pose = results.stack(["plant.x", "plant.y", "plant.z", "plant.alpha", "plant.beta", "plant.gamma"])
    rates = results.stack(["plant.vx", "plant.vy", "plant.vz", "plant.dalpha", "plant.dbeta", "plant.dgamma"])
    platform = np.array([kinetic_energy(geometry, X, Xd) + potential_energy(geometry, X)
                         for X, Xd in zip(pose, rates, strict=True)])
    L = results.stack([f"plant.cable_length[{i}]" for i in range(1, n + 1)])
    Ld = results.stack([f"plant.cable_length_rate[{i}]" for i in range(1, n + 1)])
    l0 = results.stack([f"winch{i}.rest_length" for i in range(1, n + 1)])
    l0d = results.stack([f"winch{i}.rest_length_rate" for i in range(1, n + 1)])
    w = results.stack([f"winch{i}.drum_speed" for i in range(1, n + 1)])
    ea, d, J = (np.asarray(v, dtype=float) for v in (stiffness, damping, inertia))
    stretch = L - l0
    taut = (ea * stretch + d * (Ld - l0d)) > 0.0
    elastic = np.where(taut, ea * stretch / l0, 0.0)
    strain = np.sum(np.where(stretch > 0.0, ea * stretch**2 / (2.0 * l0), 0.0), axis=1)
    dissipated = np.sum(np.where(taut, d * (Ld - l0d) ** 2 / l0, 0.0), axis=1)
    carried = np.sum(elastic * np.where(taut, stretch / l0, 0.0) * l0d / 2.0, axis=1)
    drum = np.sum(0.5 * J * w**2, axis=1)
    motor = results.stack([f"winch{i}.motor_work" for i in range(1, n + 1)]).sum(axis=1)
    friction = results.stack([f"winch{i}.friction_loss" for i in range(1, n + 1)]).sum(axis=1)
    terms = dict(motor_work=float(motor[-1] - motor[0]), friction_loss=float(friction[-1] - friction[0]),
                 platform_energy_change=float(platform[-1] - platform[0]),
                 drum_kinetic_change=float(drum[-1] - drum[0]),
                 strain_energy_change=float(strain[-1] - strain[0]),
                 damper_dissipation=_trapezoid(dissipated, t), paid_out_strain=_trapezoid(carried, t))
    residual = terms["motor_work"] - terms["friction_loss"] - sum(
        terms[k] for k in ("platform_energy_change", "drum_kinetic_change", "strain_energy_change",
                           "damper_dissipation", "paid_out_strain"))
    return EnergyBudget(**terms, residual=float(residual))
