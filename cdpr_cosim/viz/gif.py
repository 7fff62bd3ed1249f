"""The fast renderer's GIF: a palette made once, each frame the box of what changed (unchanged pixels
transparent), drawn by up to two forked processes in order; the same bytes whatever the number of processes.
Used by :func:`cdpr_cosim.viz.animate.animate`."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cdpr_cosim.viz.raster import FastScene
from cdpr_cosim.viz.scene import FAIL_COLOR, MAX_COLOR, SLACK_COLOR, Scene


def palette_image(first: np.ndarray, scene: Scene):  # noqa: ANN202
    """A 'P' image whose palette covers the first frame, the tension colours and the marking colours."""
    from matplotlib.colors import to_rgb
    from PIL import Image

    h, w = first.shape[:2]
    ramp = np.array([scene.cmap(v)[:3] for v in np.linspace(0.0, 1.0, 48)])
    marks = np.array([to_rgb(c) for c in (SLACK_COLOR, MAX_COLOR, FAIL_COLOR, "C1", "navy", "white", "black")])
    swatches = (np.vstack([ramp, marks]) * 255).round().astype(np.uint8)
    block = np.repeat(np.repeat(swatches[None, :, :], 24, axis=0), max(1, w // len(swatches)) + 1, axis=1)[:, :w]
    composite = np.vstack([first[:, :, :3], block])
    return Image.fromarray(composite).quantize(colors=255, method=Image.Quantize.MEDIANCUT)


TRANSPARENT = 255  # the GIF palette index of "unchanged since the previous frame" (the palette has 255 colours)
#: frames per job of a parallel GIF (each job also draws the frame before its first, its reference)
GIF_CHUNK = 48


def gif_workers(frames: int) -> int:
    """How many processes draw a GIF of ``frames`` frames: 1 below 100 frames, where ``fork`` is not available
    or in a daemonic process (a pool's worker, which may not start processes), else up to 2 (the cores this
    machine has, at most 2)."""
    import multiprocessing

    if (frames < 100 or "fork" not in multiprocessing.get_all_start_methods()
            or multiprocessing.current_process().daemon):
        return 1
    return max(1, min(2, os.cpu_count() or 1))


def _gif_header(width: int, height: int, palette: list[int]) -> bytes:
    """GIF89a, a 256-entry global colour table, loop forever."""
    table = bytes(palette[:768]) + bytes(768 - min(768, len(palette)))
    return (b"GIF89a" + width.to_bytes(2, "little") + height.to_bytes(2, "little") + bytes([0xF7, 0, 0]) + table
            + b"!\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00")


def _gif_block(frame: np.ndarray, prev: np.ndarray | None, delay_ms: int) -> bytes:
    """One GIF frame (graphic control extension, image descriptor, LZW data) of the palette indices ``frame``
    (h, w): the bounding box of what changed since ``prev``, unchanged pixels transparent, left in place."""
    from PIL import GifImagePlugin, Image

    if prev is None:
        return b"".join(GifImagePlugin.getdata(Image.fromarray(frame, "L"), (0, 0), duration=delay_ms, disposal=1))
    changed = frame != prev
    rows = np.flatnonzero(changed.any(axis=1))
    if rows.size == 0:  # nothing moved: one transparent pixel keeps the frame (and its duration)
        x0 = y0 = 0
        box = np.full((1, 1), TRANSPARENT, dtype=np.uint8)
    else:
        y0, y1 = int(rows[0]), int(rows[-1]) + 1
        cols = np.flatnonzero(changed[y0:y1].any(axis=0))
        x0, x1 = int(cols[0]), int(cols[-1]) + 1
        box = np.where(changed[y0:y1, x0:x1], frame[y0:y1, x0:x1], np.uint8(TRANSPARENT))
    return b"".join(GifImagePlugin.getdata(Image.fromarray(np.ascontiguousarray(box), "L"), (x0, y0),
                                           duration=delay_ms, disposal=1, transparency=TRANSPARENT))


def _indices(scene: FastScene, palette, k: int, failed_here: bool) -> np.ndarray:  # noqa: ANN001
    from PIL import Image

    return np.asarray(scene.draw(k, failed_here).quantize(palette=palette, dither=Image.Dither.NONE))


def _gif_blocks(scene: FastScene, rows: np.ndarray, failed_last: bool, palette, delay_ms: int,  # noqa: ANN001
                lo: int, hi: int) -> list[bytes]:
    """The GIF blocks of frames lo .. hi - 1 (frame lo - 1 drawn again as the reference of frame lo)."""
    last = len(rows) - 1
    prev = _indices(scene, palette, int(rows[lo - 1]), failed_last and lo - 1 == last) if lo > 0 else None
    out = []
    for j in range(lo, hi):
        frame = _indices(scene, palette, int(rows[j]), failed_last and j == last)
        out.append(_gif_block(frame, prev, delay_ms))
        prev = frame
    return out


_FORKED: dict = {}  # what a forked GIF worker draws from (set in the parent before the pool starts)


def _worker_init(owner: int) -> None:
    """A GIF worker: Ctrl-C and SIGTERM are the parent's business (it ends the pool); the worker ends when the
    parent is gone (killed with SIGKILL, say: :func:`~cdpr_cosim.studies.executors.watch_owner`)."""
    import signal

    from cdpr_cosim.studies.executors import watch_owner

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    watch_owner(owner)


def _gif_chunk(bounds: tuple[int, int]) -> list[bytes]:
    f = _FORKED
    return _gif_blocks(f["scene"], f["rows"], f["failed_last"], f["palette"], f["delay"], *bounds)


def write_fast_gif(scene: FastScene, rows: np.ndarray, failed_last: bool, path: Path, fps: float,
                    on_frames: Callable[[int], None], workers: int | None = None) -> None:
    """The GIF, streamed: a palette made from the first frame (as the matplotlib writer makes it), each frame
    the box of what changed, drawn by ``workers`` forked processes (default :func:`gif_workers`) in order;
    the file is the same byte for byte whatever the number of workers."""
    import multiprocessing

    first = scene.rgb(int(rows[0]), failed_last and len(rows) == 1)
    palette = palette_image(first, scene.scene)
    delay = max(10, round(1000.0 / fps))
    n = len(rows)
    workers = gif_workers(n) if workers is None else max(1, int(workers))
    chunks = [(lo, min(n, lo + GIF_CHUNK)) for lo in range(0, n, GIF_CHUNK)]
    h, w = first.shape[:2]
    pool = None
    if workers > 1:
        _FORKED.update(scene=scene, rows=rows, failed_last=failed_last, palette=palette, delay=delay)
        try:
            pool = multiprocessing.get_context("fork").Pool(workers, initializer=_worker_init,
                                                            initargs=(os.getpid(),))
        except OSError:  # no processes to be had (a limit): one process draws it all
            _FORKED.clear()
    try:
        with open(path, "wb") as fh:
            fh.write(_gif_header(w, h, palette.getpalette() or []))
            if pool is None:
                for lo, hi in chunks:
                    fh.writelines(_gif_blocks(scene, rows, failed_last, palette, delay, lo, hi))
                    on_frames(hi - lo)
            else:
                for (lo, hi), blocks in zip(chunks, pool.imap(_gif_chunk, chunks), strict=True):
                    fh.writelines(blocks)
                    on_frames(hi - lo)
            fh.write(b";")
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
        _FORKED.clear()
