"""The cache of built artefacts (FMU archives, the native plan executor): ``$CDPR_COSIM_CACHE``, else
``~/.cache/cdpr-cosim``.

Entries are named by the hash of what they are built from. An entry is installed atomically (written to a
temporary file in the cache directory itself, flushed, renamed over the name) and then sealed with a
``<name>.sha256`` file holding the SHA-256 of its content. :func:`verified` trusts an entry only when its seal
matches, so an entry truncated by a full disk, a crash between the two writes, or any later damage is rebuilt,
never loaded.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from cdpr_cosim.errors import UserError


class CacheError(UserError, OSError):
    """The cache directory cannot be used (it is a file, or not writable)."""


def cache_dir() -> Path:
    """The cache directory (not created here)."""
    return Path(os.environ.get("CDPR_COSIM_CACHE", Path.home() / ".cache" / "cdpr-cosim"))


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
