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
    rate held over it: the trapezoid's own error dominates (the cables' fast modes; measured 1.7e-4 of the work's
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

    start = np.array([tau(states[k], l0[k], l0d[k]) for k in range(n)])
    end = np.array([tau(states[k + 1], l0[k] + l0d[k] * h, l0d[k]) for k in range(n)])
    expected = np.vstack([np.zeros(N), np.cumsum(0.5 * h * (start + end) * l0d, axis=0)])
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


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_residual_shrinks_at_the_couplings_first_order(algorithm: str) -> None:
    """winch_damped over 2 s at H = 2, 1, 0.5 ms: each bond's residual halves with H (zero-order hold: an
    O(H^2) error per step, O(H) over the run), and at 0.5 ms it is below 1e-3 of what passed (the two sides
    agree in the limit)."""
    runs = {h: _residuals(h, algorithm, 2.0) for h in (0.002, 0.001, 0.0005)}
    sums = {h: np.abs(r[:, 0]).sum() for h, r in runs.items()}
    for coarse, fine in ((0.002, 0.001), (0.001, 0.0005)):
        order = np.log2(sums[coarse] / sums[fine])
        print(f"{algorithm}: sum |residual| H = {coarse * 1e3:g} ms {sums[coarse]:.4g} J, {fine * 1e3:g} ms "
              f"{sums[fine]:.4g} J, order {order:.3f}")
        assert 0.8 < order < 1.3
    fine = runs[0.0005]
    assert np.all(np.abs(fine[:, 0]) < 1e-3 * np.abs(fine[:, 1]))
