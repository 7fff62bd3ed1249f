"""The sensors and estimator FMUs generated for an n-cable robot (``[sensing]`` with a robot file of n != 4 cables).

As the plant (:mod:`cdpr_cosim.fmu.robot_plant`): ``fmus/sensors/variables.toml`` and
``fmus/estimator/variables.toml`` expanded for the robot's n cables (``encoder_length[1..n]``,
``tension[1..n]``, ``load_cell[1..n]``, the geometry ``anchor[i].*``, ``attach[i].*``), their ``private_reals``
evaluated for n (the estimator's state is 15 + 3 n: pose, rates, gyro bias, the n encoders' quantization
errors and their fundamentals' phasors), compiled with ``-DCDPR_NCABLES=n``, their start values the robot's
geometry and the static equilibrium they are given. The 4-cable robot keeps the project's ``cdpr_sensors`` and
``cdpr_estimator`` as they are built.
The estimator's forward kinematics (fmus/common/cdpr_fk.c) is for 6 cables a square root-finding, for more a
least-squares fit of the n lengths, for fewer than 6 the static-equilibrium pose with those lengths.
"""

from __future__ import annotations

from pathlib import Path

from cdpr_cosim.fmu.build import cached_fmu, load_spec, resolve_starts
from cdpr_cosim.fmu.variables import ModelSpec
from cdpr_cosim.model.equilibrium import Equilibrium
from cdpr_cosim.model.geometry import Geometry

__all__ = ["SENSING_MODELS", "robot_sensing_path", "sensing_spec"]

#: the FMUs of ``[sensing]`` generated per number of cables, and what each is, for its description
SENSING_MODELS = {
    "cdpr_sensors": ("Sensors of the spatial {n}-cable CDPR: {n} quantized winch encoders, an IMU (rate gyro and "
                     "accelerometer: white noise, bias, bias random walk) and {n} load cells (noise, offset), each "
                     "with a latency in samples; seeded, deterministic noise"),
    "cdpr_estimator": ("Extended Kalman filter of the spatial {n}-cable CDPR's platform state (15 + {n} states: "
                       "pose, rates, gyro bias, the {n} encoders' quantization errors; rigid-body model driven by "
                       "the tensions; encoder lengths, rate gyro and optionally accelerometer updates), initialized "
                       "by forward kinematics ({fk}); outputs the plant's 12 pose and rate signals, the covariance "
                       "diagonal and a health flag"),
}


def _fk_kind(n: int) -> str:
    """How the estimator's forward kinematics finds the pose of n cable lengths (cdpr_fk.c)."""
    if n < 6:
        return "the static-equilibrium pose with those lengths"
    return "Levenberg-Marquardt on the 6 length equations" if n == 6 else "least squares of the n lengths"


def sensing_spec(model: str, ncables: int) -> ModelSpec:
    """The variable table of ``model`` (a key of :data:`SENSING_MODELS`) expanded for ``ncables`` cables (3..12),
    its description naming n (for 4 cables the project's table as it is)."""
    spec = load_spec(model, ncables)
    if ncables != 4:
        spec.description = SENSING_MODELS[model].format(n=ncables, fk=_fk_kind(ncables))
    return spec


def robot_sensing_path(model: str, geometry: Geometry, equilibrium: Equilibrium, fmi_version: str = "2.0") -> Path:
    """The cached archive of ``model`` generated for ``geometry``'s n cables, its start values the geometry and
    the static ``equilibrium`` (n tensions; its cable lengths as the encoders' readings); built on first use."""
    spec = sensing_spec(model, geometry.ncables)
    return cached_fmu(f"{model}{geometry.ncables}", spec, resolve_starts(spec, None, geometry, equilibrium),
                      fmi_version)
