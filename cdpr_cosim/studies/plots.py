"""Figures of a step-size study: error vs step (log-log, with the fitted order), margins vs step.

Both take the rows of :func:`cdpr_cosim.studies.sweep.run_sweep` (one dict per run, sweep.csv's columns).
Stable runs are filled markers, unstable ones open markers; every coupling order (and seed) has its colour;
the stability boundary found by bisection is a dotted vertical line. Rendering is off-screen (Agg), like
:mod:`cdpr_cosim.runs.plots`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cdpr_cosim.runs.plots import COLORS, DPI, FIGSIZE, save_figure  # also selects the Agg backend

MARKERS = ("o", "s", "^", "D", "v")
#: margins below this are drawn at the axis edge (a diverged run's tilt of hundreds of degrees)
MARGIN_FLOOR = {"tension": -100.0, "tilt": -30.0}


def _figure(nrows: int, right: float):
    """A figure like :func:`cdpr_cosim.runs.plots._figure`, with room for a legend right of the axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(FIGSIZE[0] * 1.25, FIGSIZE[1]), dpi=DPI)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False,
                        gridspec_kw={"left": 0.08, "right": right, "bottom": 0.11, "top": 0.9, "hspace": 0.12})
    return fig, list(axes.flat)


def _groups(rows: list[dict]) -> list[tuple[str, int]]:
    seen: list[tuple[str, int]] = []
    for r in rows:
        g = (r["algorithm"], r["seed"])
        if g not in seen:
            seen.append(g)
    return seen


def _label(group: tuple[str, int], multi_seed: bool) -> str:
    return group[0] + (f", seed {group[1]}" if multi_seed else "")


def _finite_positive(values) -> np.ndarray:
    out = np.array(values, dtype=float)
    out[~(np.isfinite(out) & (out > 0))] = np.nan
    return out


def plot_error_vs_step(rows: list[dict], fits: list[dict], boundaries: list[dict], path: Path,
                       title: str = "") -> Path:
    """Max deviation from the reference and max tracking error [m] against the step [s], log-log, per group;
    the fitted line ``C H^p`` over its range, labelled with p; the boundary as a dotted line."""
    rows = [r for r in rows if r["phase"] == "sweep"]
    groups = _groups(rows)
    multi = len({g[1] for g in groups}) > 1
    fig, axes = _figure(1, right=0.7)
    ax = axes[0]
    for k, group in enumerate(groups):
        color, marker = COLORS[k % len(COLORS)], MARKERS[k % len(MARKERS)]
        g = sorted((r for r in rows if (r["algorithm"], r["seed"]) == group), key=lambda r: r["step"])
        h = np.array([r["step"] for r in g])
        stable = np.array([bool(r["stable"]) for r in g])
        dev = _finite_positive([r["max_reference_deviation_m"] for r in g])
        trk = _finite_positive([r["max_tracking_error_m"] for r in g])
        name = _label(group, multi)
        ax.plot(h, dev, color=color, lw=0.8, alpha=0.6)
        ax.plot(h[stable], dev[stable], marker, color=color, ms=5, label=f"{name}: deviation from reference")
        if (~stable).any():
            ax.plot(h[~stable], dev[~stable], marker, color=color, ms=6, mfc="none", label=f"{name}: unstable")
        ax.plot(h, trk, color=color, lw=0.8, ls="--", alpha=0.6, label=f"{name}: tracking error")
        fit = next((f for f in fits if (f["algorithm"], f["seed"]) == group), None)
        if fit and math.isfinite(fit["order"]):
            hh = np.geomspace(fit["min_step"], fit["max_step"], 20)
            ax.plot(hh, fit["constant"] * hh ** fit["order"], color="black", lw=1.6, alpha=0.5)
            ax.annotate(f"p = {fit['order']:.3f}", (hh[-1], fit["constant"] * hh[-1] ** fit["order"]),
                        textcoords="offset points", xytext=(4, -10), fontsize="small", color=color)
        b = next((b for b in boundaries if (b["algorithm"], b["seed"]) == group and b["found"]), None)
        if b:
            ax.axvline(b["largest_stable_step"], color=color, ls=":", lw=1.2,
                       label=f"{name}: largest stable {b['largest_stable_step'] * 1e3:.4g} ms")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("exchange step H [s]")
    ax.set_ylabel("max error [m]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.suptitle(f"{title}: error vs exchange step (fitted order p, black)" if title else "error vs exchange step")
    return save_figure(fig, path)


def plot_margins_vs_step(rows: list[dict], path: Path, tension_min: float, tension_max: float,
                         tilt_limit_deg: float, title: str = "") -> Path:
    """Tension margins (lowest applied - tension_min, tension_max - highest applied) [N] and the tilt margin
    (limit - max |alpha|, |beta|) [deg] against the step, log x axis; below zero the limit was crossed."""
    rows = [r for r in rows if r["phase"] == "sweep"]
    groups = _groups(rows)
    multi = len({g[1] for g in groups}) > 1
    fig, axes = _figure(2, right=0.78)
    for k, group in enumerate(groups):
        color, marker = COLORS[k % len(COLORS)], MARKERS[k % len(MARKERS)]
        g = sorted((r for r in rows if (r["algorithm"], r["seed"]) == group), key=lambda r: r["step"])
        h = np.array([r["step"] for r in g])
        stable = np.array([bool(r["stable"]) for r in g])
        low = np.array([r["tension_applied_min_N"] for r in g], dtype=float) - tension_min
        high = tension_max - np.array([r["tension_applied_max_N"] for r in g], dtype=float)
        tilt = tilt_limit_deg - np.array([r["max_tilt_deg"] for r in g], dtype=float)
        name = _label(group, multi)
        for ax, series, floor in ((axes[0], ((low, "-", "lower"), (high, "--", "upper")), MARGIN_FLOOR["tension"]),
                                  (axes[1], ((tilt, "-", "tilt"),), MARGIN_FLOOR["tilt"])):
            for values, ls, what in series:
                v = np.maximum(np.where(np.isfinite(values), values, floor), floor)
                ax.plot(h, v, color=color, ls=ls, lw=0.8, alpha=0.7, label=f"{name}: {what}")
                ax.plot(h[stable], v[stable], marker, color=color, ms=4)
                if (~stable).any():
                    ax.plot(h[~stable], v[~stable], marker, color=color, ms=5, mfc="none")
    for ax, ylabel in ((axes[0], "tension margin [N]"), (axes[1], "tilt margin [deg]")):
        ax.axhline(0.0, color="red", lw=1.0)
        ax.set_xscale("log")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    axes[1].set_xlabel("exchange step H [s] (open markers: unstable; values below the axis clipped)")
    fig.suptitle(f"{title}: margins to the tension limits [{tension_min:g}, {tension_max:g}] N and the "
                 f"{tilt_limit_deg:g} deg tilt limit" if title else "margins vs exchange step", fontsize="medium")
    return save_figure(fig, path)


def plot_growth_vs_step(rows: list[dict], boundaries: list[dict], asymptotic: list[dict], path: Path,
                        hold_span: float, title: str = "") -> Path:
    """The growth rate of the linearized loop, ln(predicted growth per second) [1/s], against the step [s],
    log-log, per coupling order (a line: :mod:`cdpr_cosim.studies.linear`), and the runs' measured rate
    ln(sway_growth) / ``hold_span`` (markers; ``hold_span`` [s]: the time between the centres of the first and
    the last quarter of the hold, which ``sway_growth`` compares; rates <= 0, decaying sway, are left out);
    the finite-horizon boundaries dotted, the asymptotic ones dashed."""
    rows = [r for r in rows if r["phase"] == "sweep"]
    groups = _groups(rows)
    multi = len({g[1] for g in groups}) > 1
    fig, axes = _figure(1, right=0.7)
    ax = axes[0]
    positive = False  # any growth rate > 0 to draw (a log axis needs one)
    for k, algorithm in enumerate(dict.fromkeys(g[0] for g in groups)):
        color = COLORS[k % len(COLORS)]
        pred = sorted({(r["step"], r.get("predicted_growth_per_s", math.nan)) for r in rows
                       if r["algorithm"] == algorithm})
        h = np.array([p[0] for p in pred])
        with np.errstate(divide="ignore", invalid="ignore"):
            rate = _finite_positive(np.log(np.array([p[1] for p in pred], dtype=float)))
        ax.plot(h, rate, color=color, lw=1.4, label=f"{algorithm}: linearized loop (predicted)")
        positive = positive or bool(np.isfinite(rate).any())
        for j, group in enumerate(g for g in groups if g[0] == algorithm):
            g = sorted((r for r in rows if (r["algorithm"], r["seed"]) == group), key=lambda r: r["step"])
            hs = np.array([r["step"] for r in g])
            stable = np.array([bool(r["stable"]) for r in g])
            with np.errstate(divide="ignore", invalid="ignore"):
                measured = _finite_positive(np.log(np.array([r["sway_growth"] for r in g], dtype=float)) / hold_span)
            marker = MARKERS[j % len(MARKERS)]
            positive = positive or bool(np.isfinite(measured).any())
            ax.plot(hs[stable], measured[stable], marker, color=color, ms=5,
                    label=f"{_label(group, multi)}: measured sway growth")
            if (~stable).any():
                ax.plot(hs[~stable], measured[~stable], marker, color=color, ms=6, mfc="none",
                        label=f"{_label(group, multi)}: measured, unstable run")
        for b in boundaries:
            if b["algorithm"] == algorithm and b["found"] and b["seed"] == groups[0][1]:
                ax.axvline(b["largest_stable_step"], color=color, ls=":", lw=1.2,
                           label=f"{algorithm}: finite-horizon boundary {b['largest_stable_step'] * 1e3:.4g} ms")
        for a in asymptotic:
            if a["algorithm"] == algorithm and a["found"]:
                ax.axvline(a["largest_stable_step"], color=color, ls="--", lw=1.2,
                           label=f"{algorithm}: asymptotic boundary {a['largest_stable_step'] * 1e3:.4g} ms")
    ax.set_xscale("log")
    if positive:
        ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "no positive growth rate: every perturbation decays at every step", ha="center",
                va="center", transform=ax.transAxes, fontsize="small")
    ax.set_xlabel("exchange step H [s] (open markers: unstable runs)")
    ax.set_ylabel("growth rate ln(growth per second) [1/s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    text = f"growth of a perturbation at the hold point vs exchange step (measured: ln(sway growth) / {hold_span:g} s)"
    fig.suptitle(f"{title}: {text}" if title else text, fontsize="medium")
    return save_figure(fig, path)
