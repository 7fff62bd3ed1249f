"""The plant FMU cdpr_plant as an FMI 2.0 component: archive and model description, exported symbols, and
its physics and time semantics through the Co-Simulation and Model Exchange interfaces.

The bare plant's equilibrium under constant tensions is unstable (docs/model.md): runs that must stay at rest
start exactly at the default (equilibrium) start values and stay short.
"""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess
import sys
import textwrap
import threading
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import fmi2Error, fmi2OK
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
TENSIONS = tuple(f"tension[{i}]" for i in range(1, 5))
LENGTHS = tuple(f"cable_length[{i}]" for i in range(1, 5))
OUTPUTS = STATES + LENGTHS
POSE0 = ("x0", "y0", "z0", "alpha0", "beta0", "gamma0")
GEOMETRY_PARAMETERS = (
    tuple(f"anchor[{i}].{c}" for i in range(1, 5) for c in "xyz")
    + tuple(f"attach[{i}].{c}" for i in range(1, 5) for c in "xyz")
    + ("mass",) + tuple(f"inertia.{c}" for c in ("xx", "yy", "zz", "xy", "xz", "yz")) + ("g",)
)
BROKEN = tuple(f"cable_broken[{i}]" for i in range(1, 5))
PARAMETERS = POSE0 + ("integrator_step",) + GEOMETRY_PARAMETERS + BROKEN
#: the parameters a running plant accepts (the payload and the cable faults of scenario events)
TUNABLE = ("mass",) + tuple(f"inertia.{c}" for c in ("xx", "yy", "zz", "xy", "xz", "yz")) + BROKEN

EXPECTED_UNITS = {
    **{n: "N" for n in TENSIONS},
    **{n: "m" for n in ("x", "y", "z", "x0", "y0", "z0") + LENGTHS},
    **{n: "rad" for n in ("alpha", "beta", "gamma", "alpha0", "beta0", "gamma0")},
    **{n: "m/s" for n in ("vx", "vy", "vz")},
    **{n: "rad/s" for n in ("dalpha", "dbeta", "dgamma")},
    **{f"der({n})": "m/s" for n in ("x", "y", "z")},
    **{f"der({n})": "rad/s" for n in ("alpha", "beta", "gamma")},
    **{f"der({n})": "m/s2" for n in ("vx", "vy", "vz")},
    **{f"der({n})": "rad/s2" for n in ("dalpha", "dbeta", "dgamma")},
    **{n: "m" for n in GEOMETRY_PARAMETERS if n.startswith(("anchor", "attach"))},
    "mass": "kg",
    **{n: "kg.m2" for n in GEOMETRY_PARAMETERS if n.startswith("inertia")},
    "g": "m/s2",
    "integrator_step": "s",
    **{n: "1" for n in BROKEN},
}


def fmi2_api_names() -> set[str]:
    """The 44 FMI 2.0 API function names, as the standard header shipped with FMPy declares them."""
    header = Path(fmpy.__file__).resolve().parent / "c-code" / "fmi2Functions.h"
    names = set(re.findall(r"#define\s+(fmi2\w+)\s+fmi2FullName\(", header.read_text()))
    assert len(names) == 44, f"expected the 44 FMI 2.0 functions in {header}, found {len(names)}"
    return names


# ----------------------------------------------------------------------------------------- archive


def test_fmpy_validation_finds_no_problem(plant):
    assert validate_fmu(str(plant.archive)) == []


def test_shared_library_exports_exactly_the_fmi2_api(plant):
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm (binutils) is not installed")
    out = subprocess.run([nm, "-D", "--defined-only", str(plant.library)], capture_output=True, text=True,
                         check=True).stdout
    symbols = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            symbols[parts[2]] = parts[1]
    expected = fmi2_api_names()
    assert set(symbols) == expected, (
        f"missing: {sorted(expected - set(symbols))}, unexpected exports: {sorted(set(symbols) - expected)}")
    assert all(kind == "T" for kind in symbols.values()), symbols


def test_shared_library_needs_only_libc_and_libm(plant):
    """Exported to other tools, the binary must not drag in libgcc_s, libpython or the build machine's paths."""
    readelf = shutil.which("readelf")
    if readelf is None:
        pytest.skip("readelf (binutils) is not installed")
    out = subprocess.run([readelf, "-d", str(plant.library)], capture_output=True, text=True, check=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", out))
    assert needed <= {"libc.so.6", "libm.so.6"}, needed
    assert "RPATH" not in out and "RUNPATH" not in out


def _source_file_lists(archive: Path) -> dict[str, list[str]]:
    root = ET.fromstring(zipfile.ZipFile(archive).read("modelDescription.xml"))
    lists = {}
    for kind in ("ModelExchange", "CoSimulation"):
        element = root.find(kind)
        assert element is not None, f"no <{kind}> element"
        lists[kind] = [f.get("name") for f in element.findall("SourceFiles/File")]
    return lists


def test_archive_ships_the_sources_listed_in_the_model_description(plant):
    names = set(zipfile.ZipFile(plant.archive).namelist())
    sources = {n[len("sources/"):] for n in names if n.startswith("sources/")}
    lists = _source_file_lists(plant.archive)
    assert lists["ModelExchange"] == lists["CoSimulation"]
    listed = lists["CoSimulation"]
    assert listed, "SourceFiles lists no file"
    assert len(set(listed)) == len(listed)
    assert set(listed) <= sources, f"listed but not shipped: {sorted(set(listed) - sources)}"
    # every shipped C file is listed (an importer compiles exactly the list), and the generated header is there
    assert {s for s in sources if s.endswith(".c")} == set(listed)
    assert "model_vars.h" in sources
    assert f"binaries/{fmpy.platform}/cdpr_plant{fmpy.sharedLibraryExtension}" in names


def test_shipped_sources_rebuild_into_the_same_api(plant, tmp_path):
    """An importer that compiles sources/ (with the standard FMI headers) gets a working library."""
    cc = shutil.which("cc") or shutil.which("gcc")
    nm = shutil.which("nm")
    if cc is None or nm is None:
        pytest.skip("no C compiler / nm")
    sources = plant.unzipdir / "sources"
    listed = _source_file_lists(plant.archive)["CoSimulation"]
    target = tmp_path / "rebuilt.so"
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    result = subprocess.run(
        [cc, "-std=c99", "-O1", "-fPIC", "-shared", "-fvisibility=hidden", f"-I{sources}", f"-I{headers}",
         *(str(sources / n) for n in listed), "-lm", "-o", str(target)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    out = subprocess.run([nm, "-D", "--defined-only", str(target)], capture_output=True, text=True,
                         check=True).stdout
    assert {line.split()[-1] for line in out.splitlines() if line.strip()} == fmi2_api_names()


def test_model_description_interface(plant):
    md = plant.md
    assert md.fmiVersion == "2.0"
    assert md.coSimulation is not None and md.modelExchange is not None
    assert md.coSimulation.modelIdentifier == md.modelExchange.modelIdentifier == "cdpr_plant"
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    for interface in (md.coSimulation, md.modelExchange):
        assert interface.canGetAndSetFMUstate and interface.canSerializeFMUstate
    assert md.numberOfEventIndicators == 0
    by_causality: dict[str, list[str]] = {}
    for v in md.modelVariables:
        by_causality.setdefault(v.causality, []).append(v.name)
    assert by_causality["input"] == list(TENSIONS)
    assert by_causality["output"] == list(OUTPUTS)
    assert set(by_causality["parameter"]) == set(PARAMETERS)
    assert set(by_causality["local"]) == {f"der({s})" for s in STATES}
    assert set(by_causality) == {"input", "output", "parameter", "local"}
    for v in md.modelVariables:
        assert v.type == "Real", v.name
        if v.causality == "parameter":
            assert v.variability == ("tunable" if v.name in TUNABLE else "fixed") and v.start is not None, v.name
        else:
            assert v.variability == "continuous", v.name
    vrs = [v.valueReference for v in md.modelVariables]
    assert len(set(vrs)) == len(vrs), "value references are not unique"
    assert [o.variable.name for o in md.outputs] == list(OUTPUTS)


def test_twelve_states_with_derivatives_in_model_structure(plant):
    derivatives = plant.md.derivatives
    assert len(derivatives) == 12
    assert [d.variable.derivative.name for d in derivatives] == list(STATES)
    assert [d.variable.name for d in derivatives] == [f"der({s})" for s in STATES]
    for d in derivatives:
        assert d.variable.causality == "local" and d.variable.variability == "continuous"
    # the cable lengths depend on the pose only, the other outputs are the states themselves
    for o in plant.md.outputs:
        deps = {d.name for d in o.dependencies}
        if o.variable.name in LENGTHS:
            assert deps == set(STATES[:6]), o.variable.name
        else:
            assert deps == {o.variable.name}, o.variable.name


def test_every_variable_documented_with_unit(plant):
    for v in plant.md.modelVariables:
        assert v.description and v.description.strip(), f"{v.name} has no description"
        assert v.unit, f"{v.name} has no unit"
        assert v.unit == EXPECTED_UNITS[v.name], f"{v.name}: unit {v.unit}, expected {EXPECTED_UNITS[v.name]}"
    assert set(EXPECTED_UNITS) == set(plant.variables)


# ----------------------------------------------------------------------------------------- physics, CS


@pytest.mark.parametrize("start", [
    {},
    {"g": 1.62, "x0": 2.5, "y0": 3.0, "z0": 2.0, "alpha0": 0.2, "beta0": -0.3, "gamma0": 0.7},
], ids=["default-pose", "moon-tilted-yawed"])
def test_free_fall_with_slack_cables(make_instance, plant, start):
    """Zero tensions: the CoM falls with g, nothing else moves (gravity acts at the CoM, rates start at 0)."""
    inst = make_instance()
    inst.initialize({**start, **{n: 0.0 for n in TENSIONS}})
    g = start.get("g", plant.starts["g"])
    pose0 = np.array([start.get(n, plant.starts[n]) for n in POSE0])
    s = inst.states()
    np.testing.assert_array_equal(s, np.r_[pose0, np.zeros(6)])
    h = 1e-3
    fixed = [0, 1, 3, 4, 5]
    worst_z = 0.0
    for k in range(1000):
        inst.step(k * h, h)
        t = (k + 1) * h
        s = inst.states()
        worst_z = max(worst_z, abs(s[2] - (pose0[2] - 0.5 * g * t * t)))
        assert abs(s[2] - (pose0[2] - 0.5 * g * t * t)) <= 1e-9, (t, s[2])
        assert abs(s[8] + g * t) <= 1e-9, (t, s[8])
        np.testing.assert_allclose(s[fixed], pose0[fixed], rtol=0, atol=1e-12)
        np.testing.assert_allclose(s[[6, 7, 9, 10, 11]], 0.0, rtol=0, atol=1e-12)
    assert inst.last_successful_time() == pytest.approx(1.0, abs=1e-12)
    assert inst.warnings() == [] and inst.errors() == []
    print(f"free fall {start or 'default'}: max |z - (z0 - g t^2/2)| = {worst_z:.2e} m")


def test_rest_at_default_equilibrium_for_5_s(make_instance, plant):
    """The default start is the static equilibrium of (1, 1, 1), gamma = 0, under the default tensions."""
    inst = make_instance().initialize()
    s0 = inst.states()
    np.testing.assert_array_equal(s0[:6], plant.start(POSE0))
    np.testing.assert_array_equal(inst.get(TENSIONS), plant.start(TENSIONS))
    h = 1e-3
    drift_pos = drift_ang = drift_rate = 0.0
    for k in range(5000):
        inst.step(k * h, h)
        s = inst.states()
        drift_pos = max(drift_pos, float(np.abs(s[:3] - s0[:3]).max()))
        drift_ang = max(drift_ang, float(np.abs(s[3:6] - s0[3:6]).max()))
        drift_rate = max(drift_rate, float(np.abs(s[6:]).max()))
        assert drift_pos < 1e-9 and drift_ang < 1e-9, (k, s - s0)
    assert drift_rate < 1e-9
    print(f"rest 5 s at h = 1e-3: max drift {drift_pos:.2e} m, {drift_ang:.2e} rad, rates {drift_rate:.2e}")


def _run_cs(make_instance, start: dict, h: float, n: int) -> np.ndarray:
    inst = make_instance().initialize(start)
    out = np.empty((n + 1, 12))
    out[0] = inst.states()
    for k in range(n):
        inst.step(k * h, h)
        out[k + 1] = inst.states()
    inst.free()
    return out


def test_open_loop_equilibrium_is_unstable(make_instance, plant):
    """A 1e-9 m offset of x0 grows (docs/model.md: to about 1e-4 m in 10 s), linearly in the offset."""
    h, n = 1e-2, 1000
    x0 = plant.starts["x0"]
    base = _run_cs(make_instance, {"integrator_step": 1e-3}, h, n)
    # unperturbed: the rounding-level equilibrium residual grows too, but stays far below the offset's effect
    base_drift = np.abs(base[:, :3] - base[0, :3]).max()
    assert base_drift < 1e-9
    one = _run_cs(make_instance, {"integrator_step": 1e-3, "x0": x0 + 1e-9}, h, n)
    two = _run_cs(make_instance, {"integrator_step": 1e-3, "x0": x0 + 2e-9}, h, n)
    offset = one[0, 0] - base[0, 0]
    assert offset == pytest.approx(1e-9, rel=1e-6)
    dev1 = np.linalg.norm(one[:, :3] - base[:, :3], axis=1)
    dev2 = np.linalg.norm(two[:, :3] - base[:, :3], axis=1)
    factor = dev1[-1] / offset
    print(f"instability: a {offset:.3e} m offset in x0 becomes {dev1[-1]:.3e} m after 10 s (factor {factor:.3g}); "
          f"unperturbed run: position drift {base_drift:.2e} m, angle drift "
          f"{np.abs(base[:, 3:6] - base[0, 3:6]).max():.2e} rad")
    assert base_drift < 1e-3 * dev1[-1]
    assert factor >= 10.0
    assert 1e-5 < dev1[-1] < 1e-3  # docs/model.md: "grows to about 1e-4 m in 10 s"
    # a genuine linear instability, not rounding noise: twice the offset, twice the deviation
    assert dev2[-1] / dev1[-1] == pytest.approx(2.0, rel=1e-3)


def test_fmpy_simulate_fmu_cs_and_me_stay_at_rest(plant):
    """FMPy's own drivers (CS fixed step, ME with CVode) run the FMU from the default equilibrium."""
    pose0 = plant.start(POSE0)
    for fmi_type in ("CoSimulation", "ModelExchange"):
        result = fmpy.simulate_fmu(str(plant.archive), fmi_type=fmi_type, stop_time=1.0, output_interval=0.01,
                                   relative_tolerance=1e-10, output=list(STATES))
        assert result["time"][-1] == pytest.approx(1.0)
        pose = np.column_stack([result[n] for n in STATES[:6]])
        assert np.abs(pose - pose0).max() < 1e-9, fmi_type


# ----------------------------------------------------------------------------------------- CS vs ME

H_ZOH = 1e-3
PHASES = np.array([0.0, 0.5, 1.0, 1.5]) * math.pi


def _zoh_tensions(tau0: np.ndarray, k: int) -> np.ndarray:
    """Equilibrium tensions + 5 N sin(2 pi t + phase_i), sampled at t = k H and held over [k H, (k + 1) H)."""
    return tau0 + 5.0 * np.sin(2.0 * math.pi * k * H_ZOH + PHASES)


def test_cs_matches_me_integrated_with_tight_tolerance(make_instance, plant):
    n = 2000  # 2 s
    tau0 = plant.start(TENSIONS)
    cs = make_instance("CS").initialize()
    cs_traj = np.empty((n + 1, 12))
    cs_traj[0] = cs.states()
    for k in range(n):
        cs.set(dict(zip(TENSIONS, _zoh_tensions(tau0, k), strict=True)))
        cs.step(k * H_ZOH, H_ZOH)
        cs_traj[k + 1] = cs.states()

    me = make_instance("ME").initialize()
    me.fmu.enterContinuousTimeMode()
    x = (ctypes.c_double * 12)()
    dx = (ctypes.c_double * 12)()
    me.fmu.getContinuousStates(x, 12)
    s = np.array(x[:])

    def rhs(t, y):
        me.fmu.setTime(t)
        me.fmu.setContinuousStates((ctypes.c_double * 12)(*y), 12)
        me.fmu.getDerivatives(dx, 12)
        return np.array(dx[:])

    me_traj = np.empty((n + 1, 12))
    me_traj[0] = s
    for k in range(n):  # the same zero-order-hold input: integrate each hold interval separately
        me.set(dict(zip(TENSIONS, _zoh_tensions(tau0, k), strict=True)))
        sol = solve_ivp(rhs, (k * H_ZOH, (k + 1) * H_ZOH), s, method="DOP853", rtol=1e-12, atol=1e-14)
        assert sol.success
        s = sol.y[:, -1]
        me_traj[k + 1] = s
    diff = np.abs(cs_traj - me_traj).max(axis=1)
    moved = np.abs(cs_traj[-1] - cs_traj[0]).max()
    print(f"CS (RK4, h = 1e-3) vs ME (DOP853, rtol 1e-12), 2 s: final {diff[-1]:.2e}, max {diff.max():.2e}; "
          f"the state moved by {moved:.3g}")
    assert moved > 0.1  # the input really drives the platform
    assert diff[-1] < 1e-6
    assert diff.max() < 1e-6


# ----------------------------------------------------------------------------------------- FMU state


def _drive(inst, k0: int, n: int, tau0: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """n steps from step index k0 with the ZOH tensions; the outputs after each step."""
    out = np.empty((n, len(OUTPUTS)))
    for j in range(n):
        k = k0 + j
        inst.set(dict(zip(TENSIONS, _zoh_tensions(tau0, k), strict=True)))
        inst.step(k * h, h)
        out[j] = inst.outputs()
    return out


def test_get_set_fmu_state_replays_bit_identically(make_instance, plant):
    tau0 = plant.start(TENSIONS)
    inst = make_instance().initialize()
    _drive(inst, 0, 300, tau0)
    state = inst.fmu.getFMUstate()
    first = _drive(inst, 300, 400, tau0)
    assert inst.last_successful_time() == pytest.approx(0.7)
    inst.fmu.setFMUstate(state)
    assert inst.last_successful_time() == pytest.approx(0.3)
    again = _drive(inst, 300, 400, tau0)
    assert np.array_equal(first, again)
    assert not np.array_equal(first[0], first[-1])
    inst.fmu.freeFMUstate(state)


def test_serialized_state_continues_bit_identically_in_fresh_instance(make_instance, plant):
    tau0 = plant.start(TENSIONS)
    inst = make_instance(name="origin").initialize()
    _drive(inst, 0, 300, tau0)
    blob = inst.serialized_state()
    expected = _drive(inst, 300, 400, tau0)

    fresh = make_instance(name="fresh").initialize()
    fresh.restore(blob)
    assert fresh.last_successful_time() == pytest.approx(0.3)
    assert np.array_equal(_drive(fresh, 300, 400, tau0), expected)


def test_serialized_state_is_position_independent_across_processes(make_instance, plant, tmp_path):
    """The serialized bytes hold no pointers: another process continues from them bit-identically."""
    tau0 = plant.start(TENSIONS)
    inst = make_instance().initialize()
    _drive(inst, 0, 200, tau0)
    state = inst.fmu.getFMUstate()
    (tmp_path / "state.bin").write_bytes(inst.fmu.serializeFMUstate(state))
    inst.fmu.freeFMUstate(state)
    expected = _drive(inst, 200, 100, tau0)
    script = textwrap.dedent(f"""
        import math, sys
        import numpy as np
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave
        md = read_model_description({str(plant.archive)!r})
        vr = {{v.name: v.valueReference for v in md.modelVariables}}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory={str(plant.unzipdir)!r}, modelIdentifier='cdpr_plant',
                        instanceName='other')
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        st = fmu.deSerializeFMUstate(open({str(tmp_path / "state.bin")!r}, 'rb').read())
        fmu.setFMUstate(st)
        tau0 = np.array({tau0.tolist()!r})
        phases = np.array([0.0, 0.5, 1.0, 1.5]) * math.pi
        rows = []
        for k in range(200, 300):
            tau = tau0 + 5.0 * np.sin(2.0 * math.pi * k * 1e-3 + phases)
            fmu.setReal([vr[f'tension[{{i}}]'] for i in range(1, 5)], list(tau))
            fmu.doStep(k * 1e-3, 1e-3)
            rows.append(fmu.getReal([vr[n] for n in {list(OUTPUTS)!r}]))
        np.save(sys.argv[1], np.array(rows))
    """)
    out = tmp_path / "other.npy"
    result = subprocess.run([sys.executable, "-c", script, str(out)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert np.array_equal(np.load(out), expected)


def test_two_instances_do_not_interfere(make_instance, plant):
    tau0 = plant.start(TENSIONS)
    n, h = 500, 1e-3
    inputs = {"a": lambda k: _zoh_tensions(tau0, k), "b": lambda k: tau0 * (1.0 + 0.02 * math.cos(7.0 * k * h))}
    starts = {"a": {}, "b": {"integrator_step": 2.5e-4, "mass": 31.0}}

    def solo(key):
        inst = make_instance(name=f"solo-{key}").initialize(starts[key])
        rows = []
        for k in range(n):
            inst.set(dict(zip(TENSIONS, inputs[key](k), strict=True)))
            inst.step(k * h, h)
            rows.append(inst.outputs())
        inst.free()
        return np.array(rows)

    expected = {key: solo(key) for key in ("a", "b")}
    both = {key: make_instance(name=f"both-{key}").initialize(starts[key]) for key in ("a", "b")}
    rows: dict[str, list] = {"a": [], "b": []}
    for k in range(n):  # interleaved: set both inputs first, then step both, then read both
        for key in ("a", "b"):
            both[key].set(dict(zip(TENSIONS, inputs[key](k), strict=True)))
        for key in ("b", "a"):
            both[key].step(k * h, h)
        for key in ("a", "b"):
            rows[key].append(both[key].outputs())
    for key in ("a", "b"):
        assert np.array_equal(np.array(rows[key]), expected[key]), key
    assert not np.array_equal(expected["a"], expected["b"])


# ----------------------------------------------------------------------------------------- time


@pytest.mark.parametrize("h", [0.0025, 0.0007, 0.01, 1.0 / 3.0 * 1e-2])
def test_do_step_ends_exactly_at_t_plus_h(make_instance, h):
    inst = make_instance().initialize({n: 0.0 for n in TENSIONS})
    assert inst.last_successful_time() == 0.0
    t = 0.0
    for _ in range(37):
        assert inst.do_step_status(t, h) == fmi2OK
        t = t + h
        assert inst.last_successful_time() == t  # exactly the importer's t + h
    # a communication point that is the FMU's time is accepted; the FMU's time is what the importer computed
    assert inst.do_step_status(t, h) == fmi2OK


def test_do_step_with_nonzero_start_time(make_instance, plant):
    inst = make_instance().initialize(start_time=10.0)
    assert inst.last_successful_time() == 10.0
    assert inst.do_step_status(0.0, 1e-3) == fmi2Error  # the FMU is at t = 10
    assert inst.do_step_status(10.0, 1e-3) == fmi2OK
    assert inst.last_successful_time() == 10.0 + 1e-3
    np.testing.assert_allclose(inst.states()[:6], plant.start(POSE0), rtol=0, atol=1e-12)


def test_communication_points_computed_as_k_times_h_are_accepted(make_instance):
    """A master that computes t_k = k h (not by accumulation) differs from the FMU's time by rounding only."""
    inst = make_instance().initialize({n: 0.0 for n in TENSIONS})
    h = 0.1
    mismatches = 0
    for k in range(100):
        t = k * h
        mismatches += t != inst.last_successful_time()
        assert inst.do_step_status(t, h) == fmi2OK, inst.messages()
        assert inst.last_successful_time() == t + h
    assert mismatches > 0  # the case this test is about did occur


def test_initial_values_readable_and_settable_in_initialization_mode(make_instance, plant):
    inst = make_instance()
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    np.testing.assert_array_equal(inst.states(), np.r_[plant.start(POSE0), np.zeros(6)])
    inst.set({"x0": 2.0, "gamma0": 0.25})
    s = inst.states()  # the initial state follows the parameters while in initialization mode
    assert s[0] == 2.0 and s[5] == 0.25
    inst.fmu.exitInitializationMode()
    s = inst.states()
    assert s[0] == 2.0 and s[5] == 0.25


def test_instances_in_parallel_threads_match_solo_runs(make_instance, plant):
    """The C code has no shared mutable state: instances stepped concurrently (ctypes releases the GIL)
    give bit for bit their solo results."""
    tau0 = plant.start(TENSIONS)
    n = 1500
    scales = [1.0 + 0.01 * j for j in range(4)]

    def run(inst, scale, out, j):
        rows = np.empty((n, len(OUTPUTS)))
        for k in range(n):
            inst.set(dict(zip(TENSIONS, scale * _zoh_tensions(tau0, k), strict=True)))
            inst.step(k * 1e-3, 1e-3)
            rows[k] = inst.outputs()
        out[j] = rows

    solo: dict[int, np.ndarray] = {}
    for j, scale in enumerate(scales):
        run(make_instance(name=f"solo{j}").initialize(), scale, solo, j)
    instances = [make_instance(name=f"thread{j}").initialize() for j in range(len(scales))]
    parallel: dict[int, np.ndarray] = {}
    threads = [threading.Thread(target=run, args=(inst, scale, parallel, j))
               for j, (inst, scale) in enumerate(zip(instances, scales, strict=True))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert sorted(parallel) == list(range(len(scales)))
    for j in range(len(scales)):
        assert np.array_equal(parallel[j], solo[j]), j
