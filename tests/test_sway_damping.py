"""The sway-damping control law (controller FMU law = 1; NumPy reference cdpr_cosim.model.sway_damping)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import trajectory_reference

from cdpr_cosim.analysis.closed_loop_modes import closed_loop_modes
from cdpr_cosim.analysis.robustness import controller_model, load_study
from cdpr_cosim.analysis.zero_dynamics import zero_dynamics
from cdpr_cosim.cosim.component import Component, IOBlock
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.fmu.export import ExportError, parse_params
from cdpr_cosim.model import sway_damping as sd
from cdpr_cosim.model.closed_loop import simulate_sampled
from cdpr_cosim.model.equilibrium import static_equilibrium
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, with_overrides
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
GEOM = preset()
END = (2.0, 2.0, 1.5)
STATE_NAMES = ("x", "y", "z", "alpha", "beta", "gamma")
GAIN_NAMES = [f"gain[{i}].{c}" for i in range(1, 5) for c in ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy",
                                                                   "vz", "dalpha", "dbeta", "dgamma")]


def _run(sc, plant_start: dict | None = None):  # noqa: ANN001, ANN202
    """Run a scenario in co-simulation; ``plant_start`` overrides plant start values (e.g. alpha0)."""
    cosim = robot_loop.build(sc)
    try:
        if plant_start:
            cosim.components["plant"].set_parameters(plant_start)
        cosim.initialize()
        return cosim.run()
    finally:
        cosim.close()


def _hold_metrics(res, last: float = 5.0) -> tuple[float, float]:  # noqa: ANN001
    """(final distance to (2, 2, 1.5) [m], residual sway over the last ``last`` seconds [deg])."""
    p = res.stack([f"plant.{c}" for c in "xyz"])
    tilt = np.degrees(res.stack(["plant.alpha", "plant.beta"]))
    window = res.time > res.time[-1] - last
    return float(np.linalg.norm(p[-1] - np.array(END))), float(np.ptp(tilt[window], axis=0).max() / 2)


def _controller(point: tuple[float, float, float, float], extra: dict | None = None) -> tuple[Component, object]:
    """A controller instance with law = 1, inputs at rest on the equilibrium of ``point``, initialized."""
    eq = static_equilibrium(GEOM, *point)
    c = Component("controller", fmu_path("cdpr_controller"))
    values = dict(GEOM.fmu_parameters())
    values.update(dict(zip(STATE_NAMES, (float(v) for v in eq.pose), strict=True)))
    values.update({f"{n}_des": v for n, v in zip(("x", "y", "z", "gamma"), point, strict=True)})
    values["law"] = 1.0
    values.update(extra or {})
    c.set_parameters(values)
    c.initialize(0.0, None)
    return c, eq


# ------------------------------------------------------------------------------------------ C law vs NumPy law


def test_fmu_gains_equal_the_numpy_schedule_at_initialization() -> None:
    for point in ((2.0, 2.0, 1.5, 0.0), (1.0, 1.0, 1.0, 0.0), (1.95, 1.75, 1.5, 0.0)):
        c, eq = _controller(point)
        try:
            gains = IOBlock(c, GAIN_NAMES)
            gains.get()
            tilt = IOBlock(c, ["schedule_alpha", "schedule_beta"])
            tilt.get()
            count = IOBlock(c, ["schedule_count"])
            count.get()
        finally:
            c.close()
        ref = sd.compute_schedule(GEOM, point, eq.pose[3:5], sd.SwayDampingSettings())
        assert count.values[0] == 1.0
        np.testing.assert_allclose(tilt.values, ref.tilt, rtol=0, atol=1e-13)
        # finite differences of two implementations of the model and two Riccati solvers: 1e-8 relative
        np.testing.assert_allclose(gains.values.reshape(4, 12), ref.gain, rtol=0, atol=1e-7 * np.abs(ref.gain).max())


def test_cosimulation_equals_the_numpy_sampled_loop() -> None:
    """The fast move in co-simulation (Gauss-Seidel, H = 1 ms) and in the NumPy loop with the law's reference
    implementation, fed the trajectory FMU's own reference values: the same gains are recomputed at the same
    steps, and the runs agree to rounding amplified by the gains' finite differences."""
    sc = dataclasses.replace(load_scenario(SCENARIOS / "damped_fast.toml"), stop_time=2.0)
    res = simulate(sc)
    assert res.status == "completed"
    reference = trajectory_reference(res, sc.step)

    loop = simulate_sampled(start=sc.start, end=sc.end, duration=sc.duration, stop_time=sc.stop_time,
                            law="sway-damping", reference=reference)
    X = res.stack([f"plant.{n}" for n in STATE_NAMES])
    T = res.stack([f"controller.tension[{i}]" for i in range(1, 5)])
    assert np.abs(X - loop.state[:, :6]).max() < 1e-9
    assert np.abs(T - loop.tension_cmd).max() < 1e-6 * np.abs(T).max()
    assert not res["controller.saturated"].any() and not loop.saturated.any()


def test_fmu_state_round_trip_includes_the_schedule() -> None:
    """Restoring an FMU state restores the gains: the same steps from it give the same outputs, bit for bit."""
    c, eq = _controller((1.0, 1.0, 1.0, 0.0))
    try:
        names = ["x_des", "y_des", "z_des", "vx_des", "vy_des", "vz_des"]
        block = IOBlock(c, names)
        out = IOBlock(c, [f"tension[{i}]" for i in range(1, 5)] + ["schedule_count", "schedule_x"])
        state = c.get_state()
        runs = []
        for _ in range(2):
            c.set_state(state)
            for k in range(1, 40):
                block.values[:] = [1.0 + 0.001 * k, 1.0 + 0.001 * k, 1.0, 0.1, 0.1, 0.0]
                block.set()
                assert c.do_step(0.001 * (k - 1), 0.001) == 0
            out.get()
            runs.append(out.values.copy())
        c.free_state(state)
    finally:
        c.close()
    assert runs[0][4] > 1.0  # the gains were recomputed along the way
    np.testing.assert_array_equal(runs[0], runs[1])


def test_bad_law_parameters_are_refused_at_initialization() -> None:
    for extra, text in (({"law": 0.5}, "'law' = 0.5"), ({"lqr_tension_scale": 0.0}, "lqr_tension_scale"),
                        ({"lqr_decay": -1.0}, "lqr_decay"), ({"schedule_distance": 0.0}, "schedule_distance")):
        with pytest.raises(Exception, match="fmi2ExitInitializationMode") as info:
            _controller((1.0, 1.0, 1.0, 0.0), extra)
        assert text in str(info.value)


# ------------------------------------------------------------------------------------------ what the law does


def test_linearized_closed_loop_at_the_end_point() -> None:
    """Every mode of the sway-damping loop has a real part below -0.5 1/s at (2, 2, 1.5), also sampled at 1 ms;
    the paper's loop has its output poles at -10 and neutral zero dynamics there."""
    sway = closed_loop_modes(GEOM, *END, 0.0, "sway-damping", step=1e-3)
    assert sway.max_real < -0.5 and sway.sampled_eigenvalues.real.max() < -0.5
    sc = sd.compute_schedule(GEOM, (*END, 0.0), sway.pose[3:5], sd.SwayDampingSettings())
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(sc.closed_loop_matrix)),
                               np.sort_complex(sway.eigenvalues), atol=1e-5)
    paper = closed_loop_modes(GEOM, *END, 0.0, "paper")
    assert abs(paper.max_real) < 1e-6
    np.testing.assert_allclose(paper.eigenvalues.real[:8], -10.0, atol=1e-3)
    # off the diagonal the paper's zero dynamics are unstable; the new law holds the platform there
    assert closed_loop_modes(GEOM, 1.95, 1.75, 1.5, 0.0, "paper").max_real > 10.0
    assert closed_loop_modes(GEOM, 1.95, 1.75, 1.5, 0.0, "sway-damping").max_real < -0.5


def test_initial_sway_of_half_a_degree_is_damped_with_noise() -> None:
    """At the hold point (2, 2, 1.5) with the paper's force noise, a tilt of 0.5 deg along either sway mode: the
    sway-damping law brings it back within 0.05 deg in 6 s; the paper's law loses the platform."""
    zd = zero_dynamics(GEOM, *END)
    base = dataclasses.replace(load_scenario(SCENARIOS / "damped_noise.toml"), start=(*END, 0.0), end=(*END, 0.0),
                               duration=1.0, stop_time=6.0)
    pose = zd.equilibrium.pose
    for mode in (0, 1):
        dz = zd.mode_state(mode, math.radians(0.5))
        start = {"alpha0": float(pose[3] + dz[0]), "beta0": float(pose[4] + dz[1])}
        res = _run(base, start)
        assert res.status == "completed"
        err, sway = _hold_metrics(res, last=2.0)
        assert err < 1e-4 and sway < 0.05
        paper = _run(dataclasses.replace(base, law="paper"), start)
        tilt = np.degrees(np.abs(paper.stack(["plant.alpha", "plant.beta"]))).max()
        assert paper.status == "failed" or tilt > 30.0


def test_unshaped_fast_move_completes_within_the_limits() -> None:
    res = simulate(load_scenario(SCENARIOS / "damped_fast.toml"))
    assert res.status == "completed"
    T = res.stack([f"plant.tension[{i}]" for i in range(1, 5)])
    assert T.min() >= 1.0 and T.max() <= 500.0 and not res["controller.saturated"].any()
    assert np.degrees(np.abs(res.stack(["plant.alpha", "plant.beta"]))).max() < 30.0
    err, sway = _hold_metrics(res)
    assert err < 1e-5 and sway < 0.01


def _census(seeds: range) -> list[tuple[str, float, float]]:
    base = load_scenario(SCENARIOS / "damped_noise.toml")
    out = []
    for seed in seeds:
        res = _run(with_overrides(base, seed=seed))
        out.append((res.status, *_hold_metrics(res)) if res.status == "completed" else (res.status, math.nan,
                                                                                            math.nan))
    return out


def test_noise_census_first_seeds() -> None:
    for status, err, sway in _census(range(4)):
        assert status == "completed" and err < 1e-3 and sway < 0.05


@pytest.mark.slow
def test_noise_census_40_seeds() -> None:
    """Seeds 0..39 of damped_noise.toml: every run completes within 1 mm of (2, 2, 1.5) with a residual sway
    below 0.05 deg over its last 5 s (the paper's law: 18 of 40 end well)."""
    for status, err, sway in _census(range(40)):
        assert status == "completed" and err < 1e-3 and sway < 0.05


def test_robustness_rows_that_diverge_with_the_paper_law() -> None:
    """Payload +20 %, CoM depth +20 %, anchor 2 off 3 cm, all anchors off 2-3 cm: the paper's law diverges in
    each; the sway-damping law completes them and holds the platform within 1 cm of the end point."""
    study = load_study(SCENARIOS / "robustness.toml")
    cases = {c.name: c for c in study.cases}
    for name in ("payload mass +20%", "CoM depth +20%", "anchor 2 off 3 cm in x", "all anchors off 2-3 cm"):
        sc = dataclasses.replace(study.scenario, law="sway-damping",
                                 controller_model=controller_model(study.scenario.preset, cases[name]))
        res = _run(sc)
        assert res.status == "completed", name
        err, _ = _hold_metrics(res)
        assert err < 0.01, name
        assert np.degrees(np.abs(res.stack(["plant.alpha", "plant.beta"]))).max() < 30.0, name


# ------------------------------------------------------------------------------------------ user interface


def test_scenario_law_key(tmp_path: Path) -> None:
    assert load_scenario(SCENARIOS / "paper_nominal.toml").law == "paper"
    assert load_scenario(SCENARIOS / "damped_nominal.toml").law == "sway-damping"
    bad = tmp_path / "bad_law.toml"
    bad.write_text('[controller]\nlaw = "lqr"\n')
    with pytest.raises(ScenarioError, match=r"bad_law.toml: controller.law: 'lqr' is not one of paper, sway-damping"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="controller.law: expected a string"):
        parse_scenario({"controller": {"law": 1}}, "x.toml")
    proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "run", str(bad), "--quiet", "--no-plots",
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "controller.law" in proc.stderr and "Traceback" not in proc.stderr


def test_export_takes_the_law_by_name() -> None:
    assert parse_params(["law=sway-damping"], "cdpr_controller") == {"law": 1.0}
    assert parse_params(["law=paper", "lqr_decay=0.5"], "cdpr_controller") == {"law": 0.0, "lqr_decay": 0.5}
    with pytest.raises(ExportError, match="or one of paper, sway-damping"):
        parse_params(["law=lqr"], "cdpr_controller")
    with pytest.raises(ExportError, match="above the maximum"):
        parse_params(["law=2"], "cdpr_controller")


def test_holdable_layer_on_a_coarse_grid() -> None:
    """z = 1.5 m, 0.375 m grid: the paper's law is at best neutral (on the diagonal and a few other points),
    never asymptotically stable; the sway-damping law holds every feasible point of this grid with margin."""
    from cdpr_cosim.analysis.closed_loop_modes import STABLE_TOL, holdable
    from cdpr_cosim.analysis.workspace import workspace

    ws = workspace(GEOM, z=1.5, spacing=0.375)
    layers = holdable(GEOM, ws)
    feasible = ws.feasible
    assert feasible.sum() > 20
    paper, sway = layers["paper"][feasible], layers["sway-damping"][feasible]
    assert np.all(sway < -0.5)
    assert not np.any(paper < -1e-3) and 0 < np.sum(paper <= STABLE_TOL) < feasible.sum()
    # neutral along the diagonal away from the walls (near the corner even the diagonal is unstable)
    on_diagonal = [layers["paper"][j, i] for j, y in enumerate(ws.ys) for i, x in enumerate(ws.xs)
                   if feasible[j, i] and abs(x - y) < 1e-9 and 0.8 < x < 4.2]
    assert len(on_diagonal) >= 5 and max(on_diagonal) <= STABLE_TOL


def test_closed_loop_modes_command(tmp_path: Path) -> None:
    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", *args], capture_output=True, text=True,
                              cwd=ROOT)

    proc = cli("closed-loop-modes", "2", "2", "1.5", "--step", "0.001")
    assert proc.returncode == 0, proc.stderr
    assert "law paper" in proc.stdout and "law sway-damping" in proc.stdout and "sampled, H = 0.001 s" in proc.stdout
    proc = cli("closed-loop-modes", "4.5", "0.5", "1.5", "--law", "sway-damping")
    assert proc.returncode == 2 and "no feasible static equilibrium" in proc.stderr and "Traceback" not in proc.stderr
    for args in (("closed-loop-modes", "2.5", "2.5", "1.5", "--law", "paper"),
                 ("zero-dynamics", "2.5", "2.5", "1.5", "--no-check")):
        proc = cli(*args)  # the frame's centre: a singular decoupling, no rounding-noise eigenvalues
        assert proc.returncode == 2 and "decoupling matrix is singular" in proc.stderr, proc
        assert len(proc.stderr.strip().splitlines()) == 1 and not proc.stdout
