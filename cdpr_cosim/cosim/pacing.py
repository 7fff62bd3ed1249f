"""Real-time pacing (a scenario's ``[run] real_time_factor``, ``--real-time``): the master sleeps between chunks
of exchange steps so that simulated time advances ``factor`` times as fast as wall time.

The engines never see it: :class:`~cdpr_cosim.cosim.algorithm.CoSimulation` runs the steps in chunks of
:func:`chunk_steps` (about 10 ms of wall time each) and, after every chunk that ends at exchange point t_k,
calls :meth:`Pacer.after`, which sleeps until the wall-clock target w0 + (t_k - t0) / factor; a chunk that ends
after its target is *late* by the difference (it does not sleep, and the next targets stay where they were:
the run catches up when it can, it is never re-based). Off (factor None), the loop is the unpaced one.
"""

from __future__ import annotations

import time
from collections.abc import Callable

#: the wall time one chunk of exchange steps aims at [s]
CHUNK_WALL = 0.01


def chunk_steps(step: float, factor: float) -> int:
    """The most exchange steps per paced chunk: about CHUNK_WALL of wall time, at least 1 (the master's
    progress chunks may be shorter)."""
    return max(1, round(CHUNK_WALL * factor / step))


#: the longest single sleep [s]: a stop request is seen within it, however long the chunk's wait
SLEEP_SLICE = 0.05


class Pacer:
    """Sleeps after each chunk until its wall-clock target (see the module docstring), in slices of at most
    :data:`SLEEP_SLICE` between which ``should_stop()`` is polled: a SIGTERM or Ctrl-C ends the wait at once,
    not when a long step's wait is over."""

    def __init__(self, factor: float, step: float, wall0: float, chunk: int,
                 should_stop: Callable[[], bool] | None = None) -> None:
        self.factor, self.step, self.wall0, self.chunk = factor, step, wall0, chunk
        self.should_stop = should_stop
        self.chunks = 0
        self.late = 0
        self.worst_lateness = 0.0

    def after(self, k: int) -> None:
        """After the chunk that ends at exchange point ``k`` (k steps from the start)."""
        target = self.wall0 + k * self.step / self.factor
        now = time.perf_counter()
        self.chunks += 1
        if now > target:
            self.late += 1
            self.worst_lateness = max(self.worst_lateness, now - target)
            return
        while now < target:
            if self.should_stop is not None and self.should_stop():
                return
            time.sleep(min(target - now, SLEEP_SLICE))
            now = time.perf_counter()

    def record(self, steps_done: int, wall_time: float) -> dict:
        """run.json's ``real_time``: the factor asked for, the one achieved (simulated over wall time), the
        worst lateness [s] and the number of late chunks among the chunks of (at most) ``chunk_steps`` steps."""
        simulated = steps_done * self.step
        return {"factor": self.factor, "achieved_factor": simulated / wall_time if wall_time > 0 else None,
                "simulated_time_s": simulated, "wall_time_s": wall_time, "worst_lateness_s": self.worst_lateness,
                "late_chunks": self.late, "chunks": self.chunks, "chunk_steps": self.chunk}
