"""The paper's closed loop as a co-simulation of the three FMUs: physics, agreement with the monolithic
NumPy loop, the coupling orders' semantics, noise injection, recording and replay."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.noise import NoiseSpecError
from cdpr_cosim.cosim.recorder import read_csv
from cdpr_cosim.model.closed_loop import simulate_sampled
from cdpr_cosim.model.control_law import control_law
from cdpr_cosim.runs.run import run_scenario, simulate
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.schema import NoiseEntry, Scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
POSE = ["x", "y", "z", "alpha", "beta", "gamma"]
RATES = ["vx", "vy", "vz", "dalpha", "dbeta", "dgamma"]
TENSIONS = [f"tension[{i}]" for i in range(1, 5)]
DES = ["x_des", "y_des", "z_des", "gamma_des"]
DES_RATES = ["vx_des", "vy_des", "vz_des", "dgamma_des"]
DES_ACC = ["ax_des", "ay_des", "az_des", "ddgamma_des"]
PAPER_NOISE = NoiseEntry(("plant.tension",), 0.001, 0.001, None)


def _run(sc: Scenario):
    results = simulate(sc)
    assert results.status == "completed", results.reason
    return results


@pytest.fixture(scope="module")
def nominal():
    return _run(load_scenario(SCENARIOS / "paper_nominal.toml"))


@pytest.fixture(scope="module")
def nominal_jacobi():
    return _run(replace(load_scenario(SCENARIOS / "paper_nominal.toml"), algorithm="jacobi"))


@pytest.fixture(scope="module")
def noisy():
    return _run(load_scenario(SCENARIOS / "paper_noise.toml"))


def test_nominal_run_meets_the_papers_claims(nominal) -> None:
    applied = nominal.stack([f"plant.{t}" for t in TENSIONS])
    assert applied.min() >= 1.0 and applied.max() <= 500.0
    assert np.all(np.abs(np.degrees(nominal.stack(["plant.alpha", "plant.beta"]))) <= 30.0)
    final = nominal.stack(["plant.x", "plant.y", "plant.z"])[-1]
    assert np.linalg.norm(final - [2.0, 2.0, 1.5]) < 1e-3
    assert nominal["controller.saturated"].max() == 0.0
    assert len(nominal.time) == 20001 and nominal.time[-1] == pytest.approx(20.0, abs=1e-12)


@pytest.mark.parametrize(("algorithm", "delay"), [("gauss-seidel", 0), ("jacobi", 1)])
def test_cosimulation_agrees_with_the_monolithic_numpy_loop(algorithm, delay, nominal, nominal_jacobi) -> None:
    cosim = nominal if delay == 0 else nominal_jacobi
    ref = simulate_sampled(stop_time=20.0, exchange_step=1e-3, delay_steps=delay)
    positions = cosim.stack([f"plant.{v}" for v in ("x", "y", "z")])
    assert np.abs(positions - ref.state[:, :3]).max() < 1e-6
    angles = cosim.stack([f"plant.{v}" for v in ("alpha", "beta", "gamma")])
    assert np.abs(angles - ref.state[:, 3:6]).max() < 1e-6
    applied = cosim.stack([f"plant.{t}" for t in TENSIONS])[:-1]
    assert np.abs(applied - ref.tension_applied).max() < 1e-6


def _law(results, row_state: int, row_ref: int) -> np.ndarray:
    geom = robot_loop.plant_geometry(Scenario())
    X = [results[f"plant.{v}"][row_state] for v in POSE]
    Xd = [results[f"plant.{v}"][row_state] for v in RATES]
    pos, vel, acc = ([results[f"trajectory.{v}"][row_ref] for v in names] for names in (DES, DES_RATES, DES_ACC))
    return control_law(geom, X, Xd, pos, vel, acc)[0]


def test_gauss_seidel_applies_the_command_of_the_same_step(nominal) -> None:
    for k in (0, 1, 2500, 9999, 15000):
        applied = nominal.stack([f"plant.{t}" for t in TENSIONS])[k]
        np.testing.assert_allclose(applied, _law(nominal, k, k), rtol=1e-9)
        # what the controller saw at row k is the plant's state at row k
        assert nominal["controller.x"][k] == nominal["plant.x"][k]


def test_jacobi_applies_the_command_computed_one_step_earlier(nominal_jacobi) -> None:
    res = nominal_jacobi
    for k in (1, 2, 2500, 9999, 15000):
        applied = res.stack([f"plant.{t}" for t in TENSIONS])[k]
        np.testing.assert_allclose(applied, _law(res, k - 1, k - 1), rtol=1e-9)
        if k >= 2500:  # mid-move the state changes enough per step for the two laws to differ
            assert np.abs(applied - _law(res, k, k)).max() > 1e-6
    delay = np.abs(res["plant.x"] - res["controller.x"]).max()
    assert delay == 0.0  # the inputs row k records are the outputs at t_k: the delay is in the feedthrough


def test_noise_has_the_simulink_semantics(noisy) -> None:
    noise = noisy.stack([f"noise.plant.{t}" for t in TENSIONS])
    assert noise.std(axis=0) == pytest.approx([1.0] * 4, rel=0.03)  # sigma = sqrt(0.001 / 0.001) = 1 N
    assert np.abs(noise.mean(axis=0)).max() < 0.03
    corr = np.corrcoef(noise.T)
    assert np.abs(corr - np.eye(4)).max() < 0.05  # independent streams per channel
    applied = noisy.stack([f"plant.{t}" for t in TENSIONS])
    commanded = noisy.stack([f"controller.{t}" for t in TENSIONS])
    np.testing.assert_allclose(applied - commanded, noise, atol=1e-9)


def test_noise_moves_the_platform_less_than_a_millimetre(noisy, nominal) -> None:
    diff = noisy.stack(["plant.x", "plant.y", "plant.z"]) - nominal.stack(["plant.x", "plant.y", "plant.z"])
    deviation = np.linalg.norm(diff, axis=1).max()
    assert 1e-7 < deviation < 1e-3  # visible, yet within 1 mm of the nominal run


def test_noise_is_held_over_its_sample_time_and_reproducible() -> None:
    sc = Scenario(stop_time=0.2, noise=[NoiseEntry(("plant.tension[2]",), 0.005, 0.005, 7)])
    first, second = _run(sc), _run(sc)
    np.testing.assert_array_equal(first.data, second.data)
    noise = first["noise.plant.tension[2]"][:-1]
    blocks = noise.reshape(-1, 5)
    assert np.all(blocks == blocks[:, :1])  # held for 5 exchange steps of 1 ms
    assert blocks[:, 0].std() == pytest.approx(1.0, rel=0.35)  # sigma = sqrt(0.005 / 0.005)
    other = _run(replace(sc, noise=[NoiseEntry(("plant.tension[2]",), 0.005, 0.005, 8)]))
    assert not np.array_equal(other["noise.plant.tension[2]"], noise.tolist() + [noise[-1]])


def test_noise_on_the_measurement_of_the_plant_outputs() -> None:
    sc = Scenario(stop_time=0.5, noise=[NoiseEntry(("controller.x", "controller.y"), 1e-9, 0.001, 3)])
    res = _run(sc)
    seen = res["controller.x"] - res["plant.x"]
    np.testing.assert_allclose(seen, res["noise.controller.x"], atol=1e-15)
    assert seen.std() == pytest.approx(np.sqrt(1e-9 / 1e-3), rel=0.2)


def test_a_noise_sample_time_that_does_not_fit_the_step_is_refused() -> None:
    with pytest.raises((ScenarioError, NoiseSpecError), match="whole multiple"):
        robot_loop.build(Scenario(stop_time=0.1, noise=[NoiseEntry(("plant.tension",), 0.001, 0.0015, None)]))


def test_results_files_and_bit_identical_replay(tmp_path: Path) -> None:
    sc = Scenario(name="short", stop_time=0.5, noise=[PAPER_NOISE], seed=5)
    outcome = run_scenario(sc, tmp_path / "run", plots=False)
    assert outcome.exit_code == 0
    csv = read_csv(tmp_path / "run" / "results.csv")
    assert csv.columns[:3] == outcome.results.columns[:3]
    np.testing.assert_array_equal(csv.data, outcome.results.data)  # repr-exact CSV
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["status"] == "completed" and record["seeds"]["noise"] == [5]
    assert set(record["fmus"]) == {"plant", "controller", "trajectory"}
    assert all(len(v["sha256"]) == 64 for v in record["fmus"].values())
    assert main(["replay", str(tmp_path / "run" / "run.json"), "--out", str(tmp_path / "again"), "--quiet"]) == 0
    again = read_csv(tmp_path / "again" / "results.csv")
    np.testing.assert_array_equal(again.data, csv.data)


def test_an_interrupted_run_keeps_what_it_recorded() -> None:
    cosim = robot_loop.build(Scenario(stop_time=2.0))
    try:
        cosim.initialize()
        calls = []
        res = cosim.run(progress=lambda k, n: calls.append(k), progress_every=100,
                        should_stop=lambda: len(calls) >= 3)
    finally:
        cosim.close()
    assert res.status == "interrupted"
    assert len(res.time) == 301 and res.failure_time == pytest.approx(0.3)
    assert res.time[-1] == pytest.approx(0.3)
    assert np.isfinite(res.data).all()


def test_radial_preset_shows_its_singularity_instead_of_hiding_it() -> None:
    res = _run(load_scenario(SCENARIOS / "radial_degenerate.toml"))
    assert res["controller.condition_number"].max() >= 1e12
    assert res["controller.singular"].max() == 1.0
    commanded = res.stack([f"controller.{t}" for t in TENSIONS])
    assert np.isfinite(commanded).all() and commanded.min() >= 1.0 and commanded.max() <= 500.0


def test_cli_refuses_a_bad_scenario_with_one_line_and_status_2(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\nstep = -1\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"cdpr-cosim: error: {bad}: run.step: must be > 0, got -1"
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml: cannot read" in capsys.readouterr().err


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_native_and_python_engines_are_bit_identical(algorithm) -> None:
    sc = Scenario(stop_time=1.0, algorithm=algorithm, noise=[NoiseEntry(("plant.tension",), 0.001, 0.002, 4)])
    native = _run(replace(sc, engine="native"))
    python = _run(replace(sc, engine="python"))
    assert native.info.engine == "native" and python.info.engine == "python"
    assert native.columns == python.columns
    np.testing.assert_array_equal(native.data, python.data)


def test_a_failing_component_stops_the_run_the_same_way_in_both_engines() -> None:
    """Force noise of sigma 316 N flips the platform over; the plant refuses the step at the Euler-angle
    singularity: the run ends 'failed' with the plant's own message, and keeps every row before it."""
    sc = Scenario(stop_time=5.0, noise=[NoiseEntry(("plant.tension",), 100.0, 0.001, None)])
    outcomes = {}
    for engine in ("native", "python"):
        res = simulate(replace(sc, engine=engine))
        outcomes[engine] = res
        assert res.status == "failed"
        assert res.reason.startswith("plant: fmi2DoStep returned fmi2Discard: fmi2DoStep: the step from t = ")
        assert 0 < res.failure_time < 5.0 and res.time[-1] == pytest.approx(res.failure_time)
        assert np.isfinite(res["plant.x"]).all()
    np.testing.assert_array_equal(outcomes["native"].data, outcomes["python"].data)


def test_log_messages_reach_the_component_that_wrote_them() -> None:
    cosim = robot_loop.build(Scenario(stop_time=0.2, noise=[NoiseEntry(("plant.tension[3]",), 400.0, 0.001, 2)]))
    try:
        cosim.initialize()
        cosim.run()
        plant_log = [r.message for r in cosim.components["plant"].log]
        controller_log = [r.message for r in cosim.components["controller"].log]
    finally:
        cosim.close()
    assert any("tension[3]" in m and "cannot push" in m for m in plant_log)
    assert not any("cannot push" in m for m in controller_log)


def test_recording_every_kth_step_keeps_exactly_those_rows(nominal) -> None:
    sparse = _run(replace(load_scenario(SCENARIOS / "paper_nominal.toml"), record_every=10))
    assert len(sparse.time) == 2001
    assert sparse.columns == nominal.columns
    np.testing.assert_array_equal(sparse.data, nominal.data[::10])
    np.testing.assert_allclose(sparse.time, nominal.time[::10], rtol=0, atol=1e-12)


def test_a_connection_override_replaces_the_default_wiring_of_that_input() -> None:
    # the controller is told the platform's x is wherever the reference is: x is then uncontrolled
    sc = Scenario(stop_time=0.5, connections=[("trajectory.x_des", "controller.x")])
    res = _run(sc)
    np.testing.assert_array_equal(res["controller.x"], res["trajectory.x_des"])
    np.testing.assert_array_equal(res["controller.y"], res["plant.y"])  # the other inputs keep their wiring
    with pytest.raises(ScenarioError, match="plant has no variable 'nope'"):
        robot_loop.build(Scenario(stop_time=0.5, connections=[("plant.nope", "controller.x")]))
    with pytest.raises(ScenarioError, match=r"controller.x is an input, not an output"):
        robot_loop.build(Scenario(stop_time=0.5, connections=[("controller.x", "plant.tension[1]")]))
