"""Black-box identification of the co-simulation's modes from impulse responses (eigensystem realization).

The co-simulated loop at a fixed point, step H, is to first order a discrete linear system
x_k+1 = A x_k + B w_k, y_k = C x_k (+ D w_k): w an impulse injected into connection values (the master
adds it to the value a connection carries over one exchange interval, the same hook as its noise), y the
connection values it records. Its impulse response (Markov parameters) Y_k = C A^(k-1) B (k >= 1) holds A's
observable and excitable modes; the eigensystem realization algorithm (ERA, Juang & Pappa 1985) recovers
them from a block Hankel matrix of Y_k.

* :func:`era` - the pure algorithm on response data ``markov`` of shape (n_steps, n_outputs, n_inputs):
  markov[k, :, j] the outputs' response at t_k = k H to a unit impulse into input j over [t_0, t_1).
* :func:`identify_modes` - the driver: it calls ``experiment(channel, amplitude) -> responses``, (n_steps,
  n_outputs) recorded outputs (absolute values) after an impulse of ``amplitude`` into ``channel`` at t_0,
  once with +amplitude and once with -amplitude per channel; (r+ - r-) / (2 amplitude) is the unit
  response, free of the operating point's values and of even-order nonlinearity (one more run with
  amplitude 0 measures that even part: the data are cut where it stops being small, and the impulses are
  repeated smaller when that leaves too little). :func:`cdpr_cosim.analysis.experiment.master_experiment` is
  that experiment on the scenario's FMUs, run by the co-simulation master (the default of :func:`analyze`).
* :func:`reference_experiment` - that experiment on the NumPy reference loop
  (:func:`~cdpr_cosim.model.closed_loop.simulate_sampled` from the fixed point, the impulse as its
  tension noise), to check the identification against :mod:`cdpr_cosim.analysis.exact`.

The modes are described as in :func:`cdpr_cosim.analysis.modes.describe_modes` (frequency, growth per second,
damping ratio, (alpha, beta) shape from the identified C when the outputs are the plant's 12 state outputs).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from cdpr_cosim.analysis.exact import ExchangeMap
from cdpr_cosim.analysis.modes import STATE_NAMES, describe_modes, growth_per_second
from cdpr_cosim.model.closed_loop import ClosedLoopError, simulate_sampled
from cdpr_cosim.scenario.schema import Scenario

__all__ = ["EXPERIMENTS", "TENSION_CHANNELS", "Era", "Identification", "analyze", "era", "identify_modes",
           "reference_experiment", "unit_responses"]

#: where the impulse responses come from: the scenario's FMUs through the master, or the NumPy reference loop
EXPERIMENTS = ("master", "reference")
#: the reference experiment's channels: the four tension connections controller -> plant
TENSION_CHANNELS = ("tension[1]", "tension[2]", "tension[3]", "tension[4]")


@dataclass(frozen=True, eq=False)
class Era:
    """An ERA realization.

    Attributes:
        eigenvalues: (order,) complex, per exchange step (lambda, not lambda**decimate).
        output_shapes: (n_outputs, order) complex, C times the eigenvectors: each mode's output pattern.
        singular_values: the Hankel matrix's singular values, descending (all of them).
        order: the realization's order. decimate, skip: as given (in steps). rows, cols: Hankel block counts.
    """

    eigenvalues: np.ndarray
    output_shapes: np.ndarray
    singular_values: np.ndarray
    order: int
    decimate: int
    skip: int
    rows: int
    cols: int


def era(markov: np.ndarray, *, order: int | None = None, skip: int = 1, decimate: int = 1, blocks: int = 40,
        rtol: float = 1e-4, max_order: int = 24) -> Era:
    """The eigensystem realization algorithm on impulse-response data.

    Args:
        markov: (n_steps, n_outputs, n_inputs) Y_k, the response at step k to a unit impulse at step 0.
        order: the realization's order; default: the number of Hankel singular values above rtol times the
            largest, at most ``max_order`` (modes that contribute less than about rtol of the response,
            and the floor of rounding and nonlinearity, about 1e-6 here, are left out).
        skip: the first step used (>= 1: Y_0 holds the direct feedthrough); skipping the start drops the
            fast modes that have died out by then (the identification keeps the dominant ones).
        decimate: use every ``decimate``-th step: the block Hankel matrix H0[i, j] = Y[skip + d (i + j)]
            and its shift H1[i, j] = Y[skip + d (i + j + 1)] are realizations of A**d, whose eigenvalues
            mu give lambda = mu**(1/d) (principal root: frequencies below 1 / (2 d H) are resolved).
        blocks: block rows = block columns of the Hankel matrix (reduced to fit the data).

    Returns:
        :class:`Era`. Raises ValueError when the data are too short, not finite or all zero.
    """
    Y = np.asarray(markov, dtype=float)
    if Y.ndim != 3:
        raise ValueError(f"markov must have shape (n_steps, n_outputs, n_inputs), got {Y.shape}")
    if not np.all(np.isfinite(Y)):
        raise ValueError("the impulse responses are not finite (the loop diverged during the experiment?)")
    n, p, m = Y.shape
    d, k0 = int(decimate), int(skip)
    if d < 1 or k0 < 0:
        raise ValueError(f"decimate must be >= 1 and skip >= 0, got {decimate}, {skip}")
    nb = min(int(blocks), (n - 1 - k0) // (2 * d))
    if nb < 2:
        raise ValueError(f"{n} steps are too few for skip {k0}, decimate {d} (need at least {k0 + 4 * d + 1})")
    idx = k0 + d * (np.arange(nb)[:, None] + np.arange(nb)[None, :])  # (nb, nb) step of block (i, j)
    H0 = Y[idx].transpose(0, 2, 1, 3).reshape(nb * p, nb * m)
    H1 = Y[idx + d].transpose(0, 2, 1, 3).reshape(nb * p, nb * m)
    U, sv, Vt = np.linalg.svd(H0, full_matrices=False)
    if not sv[0] > 0.0:
        raise ValueError("the impulse responses are all zero: nothing to identify")
    r = order if order is not None else int(min(max_order, np.sum(sv > rtol * sv[0])))
    r = max(1, min(r, sv.size))
    Sh = 1.0 / np.sqrt(sv[:r])
    Ad = (Sh[:, None] * (U[:, :r].T @ H1 @ Vt[:r].T)) * Sh[None, :]
    Ob = U[:p, :r] * np.sqrt(sv[:r])[None, :]  # C of the realization (first block row of the observability)
    mu, W = np.linalg.eig(Ad)
    with np.errstate(divide="ignore"):
        lam = np.exp(np.log(mu.astype(complex)) / d)
    return Era(lam, Ob @ W, sv, r, d, k0, nb, nb)


@dataclass
class Identification:
    """Identified modes of the loop at one step and coupling order.

    Attributes:
        step: H [s]. spectral_radius: max |lambda| of the identified modes; growth_per_second its power 1/H.
        modes: :func:`~cdpr_cosim.analysis.modes.describe_modes` of the identified eigenvalues.
        era: the :class:`Era` result. channels, amplitudes: the impulses. n_steps: samples per response used.
        nonlinearity: the largest even/odd response ratio over the samples used (:func:`unit_responses`).
        experiment: how the responses were obtained (the experiment's description; empty when given by a caller).
    """

    step: float
    spectral_radius: float
    growth_per_second: float
    modes: list[dict]
    era: Era
    channels: list[str]
    amplitudes: list[float]
    n_steps: int
    nonlinearity: float
    experiment: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready dict (an entry of stability.json)."""
        e = self.era
        return {"step": self.step, "method": "identify", "spectral_radius": self.spectral_radius,
                "growth_per_second": self.growth_per_second,
                "asymptotically_stable": bool(self.spectral_radius < 1.0),
                "identification": {"algorithm": "eigensystem realization (ERA)", "channels": self.channels,
                                   "amplitudes": self.amplitudes, "samples": self.n_steps,
                                   "nonlinearity": self.nonlinearity, "order": e.order,
                                   "skip_steps": e.skip, "decimate": e.decimate, "hankel_blocks": e.rows,
                                   "singular_values": e.singular_values[: e.order + 4].tolist(),
                                   "experiment": self.experiment},
                "modes": self.modes}


def unit_responses(experiment: Callable[[str, float], np.ndarray], channels: Sequence[str],
                   amplitudes: Sequence[float], linearity_tol: float = 1e-2) -> tuple[np.ndarray, float]:
    """Unit impulse responses (n_steps, n_outputs, n_inputs) from ``experiment``, and their nonlinearity.

    Per channel the responses r+ and r- to +a and -a give (r+ - r-) / (2 a); one run without impulse (r0)
    measures the even-order part r+ + r- - 2 r0. The data are cut before the first step where, for some
    channel and output, that part exceeds ``linearity_tol`` times the output's largest odd response (or
    a value is not finite; experiments may also return fewer rows, e.g. when the loop diverged). Returns
    (responses, largest even/odd ratio over the rows kept).
    """
    odd, ratio, _ = _responses(experiment, channels, amplitudes, linearity_tol,
                               np.asarray(experiment(channels[0], 0.0), dtype=float))
    return odd, ratio


def _responses(experiment: Callable[[str, float], np.ndarray], channels: Sequence[str], amplitudes: Sequence[float],
               linearity_tol: float, base: np.ndarray) -> tuple[np.ndarray, float, int]:
    """:func:`unit_responses` with the unperturbed run ``base`` given; also returns its number of rows."""
    runs = [(np.asarray(experiment(ch, a), dtype=float), np.asarray(experiment(ch, -a), dtype=float))
            for ch, a in zip(channels, amplitudes, strict=True)]
    for ch, (plus, minus) in zip(channels, runs, strict=True):
        if plus.ndim != 2 or minus.ndim != 2 or plus.shape[1] != base.shape[1] or minus.shape[1] != base.shape[1]:
            raise ValueError(f"experiment({ch!r}, ...) must return (n_steps, n_outputs) arrays with "
                             f"{base.shape[1]} outputs, got {plus.shape} and {minus.shape}")
    n = min(base.shape[0], *(min(p.shape[0], m.shape[0]) for p, m in runs))
    b = base[:n]
    odd = np.stack([(p[:n] - m[:n]) / (2.0 * a) for (p, m), a in zip(runs, amplitudes, strict=True)], axis=2)
    even = np.stack([(p[:n] + m[:n] - 2.0 * b) / (2.0 * a) for (p, m), a in zip(runs, amplitudes, strict=True)],
                    axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.nanmax(np.where(np.isfinite(odd), np.abs(odd), np.nan), axis=0)  # (outputs, inputs)
        ratio = np.abs(even) / np.where(scale > 0.0, scale, np.inf)
    ratio = np.where(np.isfinite(odd) & np.isfinite(even), ratio, np.inf).max(axis=(1, 2))  # (n,)
    bad = np.nonzero(~(ratio <= linearity_tol))[0]
    keep = int(bad[0]) if bad.size else n
    return odd[:keep], float(ratio[:keep].max()) if keep else math.inf, int(base.shape[0])


def identify_modes(experiment: Callable[[str, float], np.ndarray], channels: Sequence[str],
                   amplitudes: float | Sequence[float], step: float, *, outputs: Sequence[str] = STATE_NAMES,
                   skip_time: float = 1.0, blocks: int = 40, max_decimated_step: float = 0.05,
                   order: int | None = None, rtol: float = 1e-4, linearity_tol: float = 1e-2, retries: int = 2,
                   retry_factor: float = 1e-2) -> Identification:
    """Identify the loop's dominant modes at exchange step H = ``step`` [s] from impulse experiments.

    Args:
        experiment: (channel, amplitude) -> (n_steps, n_outputs) recorded outputs after an impulse of
            ``amplitude`` (the channel's unit) into ``channel`` over the first exchange interval.
        channels: the channels to excite. amplitudes: one per channel, or one for all.
        step: H [s]. outputs: the names of the recorded outputs; the mode shapes and kinds need all 12 plant
            outputs (:data:`STATE_NAMES`, also as ``<instance>.<name>``).
        skip_time: start of the data used [s] (the output modes, 10 t e^(-10 t) for the paper's poles, are
            down to 5e-4 at 1 s: the dominant sway modes are what remains).
        blocks, order, rtol: ERA settings (:func:`era`); the decimation is chosen so that the Hankel matrix
            spans the data, with a decimated step of at most ``max_decimated_step`` [s] (its Nyquist limit).
        linearity_tol: the data are cut where the response stops being linear (:func:`unit_responses`).
        retries: when that cut leaves less than 90% of the unperturbed run's rows (a fast-growing loop leaves
            the linear range early), the impulses are repeated up to ``retries`` times, each time
            ``retry_factor`` times smaller, as long as that keeps more rows (the even part scales with the
            amplitude, the rounding floor stays far below: amplitudes here are 1e-8 of the operating point).
    """
    amps = [float(amplitudes)] * len(channels) if np.isscalar(amplitudes) else [float(a) for a in amplitudes]
    base = np.asarray(experiment(channels[0], 0.0), dtype=float)
    Y, nonlinearity, available = _responses(experiment, channels, amps, linearity_tol, base)
    for _ in range(retries):
        if Y.shape[0] >= 0.9 * available:
            break
        smaller = [a * retry_factor for a in amps]
        Y2, nl2, _ = _responses(experiment, channels, smaller, linearity_tol, base)
        if Y2.shape[0] <= Y.shape[0]:
            break
        Y, nonlinearity, amps = Y2, nl2, smaller
    n = Y.shape[0]
    k0 = max(1, min(int(round(skip_time / step)), n // 4))  # a diverging loop leaves less data: skip less
    d = max(1, min(int(max_decimated_step / step), (n - 1 - k0) // (2 * blocks)))
    res = era(Y, order=order, skip=k0, decimate=d, blocks=blocks, rtol=rtol)
    shapes = _state_shapes(res.output_shapes, outputs)
    modes = describe_modes(res.eigenvalues, shapes, step)
    rho = float(np.abs(res.eigenvalues).max())
    return Identification(step, rho, growth_per_second(rho, step), modes, res, list(channels), amps, n, nonlinearity)


def _state_shapes(shapes: np.ndarray, outputs: Sequence[str]) -> np.ndarray | None:
    """The output shapes rearranged to the 12 plant state components (None unless all are recorded); an
    output ``name`` or ``<instance>.name`` stands for the state component ``name``."""
    short = [o.rsplit(".", 1)[-1] for o in outputs]
    if not set(STATE_NAMES) <= set(short):
        return None
    return shapes[[short.index(name) for name in STATE_NAMES]]


def reference_experiment(sc: Scenario, emap: ExchangeMap, fixed: np.ndarray,
                         duration: float) -> Callable[[str, float], np.ndarray]:
    """The experiment on the NumPy reference loop of scenario ``sc``: :func:`simulate_sampled` from the fixed
    point z* = ``fixed`` of ``emap`` (its step, coupling and frozen reference; the scenario's geometries,
    poles and limits), each response ``duration`` [s] long.

    Only the plant state of z* is used: the Jacobi held command at t_0 is the control law's at z*, which is
    what simulate_sampled applies first. Returns experiment(channel, amplitude) -> (n_steps, 12) plant
    outputs (:data:`STATE_NAMES`) at t_k, k = 0..n_steps-1, after ``amplitude`` [N] is added to the tension
    of ``channel`` (:data:`TENSION_CHANNELS`) over [t_0, t_1).
    """
    from cdpr_cosim.system.robot_loop import controller_geometry, plant_geometry

    H = emap.step
    n = max(2, int(math.ceil(duration / H - 1e-9)))
    pos = np.asarray(emap.pos, dtype=float)
    plant, ctrl = plant_geometry(sc), controller_geometry(sc)
    poles = [sc.poles[q] for q in ("x", "y", "z", "gamma")]

    def hold(t):  # noqa: ANN001, ANN202
        z = np.zeros(np.shape(t) + (4,))
        return z + pos, z.copy(), z.copy()

    def experiment(channel: str, amplitude: float) -> np.ndarray:
        if channel not in TENSION_CHANNELS:
            raise ValueError(f"unknown channel {channel!r} (the reference loop has {', '.join(TENSION_CHANNELS)})")
        m = n
        while True:  # a diverging loop fails in simulate_sampled: keep the part before it
            noise = np.zeros((m, 4))
            noise[0, TENSION_CHANNELS.index(channel)] = amplitude
            try:
                res = simulate_sampled(plant, start=pos, end=pos, t_start=0.0, duration=1.0, stop_time=m * H,
                                       exchange_step=H, integrator_step=sc.integrator_step, poles=poles,
                                       tension_min=sc.tension_min, tension_max=sc.tension_max,
                                       max_condition_number=sc.max_condition_number, controller_geometry=ctrl,
                                       delay_steps=0 if emap.algorithm == "gauss-seidel" else 1,
                                       tension_noise=noise, initial_state=np.asarray(fixed, dtype=float)[:12],
                                       reference=hold, law=sc.law)
                return res.state[:m]
            except ClosedLoopError:
                if m < 16:
                    raise
                m //= 2

    return experiment


def analyze(sc: Scenario, step: float, algorithm: str, at: float | None = None, *, impulse: float = 1e-4,
            channels: Sequence[str] | None = None, skip_time: float = 1.0, data_time: float = 2.5,
            experiment: str = "master") -> Identification:
    """Identify the modes of scenario ``sc``'s loop at step H = ``step`` [s], coupling ``algorithm``, at the
    hold point (``at`` None) or the fixed point near the state at ``at`` [s]
    (:func:`~cdpr_cosim.analysis.exact.operating_point`, which also gives the start): impulses of ``impulse``
    [N s] (amplitude impulse / H) into each of ``channels``, ERA on the data after skip_time.

    ``experiment``: ``master`` (default), the scenario's FMUs run by the co-simulation master
    (:func:`~cdpr_cosim.analysis.experiment.master_experiment`; channels are connected inputs, default
    ``plant.tension[1]``, ``plant.tension[2]``); ``reference``, the NumPy reference loop
    (:func:`reference_experiment`; channels :data:`TENSION_CHANNELS`, default the first two). Each of them
    excites both sway modes; 5 runs of skip_time + data_time [s] (one without impulse)."""
    from cdpr_cosim.analysis.exact import check_step, operating_point

    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {', '.join(EXPERIMENTS)}, got {experiment!r}")
    H = check_step(sc, step)
    emap, fp = operating_point(sc, H, algorithm, at)
    if experiment == "reference":
        run = reference_experiment(sc, emap, fp.z, skip_time + data_time)
        chans, outputs, about = list(channels or TENSION_CHANNELS[:2]), STATE_NAMES, None
    else:
        from cdpr_cosim.analysis.experiment import DEFAULT_CHANNELS, master_experiment

        run = master_experiment(sc, H, algorithm, emap.pos, fp.z, skip_time + data_time)
        chans, outputs, about = list(channels or DEFAULT_CHANNELS), run.outputs, run
    ident = identify_modes(run, chans, impulse / H, H, outputs=outputs, skip_time=skip_time)
    ident.experiment = about.to_dict() if about is not None else {
        "kind": "reference", "fmus": "none: the NumPy reference loop (cdpr_cosim.model.closed_loop.simulate_sampled)",
        "window_s": skip_time + data_time, "outputs": list(STATE_NAMES)}
    return ident
