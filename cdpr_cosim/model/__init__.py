"""Independent NumPy reference of the CDPR physics: geometry presets, dynamics, static equilibrium.

See :mod:`cdpr_cosim.model.geometry`, :mod:`cdpr_cosim.model.dynamics` and
:mod:`cdpr_cosim.model.equilibrium` for units, shapes and conventions (those of docs/model.md).

The closed-loop reference lives in submodules that are imported from directly (not re-exported here):
:mod:`~cdpr_cosim.model.references` (reference trajectories, input shapers),
:mod:`~cdpr_cosim.model.control_law` (the feedback-linearizing controller),
:mod:`~cdpr_cosim.model.fused_kernels` (fast pure-Python plant and decoupling),
:mod:`~cdpr_cosim.model.closed_loop` (the sampled and continuous simulators),
:mod:`~cdpr_cosim.model.closed_loop_result` (their result), :mod:`~cdpr_cosim.model.zero_dynamics` (the
linearized sway under the ideal linearizing control) and :mod:`~cdpr_cosim.model.validation`
(argument checks).
"""

from .dynamics import (
    bias_vector,
    cable_lengths,
    decoupling,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    forward_dynamics,
    kinetic_energy,
    mass_matrix,
    potential_energy,
    rk4_step,
    rotation,
    state_derivative,
    wrench_matrix,
)
from .equilibrium import Equilibrium, EquilibriumError, require_equilibrium, static_equilibrium
from .geometry import DEFAULT_PRESET, FMU_PARAMETER_NAMES, PRESET_NAMES, Geometry, build_geometry, preset

__all__ = [
    "DEFAULT_PRESET",
    "FMU_PARAMETER_NAMES",
    "PRESET_NAMES",
    "Equilibrium",
    "EquilibriumError",
    "Geometry",
    "bias_vector",
    "build_geometry",
    "cable_lengths",
    "decoupling",
    "euler_rate_matrix",
    "euler_rate_matrix_dot",
    "forward_dynamics",
    "kinetic_energy",
    "mass_matrix",
    "potential_energy",
    "preset",
    "require_equilibrium",
    "rk4_step",
    "rotation",
    "state_derivative",
    "static_equilibrium",
    "wrench_matrix",
]
