"""``cdpr-cosim stability`` on the winch system (cdpr_cosim.analysis.winch_loop): the cable modes against the
NumPy plant's own free vibration, the one-cable boundary search against a scan, the whole loop identified on
the FMUs against the FMUs' own runs, and the refusals where the loop cannot be analysed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis import winch_loop
from cdpr_cosim.analysis.exact import hold_reference, operating_point
from cdpr_cosim.cli import main
from cdpr_cosim.model import drive as drive_model
from cdpr_cosim.model import elastic
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.system.robot_loop import plant_geometry

ROOT = Path(__file__).resolve().parents[1]
DAMPED = ROOT / "scenarios" / "winch_damped.toml"


@pytest.fixture(scope="module")
def damped():  # noqa: ANN201
    return load_scenario(DAMPED)


def test_the_cable_modes_are_the_plants_own_free_vibration(damped) -> None:
    """Started at the hold's equilibrium displaced by 1e-7 along the highest mode's shape (real part), the
    nonlinear NumPy plant (elastic.simulate, drums locked) oscillates at the linearization's frequency and
    decays at its rate: its response over 0.1 s against Re(v exp(s t)) within 1 % of the amplitude."""
    pos = hold_reference(damped)
    m = winch_loop.cable_modes(damped, pos, with_boundaries=False)
    geom = plant_geometry(damped)
    dt = damped.robot.drivetrain
    cables = elastic.Cables(np.asarray(dt.stiffness, dtype=float), np.asarray(dt.damping, dtype=float))
    eq = require_equilibrium(geom, *pos.tolist())
    state0 = np.concatenate((eq.pose, np.zeros(6)))
    zero = np.zeros(geom.ncables)
    # the linearization, independently: central differences of the plant's state rate
    cols = []
    for j in range(12):
        e = np.zeros(12)
        e[j] = 1e-6
        cols.append((elastic.state_rate(geom, cables, state0 + e, m.rest_lengths, zero)
                     - elastic.state_rate(geom, cables, state0 - e, m.rest_lengths, zero)) / 2e-6)
    lam, V = np.linalg.eig(np.column_stack(cols))
    i = int(np.argmax(np.abs(lam.imag)))
    s, v = lam[i], V[:, i] / np.abs(V[:6, i]).max()
    assert abs(s) / (2 * math.pi) == pytest.approx(m.platform_hz[-1], rel=1e-6)
    amp = 1e-7
    h, n = 1e-4, 1000
    states = elastic.simulate(geom, cables, state0 + amp * v.real, h, np.tile(m.rest_lengths, (n, 1)),
                              np.zeros((n, geom.ncables)), h)
    t = h * np.arange(1, n + 1)
    predicted = amp * (v[None, :6] * np.exp(s * t)[:, None]).real
    assert np.abs(states[:, :6] - state0[:6] - predicted).max() < 1e-2 * amp


def test_the_one_cable_boundary_is_the_first_unstable_step_of_a_scan(damped) -> None:
    """boundary_step's bisection against a dense scan (200 steps below it) of coupled_loop for cable 1 at the
    start: stable everywhere below, unstable at it."""
    m = winch_loop.cable_modes(damped, damped.start)
    dp, wp = winch_loop.drive_and_winch(damped, 0)
    k, c = float(m.stiffness[0]), float(damped.robot.drivetrain.damping[0] / m.rest_lengths[0])
    for b, delayed in ((m.boundary_gs[0], False), (m.boundary_jacobi[0], True)):
        def rho(h: float, delayed: bool = delayed) -> float:
            return float(np.abs(drive_model.coupled_loop(dp, wp, k, h, c, delayed=delayed)).max())

        assert rho(b) > 1.0 >= rho(b / (1 + 1e-4))
        assert all(rho(h) <= 1.0 for h in np.linspace(2e-5, b / (1 + 1e-4), 200))  # nothing unstable below
    assert m.boundary_jacobi[0] < m.boundary_gs[0]  # the late torque costs step


def _growth_per_step(y: np.ndarray) -> float:
    """The growth per step of a run leaving its start (n, outputs): the slope of log max |y - y0| (over the
    outputs) over the steps where it is between 1e-11 and 1e-5 (above rounding, below nonlinearity)."""
    dev = np.abs(y - y[0]).max(axis=1)
    k = np.nonzero((dev > 1e-11) & (dev < 1e-5))[0]
    return float(math.exp(np.polyfit(k, np.log(dev[k]), 1)[0]))


@pytest.mark.parametrize("step,unstable", [pytest.param(1.5e-3, False, marks=pytest.mark.slow), (2.2e-3, True)])
def test_the_identified_loop_agrees_with_the_fmus_own_run(damped, step: float, unstable: bool) -> None:
    """The identified spectral radius of the whole loop (Gauss-Seidel, the hold point) is above 1 exactly where
    the FMUs started at the fixed point without impulse (rounding is the seed) leave it; where they do, the
    identified radius (the impulse responses' growth) is their run's growth per step (within 5 %)."""
    ident = winch_loop.analyze(damped, step, "gauss-seidel", None)
    assert (ident.spectral_radius > 1.0) is unstable
    from cdpr_cosim.analysis.experiment import master_experiment

    emap, fp = operating_point(damped, step, "gauss-seidel", None)
    run = master_experiment(damped, step, "gauss-seidel", emap.pos, fp.z, 1.0)
    y = run(winch_loop.winch_channels(damped)[0], 0.0)
    dev = float(np.abs(y - y[0]).max())
    if unstable:
        assert dev > 1e-3
        assert ident.experiment["radius_from"] == "response envelope"
        assert _growth_per_step(y) == pytest.approx(ident.spectral_radius, rel=0.05)
    else:
        assert dev < 1e-9


@pytest.mark.parametrize("scenario,args,message", [
    ("catenary_damped.toml", [], "catenary cables is not built"),
    ("winch_damped.toml", ["--method", "exact"], "exact linearization of the winch loop"),
    ("winch_damped.toml", ["--experiment", "reference"], "--experiment reference"),
    ("winch_damped.toml", ["--along-path"], "identified at one point"),
])
def test_what_cannot_be_analysed_is_refused_in_one_line(scenario: str, args: list[str], message: str,
                                                        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc = main(["stability", str(ROOT / "scenarios" / scenario), *args, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "stability.json").exists()


@pytest.mark.slow
def test_the_cli_writes_the_winch_loops_stability(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One step, both couplings, at the start: stability.json has both results (Gauss-Seidel stable, Jacobi
    not, as the sweep measured at 1 ms) and the cable modes at the start pose."""
    rc = main(["stability", str(DAMPED), "--step", "0.001", "--at", "0", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "first axial cable mode" in out
    data = json.loads((tmp_path / "stability.json").read_text())
    assert [r["algorithm"] for r in data["results"]] == ["gauss-seidel", "jacobi"]
    # 1 ms lies between the sweep's measured boundaries (Jacobi 0.979 ms, Gauss-Seidel 2.237 ms): at the start the
    # Gauss-Seidel loop is stable there and the Jacobi loop is not
    gs, jac = data["results"]
    assert gs["spectral_radius"] < 1.0 < jac["spectral_radius"]
    assert jac["identification"]["experiment"]["radius_from"] in ("ERA", "response envelope")
    sc = load_scenario(DAMPED)
    geom = plant_geometry(sc)
    eq = require_equilibrium(geom, *sc.start)
    L, _ = elastic.cable_length_rates(geom, eq.pose, np.zeros(6))
    l0 = elastic.equilibrium_rest_lengths(np.asarray(sc.robot.drivetrain.stiffness), L, eq.tensions)
    assert data["cable_modes"]["rest_lengths_m"] == pytest.approx(l0.tolist(), rel=1e-12)  # the start pose


@pytest.mark.slow
def test_the_identified_boundary_at_the_start_is_where_the_fmus_leave_their_rest(damped) -> None:
    """Jacobi at the start pose: the identified boundary (bisection to 2 %) against the FMUs' own runs from the
    fixed point without impulse (2 s): 10 % below it they rest (drift < 1e-9), 10 % above they leave (> 1e-4)."""
    from cdpr_cosim.analysis.experiment import master_experiment

    lo, hi = winch_loop.largest_stable_step(damped, "jacobi", 0.0, lo=5e-4, hi=2e-3, rel_tol=2e-2)
    for step, leaves in ((0.9 * lo, False), (1.1 * hi, True)):
        emap, fp = operating_point(damped, step, "jacobi", 0.0)
        y = master_experiment(damped, step, "jacobi", emap.pos, fp.z, 2.0)(winch_loop.winch_channels(damped)[0], 0.0)
        dev = float(np.abs(y - y[0]).max())
        assert (dev > 1e-4) if leaves else (dev < 1e-9), (step, dev)
