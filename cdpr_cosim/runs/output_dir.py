"""A run's output directory, written beside the old one and swapped in only when complete.

:class:`RunDirectory` checks the output path before anything runs (a file, a path under a file, a read-only
parent, a symlink loop, a name too long: :class:`OutputError`, one line), takes a lock so that a second run into
the same directory at the same time is refused, and gives a fresh staging directory ``.<name>.partial-*``
beside the target, where every file of the run is written (a new directory: nothing in it can be a symlink to
elsewhere). :meth:`RunDirectory.commit` swaps it in: the old directory is renamed aside, the new one renamed
to the target, the old one removed. Until then the target holds the previous complete run untouched; a run
that fails to write, or is killed, leaves it as it was (and at most a ``.partial-*`` directory, which names no
run). A ``.previous-*`` directory left by a crash between the two renames holds the previous run.
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import tempfile
from pathlib import Path

from cdpr_cosim.errors import UserError


class OutputError(UserError, ValueError):
    """An output path that cannot take a run's results."""


def _describe(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_output_path(shown: Path) -> Path:
    """The absolute directory that ``--out shown`` names, its parent created; :class:`OutputError` (one line) for
    a path that cannot be a run's or a study's output directory."""
    try:
        target = shown.parent.resolve(strict=False) / shown.name if shown.name else shown.resolve()
    except RuntimeError as exc:  # a symlink loop on the way
        raise OutputError(f"--out {shown}: cannot resolve the path ({exc})") from None
    if target.is_symlink():
        if not target.exists():
            raise OutputError(f"--out {shown}: a symbolic link that leads nowhere (dangling, or a loop)")
        target = target.resolve()
    if target.exists() and not target.is_dir():
        raise OutputError(f"--out {shown}: exists and is not a directory")
    for name in ("results.csv", "run.json", "summary.txt"):
        if (target / name).is_dir():
            raise OutputError(f"--out {shown}: its {name} is a directory, not a file")
    if target.parent.exists() and not target.parent.is_dir():
        raise OutputError(f"--out {shown}: {target.parent} is not a directory")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputError(f"--out {shown}: a part of {target.parent} is a file, not a directory") from None
    return target


def prepare_directory(shown: Path) -> Path:
    """A study's output directory (``--out``), checked by :func:`check_output_path`, created, and writable;
    :class:`OutputError` otherwise. Studies write their files into it in place (a census's journal resumes)."""
    try:
        target = check_output_path(Path(shown))
    except OSError as exc:
        reason = "name too long" if exc.errno == errno.ENAMETOOLONG else _describe(exc)
        raise OutputError(f"--out {shown}: cannot write there: {reason}") from None
    try:
        target.mkdir(exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {shown}: cannot create the directory: {_describe(exc)}") from None
    if not os.access(target, os.W_OK | os.X_OK):
        raise OutputError(f"--out {shown}: cannot write there: permission denied or a read-only file system")
    return target


class DirectoryLock:
    """An exclusive lock on the output directory ``target`` (a ``.<name>.lock`` file beside it, flock'ed), so
    that a second run or study into the same directory at the same time is refused (:class:`OutputError`)."""

    def __init__(self, target: Path, shown: Path | str | None = None) -> None:
        target = Path(target)
        self._file = open(target.parent / f".{target.name}.lock", "a")  # noqa: SIM115 - held until release
        try:
            fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.release()
            raise OutputError(f"--out {shown if shown is not None else target}: another run is writing into it "
                              "now") from None

    def __enter__(self) -> DirectoryLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def release(self) -> None:
        """Release the lock (the lock file stays: removing it would race)."""
        if self._file is not None:
            self._file.close()
            self._file = None


class RunDirectory:
    """The output directory ``target`` of one run (see the module docstring); use as a context manager."""

    def __init__(self, target: Path) -> None:
        self.committed = False
        self._lock: DirectoryLock | None = None
        shown = Path(target)
        try:
            self.target = check_output_path(shown)
            self._lock = DirectoryLock(self.target, shown)
        except OSError as exc:
            self._release()
            reason = "name too long" if exc.errno == errno.ENAMETOOLONG else _describe(exc)
            raise OutputError(f"--out {shown}: cannot write there: {reason}") from None
        try:
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.target.name[:80]}.partial-", dir=self.target.parent))
            umask = os.umask(0)
            os.umask(umask)
            self.path.chmod(0o777 & ~umask)  # as a directory made by mkdir, not mkdtemp's private 0700
        except OSError as exc:
            self._release()
            raise OutputError(f"--out {shown}: cannot write in {self.target.parent}: {_describe(exc)}") from None

    def __enter__(self) -> RunDirectory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def final(self, path: Path) -> Path:
        """Where a file written into the staging directory ends up after :meth:`commit`."""
        return self.target / Path(path).relative_to(self.path)

    def commit(self) -> None:
        """Swap the staging directory in for the target (see the module docstring)."""
        previous = None
        if self.target.exists():
            previous = Path(tempfile.mkdtemp(prefix=f".{self.target.name[:80]}.previous-", dir=self.target.parent))
            os.replace(self.target, previous / "run")
        os.replace(self.path, self.target)
        self.committed = True
        if previous is not None:
            shutil.rmtree(previous, ignore_errors=True)

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def close(self) -> None:
        """Remove an uncommitted staging directory and release the lock."""
        if not self.committed:
            shutil.rmtree(self.path, ignore_errors=True)
        self._release()
