"""Where the independent runs of a study execute: this process, local worker processes, or a Dask cluster.

All three have the same small interface: ``submit(fn, arg) -> ticket``, ``next_done() -> (ticket, value,
error)`` (blocks until one submitted job has finished, in completion order), ``pending``, ``close()``.
A job's own exception, or the death of the process running it, comes back as ``error``; it never escapes
into the caller's loop, so one bad run cannot stop a sweep.

- :class:`SerialExecutor`: runs each job in this process when it is collected (a crash of native code
  takes the caller with it; for tests and debugging).
- :class:`LocalExecutor`: a :class:`concurrent.futures.ProcessPoolExecutor` with the ``forkserver`` start
  method (``spawn`` where there is none): workers start from a clean interpreter, not a fork of a parent
  that may hold loaded FMU libraries. When a worker process dies (a segfault in an FMU), the pool breaks
  and every job in flight fails with it: those jobs are rerun each in a fresh single-worker pool of its
  own, so only the job that really kills its process is reported failed.
- :class:`DaskExecutor`: ``dask.distributed.Client(address)``; the scheduler retries jobs of a worker that
  died, and reports them failed after its own retry limit.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from collections import deque
from collections.abc import Callable
from typing import Any

from cdpr_cosim.errors import UserError

Ticket = int


def _broken(future: cf.Future) -> bool:
    return future.done() and not future.cancelled() and isinstance(future.exception(), cf.process.BrokenProcessPool)


class ExecutorError(UserError, RuntimeError):
    """The executor itself cannot be used (e.g. no Dask scheduler at the address, dask not installed)."""


class WorkerDied(RuntimeError):
    """The process running a job ended before the job returned."""


class SerialExecutor:
    """Runs jobs one at a time in this process, in submission order, when :meth:`next_done` is called."""

    name = "serial (this process)"
    workers = 1

    def __init__(self) -> None:
        self._queue: deque[tuple[Ticket, Callable, Any]] = deque()
        self._next = 0

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Ticket:
        ticket = self._next
        self._next += 1
        self._queue.append((ticket, fn, arg))
        return ticket

    @property
    def pending(self) -> int:
        return len(self._queue)

    def next_done(self) -> tuple[Ticket, Any, BaseException | None]:
        ticket, fn, arg = self._queue.popleft()
        try:
            return ticket, fn(arg), None
        except Exception as exc:  # noqa: BLE001 - reported to the caller as the job's error
            return ticket, None, exc

    def close(self, cancel: bool = False) -> None:
        self._queue.clear()


def _context() -> multiprocessing.context.BaseContext:
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


class LocalExecutor:
    """``workers`` local worker processes (default: one per core)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.name = f"local processes ({self.workers} worker{'s' if self.workers > 1 else ''}, " \
                    f"{_context().get_start_method()})"
        self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=_context())
        self._futures: dict[cf.Future, Ticket] = {}
        self._jobs: dict[Ticket, tuple[Callable, Any]] = {}
        self._isolated: dict[cf.Future, tuple[Ticket, cf.ProcessPoolExecutor]] = {}
        self._backlog: deque[Ticket] = deque()
        self._next = 0

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Ticket:
        ticket = self._next
        self._next += 1
        self._jobs[ticket] = (fn, arg)
        self._backlog.append(ticket)
        self._fill()
        return ticket

    def _fill(self) -> None:
        """Keep at most two jobs per worker in flight: one running and one queued behind it, so that a worker
        starts its next run at once instead of waiting for this process to collect the last one and send
        another; a broken pool takes only those with it."""
        while self._backlog and len(self._futures) + len(self._isolated) < 2 * self.workers:
            ticket = self._backlog.popleft()
            fn, arg = self._jobs[ticket]
            try:
                self._futures[self._pool.submit(fn, arg)] = ticket
            except cf.process.BrokenProcessPool:
                self._restart()
                self._futures[self._pool.submit(fn, arg)] = ticket

    def _restart(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=_context())

    def _isolate(self, ticket: Ticket) -> None:
        fn, arg = self._jobs[ticket]
        pool = cf.ProcessPoolExecutor(1, mp_context=_context())
        self._isolated[pool.submit(fn, arg)] = (ticket, pool)

    @property
    def pending(self) -> int:
        return len(self._futures) + len(self._isolated) + len(self._backlog)

    def next_done(self) -> tuple[Ticket, Any, BaseException | None]:
        try:
            return self._next_done()
        finally:
            self._fill()

    def _next_done(self) -> tuple[Ticket, Any, BaseException | None]:
        while True:
            if not self.pending:
                raise RuntimeError("next_done() with no job pending")
            self._fill()
            done, _ = cf.wait(list(self._futures) + list(self._isolated), return_when=cf.FIRST_COMPLETED)
            for future in done:
                if future in self._isolated:
                    ticket, pool = self._isolated.pop(future)
                    pool.shutdown(wait=False)
                    self._jobs.pop(ticket, None)
                    return ticket, *self._outcome(future)
                ticket = self._futures.pop(future)
                if not _broken(future):
                    self._jobs.pop(ticket, None)
                    return ticket, *self._outcome(future)
                # the pool broke: every job in flight in it fails with it (those that finished before keep
                # their results); rerun each of the others in a pool of its own
                broken = [ticket]
                for other, t in list(self._futures.items()):
                    if not other.done() or _broken(other):
                        broken.append(t)
                        del self._futures[other]
                self._restart()
                for t in broken:
                    self._isolate(t)
                break

    @staticmethod
    def _outcome(future: cf.Future) -> tuple[Any, BaseException | None]:
        try:
            return future.result(), None
        except cf.process.BrokenProcessPool:
            return None, WorkerDied("the worker process died while running this job (e.g. a crash inside an FMU)")
        except Exception as exc:  # noqa: BLE001
            return None, exc

    def close(self, cancel: bool = False) -> None:
        self._pool.shutdown(wait=not cancel, cancel_futures=cancel)
        for _, pool in self._isolated.values():
            pool.shutdown(wait=not cancel, cancel_futures=cancel)
        self._isolated.clear()
        self._futures.clear()
        self._backlog.clear()


class DaskExecutor:
    """Jobs on a dask.distributed cluster: ``Client(address)``, one task per job."""

    def __init__(self, address: str) -> None:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise ExecutorError("a Dask scheduler needs dask.distributed: pip install 'cdpr-cosim[dask]'") from None
        try:
            self._client = Client(address, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ExecutorError(f"cannot connect to the Dask scheduler at {address} ({exc})") from None
        self.address = address
        info = self._client.scheduler_info()
        self.workers = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()) or 1
        self.name = f"dask cluster at {address} ({self.workers} worker thread{'s' if self.workers > 1 else ''})"
        self._as_completed = as_completed()
        self._futures: dict[str, Ticket] = {}
        self._next = 0

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Ticket:
        ticket = self._next
        self._next += 1
        future = self._client.submit(fn, arg, pure=False)
        self._futures[future.key] = ticket
        self._as_completed.add(future)
        return ticket

    @property
    def pending(self) -> int:
        return len(self._futures)

    def next_done(self) -> tuple[Ticket, Any, BaseException | None]:
        future = next(self._as_completed)
        ticket = self._futures.pop(future.key)
        try:
            return ticket, future.result(), None
        except Exception as exc:  # noqa: BLE001 - includes KilledWorker
            return ticket, None, exc
        finally:
            future.release()

    def close(self, cancel: bool = False) -> None:
        self._futures.clear()
        self._client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None):  # noqa: ANN201
    """A :class:`DaskExecutor` when ``scheduler`` is given, :class:`SerialExecutor` for ``workers == 0``,
    else a :class:`LocalExecutor` with ``workers`` processes (default one per core)."""
    if scheduler:
        return DaskExecutor(scheduler)
    if workers == 0:
        return SerialExecutor()
    return LocalExecutor(workers)
