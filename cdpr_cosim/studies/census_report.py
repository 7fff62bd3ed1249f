"""What a noise census reports: per scenario and outcome class the probability with its 95 % Wilson interval,
the seeds of each class, the distribution of the failure times and of the residual sway; as census.md,
census.json and three figures (outcome fractions with their intervals, failure-time histogram, sway
distribution), every scenario of the census side by side.

The Wilson score interval of k successes in n trials at z (1.96 for 95 %) is
``(p + z^2/2n -+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)`` with p = k / n: unlike the normal
approximation it stays within [0, 1] and is not empty at k = 0 or k = n (there its upper or lower end is
n / (n + z^2) away from the observed 0 or 1).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cdpr_cosim.studies.census_runner import OUTCOMES, CensusCriteria

#: z of a two-sided 95 % interval: the 0.975 quantile of the standard normal distribution
Z95 = 1.959963984540054
#: seeds listed per class in census.md (census.json and census.csv have them all)
MD_SEEDS = 40


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval (low, high) of the probability of an event seen ``k`` times in ``n`` trials;
    (nan, nan) for n = 0."""
    if n <= 0:
        return math.nan, math.nan
    p = k / n
    denominator = 1.0 + z * z / n
    center = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denominator
    # at k = 0 (k = n) the end is 0 (1) exactly, not a rounding error away from it
    return (0.0 if k == 0 else max(0.0, center - half)), (1.0 if k == n else min(1.0, center + half))


def _quantiles(values: list[float]) -> dict:
    """count, min, quartiles, max of the finite values (nan where there are none)."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if not v.size:
        return {"count": 0, "min": math.nan, "q25": math.nan, "median": math.nan, "q75": math.nan, "max": math.nan}
    q = np.quantile(v, [0.25, 0.5, 0.75])
    return {"count": int(v.size), "min": float(v.min()), "q25": float(q[0]), "median": float(q[1]),
            "q75": float(q[2]), "max": float(v.max())}


def scenario_summary(rows: list[dict]) -> dict:
    """The statistics of one scenario's rows: per class its count, probability, 95 % Wilson interval and
    seeds; the failure times [s] of the runs that fail; the residual sway over the hold window [deg] of the
    runs that complete."""
    n = len(rows)
    classes = {}
    for name in OUTCOMES:
        seeds = sorted(r["seed"] for r in rows if r["outcome"] == name)
        low, high = wilson_interval(len(seeds), n)
        classes[name] = {"count": len(seeds), "probability": len(seeds) / n if n else math.nan,
                         "interval95": [low, high], "seeds": seeds}
    failures = [r["failure_time_s"] for r in rows if r["outcome"] == "fails"]
    sway = [r["sway_final_window_deg"] for r in rows if r["outcome"] != "fails"]
    return {"runs": n, "classes": classes, "failure_time_s": _quantiles(failures),
            "sway_final_window_deg": _quantiles(sway)}


def _seeds_text(seeds: list[int]) -> str:
    shown = ", ".join(str(s) for s in seeds[:MD_SEEDS])
    return shown + (f", ... ({len(seeds) - MD_SEEDS} more in census.csv)" if len(seeds) > MD_SEEDS else "")


def markdown(summaries: dict[str, dict], criteria: CensusCriteria, seeds: range, timing: str) -> str:
    """census.md: the outcome table (scenarios side by side), the distributions and the seeds of each class."""
    names = list(summaries)
    lines = [f"# Noise census: seeds {seeds.start}..{seeds.stop - 1} ({len(seeds)} runs per scenario)", "",
             f"Criteria: {criteria.describe()}.", "",
             "| outcome | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for name in OUTCOMES:
        cells = []
        for s in summaries.values():
            c = s["classes"][name]
            low, high = c["interval95"]
            cells.append(f"{c['count']} of {s['runs']}: {c['probability']:.3f} [{low:.3f}, {high:.3f}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    for key, label, unit in (("failure_time_s", "failure time (runs that fail)", "s"),
                             ("sway_final_window_deg", f"residual sway over the last {criteria.sway_window_s:g} s "
                                               "(runs that complete)", "deg")):
        cells = []
        for s in summaries.values():
            q = s[key]
            cells.append("-" if not q["count"] else
                         f"{q['min']:.4g} / {q['q25']:.4g} / {q['median']:.4g} / {q['q75']:.4g} / {q['max']:.4g}")
        lines.append(f"| {label}: min / q25 / median / q75 / max [{unit}] | " + " | ".join(cells) + " |")
    lines += ["", "Probabilities with their 95 % Wilson score intervals. Any run is reproduced by "
              "`cdpr-cosim run SCENARIO --seed S`.", ""]
    for scenario, s in summaries.items():
        lines.append(f"## {scenario}: seeds of each class")
        lines.append("")
        for name in OUTCOMES:
            lines.append(f"- {name}: {_seeds_text(s['classes'][name]['seeds']) or '-'}")
        lines.append("")
    lines += [timing, ""]
    return "\n".join(lines)


def plot_census(summaries: dict[str, dict], rows: list[dict], criteria: CensusCriteria, out_dir: Path) -> list[Path]:
    """census_outcomes.png, census_failure_times.png, census_sway.png in ``out_dir``."""
    from matplotlib.figure import Figure

    from cdpr_cosim.runs.plots import COLORS, DPI, FIGSIZE, save_figure  # also selects the Agg backend

    names = list(summaries)
    out_dir = Path(out_dir)
    files = []

    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    ax = fig.subplots()
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(OUTCOMES))
    for i, name in enumerate(names):
        c = summaries[name]["classes"]
        p = np.array([c[o]["probability"] for o in OUTCOMES])
        lo = np.array([c[o]["interval95"][0] for o in OUTCOMES])
        hi = np.array([c[o]["interval95"][1] for o in OUTCOMES])
        yerr = [np.maximum(p - lo, 0.0), np.maximum(hi - p, 0.0)]
        ax.bar(x + (i - (len(names) - 1) / 2) * width, p, width, yerr=yerr, capsize=4,
               color=COLORS[i % len(COLORS)], label=f"{name} (n = {summaries[name]['runs']})")
    ax.set_xticks(x, OUTCOMES)
    ax.set_ylim(0, 1)
    ax.set_ylabel("fraction of the runs")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    ax.set_title("outcome fractions with their 95 % Wilson intervals", fontsize=10)
    files.append(save_figure(fig, out_dir / "census_outcomes.png"))

    for key, filename, xlabel, where in (
            ("failure_time_s", "census_failure_times.png", "failure time [s]", "fails"),
            ("sway_final_window_deg", "census_sway.png",
             f"residual sway over the last {criteria.sway_window_s:g} s [deg] (log scale)", "completes")):
        fig = Figure(figsize=FIGSIZE, dpi=DPI)
        ax = fig.subplots()
        values = {n: np.array([r[key] for r in rows if r["scenario"] == n and (r["outcome"] == "fails") ==
                               (where == "fails") and math.isfinite(r[key])]) for n in names}
        pooled = np.concatenate([v for v in values.values() if v.size] or [np.zeros(0)])
        if key == "sway_final_window_deg":
            pooled = pooled[pooled > 0]
            if pooled.size:
                bins = np.geomspace(pooled.min(), pooled.max() * 1.0001 + 1e-300, 40)
                ax.set_xscale("log")
                ax.axvline(criteria.sway_tolerance_deg, color="k", ls=":", lw=1,
                           label=f"ends well below {criteria.sway_tolerance_deg:g} deg")
        else:
            bins = 40
        for i, n in enumerate(names):
            v = values[n][values[n] > 0] if key == "sway_final_window_deg" else values[n]
            if v.size:
                ax.hist(v, bins=bins, alpha=0.6, color=COLORS[i % len(COLORS)], label=f"{n} ({v.size} runs)")
        if not pooled.size:
            ax.text(0.5, 0.5, f"no run {where}", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
        if pooled.size:
            ax.legend(fontsize=8)
        files.append(save_figure(fig, out_dir / filename))
    return files
