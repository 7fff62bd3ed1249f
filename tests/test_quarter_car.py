"""The quarter-car FMUs against their closed forms, the bond's energy balance, and the energy correction.

- each FMU alone, its input held, against the exact solution of its own linear ODE with the bond work as an
  added state (expm of the affine system);
- the co-simulated pair against the monolithic closed form: first order in the exchange step;
- the energy balance: the total stored and dissipated energy changes by exactly the bond's residual;
- ``correction = "energy"``: the residual much smaller than without, at the same step, both couplings;
- refusals: a wiring without a bond, the native engine, a bad case file (one line, exit 2).
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from cdpr_cosim.analysis.quarter_car import QuarterCar, closed_form, run_case, system_matrix
from cdpr_cosim.cli import main
from cdpr_cosim.cosim.loading import open_component
from cdpr_cosim.fmu.build import fmu_path

ROOT = Path(__file__).resolve().parent.parent


def _alone(name: str, parameters: dict[str, float], inputs: dict[str, float], outputs: list[str], h: float,
           n: int, fmi: str = "2.0") -> np.ndarray:
    """One FMU stepped n times by h with its inputs held: its outputs (n + 1, len(outputs))."""
    c = open_component(name, Path(fmu_path(f"cdpr_{name}", fmi_version=fmi)))
    try:
        c.set_parameters(parameters)
        c.initialize(0.0, None)
        c.io_block(list(inputs), "Real", np.array(list(inputs.values()))).set()
        out = np.zeros(len(outputs))
        get = c.io_block(outputs, "Real", out)
        rows = []
        for k in range(n + 1):
            get.get()
            rows.append(out.copy())
            if k < n:
                assert c.do_step(k * h, h) == 0
        return np.array(rows)
    finally:
        c.close()


def _exact(a: np.ndarray, x0: np.ndarray, times: np.ndarray) -> np.ndarray:
    return np.array([scipy.linalg.expm(a * t) @ x0 for t in times])


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_chassis_alone_equals_its_closed_form(fmi: str) -> None:
    """x_c, v_c, the suspension's end xw (integrating the held vw) and the bond work int F vw dt."""
    m, k, d, vw = 400.0, 2e4, 1e3, 0.3
    h, n = 0.01, 100
    rows = _alone("quarter_chassis", {"chassis_mass": m, "suspension_stiffness": k, "suspension_damping": d,
                                      "chassis_position_start": 0.1, "wheel_position_start": 0.02},
                  {"wheel_velocity": vw}, ["chassis_position", "chassis_velocity", "wheel_position_seen",
                                           "bond_work", "suspension_force"], h, n, fmi)
    # z = (x, v, xw, W, 1): F = k (x - xw) + d (v - vw), W' = F vw
    a = np.zeros((5, 5))
    a[0, 1] = 1.0
    a[1] = [-k / m, -d / m, k / m, 0.0, d * vw / m]
    a[2, 4] = vw
    a[3] = [k * vw, d * vw, -k * vw, 0.0, -d * vw * vw]
    z = _exact(a, np.array([0.1, 0.0, 0.02, 0.0, 1.0]), h * np.arange(n + 1))
    np.testing.assert_allclose(rows[:, :4], z[:, :4], rtol=0, atol=1e-10)
    force = k * (z[:, 0] - z[:, 2]) + d * (z[:, 1] - vw)
    np.testing.assert_allclose(rows[:, 4], force, rtol=0, atol=1e-6)


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_wheel_alone_equals_its_closed_form(fmi: str) -> None:
    m, k, d, f = 40.0, 2e5, 50.0, 120.0
    h, n = 0.002, 200
    rows = _alone("quarter_wheel", {"wheel_mass": m, "tire_stiffness": k, "tire_damping": d,
                                    "wheel_velocity_start": -0.2, "integrator_step": 2.5e-5},
                  {"suspension_force": f}, ["wheel_position", "wheel_velocity", "bond_work", "dissipated"], h, n, fmi)
    # z = (x, v, W, 1): W' = F v; the dissipation int d v^2 is checked by the balance below
    a = np.array([[0.0, 1.0, 0.0, 0.0], [-k / m, -d / m, 0.0, f / m], [0.0, f, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    z = _exact(a, np.array([0.0, -0.2, 0.0, 1.0]), h * np.arange(n + 1))
    np.testing.assert_allclose(rows[:, :3], z[:, :3], rtol=0, atol=1e-10)
    stored = 0.5 * m * rows[:, 1] ** 2 + 0.5 * k * rows[:, 0] ** 2
    # the wheel's own balance: stored - stored(0) = W - dissipated (to RK4's order)
    np.testing.assert_allclose(stored - stored[0], rows[:, 2] - rows[:, 3], rtol=0, atol=1e-8)


def test_closed_form_is_the_linear_system() -> None:
    """The matrix exponential against a fine RK4 of the same A (independent integration)."""
    p = QuarterCar().parameters()
    a = system_matrix(p)
    x = closed_form(np.array([0.0]), p)[0]
    dt = 1e-5
    for _ in range(20000):
        k1 = a @ x
        k2 = a @ (x + 0.5 * dt * k1)
        k3 = a @ (x + 0.5 * dt * k2)
        k4 = a @ (x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(x, closed_form(np.array([0.2]), p)[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_pair_converges_to_the_closed_form_at_first_order(algorithm: str) -> None:
    errors = [run_case(QuarterCar(stop_time=1.0, step=h, algorithm=algorithm))["error_m"] for h in (4e-4, 2e-4)]
    assert errors[1] < 2e-4  # 0.2 mm of a 0.1 m release at H = 0.2 ms
    assert 1.8 < errors[0] / errors[1] < 2.2  # held inputs: order 1


def test_energy_balance_is_the_bond_residual() -> None:
    """E(T) + dissipated - E(0) is what the coupling created: the bond's residual (both sides close their own
    balance to RK4's order), and it is not small at H = 2 ms Jacobi."""
    r = run_case(QuarterCar(stop_time=2.0, step=2e-3, algorithm="jacobi"))
    assert abs(r["bond_residual_J"]) > 1e-3 * r["energy_J"]
    assert abs(r["energy_drift_J"] - r["bond_residual_J"]) < 1e-7 * r["energy_J"]


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_energy_correction_shrinks_the_residual(algorithm: str) -> None:
    case = QuarterCar(stop_time=2.0, step=1e-3, algorithm=algorithm)
    plain = run_case(case)
    corrected = run_case(dataclasses.replace(case, correction="energy"))
    assert corrected["engine"] == "python" and corrected["status"] == "completed"
    assert abs(corrected["bond_residual_J"]) < 0.2 * abs(plain["bond_residual_J"])
    assert corrected["max_bond_residual_J"] < plain["max_bond_residual_J"]
    # energy still balances: the correction changes what crosses the bond, not the sides' own books
    assert abs(corrected["energy_drift_J"] - corrected["bond_residual_J"]) < 1e-7 * corrected["energy_J"]
    # the motion stays the oscillator's; not more accurate (docs/quarter_car.md: 1.4x .. 4x the error at 1 ms)
    assert corrected["error_m"] < 5 * plain["error_m"]


def test_energy_correction_on_the_winches_shrinks_the_residual(tmp_path: Path) -> None:
    """winch_damped, 2 s: the four cable bonds' residuals (sum of magnitudes) 20 times smaller with the
    correction (measured 2.45 -> 0.0121 mJ; over the first 0.5 s only 3.9 times: the correction feeds a step's
    residual, rest-length jumps included, into the next step and catches up over the move)."""
    from cdpr_cosim.scenario.parse import parse_scenario
    from cdpr_cosim.system.robot_loop import build

    path = ROOT / "scenarios" / "winch_damped.toml"
    out = {}
    for correction in ("none", "energy"):
        data = tomllib.loads(path.read_text())
        data["run"].update(stop_time=2.0, correction=correction)
        sc = parse_scenario(data, str(path), path.parent)
        cosim = build(sc)
        try:
            cosim.initialize()
            res = cosim.run()
        finally:
            cosim.close()
        assert res.status == "completed"
        from cdpr_cosim.analysis.bond_audit import audit, bond_records

        res.info.bonds = bond_records(cosim.wiring_bonds, res.columns)
        out[correction] = sum(abs(a.residual) for a in audit(res, res.info.bonds))
    assert out["energy"] < 0.05 * out["none"]


def _scenario_with(tmp_path: Path, name: str, extra: str) -> Path:
    text = (ROOT / "scenarios" / name).read_text().replace("[run]\n", f"[run]\n{extra}\n", 1)
    text = text.replace('file = "../robots/', f'file = "{ROOT}/robots/')
    path = tmp_path / name
    path.write_text(text)
    return path


def test_refusals(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # no power bond in the rigid paper loop
    bad = _scenario_with(tmp_path, "paper_nominal.toml", 'correction = "energy"')
    assert main(["run", str(bad), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no power bond" in err
    # the native engine cannot run it
    bad = _scenario_with(tmp_path, "winch_damped.toml", 'correction = "energy"\nengine = "native"')
    assert main(["run", str(bad), "--out", str(tmp_path / "o2"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "run.correction" in err and "Python engine" in err
    # an unknown correction
    bad = _scenario_with(tmp_path, "winch_damped.toml", 'correction = "nepce"')
    assert main(["run", str(bad), "--out", str(tmp_path / "o3"), "--quiet", "--no-plots"]) == 2
    assert "run.correction" in capsys.readouterr().err
    # a bad case file
    case = tmp_path / "qc.toml"
    case.write_text("[run]\nstep = -1\n")
    assert main(["quarter-car", str(case)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "run.step" in err
    case.write_text("[wheel]\nwheel_mas = 3\n")
    assert main(["quarter-car", str(case)]) == 2
    assert "wheel.wheel_mas" in capsys.readouterr().err
    from cdpr_cosim.cosim.algorithm import CoSimulation

    if "step_control" not in {f.name for f in dataclasses.fields(CoSimulation)}:  # until the adaptive master
        case.write_text("[run]\nstep_control = { method = \"ecco\" }\n")
        assert main(["quarter-car", str(case)]) == 2
        assert "step control" in capsys.readouterr().err
