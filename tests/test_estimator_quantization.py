"""The estimator's model of the encoders' quantization error (cdpr_cosim/model/estimator.py, the C filter's
quantization_turns): e_q, a Markov state, plus the sawtooth's fundamental as a phasor. Checked against the closed
form of the sampled sawtooth's autocovariance and against the sensors' own quantizer, the phasor's turn over a step
against the rotation it must be, and its mean kept within its circle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_cosim.model.dynamics import cable_lengths
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.estimator import NS, Ekf, EstimatorParams
from cdpr_cosim.model.geometry import preset

Q = 2.0 * math.pi * 0.05 / 16384.0
H = 1e-3


def _closed_form(f: float, lags: np.ndarray) -> np.ndarray:
    """(q^2 / 12) (1 - 6 x + 6 x^2), x = frac(m f): the sampled sawtooth's autocovariance at lag m for a length
    moving f counts per step, its phase uniform (= (q^2 / 12) (6 / pi^2) sum_k cos(2 pi k f m) / k^2)."""
    x = np.mod(lags * f, 1.0)
    return Q * Q / 12.0 * (1.0 - 6.0 * x + 6.0 * x * x)


def test_closed_form_against_the_sensors_quantizer() -> None:
    """The closed form against the sensors' quantizer, q floor(L / q + 0.5) (fmus/sensors): lengths L0 + m f q with
    L0 uniform over 20 counts (10^5 draws), lags 0..6; a wrong sign or period would miss by 0.1 q^2."""
    rng = np.random.default_rng(7)
    f = 0.37
    L0 = 3.0 + rng.uniform(0.0, 20.0 * Q, 100_000)
    err = np.array([Q * np.floor((L0 + m * f * Q) / Q + 0.5) - (L0 + m * f * Q) for m in range(7)])
    np.testing.assert_allclose(np.mean(err * err[0], axis=1), _closed_form(f, np.arange(7)), rtol=0.0,
                               atol=0.01 * Q * Q)


@pytest.mark.parametrize("f", [0.0, 0.013, 0.25, 0.5, 0.37, 2.71])
def test_phasor_carries_the_fundamental_of_the_autocovariance(f: float) -> None:
    """The variances the filter gives its pieces: at lag 0 e_q's share and the phasor's component add up to q^2/12;
    turned m steps by 2 pi f, the phasor's covariance is the closed form's fundamental, so the closed form less it
    is the harmonics above it, within their bound sum_k>1 1 / k^2 of q^2 / (2 pi^2) at every lag."""
    ekf = Ekf(preset(), EstimatorParams(encoder_quantum=Q))
    assert ekf.K == 1 and ekf.rest == pytest.approx(1.0 - 6.0 / math.pi ** 2, rel=1e-15)
    lags = np.arange(40)
    phasor = ekf.cvar[0] * np.cos(2.0 * math.pi * f * lags)
    want = _closed_form(f, lags)
    assert ekf.rest * Q * Q / 12.0 + ekf.cvar[0] == pytest.approx(want[0], rel=1e-12)
    tail = Q * Q / (2.0 * math.pi ** 2) * (math.pi ** 2 / 6.0 - 1.0)
    assert np.max(np.abs(want[1:] - phasor[1:])) <= tail * (1.0 + 1e-9)


def _ekf_at_rest(**params: float) -> tuple[Ekf, np.ndarray]:
    geom = preset()
    eq = require_equilibrium(geom, 1.0, 1.0, 1.0, 0.0)
    ekf = Ekf(geom, EstimatorParams(encoder_latency=0, imu_latency=0, **params))
    ekf.initialize(cable_lengths(geom, eq.pose), eq.pose, eq.tensions)
    return ekf, np.asarray(eq.tensions)


@pytest.mark.parametrize("diffusion", [0.0, 2.0])
def test_the_phasor_turns_with_the_length_read(diffusion: float) -> None:
    """Over one step of a platform moving at 0.1 m/s along x, each encoder's phasor block of F is rho R(omega),
    omega = 2 pi dL / q of that encoder's length change, rho = 1 exactly without diffusion and below 1 with it (the
    filter's rates uncertain), its process noise (1 - rho^2) q^2 / (2 pi^2): the stationary variance kept."""
    ekf, tau = _ekf_at_rest(phase_diffusion=diffusion)
    s = ekf.s.copy()
    s[6] = 0.1
    ekf.s = s
    sp = ekf.predict_state(s, tau, H)
    ekf.history.append((tau, H))
    F, Qm = np.zeros((ekf.ns, ekf.ns)), np.zeros((ekf.ns, ekf.ns))
    ekf._turn_phasors(s, sp, np.ones(ekf.n), H, F, Qm)
    dL = cable_lengths(ekf.geom, sp[:6]) - cable_lengths(ekf.geom, s[:6])
    for i in range(ekf.n):
        a = ekf.phasor(i, 0)
        w = 2.0 * math.pi * dL[i] / ekf.p.encoder_quantum
        block = F[a:a + 2, a:a + 2]
        rho = math.hypot(block[0, 0], block[0, 1])
        np.testing.assert_allclose(block / rho, [[math.cos(w), math.sin(w)], [-math.sin(w), math.cos(w)]],
                                   rtol=0.0, atol=1e-9)
        assert (rho == 1.0) if diffusion == 0.0 else (0.5 < rho < 1.0)
        assert Qm[a, a] == Qm[a + 1, a + 1] == pytest.approx((1.0 - rho * rho) * ekf.cvar[0], rel=1e-12, abs=0.0)
    assert abs(dL[0]) > 0.1 * ekf.p.encoder_quantum  # the cables did move: the turn is not the identity


def test_a_phasor_stays_within_its_circle() -> None:
    """A reading 5 cm off (an innovation 2600 counts wide) would put the phasor's mean centimetres out; the update
    keeps it within q / pi, the fundamental's amplitude, and leaves it alone within (no effect in normal updates)."""
    ekf, tau = _ekf_at_rest(nis_gate=math.inf)
    z = cable_lengths(ekf.geom, ekf.s[:6])
    ekf.step(H, tau, z, np.zeros(3))
    a = ekf.phasor(0, 0)
    assert 0.0 < math.hypot(*ekf.s[a:a + 2]) < ekf.p.encoder_quantum / math.pi
    ekf.step(H, tau, z + 0.05 * np.eye(ekf.n)[0], np.zeros(3))
    assert math.hypot(*ekf.s[a:a + 2]) == pytest.approx(ekf.p.encoder_quantum / math.pi, rel=1e-12)
    assert np.all(np.abs(ekf.s[NS:NS + ekf.n]) > 0.0)
