"""The ranges of a scenario's numbers (docs/scenarios.md), and the checks of the values that share them.

Every number a scenario (or an edited run.json, or ``export --param``) gives is checked against these bounds
when it is parsed, so that no value overflows, wraps or allocates without bound in C or NumPy: times [s],
lengths [m], angles [rad], masses [kg], inertias [kg m^2], forces [N], poles [1/s], frequencies [Hz]. The
checks raise :class:`~cdpr_cosim.scenario.validation.ScenarioError` with ``where`` (the file and the key) first.
"""

from __future__ import annotations

import math
from typing import Any

from cdpr_cosim.model.geometry import FMU_PARAMETER_NAMES, Geometry
from cdpr_cosim.scenario.validation import ScenarioError, expect_number, expect_vector, shown

__all__ = [
    "ATOL_RANGE", "FREQUENCY_RANGE", "MASS_RANGE", "MAX_ANGLE", "MAX_CONDITION", "MAX_GRAVITY", "MAX_INERTIA",
    "MAX_LENGTH", "MAX_NOISE_POWER", "MAX_POLE", "MAX_RATE", "MAX_SEED", "MAX_TENSION", "MAX_TIME", "MAX_TURNS",
    "MIN_AXIS_NORM", "MIN_INERTIA_EIGENVALUE", "MIN_TIME", "RTOL_RANGE", "check_model", "check_model_parameter",
    "frequency", "parameter_bounds", "pole_pair", "pose", "via_point",
]

#: [s] the shortest exchange step, retry substep, RK4 step, noise sample time or move; the longest run
MIN_TIME = 1e-9
MAX_TIME = 1e6
#: [m] the largest |coordinate| (anchors, attachment points, poses, the circle's centre)
MAX_LENGTH = 1e3
#: [rad] the largest |gamma| (one turn)
MAX_ANGLE = 2.0 * math.pi
#: [kg], [kg m^2], [m/s^2] the model's mass, inertia components (and the tensor's smallest eigenvalue), gravity
MASS_RANGE = (1e-6, 1e6)
MAX_INERTIA = 1e6
MIN_INERTIA_EIGENVALUE = 1e-12
MAX_GRAVITY = 1e3
#: [N] the largest |tension| (limits, inputs)
MAX_TENSION = 1e9
#: [1/s] the largest |pole|; [m/s, rad/s, m/s^2, rad/s^2] the largest |rate| an FMU input may be given
MAX_POLE = 1e6
MAX_RATE = 1e6
#: the largest max_condition_number (beyond 1 / machine epsilon it means nothing)
MAX_CONDITION = 1e16
#: the adaptive integrators' tolerances
RTOL_RANGE = (1e-13, 1.0)
ATOL_RANGE = (1e-20, 1.0)
#: [Hz] a shaper frequency (0: off); the noise power [unit^2 s]; circle turns; the circle axis' length
FREQUENCY_RANGE = (1e-6, 1e6)
MAX_NOISE_POWER = 1e12
MAX_TURNS = 1e4
MIN_AXIS_NORM = 1e-6
#: seeds are at most a signed 64-bit integer (a noise entry's derived seed, run.seed + its index, too)
MAX_SEED = 2**63 - 1


def parameter_bounds(name: str) -> tuple[float, float]:
    """The allowed range [low, high] of the model parameter ``name`` (of FMU_PARAMETER_NAMES): anchor and
    attachment coordinates within +-MAX_LENGTH m, the mass within MASS_RANGE kg, inertia components within
    +-MAX_INERTIA kg m^2, g within [0, MAX_GRAVITY] m/s^2."""
    if name == "mass":
        return MASS_RANGE
    if name == "g":
        return (0.0, MAX_GRAVITY)
    if name.startswith("inertia."):
        return (-MAX_INERTIA, MAX_INERTIA)
    return (-MAX_LENGTH, MAX_LENGTH)


def check_model_parameter(name: str, value: Any, where: str) -> float:
    """One model parameter as a float within :func:`parameter_bounds` (``where`` names it in a message)."""
    if name not in FMU_PARAMETER_NAMES:
        raise ScenarioError(f"{where}: unknown model parameter (allowed: {', '.join(FMU_PARAMETER_NAMES)})")
    low, high = parameter_bounds(name)
    return expect_number(value, where, positive=name == "mass", low=low, high=high)


def check_model(base: str | Geometry, parameters: dict[str, float], where: str) -> None:
    """The preset named ``base`` (or the geometry ``base``, e.g. a robot file's) with ``parameters`` (FMU names)
    must be a physical model: the inertia tensor positive definite with its smallest eigenvalue >=
    MIN_INERTIA_EIGENVALUE, g >= 0."""
    import numpy as np

    from cdpr_cosim.model.geometry import preset

    try:
        geometry = (preset(base) if isinstance(base, str) else base).with_parameters(parameters)
    except ValueError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    smallest = float(np.linalg.eigvalsh(geometry.inertia).min())
    if not smallest >= MIN_INERTIA_EIGENVALUE:
        raise ScenarioError(f"{where}.inertia.*: the inertia tensor must be positive definite, its smallest "
                            f"eigenvalue >= {MIN_INERTIA_EIGENVALUE:g} kg m^2 (got {smallest:g} kg m^2)")
    if not geometry.g >= 0.0:
        raise ScenarioError(f"{where}.g: must be >= 0 (gravity acts along -z), got {geometry.g:g}")


def pole_pair(value: Any, where: str) -> tuple[float, float]:
    """Two real poles [1/s] in the left half-plane, each in [-MAX_POLE, 0)."""
    pair = expect_vector(value, where, 2, low=-MAX_POLE)
    for i, p in enumerate(pair):
        if not p < 0.0:
            raise ScenarioError(f"{where}[{i}]: a pole must be < 0 (a stable error dynamics), got {p:g}")
    return pair  # type: ignore[return-value]


def pose(value: Any, where: str) -> tuple[float, float, float, float]:
    """[x, y, z, gamma] [m, m, m, rad]: coordinates within +-MAX_LENGTH (the room is checked later), |gamma| <=
    MAX_ANGLE."""
    x, y, z, gamma = expect_vector(value, where, 4, low=-MAX_LENGTH, high=MAX_LENGTH)
    if abs(gamma) > MAX_ANGLE:
        raise ScenarioError(f"{where}[3]: gamma must be within +-{MAX_ANGLE:.6g} rad (one turn), got {gamma:g}")
    return x, y, z, gamma


def via_point(value: Any, where: str) -> tuple[float, ...]:
    """[x, y, z, gamma, t]: a pose (as :func:`pose`) and a time [s] (checked against the others later)."""
    if not isinstance(value, list) or len(value) != 5:
        raise ScenarioError(f"{where}: expected a list of 5 numbers, got {shown(value)}")
    return (*pose(value[:4], where), expect_number(value[4], f"{where}[4]", low=0.0, high=MAX_TIME))


def frequency(value: Any, where: str) -> float:
    """A shaper frequency [Hz]: 0 (off) or within FREQUENCY_RANGE."""
    f = expect_number(value, where, nonneg=True, high=FREQUENCY_RANGE[1])
    if 0.0 < f < FREQUENCY_RANGE[0]:
        raise ScenarioError(f"{where}: must be 0 (off) or >= {FREQUENCY_RANGE[0]:g} Hz, got {f:g}")
    return f
