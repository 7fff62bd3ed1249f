"""Small C kernels beside the native engine (cdpr_cosim/cosim/kernels/*.c): built on first use, cached, loaded.

A kernel is built like the native engine (:mod:`.native`): the machine's C compiler (with
``$CDPR_COSIM_EXTRA_CFLAGS`` after its own flags), the library cached by the hash of its source, flags and further
inputs in the cache directory, compiled in a private directory there.
Without a compiler (or with an unusable cache) there is no kernel, and its caller computes the same numbers
in NumPy.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from cdpr_cosim.cache import build_dir, cache_dir, ensure_cache_dir, extra_cflags, install, run_compiler, verified

KERNELS = Path(__file__).resolve().parent / "kernels"
#: -ffp-contract=off: every product and sum rounded on its own, as NumPy's separate operations round them
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-ffp-contract=off", "-Wall", "-Wextra",
          "-Werror")


def build_kernel(name: str, inputs: Sequence[Path] = (), stamp: str = "") -> Path | None:
    """The cached library of ``kernels/<name>.c`` (linked with the files ``inputs``, e.g. a static library;
    ``stamp`` names what else the build depends on), compiled first where no verified entry exists; None
    without a compiler, the source or an input."""
    cc = os.environ.get("CC", "cc")
    source = KERNELS / f"{name}.c"
    if shutil.which(cc) is None or not source.is_file() or not all(Path(p).is_file() for p in inputs):
        return None
    flags = (*CFLAGS, *extra_cflags())  # $CDPR_COSIM_EXTRA_CFLAGS: the sanitizers of .ci/sanitize_native.sh
    extra = " ".join([cc, *flags, *map(str, inputs), stamp])
    key = hashlib.sha256(source.read_bytes() + extra.encode()).hexdigest()[:20]
    target = cache_dir() / f"{name}-{key}.so"
    if verified(target):
        return target
    try:  # compiled in a private directory in the cache (the compiler's temporary files too), removed after
        with build_dir(ensure_cache_dir()) as tmp:
            out = tmp / f"{name}.so"
            result = run_compiler([cc, *flags, str(source), *map(str, inputs), "-lm", "-o", str(out)], tmp)
            if result.returncode != 0:
                return None
            return install(out.read_bytes(), target)
    except OSError:  # an unusable cache, a full disk: no kernel
        return None


def load_kernel(name: str, inputs: Sequence[Path] = (), stamp: str = "") -> ctypes.CDLL | None:
    """:func:`build_kernel`'s library loaded (None where it cannot be built or loaded)."""
    path = build_kernel(name, inputs, stamp)
    if path is None:
        return None
    try:
        return ctypes.CDLL(str(path))
    except OSError:
        return None
