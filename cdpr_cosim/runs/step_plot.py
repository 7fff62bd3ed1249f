"""step.png: the exchange step an adaptive run (``[run] step_control``) took against time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from cdpr_cosim.cosim.recorder import Results  # noqa: E402


def plot_steps(results: Results, path: Path, title: str) -> Path:
    """The ``step`` column [s] (the step that ended at each row) against the row's time, log scale, with the
    step control's min_step and max_step dashed and the counts of accepted and rejected steps in the title."""
    record = results.info.step_control or {}
    settings = record.get("settings", {})
    t = np.asarray(results.time, dtype=float)[1:]
    h = np.asarray(results["step"], dtype=float)[1:]
    fig = Figure(figsize=(9.0, 4.0), dpi=110)
    ax = fig.subplots(gridspec_kw={"left": 0.1, "right": 0.98, "bottom": 0.13, "top": 0.86})
    ax.step(t, h * 1e3, where="post", lw=0.9, color="tab:blue", label="exchange step")
    for key in ("min_step", "max_step"):
        if key in settings:
            ax.axhline(settings[key] * 1e3, color="grey", ls="--", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("exchange step H [ms]")
    ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"{title}: step control \"{record.get('method', '?')}\", {record.get('accepted', len(h))} "
                 f"steps accepted, {record.get('rejected', 0)} rejected, {record.get('at_min_step', 0)} at "
                 "min_step over the tolerance", fontsize=9)
    fig.savefig(path)
    return Path(path)
