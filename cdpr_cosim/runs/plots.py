"""Figures of runs: the paper's figures 3-8 for one run, and overlays of several runs.

:func:`plot_run` writes ``forces.png`` (paper figs. 3 and 6), ``position.png`` (figs. 4 and 7),
``orientation.png`` (figs. 5 and 8) and ``diagnostics.png``; :func:`plot_comparison` writes overlays of several
runs. Both draw only the columns that exist and never fail on a partial run: a ``failed`` or ``interrupted``
run is drawn up to its last row, with a red vertical line at the failure time and a note saying why. Values
of a diverged run beyond a sane range (tilt beyond 1.5 x the 30 deg limit, positions far outside the room) are
clipped at the axis edge, and the figure says so.

Rendering is off-screen: the Agg backend is selected when this module is imported before pyplot, and the
figures are plain :class:`matplotlib.figure.Figure` objects (no pyplot state, no display, nothing to close).
"""

from __future__ import annotations

import math
import sys
import textwrap
from pathlib import Path

import matplotlib

if "matplotlib.pyplot" not in sys.modules:  # never switch the backend of a session that already uses pyplot
    matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from cdpr_cosim.cosim.recorder import Results  # noqa: E402
from cdpr_cosim.runs.event_marks import broken_from as _broken_from  # noqa: E402
from cdpr_cosim.runs.event_marks import mark_events as _mark_events  # noqa: E402
from cdpr_cosim.runs.metrics import (  # noqa: E402
    APPLIED_TENSIONS,
    CABLES,
    COMMANDED_TENSIONS,
    NOISE_TENSIONS,
    desired_signal,
    position_error,
    tension_columns,
)

FIGSIZE = (8.0, 4.5)  # [in]
DPI = 120
TILT_LIMIT_DEG = 30.0
TILT_CAP_DEG = 1.5 * TILT_LIMIT_DEG  # alpha, beta beyond this are clipped at the axis edge (a diverged run)
POSITION_CAP_M = (-1.0, 6.0)
LINE_WIDTH = 0.9
#: On the paper's diagonal path x = y and cables 2 and 4 carry the same tension: x and cable 2 are drawn as a
#: wide, pale band under y and cable 4, so that both curves stay visible.
HALO = {"x": 3.2, "cable 2": 3.2}
COLORS = ("C0", "C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8", "C9", "black", "0.55")  # up to 12 cables


# ------------------------------------------------------------------------------------------------- helpers

def _figure(nrows: int = 1, ncols: int = 1, height_ratios=None, sharex: bool = True):
    """A figure of FIGSIZE with fixed margins (an automatic layout engine would double the drawing time)."""
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    gridspec = {"left": 0.1, "right": 0.98, "bottom": 0.11, "top": 0.9 if ncols == 1 else 0.86,
                "hspace": 0.12 if ncols == 1 else 0.35, "wspace": 0.18}
    if height_ratios:
        gridspec["height_ratios"] = height_ratios
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False, gridspec_kw=gridspec)
    return fig, list(axes.flat)


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` (PNG at :data:`DPI`); returns ``path``."""
    fig.savefig(path, dpi=DPI)
    return path


def _finite(values) -> np.ndarray:
    """A float copy with +-inf replaced by nan (drawn as gaps)."""
    values = np.array(values, dtype=float)
    values[np.isinf(values)] = np.nan
    return values


def _positive(values) -> np.ndarray:
    """For log axes: non-positive and non-finite values become nan."""
    values = _finite(values)
    values[~(values > 0)] = np.nan
    return values


def _failure_time(results: Results) -> float | None:
    """Where a partial run stopped: its failure time, else its last recorded time; None for a completed run."""
    if results.status == "completed":
        return None
    if results.failure_time is not None and math.isfinite(results.failure_time):
        return float(results.failure_time)
    return float(results.time[-1]) if len(results.time) else 0.0


def _time_span(results_list, scenario=None) -> tuple[float, float]:
    starts = [float(r.time[0]) for r in results_list if len(r.time)]
    ends = [float(r.time[-1]) for r in results_list if len(r.time)]
    ends += [t for r in results_list if (t := _failure_time(r)) is not None]
    t0 = min(starts, default=0.0)
    t1 = max(ends, default=1.0)
    if scenario is not None:
        t1 = max(t1, float(scenario.stop_time))
    if not t1 > t0:
        t1 = t0 + 1.0
    return t0, t1


def _mark_failure(axes, results: Results, label: str = "", note_axis=None, slot: int = 0,
                  note: bool = True) -> None:
    """Red vertical line at the failure time on every axes, and a note on ``note_axis`` (the first axes)."""
    t_fail = _failure_time(results)
    if t_fail is None:
        return
    for ax in axes:
        ax.axvline(t_fail, color="red", lw=1.2, ls="-", zorder=5)
    if not note:
        return
    ax = note_axis if note_axis is not None else axes[0]
    who = f"{label}: " if label else ""
    reason = textwrap.shorten(results.reason or "", 70, placeholder="...")
    text = f"{who}{results.status} at t = {t_fail:.6g} s" + (f"\n{textwrap.fill(reason, 40)}" if reason else "")
    x0, x1 = ax.get_xlim()
    left_side = (t_fail - x0) > 0.6 * (x1 - x0)  # near the right edge: write the note left of the line
    ax.text(t_fail, 0.04 + 0.2 * slot, ("" if left_side else " ") + text + (" " if left_side else ""),
            transform=ax.get_xaxis_transform(), ha="right" if left_side else "left", va="bottom",
            color="red", fontsize="small", zorder=6,
            bbox={"facecolor": "white", "edgecolor": "red", "alpha": 0.85, "boxstyle": "round,pad=0.3"})


def _clip_ylim(ax, lo: float, hi: float) -> None:
    """Restrict the y range to [lo, hi] when the data goes beyond it, and say so on the axes."""
    y0, y1 = ax.get_ylim()
    if y0 >= lo and y1 <= hi:
        return
    ax.set_ylim(max(y0, lo), min(y1, hi))
    ax.text(0.99, 0.02, "values beyond the axis clipped", transform=ax.transAxes, ha="right", va="bottom",
            fontsize="x-small", color="0.3")


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} recorded", transform=ax.transAxes, ha="center", va="center", color="0.4")


def _style(ax, ylabel: str, xlabel: str | None = "time [s]") -> None:
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.grid(True, alpha=0.35)


def _legend(ax, **kwargs) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small", framealpha=0.9, **kwargs)


def _title(fig: Figure, title: str, what: str, results: Results | None = None) -> None:
    suffix = f" ({results.status})" if results is not None and results.status != "completed" else ""
    fig.suptitle(f"{title}: {what}{suffix}" if title else f"{what}{suffix}")


# --------------------------------------------------------------------------------------------- single run

def _zoom_inset(ax, results: Results, applied: list[str], commanded: dict[str, str]) -> None:
    """A 0.5 s zoom on cable 1's applied and commanded tension (the noise is a few N on a scale of hundreds)."""
    t = results.time
    column = applied[0]
    key = column.split(".", 1)[1]
    if len(t) < 4 or key not in commanded:
        return
    t0 = t[0] + 0.1 * (t[-1] - t[0])
    window = (t >= t0) & (t <= t0 + 0.5)
    if window.sum() < 4:
        return
    inset = ax.inset_axes([0.07, 0.56, 0.32, 0.34])
    index = int(column.rsplit("[", 1)[1].rstrip("]")) - 1  # cable i of plant.tension[i]
    inset.plot(t[window], _finite(results[column][window]), color=COLORS[index], lw=0.8)
    inset.plot(t[window], _finite(results[commanded[key]][window]), color="black", lw=1.0)
    inset.set_title(f"zoom: cable {index + 1}, applied and commanded, {t0:.3g}-{t0 + 0.5:.3g} s",
                    fontsize="x-small", pad=2)
    inset.tick_params(labelsize="x-small")
    inset.grid(True, alpha=0.35)
    inset.set_facecolor("white")


def _plot_forces(results: Results, path: Path, title: str, scenario, span) -> Path:
    t = results.time
    applied_all, commanded_all, noise_all = (tension_columns(results, family) for family in
                                             (APPLIED_TENSIONS, COMMANDED_TENSIONS, NOISE_TENSIONS))  # 4 or n
    applied = [c for c in applied_all if c in results]
    commanded = {c.split(".", 1)[1]: c for c in commanded_all if c in results}
    noise = [c for c in noise_all if c in results]
    differs = False
    if applied and commanded and len(t):
        pairs = [(results[a], results[commanded[a.split(".", 1)[1]]]) for a in applied
                 if a.split(".", 1)[1] in commanded]
        diffs = [np.abs(_finite(a) - _finite(c)) for a, c in pairs]
        differs = any(np.nanmax(d, initial=0.0) > 1e-9 for d in diffs)
    lower = bool(noise) or differs
    fig, axes = _figure(2 if lower else 1, height_ratios=[3, 1] if lower else None)
    ax = axes[0]
    ax.set_xlim(*span)
    broken = _broken_from(results, scenario)
    if applied and len(t):
        for i, column in enumerate(applied_all, start=1):
            if column in results:
                halo = HALO.get(f"cable {i}")
                values = _finite(results[column]).copy()
                if i in broken:  # a broken cable applies nothing, whatever reaches its input
                    values[t >= broken[i]] = 0.0
                ax.plot(t, values, color=COLORS[i - 1], lw=halo or LINE_WIDTH, alpha=0.45 if halo else 1.0,
                        label=f"cable {i}" + (" applied" if differs else "") + (" (broken)" if i in broken else ""))
        if differs:
            for k, column in enumerate(commanded_all):
                if column in results:
                    ax.plot(t, _finite(results[column]), color="black", lw=0.4, alpha=0.7,
                            label="commanded" if k == 0 else None)
            _zoom_inset(ax, results, applied, commanded)
    elif commanded and len(t):  # no applied tensions recorded: show what the controller asked for
        for i, column in enumerate(commanded_all, start=1):
            if column in results:
                ax.plot(t, _finite(results[column]), color=COLORS[i - 1], lw=LINE_WIDTH, label=f"cable {i} (commanded)")
    else:
        _no_data(ax, "cable tensions")
    if scenario is not None:
        ax.axhline(scenario.tension_min, color="0.3", ls="--", lw=1.0,
                   label=f"limits {scenario.tension_min:g} / {scenario.tension_max:g} N")
        ax.axhline(scenario.tension_max, color="0.3", ls="--", lw=1.0)
    _style(ax, "cable force [N]", None if lower else "time [s]")
    _legend(ax, loc="upper right", ncol=2 if differs else 3)
    if lower:
        ax2 = axes[1]
        if noise:
            for i, column in enumerate(noise_all, start=1):
                if column in results:
                    ax2.plot(t, _finite(results[column]), color=COLORS[i - 1], lw=0.4, alpha=0.7)
            _style(ax2, "noise [N]")
        else:
            for i, column in enumerate(applied_all, start=1):
                key = column.split(".", 1)[1]
                if column in results and key in commanded:
                    ax2.plot(t, _finite(results[column] - results[commanded[key]]), color=COLORS[i - 1], lw=0.6)
            _style(ax2, "appl. - cmd. [N]")
    _mark_failure(axes, results)
    _mark_events(axes, results)
    _title(fig, title, "cable forces" + (" (applied = commanded + noise)" if noise else ""), results)
    return save_figure(fig, path)


def _plot_position(results: Results, path: Path, title: str, span) -> Path:
    t = results.time
    err = position_error(results) if len(t) else None
    fig, axes = _figure(2 if err is not None else 1, height_ratios=[3, 1] if err is not None else None)
    ax = axes[0]
    ax.set_xlim(*span)
    drawn = False
    for k, axis in enumerate("xyz"):
        column = f"plant.{axis}"
        if column in results and len(t):
            halo = HALO.get(axis)
            ax.plot(t, _finite(results[column]), color=COLORS[k], lw=halo or 1.4, alpha=0.45 if halo else 1.0,
                    label=axis)
            drawn = True
    for k, axis in enumerate("xyz"):
        desired = desired_signal(results, f"{axis}_des") if len(t) else None
        if desired is not None:
            ax.plot(t, _finite(desired), color="black", ls="--", lw=0.8, label="desired" if k == 0 else None)
            drawn = True
    if not drawn:
        _no_data(ax, "position")
    else:
        _clip_ylim(ax, *POSITION_CAP_M)
    _style(ax, "position [m]", None if err is not None else "time [s]")
    _legend(ax, loc="upper left", ncol=4)
    if err is not None:
        ax2 = axes[1]
        ax2.plot(t, _positive(err * 1e3), color="C3", lw=0.7, label="|p - p_des|")
        ax2.set_yscale("log")
        _style(ax2, "error [mm]")
        _legend(ax2, loc="upper left")
    _mark_failure(axes, results)
    _mark_events(axes, results)
    _title(fig, title, "position of the end effector", results)
    return save_figure(fig, path)


def _plot_orientation(results: Results, path: Path, title: str, span) -> Path:
    t = results.time
    fig, axes = _figure()
    ax = axes[0]
    ax.set_xlim(*span)
    drawn = False
    for k, (name, symbol) in enumerate((("alpha", "\u03b1"), ("beta", "\u03b2"), ("gamma", "\u03b3"))):
        column = f"plant.{name}"
        if column in results and len(t):
            ax.plot(t, np.degrees(_finite(results[column])), color=COLORS[k], lw=1.4, label=symbol)
            drawn = True
    gamma_des = desired_signal(results, "gamma_des") if len(t) else None
    if gamma_des is not None:
        ax.plot(t, np.degrees(_finite(gamma_des)), color="black", ls="--", lw=0.8, label="\u03b3 desired")
    if not drawn:
        _no_data(ax, "orientation")
    for sign in (1, -1):
        ax.axhline(sign * TILT_LIMIT_DEG, color="red", ls=":", lw=1.2,
                   label=f"tilt limit \u00b1{TILT_LIMIT_DEG:g}\u00b0" if sign > 0 else None)
    lo, hi = -TILT_CAP_DEG, TILT_CAP_DEG
    if gamma_des is not None and np.any(np.isfinite(gamma_des)):
        lo = min(lo, float(np.degrees(np.nanmin(_finite(gamma_des)))) - 15.0)
        hi = max(hi, float(np.degrees(np.nanmax(_finite(gamma_des)))) + 15.0)
    _clip_ylim(ax, lo, hi)
    _style(ax, "angle [deg]")
    _legend(ax, loc="upper right", ncol=5)
    _mark_failure(axes, results)
    _mark_events(axes, results)
    _title(fig, title, "orientation of the end effector (\u03b1, \u03b2 not controlled)", results)
    return save_figure(fig, path)


def _plot_diagnostics(results: Results, path: Path, title: str, scenario, span) -> Path:
    t = results.time
    fig, axes = _figure(2, height_ratios=[2, 1])
    ax, ax2 = axes
    ax.set_xlim(*span)
    if "controller.condition_number" in results and len(t):
        ax.plot(t, _positive(results["controller.condition_number"]), color="C0", lw=LINE_WIDTH,
                label="condition number")
        ax.set_yscale("log")
    else:
        _no_data(ax, "condition number")
    if scenario is not None:
        ax.axhline(scenario.max_condition_number, color="red", ls="--", lw=1.0,
                   label=f"singular above {scenario.max_condition_number:g}")
        ax.set_yscale("log")
    _style(ax, "condition number [-]", None)
    _legend(ax, loc="upper left")
    flags = [(c, label, color) for c, label, color in (("controller.saturated", "saturated", "C1"),
                                                       ("controller.singular", "singular", "C3"))
             if c in results]
    if flags and len(t):
        for column, label, color in flags:
            values = _finite(results[column])
            share = np.nanmean(values > 0.5) * 100 if np.any(~np.isnan(values)) else 0.0
            ax2.fill_between(t, 0, values, step="post", color=color, alpha=0.35, lw=0)
            ax2.step(t, values, where="post", color=color, lw=LINE_WIDTH, label=f"{label} ({share:.1f} % of rows)")
        ax2.set_ylim(-0.1, 1.25)
        ax2.set_yticks([0, 1], ["no", "yes"])
    else:
        _no_data(ax2, "saturation flag")
    _style(ax2, "flag")
    _legend(ax2, loc="upper left", ncol=2)
    _mark_failure(axes, results)
    _mark_events(axes, results)
    _title(fig, title, "controller diagnostics", results)
    return save_figure(fig, path)


def plot_run(results: Results, out_dir: Path, title: str, scenario=None) -> list[Path]:
    """Write ``forces.png``, ``position.png``, ``orientation.png`` and ``diagnostics.png`` into ``out_dir``.

    ``forces.png`` shows the applied tensions ``plant.tension[i]`` (after noise, as in the paper's fig. 6),
    the commanded ones as thin black lines where they differ, the injected noise in a lower panel when it was
    recorded, and the tension limits as dashed lines when ``scenario`` is given. ``position.png``: x, y, z and
    the desired path (dashed), with the tracking error norm below. ``orientation.png``: alpha, beta, gamma
    [deg], gamma desired dashed, the +-30 deg tilt limits dotted. ``diagnostics.png``: the condition number
    of the decoupling matrix (log axis) and the saturated / singular flags. Fired scenario events are grey
    dotted lines with their number; a cable an event broke is drawn at 0 N from then on. A run whose power bonds
    have bond-work outputs (``results.info.bonds``) also gets ``energy_bonds.png``: each bond's cumulative energy
    residual (velocity side's bond work minus the force side's, cdpr_cosim.analysis.bond_audit) against time.
    Returns the paths.
    """
    from cdpr_cosim.analysis.bond_audit import audit

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    span = _time_span([results], scenario)
    paths = [
        _plot_forces(results, out_dir / "forces.png", title, scenario, span),
        _plot_position(results, out_dir / "position.png", title, span),
        _plot_orientation(results, out_dir / "orientation.png", title, span),
        _plot_diagnostics(results, out_dir / "diagnostics.png", title, scenario, span),
    ]
    audited = audit(results, results.info.bonds)
    if audited:
        paths.append(_plot_bonds(results, audited, out_dir / "energy_bonds.png", title, span))
    if "step" in results and results.info.step_control:
        from cdpr_cosim.runs.step_plot import plot_steps

        paths.append(plot_steps(results, out_dir / "step.png", title))
    return paths


def _plot_bonds(results: Results, audited: list, path: Path, title: str, span) -> Path:
    """Each audited bond's cumulative residual [J] against time, and their sum (black)."""
    fig, (ax,) = _figure()
    t = np.asarray(results.time, dtype=float)
    for a in audited:
        ax.plot(t, a.cumulative, lw=1.0, label=a.force.split(" -> ")[0])
    if len(audited) > 1:
        ax.plot(t, np.sum([a.cumulative for a in audited], axis=0), color="black", lw=1.2, label="sum")
    ax.axhline(0.0, color="grey", lw=0.6)
    ax.set_xlim(*span)
    _style(ax, "bond energy residual [J]")
    _legend(ax, loc="best")
    _title(fig, title, "power bonds: energy the coupling created (> 0) or destroyed (< 0)", results)
    return save_figure(fig, path)


# ------------------------------------------------------------------------------------------ several runs

def _mark_failures(axes, runs: dict[str, Results], note: bool = True) -> None:
    slot = 0
    for label, results in runs.items():
        if _failure_time(results) is not None:
            _mark_failure(axes, results, label=label, slot=slot, note=note)
            slot += 1


def _run_label(label: str, results: Results) -> str:
    t_fail = _failure_time(results)
    return label if t_fail is None else f"{label} ({results.status} at {t_fail:.6g} s)"


def plot_comparison(runs: dict[str, Results], out_dir: Path, stem: str = "comparison") -> list[Path]:
    """Overlay several runs (label -> results), e.g. nominal vs noise, or several exchange steps.

    Writes ``<stem>_position_error.png`` (norm of the position tracking error [mm], log axis),
    ``<stem>_tilt.png`` (alpha and beta [deg]) and ``<stem>_tensions.png`` (applied tension of cable 1..4, one
    subplot each); each run in its own colour, failed runs marked. Returns the three paths.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = dict(runs)
    span = _time_span(list(runs.values()))
    colors = {label: COLORS[k % len(COLORS)] for k, label in enumerate(runs)}
    paths = []

    # position error
    fig, axes = _figure()
    ax = axes[0]
    ax.set_xlim(*span)
    for label, results in runs.items():
        err = position_error(results) if len(results.time) else None
        if err is not None:
            ax.plot(results.time, _positive(err * 1e3), color=colors[label], lw=0.8,
                    label=_run_label(label, results))
    if not ax.lines:
        _no_data(ax, "position error")
    else:
        ax.set_yscale("log")
    _style(ax, "|p - p_des| [mm]")
    _legend(ax, loc="upper left", ncol=min(4, max(1, len(runs))))
    _mark_failures(axes, runs)
    fig.suptitle(f"{stem}: position tracking error")
    paths.append(save_figure(fig, out_dir / f"{stem}_position_error.png"))

    # tilt
    fig, axes = _figure(2)
    for ax, (name, symbol) in zip(axes, (("alpha", "\u03b1"), ("beta", "\u03b2")), strict=True):
        ax.set_xlim(*span)
        for label, results in runs.items():
            column = f"plant.{name}"
            if column in results and len(results.time):
                ax.plot(results.time, np.degrees(_finite(results[column])), color=colors[label], lw=0.8,
                        label=_run_label(label, results))
        if not ax.lines:
            _no_data(ax, symbol)
        _clip_ylim(ax, -TILT_CAP_DEG, TILT_CAP_DEG)
        _style(ax, f"{symbol} [deg]", "time [s]" if name == "beta" else None)
    _legend(axes[0], loc="upper right", ncol=min(4, max(1, len(runs))))
    _mark_failures(axes, runs, note=False)
    fig.suptitle(f"{stem}: tilt \u03b1, \u03b2 (not controlled)")
    paths.append(save_figure(fig, out_dir / f"{stem}_tilt.png"))

    # tensions
    fig, axes = _figure(2, 2)
    for ax, i, column in zip(axes, CABLES, APPLIED_TENSIONS, strict=True):
        ax.set_xlim(*span)
        for label, results in runs.items():
            source = column if column in results else COMMANDED_TENSIONS[i - 1]
            if source in results and len(results.time):
                ax.plot(results.time, _finite(results[source]), color=colors[label], lw=0.6,
                        label=_run_label(label, results))
        if not ax.lines:
            _no_data(ax, f"tension of cable {i}")
        ax.set_title(f"cable {i}", fontsize="medium")
        _style(ax, "force [N]" if i in (1, 3) else "", "time [s]" if i in (3, 4) else None)
    _legend(axes[0], loc="upper left", ncol=1)
    _mark_failures(axes, runs, note=False)
    fig.suptitle(f"{stem}: applied cable forces")
    paths.append(save_figure(fig, out_dir / f"{stem}_tensions.png"))
    return paths
