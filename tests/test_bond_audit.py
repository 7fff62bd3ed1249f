"""The power bonds' energy audit (cdpr_cosim.analysis.bond_audit): each side's own bond work against a closed
form (the winch: tension held over each step times its rest length's change) and against a quadrature of the
NumPy reference's tensions (the elastic plant); a run's audit (run.json, summary.txt, energy_bonds.png,
``cdpr-cosim energy``); the residual shrinking with the exchange step at the coupling's first order, the sides
agreeing in the limit, Jacobi against Gauss-Seidel (slow)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import extracted_fmu

from cdpr_cosim.analysis.bond_audit import audit, work_column
from cdpr_cosim.cli import main
from cdpr_cosim.model import elastic as el
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.model.winch import WinchParams
from cdpr_cosim.runs.run import run_scenario, simulate
from cdpr_cosim.scenario.parse import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
N = 4
REST = tuple(f"rest_length[{i}]" for i in range(1, N + 1))
RATE = tuple(f"rest_length_rate[{i}]" for i in range(1, N + 1))
WORK = tuple(f"bond_work[{i}]" for i in range(1, N + 1))
STATE = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")


def test_work_columns_follow_the_bond_variables_index() -> None:
    assert work_column("plant", "tension[3]") == "plant.bond_work[3]"
    assert work_column("winch2", "rest_length_rate") == "winch2.bond_work"


def test_the_winchs_bond_work_is_the_held_tension_times_its_rest_lengths_change(
        tmp_path_factory: pytest.TempPathFactory, instances) -> None:  # noqa: ANN001
    """With T held over each step, int T r w dt over the step is T_k (l0_{k+1} - l0_k) exactly (the same RK4
    weights on the same stage speeds integrate theta and the bond work): a closed form to rounding. The drum
    reverses (paying out and reeling in), so the sum has both signs."""
    winch = extracted_fmu("cdpr_winch", tmp_path_factory)
    inst = instances(winch, name="winch").initialize()
    h, n = 1e-3, 2000
    t = h * np.arange(n)
    p = WinchParams()
    tension = 75.0 + 20.0 * np.sin(3.1 * t + 0.4)
    torque = p.drum_radius * tension / p.gear_ratio + 0.14 * np.sin(2 * np.pi * t)
    rows = [inst.get(("rest_length", "bond_work"))]
    for k in range(n):
        inst.set({"motor_torque": float(torque[k]), "tension": float(tension[k])})
        inst.step(float(t[k]), h)
        rows.append(inst.get(("rest_length", "bond_work")))
    l0, work = np.array(rows).T
    expected = np.concatenate([[0.0], np.cumsum(tension * np.diff(l0))])
    assert work[0] == 0.0 and np.ptp(np.diff(l0)) > 0 and np.min(np.diff(l0)) < 0 < np.max(np.diff(l0))
    assert np.abs(work - expected).max() < 1e-12 * np.abs(expected).max() * n


def test_the_plants_bond_work_integrates_its_own_tension_times_the_rate_received(
        tmp_path_factory: pytest.TempPathFactory, instances) -> None:  # noqa: ANN001
    """Rest lengths wound in and out by a few mm (rates of both signs): each step's bond work against the
    trapezoid of the NumPy reference's tensions (cdpr_cosim.model.elastic) at the step's two ends times the
    rate held over it, plus the strain energy each set's jump of the rest length gives up (the set value against
    the extrapolated one): the trapezoid's own error dominates (the cables' fast modes; measured 1.7e-4 of the work's
    range at h = 1 ms, 3.4e-5 at 0.2 ms): at 0.2 ms the totals agree to 1e-4 of the range; a wrong sign, rate,
    step length or stage tension would not (they are off by the order of the range)."""
    plant = extracted_fmu("cdpr_plant_elastic", tmp_path_factory)
    inst = instances(plant, name="plant").initialize()
    h, n = 2e-4, 5000
    tt = h * np.arange(n)[:, None]
    w = 2 * np.pi * np.array([0.7, 0.9, 1.1, 1.3])
    l0 = plant.start(REST) + 0.004 * np.sin(w * tt + np.arange(N))
    l0d = 0.004 * w * np.cos(w * tt + np.arange(N))
    rows = [inst.get(STATE + WORK)]
    for k in range(n):
        inst.set({**dict(zip(REST, l0[k], strict=True)), **dict(zip(RATE, l0d[k], strict=True))})
        inst.step(k * h, h)
        rows.append(inst.get(STATE + WORK))
    rows = np.array(rows)
    states, work = rows[:, :12], rows[:, 12:]
    cables = el.Cables(np.array([plant.start((f"stiffness[{i}]",))[0] for i in range(1, N + 1)]),
                       np.array([plant.start((f"damping[{i}]",))[0] for i in range(1, N + 1)]))
    geom = preset()

    def tau(s: np.ndarray, rest: np.ndarray, rate: np.ndarray) -> np.ndarray:
        L, Ld = el.cable_length_rates(geom, s[:6], s[6:])
        return el.tensions(cables, np.asarray(L)[None], np.asarray(Ld)[None], rest[None], rate[None])[0]

    def strain(s: np.ndarray, rest: np.ndarray) -> np.ndarray:
        L = np.asarray(el.cable_length_rates(geom, s[:6], s[6:])[0])
        return np.where(L > rest, cables.EA * (L - rest) ** 2 / (2.0 * rest), 0.0)

    start = np.array([tau(states[k], l0[k], l0d[k]) for k in range(n)])
    end = np.array([tau(states[k + 1], l0[k] + l0d[k] * h, l0d[k]) for k in range(n)])
    # each set moves the rest length from its extrapolation to the new value: the strain energy given up
    extrapolated = np.vstack([plant.start(REST), l0[:-1] + l0d[:-1] * h])
    jumps = np.array([strain(states[k], extrapolated[k]) - strain(states[k], l0[k]) for k in range(n)])
    assert np.abs(jumps).max() > 0.0
    expected = np.vstack([np.zeros(N), np.cumsum(0.5 * h * (start + end) * l0d + jumps, axis=0)])
    assert np.all(work[0] == 0.0) and np.all(np.ptp(work, axis=0) > 0.01)
    err = np.abs(work - expected).max() / np.ptp(work, axis=0).max()
    print(f"plant bond work against the trapezoid of the reference's tensions: {err:.3g} of its range")
    assert err < 1e-4


# --------------------------------------------------------------------------------------------- a run's audit

@pytest.fixture(scope="module")
def winch_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bonds") / "run"
    run_scenario(replace(load_scenario(SCENARIOS / "winch_damped.toml"), stop_time=1.0), out, plots=True,
                 report=False)
    return out


def test_a_runs_audit_in_its_files_and_the_energy_command(winch_run: Path, capsys: pytest.CaptureFixture) -> None:
    record = json.loads((winch_run / "run.json").read_text())
    audited = [b for b in record["bonds"] if b["force_work"] and b["velocity_work"]]
    assert [b["force_work"] for b in audited] == [f"plant.bond_work[{i}]" for i in range(1, 5)]
    assert [b["velocity_work"] for b in audited] == [f"winch{i}.bond_work" for i in range(1, 5)]
    assert len(record["bonds"]) == 8  # the drives' torque bonds are listed, not audited (no bond work)
    assert record["units"]["plant.bond_work[1]"] == "J" and record["units"]["winch1.bond_work"] == "J"
    assert (winch_run / "energy_bonds.png").stat().st_size > 0
    summary = (winch_run / "summary.txt").read_text()
    assert "bond energy residual (sum over bonds)" in summary and "bond energy residual / motor work" in summary
    assert main(["energy", str(winch_run), "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert len(b["bonds"]) == 4
    for bond in b["bonds"]:
        assert bond["residual_J"] == bond["velocity_side_J"] - bond["force_side_J"]
        # the sides agree to a small fraction of what passed (1.1 to 10 J in the first second)
        assert abs(bond["residual_J"]) < 1e-2 * abs(bond["force_side_J"])
    assert b["bond_residual_J"] == pytest.approx(sum(x["residual_J"] for x in b["bonds"]), rel=1e-12)
    assert record["summary"]["bond_residual_J"] == pytest.approx(b["bond_residual_J"], rel=1e-12)
    # the budget (its own terms from the recorded rows) closes to the bonds' residual: what the bonds do not
    # explain is the trapezoids' O(H^2), against the coupling's O(H) (measured 1.0e-5 against 21 mJ over 20 s)
    beyond = b["budget_residual_beyond_bonds_J"]
    print(f"budget residual {b['residual']:.4g} J, bonds' sum {b['bond_residual_J']:.4g} J, beyond {beyond:.3g} J")
    assert abs(beyond) < 0.05 * abs(b["bond_residual_J"])
    assert main(["energy", str(winch_run)]) == 0
    text = capsys.readouterr().out
    assert "sum of the residuals" in text and "plant.tension[4] -> winch4.tension" in text


def test_a_rigid_run_has_no_bonds_in_its_record(tmp_path: Path) -> None:
    out = tmp_path / "rigid"
    run_scenario(replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=0.05), out, plots=False)
    assert "bonds" not in json.loads((out / "run.json").read_text())
    assert "bond energy" not in (out / "summary.txt").read_text()


# --------------------------------------------------------------------------------------- the coupling's order

def _residuals(step: float, algorithm: str, stop: float) -> np.ndarray:
    sc = replace(load_scenario(SCENARIOS / "winch_damped.toml"), stop_time=stop, step=step, algorithm=algorithm)
    results = simulate(sc)
    assert results.status == "completed"
    return np.array([(a.residual, a.force_side) for a in audit(results, results.info.bonds)])


def _sum_abs(step: float, algorithm: str) -> float:
    return float(np.abs(_residuals(step, algorithm, STOP)[:, 0]).sum())


STOP = 2.0  # s: the start of winch_damped's move (0.4 s a run)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_residual_shrinks_at_the_couplings_first_order_and_vanishes_in_the_limit(algorithm: str) -> None:
    """winch_damped over 2 s at H = 0.5, 0.25, 0.125 ms: each bond's residual halves with H (each side holds the
    other's value over a step, and the plant's rest length jumps to the winch's at each exchange: an O(H^2)
    energy error per step, O(H) over the run; measured orders 1.05 .. 1.13). What the first-order term leaves,
    the Richardson extrapolation 2 R(H/2) - R(H) (the residual's limit H -> 0), is below 15 % of R(H/2) at the
    finer pair on every bond and itself halves with H (the pairs' ratio 0.35 .. 0.7; measured 7.4 .. 11.5 % and
    0.52 .. 0.53 with Gauss-Seidel): the two sides' integrals agree in the limit (the residual is the coupling's,
    not a quadrature's or a sign's). Not at 1 ms: Jacobi's loop is past its stability boundary there (0.979 ms,
    README)."""
    steps = (0.0005, 0.00025, 0.000125)
    runs = {h: _residuals(h, algorithm, STOP) for h in steps}
    sums = {h: float(np.abs(r[:, 0]).sum()) for h, r in runs.items()}
    richardson = []
    for coarse, fine in zip(steps[:-1], steps[1:], strict=True):
        order = np.log2(sums[coarse] / sums[fine])
        print(f"{algorithm}: sum |residual| H = {coarse * 1e3:g} ms {sums[coarse]:.4g} J, {fine * 1e3:g} ms "
              f"{sums[fine]:.4g} J, order {order:.3f}")
        assert 0.9 < order < 1.3
        r_coarse, r_fine = runs[coarse][:, 0], runs[fine][:, 0]
        richardson.append(np.abs(2.0 * r_fine - r_coarse) / np.abs(r_fine))
    print(f"{algorithm}: Richardson remainders {richardson[0]} then {richardson[1]} of R(H/2)")
    assert np.all(richardson[1] < 0.15)
    assert np.all((0.35 < richardson[1] / richardson[0]) & (richardson[1] / richardson[0] < 0.7))
    assert np.all(np.abs(runs[steps[-1]][:, 0]) < 1e-3 * np.abs(runs[steps[-1]][:, 1]))


def test_jacobi_past_its_stability_boundary_is_a_coupling_that_creates_energy() -> None:
    """At H = 1 ms Jacobi's drive-winch-cable loop is past its stability boundary (0.979 ms), Gauss-Seidel's not
    (2.24 ms): the growing oscillation's energy is what the coupling creates, positive and of the order of the
    work that passed, against Gauss-Seidel's millijoules; below the boundary (0.5 ms) the two residuals are of
    one size."""
    jacobi, gs = _residuals(0.001, "jacobi", STOP), _residuals(0.001, "gauss-seidel", STOP)
    print(f"H = 1 ms, 2 s: residual sum Jacobi {jacobi[:, 0].sum():.4g} J, Gauss-Seidel {gs[:, 0].sum():.4g} J")
    assert jacobi[:, 0].sum() > 10.0 and np.abs(gs[:, 0]).sum() < 0.1
    ratio = _sum_abs(0.0005, "jacobi") / _sum_abs(0.0005, "gauss-seidel")
    assert 0.5 < ratio < 2.0
