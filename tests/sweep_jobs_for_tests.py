"""Job functions for the executor tests: module-level, so that forkserver workers can import them."""

from __future__ import annotations

import os
import time


def slow_square(x: int) -> tuple[int, int]:
    """(x * x, the worker's pid) after 1.5 s."""
    time.sleep(1.5)
    return x * x, os.getpid()
