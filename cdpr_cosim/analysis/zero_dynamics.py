"""The zero dynamics (sway modes) of the CDPR under the linearizing control, checked by simulation.

:func:`zero_dynamics` (from :mod:`cdpr_cosim.model.zero_dynamics`, re-exported here) linearizes the internal
dynamics of the tilt, zeta = (alpha, beta, dalpha, dbeta), at a set point: two sway modes, undamped in the
paper's model. :func:`free_sway` checks the prediction: it runs the closed loop (continuous control,
:func:`~cdpr_cosim.model.closed_loop.simulate_continuous`) from the equilibrium displaced along one mode and
measures the sway frequency by zero crossings (:func:`zero_crossing_frequency`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cdpr_cosim.model.closed_loop import simulate_continuous
from cdpr_cosim.model.geometry import Geometry
from cdpr_cosim.model.zero_dynamics import ZETA_INDICES, ZeroDynamics, zero_dynamics, zero_dynamics_rhs

__all__ = ["FreeSway", "ZeroDynamics", "free_sway", "zero_crossing_frequency", "zero_dynamics",
           "zero_dynamics_rhs"]


def zero_crossing_frequency(t: ArrayLike, signal: ArrayLike) -> float:
    """Frequency [Hz] of an oscillating signal from its zero crossings (about its mean), linearly
    interpolated: (number of crossings - 1) / 2 over the time between the first and the last crossing.
    NaN with fewer than 3 crossings."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(signal, dtype=float)
    s = s - 0.5 * (s.max() + s.min())
    idx = np.nonzero(np.signbit(s[:-1]) != np.signbit(s[1:]))[0]
    if idx.size < 3:
        return math.nan
    tc = t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])
    return (tc.size - 1) / (2.0 * (tc[-1] - tc[0]))


def fft_peaks(t: ArrayLike, signal: ArrayLike, n: int = 2) -> np.ndarray:
    """The ``n`` strongest spectral peaks [Hz] of a uniformly sampled signal (Hann window, zero padded 16x,
    parabolic interpolation), strongest first."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(signal, dtype=float)
    s = (s - s.mean()) * np.hanning(s.size)
    dt = float(t[1] - t[0])
    nfft = 16 * s.size
    spec = np.abs(np.fft.rfft(s, nfft))
    freqs = np.fft.rfftfreq(nfft, dt)
    peaks = [i for i in range(1, spec.size - 1) if spec[i] >= spec[i - 1] and spec[i] > spec[i + 1]]
    peaks.sort(key=lambda i: -spec[i])
    out = []
    for i in peaks[:n]:
        a, b, c = np.log(spec[i - 1:i + 2] + 1e-300)
        shift = 0.5 * (a - c) / (a - 2.0 * b + c) if (a - 2.0 * b + c) != 0.0 else 0.0
        out.append(freqs[i] + shift * (freqs[1] - freqs[0]))
    return np.array(out)


@dataclass(frozen=True, eq=False)
class FreeSway:
    """A simulated free sway: ``time`` (n,) [s], ``alpha``, ``beta`` (n,) [rad] offsets from the
    equilibrium, the measured frequency [Hz] and amplitude ratio (last / first peak of the larger tilt)."""

    time: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    frequency_hz: float
    decay_ratio: float
    max_output_error: float


def free_sway(geom: Geometry, zd: ZeroDynamics, mode: int, amplitude: float = math.radians(0.05),
              duration: float = 6.0, output_step: float = 1e-3, rtol: float = 1e-9) -> FreeSway:
    """Run the continuous closed loop at the set point of ``zd`` from the equilibrium displaced along
    ``mode`` (0 or 1, :meth:`ZeroDynamics.mode_state`, largest tilt ``amplitude`` [rad]) and measure the sway.

    The controller is the paper's (poles -10, tension limits 1..500 N, :func:`simulate_continuous`); its
    outputs start at their set point, so the motion is the zero dynamics. Keep the amplitude small: the
    linearization is only neutrally stable, and near the room centre (e.g. the paper's end point) the
    nonlinear zero dynamics diverge from a 0.5 deg sway within seconds. ``max_output_error`` [m] is the
    largest deviation of (x, y, z) from the set point.
    """
    eq = zd.equilibrium
    s0 = np.concatenate((np.array(eq.pose, dtype=float), np.zeros(6)))
    s0[list(ZETA_INDICES)] += zd.mode_state(mode, amplitude)
    point = zd.point
    res = simulate_continuous(geom, start=point, end=point, duration=1.0, stop_time=duration,
                              output_step=output_step, initial_state=s0, rtol=rtol, atol=1e-12)
    a = res.state[:, 3] - eq.pose[3]
    b = res.state[:, 4] - eq.pose[4]
    main = a if np.ptp(a) >= np.ptp(b) else b
    f = zero_crossing_frequency(res.time, main)
    n_per = max(1, int(round(1.0 / (f * output_step)))) if math.isfinite(f) else main.size
    first, last = np.abs(main[:n_per]).max(), np.abs(main[-n_per:]).max()
    err = float(np.abs(res.state[:, :3] - point[:3]).max())
    return FreeSway(res.time, a, b, f, float(last / first) if first > 0 else math.nan, err)
