"""The exported FMUs and SSP in independent importers: FMPy (CS, ME with CVode, FMI 2.0 and 3.0, SSP) and
OSP libcosim (through libcosimpy, which ships the libcosim binaries).

What is compared with what, and why the numbers are what they are:

- libcosim's fixed-step algorithm (initialization: N = number of simulators rounds of "push inputs, read
  outputs, transfer" in initialization mode; then every step: all simulators step from the same inputs,
  then all connections are transferred) is exactly our ``jacobi`` master (which propagates the connections
  N times before the first step). The only difference is time arithmetic: libcosim passes
  ``currentCommunicationPoint`` = k * 1e6 ns / 1e9, we pass k * H, which differ in the last bit for some k.
- FMPy's ``simulate_ssp`` is Jacobi as well, but it starts every connection at 0.0 (it ignores start values
  and initial outputs), so in the first step the plant gets 0 N and the controller all-zero inputs; and its
  row k holds the values *after* the step from t_k. The matching run of our master is ``jacobi`` with the
  connection values set to 0.0 after initialization; plain ``jacobi`` differs from it by about 0.1-0.5 mm
  and 2 mrad (the 2 ms start-up disturbance, never damped out of the sway).
"""

from __future__ import annotations

import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.build import build_platform_binary
from fmpy.ssp.simulation import simulate_ssp
from fmpy.util import create_zip_archive
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

from cdpr_cosim.fmu.export import export_fmu
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.ssp.write import export_ssp, fmpy_parameter_set
from cdpr_cosim.system import robot_loop

STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
POSE = STATES[:6]
H = 0.001


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The three FMUs exported with their defaults (FMI 2.0), and the plant as FMI 3.0 too."""
    out = tmp_path_factory.mktemp("exported")
    jobs = {inst: (name, out / f"{name}.fmu", "2.0") for inst, name in robot_loop.FMU_NAMES.items()}
    jobs["plant3"] = ("cdpr_plant", out / "cdpr_plant3.fmu", "3.0")
    with ThreadPoolExecutor(max_workers=2) as pool:  # the compiler runs outside the GIL
        paths = list(pool.map(lambda job: export_fmu(*job), jobs.values()))
    return dict(zip(jobs, paths, strict=True))


def _starts(fmu: Path) -> dict[str, float]:
    return {v.name: float(v.start) for v in fmpy.read_model_description(str(fmu)).modelVariables
            if v.start is not None and v.type == "Real"}


# ---------------------------------------------------------------------------------------------- libcosim

def run_libcosim(fmus: dict[str, Path], stop_time: float, names: dict[str, tuple[str, ...]],
                 initial: dict[str, dict[str, float]] | None = None, connect: bool = True) -> dict[str, np.ndarray]:
    """Run the FMUs in libcosim (fixed step H, same-name wiring when ``connect``); ``initial`` sets start
    values. Returns ``"<instance>.<name>"`` -> samples at t_0 .. t_n (n = stop_time / H)."""
    log_output_level(CosimLogLevel.ERROR)
    n = round(stop_time / H)
    ex = CosimExecution.from_step_size(step_size=round(H * 1e9))
    index, variables = {}, {}
    for inst, path in fmus.items():
        index[inst] = ex.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=inst))
        variables[inst] = {v.name: v for v in fmpy.read_model_description(str(path)).modelVariables}
    if connect:
        for dst in fmus:
            for name, var in variables[dst].items():
                if var.causality != "input":
                    continue
                src = [s for s in fmus if s != dst and variables[s].get(name) is not None
                       and variables[s][name].causality == "output"]
                if not src and name.startswith("cable_lost["):
                    continue  # a fault input no FMU drives (a scenario event sets it): at its start, as in ours
                assert len(src) == 1, f"{dst}.{name} has {len(src)} sources"
                status = ex.connect_real_variables(index[src[0]], variables[src[0]][name].valueReference,
                                                   index[dst], var.valueReference)
                assert status == 0, f"libcosim refused {src[0]}.{name} -> {dst}.{name}"  # libcosimc: 0 = success
    for inst, values in (initial or {}).items():
        for name, value in values.items():
            assert ex.real_initial_value(index[inst], variables[inst][name].valueReference, float(value))
    observer = CosimObserver.create_time_series(buffer_size=n + 10)
    ex.add_observer(observer)
    for inst, wanted in names.items():
        for name in wanted:
            assert observer.start_time_series(index[inst], variables[inst][name].valueReference,
                                              CosimVariableType.REAL)
    assert ex.simulate_until(target_time=round(stop_time * 1e9))
    out = {}
    for inst, wanted in names.items():
        for name in wanted:
            vr = variables[inst][name].valueReference
            # libcosimpy trims its sample buffers by counting step numbers equal to 0, which drops one real
            # sample when step 0 is in the range: read step 0 and steps 1..n separately.
            _, steps0, first = observer.time_series_real_samples(index[inst], vr, from_step=0, sample_count=2)
            _, steps, rest = observer.time_series_real_samples(index[inst], vr, from_step=1, sample_count=n)
            assert list(steps0) == [0] and list(steps) == list(range(1, n + 1))
            out[f"{inst}.{name}"] = np.array(list(first) + list(rest))
    return out


def test_libcosim_holds_the_plant_at_its_static_equilibrium(exported: dict[str, Path]) -> None:
    values = run_libcosim({"plant": exported["plant"]}, 1.0, {"plant": STATES}, connect=False)
    starts = _starts(exported["plant"])
    for name in POSE:
        assert len(values[f"plant.{name}"]) == 1001
        assert np.max(np.abs(values[f"plant.{name}"] - starts[f"{name}0"])) < 1e-12, name
    for name in STATES[6:]:
        assert np.max(np.abs(values[f"plant.{name}"])) < 1e-12, name


def test_libcosim_closed_loop_reproduces_our_jacobi_master(exported: dict[str, Path]) -> None:
    """The paper's closed loop, 20 s at H = 1 ms, three exported FMUs connected in libcosim."""
    sc = Scenario(algorithm="jacobi")
    initial = robot_loop.component_parameters(sc, robot_loop.start_equilibrium(sc))
    fmus = {inst: exported[inst] for inst in ("plant", "trajectory", "controller")}
    theirs = run_libcosim(fmus, sc.stop_time, {"plant": POSE}, initial)
    ours = simulate(sc)
    assert ours.status == "completed"
    deviation = {}
    for name in POSE:
        mine = ours.data[:, ours.columns.index(f"plant.{name}")]
        assert mine.shape == theirs[f"plant.{name}"].shape == (20001,)
        deviation[name] = float(np.max(np.abs(mine - theirs[f"plant.{name}"])))
    print(f"libcosim vs our jacobi master, 20 s: max deviation {deviation}")
    assert max(deviation[n] for n in ("x", "y", "z")) < 1e-6
    assert max(deviation[n] for n in ("alpha", "beta", "gamma")) < 1e-6
    # the platform really moved (from (1, 1, 1) to (2, 2, 1.5)): not a comparison of two resting systems
    assert abs(theirs["plant.x"][-1] - 2.0) < 1e-3 and abs(theirs["plant.z"][-1] - 1.5) < 1e-3


@pytest.fixture(scope="module")
def ssp_case(exported: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, Path]:
    """A scenario whose end point differs from the FMUs' defaults, and its exported SSP. The package holds
    the default FMUs (given as files), so the end point reaches the importer only through the parameter
    bindings (resources/trajectory.ssv)."""
    fmus = {inst: exported[inst] for inst in robot_loop.FMU_NAMES}
    sc = Scenario(algorithm="jacobi", stop_time=5.0, end=(1.5, 1.5, 1.2, 0.0), fmus=fmus)
    ssp, _ = export_ssp(sc, tmp_path_factory.mktemp("ssp") / "loop.ssp")
    return sc, ssp


def test_libcosim_runs_the_exported_ssp(ssp_case: tuple[Scenario, Path]) -> None:
    sc, ssp = ssp_case
    n = round(sc.stop_time / H)
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=round(H * 1e9))
    assert ex.num_slaves() == 3
    plant = ex.slave_index_from_instance_name("plant")
    vrs = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
    observer = CosimObserver.create_time_series(buffer_size=n + 10)
    ex.add_observer(observer)
    for name in POSE:
        observer.start_time_series(plant, vrs[name], CosimVariableType.REAL)
    assert ex.simulate_until(target_time=round(sc.stop_time * 1e9))
    ours = simulate(sc)
    for name in POSE:
        _, _, theirs = observer.time_series_real_samples(plant, vrs[name], from_step=1, sample_count=n)
        mine = ours.data[1:, ours.columns.index(f"plant.{name}")]
        assert len(theirs) == n
        assert np.max(np.abs(np.array(theirs) - mine)) < 1e-9, name
        if name == "x":  # the scenario's end point (1.5, ...) came through, not the default (2, 2, 1.5):
            assert 1.12 < theirs[-1] < 1.38  # x_des(5 s) = 1.25 m here, 1.5 m with the default end point


# ---------------------------------------------------------------------------------------------- FMPy

@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
@pytest.mark.parametrize("which", ["plant", "plant3"])
def test_fmpy_holds_the_plant_at_its_static_equilibrium(exported: dict[str, Path], fmi_type: str,
                                                        which: str) -> None:
    extra = {"solver": "CVode"} if fmi_type == "ModelExchange" else {}
    result = simulate_fmu(str(exported[which]), fmi_type=fmi_type, stop_time=1.0, output_interval=0.01,
                          output=list(STATES), **extra)
    starts = _starts(exported["plant"])
    assert result["time"][-1] == pytest.approx(1.0)
    for name in POSE:
        assert np.max(np.abs(result[name] - starts[f"{name}0"])) < 1e-12, name
    for name in STATES[6:]:
        assert np.max(np.abs(result[name])) < 1e-12, name


@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
def test_fmi3_plant_gives_the_fmi2_trajectories(exported: dict[str, Path], fmi_type: str) -> None:
    """Off equilibrium (tension 1 raised by 20 N, mass 32 kg): both versions, in FMPy, same numbers."""
    starts = _starts(exported["plant"])
    tensions = [starts[f"tension[{i}]"] for i in range(1, 5)]
    tensions[0] += 20.0
    extra = {"solver": "CVode", "relative_tolerance": 1e-8} if fmi_type == "ModelExchange" else {}
    common = dict(fmi_type=fmi_type, stop_time=1.0, output_interval=0.001, **extra)
    r2 = simulate_fmu(str(exported["plant"]), output=[*STATES, *(f"cable_length[{i}]" for i in range(1, 5))],
                      start_values={**{f"tension[{i + 1}]": t for i, t in enumerate(tensions)}, "mass": 32.0},
                      **common)
    r3 = simulate_fmu(str(exported["plant3"]), output=[*STATES, "cable_length"],
                      start_values={"tension": tensions, "mass": 32.0}, **common)
    assert len(r2) == len(r3) == 1001
    deviation = max(float(np.max(np.abs(r2[n] - r3[n]))) for n in STATES)
    lengths = np.column_stack([r2[f"cable_length[{i}]"] for i in range(1, 5)])
    deviation = max(deviation, float(np.max(np.abs(lengths - r3["cable_length"]))))
    print(f"FMI 3.0 vs FMI 2.0 plant ({fmi_type}): max deviation {deviation}")
    assert deviation == 0.0  # the same C model, the same arithmetic: bit-identical
    assert abs(r2["z"][-1] - r2["z"][0]) > 1e-3  # it moved


def _zero_start_jacobi(sc: Scenario):  # noqa: ANN202
    """Our jacobi master with every connection at 0.0 for the first step, as fmpy.ssp starts."""
    cosim = robot_loop.build(sc)
    try:
        cosim.initialize()
        cosim.plan.y[:] = 0.0  # the outputs the first step's inputs are taken from
        return cosim.run()
    finally:
        cosim.close()


def test_fmpy_simulate_ssp_matches_our_master(ssp_case: tuple[Scenario, Path]) -> None:
    sc, ssp = ssp_case
    theirs = simulate_ssp(str(ssp), stop_time=sc.stop_time, step_size=sc.step, parameter_set=fmpy_parameter_set(ssp))
    ours = _zero_start_jacobi(sc)
    plain = simulate(sc)
    n = round(sc.stop_time / sc.step)
    # fmpy's loop runs while time < stop_time with time += step, so it takes one step more here; its row k is
    # the state after the step from t_k, our row k + 1
    assert len(theirs) >= n and len(ours.time) == n + 1
    deviation, startup = {}, {}
    for name in POSE:
        mine = ours.data[1:, ours.columns.index(f"plant.{name}")]
        deviation[name] = float(np.max(np.abs(theirs[f"plant.{name}"][:n] - mine)))
        startup[name] = float(np.max(np.abs(plain.data[1:, plain.columns.index(f"plant.{name}")] - mine)))
    print(f"fmpy simulate_ssp vs our jacobi with zero-started connections, 5 s: {deviation}")
    print(f"effect of fmpy's zero start (vs plain jacobi): {startup}")
    assert max(deviation.values()) < 1e-9
    assert max(startup[n] for n in ("x", "y", "z")) > 1e-5  # the zero start is a real, visible difference


# ---------------------------------------------------------------------------------------------- rebuild

def _rebuild(fmu: Path, out: Path, work: Path) -> Path:
    unzipdir = work / "unzipped"
    fmpy.extract(str(fmu), str(unzipdir))
    binaries = sorted(unzipdir.glob("binaries/*/*.so"))
    assert binaries
    for binary in binaries:
        binary.unlink()
    build_platform_binary(str(unzipdir), build_dir=None)  # CMake, FMPy's own CMakeLists, -O3 Release
    assert [b.relative_to(unzipdir) for b in sorted(unzipdir.glob("binaries/*/*.so"))] == \
        [b.relative_to(unzipdir) for b in binaries]
    create_zip_archive(str(out), str(unzipdir))
    shutil.rmtree(unzipdir)
    return out


@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_rebuilt_from_sources_gives_the_same_closed_loop(exported: dict[str, Path], tmp_path: Path) -> None:
    rebuilt = _rebuild(exported["plant"], tmp_path / "cdpr_plant.fmu", tmp_path)
    runs = {}
    for label, plant in (("exported", exported["plant"]), ("rebuilt", rebuilt)):
        sc = Scenario(algorithm="gauss-seidel", stop_time=3.0, fmus={"plant": plant})
        res = simulate(sc)
        assert res.status == "completed"
        runs[label] = res
    a, b = runs["exported"], runs["rebuilt"]
    deviation = float(np.max(np.abs(a.data - b.data)))
    print(f"rebuilt (CMake) vs exported (cc -O3) plant, closed loop 3 s: max deviation {deviation}")
    assert np.array_equal(a.data, b.data)  # bit-identical
    assert np.max(np.abs(a.data[:, a.columns.index("plant.x")] - 1.0)) > 1e-3


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_fmi3_plant_rebuilt_from_its_build_description(exported: dict[str, Path], tmp_path: Path) -> None:
    rebuilt = _rebuild(exported["plant3"], tmp_path / "cdpr_plant3.fmu", tmp_path)
    assert fmpy.read_model_description(str(rebuilt)).buildConfigurations[0].sourceFileSets[0].language == "C99"
    common = dict(stop_time=1.0, output_interval=0.001, output=list(STATES), start_values={"mass": 31.0})
    a = simulate_fmu(str(exported["plant3"]), **common)
    b = simulate_fmu(str(rebuilt), **common)
    assert max(float(np.max(np.abs(a[n] - b[n]))) for n in STATES) == 0.0
    assert abs(a["z"][-1] - a["z"][0]) > 1e-3


@pytest.mark.slow
def test_fmpy_simulate_ssp_matches_our_master_over_20_s(exported: dict[str, Path], tmp_path: Path) -> None:
    """The paper's scenario over its whole horizon (about 10 s of FMPy's Python loop)."""
    sc = Scenario(algorithm="jacobi", fmus={inst: exported[inst] for inst in robot_loop.FMU_NAMES})
    ssp, _ = export_ssp(sc, tmp_path / "paper.ssp")
    theirs = simulate_ssp(str(ssp), stop_time=sc.stop_time, step_size=sc.step, parameter_set=fmpy_parameter_set(ssp))
    ours = _zero_start_jacobi(sc)
    n = round(sc.stop_time / sc.step)
    deviation = {name: float(np.max(np.abs(theirs[f"plant.{name}"][:n]
                                           - ours.data[1:, ours.columns.index(f"plant.{name}")]))) for name in POSE}
    print(f"fmpy simulate_ssp vs our zero-started jacobi, 20 s: {deviation}")
    assert max(deviation.values()) < 1e-9
