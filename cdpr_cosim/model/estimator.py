"""The state estimator of the CDPR platform (NumPy reference of the estimator FMU fmus/estimator/cdpr_estimator.c,
docs/sensing.md): an extended Kalman filter on s = [X, Xd, b_g, e_q, c] (15 + n + 2 K n,) [m, rad, m/s, rad/s,
rad/s, m, m]; c the phasors of the quantization error's fundamental (K = ``quantization_harmonics``, 1 by default).

Prediction: the rigid-body model (RK4 of :func:`cdpr_cosim.model.dynamics.rk4_step`, ``nsub`` substeps of h) under
the tension input max(tau, 0), the gyro bias b_g constant; F by forward differences (step 1e-7 (1 + |s_j|)) in the
first 15 columns; the process noise the tension errors as accelerations G = M^-1 J^T (``tension_sigma`` per cable,
held over the step: h^4/4, h^3/2, h^2) plus ``accel_process_sigma`` on every coordinate, a white acceleration over
h (default 0); the bias a random walk. The encoders' quantization errors e_q: a first-order Markov process of
variance q^2/12 (q = ``encoder_quantum``), e_q <- phi (e_q - (dL(s) - dL)) + w with dL = L(X') - L(X) the predicted
length change over the step and dL(s) that of the state s (a reading stays within its count while its cable
moves: its error takes up the deviation), phi = exp(-6 |dL| / q) (the initial slope of the quantization error's
autocorrelation for a length moving by dL), Var w = (1 - phi^2) q^2/12. With the phasor (K = 1) the error read is
e_q + c_1: the sawtooth q round(L / q) - L = -(q / pi) sum_k (-1)^(k+1) sin(2 pi k L / q) / k has its fundamental
in c (variance q^2 / (2 pi^2) per component, 6 / pi^2 of q^2 / 12), e_q the rest (r = 1 - 6 / pi^2 of it: the
variances and e_q's deviation term times r, c_1's times 6 / pi^2); over a step c turns by omega = 2 pi dr / q, dr
the change of the length read (the states encoder_latency and one more steps back), times
rho = exp(-phase_diffusion omega_sigma^2 / 2), omega_sigma^2 = (2 pi / q)^2 h^2 j P_vv j^T the filter's own
variance of the turn, with the process noise (1 - rho^2) q^2 / (2 pi^2); its mean kept within its circle (q / pi).
Update: z = [encoder lengths (n), gyro (3), accelerometer (3, ``use_accel``)], h(s) = [L(X) + e_q, R^T E theta_dot +
b_g, R^T (p'' + g e_z)]; a reading d = ``latency`` samples old (at most the steps taken) is one of the state d steps
back, which the model gives from the current one: h_d(s) = h(f^-d(s)), f^-d the rigid-body model run backward over
the d steps since (RK4 substeps of -h_k under each step's tensions; the accelerometer's p'' under the tensions of
the step that ended there), the quantization errors those of the readings now arriving; H = dh_d/ds (a length read
a sample late depends on the rates too, -h dL/dX per sample) by forward differences at the prediction; the
covariance of a reading's error with the current one (P - d Q) H^T (the process noise of the d steps since is not
in it); Joseph-form covariance update; nis = nu^T S^-1 nu. Outlier gating: an update whose nis exceeds ``nis_gate``
is not applied (the estimate and its covariance the prediction's, ``rejected`` true, ``rejected_updates`` counts it),
unless ``nis_gate_steps`` updates in a row were rejected before it: then the updates are applied whatever their nis
until one is within the gate again (a lasting disagreement is the estimate's error, not a glitch).
Initialization: forward kinematics (:mod:`cdpr_cosim.model.forward_kinematics`) of the first encoder lengths from
``start``, at rest, bias 0, P0 diagonal.

Encoders on the winch drums of elastic cables (``stiffness`` EA_i > 0): the encoder reads the rest length, the chord
is stretched by the load cell's tension T_i: h_i = kappa_i L_i(X) + e_q,i, kappa_i = EA_i / (EA_i + max(T_i, 0))
(the elastic plant's straight cable without its damping term), the forward kinematics of the chords z_i / kappa_i,
and the load cell's error ``stretch_tension_sigma`` propagated into R: (kappa_i L_i / (EA_i + T_i))^2 sigma^2.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .dynamics import cable_lengths, euler_rate_matrix, forward_dynamics, rk4_step, rotation
from .forward_kinematics import forward_kinematics
from .geometry import Geometry

__all__ = ["EstimatorParams", "Ekf", "NS"]

#: the filter's state size without the quantization errors: pose, rates, gyro bias (the first e_q's index)
NS = 15


@dataclass(frozen=True)
class EstimatorParams:
    """The filter's parameters (the FMU's, same names and defaults; units there and in docs/sensing.md)."""

    integrator_step: float = 0.001
    encoder_sigma: float = 1e-6
    encoder_quantum: float = 2.0 * math.pi * 0.05 / 16384.0
    gyro_sigma: float = 7.73e-3
    accel_sigma: float = 0.058
    use_accel: int = 0
    tension_sigma: float = 1.0
    accel_process_sigma: float = 0.0
    gyro_bias_walk_psd: float = 1e-10
    sigma0_position: float = 1e-3
    sigma0_angle: float = 2e-3
    sigma0_velocity: float = 1e-3
    sigma0_angle_rate: float = 1e-3
    sigma0_gyro_bias: float = 1e-3
    encoder_latency: int = 1
    imu_latency: int = 2
    nis_max: float = 100.0
    nis_gate: float = 1e4
    nis_gate_steps: int = 5
    stretch_tension_sigma: float = 0.0
    quantization_harmonics: int = 1
    phase_diffusion: float = 2.0
    #: EA_i [N] of each cable read on its drum (n,); empty (default) or 0: inextensible, the encoder reads the chord
    stiffness: tuple[float, ...] = ()

    def fmu_parameters(self) -> dict[str, float]:
        """The FMU's parameter values (name -> value; ``stiffness`` as stiffness[i])."""
        out = {k: float(getattr(self, k)) for k in self.__dataclass_fields__ if k != "stiffness"}
        out.update({f"stiffness[{i}]": float(ea) for i, ea in enumerate(self.stiffness, start=1)})
        return out

    def kappa(self, tension: ArrayLike | None, n: int) -> np.ndarray:
        """The stretch factors (n,): rest length over chord, EA / (EA + max(T, 0)) for an elastic cable under the
        tensions ``tension`` (n,) [N] (None: 0), 1 for an inextensible one."""
        ea = np.zeros(n) if not self.stiffness else np.asarray(self.stiffness, dtype=float)
        t = np.zeros(n) if tension is None else np.maximum(np.asarray(tension, dtype=float), 0.0)
        return np.where(ea > 0.0, ea / np.where(ea > 0.0, ea + t, 1.0), 1.0)


class Ekf:
    """The filter of one run: :meth:`initialize` from the first readings, then :meth:`step` once per exchange step.

    Attributes: ``s`` (ns,) the estimate (ns = 15 + n + 2 K n), ``P`` (ns, ns) its covariance, ``nis`` of the last
    update, ``rejected`` whether the last update was rejected by ``nis_gate``, ``rejected_updates`` how many were,
    ``fk_converged``."""

    def __init__(self, geom: Geometry, params: EstimatorParams | None = None) -> None:
        self.geom = geom
        self.p = params or EstimatorParams()
        self.n = geom.ncables
        self.nz = self.n + 3 + (3 if self.p.use_accel else 0)
        q = self.p.encoder_quantum
        #: the quantization error's harmonics carried as phasors (none without quantization), e_q's share of q^2 / 12
        #: and each phasor component's variance (K,) [m^2]
        self.K = int(self.p.quantization_harmonics) if q > 0 else 0
        self.rest = 1.0 if self.K == 0 else 1.0 - 6.0 / (math.pi * math.pi) * sum(1.0 / (k * k)
                                                                                 for k in range(1, self.K + 1))
        self.cvar = np.array([q * q / (2.0 * math.pi * math.pi * (k * k)) for k in range(1, self.K + 1)])
        self.ns = NS + self.n + 2 * self.K * self.n

    def phasor(self, i: int, k: int) -> int:
        """The index of encoder i's harmonic k (0-based) phasor's first component in s."""
        return NS + self.n + 2 * (i * self.K + k)

    def reading_errors(self, s: np.ndarray) -> np.ndarray:
        """The readings' quantization errors of the state s (n,) [m]: e_q plus the phasors' first components."""
        e = s[NS:NS + self.n].copy()
        for k in range(self.K):
            e = e + s[[self.phasor(i, k) for i in range(self.n)]]
        return e

    # ---- the model

    def predict_state(self, s: np.ndarray, tau: np.ndarray, h: float) -> np.ndarray:
        """s after h [s] under the tensions tau (n,) [N] held (RK4 substeps no longer than integrator_step)."""
        nsub = max(1, math.ceil(h / self.p.integrator_step * (1 - 1e-12)))
        a = s[:12].copy()
        for _ in range(nsub):
            a = rk4_step(self.geom, a, tau, h / nsub)
        return np.concatenate([a, s[12:]])

    def measure(self, s: np.ndarray, tau: np.ndarray, eq: np.ndarray | None = None,
                kappa: np.ndarray | None = None) -> np.ndarray:
        """h(s) (nz,): lengths (times the stretch factors ``kappa`` (n,), default 1: the rest lengths) plus the
        quantization errors ``eq`` (n,; default s's) [m], gyro [rad/s], accelerometer [m/s^2] (use_accel)."""
        L = cable_lengths(self.geom, s[:6])
        if kappa is not None:
            L = kappa * L
        L = L + (self.reading_errors(s) if eq is None else eq)
        R = rotation(s[3:6])
        gyro = R.T @ (euler_rate_matrix(s[3:6]) @ s[9:12]) + s[12:15]
        if not self.p.use_accel:
            return np.concatenate([L, gyro])
        Xdd = forward_dynamics(self.geom, s[:6], s[6:12], tau)
        f = R.T @ (Xdd[:3] + np.array([0.0, 0.0, self.geom.g]))
        return np.concatenate([L, gyro, f])

    # ---- the filter

    def initialize(self, lengths: ArrayLike, start: ArrayLike, tau: ArrayLike,
                   stretch_tension: ArrayLike | None = None) -> None:
        """The initial estimate: forward kinematics of ``lengths`` (n,) [m] (divided by the stretch factors of
        ``stretch_tension`` (n,) [N]: the chords) from ``start`` (6,), at rest."""
        chords = np.asarray(lengths, dtype=float) / self.p.kappa(stretch_tension, self.n)
        sols = forward_kinematics(self.geom, chords, near=start)
        start = np.asarray(start, dtype=float)
        self.fk_converged = bool(sols) and float(np.max(np.abs(sols[0].pose - start))) < 0.5
        X = sols[0].pose if self.fk_converged else start
        self.s = np.concatenate([X, np.zeros(self.ns - 6)])
        p = self.p
        sig = np.array([p.sigma0_position] * 3 + [p.sigma0_angle] * 3 + [p.sigma0_velocity] * 3
                       + [p.sigma0_angle_rate] * 3 + [p.sigma0_gyro_bias] * 3
                       + [p.encoder_quantum / math.sqrt(12.0) * math.sqrt(self.rest)] * self.n
                       + [math.sqrt(c) for _ in range(self.n) for c in self.cvar for _ in range(2)])
        self.P = np.diag(sig ** 2)
        self.nis = 0.0
        self.rejected = False
        self.rejected_updates = 0
        self.rejected_in_a_row = 0
        #: the steps' records, the newest last: their tensions (n,) [N] and length h [s] (the initialization's: the
        #: initial tensions, h = 0)
        self.history: deque[tuple[np.ndarray, float]] = deque(maxlen=21)
        self.history.append((np.maximum(np.asarray(tau, dtype=float), 0.0), 0.0))

    def _age(self, latency: int) -> int:
        """The age of a reading ``latency`` samples old: at most the steps taken (the sensors' first sample)."""
        return min(latency, len(self.history) - 1)

    def _back(self, s: np.ndarray, *depths: int) -> list[np.ndarray]:
        """The states ``depths`` steps back from s, the state now (the newest record the step being taken), in the
        order given, from one backward run (the C filter's back_states): the rigid-body model run backward, RK4
        substeps of -h_k under each step's tensions, the newest first."""
        a, out = s[:12].copy(), {}
        for j in range(max(depths) + 1):
            if j in depths:
                out[j] = np.concatenate([a, s[12:]])
            if j == max(depths):
                break
            tau, h = self.history[-1 - j]
            nsub = max(1, math.ceil(h / self.p.integrator_step * (1 - 1e-12)))
            for _ in range(nsub):
                a = rk4_step(self.geom, a, tau, -h / nsub)
        return [out[d] for d in depths]

    def readings_of(self, s: np.ndarray, kappa: np.ndarray) -> np.ndarray:
        """What the state s (now) says the readings arriving now are (nz,): the encoders' those of the state
        encoder_latency steps back, the IMU's those of the state imu_latency steps back (:meth:`_back`; the
        accelerometer's under the tensions of the step that ended there), the quantization errors s's."""
        n, de, di = self.n, self._age(self.p.encoder_latency), self._age(self.p.imu_latency)
        eq = self.reading_errors(s)
        back_e, back_i = self._back(s, de, di)
        he = self.measure(back_e, self.history[-1 - de][0], eq, kappa)
        hi = self.measure(back_i, self.history[-1 - di][0], eq, kappa)
        return np.concatenate([he[:n], hi[n:]])

    def process_noise(self, s: np.ndarray, h: float) -> np.ndarray:
        """The process noise over a step of h [s] from s of the dynamic states and the gyro bias (NS, NS): the
        tension noise (tension_sigma, held over the step) through the forward dynamics' input matrix at s, the
        white acceleration accel_process_sigma on every coordinate, the bias random walk."""
        p, n = self.p, self.n
        base = forward_dynamics(self.geom, s[:6], s[6:12], np.zeros(n))
        G = np.column_stack([forward_dynamics(self.geom, s[:6], s[6:12], e) - base for e in np.eye(n)])
        Qt = p.tension_sigma ** 2 * (G @ G.T)
        Qa = p.accel_process_sigma ** 2 * np.eye(6)
        Q = np.zeros((NS, NS))
        Q[:6, :6] = Qt * h ** 4 / 4.0 + Qa * h ** 3 / 3.0
        Q[:6, 6:12] = Q[6:12, :6] = Qt * h ** 3 / 2.0 + Qa * h ** 2 / 2.0
        Q[6:12, 6:12] = Qt * h ** 2 + Qa * h
        Q[12:, 12:] = np.eye(3) * p.gyro_bias_walk_psd * h
        return Q

    def _turn_phasors(self, s: np.ndarray, sp: np.ndarray, kappa: np.ndarray, h: float, F: np.ndarray,
                      Q: np.ndarray) -> None:
        """The phasors' turn over the step into sp, F and Q (the C filter's quantization_turns): harmonic k turns by
        omega = 2 pi k dr / q, dr the change of the length read from the last step's readings to those arriving now
        (the states encoder_latency and one more steps back from sp; 0 while the sensors give their first sample),
        times rho = exp(-phase_diffusion (2 pi k / q)^2 h^2 kappa^2 j P_vv j^T / 2), process noise (1 - rho^2) cvar."""
        n, q = self.n, self.p.encoder_quantum
        now, before = self._age(self.p.encoder_latency), self._age(self.p.encoder_latency + 1)
        if now == before:
            dr = np.zeros(n)
        else:
            b_now, b_before = self._back(sp, now, before)
            dr = kappa * (cable_lengths(self.geom, b_now[:6]) - cable_lengths(self.geom, b_before[:6]))
        L0 = cable_lengths(self.geom, s[:6])
        J = np.empty((n, 6))
        for j in range(6):
            x = s[:6].copy()
            x[j] += 1e-7
            J[:, j] = (cable_lengths(self.geom, x) - L0) / 1e-7
        var = h * h * np.einsum("ij,jk,ik->i", J, self.P[6:12, 6:12], J) * kappa * kappa
        for i in range(n):
            for k in range(self.K):
                a = self.phasor(i, k)
                g = 2.0 * math.pi * (k + 1) / q
                w = g * dr[i]
                rho = math.exp(-0.5 * g * g * var[i] * self.p.phase_diffusion)
                c, sn = math.cos(w), math.sin(w)
                F[a:a + 2, a:a + 2] = rho * np.array([[c, sn], [-sn, c]])
                sp[a:a + 2] = F[a:a + 2, a:a + 2] @ s[a:a + 2]
                Q[a, a] = Q[a + 1, a + 1] = (1.0 - rho * rho) * self.cvar[k]

    def step(self, h: float, tau: ArrayLike, lengths: ArrayLike, gyro: ArrayLike,
             accel: ArrayLike | None = None, stretch_tension: ArrayLike | None = None) -> None:
        """One exchange step of h [s]: predict under ``tau`` (n,) [N], update with the readings (the encoders'
        of elastic cables stretched by ``stretch_tension`` (n,) [N])."""
        p, n, nz, ns = self.p, self.n, self.nz, self.ns
        tau = np.maximum(np.asarray(tau, dtype=float), 0.0)
        kappa = p.kappa(stretch_tension, n)
        s = self.s
        self.history.append((tau, float(h)))  # this step's record, the newest
        sp = self.predict_state(s, tau, h)
        q = p.encoder_quantum
        dL = cable_lengths(self.geom, sp[:6]) - cable_lengths(self.geom, s[:6])
        phi = np.exp(-6.0 * np.abs(kappa * dL) / q) if q > 0 else np.zeros(n)  # the reading moves by kappa dL
        eq = slice(NS, NS + n)
        sp[eq] = phi * s[eq]
        F = np.zeros((ns, ns))
        F[eq, eq] = np.diag(phi)
        for j in range(NS):
            st = s.copy()
            dj = 1e-7 * (1.0 + abs(s[j]))
            st[j] += dj
            ft = self.predict_state(st, tau, h)
            F[:NS, j] = (ft - sp)[:NS] / dj
            # e_q <- phi (e_q - (dL(s) - dL)): the reading stays within its count (the C filter's comment); the whole
            # error takes up the deviation, e_q and the phasors each their share of the variance
            dev = kappa * (cable_lengths(self.geom, ft[:6]) - cable_lengths(self.geom, st[:6]) - dL)
            F[eq, j] = -phi * self.rest * dev / dj
            for k in range(self.K):
                share = 6.0 / (math.pi * math.pi) / ((k + 1) * (k + 1))
                F[[self.phasor(i, k) for i in range(n)], j] = -phi * share * dev / dj
        Q = np.zeros((ns, ns))
        Q[:NS, :NS] = self.process_noise(s, h)
        Q[eq, eq] = np.diag((1.0 - phi ** 2) * q ** 2 / 12.0 * self.rest)
        if self.K:
            self._turn_phasors(s, sp, kappa, h, F, Q)
        P = F @ self.P @ F.T + Q
        P = 0.5 * (P + P.T)
        z = np.concatenate([np.asarray(lengths, dtype=float), np.asarray(gyro, dtype=float)]
                           + ([np.asarray(accel, dtype=float)] if p.use_accel else []))
        hz = self.readings_of(sp, kappa)
        nu = z - hz
        H = np.zeros((nz, ns))
        for j in range(NS + n):
            st = sp.copy()
            dj = 1e-7 * (1.0 + abs(sp[j]))
            st[j] += dj
            H[:, j] = (self.readings_of(st, kappa) - hz) / dj
        for i in range(n):  # the phasors' first components add to their encoder's reading
            for k in range(self.K):
                H[i, self.phasor(i, k)] = 1.0
        Rm = np.array([p.encoder_sigma ** 2] * n + [p.gyro_sigma ** 2] * 3 + ([p.accel_sigma ** 2] * 3 if p.use_accel
                                                                              else []))
        if p.stiffness:  # the load cell's error through the stretch: d(kappa L)/dT = -kappa L / (EA + T)
            ea = np.asarray(p.stiffness, dtype=float)
            t = np.zeros(n) if stretch_tension is None else np.maximum(np.asarray(stretch_tension, dtype=float), 0.0)
            g = np.where(ea > 0.0, kappa * cable_lengths(self.geom, sp[:6]) / (ea + t) * p.stretch_tension_sigma, 0.0)
            Rm[:n] += g ** 2
        # a reading d samples old: its error's covariance with the current one (P - d Q) H^T, two readings'
        # H_i (P - max(d_i, d_j) Q) H_j^T (Q of the dynamic states only; the C filter's comment)
        lat = np.array([self._age(p.encoder_latency)] * n + [self._age(p.imu_latency)] * (nz - n), dtype=float)
        Qd = np.zeros_like(Q)
        Qd[:NS, :NS] = Q[:NS, :NS]
        PHt, QHt = P @ H.T, Qd @ H.T
        for _ in range(2):
            C = PHt - QHt * lat[None, :]
            S = H @ PHt - (H @ QHt) * np.maximum.outer(lat, lat) + np.diag(Rm)
            S = 0.5 * (S + S.T)
            try:
                np.linalg.cholesky(S)
                break
            except np.linalg.LinAlgError:  # not positive definite: the readings taken as current
                lat[:] = 0.0
        K = np.linalg.solve(S, C.T).T
        self.nis = float(nu @ np.linalg.solve(S, nu))
        self.rejected = self.nis > p.nis_gate and self.rejected_in_a_row < p.nis_gate_steps
        if self.rejected:  # an outlier: the readings of this step not applied, the estimate is the prediction
            self.rejected_updates += 1
            self.rejected_in_a_row += 1
            self.s, self.P = sp, P
            return
        if self.nis <= p.nis_gate:  # admitted over the gate (after nis_gate_steps): until one is within it
            self.rejected_in_a_row = 0
        self.s = sp + K @ nu
        for i in range(n):  # a phasor's mean within its circle, of radius q / (pi k) (the C filter's comment)
            for k in range(self.K):
                a = self.phasor(i, k)
                r = math.sqrt(self.s[a] * self.s[a] + self.s[a + 1] * self.s[a + 1])
                amp = p.encoder_quantum / (math.pi * (k + 1))
                if r > amp:
                    self.s[a:a + 2] *= amp / r
        P = P - K @ C.T - C @ K.T + K @ S @ K.T  # the Joseph form (I - KH) P (I - KH)^T + K R K^T at latency 0
        self.P = 0.5 * (P + P.T)

    @property
    def healthy(self) -> bool:
        """The forward kinematics converged and the last update was applied with a nis of at most nis_max."""
        return self.fk_converged and not self.rejected and self.nis <= self.p.nis_max
