"""The sensed loop over noise seeds: how often the move ends well, and whether the estimator's
uncertainty is honest (NEES within its chi-square bounds).

    PYTHONPATH=. CDPR_COSIM_CACHE=... python -m benchmarks.sensing_study [SCENARIO ...] [--seeds 50] [--first 0]
        [--set sensors.KEY=VALUE ...] [--set estimator.KEY=VALUE ...]

For each scenario (default scenarios/sensed_damped.toml) and seed (the run's seed: the force noise's and the
sensors'): the census criteria (cdpr_cosim.studies.census_runner: final position error <= 1 mm, residual sway over
the last 5 s < 0.05 deg) and no time at a tension limit; the estimator's error against the plant's true state
(rms over the run after its first second, position [mm] and angles [deg]); the fraction of rows where every one
of the 12 errors is within 3 sigma of the filter's own variance; and the NEES (estimator.nees: e^T P^-1 e of the
12 states, chi-square with 12 degrees of freedom for a consistent filter) averaged over the seeds at every row
after the first second, with the fraction of those rows inside the two-sided 95 % bounds of that average,
chi2(0.025 / 0.975, 12 N) / N. A consistent filter has about 95 % of the rows inside. Also the move's NEES (1 s to
the end of the trajectory) binned by the encoders' counts per step: f, the distance of the cable nearest to a whole
number of counts per step from it (the true lengths of the first seed's run, the count 2 pi drum_radius /
encoder_counts_per_turn), a cable moving a whole number of counts per step keeping its quantization error nearly
constant. ``--set`` overrides a ``[sensing]`` parameter of the sensors or the estimator (e.g. the latencies, to
switch an error source off).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from cdpr_cosim.errors import run_command

ROOT = Path(__file__).resolve().parent.parent
STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")


#: the bins of the counts-per-step fraction f (0 .. 0.5) of the move's NEES
COUNT_BINS = (0.0, 0.02, 0.05, 0.1, 0.2, 0.5)


def run_seeds(path: Path, seeds: range, overrides: dict[str, dict[str, float]] | None = None) -> dict:
    """The study's figures for one scenario over ``seeds``; ``overrides``: ``{"sensors": {...}, "estimator":
    {...}}``, parameters of the ``[sensing]`` FMUs over the scenario's own."""
    from scipy.stats import chi2

    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.scenario.sensing import parse_sensing, sensing_to_dict
    from cdpr_cosim.studies.census_runner import CensusCriteria, census_row
    from cdpr_cosim.system.robot_loop import plant_geometry

    base = load_scenario(path)
    if overrides:  # checked as the scenario's own [sensing] would be: each a parameter of that FMU, in its range
        table = sensing_to_dict(base.sensing)
        for fmu in ("sensors", "estimator"):
            table[fmu].update(overrides.get(fmu, {}))
        base = dataclasses.replace(base, sensing=parse_sensing(table, f"{path}: --set", plant_geometry(base).ncables))
    criteria = CensusCriteria()
    good, pos_rms, ang_rms, within3, nees_rows, statuses, sways, finals = 0, [], [], [], [], [], [], []
    fraction = None
    for seed in seeds:
        sc = dataclasses.replace(base, seed=seed)
        res = simulate(sc, stop_flag=_Never())
        row = census_row(res, sc, criteria)
        statuses.append(row["status"])
        if row["status"] == "completed":
            sways.append(row["sway_final_window_deg"])
            finals.append(row["final_position_error_m"])
        if row["outcome"] != "ends well" or row["time_at_tension_limit_s"] > 0.0:  # which seeds, and why
            print(f"  seed {seed} does not end well: {row['outcome']}, {row['time_at_tension_limit_s']} s at a "
                  f"tension limit", flush=True)
        if row["outcome"] == "ends well" and not row["time_at_tension_limit_s"] > 0.0:
            good += 1
        if row["status"] != "completed" or "estimator.x" not in res.columns:
            continue
        t = np.asarray(res.time)
        keep = t >= 1.0
        E = np.column_stack([np.asarray(res[f"estimator.{n}"]) - np.asarray(res[f"plant.{n}"]) for n in STATES])[keep]
        V = np.column_stack([np.asarray(res[f"estimator.var_{n}"]) for n in STATES])[keep]
        pos_rms.append(float(np.sqrt(np.mean(np.sum(E[:, :3] ** 2, axis=1)))))
        ang_rms.append(float(np.sqrt(np.mean(E[:, 3:6] ** 2))))
        within3.append(float(np.mean(np.all(np.abs(E) <= 3.0 * np.sqrt(V), axis=1))))
        nees_rows.append(np.asarray(res["estimator.nees"])[keep])
        if fraction is None:
            fraction = _counts_fraction(res, sc)
    out = {"scenario": str(path), "seeds": len(seeds), "first": seeds.start, "ends_well": good,
           "failed": sum(s != "completed" for s in statuses),
           "hold_sway_deg": (float(np.min(sways)), float(np.median(sways)), float(np.max(sways))) if sways else None,
           "final_error_mm": (1e3 * float(np.median(finals)), 1e3 * float(np.max(finals))) if finals else None}
    if nees_rows:
        n = len(nees_rows)
        mean = np.mean(np.array(nees_rows), axis=0)
        lo, hi = chi2.ppf(0.025, 12 * n) / n, chi2.ppf(0.975, 12 * n) / n
        t_kept = t[keep]
        inside = (mean >= lo) & (mean <= hi)
        spans = [(t_kept >= a) & (t_kept < a + 2.0) for a in np.arange(1.0, t_kept[-1], 2.0)]
        windows = [float(np.mean(mean[w])) for w in spans if np.any(w)]
        windows_inside = [float(np.mean(inside[w])) for w in spans if np.any(w)]
        out.update({"pos_err_rms_mm": 1e3 * float(np.mean(pos_rms)), "ang_err_rms_deg": math.degrees(np.mean(ang_rms)),
                    "nees_windows": windows, "nees_windows_inside": windows_inside,
                    "within_3_sigma": float(np.mean(within3)), "nees_mean": float(np.mean(mean)),
                    "nees_bounds": (float(lo), float(hi)),
                    "nees_rows_inside": float(np.mean(inside))})
        move = (t_kept < base.t_start + base.duration) & (fraction[keep] >= 0.0)
        out["nees_by_counts"] = [(a, b, float(np.mean(mean[move & (fraction[keep] >= a) & (fraction[keep] < b)])),
                                  float(np.mean(move & (fraction[keep] >= a) & (fraction[keep] < b))
                                        / max(np.mean(move), 1e-300)))
                                 for a, b in zip(COUNT_BINS[:-1], COUNT_BINS[1:], strict=True)
                                 if np.any(move & (fraction[keep] >= a) & (fraction[keep] < b))]
    return out


def _counts_fraction(res, sc) -> np.ndarray:  # noqa: ANN001
    """Per row (the first: -1) the distance of the cable nearest to a whole number of encoder counts per step from
    it, 0 .. 0.5, from the plant's true pose (rows,); -1 for a robot read on its drums or without quantization."""
    from cdpr_cosim.model.dynamics import cable_lengths
    from cdpr_cosim.system.robot_loop import plant_geometry, resolve, sensing_parameters, sensor_quantum

    system = resolve(sc)
    sensors = sensing_parameters(sc, system)["sensors"]
    q = sensor_quantum(sensors)
    X = np.column_stack([np.asarray(res[f"plant.{n}"]) for n in STATES[:6]])
    if q <= 0.0 or sensors.get("length_source", 0.0) != 0.0:
        return np.full(len(X), -1.0)
    geom = plant_geometry(sc)
    counts = np.diff(np.array([cable_lengths(geom, x) for x in X]), axis=0) / q
    return np.concatenate([[-1.0], np.min(np.abs(counts - np.round(counts)), axis=1)])


def plot_errors(path: Path, seed: int, out: Path) -> None:
    """The estimator's errors against the truth over one run of ``path`` with ``seed``, and its +-3 sigma bounds:
    position x, angles alpha and gamma, rate dalpha; written to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import load_scenario

    sc = dataclasses.replace(load_scenario(path), seed=seed)
    res = simulate(sc, stop_flag=_Never())
    t = np.asarray(res.time)
    panels = (("x", 1e3, "mm"), ("alpha", math.degrees(1.0), "deg"), ("gamma", math.degrees(1.0), "deg"),
              ("dalpha", math.degrees(1.0), "deg/s"))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 8), sharex=True)
    for ax, (name, scale, unit) in zip(axes, panels, strict=True):
        e = (np.asarray(res[f"estimator.{name}"]) - np.asarray(res[f"plant.{name}"])) * scale
        s3 = 3.0 * np.sqrt(np.asarray(res[f"estimator.var_{name}"])) * scale
        ax.fill_between(t, -s3, s3, color="0.85", label="+-3 sigma (the filter's)")
        ax.plot(t, e, lw=0.5, color="C0", label="estimate - truth")
        ax.set_ylabel(f"{name} [{unit}]")
        inside = float(np.mean(np.abs(e[t >= 1.0]) <= s3[t >= 1.0]))
        ax.set_title(f"{name}: error within 3 sigma in {100 * inside:.1f} % of the rows after 1 s", fontsize=9)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{path.name}, seed {seed}: the estimator against the plant's true state", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


class _Never:
    """A stop flag that is never set and installs no signal handler."""

    stop = False
    signal_name = None


def main(argv: list[str] | None = None) -> int:
    from cdpr_cosim.studies.census_report import wilson_interval

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenarios", nargs="*", default=[str(ROOT / "scenarios" / "sensed_damped.toml")])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--first", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="FMU.KEY=VALUE",
                   help="a [sensing] parameter of the sensors or the estimator over the scenario's (repeatable)")
    p.add_argument("--plot", metavar="PNG", help="instead: plot the estimator's errors of seed --first of the first "
                   "scenario with their 3-sigma bounds into PNG")
    args = p.parse_args(argv)
    if args.plot:
        plot_errors(Path(args.scenarios[0]), args.first, Path(args.plot))
        print(f"wrote {args.plot}")
        return 0
    overrides = _overrides(args.set)
    for path in args.scenarios:
        r = run_seeds(Path(path), range(args.first, args.first + args.seeds), overrides)
        lo_w, hi_w = wilson_interval(r["ends_well"], r["seeds"])
        print(f"{Path(path).name}: seeds {r['first']}..{r['first'] + r['seeds'] - 1}: {r['ends_well']} of "
              f"{r['seeds']} end well (95 % Wilson interval {100 * lo_w:.1f} .. {100 * hi_w:.1f} %; final error "
              f"<= 1 mm, residual sway over the last 5 s < 0.05 deg, no time at a tension limit); "
              f"{r['failed']} failed")
        if r["hold_sway_deg"] is not None:
            lo_s, med_s, hi_s = r["hold_sway_deg"]
            print(f"  completed runs: residual sway over the last 5 s {lo_s:.4f} .. {hi_s:.4f} deg (median "
                  f"{med_s:.4f}); final error median {r['final_error_mm'][0]:.4f} mm, "
                  f"max {r['final_error_mm'][1]:.4f} mm")
        if "nees_mean" in r:
            lo, hi = r["nees_bounds"]
            print(f"  estimator: position error {r['pos_err_rms_mm']:.3f} mm rms, angles {r['ang_err_rms_deg']:.4f} "
                  f"deg rms; all 12 errors within 3 sigma in {100 * r['within_3_sigma']:.1f} % of the rows")
            print(f"  NEES (12 states) averaged over {r['seeds'] - r['failed']} seeds: mean {r['nees_mean']:.2f}; "
                  f"inside the 95 % bounds [{lo:.2f}, {hi:.2f}] in {100 * r['nees_rows_inside']:.1f} % of the rows")
            print("  NEES mean per 2 s window from 1 s: " + ", ".join(f"{w:.1f}" for w in r["nees_windows"]))
            print("  rows inside the bounds per 2 s window: "
                  + ", ".join(f"{100 * w:.0f} %" for w in r["nees_windows_inside"]))
            if r["nees_by_counts"]:
                print("  the move's NEES by the counts per step f of the cable nearest a whole number: " + ", ".join(
                    f"f {a:g} .. {b:g}: {m:.2f} ({100 * w:.0f} % of the rows)" for a, b, m, w in r["nees_by_counts"]))
    return 0


def _overrides(items: list[str]) -> dict[str, dict[str, float]]:
    """``--set FMU.KEY=VALUE`` items as run_seeds' overrides; a malformed one is a UserError (one line, exit 2)."""
    from cdpr_cosim.errors import UserError

    out: dict[str, dict[str, float]] = {"sensors": {}, "estimator": {}}
    for item in items:
        key, sep, value = item.partition("=")
        fmu, dot, name = key.partition(".")
        try:
            number = float(value)
        except ValueError:
            number = None
        if not sep or not dot or fmu not in out or not name or number is None:
            raise UserError(f"--set {item}: expected sensors.KEY=NUMBER or estimator.KEY=NUMBER")
        out[fmu][name] = number
    return out


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python -m benchmarks.sensing_study"))
