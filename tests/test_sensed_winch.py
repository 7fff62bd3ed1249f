"""[sensing] on the robot as it is built (scenarios/sensed_winch_damped.toml: elastic cables on winches, docs/sensing.md
"Encoders on the winch drums"): the wiring (the winches' drum angles into the sensors' drum encoders, the plant's
tensions into the load cells, the load cells into the estimator's stretch), the parameters derived from the robot
file, a short sensed run against the truth, and the refusal of catenary cables. The 50-seed study is marked slow."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim import cli
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.system.robot_loop import STATE_SIGNALS, describe

ROOT = Path(__file__).resolve().parent.parent
SENSED_WINCH = ROOT / "scenarios" / "sensed_winch_damped.toml"


def _links_and_parameters(sc):  # noqa: ANN001, ANN202
    desc = describe(sc)
    return {(k.src, k.src_var, k.dst, k.dst_var) for k in desc.links}, {i.name: i.parameters for i in desc.instances}


def test_drum_encoder_wiring() -> None:
    sc = load_scenario(SENSED_WINCH)
    desc = describe(sc)
    assert desc.order[:5] == ["plant", "sensors", "estimator", "trajectory", "controller"]
    links, params = _links_and_parameters(sc)
    for v in STATE_SIGNALS:
        assert ("plant", v, "sensors", v) in links and ("estimator", v, "controller", v) in links
    for i in range(1, 5):
        assert (f"winch{i}", "drum_angle", "sensors", f"drum_angle[{i}]") in links
        assert ("plant", f"tension[{i}]", "sensors", f"tension[{i}]") in links
        assert ("controller", f"tension[{i}]", "estimator", f"stretch_tension[{i}]") in links
        assert ("controller", f"tension[{i}]", "estimator", f"tension[{i}]") in links
        assert params["sensors"][f"rest_length_start[{i}]"] == params[f"winch{i}"]["rest_length_start"]
        assert params["estimator"][f"stiffness[{i}]"] == sc.robot.drivetrain.stiffness[i - 1]
    assert params["sensors"]["length_source"] == 2.0
    assert params["sensors"]["drum_radius"] == params["winch1"]["drum_radius"]
    assert params["estimator"]["encoder_latency"] == 2.0  # the sensors' 1, and the drum angle a step old
    assert params["estimator"]["stretch_tension_sigma"] == params["estimator"].get("tension_sigma", 1.0) == 1.0
    assert params["estimator"]["encoder_quantum"] == pytest.approx(2 * np.pi * 0.05 / 16384, rel=1e-15)


def test_load_cell_model_input_and_overrides() -> None:
    sc = load_scenario(SENSED_WINCH)
    sc = dataclasses.replace(sc, sensing=dataclasses.replace(
        sc.sensing, model_input="load_cell", sensors={"encoder_latency": 3.0}, estimator={"sigma0_position": 1e-3}))
    links, params = _links_and_parameters(sc)
    for i in range(1, 5):
        assert ("sensors", f"load_cell[{i}]", "estimator", f"tension[{i}]") in links
        assert ("sensors", f"load_cell[{i}]", "estimator", f"stretch_tension[{i}]") in links
        assert ("controller", f"tension[{i}]", "estimator", f"tension[{i}]") not in links
    assert params["estimator"]["encoder_latency"] == 4.0
    assert params["estimator"]["stretch_tension_sigma"] == pytest.approx(math.hypot(0.25, 1.0), rel=1e-15)
    assert params["estimator"]["sigma0_position"] == 1e-3


def test_short_sensed_winch_run() -> None:
    """0.5 s of the sensed move through the winches: the encoders read the winches' rest lengths two rows earlier
    (their latency of one sample and the winch stepping after the sensors) within half a count, the load cells the
    plant's tensions within 5 N (offset and noise), and the estimate stays within 0.1 mm and 0.01 deg of the truth
    (the stretch, 0.5 mm on these cables, taken out)."""
    sc = dataclasses.replace(load_scenario(SENSED_WINCH), stop_time=0.5)
    res = simulate(sc)
    assert res.status == "completed", res.reason
    q = 2 * np.pi * 0.05 / 16384
    for i in range(1, 5):
        enc = np.asarray(res[f"sensors.encoder_length[{i}]"])
        rest = np.asarray(res[f"winch{i}.rest_length"])
        assert np.max(np.abs(enc[2:] - rest[:-2])) <= 0.5 * q * (1 + 1e-9)
        assert np.max(np.abs(np.asarray(res[f"sensors.load_cell[{i}]"])[1:]
                             - np.asarray(res[f"plant.tension[{i}]"])[:-1])) < 5.0
    for v in STATE_SIGNALS:
        np.testing.assert_array_equal(res[f"controller.{v}"][1:], res[f"estimator.{v}"][1:])
    pos = np.column_stack([res[f"estimator.{v}"] - res[f"plant.{v}"] for v in ("x", "y", "z")])
    ang = np.column_stack([res[f"estimator.{v}"] - res[f"plant.{v}"] for v in ("alpha", "beta", "gamma")])
    assert np.max(np.abs(pos)) < 1e-4 and np.degrees(np.max(np.abs(ang))) < 0.01
    assert np.all(res["estimator.healthy"] > 0.5)


def test_refused_for_catenary_cables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "catenary.toml"
    path.write_text(f'[robot]\nfile = "{ROOT / "robots" / "paper_catenary.toml"}"\n[sensing]\nenabled = true\n')
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "catenary" in err and "straight elastic cables with winches" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_sensed_winch_over_50_seeds() -> None:
    """50 seeds of sensed_winch_damped.toml (benchmarks.sensing_study; measured: README, "Sensing", 50 of 50 end
    well, 0.018 mm rms, NEES 6.40; 7.36 with the former model of the late readings): every run completes, at least
    45 end well, the position estimate within 0.1 mm rms, and the filter conservative, not optimistic: the NEES mean
    between 0.4 and 1 times its 12 degrees of freedom, all 12 errors within 3 sigma in more than 99 % of the rows."""
    from benchmarks.sensing_study import run_seeds

    r = run_seeds(SENSED_WINCH, range(50))
    assert r["failed"] == 0 and r["ends_well"] >= 45, r
    assert r["pos_err_rms_mm"] < 0.1
    assert 0.4 * 12.0 < r["nees_mean"] < 12.0, r["nees_mean"]
    assert r["within_3_sigma"] > 0.99
