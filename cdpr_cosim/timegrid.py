"""The exchange-step grid: durations that must be whole multiples of the step."""

from __future__ import annotations

import math

#: relative tolerance on duration / step being an integer (absorbs the rounding of decimal step sizes)
RELATIVE_TOLERANCE = 1e-9


def whole_ratio(ratio: float) -> int | None:
    """``round(ratio)`` when ``ratio`` is an integer >= 1 to within RELATIVE_TOLERANCE, else None."""
    if not math.isfinite(ratio):
        return None
    n = round(ratio)
    if n < 1 or abs(ratio - n) > RELATIVE_TOLERANCE * max(1.0, ratio):
        return None
    return n


def whole_multiple(duration: float, step: float) -> int | None:
    """``round(duration / step)`` when that is an integer >= 1 to within RELATIVE_TOLERANCE, else None.

    Both in seconds; ``step`` must be > 0 and finite (None otherwise).
    """
    if not (step > 0 and math.isfinite(step) and math.isfinite(duration)):
        return None
    return whole_ratio(duration / step)
