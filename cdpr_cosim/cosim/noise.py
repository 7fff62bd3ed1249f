"""Noise injection on connections: band-limited white noise with Simulink semantics.

Simulink's *Band-Limited White Noise* block with noise power P (the height of the PSD) and sample time Ts
outputs Gaussian samples of variance P / Ts, each held for Ts; here every channel has its own independent
stream, seeded reproducibly from the run's seed. The noise is pre-generated for the whole run, so injecting
it in the loop is one vector addition, and the recorder can store exactly what was injected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cdpr_cosim.cosim.normals import fill_normal
from cdpr_cosim.errors import UserError
from cdpr_cosim.timegrid import whole_multiple


class NoiseSpecError(UserError, ValueError):
    """A noise specification does not fit the exchange step."""


@dataclass(frozen=True)
class NoiseSpec:
    """Noise on a set of inputs: ``targets`` are ``(instance, variable)`` pairs fed by connections."""

    targets: tuple[tuple[str, str], ...]
    power: float
    sample_time: float
    seed: int = 0
    #: further inputs that get the very values of a target: (index into targets, instance, variable); e.g. the
    #: sensors' tension inputs, which measure the force noise the plant is driven by (docs/sensing.md)
    mirrors: tuple[tuple[int, str, str], ...] = ()

    @property
    def sigma(self) -> float:
        """Standard deviation of one sample: sqrt(power / sample_time)."""
        return math.sqrt(self.power / self.sample_time)


def samples_per_hold(sample_time: float, step: float, where: str = "noise") -> int:
    """How many exchange steps one noise sample is held; refuses a sample time that is not a whole multiple."""
    m = whole_multiple(sample_time, step)
    if m is None:
        raise NoiseSpecError(f"{where}: sample_time {sample_time:g} s must be a whole multiple (>= 1) of the "
                             f"exchange step {step:g} s (it is {sample_time / step:.6g} steps); noise is not "
                             "resampled")
    return m


def generate(spec: NoiseSpec, step: float, n_steps: int, stream: int) -> np.ndarray:
    """The noise applied over each exchange step, shape (n_steps, len(spec.targets)) (a transposed view: each
    channel's values are contiguous).

    ``stream`` distinguishes several noise specs of one run; channel ``j`` draws from its own generator
    spawned from ``SeedSequence([seed, stream])``: its samples are ``Generator.normal(0.0, sigma, n_samples)``
    of that generator, bit for bit, drawn straight into the output (:func:`.normals.fill_normal`: NumPy's
    ``loc + scale * z`` of the same draws ``z``), without a temporary per channel.
    """
    m = samples_per_hold(spec.sample_time, step)
    n_samples = -(-n_steps // m)
    children = np.random.SeedSequence([spec.seed, stream]).spawn(len(spec.targets))
    held = np.empty((len(spec.targets), n_samples))
    for j, child in enumerate(children):
        fill_normal(child, held[j], spec.sigma)
    if m == 1:
        return held.T
    return np.repeat(held, m, axis=1)[:, :n_steps].T  # memory follows the run, not the sample time
