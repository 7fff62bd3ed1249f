"""Where built artefacts (FMU archives, the native plan executor) are cached: ``$CDPR_COSIM_CACHE``, else
``~/.cache/cdpr-cosim``. Entries are named by the hash of what they are built from."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """The cache directory (not created here)."""
    return Path(os.environ.get("CDPR_COSIM_CACHE", Path.home() / ".cache" / "cdpr-cosim"))
