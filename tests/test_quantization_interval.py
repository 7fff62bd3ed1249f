"""The prototype of benchmarks/quantization_interval.py (the encoders' quantization as an interval, density
truncation): the truncated normal's moments against scipy's closed form, the scalar truncation update consistent
by Monte Carlo, and the filter on quantized late readings of a swinging platform (it tracks the truth; an interval
far wider than the filter's uncertainty changes nothing)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import truncnorm

from benchmarks.quantization_interval import IntervalEkf, truncated_moments
from cdpr_cosim.model.dynamics import rk4_step
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.estimator import NS, Ekf, EstimatorParams
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.model.sensors import SensorParams, Sensors

H = 1e-3


@pytest.mark.parametrize("a, b", [(-1.0, 1.0), (-0.3, 2.0), (0.5, 1.5), (3.0, 4.0), (-4.0, -3.0), (10.0, 10.5),
                                  (-math.inf, 0.2), (1.0, math.inf), (-2.0, math.inf), (-0.01, 0.01), (-9.0, -8.9)])
def test_truncated_moments(a: float, b: float) -> None:
    mean, var = truncated_moments(a, b)
    want_mean, want_var = truncnorm.stats(a, b, moments="mv")
    assert mean == pytest.approx(float(want_mean), rel=1e-9, abs=1e-12)
    assert var == pytest.approx(float(want_var), rel=1e-6)
    if not (math.isinf(a) or math.isinf(b)):
        assert a <= mean <= b and var <= (b - a) ** 2 / 4.0


@pytest.mark.parametrize("sd", [0.15, 0.7, 3.0])
def test_truncation_is_consistent_for_one_reading(sd: float) -> None:
    """A length drawn from the prior N(0, sd^2) and quantized to q = 1: the truncated mean m' and variance v' of
    the prior to the reading's count are the posterior's first two moments, so E[(L - m')^2 / v'] over the draws
    is 1, whether the prior is narrower than a count or wider."""
    rng = np.random.default_rng(1)
    q = 1.0
    L = rng.normal(0.0, sd, 20000)
    y = q * np.floor(L / q + 0.5)
    ratio = []
    for Li, yi in zip(L, y, strict=True):
        m, v = truncated_moments((yi - q / 2) / sd, (yi + q / 2) / sd)
        ratio.append((Li / sd - m) ** 2 / v)
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.03)


def _readings(n: int, sensors: SensorParams, seed: int = 0):  # noqa: ANN202
    """The truth (n + 1, 12) of the platform driven from rest at its equilibrium by tensions varying around the
    equilibrium's with 1 N of white force noise, its sensors' readings (n + 1 dicts) and the commands (n + 1, 4)
    of the steps (the filter runs on the command)."""
    geom = preset()
    eq = require_equilibrium(geom, 1.0, 1.0, 1.0, 0.0)
    rng = np.random.default_rng(seed)
    s = np.concatenate([eq.pose, np.zeros(6)])
    t = H * np.arange(n + 1)
    cmd = eq.tensions[None, :] * (1.0 + 0.05 * np.sin(2.0 * t[:, None] + np.arange(4)[None, :]))
    sens = Sensors(geom, sensors)
    sens.sample(s, cmd[0], 1.0, noisy=False)
    truth, readings = [s], [sens.outputs()]
    for k in range(n):
        tau = cmd[k] + rng.normal(0.0, 1.0, 4)
        s = rk4_step(geom, s, tau, H)
        sens.sample(s, tau, H)
        truth.append(s)
        readings.append(sens.outputs())
    return np.array(truth), readings, cmd, eq


def _run(ekf: IntervalEkf, readings: list, cmd: np.ndarray, eq) -> np.ndarray:  # noqa: ANN001
    ekf.initialize(readings[0]["encoder_length"], eq.pose, cmd[0])
    rows = [ekf.s[:12].copy()]
    for k in range(1, len(readings)):
        ekf.step(H, cmd[k - 1], readings[k]["encoder_length"], readings[k]["gyro"])
        rows.append(ekf.s[:12].copy())
        assert np.all(ekf.s[NS:] == 0.0) and np.all(ekf.P[NS:] == 0.0)  # no quantization states
    return np.array(rows)


@pytest.mark.slow
@pytest.mark.parametrize("floor", [False, True])
def test_the_interval_filter_tracks_the_truth(floor: bool) -> None:
    """Quantized encoders (16384 counts on a 0.05 m drum, a sample late), the gyro (two late): after 0.1 s the
    position error rms no more than 1.5 times the Ekf's on the same readings, and a count as wide as 1 m (the
    interval far wider than the filter's uncertainty of the lengths, 1 mm at the start) gives the estimate of the
    filter without encoders (the readings said nothing)."""
    truth, readings, cmd, eq = _readings(250, SensorParams(seed=3))
    geom = preset()
    got = _run(IntervalEkf(geom, EstimatorParams(), floor=floor), readings, cmd, eq)
    ekf = Ekf(geom, EstimatorParams())  # the estimator's filter (quantization-error states) on the same readings
    ekf.initialize(readings[0]["encoder_length"], eq.pose, cmd[0])
    ref = [ekf.s[:12].copy()]
    for k in range(1, len(readings)):
        ekf.step(H, cmd[k - 1], readings[k]["encoder_length"], readings[k]["gyro"])
        ref.append(ekf.s[:12].copy())
    err = np.linalg.norm(got[100:, :3] - truth[100:, :3], axis=1)
    err_ref = np.linalg.norm(np.array(ref)[100:, :3] - truth[100:, :3], axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 1.5 * np.sqrt(np.mean(err_ref ** 2)) and np.max(err) < 1e-3
    wide = dataclasses.replace(EstimatorParams(), encoder_quantum=1.0)  # [y - 0.5 m, y + 0.5 m): 500 sigmas
    no_info = _run(IntervalEkf(geom, wide, floor=floor), readings, cmd, eq)
    gyro_only = _run(IntervalEkf(geom, dataclasses.replace(wide, encoder_quantum=math.inf), floor=floor), readings,
                     cmd, eq)
    np.testing.assert_allclose(no_info, gyro_only, rtol=0.0, atol=1e-12)
    assert np.max(np.abs(gyro_only[:, :3] - got[:, :3])) > 1e-5  # where the counts are 19 um, they do say something
