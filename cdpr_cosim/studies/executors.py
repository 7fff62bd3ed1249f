"""Where the independent runs of a study execute: this process, local worker processes, or a Dask cluster.

All three have the same small interface: ``submit(fn, arg) -> ticket``, ``next_done() -> (ticket, value,
error)`` (blocks until one submitted job has finished, in completion order), ``pending``, ``close()``.
A job's own exception, or the death of the process running it, comes back as ``error``; it never escapes
into the caller's loop, so one bad run cannot stop a sweep.

- :class:`SerialExecutor`: runs each job in this process when it is collected (a crash of native code
  takes the caller with it; for tests and debugging).
- :class:`LocalExecutor`: a :class:`concurrent.futures.ProcessPoolExecutor` with the ``forkserver`` start
  method (``spawn`` where there is none): workers start from a clean interpreter, not a fork of a parent
  that may hold loaded FMU libraries. When a worker process dies (a segfault in an FMU, a SIGTERM or
  SIGKILL sent to it), the pool breaks and every job in flight fails with it: those jobs are rerun each in a
  fresh single-worker pool of its own, so only the job that really kills its process is reported failed. A
  job is tried at most MAX_ATTEMPTS times in all (a worker killed from outside twice over is survived too);
  then it comes back as a :class:`WorkerDied` error that says so, which the sweep records as a failed row.
  A worker ignores SIGINT (Ctrl-C reaches the whole process group: this process decides) and dies of
  SIGTERM (:func:`in_worker`: its runs install no handler of their own), so that a signalled worker is a dead
  worker, never one that returns a half run. :meth:`LocalExecutor.close` with ``cancel`` kills the workers
  of every pool and waits for them, so that an interrupted sweep leaves no process behind (the forkserver
  and the resource tracker end with this process). A process killed with SIGKILL closes nothing: its
  workers check every OWNER_POLL seconds that it is still there and end when it is gone.
- :class:`DaskExecutor`: ``dask.distributed.Client(address)``, given up after CONNECT_TIMEOUT seconds (a
  scheduler that accepts the connection and never replies included); the scheduler retries jobs of a
  worker that died, and reports them failed after its own retry limit.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any

from cdpr_cosim.errors import UserError

Ticket = int
#: [s] the longest wait for a Dask scheduler's answer when connecting
CONNECT_TIMEOUT = 10.0
#: [s] how long a worker killed by close(cancel=True) gets to go before SIGKILL
KILL_GRACE = 2.0
#: the most local worker processes a sweep may ask for
MAX_WORKERS = 256
#: the most times a local job is started when the process running it dies (the first run included)
MAX_ATTEMPTS = 3
#: [s] how often a local worker checks that the process it works for is still there
OWNER_POLL = 0.5

_IN_WORKER = False


def _alive(pid: int) -> bool:
    """Does process ``pid`` still run (a zombie, dead but not yet reaped, does not)?"""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rpartition(b")")[2].split()[0] != b"Z"
    except (OSError, IndexError):
        return True  # no /proc: os.kill's answer


def watch_owner(owner: int) -> None:
    """In a worker process: end it when process ``owner`` (the one that started its pool) is gone, killed with
    SIGKILL say, so that it could not close the pool. A daemon thread checks every OWNER_POLL seconds; no worker,
    and then no forkserver or resource tracker, outlives its owner. Serves every pool of the package (the local
    executor's, the GIF writer's)."""

    def watch() -> None:
        while True:
            time.sleep(OWNER_POLL)
            if not _alive(owner):
                os._exit(1)

    threading.Thread(target=watch, name="owner-watch", daemon=True).start()


def _worker_init(owner: int | None = None) -> None:
    """The initializer of every local worker process: Ctrl-C is this (the parent) process's business; SIGTERM
    ends the worker at once (see :func:`in_worker`); the worker ends when ``owner`` (the pid of the process
    whose pool it serves) is gone."""
    global _IN_WORKER
    _IN_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    warnings.simplefilter("ignore", RuntimeWarning)  # as the command line: a run reports non-finite values itself
    if owner is not None:
        watch_owner(owner)


def in_worker() -> bool:
    """Is this process a local worker of a :class:`LocalExecutor`? Its jobs then run without a signal handler
    of their own (a SIGTERM kills the worker, and the job is rerun elsewhere)."""
    return _IN_WORKER


def preload_workers(modules: tuple[str, ...]) -> None:
    """Have the local worker processes started from now on find ``modules`` imported already: with the
    ``forkserver`` start method the forkserver imports them once and every worker is a fork of it, so that two
    workers do not each spend a second of CPU importing NumPy, SciPy and the package (an import that fails
    there is left to the worker, as without it). Acts only before this process's forkserver has started, and
    only with that start method; the workers still start from a process that holds no FMU library."""
    context = _context()
    if context.get_start_method() == "forkserver":
        context.set_forkserver_preload(["__main__", *modules])


def _new_pool(workers: int) -> cf.ProcessPoolExecutor:
    return cf.ProcessPoolExecutor(workers, mp_context=_context(), initializer=_worker_init, initargs=(os.getpid(),))


def _kill(pool: cf.ProcessPoolExecutor) -> None:
    """Shut ``pool`` down without waiting for its jobs: SIGTERM to each worker, SIGKILL to those still there
    after KILL_GRACE seconds, every one of them reaped. (``_processes`` is the pool's own table of its worker
    processes: the standard library offers no public way to stop a running job.)"""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(KILL_GRACE)
        if p.is_alive():
            p.kill()
            p.join(KILL_GRACE)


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
        if self.workers > MAX_WORKERS:
            raise ExecutorError(f"--workers: at most {MAX_WORKERS} local worker processes, got {self.workers}")
        self.name = f"local processes ({self.workers} worker{'s' if self.workers > 1 else ''}, " \
                    f"{_context().get_start_method()})"
        self._pool = _new_pool(self.workers)
        self._futures: dict[cf.Future, Ticket] = {}
        self._jobs: dict[Ticket, tuple[Callable, Any]] = {}
        self._isolated: dict[cf.Future, tuple[Ticket, cf.ProcessPoolExecutor]] = {}
        self._backlog: deque[Ticket] = deque()
        self._attempts: dict[Ticket, int] = {}
        self._next = 0

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Ticket:
        ticket = self._next
        self._next += 1
        self._jobs[ticket] = (fn, arg)
        self._attempts[ticket] = 1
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
        _kill(self._pool)  # a broken pool's survivors would block on a result pipe that nobody reads
        self._pool = _new_pool(self.workers)

    def _isolate(self, ticket: Ticket) -> None:
        """Run job ``ticket`` again, alone in a new single-worker pool (its next attempt)."""
        fn, arg = self._jobs[ticket]
        self._attempts[ticket] += 1
        pool = _new_pool(1)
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
                    if _broken(future):
                        _kill(pool)
                        if self._attempts[ticket] < MAX_ATTEMPTS:  # killed from outside, say: once more
                            self._isolate(ticket)
                            continue
                    else:
                        pool.shutdown(wait=False)
                    return ticket, *self._finish(ticket, future)
                ticket = self._futures.pop(future)
                if not _broken(future):
                    return ticket, *self._finish(ticket, future)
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

    def _finish(self, ticket: Ticket, future: cf.Future) -> tuple[Any, BaseException | None]:
        """(value, error) of job ``ticket``'s last attempt ``future``; the job is forgotten."""
        self._jobs.pop(ticket, None)
        attempts = self._attempts.pop(ticket, 1)
        try:
            return future.result(), None
        except cf.process.BrokenProcessPool:
            return None, WorkerDied(f"the worker process died while running this job, each of the {attempts} "
                                    "times it was run (e.g. a crash inside an FMU)")
        except Exception as exc:  # noqa: BLE001
            return None, exc

    def close(self, cancel: bool = False) -> None:
        """Wait for the workers to finish and stop; with ``cancel``, kill them (see :func:`_kill`) instead."""
        for pool in [self._pool, *(pool for _, pool in self._isolated.values())]:
            if cancel:
                _kill(pool)
            else:
                pool.shutdown(wait=True)
        self._isolated.clear()
        self._futures.clear()
        self._backlog.clear()
        self._attempts.clear()


class DaskExecutor:
    """Jobs on a dask.distributed cluster: ``Client(address)``, one task per job."""

    def __init__(self, address: str) -> None:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise ExecutorError("a Dask scheduler needs dask.distributed: pip install 'cdpr-cosim[dask]'") from None
        self._client = _connect(Client, address)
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


def _connect(client_class: type, address: str, timeout: float = CONNECT_TIMEOUT):  # noqa: ANN202
    """``client_class(address)`` within ``timeout`` seconds, else ExecutorError: the connection is made in a
    daemon thread, so that a scheduler that accepts and never answers cannot hold this process."""
    outcome: dict[str, Any] = {}

    def connect() -> None:
        try:
            outcome["client"] = client_class(address, timeout=f"{timeout}s")
        except BaseException as exc:  # noqa: BLE001 - reported below
            outcome["error"] = exc

    thread = threading.Thread(target=connect, name="dask-connect", daemon=True)
    thread.start()
    thread.join(timeout + 2.0)
    if "client" in outcome:
        return outcome["client"]
    if thread.is_alive():
        raise ExecutorError(f"cannot connect to the Dask scheduler at {address} (no answer within {timeout:g} s)")
    exc = outcome.get("error")
    detail = " ".join(str(exc).split())[:200] or type(exc).__name__
    raise ExecutorError(f"cannot connect to the Dask scheduler at {address} ({detail})")


def make_executor(workers: int | None = None, scheduler: str | None = None):  # noqa: ANN201
    """A :class:`DaskExecutor` when ``scheduler`` is given, :class:`SerialExecutor` for ``workers == 0``,
    else a :class:`LocalExecutor` with ``workers`` processes (default one per core)."""
    if scheduler is not None and not scheduler.strip():
        raise UserError("--scheduler: an empty address (a Dask scheduler's, e.g. tcp://HOST:8786; leave the option "
                        "out for local worker processes)")
    if scheduler:
        return DaskExecutor(scheduler)
    if workers == 0:
        return SerialExecutor()
    return LocalExecutor(workers)


def drain(executor, tickets: dict[Ticket, Any], on_done: Callable[[Any, Any, BaseException | None], None],  # noqa: ANN001
          advance: Callable[[Any], None] | None = None) -> None:
    """Collect the submitted jobs (``tickets``: ticket -> job) as they finish: ``on_done(job, value, error)``
    for each, then ``advance(job)`` (a progress bar). A job that came back interrupted (KeyboardInterrupt: a
    Ctrl-C in a worker) is re-raised here; the caller cancels the executor."""
    while tickets:
        ticket, value, error = executor.next_done()
        job = tickets.pop(ticket)
        if isinstance(error, KeyboardInterrupt):
            raise error
        on_done(job, value, error)
        if advance is not None:
            advance(job)
