"""The figure of :mod:`cdpr_cosim.analysis.recovery`: several runs that lose a cable side by side, the CoM's
height z [m], its speed [m/s] and the platform's tilt [deg] (its z axis against the vertical) against time [s],
the break marked (off-screen, Agg)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib

if "matplotlib.pyplot" not in sys.modules:  # never switch the backend of a session that already uses pyplot
    matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from cdpr_cosim.model.dynamics import tilt_angle  # noqa: E402


def plot_runs(pairs: Sequence[tuple[Path, Path]], out: Path, height: float | None = None) -> Path:
    """Draw the (scenario, run directory) pairs into the PNG ``out`` (returned); ``height`` [m] a dashed line on
    the height panel. A failed run is drawn up to the row where it diverged."""
    from cdpr_cosim.runs.metrics import diverged_row
    from cdpr_cosim.runs.results_io import read_run

    fig = Figure(figsize=(8.0, 6.0), dpi=120)
    axes = fig.subplots(3, 1, sharex=True, gridspec_kw={"left": 0.1, "right": 0.98, "bottom": 0.08, "top": 0.95,
                                                         "hspace": 0.1})
    for _, run in pairs:
        _, res = read_run(run)
        if res.status == "failed":
            k = diverged_row(res)
            res = res.head(k) if k is not None else res
        t = res.time
        pose = np.column_stack([res[f"plant.{n}"] for n in ("x", "y", "z", "alpha", "beta", "gamma")])
        speed = np.linalg.norm(np.column_stack([res[f"plant.{n}"] for n in ("vx", "vy", "vz")]), axis=1)
        label = f"{run.name} ({res.status}, to {t[-1]:g} s)"
        axes[0].plot(t, pose[:, 2], lw=0.9, label=label)
        axes[1].plot(t, speed, lw=0.9)
        axes[2].plot(t, np.degrees(tilt_angle(pose)), lw=0.9)
    if height is not None:
        axes[0].axhline(height, color="0.5", ls="--", lw=0.7)
    for ax, name in zip(axes, ("CoM height z [m]", "CoM speed [m/s]", "tilt [deg]"), strict=True):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    axes[2].set_xlabel("time [s]")
    fig.savefig(out, dpi=120)
    return out
