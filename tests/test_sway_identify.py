"""The sway-damping law's on-line identification of its model (controller FMU identify_*; NumPy reference
cdpr_cosim.model.sway_identify): C against NumPy, the identified model against the true one, the robustness rows
it holds, its FMU state, its parameters and scenario key."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import trajectory_reference

from cdpr_cosim.analysis.robustness import controller_model, load_study
from cdpr_cosim.cosim.component import Component, ComponentError, IOBlock
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.model import closed_loop
from cdpr_cosim.model.closed_loop import simulate_sampled
from cdpr_cosim.model.equilibrium import static_equilibrium
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.model.sway_identify import N_THETA, IdentifySettings, corrected_geometry
from cdpr_cosim.scenario.identify import DEFAULT_COUNT
from cdpr_cosim.scenario.parse import load_scenario, with_overrides
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
END = np.array([2.0, 2.0, 1.5])
STATE_NAMES = ("x", "y", "z", "alpha", "beta", "gamma")
THETA_NAMES = ([f"identified_anchor_offset[{i}].{c}" for i in range(1, 5) for c in "xyz"] + ["identified_mass_change"]
               + [f"identified_com_shift_{c}" for c in "xyz"]
               + [f"identified_inertia_change_{c}" for c in ("xx", "yy", "zz", "xy", "xz", "yz")])
STUDY = load_study(SCENARIOS / "robustness.toml")
CASES = {c.name: c for c in STUDY.cases}
COMBINED = "payload +20%, depth +20%, anchors off"


def _case(name: str, **changes: object):  # noqa: ANN202
    """The robustness study's base scenario with the sway-damping law, identification (fits at 2, 4, 6, 8 s)
    and the controller model of case ``name``."""
    changes.setdefault("identify", IdentifySettings(count=DEFAULT_COUNT))
    return dataclasses.replace(STUDY.scenario, law="sway-damping",
                               controller_model=controller_model(STUDY.scenario.preset, CASES[name]), **changes)


def _run(sc, locals_: list[str] = ()):  # noqa: ANN001, ANN202
    """Co-simulate; (results, the controller's ``locals_`` at the end)."""
    cosim = robot_loop.build(sc)
    try:
        cosim.initialize()
        res = cosim.run()
        block = IOBlock(cosim.components["controller"], list(locals_))
        if locals_:
            block.get()
        return res, block.values.copy()
    finally:
        cosim.close()


def _hold(res) -> tuple[float, float, float]:  # noqa: ANN001
    """(final distance to the end point [m], residual sway over the last 5 s [deg], largest tilt [deg])."""
    p = res.stack([f"plant.{c}" for c in "xyz"])
    tilt = np.degrees(res.stack(["plant.alpha", "plant.beta"]))
    window = res.time > res.time[-1] - 5.0
    return (float(np.linalg.norm(p[-1] - END)), float(np.ptp(tilt[window], axis=0).max() / 2),
            float(np.abs(tilt).max()))


def _numpy_loop(sc, res):  # noqa: ANN001, ANN202
    """The NumPy reference loop of ``sc`` on the trajectory the co-simulation ``res`` recorded: (its result, the
    identifier of its sway-damping law)."""
    laws = []
    make = closed_loop._sway_law

    def keep(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        laws.append(make(*args, **kwargs))
        return laws[-1]

    closed_loop._sway_law = keep
    try:
        loop = simulate_sampled(robot_loop.plant_geometry(sc), controller_geometry=robot_loop.controller_geometry(sc),
                                start=sc.start, end=sc.end, duration=sc.duration, stop_time=sc.stop_time,
                                law="sway-damping", reference=trajectory_reference(res, sc.step), identify=sc.identify)
    finally:
        closed_loop._sway_law = make
    return loop, laws[0].identifier


# ------------------------------------------------------------------------------------------ C vs NumPy, physics


def test_cosimulation_equals_numpy_and_identifies_the_true_model() -> None:
    """The combined row (payload +20 %, CoM depth +20 %, anchors 1 x and 3 y off 2 cm in the controller's model)
    for 5 s, past the fits at 2 s and 4 s: the FMU and the NumPy reference take the same samples, fit the same
    corrections and redesign the same gains (states agree to 1e-9); and the corrections are the model's errors:
    the mass, the CoM depth, I_xx and I_yy to 0.1 % and anchor 1's x error to 0.1 mm (anchor 3's y error, along
    which the first 40 % of the move excites the dynamics less, to 5 mm after these two fits)."""
    sc = _case(COMBINED, stop_time=5.0)
    res, theta = _run(sc, THETA_NAMES + ["identify_fits", "identify_accepted", "identify_samples"])
    assert res.status == "completed"
    assert theta[N_THETA:].tolist() == [2.0, 2.0, 250.0]  # a sample from every 20th of the 5000 steps
    loop, ident = _numpy_loop(sc, res)
    assert [(t, ok) for t, ok, *_ in ident.log] == [(2.0, True), (4.0, True)] and ident.n_samples == 250
    np.testing.assert_allclose(theta[:N_THETA], ident.theta, rtol=0, atol=1e-8)
    X = res.stack([f"plant.{n}" for n in STATE_NAMES])
    assert np.abs(X - loop.state[:, :6]).max() < 1e-9
    # the corrected model against the plant's
    model, plant = robot_loop.controller_geometry(sc), robot_loop.plant_geometry(sc)
    fitted = corrected_geometry(model, ident.theta)
    assert fitted.mass == pytest.approx(plant.mass, rel=1e-3)
    np.testing.assert_allclose(fitted.attach[:, 2], plant.attach[:, 2], rtol=0, atol=1e-3)
    np.testing.assert_allclose(np.diag(fitted.inertia), np.diag(plant.inertia), rtol=1e-3)
    assert abs(fitted.anchors[0, 0] - plant.anchors[0, 0]) < 1e-4
    assert abs(fitted.anchors[2, 1] - plant.anchors[2, 1]) < 5e-3 < abs(model.anchors[2, 1] - plant.anchors[2, 1])


def test_samples_from_a_given_time_in_c_and_numpy() -> None:
    """``identify_sample_from`` = 1 s, one fit at 2 s on the combined row: the FMU and the NumPy reference keep
    the same 50 samples (every 20th step of those starting at or after 1 s) and fit the same corrections (1e-8),
    which differ from the fit on all 100 samples from the start."""
    settings = IdentifySettings(count=1, start=2.0, every=20, sample_from=1.0)
    sc = _case(COMBINED, stop_time=2.0, identify=settings)
    res, theta = _run(sc, THETA_NAMES + ["identify_fits", "identify_samples"])
    assert res.status == "completed" and theta[N_THETA:].tolist() == [1.0, 50.0]
    _, ident = _numpy_loop(sc, res)
    assert ident.n_samples == 50 and len(ident.log) == 1
    np.testing.assert_allclose(theta[:N_THETA], ident.theta, rtol=0, atol=1e-8)
    _, all_samples = _run(dataclasses.replace(sc, identify=dataclasses.replace(settings, sample_from=0.0)),
                          THETA_NAMES + ["identify_samples"])
    assert all_samples[-1] == 100.0 and np.abs(all_samples[:N_THETA] - theta[:N_THETA]).max() > 1e-6


def test_a_dropped_payload_identified_from_the_drop_on() -> None:
    """scenarios/damped_payload_drop_identify.toml, to 13.5 s: half the payload dropped at 12 s; the fits on the
    samples from 12 s find the mass change (-50 %) and the platform holds (tilt below 10 deg after the drop),
    where the scenario without identification tumbles at 13.275 s and the fits on the first samples of the run
    (identify without sample_from) change nothing (the same rows)."""
    sc = dataclasses.replace(load_scenario(SCENARIOS / "damped_payload_drop_identify.toml"), stop_time=13.5)
    res, values = _run(sc, ["identified_mass_change", "identify_accepted"])
    assert res.status == "completed" and res.time[-1] == pytest.approx(13.5)
    assert values[0] == pytest.approx(-0.5, abs=1e-4) and values[1] >= 1.0
    after = res.time >= 12.0  # the hold's tilt is 2.7 deg; the drop kicks it to 5.4 deg (the start's 12 deg)
    assert np.degrees(np.abs(res.stack(["plant.alpha", "plant.beta"])[after])).max() < 10.0
    blind = dataclasses.replace(sc, identify=IdentifySettings())
    res_blind, _ = _run(blind)
    assert res_blind.time[-1] < 13.4  # stopped by the tumble event
    early = dataclasses.replace(sc, identify=dataclasses.replace(sc.identify, sample_from=0.0))
    res_early, _ = _run(early)
    np.testing.assert_array_equal(res_early.stack(["plant.x", "plant.alpha"]),
                                  res_blind.stack(["plant.x", "plant.alpha"]))


def test_exact_model_stays_exact() -> None:
    """With the right model the fit finds nothing to correct (noise-free run): every anchor within 0.1 mm,
    mass and inertia within 1e-4, and the run is the law's run without identification to 1e-6 m."""
    res, theta = _run(_case("exact model", stop_time=10.0), THETA_NAMES)
    plain, _ = _run(dataclasses.replace(_case("exact model", stop_time=10.0), identify=IdentifySettings()))
    assert np.abs(theta[:12]).max() < 1e-4 and np.abs(theta[12:13]).max() < 1e-4
    assert np.abs(theta[16:]).max() < 1e-3
    X, Y = (r.stack([f"plant.{n}" for n in "xyz"]) for r in (res, plain))
    assert np.abs(X - Y).max() < 1e-6


# ------------------------------------------------------------------------------------------ what it holds


@pytest.mark.parametrize("name", [COMBINED, "all anchors off 2-3 cm", "CoM depth -20%"])
def test_rows_the_law_alone_cannot_hold(name: str) -> None:
    """The robustness rows where the sway-damping law alone fails or settles far and swaying: with
    identification each completes, ends within 1 mm of (2, 2, 1.5) with a residual sway below 0.05 deg and a
    tilt below 30 deg."""
    res, _ = _run(_case(name))
    err, sway, tilt = _hold(res)
    assert res.status == "completed", name
    assert err < 1e-3 and sway < 0.05 and tilt < 30.0, (name, err, sway, tilt)


@pytest.mark.slow
def test_every_robustness_row_holds_with_identification() -> None:
    for name in CASES:
        res, _ = _run(_case(name))
        err, sway, tilt = _hold(res)
        assert res.status == "completed", name
        assert err < 1e-3 and sway < 0.05 and tilt < 30.0, (name, err, sway, tilt)


# ------------------------------------------------------------------------------------------ the FMU


def _controller(extra: dict) -> Component:
    geom = preset()
    point = (1.0, 1.0, 1.0, 0.0)
    eq = static_equilibrium(geom, *point)
    c = Component("controller", fmu_path("cdpr_controller"))
    values = dict(geom.fmu_parameters())
    values.update(dict(zip(STATE_NAMES, (float(v) for v in eq.pose), strict=True)))
    values.update({f"{n}_des": v for n, v in zip(("x", "y", "z", "gamma"), point, strict=True)})
    values.update({"law": 1.0, **extra})
    c.set_parameters(values)
    c.initialize(0.0, None)
    return c


def test_fmu_state_includes_the_samples_and_the_fit() -> None:
    """An FMU state taken before the fit restores the samples: the same steps from it give the same fit and
    outputs, bit for bit."""
    c = _controller({"identify_count": 1.0, "identify_start": 0.03, "identify_every": 1.0})
    try:
        inputs = IOBlock(c, ["x", "vx", "x_des", "vx_des"])
        out = IOBlock(c, [f"tension[{i}]" for i in range(1, 5)] + ["identify_fits", "identify_samples"]
                      + THETA_NAMES)
        for k in range(1, 11):
            inputs.values[:] = [1.0 + 1e-5 * k * k, 2e-5 * k, 1.0 + 0.001 * k, 0.1]
            inputs.set()
            assert c.do_step(0.001 * (k - 1), 0.001) == 0
        state = c.get_state()
        runs = []
        for _ in range(2):
            c.set_state(state)
            for k in range(11, 41):
                inputs.values[:] = [1.0 + 1e-5 * k * k, 2e-5 * k, 1.0 + 0.001 * k, 0.1]
                inputs.set()
                assert c.do_step(0.001 * (k - 1), 0.001) == 0
            out.get()
            runs.append(out.values.copy())
        c.free_state(state)
    finally:
        c.close()
    assert runs[0][4] == 1.0 and runs[0][5] == 40.0  # fitted once; a sample from each of the 40 steps
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("name, value", [("identify_count", 1.5), ("identify_count", -1.0),
                                         ("identify_every", 0.0), ("identify_start", 0.0),
                                         ("identify_interval", -2.0), ("identify_sample_from", -1.0)])
def test_bad_identification_parameters_are_refused(name: str, value: float) -> None:
    with pytest.raises(ComponentError, match="identify_sample_from" if name == "identify_sample_from" else
                       "identify_count"):
        _controller({"identify_count": 2.0, name: value}).close()


# ------------------------------------------------------------------------------------------ the scenario key


def test_scenario_key(tmp_path: Path) -> None:
    base = (SCENARIOS / "damped_nominal.toml").read_text()
    assert load_scenario(SCENARIOS / "damped_nominal.toml").identify == IdentifySettings()

    def parsed(extra: str):  # noqa: ANN202
        path = tmp_path / "s.toml"
        path.write_text(base.replace("[controller]", "[controller]\n" + extra, 1))
        return load_scenario(path)

    assert parsed("identify = true").identify == IdentifySettings(count=4)
    assert parsed("identify = false").identify == IdentifySettings()
    assert parsed("identify = { count = 3, start = 1.5, interval = 1.0, every = 5 }").identify == IdentifySettings(
        count=3, start=1.5, interval=1.0, every=5)
    assert parsed("identify = { count = 1, sample_from = 12.0 }").identify == IdentifySettings(count=1,
                                                                                              sample_from=12.0)
    for extra, match in [("identify = { count = 1.5 }", "controller.identify.count"),
                         ("identify = { start = 0 }", "controller.identify.start"),
                         ("identify = { when = 2 }", "when"),
                         ("identify = { sample_from = -1.0 }", "controller.identify.sample_from"),
                         ("identify = 2", "controller.identify"),
                         ('identify = true\nlaw = "paper"', "sway-damping")]:
        text = base.replace("[controller]", "[controller]\n" + extra, 1).replace('law = "sway-damping"\n', "", 1) \
            if "paper" in extra else None
        path = tmp_path / "bad.toml"
        path.write_text(text if text is not None else base.replace("[controller]", "[controller]\n" + extra, 1))
        with pytest.raises(ScenarioError, match=match):
            load_scenario(path)
    proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "run", str(path), "--quiet", "--no-plots"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    # Jacobi's one-step delay breaks the samples' premise: refused in the file and as --algorithm
    path.write_text(base.replace("[controller]", "[controller]\nidentify = true", 1).replace(
        'algorithm = "gauss-seidel"', 'algorithm = "jacobi"', 1))
    with pytest.raises(ScenarioError, match="gauss-seidel"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match="--algorithm"):
        with_overrides(load_scenario(SCENARIOS / "identify_wrong_model.toml"), algorithm="jacobi")
    proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "run", str(SCENARIOS / "identify_wrong_model.toml"),
                           "--algorithm", "jacobi", "--quiet", "--no-plots", "--out", str(tmp_path / "j")],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "gauss-seidel" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_identify_wrong_model_scenario() -> None:
    """scenarios/identify_wrong_model.toml (the combined row as a scenario) holds; without identify it tumbles."""
    sc = load_scenario(SCENARIOS / "identify_wrong_model.toml")
    assert sc.identify == IdentifySettings(count=4) and sc.controller_model["mass"] == 34.0
    res, _ = _run(sc)
    err, sway, tilt = _hold(res)
    assert res.status == "completed" and err < 1e-4 and sway < 0.05 and tilt < 30.0
    res, _ = _run(dataclasses.replace(sc, identify=IdentifySettings()))
    assert res.status != "completed" or _hold(res)[2] > 90.0


def test_robustness_identify_flag(tmp_path: Path) -> None:
    study = tmp_path / "one.toml"
    study.write_text(f'[study]\nname = "one"\nscenario = "{SCENARIOS / "paper_nominal.toml"}"\n'
                     'description = "The combined row"\n\n[[case]]\nname = "combined"\npayload_mass_scale = 1.2\n'
                     'com_depth_scale = 1.2\nanchor_offset = { "anchor[1].x" = 0.02, "anchor[3].y" = -0.02 }\n')

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "robustness", str(study), *args],
                              capture_output=True, text=True, cwd=ROOT)

    proc = cli("--law", "paper", "--identify", "--out", str(tmp_path / "p"))
    assert proc.returncode == 2 and "--identify" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    proc = cli("--identify", "--out", str(tmp_path / "p"))  # the base scenario's law is the paper's
    assert proc.returncode == 2 and "sway-damping" in proc.stderr
    proc = cli("--law", "sway-damping", "--identify", "--out", str(tmp_path / "s"))
    assert proc.returncode == 0, proc.stderr
    md = (tmp_path / "s" / "robustness.md").read_text()
    assert "Control law: sway-damping + identification." in md and "| combined | completed |" in md
