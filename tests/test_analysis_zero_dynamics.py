"""Zero dynamics: the linearization's sway frequencies agree with simulated free sway within 2%."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_cosim.analysis.zero_dynamics import fft_peaks, free_sway, zero_crossing_frequency, zero_dynamics
from cdpr_cosim.model.equilibrium import EquilibriumError
from cdpr_cosim.model.geometry import preset


@pytest.mark.parametrize("point", [(1.0, 1.0, 1.0), (2.0, 2.0, 1.5)])
def test_predicted_sway_frequencies_match_the_simulated_free_sway(point) -> None:
    geom = preset()
    zd = zero_dynamics(geom, *point)
    assert zd.frequencies_hz[0] < zd.frequencies_hz[1]
    assert np.all(np.abs(zd.damping_ratios) < 1e-6)  # undamped (docs/model.md)
    for mode in (0, 1):
        fs = free_sway(geom, zd, mode, amplitude=math.radians(0.05), duration=4.0)
        assert fs.frequency_hz == pytest.approx(zd.frequencies_hz[mode], rel=0.02)
        assert fs.max_output_error < 1e-9  # the outputs stay at their set point: this is the zero dynamics
        assert 0.9 < fs.decay_ratio < 1.2


def test_off_the_diagonal_the_zero_dynamics_are_unstable() -> None:
    zd = zero_dynamics(preset(), 1.95, 1.75, 1.5)
    assert max(w.real for w in zd.eigenvalues) > 10.0
    with pytest.raises(EquilibriumError):
        zero_dynamics(preset(), 1.0, 1.1, 1.0)


def test_frequency_estimators_on_a_known_signal() -> None:
    t = np.arange(0.0, 10.0, 1e-3)
    s = np.sin(2 * np.pi * 1.3 * t + 0.4) + 0.3 * np.sin(2 * np.pi * 2.9 * t)
    assert zero_crossing_frequency(t, np.sin(2 * np.pi * 1.3 * t + 0.4)) == pytest.approx(1.3, rel=1e-4)
    np.testing.assert_allclose(sorted(fft_peaks(t, s, 2)), [1.3, 2.9], rtol=2e-3)
