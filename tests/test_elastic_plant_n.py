"""The elastic-cable plant generated for n cables (cdpr_cosim/fmu/robot_plant.py: fmus/plant_elastic's table
expanded for n, compiled with -DCDPR_NCABLES=n): CoGiRo's 8 straight and catenary cables against the NumPy
references (cdpr_cosim.model.elastic, catenary_plant) to rounding, energy conservation with D = 0, the static
start holding still, the 4-cable generated plant against the project's cdpr_plant_elastic bit for bit, the
export of an 8-cable robot, and CoGiRo's catenary move through winches and drives."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import STATE_NAMES, Instance, PlantFMU, extracted_fmu

from cdpr_cosim.fmu.robot_plant import plant_equilibrium, robot_elastic_plant_path
from cdpr_cosim.model import catenary_plant as cp
from cdpr_cosim.model import elastic as el
from cdpr_cosim.model.dynamics import cable_lengths
from cdpr_cosim.scenario.robot import load_robot
from cdpr_cosim.system.drivetrain import catenary_start, elastic_plant_parameters

ROOT = Path(__file__).resolve().parent.parent
COGIRO = load_robot(ROOT / "robots" / "cogiro_catenary.toml")
GEOM = COGIRO.geometry
N = GEOM.ncables
REST = tuple(f"rest_length[{i}]" for i in range(1, N + 1))
RATE = tuple(f"rest_length_rate[{i}]" for i in range(1, N + 1))
TENSION = tuple(f"tension[{i}]" for i in range(1, N + 1))
SAG = tuple(f"sag[{i}]" for i in range(1, N + 1))
LENGTH = tuple(f"cable_length[{i}]" for i in range(1, N + 1))
STIFF = tuple(f"stiffness[{i}]" for i in range(1, N + 1))
DAMP = tuple(f"damping[{i}]" for i in range(1, N + 1))
RHO = tuple(f"linear_density[{i}]" for i in range(1, N + 1))
EA = np.array([7.0e5, 7.5e5, 8.0e5, 7.7e5, 7.2e5, 8.2e5, 7.9e5, 7.4e5])
D = np.array([300.0, 500.0, 700.0, 400.0, 600.0, 350.0, 450.0, 550.0])


def _plant(tmp: pytest.TempPathFactory, name: str, values: dict[str, float]) -> PlantFMU:
    archive = robot_elastic_plant_path(GEOM, values, plant_equilibrium(COGIRO))
    return PlantFMU(archive, Path(fmpy.extract(str(archive), str(tmp.mktemp(name)))))


@pytest.fixture(scope="module")
def straight(tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    """CoGiRo's plant on 8 straight elastic cables (linear_density 0), resting at its start set point."""
    robot = load_robot(ROOT / "robots" / "cogiro_8.toml")
    from cdpr_cosim.scenario.drivetrain import Drivetrain

    train = Drivetrain("elastic", tuple(EA), tuple(D), ({},) * N, ({},) * N, (0.0,) * N)
    values = elastic_plant_parameters(robot.geometry, train, plant_equilibrium(robot), 1e-3)
    return _plant(tmp_path_factory, "straight8", values)


@pytest.fixture(scope="module")
def catenary(tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    """CoGiRo's plant on its 8 steel catenary cables, resting at the catenary start."""
    values = elastic_plant_parameters(GEOM, COGIRO.drivetrain, plant_equilibrium(COGIRO), 5e-4)
    return _plant(tmp_path_factory, "catenary8", values)


def _drive(inst: Instance, l0: np.ndarray, l0d: np.ndarray, h: float, names: tuple[str, ...]) -> np.ndarray:
    rows = [inst.get(names)]
    for k in range(len(l0)):
        inst.set({**dict(zip(REST, l0[k], strict=True)), **dict(zip(RATE, l0d[k], strict=True))})
        inst.step(k * h, h)
        rows.append(inst.get(names))
    return np.array(rows)


def _profile(l0: np.ndarray, n: int, h: float, amplitude: float = 0.004) -> tuple[np.ndarray, np.ndarray]:
    """Rest lengths wound by ``amplitude`` [m] at 0.6 .. 1.3 Hz around l0 (n,), with their exact rates."""
    t = h * np.arange(n)[:, None]
    m = len(l0)
    w = 2 * np.pi * np.linspace(0.6, 1.3, m)
    return l0 + amplitude * np.sin(w * t + np.arange(m)), amplitude * w * np.cos(w * t + np.arange(m))


def test_the_generated_table_has_n_cables(straight: PlantFMU) -> None:
    names = set(straight.vr)
    assert {*REST, *RATE, *TENSION, *SAG, *LENGTH, *STIFF, *DAMP, *RHO, "anchor[8].z", "attach[8].x"} <= names
    assert "rest_length[9]" not in names and "anchor[9].x" not in names
    assert straight.md.modelExchange is not None and "8-cable" in straight.md.description
    assert fmpy.validation.validate_fmu(str(straight.archive)) == []


def test_straight_cables_match_the_numpy_reference(straight: PlantFMU, instances) -> None:  # noqa: ANN001
    h, n, step = 1e-3, 800, 4e-4
    l0, l0d = _profile(straight.start(REST), n, h)
    out = _drive(instances(straight).initialize({"integrator_step": step}), l0, l0d, h,
                 STATE_NAMES + TENSION + LENGTH)
    cables = el.Cables(EA, D)
    states = el.simulate(GEOM, cables, out[0, :12], h, l0, l0d, step)
    assert np.abs(states[:, :3] - states[0, :3]).max() > 1e-3  # the platform moves by millimetres
    rel = np.abs(out[1:, :12] - states).max(axis=0) / np.abs(states - states[0]).max(axis=0)
    L, Ld = zip(*(el.cable_length_rates(GEOM, s[:6], s[6:]) for s in states), strict=True)
    tau = el.tensions(cables, np.array(L), np.array(Ld), l0 + l0d * h, l0d)
    rel_tau = np.abs(out[1:, 12:12 + N] - tau).max() / tau.max()
    print(f"\n8 straight cables, C vs NumPy: states {rel.max():.2e} of their excursion, tensions {rel_tau:.2e}")
    assert rel.max() < 1e-10 and rel_tau < 1e-10, (rel, rel_tau)
    np.testing.assert_allclose(out[1:, 12 + N:], np.array(L), rtol=1e-12)


def test_catenary_cables_match_the_numpy_reference(catenary: PlantFMU, instances) -> None:  # noqa: ANN001
    h, n, step = 1e-3, 300, 5e-4
    l0, l0d = _profile(catenary.start(REST), n, h)
    rho = np.linspace(0.05, 0.09, N)
    cables = cp.CatenaryCables(EA, D, rho)
    params = {**dict(zip(STIFF, EA, strict=True)), **dict(zip(DAMP, D, strict=True)),
              **dict(zip(RHO, rho, strict=True))}
    out = _drive(instances(catenary).initialize(params), l0, l0d, h, STATE_NAMES + TENSION + SAG)
    states = cp.simulate(GEOM, cables, out[0, :12], h, l0, l0d, step)
    assert np.abs(states[:, :3] - states[0, :3]).max() > 1e-3
    rel = np.abs(out[1:, :12] - states).max(axis=0) / np.abs(states - states[0]).max(axis=0)
    forces = [cp.cable_forces(GEOM, cables, s, a + b * h, b) for s, a, b in zip(states, l0, l0d, strict=True)]
    tau, sag = np.array([f[1] for f in forces]), np.array([f[2] for f in forces])
    rel_tau = np.abs(out[1:, 12:12 + N] - tau).max() / tau.max()
    rel_sag = np.abs(out[1:, 12 + N:] - sag).max() / sag.max()
    print(f"\n8 catenary cables, C vs NumPy: states {rel.max():.2e}, tensions {rel_tau:.2e}, sags {rel_sag:.2e}")
    assert rel.max() < 1e-10 and rel_tau < 1e-10 and rel_sag < 1e-10, (rel, rel_tau, rel_sag)


def test_energy_is_conserved_with_no_damping(straight: PlantFMU, instances) -> None:  # noqa: ANN001
    """D = 0, rest lengths held, the start moved by (0.05, 0, 0.02) mm (every cable stays taut): the energy's
    largest departure over 2 s falls at RK4's order or better as the step halves."""
    cables = el.Cables(EA, np.zeros(N))
    h = 0.01
    drift, swing = {}, 0.0
    start = straight.start(("x0", "z0"))
    for sub in (4, 8, 16):
        inst = instances(straight, name=f"energy{sub}").initialize(
            {**dict.fromkeys(DAMP, 0.0), "x0": start[0] + 5e-5, "z0": start[1] + 2e-5, "integrator_step": h / sub})
        l0 = inst.get(REST)
        energies, strain = [], []
        for k in range(200):
            s = inst.get(STATE_NAMES)
            assert inst.get(TENSION).min() > 0.0
            energies.append(el.total_energy(GEOM, cables, s, l0))
            strain.append(el.elastic_energy(cables, cable_lengths(GEOM, s[:6]), l0))
            inst.step(k * h, h)
        drift[h / sub] = max(abs(e - energies[0]) for e in energies)
        swing = max(strain) - min(strain)
    steps = sorted(drift, reverse=True)
    orders = [math.log2(drift[a] / drift[b]) for a, b in zip(steps, steps[1:], strict=False)]
    print(f"\n8 cables, energy drift {[f'{drift[s]:.2e}' for s in steps]} J (exchanged {swing:.2e} J), orders "
          f"{np.round(orders, 2)}")
    assert all(o > 3.5 for o in orders), (drift, orders)
    assert drift[steps[-1]] < 1e-4 * swing


def test_the_catenary_start_holds_still(catenary: PlantFMU, instances) -> None:  # noqa: ANN001
    """CoGiRo at its start set point on 8 catenaries (the whole pose held: 8 rest lengths for 6 equations)."""
    start = catenary_start(GEOM, COGIRO.drivetrain, plant_equilibrium(COGIRO))
    assert start.pose.tolist() == [7.6, 5.6, 2.0, 0.0, 0.0, 0.0] and start.residual < 1e-8
    inst = instances(catenary).initialize()
    out = _drive(inst, np.tile(inst.get(REST), (1000, 1)), np.zeros((1000, N)), 1e-3, STATE_NAMES + TENSION + SAG)
    drift = np.abs(out[:, :6] - out[0, :6]).max()
    print(f"\nCoGiRo catenary start: drift {drift:.2e} over 1 s, tensions {np.round(out[0, 12:12 + N], 1)} N, sags "
          f"{np.round(out[0, 12 + N:] * 1e3, 1)} mm")
    assert drift < 1e-9
    np.testing.assert_allclose(out[0, 12:12 + N], start.tensions, rtol=1e-9)
    np.testing.assert_allclose(out[0, 12 + N:], start.sags, rtol=1e-9)


def test_the_generated_4_cable_plant_is_the_projects_bit_for_bit(tmp_path_factory: pytest.TempPathFactory,
                                                                 instances) -> None:  # noqa: ANN001
    """The 4-cable table generated as for n cables, with the paper robot's values, steps as cdpr_plant_elastic
    (the same sources, no -D flag): every output of 500 steps identical, straight and catenary."""
    for name in ("paper_elastic", "paper_catenary"):
        robot = load_robot(ROOT / "robots" / f"{name}.toml")
        eq = plant_equilibrium(robot)
        values = elastic_plant_parameters(robot.geometry, robot.drivetrain, eq, 5e-4)
        archive = robot_elastic_plant_path(robot.geometry, values, eq)
        generated = PlantFMU(archive, Path(fmpy.extract(str(archive), str(tmp_path_factory.mktemp(name)))))
        project = extracted_fmu("cdpr_plant_elastic", tmp_path_factory)
        names = STATE_NAMES + tuple(n for n in project.vr if n.startswith(("tension[", "sag[", "cable_length")))
        l0, l0d = _profile(np.array([values[f"rest_length[{i}]"] for i in range(1, 5)]), 500, 1e-3)
        runs = []
        for fmu in (generated, project):
            inst = instances(fmu, name=f"{name}-{fmu.archive.name}").initialize(
                {k: v for k, v in values.items() if k in fmu.vr})
            rows = [inst.get(names)]
            for k in range(500):
                inst.set({**{f"rest_length[{i + 1}]": l0[k, i] for i in range(4)},
                          **{f"rest_length_rate[{i + 1}]": l0d[k, i] for i in range(4)}})
                inst.step(k * 1e-3, 1e-3)
                rows.append(inst.get(names))
            runs.append(np.array(rows))
        assert np.abs(runs[0][:, :3] - runs[0][0, :3]).max() > 1e-4
        assert np.array_equal(runs[0], runs[1]), name


def test_export_plant_of_an_8_cable_catenary_robot(tmp_path: Path) -> None:
    from fmpy import read_model_description

    from cdpr_cosim import cli

    out = tmp_path / "cogiro.fmu"
    assert cli.main(["export", "plant", "--robot", str(ROOT / "robots" / "cogiro_catenary.toml"), "--out",
                     str(out), "--param", "integrator_step=5e-4"]) == 0
    assert fmpy.validation.validate_fmu(str(out)) == []
    md = read_model_description(str(out))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    start = catenary_start(GEOM, COGIRO.drivetrain, plant_equilibrium(COGIRO))
    np.testing.assert_allclose([starts[k] for k in REST], start.rest_lengths, rtol=1e-12)
    assert [starts[k] for k in RHO] == [0.062] * N and starts["integrator_step"] == 5e-4
    assert starts["anchor[8].x"] == GEOM.anchors[7, 0]
    result = fmpy.simulate_fmu(str(out), stop_time=0.5, output_interval=0.01, output=["x", "z"])
    assert abs(result["z"] - 2.0).max() < 1e-8  # it rests where it starts


def test_cogiro_catenary_scenario_starts_at_rest_and_runs() -> None:
    """The first second of scenarios/cogiro_catenary.toml: the 8-cable catenary plant, 8 winches and drives and
    the generated robot controller; the platform follows the path within millimetres."""
    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import load_scenario

    sc = replace(load_scenario(ROOT / "scenarios" / "cogiro_catenary.toml"), stop_time=1.0)
    results = simulate(sc)
    assert results.status == "completed", results.reason
    xyz = results.stack(["plant.x", "plant.y", "plant.z"])
    desired = results.stack(["trajectory.x_des", "trajectory.y_des", "trajectory.z_des"])
    assert np.abs(xyz - xyz[0]).max() > 1e-2 and np.linalg.norm(xyz - desired, axis=1).max() < 5e-3
    assert results.stack([f"plant.sag[{i}]" for i in range(1, N + 1)]).min() > 0.01
    assert "winch8.drum_angle" in results and "drive8.motor_torque" in results


@pytest.mark.slow
def test_cogiro_catenary_move_and_the_error_of_ignoring_the_cable_weight() -> None:
    """scenarios/cogiro_catenary.toml in full (15 s): with the controller's mass raised by half the cables' mass
    the move ends within 1 mm; without (the controller's model: massless cables) the platform sits low by about
    the missing weight over the position loop's stiffness, (half the cables' weight) / (m p1 p2)."""
    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "cogiro_catenary.toml")
    start = catenary_start(GEOM, COGIRO.drivetrain, plant_equilibrium(COGIRO))
    cable_mass = float(np.sum(start.rest_lengths * np.asarray(COGIRO.drivetrain.linear_density)))
    assert sc.controller_model["mass"] == pytest.approx(GEOM.mass + cable_mass / 2, abs=1e-3)
    errors = {}
    for name, case in (("aware", sc), ("unaware", replace(sc, controller_model={}))):
        results = simulate(case)
        assert results.status == "completed", results.reason
        xyz = results.stack(["plant.x", "plant.y", "plant.z"])
        errors[name] = xyz[-1] - np.array(sc.end[:3])
        tensions = results.stack([f"plant.tension[{i}]" for i in range(1, N + 1)])
        assert tensions.min() > 100.0 and tensions.max() < 5000.0
    p1, p2 = sc.poles["z"]
    predicted = cable_mass / 2 * GEOM.g / (GEOM.mass * p1 * p2)
    print(f"\ncogiro_catenary: final error {np.linalg.norm(errors['aware']) * 1e3:.3f} mm (controller mass + half "
          f"the cables'), {np.linalg.norm(errors['unaware']) * 1e3:.3f} mm without (z {errors['unaware'][2] * 1e3:.3f} "
          f"mm; half the cables' weight / (m p1 p2) = {predicted * 1e3:.3f} mm)")
    assert np.linalg.norm(errors["aware"]) < 1e-3
    assert errors["unaware"][2] == pytest.approx(-predicted, rel=0.2)


def test_cogiro_start_sag_and_tensions_from_the_verbs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`cdpr-cosim robot robots/cogiro_catenary.toml` prints the catenary start at each set point (the one the
    system starts the plant at), and `cdpr-cosim catenary` on each cable's span, height and rest length there
    gives the same tension at the platform end and the same sag (the start at rest: no damping force)."""
    import json

    from cdpr_cosim import cli
    from cdpr_cosim.model.dynamics import rotation

    assert cli.main(["robot", str(ROOT / "robots" / "cogiro_catenary.toml"), "--out", str(tmp_path / "r.png")]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "catenary cables:" in ln]
    assert len(lines) == 2  # start and end
    start = catenary_start(GEOM, COGIRO.drivetrain, plant_equilibrium(COGIRO))
    shown = lines[0].split("tensions ")[1].split(" N")[0]
    assert shown == ", ".join(f"{v:.1f}" for v in start.tensions)
    d = GEOM.anchors - start.pose[:3] - GEOM.attach @ rotation(start.pose[3:]).T
    for i in range(N):
        assert cli.main(["catenary", "--span", repr(float(np.hypot(d[i, 0], d[i, 1]))), repr(float(d[i, 2])),
                         "--rest-length", repr(float(start.rest_lengths[i])), "--stiffness", "7.7e5",
                         "--linear-density", "0.062", "--json"]) == 0
        one = json.loads(capsys.readouterr().out)
        assert one["T_lower"] == pytest.approx(start.tensions[i], rel=1e-9)
        assert one["sag"] == pytest.approx(start.sags[i], rel=1e-9) and 0.01 < one["sag"] < 0.03
        assert one["T_upper"] > one["T_lower"]  # the anchor end carries the cable's weight more


@pytest.mark.parametrize(("param", "message"), [
    ("anchor[1].x=1", "anchor[1].x: the geometry comes from the robot file"),
    ("rest_length[9]=1", "has no variable 'rest_length[9]'"),
    ("linear_density[1]=-1", "with linear_density[1]=-1: the FMU refuses to initialize"),
])
def test_export_of_an_8_cable_robot_refuses_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                        param: str, message: str) -> None:
    from cdpr_cosim import cli

    out = tmp_path / "bad.fmu"
    assert cli.main(["export", "plant", "--robot", str(ROOT / "robots" / "cogiro_catenary.toml"), "--out",
                     str(out), "--param", param]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and len(err[0]) < 600, err
    assert not out.exists()
