"""The elastic-cable plant FMU cdpr_plant_elastic (fmus/plant_elastic, docs/elastic_cables.md): energy conservation
against the RK4 step, the rigid limit against the rigid plant cdpr_plant, the C code against the NumPy reference
(cdpr_cosim.model.elastic), the default start at rest, a slack free fall, the sign of dL/dt and unilateral
cables, FMI 3.0 against FMI 2.0, FMU states, refused parameters and inputs, registration and export."""

from __future__ import annotations

import ctypes
import math
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import FMI2_DISCARD, FMI2_ERROR, FMI2_OK, STATE_NAMES, Instance, PlantFMU, extracted_fmu
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cdpr_cosim import cli
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.fmu.catalog import EXPORT_TARGETS, FMU_NAMES, INSTANCES, SOURCE_DIRS
from cdpr_cosim.model import elastic as el
from cdpr_cosim.model.dynamics import cable_lengths
from cdpr_cosim.model.geometry import preset

N = 4
REST = tuple(f"rest_length[{i}]" for i in range(1, N + 1))
RATE = tuple(f"rest_length_rate[{i}]" for i in range(1, N + 1))
TENSION = tuple(f"tension[{i}]" for i in range(1, N + 1))
LENGTH = tuple(f"cable_length[{i}]" for i in range(1, N + 1))
STIFF = tuple(f"stiffness[{i}]" for i in range(1, N + 1))
DAMP = tuple(f"damping[{i}]" for i in range(1, N + 1))
OUTPUTS = STATE_NAMES + TENSION + LENGTH
GEOM = preset()


@pytest.fixture(scope="module")
def elastic(tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    return extracted_fmu("cdpr_plant_elastic", tmp_path_factory)


@pytest.fixture(scope="module")
def rigid(tmp_path_factory: pytest.TempPathFactory) -> PlantFMU:
    return extracted_fmu("cdpr_plant", tmp_path_factory)


@pytest.fixture
def make(elastic: PlantFMU, instances):  # noqa: ANN001
    return lambda fmu=None, name="elastic", kind="CS": instances(fmu or elastic, name=name, kind=kind)


def _drive(inst: Instance, l0: np.ndarray, l0d: np.ndarray, h: float, names: tuple[str, ...] = OUTPUTS
           ) -> np.ndarray:
    """Rows of ``names``: at the start, then after each step (rest lengths and rates set before it)."""
    rows = [inst.get(names)]
    for k in range(len(l0)):
        inst.set({**dict(zip(REST, l0[k], strict=True)), **dict(zip(RATE, l0d[k], strict=True))})
        inst.step(k * h, h)
        rows.append(inst.get(names))
    return np.array(rows)


def _winch_profile(elastic: PlantFMU, n: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Rest lengths wound in and out by up to 4 mm at 0.7 .. 1.3 Hz around the defaults, with their exact rates."""
    t = h * np.arange(n)[:, None]
    w = 2 * np.pi * np.array([0.7, 0.9, 1.1, 1.3])
    return (elastic.start(REST) + 0.004 * np.sin(w * t + np.arange(N)), 0.004 * w * np.cos(w * t + np.arange(N)))


# ---------------------------------------------------------------------------------------------- registration

def test_registered_beside_the_closed_loop_not_in_it() -> None:
    assert SOURCE_DIRS["cdpr_plant_elastic"] == "plant_elastic"
    assert EXPORT_TARGETS["plant_elastic"] == "cdpr_plant_elastic"
    assert INSTANCES == ("plant", "controller", "trajectory") and "cdpr_plant_elastic" not in FMU_NAMES.values()


def test_fmpy_validation_and_the_interface(elastic: PlantFMU) -> None:
    for path in (elastic.archive, fmu_path("cdpr_plant_elastic", fmi_version="3.0")):
        assert validate_fmu(str(path)) == [], path
    units = {v.name: v.unit for v in elastic.md.modelVariables}
    assert units["stiffness[1]"] == "N" and units["damping[4]"] == "N.s" and units["rest_length_rate[2]"] == "m/s"
    assert elastic.md.modelExchange is not None
    causality = {v.name: v.causality for v in elastic.md.modelVariables}
    assert {causality[n] for n in REST + RATE} == {"input"} and {causality[n] for n in TENSION} == {"output"}


# ---------------------------------------------------------------------------------------------- 1. energy

def test_energy_is_conserved_to_the_order_of_rk4(make) -> None:
    """D = 0, rest lengths held: the energy's largest departure over 3 s against the RK4 step. The start pose is
    moved by (0.1, 0, 0.05) mm, which keeps every cable taut (the smallest static stretch, cable 3's, is 0.3 mm;
    a 5 mm move slackens cables and the kinks of the tension law cost RK4 its order, docs/elastic_cables.md)."""
    cables = el.Cables.uniform(N, 1e6, 0.0)
    h = 0.01
    drift = {}
    for n in (4, 8, 16, 32):
        inst = make(name=f"energy{n}").initialize({**dict.fromkeys(DAMP, 0.0), "x0": 1.0001,
                                                   "z0": 1.00005, "integrator_step": h / n})
        l0 = inst.get(REST)
        energies, elastic_energy = [], []
        for k in range(300):
            s = inst.get(STATE_NAMES)
            energies.append(el.total_energy(GEOM, cables, s, l0))
            elastic_energy.append(el.elastic_energy(cables, cable_lengths(GEOM, s[:6]), l0))
            assert inst.get(TENSION).min() > 0.0  # taut throughout: the smooth case
            inst.step(k * h, h)
        drift[h / n] = max(abs(e - energies[0]) for e in energies)
    swing = max(elastic_energy) - min(elastic_energy)
    steps = sorted(drift, reverse=True)
    orders = [math.log2(drift[a] / drift[b]) for a, b in zip(steps, steps[1:], strict=False)]
    table = "\n".join(f"  dt = {dt:.3e} s: |E - E0| max = {drift[dt]:.3e} J" for dt in steps)
    print(f"\nenergy drift (exchanged elastic energy {swing:.3e} J):\n{table}\n  orders {np.round(orders, 2)}")
    assert all(o > 3.5 for o in orders[1:]), (table, orders)  # at least RK4's dt^4 (5 is measured)
    assert drift[steps[-1]] < 1e-4 * swing


# ---------------------------------------------------------------------------------------------- 2. rigid limit

def test_rigid_limit(make, rigid: PlantFMU) -> None:
    """The rigid plant under the equilibrium tensions plus 2 N at 1.5 Hz for 0.5 s; the elastic plant driven by
    l0 = L EA / (EA + T) of the rigid run (secant rates over each step) converges to it as EA grows. Above the
    floor of the rest lengths' linear interpolation (~ h^2, 9e-11 m at h = 5e-5 s) the difference shrinks about
    as 1/EA^2: the rest lengths cancel the static stretch, only its dynamic part is left."""
    h, n = 5e-5, 10000
    t = h * np.arange(n + 1)[:, None]
    tension = rigid.start(TENSION) + 2.0 * np.sin(2 * np.pi * 1.5 * t + np.arange(N))
    inst = make(rigid, "rigid").initialize()
    rows = [inst.get(STATE_NAMES + LENGTH)]
    for k in range(n):
        inst.set(dict(zip(TENSION, tension[k], strict=True)))
        inst.step(k * h, h)
        rows.append(inst.get(STATE_NAMES + LENGTH))
    ref = np.array(rows)
    chords = ref[:, 12:]
    diff = {}
    for EA in (1e5, 1e6, 1e7, 1e8, 1e9):
        start = chords[:-1] * EA / (EA + tension[:-1])
        end = chords[1:] * EA / (EA + tension[:-1])
        e = make(name=f"EA{EA:g}").initialize({**dict.fromkeys(STIFF, EA), "integrator_step": 1e-5})
        out = _drive(e, start, (end - start) / h, h, STATE_NAMES)
        diff[EA] = (np.abs(out[:, :3] - ref[:, :3]).max(), np.abs(out[:, 3:6] - ref[:, 3:6]).max())
    table = "\n".join(f"  EA = {k:.0e} N: position {p:.3e} m, angles {a:.3e} rad" for k, (p, a) in diff.items())
    print(f"\nrigid limit:\n{table}")
    assert diff[1e5][0] / diff[1e6][0] > 10 and diff[1e6][0] / diff[1e7][0] > 10, table  # at least ~ 1/EA
    assert max(diff[1e8][0], diff[1e9][0]) < 3e-10, table  # the interpolation floor, not a divergence


# ---------------------------------------------------------------------------------------------- 3. C = NumPy

def test_c_matches_the_numpy_reference(make, elastic: PlantFMU) -> None:
    h, n = 1e-3, 1500
    l0, l0d = _winch_profile(elastic, n, h)
    params = {**dict(zip(STIFF, (8e5, 1e6, 1.2e6, 9e5), strict=True)), **dict(zip(DAMP, (1500.0, 2000.0,
              2500.0, 1000.0), strict=True)), "integrator_step": 4e-4}
    out = _drive(make().initialize(params), l0, l0d, h)
    cables = el.Cables(np.array([8e5, 1e6, 1.2e6, 9e5]), np.array([1500.0, 2000.0, 2500.0, 1000.0]))
    states = el.simulate(GEOM, cables, out[0, :12], h, l0, l0d, 4e-4)
    assert np.abs(states[:, :3] - states[0, :3]).max() > 1e-3  # the platform moves by millimetres
    scale = np.abs(states - states[0]).max(axis=0)  # each state's excursion
    rel = np.abs(out[1:, :12] - states).max(axis=0) / scale
    # the reported tensions: of the state after each step with the rest lengths extrapolated to its end
    L, Ld = zip(*(el.cable_length_rates(GEOM, s[:6], s[6:]) for s in states), strict=True)
    tau = el.tensions(cables, np.array(L), np.array(Ld), l0 + l0d * h, l0d)
    rel_tau = np.abs(out[1:, 12:16] - tau).max() / tau.max()
    print(f"\nC vs NumPy: states {rel.max():.2e} of their excursion, tensions {rel_tau:.2e} of the largest")
    assert rel.max() < 1e-11 and rel_tau < 1e-11, (rel, rel_tau)  # 1.0e-12 and 6.8e-13 measured
    np.testing.assert_allclose(out[1:, 16:], np.array(L), rtol=1e-12)


def test_model_exchange_derivatives_match_the_numpy_state_rate(make, elastic: PlantFMU) -> None:
    inst = make(kind="ME")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    inst.fmu.enterContinuousTimeMode()
    state = elastic.start(("x0", "y0", "z0", "alpha0", "beta0", "gamma0")).tolist() + [0.01, -0.02, 0.03, 0.1,
                                                                                        -0.05, 0.02]
    l0, l0d = elastic.start(REST) - 2e-4, np.array([0.01, -0.02, 0.0, 0.005])
    inst.fmu.setContinuousStates((ctypes.c_double * 12)(*state), 12)
    inst.set({**dict(zip(REST, l0, strict=True)), **dict(zip(RATE, l0d, strict=True))})
    derivatives = (ctypes.c_double * 12)()
    assert inst.fmu.getDerivatives(derivatives, 12) == FMI2_OK
    got = np.array(derivatives[:])
    want = el.state_rate(GEOM, el.Cables.uniform(N, 1e6, 2000.0), state, l0, l0d)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


# ---------------------------------------------------------------------------------------------- 4, 5, 6

def test_the_default_start_holds_still(make, rigid: PlantFMU) -> None:
    """The default rest lengths EA L / (EA + T) pull the rigid plant's static-equilibrium tensions T at the start
    pose, so that the platform stays there."""
    inst = make().initialize()
    out = _drive(inst, np.tile(inst.get(REST), (2000, 1)), np.zeros((2000, N)), 1e-3, STATE_NAMES + TENSION)
    drift = np.abs(out[:, :6] - out[0, :6]).max()
    print(f"\nat rest: pose drift {drift:.2e} over 2 s")
    assert drift < 1e-9
    np.testing.assert_allclose(out[0, 12:], rigid.start(TENSION), rtol=1e-9)
    np.testing.assert_allclose(out[-1, 12:], rigid.start(TENSION), rtol=1e-9)


def test_a_slack_robot_falls_freely_until_a_cable_is_taut(make, elastic: PlantFMU) -> None:
    """Rest lengths 1.4 times the start chords: no tension, z(t) = z0 - g t^2 / 2 exactly (RK4 integrates a
    quadratic exactly) until the chord of cable 1 exceeds its rest length; then it pulls (it snaps taut at 4.5
    m/s: the platform bounces, and while the cable shortens faster than its damping allows it pulls nothing)."""
    h = 1e-3
    chords = make(name="probe").initialize().get(LENGTH)
    inst = make().initialize({n: 1.4 * v for n, v in zip(REST, chords, strict=True)})
    z0, rest = inst.get(["z"])[0], inst.get(REST)
    t, taut_at, pulled = 0.0, None, False
    for k in range(700):
        lengths, tension, z = inst.get(LENGTH), inst.get(TENSION), inst.get(["z"])[0]
        slack = lengths <= rest
        assert (tension[slack] == 0.0).all() and (tension >= 0.0).all()
        if taut_at is None and slack.all():
            assert abs(z - (z0 - GEOM.g * t * t / 2)) < 1e-12, (t, z)
            assert (inst.get(STATE_NAMES)[[0, 1, 3, 4, 5]] == elastic.start(("x0", "y0", "alpha0", "beta0",
                                                                             "gamma0"))).all()
        elif taut_at is None:
            taut_at = t
            assert slack.tolist() == [False, True, True, True] and tension[0] > 0.0  # the shortest cable first
        pulled |= bool(tension.max() > 0.0)
        inst.step(t, h)
        t = (k + 1) * h
    print(f"\nfree fall: cable 1 taut at t = {taut_at} s")
    assert taut_at is not None and 0.3 < taut_at < 0.7 and pulled, taut_at


def test_length_rate_sign_against_finite_differences(make) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):  # the NumPy function
        X = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]) + rng.normal(0, 0.1, 6)
        Xd = rng.normal(0, 0.5, 6)
        e = 1e-6
        fd = (cable_lengths(GEOM, X + e * Xd) - cable_lengths(GEOM, X - e * Xd)) / (2 * e)
        np.testing.assert_allclose(el.cable_length_rates(GEOM, X, Xd)[1], fd, rtol=1e-7, atol=1e-9)
    # the C function, recovered from the reported tension: T l0 = EA (L - l0) + D (dL/dt - dl0/dt)
    inst = make().initialize({"x0": 1.0005, "integrator_step": 1e-5})  # taut cables, the platform sways
    h = 2e-5
    for k in range(200):
        inst.step(k * h, h)
    before = inst.get(LENGTH + TENSION)
    inst.step(200 * h, h)
    after = inst.get(LENGTH + TENSION)
    inst.step(201 * h, h)
    later = inst.get(LENGTH)
    l0 = inst.get(REST)
    rate_c = (after[4:] * l0 - 1e6 * (after[:4] - l0)) / 2000.0
    fd = (later - before[:4]) / (2 * h)
    assert np.abs(fd).min() > 1e-4  # every cable moves
    np.testing.assert_allclose(rate_c, fd, rtol=1e-3)


def test_a_cable_pushed_slack_pulls_nothing(make) -> None:
    inst = make().initialize()
    lengths = inst.get(LENGTH)
    inst.set({"rest_length[2]": lengths[1] + 1e-3})
    tension = inst.get(TENSION)
    assert tension[1] == 0.0 and (tension[[0, 2, 3]] > 0.0).all()
    # a taut cable shortening fast: the damped expression is negative, the cable pulls nothing (not a push)
    inst.set({"rest_length[2]": lengths[1] - 1e-6, "rest_length_rate[2]": 1.0})  # l0 grows at 1 m/s: D term -2000/l0
    assert inst.get(TENSION)[1] == 0.0


# ---------------------------------------------------------------------------------------------- 7. FMI

def test_fmi3_gives_the_fmi2_trajectory_bit_for_bit(make, elastic: PlantFMU, tmp_path: Path) -> None:
    from fmpy.fmi3 import FMU3Slave

    h, n = 1e-3, 600
    l0, l0d = _winch_profile(elastic, n, h)
    fmi2 = _drive(make().initialize(), l0, l0d, h)
    path = fmu_path("cdpr_plant_elastic", fmi_version="3.0")
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0"
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path), str(tmp_path / "u")),
                    modelIdentifier="cdpr_plant_elastic", instanceName="elastic3")
    fmu.instantiate()
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        scalars = [v for v in (vr["x"], vr["y"], vr["z"], vr["alpha"], vr["beta"], vr["gamma"], vr["vx"], vr["vy"],
                                vr["vz"], vr["dalpha"], vr["dbeta"], vr["dgamma"])]
        rows = [fmu.getFloat64(scalars) + fmu.getFloat64([vr["tension"]], 4) + fmu.getFloat64([vr["cable_length"]], 4)]
        for k in range(n):
            fmu.setFloat64([vr["rest_length"], vr["rest_length_rate"]], [*l0[k], *l0d[k]])
            fmu.doStep(k * h, h)
            rows.append(fmu.getFloat64(scalars) + fmu.getFloat64([vr["tension"]], 4)
                        + fmu.getFloat64([vr["cable_length"]], 4))
    finally:
        fmu.terminate()
        fmu.freeInstance()
    assert np.array(rows).tobytes() == fmi2.tobytes()


def test_fmu_state_round_trip_continues_bit_for_bit(make, elastic: PlantFMU) -> None:
    h = 1e-3
    l0, l0d = _winch_profile(elastic, 400, h)
    straight = _drive(make(name="straight").initialize(), l0, l0d, h)
    inst = make(name="saved").initialize()
    _drive(inst, l0[:200], l0d[:200], h)
    blob = inst.serialized_state()
    rest = [(l0[200 + k], l0d[200 + k]) for k in range(200)]

    def cont(i: Instance) -> np.ndarray:
        rows = []
        for k, (a, b) in enumerate(rest):
            i.set({**dict(zip(REST, a, strict=True)), **dict(zip(RATE, b, strict=True))})
            i.step((200 + k) * h, h)
            rows.append(i.get(OUTPUTS))
        return np.array(rows)

    first = cont(inst)
    inst.restore(blob)
    second = cont(inst)
    other = make(name="other").initialize()
    other.restore(blob)
    assert first.tobytes() == straight[201:].tobytes() == second.tobytes() == cont(other).tobytes()


BAD = [("stiffness[2]", 0.0), ("stiffness[1]", -1e6), ("damping[3]", -1.0), ("rest_length[4]", 0.0),
       ("rest_length[1]", -2.0), ("integrator_step", 0.0)]


@pytest.mark.parametrize(("name", "value"), BAD)
def test_bad_parameter_is_refused_naming_it(make, elastic: PlantFMU, name: str, value: float) -> None:
    inst = make()
    assert inst.exit_initialization_status({name: value}) == FMI2_ERROR
    errors = inst.errors()
    assert len(errors) == 1 and f"'{name}'" in errors[0].message, inst.messages()
    inst.set({name: elastic.starts[name]})  # corrected, the same instance initializes
    assert inst.raw("fmi2ExitInitializationMode") == FMI2_OK
    inst.step(0.0, 1e-3)


def test_a_step_too_long_for_the_stiffness_is_warned_about(make) -> None:
    inst = make().initialize({**dict.fromkeys(STIFF, 1e9)})  # fastest mode ~ 1.3e4 rad/s, RK4 step 1 ms
    assert any("RK4 may be unstable" in w.message for w in inst.warnings()), inst.messages()
    fine = make(name="fine").initialize({**dict.fromkeys(STIFF, 1e9), "integrator_step": 1e-4})
    assert not fine.warnings() and not make(name="defaults").initialize().warnings()


def test_non_finite_values_are_refused(make) -> None:
    inst = make()
    for name in ("stiffness[1]", "damping[2]", "rest_length[3]", "rest_length_rate[4]"):
        for value in (math.inf, math.nan):
            assert inst.set_real_status({name: value}) == FMI2_ERROR
            assert f"'{name}'" in inst.errors()[-1].message


def test_a_non_positive_rest_length_input_is_discarded_not_a_crash(make) -> None:
    inst = make().initialize()
    out = _drive(inst, np.tile(inst.get(REST), (5, 1)), np.zeros((5, N)), 1e-3)
    inst.set({"rest_length[3]": -0.5})
    assert any("rest_length[3]" in w.message for w in inst.warnings())
    assert inst.do_step_status(5e-3, 1e-3) == FMI2_DISCARD
    assert np.isfinite(inst.get(OUTPUTS)).all() and inst.get(TENSION)[2] == 0.0
    np.testing.assert_array_equal(inst.get(STATE_NAMES), out[-1, :12])
    # a rate that takes a rest length through zero within the step: discarded too (a fresh instance: after a
    # discarded step an FMI 2.0 instance only answers getters, StepFailed)
    inst = make(name="rate").initialize()
    inst.set({"rest_length[3]": 1e-4, "rest_length_rate[3]": -1.0})
    assert inst.do_step_status(0.0, 1e-3) == FMI2_DISCARD
    assert any("not > 0 within it" in m for m in inst.messages())


def test_export_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for version in ("2.0", "3.0"):
        out = tmp_path / f"elastic{version[0]}.fmu"
        assert cli.main(["export", "plant_elastic", "--out", str(out), "--fmi", version, "--param",
                         "stiffness[1]=2e6"]) == 0
        assert validate_fmu(str(out)) == []
        page = zipfile.ZipFile(out).read("documentation/index.html").decode()
        assert "Kelvin-Voigt" in page and "straight and rigid" not in page  # its own cable convention
        starts = {v.name: v.start for v in read_model_description(str(out)).modelVariables}
        if version == "2.0":  # the rest length follows the baked-in stiffness: EA L / (EA + T)
            assert float(starts["stiffness[1]"]) == 2e6
            L = cable_lengths(GEOM, [float(starts[n]) for n in ("x0", "y0", "z0", "alpha0", "beta0", "gamma0")])[0]
            rigid = read_model_description(str(fmu_path("cdpr_plant"))).modelVariables
            T = float(next(v.start for v in rigid if v.name == "tension[1]"))
            assert float(starts["rest_length[1]"]) == pytest.approx(2e6 * L / (2e6 + T), rel=1e-15)
    capsys.readouterr()
    bad = tmp_path / "bad.fmu"
    assert cli.main(["export", "plant_elastic", "--out", str(bad), "--param", "damping[1]=-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damping[1]" in err[0], err
    assert not bad.exists()
