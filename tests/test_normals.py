"""The normals kernel (cdpr_cosim/cosim/normals.py) against NumPy's ``Generator.normal``, bit for bit.

Its ziggurat's common case runs in C and every other draw in NumPy's own rejection code, so a mismatch would
show in either: the draws are compared over enough samples that thousands take the rejection step (about
0.7 % of them) and a few hundred the tail of layer 0, for several seeds, streams and scales (signed zeros
included: a zero scale gives +0.0 as ``loc + scale * z`` does). Where the kernel cannot be built (no C compiler,
no ``libnpyrandom.a``) the same comparison checks NumPy's own path.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from cdpr_cosim.cosim import normals


def _numpy(seed: np.random.SeedSequence, n: int, scale: float) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, scale, n)


def test_the_kernel_is_built_where_numpy_ships_its_archive():
    import shutil

    if shutil.which("cc") is None or not normals.npyrandom_archive().is_file():
        pytest.skip("no C compiler or no libnpyrandom.a: NumPy's own draws are used")
    assert normals.kernel_available()


@pytest.mark.parametrize("scale", [1.0, 0.3, 2.5e-3, 0.0])
def test_fill_normal_is_generator_normal_bit_for_bit(scale):
    for entropy in (0, 1, 12345, 2**62 + 3):
        for child in np.random.SeedSequence([entropy, 1]).spawn(3):
            out = np.empty(200_003)
            normals.fill_normal(child, out, scale)
            assert out.tobytes() == _numpy(child, out.size, scale).tobytes()


def test_the_rejection_and_tail_draws_are_numpys():
    """Draws whose first 64-bit word NumPy rejects, found from the raw words of the same generator, are among
    the compared ones: the kernel hands those to NumPy's code and must come out equal there too."""
    seed = np.random.SeedSequence(2026)
    words = np.random.PCG64(seed).random_raw(300_000)
    idx = words & 0xFF
    assert np.count_nonzero(idx == 0) > 1000 and np.count_nonzero(idx == 1) > 1000  # tail layer, always-rejected
    out = np.empty(250_000)
    normals.fill_normal(seed, out, 1.0)
    theirs = _numpy(seed, out.size, 1.0)
    assert out.tobytes() == theirs.tobytes()
    assert np.abs(theirs).max() > 3.6  # beyond the ziggurat's base layer (r = 3.654): the tail was drawn


def test_a_shaped_output_is_filled_in_order():
    seed = np.random.SeedSequence([7, 0])
    out = np.empty((3, 5))
    normals.fill_normal(seed, out, 2.0)
    assert out.ravel().tobytes() == _numpy(seed, 15, 2.0).tobytes()


def _read_only() -> np.ndarray:
    out = np.empty(8)
    out.setflags(write=False)
    return out


@pytest.mark.parametrize("bad", [np.empty(8, dtype=np.float32), np.empty((4, 4))[:, 0], _read_only()])
def test_unusable_outputs_are_refused(bad):
    with pytest.raises(ValueError, match="C-contiguous float64"):
        normals.fill_normal(np.random.SeedSequence(1), bad)


def test_the_kernel_refuses_to_draw_before_its_tables_are_read(tmp_path):
    """A fresh copy of the library (its own static tables) refuses a fill until init has read them."""
    if not normals.kernel_available():
        pytest.skip("no kernel")
    import shutil

    copy = tmp_path / "normals_copy.so"
    shutil.copy(normals.build_library(), copy)
    lib = ctypes.CDLL(str(copy))
    lib.cdpr_normals_fill.argtypes = [ctypes.c_uint64] * 4 + [ctypes.c_double, ctypes.c_void_p, ctypes.c_long,
                                                               ctypes.c_void_p]
    out = np.zeros(4)
    assert lib.cdpr_normals_fill(1, 2, 3, 5, 1.0, out.ctypes.data, 4, None) == -1
    assert lib.cdpr_normals_init() == 0
    assert lib.cdpr_normals_fill(1, 2, 3, 5, 1.0, out.ctypes.data, -1, None) == -1
    assert lib.cdpr_normals_fill(1, 2, 3, 5, 1.0, out.ctypes.data, 4, None) == 0
    assert np.all(np.isfinite(out)) and np.any(out != 0.0)


def test_without_a_compiler_or_source_there_is_no_kernel(monkeypatch):
    """kernel_build gives None (the callers then draw with NumPy) without a C compiler or without the source."""
    from cdpr_cosim.cosim.kernel_build import build_kernel, load_kernel

    assert build_kernel("no_such_kernel") is None
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert build_kernel("normals", [normals.npyrandom_archive()]) is None
    assert load_kernel("census_scan") is None
