"""A prototype, NumPy only: the encoders' quantization as an interval (density truncation), replayed offline against
the estimator FMU's own figures on recorded runs (docs/sensing.md, "What is left").

    PYTHONPATH=. CDPR_COSIM_CACHE=... python -m benchmarks.quantization_interval [SCENARIO] [--seeds 20] [--first 0]
        [--stop 14] [--sigma 0] [--floor] [--check 300] [--cache DIR] [--cached] [--save NPZ]

A quantized reading y = q round(L / q) (fmus/sensors/cdpr_sensors.c: floor(L / q + 0.5)) says exactly that the
length read is in [y - q/2, y + q/2). :class:`IntervalEkf` is :class:`cdpr_cosim.model.estimator.Ekf` without the
quantization-error states (they stay 0 with zero variance) and with that interval in place of a Gaussian encoder
measurement: the prediction and the late readings as the Ekf's (h_d(s) = h(f^-d(s)), the cross-covariance
(P - d Q) H^T); the update conditions the joint Gaussian of [state (15,), readings (nz,)] on the gyro (linear,
Gaussian), then on each encoder in turn by truncating its reading's marginal N(m, v) to the count's interval
(Simon & Simon 2010, density truncation: the truncated normal's mean m' and variance v', the rest of the joint
Gaussian conditioned linearly on it: mu += A[:, i] (m' - m) / v, A -= A[:, i] A[i, :] (1 - v' / v) / v). With
``sigma`` > 0 the reading is that of the length plus a white N(0, sigma^2) (the interval of L + w truncated).
With ``floor`` (``--floor``) v' is at least w^2 / 12, w the overlap of the reading's count with the previous
reading's count moved by the step's predicted length change (what the two readings together leave open): the
moment-matched Gaussian, truncated again to the same count at the next step, loses its tails again, and a count
that stays (the hold, or a cable moving a whole number of counts per step) would shrink the variance step after
step although it says nothing new (a heuristic bound, not a derivation).

For each seed of SCENARIO (default scenarios/sensed_damped.toml) the run is simulated once (the C filter in the
closed loop) and the prototype replays the estimator FMU's recorded inputs (encoder lengths, gyro, tensions) up to
``--stop`` s; printed, over 1 s .. stop: the seed-averaged NEES of the 12 pose and rate states (the prototype's and
the FMU's, on the same rows), per 2 s window, the rows inside the two-sided 95 % chi-square bounds, and the estimate
error rms; the prototype's CPU per step. ``--check N`` first replays the reference Ekf over N steps of the first
seed and prints its largest difference from the FMU's estimate (the replay's inputs are the FMU's). The recorded
runs and each variant's replays are kept in ``--cache`` (default /tmp/quantization_interval); ``--cached`` sums up
only the seeds already replayed (a study cut short).

Measured (sensed_damped.toml; not a product change: the estimator FMU is as it was):

* pure truncation (``--stop 14``, seeds 0..4, each seed's move 1 .. 10 s / hold 10 .. 14 s NEES): 10.8 / 13.3,
  13.4 / 19.5, 16.2 / 26.0, 28.2 / 21.6, 17.3 / 18.2 against the FMU's 10.5 / 11.2, 12.0 / 16.1, 10.9 / 11.7,
  12.8 / 17.9, 16.0 / 9.6: optimistic (the same count cut again every step).
* ``--floor --stop 13``, seeds 0..10 (cut short; bounds of 11 seeds [9.28, 15.06]): NEES mean 12.16 (move 11.51,
  hold 14.11), rows inside 81.5 % (move 86.2 %, hold 67.4 %), per 2 s window 9.7, 12.0, 12.8, 11.9, 11.5, 14.9;
  the move's NEES by the counts per step f flat, 11.4 .. 11.7 (the FMU's 13.9 for f < 0.02 .. 10.8 above 0.2);
  error 0.0368 mm, 0.00213 deg rms. The FMU on the same rows: 12.34 (move 12.24, hold 12.64), rows inside 83.1 %
  (move 78.9 %, hold 95.5 %), windows 11.0, 13.0, 13.7, 11.9, 11.5, 13.0; 0.0378 mm, 0.00217 deg. The swing with
  the counts per step is gone, the hold is optimistic: not better overall, not ported.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np
from scipy.special import erfcx, ndtr

from cdpr_cosim.model.dynamics import cable_lengths
from cdpr_cosim.model.estimator import NS, Ekf, EstimatorParams

from .sensing_study import COUNT_BINS

ROOT = Path(__file__).resolve().parent.parent
STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
_SQRT2 = math.sqrt(2.0)
_SQRT2PI = math.sqrt(2.0 * math.pi)


def truncated_moments(a: float, b: float) -> tuple[float, float]:
    """The mean and variance of a standard normal truncated to [a, b] (a < b, either infinite), stable in the
    tails (through erfcx: an interval far from the mean gives its near end and a small variance, not 0 / 0)."""
    if a > 0.0 or b < 0.0:  # both ends on one side: mirrored onto the right tail, everything times exp(lo^2 / 2)
        flip = b < 0.0
        lo, hi = (-b, -a) if flip else (a, b)
        e = 0.0 if math.isinf(hi) else math.exp(-(hi - lo) * (hi + lo) / 2.0)
        z = 0.5 * (erfcx(lo / _SQRT2) - (erfcx(hi / _SQRT2) * e if e > 0.0 else 0.0))
        pa, pb = 1.0 / _SQRT2PI, e / _SQRT2PI
        mean = (pa - pb) / z
        var = 1.0 + (lo * pa - (hi * pb if e > 0.0 else 0.0)) / z - mean * mean
        return (-mean if flip else mean), max(var, 0.0)
    z = float(ndtr(b) - ndtr(a))
    pa = 0.0 if math.isinf(a) else math.exp(-a * a / 2.0) / _SQRT2PI
    pb = 0.0 if math.isinf(b) else math.exp(-b * b / 2.0) / _SQRT2PI
    mean = (pa - pb) / z
    var = 1.0 + ((0.0 if pa == 0.0 else a * pa) - (0.0 if pb == 0.0 else b * pb)) / z - mean * mean
    return mean, max(var, 0.0)


class IntervalEkf(Ekf):
    """The Ekf with each encoder reading taken as the interval of its count (see the module docstring); the
    quantization-error states s[NS:] stay 0 with zero variance. ``sigma`` [m]: a white noise on the length read
    inside the quantizer (0: none, the sensors' model)."""

    def __init__(self, geom, params=None, sigma: float = 0.0, floor: bool = False) -> None:  # noqa: ANN001
        # no quantization states of its own: the Ekf's without the phasor (quantization_harmonics = 0)
        super().__init__(geom, dataclasses.replace(params or EstimatorParams(), quantization_harmonics=0))
        self.sigma = float(sigma)
        self.floor = bool(floor)
        self.last: np.ndarray | None = None

    def initialize(self, lengths, start, tau, stretch_tension=None) -> None:  # noqa: ANN001
        """As the Ekf's, without the quantization errors' variance."""
        super().initialize(lengths, start, tau, stretch_tension)
        self.P[NS:, :] = 0.0
        self.P[:, NS:] = 0.0

    def step(self, h: float, tau, lengths, gyro, accel=None, stretch_tension=None) -> None:  # noqa: ANN001
        """One exchange step of h [s] (the Ekf's arguments): predict as the Ekf, update with the gyro and the
        encoders' intervals."""
        p, n, nz = self.p, self.n, self.nz
        tau = np.maximum(np.asarray(tau, dtype=float), 0.0)
        kappa = p.kappa(stretch_tension, n)
        s = self.s
        self.history.append((tau, float(h)))
        sp = self.predict_state(s, tau, h)
        sp[NS:] = 0.0
        F = np.zeros((NS, NS))
        for j in range(NS):
            st = s.copy()
            dj = 1e-7 * (1.0 + abs(s[j]))
            st[j] += dj
            F[:, j] = (self.predict_state(st, tau, h) - sp)[:NS] / dj
        Q = self.process_noise(s, h)
        P = F @ self.P[:NS, :NS] @ F.T + Q
        P = 0.5 * (P + P.T)
        hz = self.readings_of(sp, kappa)
        H = np.empty((nz, NS))
        for j in range(NS):
            st = sp.copy()
            dj = 1e-7 * (1.0 + abs(sp[j]))
            st[j] += dj
            H[:, j] = (self.readings_of(st, kappa) - hz) / dj
        lat = np.array([self._age(p.encoder_latency)] * n + [self._age(p.imu_latency)] * (nz - n), dtype=float)
        Qd = Q.copy()
        Qd[12:, 12:] = 0.0
        C = P @ H.T - (Qd @ H.T) * lat[None, :]
        S0 = H @ P @ H.T - (H @ Qd @ H.T) * np.maximum.outer(lat, lat)
        A = np.block([[P, C], [C.T, 0.5 * (S0 + S0.T)]])
        mu = np.concatenate([sp[:NS], hz])
        # the IMU: linear, Gaussian
        g = NS + n + np.arange(nz - n)
        Rg = np.array([p.gyro_sigma ** 2] * 3 + ([p.accel_sigma ** 2] * 3 if p.use_accel else []))
        z = np.concatenate([np.asarray(gyro, dtype=float)] + ([np.asarray(accel, dtype=float)] if p.use_accel else []))
        Sg = A[np.ix_(g, g)] + np.diag(Rg)
        nu = z - mu[g]
        K = np.linalg.solve(Sg, A[g, :]).T
        self.nis = float(nu @ np.linalg.solve(Sg, nu))
        mu = mu + K @ nu
        A = A - K @ A[g, :]
        A = 0.5 * (A + A.T)
        # each encoder: its reading in the count's interval [y - q/2, y + q/2)
        half = 0.5 * p.encoder_quantum
        y = np.asarray(lengths, dtype=float)
        # floor: the reading's variance after its truncation at least that of a uniform over the overlap of its
        # count with the previous reading's count moved by the predicted length change (what the two readings
        # together leave open): a Gaussian truncated again to the same count loses its tails again each step
        dL = kappa * (cable_lengths(self.geom, sp[:6]) - cable_lengths(self.geom, s[:6]))
        width = (np.full(n, 0.0) if self.last is None
                 else np.maximum(0.0, 2.0 * half - np.abs(y - self.last - dL)))
        self.last = y.copy()
        for i in range(n):
            k = NS + i
            m, v = mu[k], A[k, k] + self.sigma ** 2
            if not v > 0.0:
                continue
            sd = math.sqrt(v)
            mt, vt = truncated_moments((y[i] - half - m) / sd, (y[i] + half - m) / sd)
            self.nis += (mt * sd) ** 2 / v  # the shift of the mean in its own sigmas (a diagnostic, not chi-square)
            if self.floor:
                vt = max(vt, min(1.0, width[i] ** 2 / 12.0 / v))
            col = A[:, k].copy()
            mu = mu + col * (mt * sd) / v
            A = A - np.outer(col, col) * (1.0 - vt) / v
        self.s = np.concatenate([mu[:NS], np.zeros(n)])
        self.P = np.zeros((self.ns, self.ns))
        self.P[:NS, :NS] = 0.5 * (A[:NS, :NS] + A[:NS, :NS].T)
        self.rejected = False


def record(path: Path, seed: int, cache: Path) -> dict[str, np.ndarray]:
    """The run of ``path`` with ``seed``: the estimator FMU's inputs and outputs and the plant's state (columns
    by name, and "time"), simulated once and kept in ``cache`` (an .npz per scenario and seed)."""
    f = cache / f"{path.stem}_seed{seed}.npz"
    if not f.exists():
        from cdpr_cosim.runs.run import simulate
        from cdpr_cosim.scenario.parse import load_scenario

        res = simulate(dataclasses.replace(load_scenario(path), seed=seed))
        cols = [c for c in res.columns if c.startswith(("estimator.", "plant."))]
        cache.mkdir(parents=True, exist_ok=True)
        np.savez(f, time=np.asarray(res.time), **{c: np.asarray(res[c]) for c in cols})
    with np.load(f) as d:
        return {k: d[k] for k in d.files}


def replay(ekf: Ekf, run: dict[str, np.ndarray], rows: int) -> np.ndarray:
    """The filter ``ekf`` on the recorded estimator inputs of ``run`` over its first ``rows`` rows: the estimates
    (rows, 12) and their covariances (rows, 12, 12). Initialized from row 0's readings at the plant's start pose;
    the step to row k with row k's readings and row k - 1's tensions (a row records the estimator's inputs after
    the controller's step: its tensions are those of the next step; replayed so, the Ekf is the FMU's to 1e-7 m)."""
    n = ekf.n
    enc = np.column_stack([run[f"estimator.encoder_length[{i}]"] for i in range(1, n + 1)])
    gyro = np.column_stack([run[f"estimator.gyro_{a}"] for a in "xyz"])
    tau = np.column_stack([run[f"estimator.tension[{i}]"] for i in range(1, n + 1)])
    t = run["time"]
    start = np.array([run[f"plant.{s}"][0] for s in STATES[:6]])
    ekf.initialize(enc[0], start, tau[0])
    est, cov = np.empty((rows, 12)), np.empty((rows, 12, 12))
    est[0], cov[0] = ekf.s[:12], ekf.P[:12, :12]
    for k in range(1, rows):
        ekf.step(float(t[k] - t[k - 1]), tau[k - 1], enc[k], gyro[k])
        est[k], cov[k] = ekf.s[:12], ekf.P[:12, :12]
    return est, cov


def _tag(args: argparse.Namespace) -> str:
    """The name of a variant's kept replays: its options."""
    return f"stop{args.stop:g}_sigma{args.sigma:g}_floor{int(args.floor)}"


def main(argv: list[str] | None = None) -> int:
    from scipy.stats import chi2

    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.system.robot_loop import describe, plant_geometry

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "sensed_damped.toml"))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--stop", type=float, default=14.0, help="replay up to this time [s]")
    ap.add_argument("--sigma", type=float, default=0.0, help="white noise inside the quantizer [m]")
    ap.add_argument("--floor", action="store_true", help="floor each truncated variance at the uniform one of "
                    "the overlap of the count with the previous reading's moved by the predicted change")
    ap.add_argument("--check", type=int, default=0, help="first replay the Ekf over this many steps")
    ap.add_argument("--cached", action="store_true", help="only the seeds whose replay of this variant is kept "
                    "in --cache (a study cut short)")
    ap.add_argument("--save", help="write the per-row NEES of both filters to this .npz")
    ap.add_argument("--cache", default="/tmp/quantization_interval", help="the recorded runs' directory")
    args = ap.parse_args(argv)
    path, cache = Path(args.scenario), Path(args.cache)
    base = load_scenario(path)
    est_par = {i.name: i for i in describe(base).instances}["estimator"].parameters
    fields = {f.name for f in dataclasses.fields(EstimatorParams)} - {"stiffness"}
    params = EstimatorParams(**{k: (int(v) if isinstance(getattr(EstimatorParams, k), int) else float(v))
                                for k, v in est_par.items() if k in fields})
    geom = plant_geometry(base)
    if args.check:
        run = record(path, args.first, cache)
        c0 = time.process_time()
        est, _ = replay(Ekf(geom, params), run, args.check)
        c1 = (time.process_time() - c0) / (args.check - 1)
        fmu = np.column_stack([run[f"estimator.{s}"][: args.check] for s in STATES])
        print(f"check: the Ekf replayed over {args.check} steps against the FMU: largest difference "
              f"{np.max(np.abs(est[:, :6] - fmu[:, :6])):.3g} (pose), {np.max(np.abs(est[:, 6:] - fmu[:, 6:])):.3g}"
              f" (rates); its CPU per step (NumPy) {1e6 * c1:.0f} us", flush=True)
    nees_p, nees_f, err_p, err_f, cpu, frac = [], [], [], [], [], None
    seeds = range(args.first, args.first + args.seeds)
    if args.cached:  # only the seeds whose replay is kept
        seeds = [k for k in seeds if (cache / f"{path.stem}_seed{k}_{_tag(args)}.npz").exists()]
    for seed in seeds:
        run = record(path, seed, cache)
        t = run["time"]
        rows = int(np.searchsorted(t, args.stop + 1e-9))
        kept = cache / f"{path.stem}_seed{seed}_{_tag(args)}.npz"  # the replay of this variant, kept
        if not kept.exists():
            c0 = time.process_time()
            est, cov = replay(IntervalEkf(geom, params, args.sigma, args.floor), run, rows)
            np.savez(kept, est=est, cov=cov, cpu=(time.process_time() - c0) / (rows - 1))
        with np.load(kept) as d:
            est, cov = d["est"], d["cov"]
            cpu.append(float(d["cpu"]))
        truth = np.column_stack([run[f"plant.{s}"][:rows] for s in STATES])
        e = est - truth
        keep = t[:rows] >= 1.0
        nees_p.append(np.einsum("ki,ki->k", e, np.linalg.solve(cov, e[:, :, None])[:, :, 0])[keep])
        nees_f.append(run["estimator.nees"][:rows][keep])
        if frac is None:  # the counts-per-step fraction f of the first seed's true lengths (sensing_study's)
            L = np.column_stack([run[f"plant.cable_length[{i}]"][:rows] for i in range(1, geom.ncables + 1)])
            counts = np.diff(L, axis=0) / params.encoder_quantum
            frac = np.concatenate([[-1.0], np.min(np.abs(counts - np.round(counts)), axis=1)])[keep]
        fe = np.column_stack([run[f"estimator.{s}"][:rows] for s in STATES]) - truth
        err_p.append((np.sqrt(np.mean(np.sum(e[keep, :3] ** 2, axis=1))), np.sqrt(np.mean(e[keep, 3:6] ** 2))))
        err_f.append((np.sqrt(np.mean(np.sum(fe[keep, :3] ** 2, axis=1))), np.sqrt(np.mean(fe[keep, 3:6] ** 2))))
        mv = t[:rows][keep] < base.t_start + base.duration
        print(f"seed {seed}: NEES mean (move, hold) prototype {np.mean(nees_p[-1][mv]):.2f}, "
              f"{np.mean(nees_p[-1][~mv]):.2f}, FMU {np.mean(nees_f[-1][mv]):.2f}, {np.mean(nees_f[-1][~mv]):.2f}; "
              f"{1e6 * cpu[-1]:.0f} us per step", flush=True)
    ns = len(nees_p)
    lo, hi = chi2.ppf(0.025, 12 * ns) / ns, chi2.ppf(0.975, 12 * ns) / ns
    tk = t[:rows][keep]
    end = base.t_start + base.duration
    spans = [(tk >= a) & (tk < a + 2.0) for a in np.arange(1.0, tk[-1], 2.0)]
    print(f"{path.name}, seeds {', '.join(map(str, seeds))}, 1 .. {args.stop:g} s (the move to {end:g} s); "
          f"bounds [{lo:.2f}, {hi:.2f}]")
    for name, rows_, errs in (("prototype (interval)", nees_p, err_p), ("FMU (Markov states)", nees_f, err_f)):
        mean = np.mean(np.array(rows_), axis=0)
        inside = (mean >= lo) & (mean <= hi)
        mv, hd = tk < end, tk >= end
        print(f"  {name}: NEES mean {np.mean(mean):.2f} (move {np.mean(mean[mv]):.2f}, hold {np.mean(mean[hd]):.2f});"
              f" rows inside {100 * np.mean(inside):.1f} % (move {100 * np.mean(inside[mv]):.1f} %, hold "
              f"{100 * np.mean(inside[hd]):.1f} %); error rms {1e3 * np.mean([a for a, _ in errs]):.4f} mm, "
              f"{math.degrees(np.mean([b for _, b in errs])):.5f} deg")
        print("    per 2 s window: NEES " + ", ".join(f"{np.mean(mean[w]):.1f}" for w in spans)
              + "; inside " + ", ".join(f"{100 * np.mean(inside[w]):.0f} %" for w in spans))
        bins = [(a, b, (mv & (frac >= a) & (frac < b))) for a, b in zip(COUNT_BINS[:-1], COUNT_BINS[1:], strict=True)]
        print("    the move's NEES by the counts per step f: " + ", ".join(
            f"f {a:g} .. {b:g}: {np.mean(mean[w]):.2f}" for a, b, w in bins if np.any(w)))
    print(f"  the prototype's CPU per step (NumPy): {1e6 * np.mean(cpu):.0f} us")
    if args.save:
        np.savez(args.save, time=tk, frac=frac, prototype=np.array(nees_p), fmu=np.array(nees_f))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
