"""A master for any FMU: FMI 3.0 Co-Simulation components beside FMI 2.0 ones (arrays, getters and setters,
doStep's out-arguments, FMU states), in both engines; refused archives (version, interface)."""

from __future__ import annotations

import shutil
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.component3 import Fmi3Slave
from cdpr_cosim.cosim.loading import FmuInterfaceError, open_component
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.schema import NoiseEntry, Scenario
from cdpr_cosim.system import robot_loop

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
NAMES = {"plant": "cdpr_plant", "controller": "cdpr_controller", "trajectory": "cdpr_trajectory"}


@pytest.fixture(scope="module")
def fmi3() -> dict[str, Path]:
    """The project's three FMUs as FMI 3.0 archives (what ``cdpr-cosim export ... --fmi 3.0`` builds)."""
    return {inst: fmu_path(name, fmi_version="3.0") for inst, name in NAMES.items()}


@pytest.fixture(scope="module")
def short() -> Scenario:
    """The paper's nominal move, cut to 2 s (the start of the move, where every signal changes)."""
    return replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=2.0)


def _run(sc: Scenario):
    results = simulate(sc)
    assert results.status == "completed", results.reason
    return results


def _same(a, b) -> None:
    assert a.columns == b.columns
    assert a.data.shape == b.data.shape and a.data.tobytes() == b.data.tobytes()


@pytest.mark.parametrize("engine", ["native", "python"])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_fmi3_closed_loop_equals_fmi2_bit_for_bit(fmi3: dict, short: Scenario, engine: str, algorithm: str) -> None:
    sc2 = replace(short, algorithm=algorithm, engine=engine)
    ref = _run(sc2)
    res = _run(replace(sc2, fmus=dict(fmi3)))
    assert res.info.engine == engine
    _same(ref, res)


@pytest.mark.parametrize("engine", ["native", "python"])
def test_mixed_versions_and_noise_on_an_fmi3_array_input(fmi3: dict, short: Scenario, engine: str) -> None:
    """An FMI 3.0 plant between FMI 2.0 controller and trajectory, with noise on its tension array (a gathered
    set of the whole array): the FMI 2.0 run, bit for bit."""
    sc2 = replace(short, engine=engine, noise=[NoiseEntry(("plant.tension",), 0.001, 0.001, None)])
    _same(_run(sc2), _run(replace(sc2, fmus={"plant": fmi3["plant"]})))
    _same(_run(sc2), _run(replace(sc2, fmus={"controller": fmi3["controller"], "trajectory": fmi3["trajectory"]})))


def test_fmi3_retry_uses_fmu_states(fmi3: dict, short: Scenario) -> None:
    """on_discard = "retry" saves and restores FMI 3.0 FMU states every step: same results as FMI 2.0."""
    sc2 = replace(short, stop_time=0.5, on_discard="retry", engine="python")
    _same(_run(sc2), _run(replace(sc2, fmus=dict(fmi3))))


def test_fmi3_array_elements_partial_get_and_set(fmi3: dict) -> None:
    """A block of some elements of an array reads them; a set of some elements leaves the others as they were;
    an N x 3 array's elements answer to their FMI 2.0 names too."""
    plant = open_component("plant", fmi3["plant"])
    try:
        assert isinstance(plant, Fmi3Slave) and plant.fmi_version == "3.0"
        assert plant.variable("anchor[2].z") is plant.variable("anchor[2][3]")
        plant.set_parameters({"anchor[2].z": 3.1})
        plant.initialize(0.0, None)
        anchor = plant.io_block(["anchor[2][3]", "anchor[1][1]"])
        assert anchor.get() == 0 and anchor.values[0] == 3.1
        before = plant.io_block([f"tension[{i}]" for i in range(1, 5)])
        assert before.get() == 0 and before.values.all()
        one = plant.io_block(["tension[3]"], values=np.array([42.0]))
        assert not plant.settable_alone(["tension[3]"]) and one.raw is not None
        assert one.set() == 0
        after = plant.io_block([f"tension[{i}]" for i in range(1, 5)])
        assert after.raw is None  # a whole array: the call uses the values themselves
        assert after.get() == 0
        expected = before.values.copy()
        expected[2] = 42.0
        assert after.values.tolist() == expected.tolist()
    finally:
        plant.close()


def _rewrite(src: Path, out: Path, replace_members: dict[str, bytes | None]) -> Path:
    """A copy of the archive ``src`` with members replaced (None: removed)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            if item.filename in replace_members:
                continue
            zout.writestr(item, zin.read(item.filename))
        for name, data in replace_members.items():
            if data is not None:
                zout.writestr(name, data)
    return out


def _scenario_with(tmp_path: Path, plant: Path) -> Path:
    text = (SCENARIOS / "paper_nominal.toml").read_text().replace("stop_time = 20.0", "stop_time = 0.1")
    path = tmp_path / "sc.toml"
    path.write_text(text + f'\n[fmus]\nplant = "{plant}"\n')
    return path


def _refused(capsys: pytest.CaptureFixture, scenario: Path, tmp_path: Path, *match: str) -> None:
    assert main(["run", str(scenario), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "fmus.plant" in err, err
    for text in match:
        assert text in err, err
    assert not (tmp_path / "out").exists()


def test_an_fmu_of_another_version_than_it_claims(fmi3: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """An FMI 3.0 model description over an FMI 2.0 binary, and the other way round: one line, exit 2."""
    fmi2 = fmu_path("cdpr_plant")
    with zipfile.ZipFile(fmi2) as z2, zipfile.ZipFile(fmi3["plant"]) as z3:
        bin2 = z2.read("binaries/linux64/cdpr_plant.so")
        bin3 = z3.read("binaries/x86_64-linux/cdpr_plant.so")
    lying3 = _rewrite(fmi3["plant"], tmp_path / "lying3.fmu", {"binaries/x86_64-linux/cdpr_plant.so": bin2})
    _refused(capsys, _scenario_with(tmp_path, lying3), tmp_path, "claims FMI 3.0", "FMI 2.0 binary")
    lying2 = _rewrite(fmi2, tmp_path / "lying2.fmu", {"binaries/linux64/cdpr_plant.so": bin3})
    _refused(capsys, _scenario_with(tmp_path, lying2), tmp_path, "claims FMI 2.0", "FMI 3.0 binary")


def test_a_model_exchange_only_fmu_asked_for_co_simulation(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    fmi2 = fmu_path("cdpr_plant")
    with zipfile.ZipFile(fmi2) as z:
        md = z.read("modelDescription.xml").decode()
    start = md.index("<CoSimulation")
    end = md.index(">", md.index("</CoSimulation>") if "</CoSimulation>" in md else start) + 1
    me_only = _rewrite(fmi2, tmp_path / "me_only.fmu", {"modelDescription.xml": (md[:start] + md[end:]).encode()})
    with pytest.raises(FmuInterfaceError, match="no Co-Simulation interface"):
        open_component("plant", me_only)
    _refused(capsys, _scenario_with(tmp_path, me_only), tmp_path, "no Co-Simulation interface",
             'interface = "model-exchange"')


def test_fmi3_fmu_in_a_scenario_records_its_files(fmi3: dict, tmp_path: Path) -> None:
    """``[fmus]`` may name FMI 3.0 archives: run.json records them like FMI 2.0 ones."""
    copy = tmp_path / "plant3.fmu"
    shutil.copyfile(fmi3["plant"], copy)
    scenario = _scenario_with(tmp_path, copy)
    assert main(["run", str(scenario), "--out", str(tmp_path / "run"), "--quiet", "--no-plots"]) == 0
    assert main(["replay", str(tmp_path / "run" / "run.json"), "--out", str(tmp_path / "replay"), "--quiet"]) == 0
    cs = robot_loop.build(load_scenario(scenario))
    try:
        assert cs.components["plant"].fmi_version == "3.0" and cs.components["controller"].fmi_version == "2.0"
    finally:
        cs.close()


# ------------------------------------------------------------------------------------------ Model Exchange


def _me(sc: Scenario, **changes) -> Scenario:
    return replace(sc, model_exchange=("plant",), **changes)


def _max_diff(a, b, columns: list[str]) -> float:
    return max(float(np.max(np.abs(a[c] - b[c]))) for c in columns)


POSE = [f"plant.{v}" for v in ("x", "y", "z", "alpha", "beta", "gamma")]


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_model_exchange_rk4_equals_the_co_simulation_plant(fmi3: dict, short: Scenario, version: str) -> None:
    """The master's RK4 on the plant's Model Exchange interface, with the plant's own step rule and step,
    against the plant's Co-Simulation RK4: the same to rounding (the FMU's RK4 takes the stages' sines and
    cosines by angle addition, about an ulp from libm's)."""
    ref = _run(short)
    sc = _me(short, fmus={"plant": fmi3["plant"]} if version == "3.0" else {})
    res = _run(sc)
    assert res.info.engine == "python"  # auto: Model Exchange runs in the Python engine
    assert res.columns == ref.columns
    assert _max_diff(res, ref, POSE[:3]) < 1e-13 and _max_diff(res, ref, POSE[3:]) < 1e-12


def test_model_exchange_adaptive_within_1e_6_m_of_a_fine_co_simulation(short: Scenario) -> None:
    """DOP853 (rtol 1e-10, atol 1e-12) restarted at every exchange step against the Co-Simulation plant with
    RK4 steps of 0.1 ms."""
    fine = _run(replace(short, integrator_step=1e-4))
    adaptive = _run(_me(short, me_integrator="dop853", me_rtol=1e-10, me_atol=1e-12))
    assert adaptive.info.engine == "python" and adaptive.columns == fine.columns
    assert _max_diff(adaptive, fine, POSE[:3]) < 1e-6 and _max_diff(adaptive, fine, POSE[3:]) < 1e-6


def test_model_exchange_only_fmu_runs_through_fmus_table(tmp_path: Path, short: Scenario) -> None:
    """A Model Exchange-only archive named in [fmus] with interface = "model-exchange" runs, and a run with it
    replays bit for bit."""
    fmi2 = fmu_path("cdpr_plant")
    with zipfile.ZipFile(fmi2) as z:
        md = z.read("modelDescription.xml").decode()
    start = md.index("<CoSimulation")
    end = md.index(">", md.index("</CoSimulation>") if "</CoSimulation>" in md else start) + 1
    me_only = _rewrite(fmi2, tmp_path / "me_only.fmu", {"modelDescription.xml": (md[:start] + md[end:]).encode()})
    text = (SCENARIOS / "paper_nominal.toml").read_text().replace("stop_time = 20.0", "stop_time = 0.3")
    scenario = tmp_path / "me.toml"
    scenario.write_text(text + f'\n[fmus]\nplant = {{ path = "{me_only}", interface = "model-exchange" }}\n')
    assert load_scenario(scenario).model_exchange == ("plant",)
    assert main(["run", str(scenario), "--out", str(tmp_path / "run"), "--quiet", "--no-plots"]) == 0
    assert main(["replay", str(tmp_path / "run" / "run.json"), "--out", str(tmp_path / "replay"), "--quiet"]) == 0


@pytest.mark.parametrize(("plant", "engine", "match"), [
    ('interface = "model-exchange"', "native", "'native' cannot run Model Exchange"),
    ('interface = "model exchange"', None, "plant.interface"),
    ('interface = "model-exchange"\nintegrator = "euler"', None, "plant.integrator"),
    ('interface = "model-exchange"\nrtol = -1', None, "plant.rtol"),
])
def test_model_exchange_refusals(tmp_path: Path, capsys: pytest.CaptureFixture, plant: str, engine: str | None,
                                 match: str) -> None:
    text = (SCENARIOS / "paper_nominal.toml").read_text().replace("integrator_step = 0.001",
                                                                   f"integrator_step = 0.001\n{plant}")
    scenario = tmp_path / "sc.toml"
    scenario.write_text(text)
    args = ["run", str(scenario), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]
    assert main(args + (["--engine", engine] if engine else [])) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err, err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------- SSP import


@pytest.fixture(scope="module")
def paper_ssp(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The SSP that ``cdpr-cosim export ssp`` writes for the nominal scenario cut to 2 s, and that scenario."""
    tmp = tmp_path_factory.mktemp("ssp")
    scenario = tmp / "paper2.toml"
    scenario.write_text((SCENARIOS / "paper_nominal.toml").read_text().replace("stop_time = 20.0", "stop_time = 2.0"))
    assert main(["export", "ssp", "--scenario", str(scenario), "--out", str(tmp / "paper.ssp")]) == 0
    return tmp / "paper.ssp", scenario


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_ssp_run_agrees_with_the_scenario(paper_ssp: tuple, tmp_path: Path, algorithm: str) -> None:
    """``cdpr-cosim run paper.ssp`` (Jacobi by default, as OSP libcosim and FMPy couple) against the scenario's
    run with the same coupling: the same columns, within 1e-12 (in fact the same bytes: same binaries, same
    values, same start-up); and its replay is identical."""
    from cdpr_cosim.cosim.recorder import read_csv

    ssp, scenario = paper_ssp
    extra = [] if algorithm == "jacobi" else ["--algorithm", algorithm]
    assert main(["run", str(ssp), "--out", str(tmp_path / "ssp"), *extra]) == 0
    assert main(["run", str(scenario), "--out", str(tmp_path / "sc"), "--algorithm", algorithm, "--quiet",
                 "--no-plots"]) == 0
    a, b = read_csv(tmp_path / "ssp" / "results.csv"), read_csv(tmp_path / "sc" / "results.csv")
    assert a.columns == b.columns and a.data.shape == b.data.shape
    assert float(np.max(np.abs(a.data - b.data))) <= 1e-12
    assert main(["replay", str(tmp_path / "ssp" / "run.json"), "--out", str(tmp_path / "replay")]) == 0


def test_ssp_stop_time_and_step_from_the_command_line(paper_ssp: tuple, tmp_path: Path) -> None:
    import json

    ssp, _ = paper_ssp
    assert main(["run", str(ssp), "--out", str(tmp_path / "o"), "--stop-time", "0.5", "--step", "0.002"]) == 0
    record = json.loads((tmp_path / "o" / "run.json").read_text())
    assert record["rows"] == 251 and record["ssp"]["settings"]["step"] == 0.002


def _ssp_members(ssp: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(ssp) as z:
        return {n: z.read(n) for n in z.namelist()}


@pytest.mark.parametrize(("change", "match"), [
    ({"resources/plant.ssv": None}, "resource 'resources/plant.ssv' is missing"),
    ({"resources/cdpr_controller.fmu": None}, "resource 'resources/cdpr_controller.fmu' is missing"),
    ("endConnector=\"tension[2]\"/>|endConnector=\"tension[9]\"/>", "unresolved connection"),
    ('startElement="trajectory"|startElement="path_planner"', "unresolved: no component 'path_planner'"),
    ('<ssd:DefaultExperiment startTime="0" stopTime="2.0">|<ssd:DefaultExperiment startTime="0">',
     "no stop time"),
])
def test_ssp_refusals(paper_ssp: tuple, tmp_path: Path, capsys: pytest.CaptureFixture, change, match: str) -> None:
    """A resource missing from the package, an unresolved connection, no stop time: one line, exit 2."""
    ssp, _ = paper_ssp
    if isinstance(change, str):
        old, new = change.split("|")
        ssd = _ssp_members(ssp)["SystemStructure.ssd"].decode()
        assert old in ssd
        change = {"SystemStructure.ssd": ssd.replace(old, new, 1).encode()}
    bad = _rewrite(ssp, tmp_path / "bad.ssp", change)
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err and "bad.ssp" in err, err
    assert not (tmp_path / "out").exists()


def test_model_exchange_plant_with_retry(short: Scenario) -> None:
    """on_discard = "retry" saves and restores a Model Exchange component's FMU state: same results."""
    sc = _me(short, stop_time=0.3, engine="python")
    _same(_run(sc), _run(replace(sc, on_discard="retry")))
