"""Independent NumPy reference of the CDPR physics: geometry presets, dynamics, static equilibrium.

See :mod:`cdpr_cosim.model.geometry`, :mod:`cdpr_cosim.model.dynamics` and
:mod:`cdpr_cosim.model.equilibrium` for units, shapes and conventions (those of DESIGN.md).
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
