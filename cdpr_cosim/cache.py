"""The cache of built artefacts (FMU archives, the native plan executor): ``$CDPR_COSIM_CACHE``, else
``~/.cache/cdpr-cosim``.

Entries are named by the hash of what they are built from. An entry is installed atomically (written to a
temporary file in the cache directory itself, flushed, renamed over the name) and then sealed with a
``<name>.sha256`` file holding the SHA-256 of its content. :func:`verified` trusts an entry only when its seal
matches, so an entry truncated by a full disk, a crash between the two writes, or any later damage is rebuilt,
never loaded.

What is built (an FMU, the native loop, an exported archive) is built in a private directory
(:func:`build_dir`) on the file system it is delivered to: the cache directory, or the export's own directory,
never the system's temporary directory; the compiler's own temporary files (.s, .o) go there too
(:func:`run_compiler` sets TMPDIR). The directory is removed on the way out, whatever the way: an error (a full
disk), Ctrl-C, SIGTERM (:func:`sigterm_as_interrupt`, for the command line), and one left by a process that was
killed outright is removed by the next build beside it. ``$CDPR_COSIM_EXTRA_CFLAGS`` (:func:`extra_cflags`) adds
compiler flags to every such build and to its entry's hash (the sanitizer check .ci/sanitize_native.sh).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shlex
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from cdpr_cosim.errors import UserError

#: the name of a private build directory: BUILD_PREFIX + "<pid>-" + random + BUILD_SUFFIX
BUILD_PREFIX = ".cdpr-build-"
BUILD_SUFFIX = ".tmp"
#: [s] how long the compiler's processes get to be gone after SIGKILL, when a build is interrupted
KILL_WAIT = 5.0
#: the compilers running now (see kill_compilers)
_RUNNING: set[subprocess.Popen] = set()
_RUNNING_LOCK = threading.Lock()


class CacheError(UserError, OSError):
    """The cache directory cannot be used (it is a file, or not writable)."""


def cache_dir() -> Path:
    """The cache directory (not created here)."""
    return Path(os.environ.get("CDPR_COSIM_CACHE", Path.home() / ".cache" / "cdpr-cosim"))


#: the environment variable of :func:`extra_cflags`
EXTRA_CFLAGS = "CDPR_COSIM_EXTRA_CFLAGS"


def extra_cflags() -> tuple[str, ...]:
    """The flags in ``$CDPR_COSIM_EXTRA_CFLAGS`` (shell words; none when it is unset or empty), appended to the
    compiler's default flags of every library built at run time, the FMUs and the native plan executor, and part
    of every cache key: e.g. ``-fsanitize=address,undefined`` for .ci/sanitize_native.sh (a library built so
    needs the sanitizer's runtime loaded first). CacheError when the value cannot be split into words."""
    try:
        return tuple(shlex.split(os.environ.get(EXTRA_CFLAGS, "")))
    except ValueError as exc:
        raise CacheError(f"{EXTRA_CFLAGS}: {exc}") from None


def ensure_cache_dir() -> Path:
    """The cache directory, created if needed; CacheError (one line, naming it) when it cannot be."""
    path = cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CacheError(f"cache directory {path} (CDPR_COSIM_CACHE): {exc.strerror or exc}") from None
    if not path.is_dir():
        raise CacheError(f"cache directory {path} (CDPR_COSIM_CACHE) is not a directory")
    return path


def _seal(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def install(data: bytes, target: Path) -> Path:
    """Put ``data`` into the cache as ``target`` (atomically) and seal it; returns ``target``."""
    _write_atomic(target, data)
    _write_atomic(_seal(target), hashlib.sha256(data).hexdigest().encode())
    return target


def verified(target: Path) -> bool:
    """Is ``target`` a complete, sealed cache entry whose content still matches its seal?"""
    try:
        expected = _seal(target).read_bytes().strip().decode()
        return hashlib.sha256(target.read_bytes()).hexdigest() == expected
    except (OSError, UnicodeDecodeError):
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: someone else's process
        return True
    return True


def _remove_orphans(near: Path) -> None:
    """Remove the build directories in ``near`` whose process is gone (killed before it could clean up)."""
    try:
        entries = list(near.glob(f"{BUILD_PREFIX}*{BUILD_SUFFIX}"))
    except OSError:
        return
    for entry in entries:
        pid = entry.name[len(BUILD_PREFIX):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            shutil.rmtree(entry, ignore_errors=True)


@contextlib.contextmanager
def build_dir(near: Path | None = None) -> Iterator[Path]:
    """A new private directory in ``near`` (default: the system's temporary directory) to build in, removed
    with everything in it when the block ends, however it ends; directories that killed processes left in
    ``near`` are removed first. OSError when it cannot be made (a full disk, no write permission)."""
    parent = Path(near) if near is not None else Path(tempfile.gettempdir())
    _remove_orphans(parent)
    path = Path(tempfile.mkdtemp(prefix=f"{BUILD_PREFIX}{os.getpid()}-", suffix=BUILD_SUFFIX, dir=parent))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def run_compiler(command: Sequence[str], scratch: Path) -> subprocess.CompletedProcess:
    """Run ``command`` (a C compiler) with its temporary files in the directory ``scratch`` (TMPDIR: gcc and
    clang put their .s and .o files there), in a process group of its own. If this process is interrupted
    while it runs (Ctrl-C, SIGTERM as KeyboardInterrupt), the whole group (driver, cc1, as, ld) is killed and
    gone before the exception goes on, so that nothing writes into ``scratch`` once it is removed."""
    env = {**os.environ, "TMPDIR": str(scratch), "TMP": str(scratch), "TEMP": str(scratch)}
    proc = subprocess.Popen(list(command), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    with _RUNNING_LOCK:
        _RUNNING.add(proc)
    try:
        out, err = proc.communicate()
    except BaseException:
        _kill_group(proc)
        raise
    finally:
        with _RUNNING_LOCK:
            _RUNNING.discard(proc)
    return subprocess.CompletedProcess(list(command), proc.returncode, out, err)


def kill_compilers() -> None:
    """Kill every compiler that :func:`run_compiler` runs now, in any thread (an export that builds in
    threads, interrupted in the main one): their builds then fail at once and clean up after themselves."""
    with _RUNNING_LOCK:
        running = list(_RUNNING)
    for proc in running:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)


def _kill_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(Exception):
        proc.wait(timeout=KILL_WAIT)
    for pipe in (proc.stdout, proc.stderr):
        with contextlib.suppress(Exception):
            pipe.close()
    deadline = time.monotonic() + KILL_WAIT
    while time.monotonic() < deadline:  # the driver's children too (reparented, reaped by init)
        try:
            os.killpg(proc.pid, 0)
        except (ProcessLookupError, PermissionError):
            return
        time.sleep(0.01)


def interrupt_handler(signum, frame) -> None:  # noqa: ANN001
    """A signal handler that raises KeyboardInterrupt (SIGTERM as a Ctrl-C)."""
    raise KeyboardInterrupt


@contextlib.contextmanager
def sigterm_as_interrupt(after: object | None = None) -> Iterator[None]:
    """While the block runs, SIGTERM raises KeyboardInterrupt (in the main thread, when nothing else handles
    SIGTERM), so that the ``finally`` clauses of a build remove what it wrote before the process ends; the
    previous handling is back afterwards, or ``after`` (``signal.SIG_IGN`` for a process that ends next, so
    that a late signal cannot kill it once the work is done). For the command line (``build``, ``export``): a
    library's caller, or a sweep's worker (which must die of SIGTERM), keeps its own."""
    installed = False
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, interrupt_handler)
        installed = True
    try:
        yield
    finally:
        if installed:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if after is None else after)
