"""libcosim's ECCO (libcosimpy) on the quarter-car beside ours (benchmarks/ecco_libcosim.py): why it sat at its
smallest step, and that with its own tests' controller values it adapts along our ECCO's error-against-steps
curve. Skipped where libcosimpy is absent."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libcosimpy")

from benchmarks.ecco_libcosim import LIBCOSIM_CONTROLLER, OURS, libcosim_run, step_range  # noqa: E402
from cdpr_cosim.analysis.quarter_car import load_case, run_case  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BOUNDS = {"min_step_size": 1e-4, "max_step_size": 0.05}


@pytest.fixture(scope="module")
def case():  # the quarter-car as the file gives it (5 s: the transient and the quiet tail that ECCO gains on)
    return load_case(ROOT / "scenarios" / "quarter_car.toml")


def test_libcosimpy_defaults_only_shrink_the_step(case) -> None:
    """libcosimpy 0.0.6's EccoParams defaults (max_change_rate 0.2 < 1): after libcosim's first adjustments every
    step is the minimum, at any tolerance (over 0.5 s)."""
    from libcosimpy.CosimAlgorithm import EccoParams

    case = dataclasses.replace(case, stop_time=0.5)
    assert EccoParams().max_change_rate < 1.0  # the cause; if libcosimpy changes its default this test says so
    for tol in (1e-4, 1e-1):
        r = libcosim_run(case, 1e-3, {"abs_tolerance": tol, "rel_tolerance": tol, **BOUNDS})
        assert r["min_h"] == pytest.approx(1e-4, rel=1e-9)
        assert r["steps"] >= round(case.stop_time / 1e-4) - 20  # all but the first few at 0.1 ms


@pytest.mark.slow  # 5 s of the case three times: ~5 s alone, ~25 s on the shared machine
def test_libcosim_ecco_with_its_test_values_adapts_like_ours(case) -> None:
    """With libcosim's own tests' controller (safety 0.99, change rates 0.2 .. 1.5), its ECCO and ours (same bond,
    bounds, tolerances; both Jacobi) take steps far above the minimum, fewer than the fixed 1 ms step, and are
    more accurate than it against the closed form; at equal steps their errors are of one size."""
    fixed = run_case(dataclasses.replace(case, step=1e-3, algorithm="jacobi", step_control=None))
    params = {"abs_tolerance": 1e-4, "rel_tolerance": 1e-4, **BOUNDS, **LIBCOSIM_CONTROLLER}
    theirs = libcosim_run(case, 1e-3, params)
    control = {"method": "ecco", **{OURS[k]: v for k, v in params.items()}}
    ours = run_case(dataclasses.replace(case, step=1e-3, algorithm="jacobi", step_control=control))
    ours.update(step_range(ours["time"]))
    for r in (theirs, ours):
        assert r["max_h"] > 10 * BOUNDS["min_step_size"]
        assert r["steps"] < fixed["steps"]
        assert r["error_m"] < fixed["error_m"]
    # error per step count: within a factor 2 of each other (error ~ 1 / steps for this first-order coupling)
    ratio = (theirs["error_m"] * theirs["steps"]) / (ours["error_m"] * ours["steps"])
    assert 0.5 < ratio < 2.0, ratio
    assert np.isfinite(theirs["bond_residual_J"]) and np.isfinite(ours["bond_residual_J"])


@pytest.mark.slow  # the robot as it is built, 0.5 s in both tools: ~10 s
def test_winch_system_in_libcosim_agrees_with_our_jacobi() -> None:
    """winch_paper (elastic plant, 4 winches, 4 drives, controller, trajectory) built in libcosim from our own
    description and connections: its fixed step is our Jacobi to rounding, on every row, and both see the
    same energy residual on the four cable bonds."""
    from benchmarks.ecco_libcosim_winch import fixed_agreement, system_of
    from cdpr_cosim.scenario.parse import load_scenario

    sc = dataclasses.replace(load_scenario(ROOT / "scenarios" / "winch_paper.toml"), stop_time=0.5, step=5e-4,
                             step_control=None)
    instances, connections, bonds = system_of(sc)
    assert len(instances) == 11 and len(bonds) == 4
    assert {b.force.src for b in bonds} == {"plant"}
    r = fixed_agreement(sc)
    assert r["rows"] == 1001
    moved = float(np.abs(r["ours"]["position"] - r["ours"]["position"][0]).max())
    assert moved > 1e-3  # the platform moves (the comparison is not of two resting robots)
    assert r["max_abs_diff_m"] < 1e-8  # rounding (libcosim counts time in ns): 6.5e-11 m measured
    assert r["libcosim"]["residual_J"] == pytest.approx(r["ours"]["residual_J"], rel=1e-6, abs=1e-9)
