"""Argument checks shared by the closed-loop reference modules (references, control law, simulators).

Every check raises ``ValueError`` with a one-line message naming the argument (``what``) and returns the
argument converted to the type the callers compute with: float64 NumPy arrays (copies) or Python floats
and ints. Units are those of the caller (SI: m, rad, s, N).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["check_controller_limits", "finite_vector", "positive_float", "step_count", "tension_noise_rows"]


def finite_vector(a: ArrayLike, n: int, what: str) -> np.ndarray:
    """``a`` as a new finite float64 array of shape (n,)."""
    arr = np.array(a, dtype=float, copy=True)
    if arr.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    return arr


def positive_float(value: float, what: str) -> float:
    """``value`` as a finite float > 0."""
    v = float(value)
    if not (v > 0.0 and math.isfinite(v)):
        raise ValueError(f"{what} must be finite and > 0, got {value}")
    return v


def step_count(stop_time: float, step: float) -> int:
    """n = stop_time / step [s / s], which must be an integer >= 1 (to 1e-9 of a step); step is > 0."""
    stop = float(stop_time)
    if not (stop > 0.0 and math.isfinite(stop)):
        raise ValueError(f"stop_time must be finite and > 0, got {stop_time}")
    n = round(stop / step)
    if n < 1 or abs(n * step - stop) > 1e-9 * step * max(1.0, n):
        raise ValueError(f"stop_time = {stop_time} s must be an integer multiple of the step {step} s")
    return n


def check_controller_limits(tension_min: float, tension_max: float, max_condition_number: float) -> None:
    """Finite tension limits with tension_min <= tension_max [N], and max_condition_number >= 1."""
    lo, hi, mc = float(tension_min), float(tension_max), float(max_condition_number)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"need finite tension_min <= tension_max, got {tension_min}, {tension_max}")
    if not mc >= 1.0:
        raise ValueError(f"max_condition_number must be >= 1, got {max_condition_number}")


def tension_noise_rows(tension_noise: ArrayLike | None, n: int) -> np.ndarray | None:
    """None, or ``tension_noise`` as a new finite float64 array of shape (n, 4) [N] (one row per interval)."""
    if tension_noise is None:
        return None
    w = np.array(tension_noise, dtype=float, copy=True)
    if w.shape != (n, 4):
        raise ValueError(f"tension_noise must have shape ({n}, 4) (one row per exchange interval), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("tension_noise must be finite")
    return w
