"""Gaussian samples of NumPy's ``Generator(PCG64(seed))``, bit for bit, from a small C kernel (kernels/normals.c).

A noisy run draws its noise up front: 80 000 standard normals for 20 s of four cables at 1 ms, about 1 ms of
CPU with ``Generator.standard_normal``, which a census pays once per seed. The kernel draws the same numbers in
about a third of that: NumPy's ziggurat with its common case inline, every other draw handed to NumPy's own
function (``random_standard_normal`` of the ``libnpyrandom.a`` that NumPy installs for C extensions), the layer
tables read out of that function at load time (the C file's comment says how). The library is built like the
native engine (the machine's C compiler, cached by source hash in the cache directory) and checked once per
process against ``Generator.standard_normal``; where it cannot be built, or that check fails, the samples come
from NumPy itself: the same numbers either way.
"""

from __future__ import annotations

import ctypes
import functools
import threading
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.kernel_build import build_kernel, load_kernel

#: the samples of the load-time check (about 50 of them take NumPy's rejection path)
CHECK_SAMPLES = 8192
_MASK = (1 << 64) - 1
#: False: always NumPy's own draws (the same numbers; for tests and comparisons)
USE_KERNEL = True
_LOCK = threading.Lock()


def npyrandom_archive() -> Path:
    """NumPy's static library of its distributions (``numpy/random/lib/libnpyrandom.a``; may be absent)."""
    return Path(np.__file__).resolve().parent / "random" / "lib" / "libnpyrandom.a"


def _inputs() -> tuple[list[Path], str]:
    archive = npyrandom_archive()
    return [archive], f"numpy {np.__version__} {archive.stat().st_size if archive.is_file() else 0}"


def build_library() -> Path | None:
    """The cached kernel library (:func:`.kernel_build.build_kernel`, linked with NumPy's archive); None where
    it cannot be built."""
    return build_kernel("normals", *_inputs())


def _numpy_fill(seed: np.random.SeedSequence, out: np.ndarray, scale: float) -> None:
    np.random.default_rng(seed).standard_normal(out=out)
    out *= scale
    out += 0.0  # normal()'s loc: turns a -0.0 into +0.0 as loc + scale * z does


def _kernel_fill(lib: ctypes.CDLL, seed: np.random.SeedSequence, out: np.ndarray, scale: float) -> None:
    pcg = np.random.PCG64(seed).state["state"]
    state, inc = pcg["state"], pcg["inc"]
    if lib.cdpr_normals_fill(state >> 64, state & _MASK, inc >> 64, inc & _MASK, float(scale),
                             out.ctypes.data, out.size, None) != 0:
        raise RuntimeError("the normals kernel refused to draw")  # not reached: checked when loaded


@functools.cache
def _library() -> ctypes.CDLL | None:
    """The kernel, loaded, initialized and checked against NumPy once per process; None where it cannot be."""
    lib = load_kernel("normals", *_inputs())
    if lib is None:
        return None
    lib.cdpr_normals_init.restype = ctypes.c_int
    lib.cdpr_normals_fill.argtypes = [ctypes.c_uint64] * 4 + [ctypes.c_double, ctypes.c_void_p, ctypes.c_long,
                                                               ctypes.c_void_p]
    lib.cdpr_normals_fill.restype = ctypes.c_int
    if lib.cdpr_normals_init() != 0:
        return None
    check = np.random.SeedSequence([20261225, 7])
    ours, theirs = np.empty(CHECK_SAMPLES), np.empty(CHECK_SAMPLES)
    _kernel_fill(lib, check, ours, 1.0)
    _numpy_fill(check, theirs, 1.0)
    return lib if ours.tobytes() == theirs.tobytes() else None


def _kernel() -> ctypes.CDLL | None:
    with _LOCK:  # one thread builds it and reads the tables out; the others wait for them
        return _library()


def kernel_available() -> bool:
    """Is the C kernel in use in this process (built, loaded and found equal to NumPy's draws)?"""
    return _kernel() is not None


def fill_normal(seed: np.random.SeedSequence, out: np.ndarray, scale: float = 1.0) -> None:
    """Fill ``out`` (a C-contiguous float64 array, any shape) with ``Generator(PCG64(seed)).normal(0.0, scale,
    out.size)``, bit for bit: NumPy's ``loc + scale * z`` of its standard normals ``z``, which is what
    ``default_rng(seed).standard_normal(out=out)`` draws, scaled in place and plus 0.0."""
    if out.dtype != np.float64 or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError("fill_normal: out must be a writeable C-contiguous float64 array")
    lib = _kernel() if USE_KERNEL else None
    if lib is None:
        _numpy_fill(seed, out, scale)
    else:
        _kernel_fill(lib, seed, out, scale)
