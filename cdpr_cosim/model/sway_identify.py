"""On-line identification of the controller's model for the sway-damping law (NumPy reference of the controller
FMU's ``identify_*`` parameters, ``fmus/controller/sway_identify.c``: the same algorithm and constants).

The sway-damping law is designed on the controller's model of the robot; anchor errors of millimetres and a
payload 20 % off make its gains wrong where the sway dynamics are nearly neutral. With identification on, the
controller records what it sees at every ``every``-th exchange step - the measured state s = [X, Xd] (12), the
tensions it commanded over the step and the next measured state - and at the times ``start + j interval``
(j < ``count``) fits a correction theta (22) of its model to all the samples so far by Levenberg-Marquardt,
then redesigns its gains on the corrected model (certainty equivalence). The correction, relative to the
model the controller was given (anchors a0, attachment points b0, mass m0, inertia I0 about the CoM):

    theta[0:12]  anchor offsets, a_i = a0_i + theta[3 i : 3 i + 3]                       [m]
    theta[12]    relative mass, m = m0 (1 + theta[12])
    theta[13:16] shift c of the centre of mass in the body frame, b_i = b0_i - c          [m]
    theta[16:19] relative change of I_xx, I_yy, I_zz (each times its own I0 entry)
    theta[19:22] change of I_xy, I_xz, I_yz in units of trace(I0) / 3

the ten inertial parameters of the rigid body and the twelve anchor coordinates. The fit minimizes

    sum_k |(Xd_model(theta; s_k, tau_k, h) - Xd_k+1) / (h SCALE)|^2 + |w theta / SIGMA|^2

with s_k the measured state at the start of a step of length h, Xd_model its velocities after one RK4 step
of the model under tau_k, the command over the step (the controller does not see the noise on the cables), and
Xd_k+1 the measured velocities at the step's end (one RK4 step of h, not a finite difference: exact for the
exact model at any exchange step), SCALE = (1, 1, 1, 0.3, 0.3, 0.3) [m/s^2, rad/s^2] and a prior toward the
given model (SIGMA: 2 cm per anchor coordinate, 20 % of the mass, 5 cm of CoM shift, 30 % of the inertia) of
weight w. Levenberg-Marquardt: forward-difference Jacobian (step 1e-6), damping lambda diag(J^T J) starting at
1e-3, divided by 10 after an accepted step (not below 1e-9) and multiplied by 10 after a rejected one (8 tries
per iteration), at most 8 iterations. Two passes (:meth:`ModelIdentifier.identify`): w = PRIOR_WEIGHT, then w =
the noise of a residual estimated from the first. A fit is used when it is significant, stays within BOUNDS of
the given model (anchors 0.1 m, mass 50 %, CoM 0.2 m), leaves the inertia positive definite and the law finds
gains on the corrected model at the current reference; otherwise the controller keeps the model and gains it
has. It assumes that the command computed for a measured state acts over the step that starts from it (the
Gauss-Seidel coupling; the scenario refuses identification with Jacobi, whose one-step delay breaks that).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .dynamics import rk4_step
from .geometry import Geometry

__all__ = ["IdentifySettings", "ModelIdentifier", "N_THETA", "corrected_geometry", "fit"]

#: number of model corrections theta
N_THETA = 22
#: the residual's scale per generalized acceleration [m/s^2 x3, rad/s^2 x3]
SCALE = np.array([1.0, 1.0, 1.0, 0.3, 0.3, 0.3])
#: the prior's standard deviations per correction
SIGMA = np.concatenate((np.full(12, 0.02), [0.2], np.full(3, 0.05), np.full(6, 0.3)))
PRIOR_WEIGHT = 0.01
#: largest samples kept (the first ones)
MAX_SAMPLES = 500
#: numbers per sample: the state at the step's start (12), the measured velocities at its end (6), the command
#: over it (4), its length h [s]
ROW = 23
#: a fit is used when it lowers the misfit by more than this times N_THETA noise variances
SIGNIFICANCE = 10.0
_JACOBIAN_STEP = 1e-6
_ITERATIONS = 8
_TRIES = 8
_LAMBDA0, _LAMBDA_MIN = 1e-3, 1e-9
#: a fit is refused beyond these: |anchor offset| [m], |relative mass|, |CoM shift| [m]
BOUNDS = (0.1, 0.5, 0.2)


@dataclass(frozen=True)
class IdentifySettings:
    """When the controller identifies its model (the controller FMU's ``identify_count``, ``identify_start``,
    ``identify_interval``, ``identify_every``, ``identify_sample_from``): ``count`` fits (0: off) at
    t = start + j interval [s], j = 0..count-1, from a sample of every ``every``-th exchange step among those that
    start at or after ``sample_from`` [s] (0: from the start)."""

    count: int = 0
    start: float = 2.0
    interval: float = 2.0
    every: int = 20
    sample_from: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.count, int) and 0 <= self.count <= 100):
            raise ValueError(f"identify count must be an integer in 0..100, got {self.count!r}")
        if not (isinstance(self.every, int) and self.every >= 1):
            raise ValueError(f"identify every must be an integer >= 1, got {self.every!r}")
        if not (math.isfinite(self.start) and self.start > 0.0):
            raise ValueError(f"identify start must be finite and > 0 [s], got {self.start!r}")
        if not (math.isfinite(self.interval) and self.interval > 0.0):
            raise ValueError(f"identify interval must be finite and > 0 [s], got {self.interval!r}")
        if not (math.isfinite(self.sample_from) and self.sample_from >= 0.0):
            raise ValueError(f"identify sample_from must be finite and >= 0 [s], got {self.sample_from!r}")

    @property
    def enabled(self) -> bool:
        return self.count > 0

    def time(self, j: int) -> float:
        """The time of fit j [s]."""
        return self.start + j * self.interval


def corrected_geometry(geom: Geometry, theta: np.ndarray) -> Geometry:
    """``geom`` (the given model) with the correction ``theta`` (22,) applied (see the module docstring)."""
    th = np.asarray(theta, dtype=float)
    n = geom.anchors.shape[0]
    inertia0 = np.asarray(geom.inertia, dtype=float)
    unit = float(np.trace(inertia0)) / 3.0
    d = np.diag(th[16:19] * np.diag(inertia0))
    d[0, 1] = d[1, 0] = th[19] * unit
    d[0, 2] = d[2, 0] = th[20] * unit
    d[1, 2] = d[2, 1] = th[21] * unit
    return dataclasses.replace(geom, anchors=np.asarray(geom.anchors, dtype=float) + th[:12].reshape(n, 3),
                               mass=geom.mass * (1.0 + th[12]),
                               attach=np.asarray(geom.attach, dtype=float) - th[13:16][None, :],
                               inertia=inertia0 + d)


def _residual(geom: Geometry, theta: np.ndarray, samples: np.ndarray, weight: float) -> np.ndarray:
    g = corrected_geometry(geom, theta)
    out = np.empty((samples.shape[0], 6))
    for k, row in enumerate(samples):
        h = row[22]
        out[k] = (rk4_step(g, row[0:12], row[18:22], h)[6:12] - row[12:18]) / h
    return np.concatenate(((out / SCALE).ravel(), weight * theta / SIGMA))


def _cost(geom: Geometry, theta: np.ndarray, samples: np.ndarray, weight: float) -> tuple[np.ndarray | None, float]:
    """(residual, cost) of theta; (None, inf) where the model is undefined at a sample."""
    try:
        r = _residual(geom, theta, samples, weight)
    except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
        return None, math.inf
    c = float(r @ r)
    return (r, c) if math.isfinite(c) else (None, math.inf)


def fit(geom: Geometry, theta: np.ndarray, samples: np.ndarray, weight: float = PRIOR_WEIGHT
        ) -> tuple[np.ndarray, float, float]:
    """Levenberg-Marquardt from ``theta`` (22,) on ``samples`` (k, :data:`ROW`): rows [the state at a step's
    start (12), the measured velocities at its end (6), the command over it (4), its length h], with the prior's
    ``weight``. Returns (theta, cost before, cost after), cost = the sum of squared residuals (inf where the model
    is undefined at a sample; then theta is returned unchanged)."""
    th = np.array(theta, dtype=float)
    r, cost = _cost(geom, th, samples, weight)
    cost0 = cost
    if r is None:
        return th, cost0, cost
    lam = _LAMBDA0
    for _ in range(_ITERATIONS):
        J = np.empty((r.size, N_THETA))
        try:
            for j in range(N_THETA):
                e = th.copy()
                e[j] += _JACOBIAN_STEP
                J[:, j] = (_residual(geom, e, samples, weight) - r) / _JACOBIAN_STEP
        except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
            break
        JTJ, grad = J.T @ J, J.T @ r
        accepted = False
        for _ in range(_TRIES):
            try:
                step = np.linalg.solve(JTJ + lam * np.diag(np.diag(JTJ)), -grad)
            except np.linalg.LinAlgError:
                step = None
            if step is not None:
                trial = th + step
                rt, ct = _cost(geom, trial, samples, weight)
                if rt is not None and ct < cost:
                    th, r, cost = trial, rt, ct
                    lam = max(lam / 10.0, _LAMBDA_MIN)
                    accepted = True
                    break
            lam *= 10.0
        if not accepted:
            break
    return th, cost0, cost


def admissible(geom: Geometry, theta: np.ndarray) -> bool:
    """Whether the correction stays within :data:`BOUNDS` and leaves the inertia positive definite."""
    th = np.asarray(theta, dtype=float)
    if not np.all(np.isfinite(th)):
        return False
    if np.max(np.abs(th[:12])) > BOUNDS[0] or abs(th[12]) > BOUNDS[1] or np.max(np.abs(th[13:16])) > BOUNDS[2]:
        return False
    return bool(np.linalg.eigvalsh(corrected_geometry(geom, th).inertia)[0] > 0.0)


def data_cost(geom: Geometry, theta: np.ndarray, samples: np.ndarray) -> float:
    """The misfit: the sum of the squared scaled residuals of the samples alone (no prior); inf where undefined."""
    return _cost(geom, theta, samples, 0.0)[1]


class ModelIdentifier:
    """The samples and the fits of one run (what the controller FMU keeps in its state).

    Per exchange step: :meth:`record` with the measured state that ended the step, then (when :meth:`due`)
    :meth:`identify`, and :meth:`commanded` with the command given for that state. Every ``every``-th step is a
    sample (a row of :data:`ROW`): the state at its start, the velocities at its end, its command, its length."""

    def __init__(self, geom: Geometry, settings: IdentifySettings) -> None:
        self.geom = geom
        self.settings = settings
        self.theta = np.zeros(N_THETA)
        self.samples = np.empty((MAX_SAMPLES, ROW))
        self.n_samples = 0
        self.fits = 0  # fits attempted
        self.accepted = 0
        #: (t, accepted, misfit before, misfit after, noise variance estimate) per fit
        self.log: list[tuple[float, bool, float, float, float]] = []
        self._prev: np.ndarray | None = None  # [s (12), tau (4)] of the current step's start
        self._steps = 0  # steps commanded so far

    def record(self, s: np.ndarray, h: float, t: float = 0.0) -> None:
        """The step of length h [s] that ended at t [s] with the measured state s (12): a sample when it is the first
        of ``every`` steps and started at or after ``sample_from``. One step, not a window's average: the command of a
        step is computed before the step's noise acts, so it is uncorrelated with it (a window's later commands react
        to its earlier noise through the feedback, which biases the fit)."""
        late = self.settings.sample_from > 0.0 and t - h < self.settings.sample_from - 1e-9
        if (self._prev is not None and (self._steps - 1) % self.settings.every == 0 and self.n_samples < MAX_SAMPLES
                and not late):
            p = self._prev
            row = self.samples[self.n_samples]
            row[0:12] = p[0:12]
            row[12:18] = s[6:12]
            row[18:22] = p[12:16]
            row[22] = h
            self.n_samples += 1

    def due(self, t: float) -> bool:
        """Whether the next fit is due at t [s]."""
        st = self.settings
        return self.fits < st.count and t >= st.time(self.fits) - 1e-9

    def identify(self, t: float) -> np.ndarray | None:
        """Fit now; the corrected theta when the fit is admissible and significant (the caller then redesigns and
        calls :meth:`accept`), else None. Two passes: the noise variance sigma^2 of a sample's residual is
        estimated from a first fit with the weak prior, then the fit is redone with the prior weight sigma (a
        prior consistent with the noise: it holds the directions the data do not determine at the given model).
        Significant: the misfit fell by more than SIGNIFICANCE N_THETA sigma^2 (a fit of noise alone lowers it by
        about N_THETA sigma^2)."""
        self.fits += 1
        samples = self.samples[: self.n_samples]
        n = self.n_samples
        if n == 0:
            self.log.append((t, False, math.inf, math.inf, math.inf))
            return None
        dof = max(6 * n - N_THETA, 1)
        th, _, _ = fit(self.geom, self.theta, samples, PRIOR_WEIGHT)
        variance = data_cost(self.geom, th, samples) / dof
        weight = math.sqrt(variance) if math.isfinite(variance) else math.inf
        if PRIOR_WEIGHT < weight < math.inf:
            th, _, _ = fit(self.geom, self.theta, samples, weight)
            variance = data_cost(self.geom, th, samples) / dof
        before, after = data_cost(self.geom, self.theta, samples), data_cost(self.geom, th, samples)
        ok = bool(before - after > SIGNIFICANCE * N_THETA * variance and admissible(self.geom, th))
        self.log.append((t, ok, before, after, variance))
        return th if ok else None

    def accept(self, theta: np.ndarray) -> None:
        self.theta = np.array(theta, dtype=float)
        self.accepted += 1

    def commanded(self, s: np.ndarray, tau: np.ndarray) -> None:
        """The command tau (4) given for the measured state s (12): the start of the next step."""
        self._prev = np.concatenate((s, tau))
        self._steps += 1
