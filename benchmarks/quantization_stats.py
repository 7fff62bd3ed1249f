"""The measured statistics of the encoders' quantization error in the sensed loop (docs/sensing.md):
what the estimator's model of it (cdpr_estimator.c: quantization_correlation) rests on.

    PYTHONPATH=. CDPR_COSIM_CACHE=... python -m benchmarks.quantization_stats [SCENARIO] [--seeds 5]
        [--plot docs/img/quantization_stats.png]

For each seed of SCENARIO (default scenarios/sensed_damped.toml) the error of every encoder reading against the
true cable length it was taken of, e_k = encoder_length[k] - cable_length[k - latency] [m], and the length change
over the step, dL_k = cable_length[k] - cable_length[k - 1]. Printed, over the move (1 s .. the trajectory's end)
and the hold: the standard deviation of e over q / sqrt(12) (uniform over a count); the correlation of e_k with
e_(k-1) in bins of f = frac(|dL| / q) against the sawtooth's 1 - 6 f + 6 f^2 (the model) and the former model's
exp(-6 |dL| / q); and the power of e at low frequencies (Welch, below 10 Hz) over that of a white noise of
variance q^2 / 12, with that of the first-order Markov process the model makes of it (phi = exp(-6 |dL| / q) per
step, averaged over the rows) and of one with the measured one-step correlation 1 - 6 f + 6 f^2 instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BINS = 10


def sawtooth_correlation(f: np.ndarray) -> np.ndarray:
    """The correlation 1 - 6 f + 6 f^2 of a quantization error with the one a length change of f counts later
    (f in [0, 1), the phase uniform over a count)."""
    return 1.0 - 6.0 * f + 6.0 * f * f


def measure(path: Path, seeds: range) -> dict:
    """The statistics of the quantization errors of ``path``'s runs over ``seeds`` (see the module docstring):
    ``q`` [m]; per phase ("move", "hold"): ``std_ratio``, ``f_centres`` (BINS,), ``corr`` (BINS,) measured,
    ``count`` (BINS,), ``freq`` [Hz] and ``psd_ratio`` (the Welch PSD over the white one's), ``markov_ratio`` and
    ``sawtooth_ratio`` (the two Markov models' PSD over the white one's, averaged over the phase's rows),
    ``low_ratio``, ``markov_low_ratio``, ``sawtooth_low_ratio`` (their means below 10 Hz)."""
    from scipy.signal import welch

    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.system.robot_loop import describe

    base = load_scenario(path)
    est = {i.name: i for i in describe(base).instances}["estimator"].parameters
    q, lat = float(est["encoder_quantum"]), int(est.get("encoder_latency", 1))
    n = 4
    edges = np.linspace(0.0, 1.0, BINS + 1)
    end = base.t_start + base.duration  # the move: from 1 s (after the filter's start) to the trajectory's end
    phases = {"move": (1.0, end), "hold": (end + 1.0, base.stop_time)}
    keys = ("e", "e0", "f", "psd", "markov", "sawtooth")
    acc: dict[str, dict[str, list]] = {name: {k: [] for k in keys} for name in phases}
    h = base.step
    freq = None
    for seed in seeds:
        res = simulate(dataclasses.replace(base, seed=seed))
        t = np.asarray(res.time)
        L = np.column_stack([np.asarray(res[f"plant.cable_length[{i}]"]) for i in range(1, n + 1)])
        Z = np.column_stack([np.asarray(res[f"sensors.encoder_length[{i}]"]) for i in range(1, n + 1)])
        e = np.full_like(Z, np.nan)
        e[lat:] = Z[lat:] - L[: len(L) - lat]
        dL = np.full_like(L, np.nan)
        dL[1:] = np.diff(L, axis=0)
        for name, (a, b) in phases.items():
            rows = np.nonzero((t >= a) & (t < b))[0]
            rows = rows[rows >= lat + 1]
            f = np.abs(dL[rows - lat]) / q  # the change between the two readings' lengths
            f = f - np.floor(f)
            acc[name]["e"].append(e[rows])
            acc[name]["e0"].append(e[rows - 1])
            acc[name]["f"].append(f)
            for i in range(n):
                freq, pxx = welch(e[rows, i], fs=1.0 / h, nperseg=2048)
                acc[name]["psd"].append(pxx / (2.0 * h * q * q / 12.0))  # one-sided white: 2 h q^2 / 12
                w = 2.0 * math.pi * freq[None, :] * h
                for key, rho in (("markov", np.exp(-6.0 * np.abs(dL[rows - lat, i]) / q)),
                                 ("sawtooth", sawtooth_correlation(f[:, i]))):
                    acc[name][key].append(np.mean((1.0 - rho[:, None] ** 2)
                                                  / np.abs(1.0 - rho[:, None] * np.exp(-1j * w)) ** 2, axis=0))
    out: dict = {"q": q, "seeds": len(seeds), "freq": freq}
    for name, a in acc.items():
        e1, e0, f = (np.concatenate(a[k]).ravel() for k in ("e", "e0", "f"))
        idx = np.clip(np.digitize(f, edges) - 1, 0, BINS - 1)
        corr = np.array([np.corrcoef(e1[idx == b], e0[idx == b])[0, 1] if np.sum(idx == b) > 10 else np.nan
                         for b in range(BINS)])
        psd, markov, saw = (np.mean(a[k], axis=0) for k in ("psd", "markov", "sawtooth"))
        low = (freq > 0) & (freq < 10.0)
        out[name] = {"std_ratio": float(np.std(e1) / (q / math.sqrt(12.0))),
                     "f_centres": 0.5 * (edges[1:] + edges[:-1]),
                     "corr": corr, "count": np.bincount(idx, minlength=BINS), "psd_ratio": psd, "markov_ratio": markov,
                     "low_ratio": float(np.mean(psd[low])), "markov_low_ratio": float(np.mean(markov[low])),
                     "sawtooth_ratio": saw, "sawtooth_low_ratio": float(np.mean(saw[low]))}
    return out


def plot(r: dict, out: Path) -> None:
    """The measured correlation against f with the two models, and the spectra over the white one's, to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    fine = np.linspace(0.0, 1.0, 200)
    ax1.plot(fine, sawtooth_correlation(fine), color="k", lw=1, label="1 - 6f + 6f^2 (uniform phase)")
    for name, c in (("move", "C0"), ("hold", "C1")):
        ph = r[name]
        ok = ph["count"] > 10
        ax1.plot(ph["f_centres"][ok], ph["corr"][ok], "o", color=c, label=f"measured, {name}")
    ax1.set_xlabel("f = frac(|dL| / q): length change over the step in counts, fractional part")
    ax1.set_ylabel("correlation of e_k with e_(k-1)")
    ax1.legend(fontsize=8)
    ax1.set_title("one-step correlation of the quantization error", fontsize=9)
    fr = r["freq"]
    for name, c in (("move", "C0"), ("hold", "C1")):
        ax2.loglog(fr[1:], r[name]["psd_ratio"][1:], color=c, lw=0.8, label=f"measured, {name}")
        ax2.loglog(fr[1:], r[name]["markov_ratio"][1:], color=c, lw=1.2, ls="--",
                   label=f"the model, phi = exp(-6|dL|/q), {name}")
        ax2.loglog(fr[1:], r[name]["sawtooth_ratio"][1:], color=c, lw=0.8, ls=":",
                   label=f"Markov with phi = 1 - 6f + 6f^2, {name}")
    ax2.axhline(1.0, color="k", lw=0.8, label="white noise of variance q^2/12")
    ax2.set_xlabel("frequency [Hz]")
    ax2.set_ylabel("PSD / white PSD of variance q^2/12")
    ax2.legend(fontsize=7)
    ax2.set_title(f"spectrum of e (Welch, {r['seeds']} seeds x 4 encoders)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "sensed_damped.toml"))
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--plot", metavar="PNG")
    args = p.parse_args(argv)
    r = measure(Path(args.scenario), range(args.seeds))
    print(f"q = {r['q'] * 1e6:.2f} um, {r['seeds']} seeds x 4 encoders")
    for name in ("move", "hold"):
        ph = r[name]
        print(f"{name}: std(e) / (q / sqrt 12) = {ph['std_ratio']:.3f}; PSD below 10 Hz / white: measured "
              f"{ph['low_ratio']:.2f}, the model (phi = exp(-6 |dL| / q)) {ph['markov_low_ratio']:.2f}, a Markov "
              f"process with phi = 1 - 6 f + 6 f^2 {ph['sawtooth_low_ratio']:.2f}")
        print("  f bin      " + " ".join(f"{c:6.2f}" for c in ph["f_centres"]))
        print("  rows       " + " ".join(f"{c:6d}" for c in ph["count"]))
        print("  corr meas. " + " ".join(f"{c:6.3f}" for c in ph["corr"]))
        print("  1-6f+6f^2  " + " ".join(f"{c:6.3f}" for c in sawtooth_correlation(ph["f_centres"])))
    if args.plot:
        plot(r, Path(args.plot))
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
