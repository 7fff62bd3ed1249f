"""Identification through the co-simulation master (the scenario's FMUs, impulses injected into connections),
the sweep's linearized-loop columns and boundaries, and their bad input."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis import exact, identify
from cdpr_cosim.analysis.experiment import ExperimentError, master_experiment
from cdpr_cosim.cli import main
from cdpr_cosim.cosim.plan import Injection
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.studies import load_study, run_sweep
from cdpr_cosim.studies.executors import SerialExecutor
from cdpr_cosim.studies.linear import LinearPredictions
from cdpr_cosim.studies.rows import COLUMNS, read_rows
from cdpr_cosim.system.robot_loop import build

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_nominal.toml"
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="module")
def paper():  # noqa: ANN201
    return load_scenario(PAPER)


def _sway(modes: list[dict]) -> list[dict]:
    return [m for m in modes if m.get("kind") == "sway"][:2]


# ------------------------------------------------------------------------------------------------ the master

def test_build_injects_into_a_connection_and_records_it(paper) -> None:
    sc = dataclasses.replace(paper, stop_time=0.01)
    values = np.zeros((11, 1))
    values[3, 0] = 2.5
    cosim = build(sc, [Injection("impulse", (("plant", "tension[2]"),), values)])
    try:
        cosim.initialize()
        res = cosim.run()
    finally:
        cosim.close()
    np.testing.assert_array_equal(res["impulse.plant.tension[2]"], values[:, 0])
    applied = res["plant.tension[2]"] - res["controller.tension[2]"]  # the connection's value minus its source
    assert applied[3] == 2.5 and np.count_nonzero(applied) == 1


@pytest.mark.parametrize("algorithm", exact.ALGORITHMS)
def test_identify_through_the_master_agrees_with_exact(paper, algorithm) -> None:
    H = 0.02
    ex = exact.analyze(paper, H, algorithm)
    idn = identify.analyze(paper, H, algorithm, data_time=1.5)  # the default experiment: the FMUs
    about = idn.experiment
    assert about["kind"] == "master" and about["runs"] == 5 and about["engine"] in ("native", "python")
    assert about["fixed_point_drift"] < 1e-9  # the FMUs' loop rests where the reference model's does
    assert idn.channels == ["plant.tension[1]", "plant.tension[2]"]
    assert idn.growth_per_second == pytest.approx(ex.growth_per_second, abs=2e-4)
    for a, b in zip(_sway(ex.modes), _sway(idn.modes), strict=True):
        assert b["frequency_hz"] == pytest.approx(a["frequency_hz"], rel=1e-4)
        assert b["growth_per_second"] == pytest.approx(a["growth_per_second"], abs=2e-4)
        assert b["shape"]["alpha"] == pytest.approx(a["shape"]["alpha"], abs=1e-3)


def test_a_measurement_channel_sees_the_same_modes(paper) -> None:
    """Impulses into the controller's measured tilt instead of a cable tension: the same loop, the same modes."""
    H = 0.02
    ex = exact.analyze(paper, H, "gauss-seidel", check=False)
    idn = identify.analyze(paper, H, "gauss-seidel", channels=("controller.alpha", "controller.beta"),
                           impulse=1e-8, data_time=1.5)
    assert idn.growth_per_second == pytest.approx(ex.growth_per_second, abs=2e-4)
    assert [m["frequency_hz"] for m in _sway(idn.modes)] == pytest.approx(
        [m["frequency_hz"] for m in _sway(ex.modes)], rel=1e-4)


def test_a_fast_growing_loop_is_identified_with_smaller_impulses(paper) -> None:
    """Jacobi at 50 ms grows x11 per second: the default impulse leaves the linear range early and is retried."""
    ex = exact.analyze(paper, 0.05, "jacobi", check=False)
    idn = identify.analyze(paper, 0.05, "jacobi")
    assert idn.amplitudes[0] < 1e-4 / 0.05  # retried smaller
    assert idn.growth_per_second == pytest.approx(ex.growth_per_second, rel=1e-4)


def test_master_experiment_refuses_unknown_channels_and_outputs(paper) -> None:
    emap, fp = exact.operating_point(paper, 0.05, "gauss-seidel")
    run = master_experiment(paper, 0.05, "gauss-seidel", emap.pos, fp.z, 0.2)
    assert run.channel("tension[1]") == "plant.tension[1]"  # a variable only one instance's inputs have
    with pytest.raises(ExperimentError, match="not a connected input"):
        run("plant.x0", 1.0)
    with pytest.raises(ExperimentError, match="not recorded outputs"):
        master_experiment(paper, 0.05, "gauss-seidel", emap.pos, fp.z, 0.2, outputs=["plant.nothing"])
    y = run("plant.tension[1]", 0.0)
    assert y.shape == (4, 12) and np.abs(y - y[0]).max() < 1e-12


@pytest.mark.parametrize("args, text", [
    (["--step", "0"], "must be > 0"),
    (["--at", "30"], "outside the run"),
    (["--at", "5"], "still moving"),
])
def test_cli_identify_bad_input(tmp_path, capsys, args, text) -> None:
    assert main(["stability", str(PAPER), "--method", "identify", "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and "\n" not in err
    assert not (tmp_path / "stability.json").exists()


def test_cli_identify_no_fixed_point(tmp_path, capsys) -> None:
    sc = tmp_path / "saturated.toml"
    sc.write_text(PAPER.read_text().replace("tension_max = 500.0", "tension_max = 300.0"))
    assert main(["stability", str(sc), "--method", "identify", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no fixed point" in err and "\n" not in err


def test_cli_identify_writes_the_experiment(paper, tmp_path, capsys) -> None:
    assert main(["stability", str(PAPER), "--method", "identify", "--step", "0.05", "--algorithm", "gauss-seidel",
                 "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "stability.json").read_text())
    assert data["experiment"] == "master" and "master experiment" in capsys.readouterr().out
    r = data["results"][0]
    assert r["identification"]["experiment"]["kind"] == "master"
    assert r["growth_per_second"] == pytest.approx(exact.predicted_growth(paper, 0.05, "gauss-seidel"), abs=2e-4)


# ------------------------------------------------------------------------------------------------ the sweep

def test_linear_predictions_are_computed_once_per_step_and_coupling(paper, monkeypatch) -> None:
    from cdpr_cosim.analysis.linearization import LoopDerivatives

    calls = []
    real = LoopDerivatives.jacobian

    def counting(self, step, algorithm):  # noqa: ANN001, ANN202
        calls.append((step, algorithm))
        return real(self, step, algorithm)

    monkeypatch.setattr(LoopDerivatives, "jacobian", counting)
    lin = LinearPredictions(paper)
    rows = [{"step": h, "algorithm": a, "seed": s} for h in (0.01, 0.05) for a in exact.ALGORITHMS for s in range(3)]
    lin.compute((r["step"], r["algorithm"]) for r in rows)
    assert all(lin.fill(r) for r in rows) and sorted(calls) == sorted({(r["step"], r["algorithm"]) for r in rows})
    for r in rows[::3]:  # the whole-map central differences of analysis.exact (whose stated error is an estimate)
        st = exact.analyze(paper, r["step"], r["algorithm"])
        assert r["predicted_growth_per_s"] == pytest.approx(st.growth_per_second,
                                                            abs=3.0 * st.growth_per_second_error + 1e-6)
        assert r["predicted_growth_note"] == ""
    assert not lin.fill({"step": 0.02, "algorithm": "jacobi"})  # not computed: left alone
    # the same numbers whatever step comes first (0.0025 s: 3 substeps of 0.83 ms, the derivatives are not
    # taken at it), and at such a step still those of the whole map
    first = LinearPredictions(paper)
    first.compute([(0.0025, "jacobi")])
    first.compute([(0.05, "jacobi")])
    assert first.get(0.05, "jacobi") == lin.get(0.05, "jacobi")
    st = exact.analyze(paper, 0.0025, "jacobi")
    assert first.get(0.0025, "jacobi")["growth_per_second"] == pytest.approx(
        st.growth_per_second, abs=3.0 * st.growth_per_second_error + 1e-6)


def test_composed_jacobian_follows_the_nonlinear_map(paper) -> None:
    """The loop's own growth, from +-1e-6 along the dominant mode through the exchange-step map for 20 s."""
    from cdpr_cosim.analysis.linearization import loop_derivatives

    H = 0.01
    emap, fp = exact.operating_point(paper, H, "gauss-seidel")
    D = loop_derivatives(emap, fp.z, paper.integrator_step)
    J = D.jacobian(H, "gauss-seidel")
    lam, V = np.linalg.eig(J)
    i = int(np.argmax(np.abs(lam)))
    w = np.linalg.inv(V)[i]
    v = np.real(V[:, i]) / np.abs(V[:, i]).max()
    zp, zm, t, c = fp.z + 1e-6 * v, fp.z - 1e-6 * v, [], []
    for k in range(1, 2001):
        zp, zm = emap(zp), emap(zm)
        if k % 100 == 0:
            t.append(k * H)
            c.append(math.log(abs(w @ (zp - zm))))
    measured = math.exp(np.polyfit(t, c, 1)[0])
    assert abs(lam[i]) ** (1 / H) == pytest.approx(measured, abs=1e-6)
    assert D.jacobian(H, "jacobi").shape == (16, 16)
    np.testing.assert_allclose(D.jacobian(H, "jacobi")[12:, :12], D.K)  # the delay state: the law's command


def test_linear_predictions_without_a_fixed_point(paper) -> None:
    lin = LinearPredictions(dataclasses.replace(paper, tension_max=300.0))
    row = {"step": 0.05, "algorithm": "gauss-seidel"}
    lin.compute([(0.05, "gauss-seidel")])
    assert lin.fill(row) and math.isnan(row["predicted_growth_per_s"])
    assert "no fixed point" in row["predicted_growth_note"]
    b = lin.boundary("gauss-seidel", [0.01, 0.05])
    assert not b["found"] and b["note"].startswith("no linearization: ")


def test_sweep_rows_carry_the_predicted_growth_and_both_boundaries(tmp_path) -> None:
    shutil.copy(DATA / "short_move.toml", tmp_path / "short_move.toml")
    (tmp_path / "study.toml").write_text("[study]\nscenario = 'short_move.toml'\nreference = 'finest'\n"
                                         "[steps]\nvalues = [0.01, 0.02]\nalgorithms = ['gauss-seidel', 'jacobi']\n"
                                         "[stability]\nboundary = true\n[plots]\nenabled = true\n")
    study = load_study(tmp_path / "study.toml")
    result = run_sweep(study, tmp_path / "out", SerialExecutor())
    rows = read_rows(tmp_path / "out" / "sweep.csv")
    header = (tmp_path / "out" / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header == list(COLUMNS) and {"predicted_growth_per_s", "predicted_growth_note"} <= set(header)
    for r in rows:
        st = exact.analyze(study.scenario, r["step"], r["algorithm"])
        assert r["predicted_growth_per_s"] == pytest.approx(st.growth_per_second,
                                                            abs=3.0 * st.growth_per_second_error + 1e-6)
        assert r["predicted_growth_note"] == ""
    assert [a["algorithm"] for a in result.asymptotic_boundaries] == ["gauss-seidel", "jacobi"]
    record = json.loads((tmp_path / "out" / "study.json").read_text())
    assert record["asymptotic_boundaries"][0]["algorithm"] == "gauss-seidel"
    pairs = {(r["step"], r["algorithm"]) for r in rows}  # each computed once, plus the boundaries' bisections
    assert record["linearization"]["evaluations"] == len(pairs) + sum(a["evaluations"]
                                                                      for a in result.asymptotic_boundaries)
    for a in result.asymptotic_boundaries:  # the hold at (1.2, 1.2, 1.1): what the linearization says, either way
        grid = dict((h, r) for h, r in a["spectral_radius"])
        if a["found"]:
            assert exact.analyze(study.scenario, a["largest_stable_step"], a["algorithm"],
                                 check=False).spectral_radius <= 1.0 < exact.analyze(
                study.scenario, a["smallest_unstable_step"], a["algorithm"], check=False).spectral_radius
        elif a["smallest_unstable_step"] is not None:
            assert "no step is asymptotically stable" in a["note"] and grid[0.01] > 1.0
        else:
            assert all(r <= 1.0 for r in grid.values()) and "every step" in a["note"]
    md = (tmp_path / "out" / "sweep.md").read_text()
    assert "asymptotic: largest stable step [ms]" in md and "predicted growth/s" in md
    assert (tmp_path / "out" / "growth_vs_step.png").is_file()


def test_sweep_reports_an_asymptotic_boundary_beside_the_finite_horizon_one(tmp_path, capsys) -> None:
    """near_boundary: its hold point is asymptotically stable below about 12.4 ms (Gauss-Seidel)."""
    shutil.copy(ROOT / "scenarios" / "near_boundary.toml", tmp_path / "near_boundary.toml")
    (tmp_path / "study.toml").write_text("[study]\nscenario = 'near_boundary.toml'\nreference = 'finest'\n"
                                         "[steps]\nvalues = [0.005, 0.02]\nalgorithms = ['gauss-seidel']\n"
                                         "[plots]\nenabled = false\n")
    assert main(["sweep", str(tmp_path / "study.toml"), "--out", str(tmp_path / "out"), "--workers", "0",
                 "--quiet"]) == 0
    assert "gauss-seidel: asymptotic boundary (linearized loop): spectral radius <= 1 up to" in capsys.readouterr().out
    record = json.loads((tmp_path / "out" / "study.json").read_text())
    a = record["asymptotic_boundaries"][0]
    assert a["found"] and 0.005 < a["largest_stable_step"] < a["smallest_unstable_step"] < 0.02
    assert a["smallest_unstable_step"] / a["largest_stable_step"] <= 1.0 + a["relative_tolerance"]
    sc = load_scenario(tmp_path / "near_boundary.toml")
    lin = LinearPredictions(sc)  # a fresh linearization: the bracket is real
    assert lin.get(a["largest_stable_step"], "gauss-seidel")["spectral_radius"] <= 1.0
    assert lin.get(a["smallest_unstable_step"], "gauss-seidel")["spectral_radius"] > 1.0
    # exact.analyze's whole-map differences put it within 0.1% (their own error)
    fd = exact.asymptotic_boundary(sc, "gauss-seidel", [0.005, 0.02], rel_tol=1e-3)
    assert fd["largest_stable_step"] == pytest.approx(a["largest_stable_step"], rel=2e-3)
    rows = {r["step"]: r for r in read_rows(tmp_path / "out" / "sweep.csv") if r["phase"] == "sweep"}
    assert rows[0.005]["predicted_growth_per_s"] < 1.0 < rows[0.02]["predicted_growth_per_s"]
    md = (tmp_path / "out" / "sweep.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| gauss-seidel |") and "on the linearization" in x)
    assert f"{a['largest_stable_step'] * 1e3:.6g}" in line


# ------------------------------------------------------------------------------------------------ workspace layer

def test_workspace_layer_is_the_equilibria_verdict_point_by_point(tmp_path) -> None:
    from cdpr_cosim.analysis.equilibria import equilibria
    from cdpr_cosim.analysis.workspace import unstable_distance, workspace, write_csv
    from cdpr_cosim.model.geometry import preset

    geom = preset("crossed")
    points = np.array([[2.0, 2.0, 1.5], [1.0, 1.0, 1.0], [0.8, 0.8, 0.8], [3.0, 1.5, 1.25], [2.5, 2.5, 1.25]])
    layer = unstable_distance(geom, points)
    for p, d in zip(points, layer, strict=True):
        ref = equilibria(geom, *p).distance_deg
        assert (math.isnan(d) and ref is None) or d == pytest.approx(ref, abs=1e-9), (p, d, ref)
    assert layer[0] == pytest.approx(0.6134, abs=1e-4)  # the paper's hold point: a saddle-centre 0.613 deg away
    assert layer[4] == 0.0  # the frame's centre: the level hold point's decoupling is singular, undefined
    ws = workspace(geom, z=1.5, spacing=0.5, margin=0.5, stability_spacing=1.0)
    assert ws.stability_stride == 2 and ws.stability_grid.sum() == ws.stability_grid[::2, ::2].size
    assert np.all(np.isnan(ws.unstable_distance_deg[~ws.stability_grid]))
    assert np.all(np.isnan(ws.unstable_distance_deg[ws.stability_grid & ~ws.feasible]))
    j, i = int(np.argmin(np.abs(ws.ys - 2.5))), int(np.argmin(np.abs(ws.xs - 2.5)))
    assert ws.stability_grid[j, i] and ws.feasible[j, i]
    assert ws.unstable_distance_deg[j, i] == pytest.approx(unstable_distance(geom, np.array([[2.5, 2.5, 1.5]]))[0])
    rows = (write_csv(ws, tmp_path / "ws.csv")).read_text().splitlines()
    assert rows[0].endswith(",unstable_distance_deg")
    assert sum(r.endswith(",") for r in rows[1:]) == (~ws.stability_grid).sum()  # not computed: empty


def test_cli_workspace_layer(tmp_path, capsys) -> None:
    assert main(["workspace", "--spacing", "0.5", "--stability-spacing", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "nearest unstable equilibrium" in out
    assert (tmp_path / "workspace_crossed_z1.25.png").is_file()
    assert main(["workspace", "--stability-spacing", "-1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--stability-spacing" in err and "\n" not in err


# ------------------------------------------------------------------------------------------------ sway-damping law

def test_the_sway_damping_law_is_analyzed_as_the_fmu_runs_it() -> None:
    """damped_nominal: the law held at the hold point is a fixed state feedback; exact and the FMUs agree."""
    sc = load_scenario(ROOT / "scenarios" / "damped_nominal.toml")
    ex = exact.analyze(sc, 0.002, "gauss-seidel")
    assert ex.growth_per_second < 0.5  # damped: every perturbation decays (the law's design: Re < -0.3 1/s)
    idn = identify.analyze(sc, 0.002, "gauss-seidel", data_time=1.5)
    assert idn.experiment["kind"] == "master" and idn.experiment["fixed_point_drift"] < 1e-9
    assert idn.growth_per_second == pytest.approx(ex.growth_per_second, abs=2e-4)
    paper = exact.analyze(load_scenario(PAPER), 0.002, "gauss-seidel", check=False)
    assert paper.growth_per_second > 1.0  # the same hold point under the paper's law
    b = LinearPredictions(sc).boundary("gauss-seidel", [0.005, 0.01])
    assert b["found"] and 0.005 < b["largest_stable_step"] < 0.01


def test_the_singular_centre_is_undefined_not_rounding_noise() -> None:
    """At the frame's centre (2.5, 2.5) the level hold point's decoupling matrix is singular (condition number
    ~1e27..1e31): the paper's law differentiates across the singularity there and its 'eigenvalues' were
    rounding noise (a saddle +-575 1/s on one machine, a centre on another). Every analysis says undefined."""
    from cdpr_cosim.analysis.closed_loop_modes import closed_loop_modes
    from cdpr_cosim.analysis.equilibria import equilibria, stability_type, zero_dynamics_eigenvalues
    from cdpr_cosim.model.control_law import SingularDecouplingError, require_regular_decoupling
    from cdpr_cosim.model.geometry import preset
    from cdpr_cosim.model.zero_dynamics import zero_dynamics

    geom = preset("crossed")
    for z in (1.5, 1.25, 0.5):
        res = equilibria(geom, 2.5, 2.5, z)
        hold = res.points[res.hold]
        assert hold.stability == "undefined" and not hold.stable and np.all(np.isnan(hold.eigenvalues))
        assert res.nearest_unstable == res.hold and res.distance_deg == 0.0
        with pytest.raises(SingularDecouplingError, match="singular at the pose"):
            zero_dynamics(geom, 2.5, 2.5, z)
        with pytest.raises(SingularDecouplingError):
            closed_loop_modes(geom, 2.5, 2.5, z, law="paper")
    # a regular point keeps its analysis, and its condition number is the zero dynamics' own
    zd = zero_dynamics(geom, 2.0, 2.0, 1.5)
    assert zd.condition_number == pytest.approx(905.0, rel=1e-3)
    assert zd.condition_number == require_regular_decoupling(geom, zd.equilibrium.pose)
    assert stability_type(zero_dynamics_eigenvalues(geom, np.array(zd.equilibrium.pose)))[0] == "centre"
    with pytest.raises(SingularDecouplingError, match="905"):
        require_regular_decoupling(geom, zd.equilibrium.pose, max_condition_number=900.0)
