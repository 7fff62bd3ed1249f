"""Linearized stability of the co-simulated loop (analysis.exact, .identify, .equilibria, the CLI verbs)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis import exact, identify
from cdpr_cosim.analysis.equilibria import equilibria, stability_type, tilt_distance_deg
from cdpr_cosim.analysis.modes import describe_modes
from cdpr_cosim.analysis.zero_dynamics import zero_dynamics
from cdpr_cosim.cli import main
from cdpr_cosim.model.equilibrium import static_equilibrium
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.scenario.parse import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_nominal.toml"


@pytest.fixture(scope="module")
def paper():  # noqa: ANN201
    return load_scenario(PAPER)


def _hold(sc, step, algorithm):  # noqa: ANN001, ANN202
    return exact.operating_point(sc, step, algorithm)


# ------------------------------------------------------------------------------------------------ exact

@pytest.mark.parametrize("algorithm", exact.ALGORITHMS)
def test_exact_jacobian_matches_finite_differences_at_two_steps(paper, algorithm) -> None:
    emap, fp = _hold(paper, 0.01, algorithm)
    assert fp.residual <= exact.FIXED_POINT_TOL and fp.z.size == (12 if algorithm == "gauss-seidel" else 16)
    J, _ = exact.jacobian(emap, fp.z)
    v = np.random.default_rng(3).standard_normal(emap.dim) * np.where(np.arange(emap.dim) < 12, 1.0, 100.0)
    Jv = J @ v
    errors = []
    for h in (1e-5, 1e-6):  # directional central differences of the map itself, two steps
        d = (emap(fp.z + h * v) - emap(fp.z - h * v)) / (2.0 * h)
        errors.append(float(np.abs(Jv - d).max() / np.abs(Jv).max()))
    assert errors[1] < 1e-5  # agreement
    assert errors[1] < errors[0] / 5.0  # and second-order convergence of the check (100x expected)
    # the linearization predicts 50 exchange steps (0.5 s) of a small perturbation, odd part of +-dz
    dz = 1e-7 * v
    zp, zm, lin = fp.z + dz, fp.z - dz, dz.copy()
    for _ in range(50):
        zp, zm, lin = emap(zp), emap(zm), J @ lin
    assert np.abs((zp - zm) / 2.0 - lin).max() < 1e-4 * np.abs(lin).max()


def test_stated_error_bounds_a_change_of_the_difference_step(paper) -> None:
    a = exact.analyze(paper, 0.01, "gauss-seidel")
    b = exact.analyze(paper, 0.01, "gauss-seidel", delta=1.5 * exact.FD_STEP)
    assert abs(a.spectral_radius - b.spectral_radius) <= a.spectral_radius_error
    assert a.spectral_radius_error < 1e-6
    assert a.fixed.residual < 1e-12 and not a.fixed.saturated


def _double_integrator_prediction(H: float, kp: float = 100.0, kd: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of one decoupled output under sampled PD: zero-order hold (2) and one-step delay (3)."""
    Ad = np.array([[1.0, H], [0.0, 1.0]])
    Bd = np.array([[H * H / 2.0], [H]])
    K = np.array([[kp, kd]])
    jac = np.block([[Ad, Bd], [-K, np.zeros((1, 1))]])
    return np.linalg.eigvals(Ad - Bd @ K), np.linalg.eigvals(jac)


def test_jacobi_delay_state_changes_the_spectrum_as_predicted(paper) -> None:
    H = 1e-3
    gs = exact.analyze(paper, H, "gauss-seidel")
    ja = exact.analyze(paper, H, "jacobi")
    lam_gs = np.linalg.eigvals(gs.jacobian)
    lam_ja = np.linalg.eigvals(ja.jacobian)
    assert lam_gs.size == 12 and lam_ja.size == 16
    pred_gs, pred_ja = _double_integrator_prediction(H)
    # the linearizing law decouples the outputs: 4 copies of the double-integrator loop (to O(H) coupling)
    # beside the 4 sway eigenvalues; the delay state adds the fourth root near kd H, GS has nothing there
    rest_gs = lam_gs[np.argsort(-np.abs(lam_gs))][4:]
    rest_ja = lam_ja[np.argsort(-np.abs(lam_ja))][4:]
    for rest, pred in ((rest_gs, pred_gs), (rest_ja, pred_ja)):
        dist = np.abs(rest[:, None] - pred[None, :])
        assert dist.min(axis=1).max() < 1e-3
        assert np.all(np.bincount(dist.argmin(axis=1), minlength=pred.size) == 4)
    small = pred_ja[np.argmin(np.abs(pred_ja))]
    assert np.abs(lam_gs - small).min() > 0.5 and np.sum(np.abs(lam_ja - small) < 1e-3) == 4
    # the sampled hold acts as a delay of H/2, Jacobi's as 3H/2: the sway modes' rates scale by 3
    for mode in (0, 1):
        r_gs = math.log(gs.modes[mode]["growth_per_second"])
        r_ja = math.log(ja.modes[mode]["growth_per_second"])
        assert gs.modes[mode]["kind"] == ja.modes[mode]["kind"] == "sway"
        assert r_ja / r_gs == pytest.approx(3.0, rel=0.05)
    assert ja.spectral_radius > gs.spectral_radius > 1.0


def test_fixed_point_from_a_time_in_the_hold_is_the_hold_point(paper) -> None:
    short = dataclasses.replace(paper, duration=6.0, stop_time=8.0)  # the paper's move in 6 s
    hold = exact.analyze(short, 0.05, "gauss-seidel")
    late = exact.analyze(short, 0.05, "gauss-seidel", at=6.5)
    np.testing.assert_allclose(late.fixed.z, hold.fixed.z, atol=1e-12)
    assert 0.0 < late.fixed.guess_distance < 1e-2  # the state at 6.5 s: residual sway about it
    assert abs(late.spectral_radius - hold.spectral_radius) <= hold.spectral_radius_error + late.spectral_radius_error
    start = exact.analyze(paper, 0.05, "jacobi", at=0.0, check=False)
    assert start.fixed.z[:3] == pytest.approx(paper.start[:3]) and math.isnan(start.spectral_radius_error)
    assert exact.predicted_growth(short, 0.05, "gauss-seidel") == hold.growth_per_second


def test_asymptotic_boundary(paper) -> None:
    none = exact.asymptotic_boundary(paper, "gauss-seidel", [0.001, 0.01])
    assert not none["found"] and "no step is asymptotically stable" in none["note"]
    near = load_scenario(ROOT / "scenarios" / "near_boundary.toml")
    b = exact.asymptotic_boundary(near, "gauss-seidel", [0.005, 0.02], rel_tol=1e-2)
    assert b["found"] and 0.005 < b["largest_stable_step"] < b["smallest_unstable_step"] < 0.02
    assert b["smallest_unstable_step"] / b["largest_stable_step"] <= 1.01
    assert exact.analyze(near, b["largest_stable_step"], "gauss-seidel", check=False).spectral_radius <= 1.0
    assert exact.predicted_growth(near, b["smallest_unstable_step"], "gauss-seidel") > 1.0


# ------------------------------------------------------------------------------------------------ identify

def _synthetic(H: float):  # noqa: ANN202
    s = np.array([-0.1 + 2j * np.pi * 1.3, -0.05 + 2j * np.pi * 2.7, -3.0])
    A = np.zeros((5, 5))
    for k, w in enumerate(s[:2]):
        A[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[w.real, w.imag], [-w.imag, w.real]]
    A[4, 4] = s[2].real
    from scipy.linalg import expm

    rng = np.random.default_rng(1)
    return expm(A * H), rng.standard_normal((5, 2)), rng.standard_normal((4, 5)), s


def test_era_recovers_the_modes_of_a_synthetic_linear_system() -> None:
    H = 0.01
    Ad, B, C, s = _synthetic(H)
    n = 400
    Y = np.empty((n, 4, 2))
    x = B.copy()
    Y[0] = 0.0
    for k in range(1, n):
        Y[k] = C @ x
        x = Ad @ x
    res = identify.era(Y, skip=1, decimate=2, blocks=30)
    assert res.order == 5
    expected = np.exp(np.r_[s[:2], s[:2].conj(), s[2]] * H)
    np.testing.assert_allclose(np.sort_complex(res.eigenvalues), np.sort_complex(expected), rtol=1e-9)
    modes = describe_modes(res.eigenvalues, None, H)
    assert [round(m["frequency_hz"], 9) for m in modes] == [2.7, 1.3, 0.0]  # largest |lambda| first
    assert [m["growth_per_second"] for m in modes] == pytest.approx(np.exp([-0.05, -0.1, -3.0]), rel=1e-9)
    assert modes[1]["damping_ratio"] == pytest.approx(0.1 / abs(s[0]), rel=1e-9)


def test_identify_driver_with_an_offset_experiment() -> None:
    """The driver works on absolute recorded values (an operating point plus the response) and +-impulses."""
    H = 0.01
    Ad, B, C, s = _synthetic(H)
    y0 = np.array([2.0, -1.0, 0.5, 3.0])

    def experiment(channel: str, amplitude: float) -> np.ndarray:
        x = np.zeros(5)
        out = np.empty((300, 4))
        for k in range(300):
            out[k] = y0 + C @ x
            x = Ad @ x + (amplitude * B[:, int(channel)] if k == 0 else 0.0)
        return out

    ident = identify.identify_modes(experiment, ["0", "1"], 0.5, H, outputs=("a", "b", "c", "d"), skip_time=0.01)
    assert ident.nonlinearity < 1e-9
    assert ident.growth_per_second == pytest.approx(math.exp(-0.05), rel=1e-8)
    assert sorted(m["frequency_hz"] for m in ident.modes) == pytest.approx([0.0, 1.3, 2.7], abs=1e-8)


@pytest.mark.parametrize("step", [1e-3, 1e-2])
def test_identify_agrees_with_exact_on_the_reference_loop(paper, step) -> None:
    ex = exact.analyze(paper, step, "gauss-seidel")
    idn = identify.analyze(paper, step, "gauss-seidel", channels=("tension[1]",), skip_time=1.0, data_time=1.5,
                           experiment="reference")
    sway_ex = [m for m in ex.modes if m["kind"] == "sway"][:2]
    sway_id = [m for m in idn.modes if m["kind"] == "sway"][:2]
    for a, b in zip(sway_ex, sway_id, strict=True):
        assert b["frequency_hz"] == pytest.approx(a["frequency_hz"], rel=1e-4)
        assert b["growth_per_second"] == pytest.approx(a["growth_per_second"], abs=2e-4)
        assert b["shape"]["alpha"] == pytest.approx(a["shape"]["alpha"], abs=1e-3)
    assert idn.spectral_radius == pytest.approx(ex.spectral_radius, abs=1e-5 * step / 1e-3)


# ------------------------------------------------------------------------------------------------ equilibria

def test_stability_types() -> None:
    assert stability_type(np.array([7j, -7j, 17j, -17j])) == ("centre", True)
    assert stability_type(np.array([6.0, -6.0, 19j, -19j])) == ("saddle-centre", False)
    assert stability_type(np.array([4 + 14j, 4 - 14j, -4 + 14j, -4 - 14j])) == ("focus-focus", False)
    assert stability_type(np.array([-1.0, -2.0])) == ("stable node", True)
    assert stability_type(np.array([1 + 1j, 1 - 1j])) == ("unstable focus", False)


def test_equilibria_at_the_paper_end_point_include_the_hold_point() -> None:
    geom = preset()
    res = equilibria(geom, 2.0, 2.0, 1.5)
    known = static_equilibrium(geom, 2.0, 2.0, 1.5)
    hold = res.points[res.hold]
    assert (hold.alpha, hold.beta) == pytest.approx((known.pose[3], known.pose[4]), abs=1e-10)
    np.testing.assert_allclose(hold.tensions, known.tensions, rtol=1e-9)
    assert hold.feasible and hold.stable and hold.stability == "centre"
    zd = zero_dynamics(geom, 2.0, 2.0, 1.5)
    np.testing.assert_allclose(np.sort(np.abs(hold.eigenvalues.imag)), np.sort(np.abs(zd.eigenvalues.imag)), rtol=1e-6)
    assert all(q.residual < 1e-9 for q in res.points)
    for i, a in enumerate(res.points):  # deduplicated
        assert all(tilt_distance_deg(a, b) > 1e-3 for b in res.points[i + 1:])
    near = res.points[res.nearest_unstable]
    assert not near.stable and res.distance_deg == pytest.approx(tilt_distance_deg(hold, near))
    assert all(tilt_distance_deg(hold, q) >= res.distance_deg for q in res.points if not q.stable)
    assert sum(q.feasible for q in res.points) >= 2 and len(res.points) > 2


# ------------------------------------------------------------------------------------------------ CLI

def test_cli_stability_writes_json(paper, tmp_path, capsys) -> None:
    assert main(["stability", str(PAPER), "--step", "0.05", "0.1", "--algorithm", "jacobi",
                 "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "stability.json").read_text())
    assert [r["step"] for r in data["results"]] == [0.05, 0.1]
    r = data["results"][0]
    assert r["growth_per_second"] == pytest.approx(r["spectral_radius"] ** (1 / 0.05))
    assert r["growth_per_second"] == pytest.approx(exact.predicted_growth(paper, 0.05, "jacobi"), rel=1e-9)
    assert any(m["kind"] == "sway" and set(m["shape"]) == {"alpha", "beta"} for m in r["modes"])
    assert r["error"]["growth_per_second"] < 1e-2 and r["fixed_point"]["map_residual"] < 1e-12
    assert "jacobi" in capsys.readouterr().out
    assert main(["equilibria", "2", "2", "1.5", "--out", str(tmp_path)]) == 0
    eq = json.loads((tmp_path / "equilibria.json").read_text())
    assert eq["tilt_distance_deg"] > 0 and eq["equilibria"][eq["hold"]]["stability"] == "centre"


@pytest.mark.parametrize("args, text", [
    (["--step", "0"], "must be > 0"),
    (["--step", "-0.001"], "must be > 0"),
    (["--at", "30"], "outside the run"),
    (["--at", "5"], "still moving"),
    (["--at", "soon"], "expected 'hold' or a time"),
])
def test_cli_stability_bad_input(tmp_path, capsys, args, text) -> None:
    assert main(["stability", str(PAPER), "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and "\n" not in err
    assert not (tmp_path / "stability.json").exists()


def test_cli_no_fixed_point(tmp_path, capsys) -> None:
    """A tension limit below what the hold point needs: the command saturates and the loop cannot rest."""
    sc = tmp_path / "saturated.toml"
    sc.write_text(PAPER.read_text().replace("tension_max = 500.0", "tension_max = 300.0"))
    assert main(["stability", str(sc), "--algorithm", "jacobi", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no fixed point" in err and "saturates" in err and "\n" not in err
    assert main(["equilibria", "2", "nan", "1.5"]) == 2
