"""Modes of a discrete-time linear map (the co-simulation's exchange step), as continuous equivalents.

Shared by :mod:`cdpr_cosim.analysis.exact` (eigenvalues of the exchange-step Jacobian) and
:mod:`cdpr_cosim.analysis.identify` (eigenvalues identified from impulse responses).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["DELAY_SHARE", "STATE_NAMES", "SWAY_RATIO", "describe_modes"]

#: names of the plant state components (the plant FMU's outputs), in state order
STATE_NAMES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
_OUT = (0, 1, 2, 5)  # x, y, z, gamma in the state
SWAY_RATIO = 0.05  # [m/rad] a sway mode moves the outputs x, y, z, gamma by at most this per unit tilt
DELAY_SHARE = 0.9  # a Jacobi mode is a delay mode when the held command makes this share of its next state


def growth_per_second(modulus: float, step: float) -> float:
    """|lambda|**(1/H) [1/s], the growth per second of a mode of modulus |lambda| per step H [s]; inf where
    that overflows (a tiny step with a radius above 1)."""
    try:
        return float(modulus) ** (1.0 / step)
    except OverflowError:
        return math.inf


def describe_modes(eigenvalues: np.ndarray, vectors: np.ndarray | None, step: float,
                   delay_share: np.ndarray | None = None) -> list[dict]:
    """The modes of a discrete map with exchange step H = ``step`` [s], largest |lambda| first.

    ``eigenvalues`` (n,) complex; ``vectors`` (12, n) the eigenvectors' plant-state components in
    :data:`STATE_NAMES` order, or None; ``delay_share`` (n,) for Jacobi, |Phi_u u| / |Phi_s s| of each
    eigenvector (how much of the next state comes from the held command), or None. A complex pair is one
    mode (the member with Im >= 0). Each mode: ``eigenvalue`` [re, im], ``modulus`` |lambda|,
    ``frequency_hz`` |Im s| / 2 pi, ``growth_per_second`` exp(Re s) = |lambda|**(1/H), ``damping_ratio``
    -Re s / |s| (None where undefined), with s = log(lambda) / H; ``output_per_tilt`` max |x, y, z, gamma|
    over max |alpha, beta| of the eigenvector [m/rad]; ``kind``: ``sway`` (output_per_tilt <= SWAY_RATIO:
    the outputs nearly still, the zero dynamics), ``delay`` (Jacobi, delay_share > DELAY_SHARE: the mode of
    the held command) or ``output`` (naming the largest of x, y, z, gamma in ``output``); for sway modes
    ``shape`` {alpha, beta}, real, unit norm. Where modes mix (large H) the kind is only a label.
    """
    lam = np.asarray(eigenvalues, dtype=complex)
    order = np.lexsort((-lam.imag, -np.abs(lam)))
    modes: list[dict] = []
    for i in order.tolist():
        w = lam[i]
        if w.imag < 0 and np.any(np.abs(lam - w.conjugate()) <= 1e-12 * max(1.0, abs(w))):
            continue  # the conjugate partner is listed
        mod = abs(w)
        m: dict = {"eigenvalue": [float(w.real), float(w.imag)], "modulus": float(mod),
                   "growth_per_second": growth_per_second(mod, step)}
        if mod > 0.0:
            s = np.log(w) / step
            m["frequency_hz"] = float(abs(s.imag) / (2.0 * math.pi))
            m["damping_ratio"] = float(-s.real / abs(s)) if abs(s) > 0.0 else None
        else:
            m["frequency_hz"] = m["damping_ratio"] = None
        if vectors is not None:
            m.update(_kind(vectors[:12, i], None if delay_share is None else float(delay_share[i])))
        modes.append(m)
    return modes


def _kind(v: np.ndarray, delay_share: float | None) -> dict:
    out = float(np.abs(v[list(_OUT)]).max())
    tilt = float(np.abs(v[3:5]).max())
    info: dict = {"output_per_tilt": out / tilt if tilt > 0.0 else None}
    if delay_share is not None:
        info["delay_share"] = delay_share
    if tilt > 0.0 and out <= SWAY_RATIO * tilt:
        ab = v[3:5] / v[3 + int(np.argmax(np.abs(v[3:5])))]
        shape = ab.real / np.linalg.norm(ab.real)
        info.update(kind="sway", shape={"alpha": float(shape[0]), "beta": float(shape[1])})
    elif delay_share is not None and delay_share > DELAY_SHARE:
        info["kind"] = "delay"
    else:
        info.update(kind="output", output=STATE_NAMES[int(max(_OUT, key=lambda j: abs(v[j])))])
    return info
