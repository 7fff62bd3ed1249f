"""Trajectory kinds (via points, circle) and input shaping in the trajectory FMU, against the NumPy
reference; the default (paper) path unchanged; the new scenarios, shortened, complete within limits."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis.shaping import move_end_time, reference_function, residual_sway
from cdpr_cosim.model.closed_loop import simulate_sampled
from cdpr_cosim.model.references import (
    path_reference,
    quintic_reference,
    shaped_reference,
    shaper_impulses,
)
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, scenario_to_dict
from cdpr_cosim.scenario.validation import ScenarioError

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
DES = [f"trajectory.{n}" for n in ("x_des", "y_des", "z_des", "gamma_des")]
DES_V = [f"trajectory.{n}" for n in ("vx_des", "vy_des", "vz_des", "dgamma_des")]
DES_A = [f"trajectory.{n}" for n in ("ax_des", "ay_des", "az_des", "ddgamma_des")]
TENSIONS = [f"plant.tension[{i}]" for i in range(1, 5)]


def _run(sc):
    results = simulate(sc)
    return results


def _assert_reference_matches(results, sc, atol: float = 1e-12) -> None:
    f, _ = reference_function(sc)
    pos, vel, acc = f(results.time)
    np.testing.assert_allclose(results.stack(DES), pos, rtol=0, atol=atol)
    np.testing.assert_allclose(results.stack(DES_V), vel, rtol=0, atol=atol * 10)
    np.testing.assert_allclose(results.stack(DES_A), acc, rtol=0, atol=atol * 100)


def test_shaper_impulses() -> None:
    amp, delay = shaper_impulses([1.0], [0.0], [1])
    np.testing.assert_allclose(amp, [0.5, 0.5]) and np.testing.assert_allclose(delay, [0.0, 0.5])
    amp, delay = shaper_impulses([1.0, 2.0], [0.1, 0.0], [2, 1])
    assert amp.size == 6 and amp.sum() == pytest.approx(1.0) and np.all(amp > 0)
    assert np.all(np.diff(delay) > 0)
    amp, delay = shaper_impulses([])
    assert amp.tolist() == [1.0] and delay.tolist() == [0.0]


def test_via_path_passes_its_points_with_consistent_derivatives() -> None:
    start, end = (1.0, 1.0, 1.0, 0.0), (2.0, 2.0, 1.5, 0.0)
    via = [[1.5, 1.5, 1.4, 0.1, 4.0], [2.0, 2.0, 1.1, 0.0, 8.0]]
    t = np.arange(0.0, 13.0, 1e-3)
    pos, vel, acc = path_reference(t, start, end, 0.0, 12.0, path="via", via=via)
    for row in via:
        k = int(round(row[4] / 1e-3))
        np.testing.assert_allclose(pos[k], row[:4], atol=1e-12)
    np.testing.assert_allclose(pos[0], start) and np.testing.assert_allclose(pos[-1], end)
    np.testing.assert_allclose(np.gradient(pos, t, axis=0)[1:-1], vel[1:-1], atol=2e-6)
    np.testing.assert_allclose(np.gradient(vel, t, axis=0)[1:-1], acc[1:-1], atol=5e-4)  # jerk jumps at knots
    assert np.abs(np.diff(acc, axis=0)).max() < 1e-3  # C2: no jump in acceleration at the via points


def test_default_path_is_the_papers_quintic() -> None:
    sc = replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=11.0)
    res = _run(sc)
    pos, vel, acc = quintic_reference(res.time, sc.start, sc.end, sc.t_start, sc.duration)
    np.testing.assert_allclose(res.stack(DES), pos, rtol=0, atol=1e-14)  # the FMU's time accumulates steps
    np.testing.assert_allclose(res.stack(DES_V), vel, rtol=0, atol=1e-14)
    np.testing.assert_allclose(res.stack(DES_A), acc, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", ["multipoint", "circle", "near_boundary", "paper_fast_shaped"])
def test_new_scenarios_shortened_complete_within_limits(name: str) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    sc = replace(sc, stop_time=round(move_end_time(sc) + 0.5, 3))
    res = _run(sc)
    assert res.status == "completed", res.reason
    tensions = res.stack(TENSIONS)
    assert tensions.min() >= sc.tension_min and tensions.max() <= sc.tension_max
    assert res["controller.saturated"].max() == 0.0
    _assert_reference_matches(res, sc)
    err = np.linalg.norm(res.stack(["plant.x", "plant.y", "plant.z"]) - res.stack(DES[:3]), axis=1)
    assert err.max() < 1e-3


def test_shaped_cosimulation_agrees_with_the_numpy_loop() -> None:
    sc = replace(load_scenario(SCENARIOS / "paper_fast_shaped.toml"), stop_time=4.5)
    res = _run(sc)
    f, _ = reference_function(sc)
    ref = simulate_sampled(start=sc.start, end=sc.end, duration=sc.duration, stop_time=4.5, reference=f)
    pose = res.stack([f"plant.{v}" for v in ("x", "y", "z", "alpha", "beta", "gamma")])
    np.testing.assert_allclose(pose, ref.state[:, :6], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.stack([f"controller.tension[{i}]" for i in range(1, 5)]), ref.tension_cmd,
                               rtol=0, atol=1e-6)


def test_shaping_reduces_the_residual_sway_of_the_fast_move_5x() -> None:
    shaped = load_scenario(SCENARIOS / "paper_fast_shaped.toml")
    fast = load_scenario(SCENARIOS / "paper_fast.toml")
    t_from = move_end_time(shaped)
    assert move_end_time(fast) == pytest.approx(3.0) and t_from > 4.0
    stop = round(t_from + 1.0, 3)
    plain = residual_sway(_run(replace(fast, stop_time=stop)), t_from, 1.0)
    better = residual_sway(_run(replace(shaped, stop_time=stop)), t_from, 1.0)
    assert plain.status == better.status == "completed"
    assert better.window_deg * 5.0 < plain.window_deg
    assert 1.0 < better.tension_min and better.tension_max < 500.0


def test_shaped_reference_keeps_the_end_points() -> None:
    imp = shaper_impulses([1.23, 2.76], [0.0, 0.0], [2, 2])
    t = np.array([0.0, 20.0])
    pos, vel, acc = shaped_reference(t, (1, 1, 1, 0), (2, 2, 1.5, 0), 0.0, 3.0, imp)
    np.testing.assert_allclose(pos, [[1, 1, 1, 0], [2, 2, 1.5, 0]], atol=1e-15)
    assert np.abs(vel).max() == 0.0 and np.abs(acc).max() == 0.0


@pytest.mark.parametrize(("trajectory", "message"), [
    ({"path": "via"}, "needs a list of 1..8 via points"),
    ({"path": "via", "via": [[1.5, 1.5, 1.2, 0.0, 6.0], [1.6, 1.6, 1.2, 0.0, 5.0]]}, r"via\[1\]: time t = 5 s"),
    ({"via": [[1.5, 1.5, 1.2, 0.0, 6.0]]}, 'only used with path = "via"'),
    ({"path": "circle", "circle_center": [1.0, 1.0]}, "radius 0"),
    ({"path": "circle", "circle_center": [1.2, 1.2], "end": [2.0, 2.0, 1.0, 0.0]}, "the circle ends at"),
    ({"path": "circle", "circle_center": [0.5, 1.0]}, "outside the room"),
    ({"shaper_frequency": [1.0, 2.0, 3.0]}, "1 or 2 frequencies"),
    ({"shaper_frequency": [1.0], "shaper_damping": [1.0]}, r"shaper_damping\[0\]: must be < 1"),
    ({"shaper_frequency": [1.0], "shaper_type": "zvx"}, "'zvx' is not one of"),
    ({"path": "spline"}, "'spline' is not one of"),
])
def test_trajectory_keys_are_validated(trajectory: dict, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_scenario({"trajectory": trajectory}, "s.toml")


def test_new_keys_round_trip_and_auto_frequencies() -> None:
    for name in ("multipoint", "circle", "paper_shaped"):
        sc = load_scenario(SCENARIOS / f"{name}.toml")
        again = parse_scenario(scenario_to_dict(sc), "again")
        for key in ("path", "via", "circle_center", "circle_axis", "circle_turns", "shaper_frequency",
                    "shaper_damping", "shaper_type", "end"):
            assert getattr(again, key) == getattr(sc, key), key
    auto = load_scenario(SCENARIOS / "paper_shaped.toml")
    assert auto.shaper_frequency == pytest.approx((1.2303, 2.761), abs=2e-4)
    text = (SCENARIOS / "paper_fast_shaped.toml").read_text()
    assert tomllib.loads(text)["trajectory"]["shaper_frequency"] == pytest.approx(list(auto.shaper_frequency))
