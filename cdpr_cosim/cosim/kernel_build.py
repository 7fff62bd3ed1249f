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


def build_library(source: Path, name: str, cflags: Sequence[str], inputs: Sequence[Path] = (),
                  stamp: str = "") -> Path | None:
    """The cached shared library ``<name>-<key>.so`` of the C file ``source`` compiled with ``cflags`` (then
    ``$CDPR_COSIM_EXTRA_CFLAGS``) and linked with the files ``inputs`` (e.g. a static library; ``stamp`` names
    what else the build depends on), the key the hash of all of these; compiled first where no verified entry
    exists. None without a compiler, the source or an input, when the compiler fails, or with an unusable cache
    (a full disk): the caller then computes without it. The native engine's executor (:mod:`.native`) and the
    kernels (:func:`build_kernel`) are built by it."""
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None or not source.is_file() or not all(Path(p).is_file() for p in inputs):
        return None
    flags = (*cflags, *extra_cflags())  # $CDPR_COSIM_EXTRA_CFLAGS: the sanitizers of .ci/sanitize_native.sh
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
    except OSError:
        return None


def build_kernel(name: str, inputs: Sequence[Path] = (), stamp: str = "") -> Path | None:
    """The cached library of ``kernels/<name>.c`` (:func:`build_library` with :data:`CFLAGS`)."""
    return build_library(KERNELS / f"{name}.c", name, CFLAGS, inputs, stamp)


def load_kernel(name: str, inputs: Sequence[Path] = (), stamp: str = "") -> ctypes.CDLL | None:
    """:func:`build_kernel`'s library loaded (None where it cannot be built or loaded)."""
    path = build_kernel(name, inputs, stamp)
    if path is None:
        return None
    try:
        return ctypes.CDLL(str(path))
    except OSError:
        return None
