"""Job functions for the executor tests: module-level, so that forkserver workers can import them."""

from __future__ import annotations

import os
import time


def slow_square(x: int) -> tuple[int, int]:
    """(x * x, the worker's pid) after 1.5 s."""
    time.sleep(1.5)
    return x * x, os.getpid()


def die_first(arg: tuple[str, int]) -> int:
    """(path, n): the worker kills itself with SIGTERM the first n times this is run (counted in the file at
    path), then returns the number of the attempt that lived."""
    import signal
    from pathlib import Path

    path, n = Path(arg[0]), arg[1]
    attempt = int(path.read_text()) + 1 if path.is_file() else 1
    path.write_text(str(attempt))
    if attempt <= n:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(30)
    return attempt
