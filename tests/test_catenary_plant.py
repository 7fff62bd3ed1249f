"""Catenary cables in the elastic-cable plant cdpr_plant_elastic (linear_density[i] > 0, docs/elastic_cables.md
"Catenary cables"): the limit of a vanishing density, the C code against the NumPy reference
(cdpr_cosim.model.catenary_plant), the static start holding still, the force's direction against the chord,
refused parameters, a catenary without solution discarded, FMI 3.0 against FMI 2.0, FMU states."""

from __future__ import annotations

import math
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import FMI2_DISCARD, FMI2_ERROR, STATE_NAMES, Instance, PlantFMU, extracted_fmu

from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.model import catenary_plant as cp
from cdpr_cosim.model.catenary import solve_catenary
from cdpr_cosim.model.dynamics import rotation
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.geometry import preset

N = 4
REST = tuple(f"rest_length[{i}]" for i in range(1, N + 1))
RATE = tuple(f"rest_length_rate[{i}]" for i in range(1, N + 1))
TENSION = tuple(f"tension[{i}]" for i in range(1, N + 1))
SAG = tuple(f"sag[{i}]" for i in range(1, N + 1))
RHO = tuple(f"linear_density[{i}]" for i in range(1, N + 1))
POSE0 = ("x0", "y0", "z0", "alpha0", "beta0", "gamma0")
OUTPUTS = STATE_NAMES + TENSION + SAG
GEOM = preset()
EA, D = 1e6, 2000.0
STEEL = 0.07  # kg/m, a 4 mm steel wire rope


@pytest.fixture(scope="module")
def elastic(tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    return extracted_fmu("cdpr_plant_elastic", tmp_path_factory)


@pytest.fixture
def make(elastic: PlantFMU, instances):  # noqa: ANN001
    return lambda name="catenary", kind="CS": instances(elastic, name=name, kind=kind)


def _drive(inst: Instance, l0: np.ndarray, l0d: np.ndarray, h: float, names: tuple[str, ...] = OUTPUTS,
           t0: float = 0.0) -> np.ndarray:
    """Rows of ``names``: at the start, then after each step from t0 [s] (rest lengths and rates set before)."""
    rows = [inst.get(names)]
    for k in range(len(l0)):
        inst.set({**dict(zip(REST, l0[k], strict=True)), **dict(zip(RATE, l0d[k], strict=True))})
        inst.step(t0 + k * h, h)
        rows.append(inst.get(names))
    return np.array(rows)


def _profile(l0: np.ndarray, n: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Rest lengths wound by up to 4 mm at 0.7 .. 1.3 Hz around l0, with their exact rates."""
    t = h * np.arange(n)[:, None]
    w = 2 * np.pi * np.array([0.7, 0.9, 1.1, 1.3])
    return l0 + 0.004 * np.sin(w * t + np.arange(N)), 0.004 * w * np.cos(w * t + np.arange(N))


def _equilibrium(rho: float) -> cp.CatenaryEquilibrium:
    eq = require_equilibrium(GEOM, 1.0, 1.0, 1.0, 0.0)
    return cp.static_equilibrium(GEOM, cp.CatenaryCables.uniform(N, EA, D, rho), eq.pose, eq.tensions)


def _start(e: cp.CatenaryEquilibrium, rho: float) -> dict[str, float]:
    return {**dict(zip(POSE0, e.pose, strict=True)), **dict(zip(REST, e.rest_lengths, strict=True)),
            **dict.fromkeys(RHO, rho)}


def test_the_limit_of_a_vanishing_density_is_the_straight_cable(make, elastic: PlantFMU) -> None:
    """The same winch profile from the same start (it slackens cables): the difference to the straight plant
    shrinks with the density, the position's about linearly (the sag, hence the catenary's extra compliance,
    grows as rho); the tension's more slowly at the end (where a cable snaps taut, the straight law's damping
    jumps: a shift of that instant shows as a difference of the tension, not of the position)."""
    h, n = 1e-3, 500
    l0, l0d = _profile(elastic.start(REST), n, h)
    straight = _drive(make("straight").initialize(), l0, l0d, h)
    diff = {}
    for rho in (1e-1, 1e-2, 1e-3, 1e-4, 1e-5):
        out = _drive(make(f"rho{rho:g}").initialize(dict.fromkeys(RHO, rho)), l0, l0d, h)
        diff[rho] = (np.abs(out[:, :3] - straight[:, :3]).max(), np.abs(out[:, 12:16] - straight[:, 12:16]).max())
    table = "\n".join(f"  rho = {r:.0e} kg/m: position {p:.3e} m, tension {t:.3e} N" for r, (p, t) in diff.items())
    print(f"\nlimit rho -> 0 (0.5 s of the winch profile):\n{table}")
    rhos = sorted(diff, reverse=True)
    for a, b in zip(rhos, rhos[1:], strict=False):
        assert 5.0 < diff[a][0] / diff[b][0] < 20.0, table  # ~ 10 per decade: linear in rho
    assert all(diff[a][1] > diff[b][1] for a, b in zip(rhos, rhos[1:], strict=False)), table
    assert diff[1e-5][0] < 1e-6 and diff[1e-5][1] < 1.0, table
    assert np.abs(straight[:, :3] - straight[0, :3]).max() > 1e-3  # the platform moves by millimetres


def test_c_matches_the_numpy_reference(make) -> None:
    h, n, step = 1e-3, 400, 5e-4
    e = _equilibrium(STEEL)
    l0, l0d = _profile(e.rest_lengths, n, h)
    cables = cp.CatenaryCables(np.full(N, EA), np.array([1500.0, 2000.0, 2500.0, 1000.0]),
                               np.array([0.07, 0.05, 0.09, 0.07]))
    params = {**_start(e, STEEL), **dict(zip(RHO, cables.rho, strict=True)),
              **{f"damping[{i + 1}]": float(v) for i, v in enumerate(cables.D)}, "integrator_step": step}
    out = _drive(make().initialize(params), l0, l0d, h)
    states = cp.simulate(GEOM, cables, out[0, :12], h, l0, l0d, step)
    scale = np.abs(states - states[0]).max(axis=0)
    rel = np.abs(out[1:, :12] - states).max(axis=0) / scale
    forces = [cp.cable_forces(GEOM, cables, s, a + b * h, b) for s, a, b in zip(states, l0, l0d, strict=True)]
    tau = np.array([f[1] for f in forces])
    sag = np.array([f[2] for f in forces])
    rel_tau = np.abs(out[1:, 12:16] - tau).max() / tau.max()
    rel_sag = np.abs(out[1:, 16:] - sag).max() / sag.max()
    print(f"\nC vs NumPy (catenary): states {rel.max():.2e} of their excursion, tensions {rel_tau:.2e}, sags "
          f"{rel_sag:.2e} of the largest")
    assert np.abs(states[:, :3] - states[0, :3]).max() > 1e-3
    assert rel.max() < 1e-10 and rel_tau < 1e-10 and rel_sag < 1e-10, (rel, rel_tau, rel_sag)


def test_the_static_start_holds_still(make) -> None:
    """At the rest lengths and angles of cp.static_equilibrium the platform stays put for 2 s; the straight
    cables' start (the rigid equilibrium's rest lengths and angles) does not, with the same density."""
    e = _equilibrium(STEEL)
    inst = make().initialize(_start(e, STEEL))
    out = _drive(inst, np.tile(e.rest_lengths, (2000, 1)), np.zeros((2000, N)), 1e-3)
    drift = np.abs(out[:, :6] - out[0, :6]).max()
    naive = make("naive").initialize(dict.fromkeys(RHO, STEEL))
    moved = _drive(naive, np.tile(naive.get(REST), (200, 1)), np.zeros((200, N)), 1e-3)
    naive_drift = np.abs(moved[:, :3] - moved[0, :3]).max()
    print(f"\ncatenary equilibrium (residual {e.residual:.1e} N): drift {drift:.2e} over 2 s; the straight "
          f"cables' start drifts {naive_drift:.2e} m in 0.2 s; alpha, beta {np.degrees(e.pose[3:5])} deg")
    assert drift < 1e-9
    assert naive_drift > 1e-5
    np.testing.assert_allclose(out[0, 12:16], e.tensions, rtol=1e-9)
    np.testing.assert_allclose(out[0, 16:], e.sags, rtol=1e-9)


def test_the_force_is_not_along_the_chord(make) -> None:
    """At the static start, each cable's force on the platform leaves the chord by the angle between the
    catenary's end tangent atan(V_lower / H) and the chord's elevation atan(DZ / DX), from model/catenary.py for
    the same end points; the chord-aligned forces of the same magnitudes would not balance the weight."""
    e = _equilibrium(STEEL)
    cables = cp.CatenaryCables.uniform(N, EA, D, STEEL)
    state = np.concatenate((e.pose, np.zeros(6)))
    forces, tau, _ = cp.cable_forces(GEOM, cables, state, e.rest_lengths, np.zeros(N))
    d = GEOM.anchors - e.pose[:3] - GEOM.attach @ rotation(e.pose[3:]).T
    chord = d / np.linalg.norm(d, axis=1)[:, None]
    angles, statics = [], []
    for i in range(N):
        angles.append(math.degrees(math.acos(min(1.0, forces[i] @ chord[i] / tau[i]))))
        span = math.hypot(d[i, 0], d[i, 1])
        c = solve_catenary(span, d[i, 2], e.rest_lengths[i], EA, STEEL, GEOM.g)
        statics.append(math.degrees(math.atan2(d[i, 2], span) - math.atan2(c.V_lower, c.H)))
    print("\nforce against the chord at the start (deg): plant " + ", ".join(f"{a:.4f}" for a in angles)
          + "; catenary statics " + ", ".join(f"{a:.4f}" for a in statics))
    np.testing.assert_allclose(angles, np.abs(statics), rtol=1e-6)
    assert min(angles) > 0.01
    inst = make().initialize(_start(e, STEEL))
    np.testing.assert_allclose(inst.get(TENSION), tau, rtol=1e-12)
    along = np.concatenate(((tau[:, None] * chord).sum(axis=0), np.cross(GEOM.attach @ rotation(e.pose[3:]).T,
                                                                           tau[:, None] * chord).sum(axis=0)))
    assert abs(along[2] - GEOM.mass * GEOM.g) > 1e-2 or np.abs(along[[0, 1, 3, 4, 5]]).max() > 1e-2


def test_model_exchange_derivatives_match_the_numpy_state_rate(make) -> None:
    import ctypes

    inst = make(kind="ME")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(dict.fromkeys(RHO, STEEL))
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    inst.fmu.enterContinuousTimeMode()
    e = _equilibrium(STEEL)
    state = e.pose.tolist() + [0.01, -0.02, 0.03, 0.1, -0.05, 0.02]
    l0, l0d = e.rest_lengths - 2e-4, np.array([0.01, -0.02, 0.0, 0.005])
    inst.fmu.setContinuousStates((ctypes.c_double * 12)(*state), 12)
    inst.set({**dict(zip(REST, l0, strict=True)), **dict(zip(RATE, l0d, strict=True))})
    derivatives = (ctypes.c_double * 12)()
    assert inst.fmu.getDerivatives(derivatives, 12) == 0
    want = cp.state_rate(GEOM, cp.CatenaryCables.uniform(N, EA, D, STEEL), state, l0, l0d)
    np.testing.assert_allclose(np.array(derivatives[:]), want, rtol=1e-10, atol=1e-10 * np.abs(want).max())


@pytest.mark.parametrize("value", [-0.01, math.inf])
def test_a_bad_density_is_refused_naming_it(make, value: float) -> None:
    inst = make()
    inst.fmu.setupExperiment(startTime=0.0)
    if math.isfinite(value):
        inst.set({"linear_density[2]": value})
        inst.fmu.enterInitializationMode()
        assert inst.raw("fmi2ExitInitializationMode") == FMI2_ERROR
        assert "'linear_density[2]'" in inst.errors()[-1].message, inst.messages()
    else:
        assert inst.set_real_status({"linear_density[2]": value}) == FMI2_ERROR


def test_a_catenary_without_solution_is_a_discard_not_a_crash(make) -> None:
    """A weight that overflows (rho g L0 = inf) has no catenary: the step is discarded with the cable named,
    the state unchanged and every output finite."""
    inst = make().initialize({"linear_density[3]": 1e308})
    before = inst.get(STATE_NAMES)
    assert inst.do_step_status(0.0, 1e-3) == FMI2_DISCARD
    assert any("catenary of cable 3" in m for m in inst.messages()), inst.messages()
    assert np.isfinite(inst.get(OUTPUTS)).all()
    np.testing.assert_array_equal(inst.get(STATE_NAMES), before)


def test_fmi3_gives_the_fmi2_trajectory_bit_for_bit(make, tmp_path: Path) -> None:
    from fmpy import read_model_description
    from fmpy.fmi3 import FMU3Slave

    h, n = 1e-3, 300
    e = _equilibrium(STEEL)
    l0, l0d = _profile(e.rest_lengths, n, h)
    start = _start(e, STEEL)
    fmi2 = _drive(make().initialize(start), l0, l0d, h)
    path = fmu_path("cdpr_plant_elastic", fmi_version="3.0")
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path), str(tmp_path / "u")),
                    modelIdentifier="cdpr_plant_elastic", instanceName="catenary3")
    fmu.instantiate()
    scalars = [vr[k] for k in STATE_NAMES]
    try:
        fmu.enterInitializationMode(startTime=0.0)
        for k in POSE0:
            fmu.setFloat64([vr[k]], [start[k]])
        fmu.setFloat64([vr["rest_length"]], list(e.rest_lengths))
        fmu.setFloat64([vr["linear_density"]], [STEEL] * N)
        fmu.exitInitializationMode()

        def row() -> list[float]:
            return fmu.getFloat64(scalars) + fmu.getFloat64([vr["tension"]], N) + fmu.getFloat64([vr["sag"]], N)

        rows = [row()]
        for k in range(n):
            fmu.setFloat64([vr["rest_length"], vr["rest_length_rate"]], [*l0[k], *l0d[k]])
            fmu.doStep(k * h, h)
            rows.append(row())
    finally:
        fmu.terminate()
        fmu.freeInstance()
    assert np.array(rows).tobytes() == fmi2.tobytes()


def test_fmu_state_round_trip_keeps_the_warm_starts(make) -> None:
    h = 1e-3
    e = _equilibrium(STEEL)
    l0, l0d = _profile(e.rest_lengths, 200, h)
    straight = _drive(make("straight").initialize(_start(e, STEEL)), l0, l0d, h)
    inst = make("saved").initialize(_start(e, STEEL))
    _drive(inst, l0[:100], l0d[:100], h)
    blob = inst.serialized_state()
    first = _drive(inst, l0[100:], l0d[100:], h, t0=100 * h)
    other = make("other").initialize(_start(e, STEEL))
    other.restore(blob)
    second = _drive(other, l0[100:], l0d[100:], h, t0=100 * h)
    assert first.tobytes() == second.tobytes() == straight[100:].tobytes()


def test_the_default_is_the_straight_cable(make, elastic: PlantFMU) -> None:
    assert elastic.starts["linear_density[1]"] == 0.0
    out = make().initialize()
    assert out.get(SAG).tolist() == [0.0] * N and not out.warnings()


# ---------------------------------------------------------------------------------------------- robot files

ROOT = Path(__file__).resolve().parent.parent


def _robot(cables: dict, overrides: dict | None = None):  # noqa: ANN202 (a scenario.robot.Robot)
    import tomllib

    from cdpr_cosim.scenario.robot import parse_robot

    data = tomllib.loads((ROOT / "robots" / "paper_elastic.toml").read_text())
    data["cables"] = cables
    data["cable"] = [{**c, **(overrides or {}).get(i, {})} for i, c in enumerate(data["cable"])]
    return parse_robot(data, "r.toml")


def test_the_catenary_robot_file_and_its_overrides() -> None:
    from cdpr_cosim.scenario.drivetrain import STEEL_ROPE_DENSITY
    from cdpr_cosim.scenario.robot import load_robot

    robot = load_robot(ROOT / "robots" / "paper_catenary.toml")
    d = robot.drivetrain
    assert robot.elastic and d.catenary and d.linear_density == (0.07,) * N and d.stiffness == (1e6,) * N
    other = _robot({"model": "catenary"}, {1: {"linear_density": 0.02}}).drivetrain
    assert other.linear_density == (STEEL_ROPE_DENSITY, 0.02, STEEL_ROPE_DENSITY, STEEL_ROPE_DENSITY)
    assert _robot({"model": "elastic"}).drivetrain.linear_density == (0.0,) * N


@pytest.mark.parametrize(("cables", "overrides", "message"), [
    ({"model": "catenary", "linear_density": -0.07}, None, "cables.linear_density"),
    ({"model": "catenary", "linear_density": 0.0}, None, "cables.linear_density"),
    ({"model": "elastic", "linear_density": 0.07}, None, "a straight elastic cable has no weight"),
    ({"model": "elastic"}, {2: {"linear_density": 0.07}}, "cable[2].linear_density: only for catenary"),
])
def test_catenary_keys_are_refused_where_they_do_not_apply(cables: dict, overrides: dict | None,
                                                           message: str) -> None:
    from cdpr_cosim.scenario.robot import RobotError
    from cdpr_cosim.scenario.validation import ScenarioError

    with pytest.raises((RobotError, ScenarioError), match=message.replace("[", r"\[").replace("]", r"\]")):
        _robot(cables, overrides)


def test_the_system_starts_the_plant_at_the_catenary_equilibrium() -> None:
    from cdpr_cosim.system.drivetrain import catenary_start, drivetrain_instances, elastic_plant_parameters

    robot = _robot({"model": "catenary", "stiffness": EA, "damping": D, "linear_density": STEEL})
    eq = require_equilibrium(robot.geometry, 1.0, 1.0, 1.0, 0.0)
    params = elastic_plant_parameters(robot.geometry, robot.drivetrain, eq, 5e-4)
    start = catenary_start(robot.geometry, robot.drivetrain, eq)
    assert [params[k] for k in POSE0] == start.pose.tolist() and params["alpha0"] != float(eq.pose[3])
    assert [params[k] for k in REST] == start.rest_lengths.tolist() and [params[k] for k in RHO] == [STEEL] * N
    instances, _ = drivetrain_instances(robot.geometry, robot.drivetrain, eq)
    winches = {i.name: i.parameters for i in instances if i.name.startswith("winch")}
    assert [winches[f"winch{i}"]["rest_length_start"] for i in range(1, N + 1)] == start.rest_lengths.tolist()
    assert [winches[f"winch{i}"]["tension"] for i in range(1, N + 1)] == start.tensions.tolist()


def test_export_refuses_a_density_without_its_start_and_exports_the_robot(tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    from fmpy import read_model_description

    from cdpr_cosim import cli

    assert cli.main(["export", "plant_elastic", "--out", str(tmp_path / "a.fmu"), "--param",
                     "linear_density[1]=0.07"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "linear_density[1] > 0" in err[0] and "export plant --robot FILE" in err[0], err
    assert not (tmp_path / "a.fmu").exists()
    out = tmp_path / "catenary.fmu"
    assert cli.main(["export", "plant", "--robot", str(ROOT / "robots" / "paper_catenary.toml"), "--out",
                     str(out)]) == 0
    starts = {v.name: v.start for v in read_model_description(str(out)).modelVariables}
    e = _equilibrium(STEEL)
    assert float(starts["linear_density[3]"]) == STEEL
    np.testing.assert_allclose([float(starts[k]) for k in POSE0], e.pose, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose([float(starts[k]) for k in REST], e.rest_lengths, rtol=1e-12)


def test_the_papers_move_through_winches_and_catenary_cables() -> None:
    """scenarios/catenary_damped.toml: the sway-damping law (its model: straight massless cables) through
    drives and winches on steel catenaries reaches the end within a millimetre and damps the sway."""
    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "catenary_damped.toml")
    results = simulate(sc)
    assert results.status == "completed", results.reason
    error = np.linalg.norm(results.stack(["plant.x", "plant.y", "plant.z"])[-1] - np.array(sc.end[:3]))
    hold = results.time >= sc.stop_time - 5.0
    sway = max(np.ptp(results["plant.alpha"][hold]), np.ptp(results["plant.beta"][hold])) / 2
    sags = results.stack([f"plant.sag[{i}]" for i in range(1, N + 1)])
    print(f"\ncatenary_damped: final error {error * 1e3:.3f} mm, sway over the last 5 s {np.degrees(sway):.2e} deg, "
          f"largest sags {np.round(sags.max(axis=0) * 1e3, 1)} mm")
    assert error < 1e-3 and np.degrees(sway) < 0.05
    assert sags.max() > 0.01  # the catenaries are in the loop (cable 3 sags by centimetres)
    tensions = results.stack([f"plant.tension[{i}]" for i in range(1, N + 1)])
    assert tensions.min() >= 1.0 and tensions.max() <= 500.0
