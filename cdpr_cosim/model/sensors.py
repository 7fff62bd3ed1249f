"""The sensors of the CDPR (NumPy reference of the sensors FMU fmus/sensors/cdpr_sensors.c, docs/sensing.md).

Measurements of the true state s = [X, Xd] (12,) [m, rad, m/s, rad/s] under the applied tensions tau (n,) [N]:

* encoders: the cable lengths quantized to q = 2 pi drum_radius / encoder_counts_per_turn [m]; or, on the winch
  drums (``length_source = 2``), the drum angles theta_i quantized to 2 pi / encoder_counts_per_turn [rad] and read
  as the rest lengths rest_length_start_i + drum_radius theta_i [m];
* IMU at the centre of mass: gyro = R^T E(theta) theta_dot + b_g + n_g [rad/s], accel = R^T (p'' + g e_z) + b_a +
  n_a [m/s^2] (p'' of the rigid-body model), n ~ N(0, noise_psd / h) per sample, turn-on biases b(0) ~
  N(0, bias_sigma^2), random walks b <- b + sqrt(bias_walk_psd h) N(0, 1);
* load cells: max(tau, 0) + offset + N(0, load_cell_noise^2) [N];

each read with a latency of whole samples. The random numbers are the FMU's: one splitmix64 stream seeded by
``seed``, Box-Muller normals, drawn in the FMU's order, so the reference reproduces the FMU to rounding.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .dynamics import cable_lengths, euler_rate_matrix, forward_dynamics, rotation
from .geometry import Geometry

__all__ = ["SensorParams", "Sensors", "SplitMix"]

_MASK = (1 << 64) - 1


class SplitMix:
    """splitmix64 with the FMU's Box-Muller normals (cdpr_sensors.c: ``splitmix``, ``normal``)."""

    def __init__(self, seed: int) -> None:
        self.s = int(seed) & _MASK
        self.next()  # the seed scrambled once

    def next(self) -> int:
        self.s = (self.s + 0x9E3779B97F4A7C15) & _MASK
        z = self.s
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        return z ^ (z >> 31)

    def normal(self) -> float:
        u1 = ((self.next() >> 11) + 1.0) * (1.0 / 9007199254740992.0)
        u2 = (self.next() >> 11) * (1.0 / 9007199254740992.0)
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@dataclass(frozen=True)
class SensorParams:
    """The sensors' parameters (the FMU's, same names and defaults; units there and in docs/sensing.md)."""

    seed: int = 0
    drum_radius: float = 0.05
    encoder_counts_per_turn: float = 16384.0
    encoder_latency: int = 1
    gyro_noise_psd: float = 5.968e-8
    gyro_bias_sigma: float = 1e-3
    gyro_bias_walk_psd: float = 1e-10
    accel_noise_psd: float = 2.945e-6
    accel_bias_sigma: float = 0.02
    accel_bias_walk_psd: float = 1e-8
    imu_latency: int = 2
    load_cell_noise: float = 0.25
    load_cell_offset_sigma: float = 1.0
    load_cell_latency: int = 1
    #: 0: the chords of the pose; 2: the drum angles given to :meth:`Sensors.sample` (the FMU's length_source)
    length_source: int = 0
    #: each drum's rest length at angle 0 [m] (n,; length_source 2)
    rest_length_start: tuple[float, ...] = ()

    @property
    def quantum(self) -> float:
        """The encoder's length per count [m] (0: no quantization)."""
        c = self.encoder_counts_per_turn
        return 2.0 * math.pi * self.drum_radius / c if c > 0 else 0.0

    def fmu_parameters(self) -> dict[str, float]:
        """The FMU's parameter values (name -> value; ``rest_length_start`` as rest_length_start[i])."""
        out = {k: float(getattr(self, k)) for k in self.__dataclass_fields__ if k != "rest_length_start"}
        out.update({f"rest_length_start[{i}]": float(v) for i, v in enumerate(self.rest_length_start, start=1)})
        return out


def true_imu(geom: Geometry, state: ArrayLike, tau: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The noise-free IMU readings at the centre of mass: body angular rate R^T E theta_dot (3,) [rad/s] and
    specific force R^T (p'' + g e_z) (3,) [m/s^2] under the tensions max(tau, 0)."""
    s = np.asarray(state, dtype=float)
    X, Xd = s[:6], s[6:]
    Xdd = forward_dynamics(geom, X, Xd, np.maximum(np.asarray(tau, dtype=float), 0.0))
    R = rotation(X[3:])
    w = euler_rate_matrix(X[3:]) @ Xd[3:]
    f = Xdd[:3] + np.array([0.0, 0.0, geom.g])
    return R.T @ w, R.T @ f


class Sensors:
    """The sensors of one run: :meth:`sample` once per exchange step (the first call, ``noisy=False``, is the
    initial sample); :meth:`outputs` the readings with their latencies."""

    def __init__(self, geom: Geometry, params: SensorParams | None = None) -> None:
        self.geom = geom
        self.p = params or SensorParams()
        n = geom.ncables
        self.rng = SplitMix(self.p.seed)
        self.gyro_bias = np.array([self.p.gyro_bias_sigma * self.rng.normal() for _ in range(3)])
        self.accel_bias = np.array([self.p.accel_bias_sigma * self.rng.normal() for _ in range(3)])
        self.offset = np.array([self.p.load_cell_offset_sigma * self.rng.normal() for _ in range(n)])
        self.history: deque[np.ndarray] = deque(maxlen=21)

    def sample(self, state: ArrayLike, tau: ArrayLike, h: float, noisy: bool = True,
               drum_angle: ArrayLike | None = None) -> None:
        """Take one sample of the state (12,) under the tensions (n,) [N] after a step of h [s] (and of the drum
        angles (n,) [rad] with length_source 2)."""
        n = self.geom.ncables
        s = np.asarray(state, dtype=float)
        q = self.p.quantum
        if self.p.length_source == 2:
            c = self.p.encoder_counts_per_turn
            th = np.asarray(drum_angle, dtype=float)
            if c > 0:
                qa = 2.0 * math.pi / c
                th = qa * np.floor(th / qa + 0.5)
            L = np.asarray(self.p.rest_length_start, dtype=float) + self.p.drum_radius * th
        else:
            L = cable_lengths(self.geom, s[:6])
            if q > 0:
                L = q * np.floor(L / q + 0.5)
        w, f = true_imu(self.geom, s, tau)
        cells = np.maximum(np.asarray(tau, dtype=float), 0.0).copy()
        if noisy:
            rh = math.sqrt(h)
            for k in range(3):
                self.gyro_bias[k] += math.sqrt(self.p.gyro_bias_walk_psd) * rh * self.rng.normal()
                self.accel_bias[k] += math.sqrt(self.p.accel_bias_walk_psd) * rh * self.rng.normal()
            for k in range(3):
                w[k] += math.sqrt(self.p.gyro_noise_psd) / rh * self.rng.normal()
                f[k] += math.sqrt(self.p.accel_noise_psd) / rh * self.rng.normal()
            for i in range(n):
                cells[i] += self.p.load_cell_noise * self.rng.normal()
        self.history.append(np.concatenate([L, w + self.gyro_bias, f + self.accel_bias, cells + self.offset]))

    def outputs(self) -> dict[str, np.ndarray]:
        """The readings: ``encoder_length`` (n,) [m], ``gyro`` (3,) [rad/s], ``accel`` (3,) [m/s^2],
        ``load_cell`` (n,) [N], each its latency old (at most as old as the first sample)."""
        n = self.geom.ncables

        def aged(latency: int) -> np.ndarray:
            return self.history[-1 - min(latency, len(self.history) - 1)]

        e, i, c = aged(self.p.encoder_latency), aged(self.p.imu_latency), aged(self.p.load_cell_latency)
        return {"encoder_length": e[:n], "gyro": i[n:n + 3], "accel": i[n + 3:n + 6], "load_cell": c[n + 6:]}
