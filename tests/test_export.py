"""``cdpr-cosim export``: standalone FMUs (FMI 2.0 and 3.0) with baked-in start values, documentation and
sources, validated by FMPy; the FMI 3.0 array layout; the SSP package of a scenario; refused inputs."""

from __future__ import annotations

import re
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd, read_ssv
from fmpy.validation import validate_fmu

from cdpr_cosim import cli
from cdpr_cosim.fmu.build import fmi_headers_dir, load_spec, resolve_starts
from cdpr_cosim.fmu.c_header import c_header, c_header3
from cdpr_cosim.fmu.catalog import INSTANCES
from cdpr_cosim.fmu.export import ExportError, interface_problems
from cdpr_cosim.fmu.model_description import guid_for
from cdpr_cosim.fmu.model_description3 import fmi3_variables, model_description3_xml
from cdpr_cosim.model.dynamics import state_derivative
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.ssp.write import export_ssp
from cdpr_cosim.system import robot_loop

TARGETS = INSTANCES


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Path]:
    """Every FMU exported through the command line, FMI 2.0 and 3.0."""
    out = tmp_path_factory.mktemp("export")
    files = {(t, v): out / f"{t}{v[0]}.fmu" for t in TARGETS for v in ("2.0", "3.0")}
    with ThreadPoolExecutor(max_workers=2) as pool:  # the compiler runs outside the GIL
        codes = list(pool.map(lambda key: cli.main(["export", key[0], "--out", str(files[key]), "--fmi", key[1]]),
                              files))
    assert codes == [0] * len(files)
    return files


@pytest.mark.parametrize("version", ["2.0", "3.0"])
@pytest.mark.parametrize("target", TARGETS)
def test_exported_fmu_is_valid_and_complete(exports: dict, target: str, version: str) -> None:
    path = exports[(target, version)]
    problems = validate_fmu(str(path))
    print(f"validate_fmu({target}, FMI {version}): {problems}")
    assert problems == []
    md = read_model_description(str(path))
    assert md.fmiVersion == version
    names = zipfile.ZipFile(path).namelist()
    ident = f"cdpr_{target}"
    platform = "x86_64-linux" if version == "3.0" else "linux64"
    assert f"binaries/{platform}/{ident}.so" in names
    assert "documentation/index.html" in names
    for source in ("sources/cdpr_model.h", "sources/fmu_instance.h", "sources/model_vars.h", f"sources/{ident}.c"):
        assert source in names
    wrapper = (("sources/fmi3_wrapper.c", "sources/fmi3_unsupported.c", "sources/fmi3_internal.h") if version == "3.0"
               else ("sources/fmi2_wrapper.c",))
    assert set(wrapper) <= set(names)
    if version == "2.0":
        assert not [n for n in names if n.startswith("sources/fmi3")]
    assert ("sources/buildDescription.xml" in names) == (version == "3.0")
    # the model contract is version-free: only the wrapper includes its version's headers, none are shipped,
    # and no shipped source includes the other version's
    other = "fmi2" if version == "3.0" else "fmi3"
    archive = zipfile.ZipFile(path)
    sources = [n for n in names if n.startswith("sources/") and n.endswith((".c", ".h"))]
    standard = {p.name for p in fmi_headers_dir().glob("fmi*.h")}
    assert {"fmi2Functions.h", "fmi3Functions.h"} <= standard
    assert not [n for n in sources if n[len("sources/"):] in standard]
    assert not [n for n in sources if f'#include "{other}' in archive.read(n).decode()]
    if version == "3.0":
        files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert sorted(files) == sorted(n[len("sources/"):] for n in names if n.startswith("sources/")
                                       and n.endswith(".c"))


@pytest.mark.parametrize("version", ["2.0", "3.0"])
@pytest.mark.parametrize("target", TARGETS)
def test_every_variable_has_a_description_and_a_unit(exports: dict, target: str, version: str) -> None:
    md = read_model_description(str(exports[(target, version)]))
    assert md.modelVariables
    for var in md.modelVariables:
        assert var.description and var.description.strip(), var.name
        if var.type in ("Real", "Float64"):
            assert var.unit, f"{var.name} has no unit"
        else:
            assert var.type == "Boolean" and var.unit is None, var.name  # FMI has no unit for a Boolean
    assert interface_problems(load_spec(f"cdpr_{target}")) == []


def test_dimensionless_variables_use_unit_1(exports: dict) -> None:
    md = read_model_description(str(exports[("controller", "2.0")]))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["condition_number"] == "1" and units["max_condition_number"] == "1"
    assert units["saturated"] is None


def test_documentation_lists_the_interface_and_the_conventions(exports: dict) -> None:
    html = zipfile.ZipFile(exports[("plant", "2.0")]).read("documentation/index.html").decode()
    md = read_model_description(str(exports[("plant", "2.0")]))
    for var in md.modelVariables:
        assert f"<code>{var.name}</code>" in html
    assert "Rz(gamma) Ry(beta) Rx(alpha)" in html and "combined centre of mass" in html and "-z" in html
    assert "(0, 0, 3)" in html and "(5, 5, 3)" in html  # the default geometry's anchors
    tension1 = next(v for v in md.modelVariables if v.name == "tension[1]")
    row = re.search(r"<tr><td><code>tension\[1\]</code></td>(.*?)</tr>", html).group(1)
    assert "input" in row and ">N<" in row and f"{float(tension1.start):.10g}" in row


def test_param_is_baked_in_and_moves_the_equilibrium(tmp_path: Path) -> None:
    out = tmp_path / "heavy.fmu"
    assert cli.main(["export", "plant", "--out", str(out), "--param", "mass=35", "--param",
                     "integrator_step=0.0005"]) == 0
    starts = {v.name: float(v.start) for v in read_model_description(str(out)).modelVariables if v.start}
    assert starts["mass"] == 35.0 and starts["integrator_step"] == 0.0005
    eq = require_equilibrium(preset().with_parameters({"mass": 35.0}), 1.0, 1.0, 1.0, 0.0)
    default = require_equilibrium(preset(), 1.0, 1.0, 1.0, 0.0)
    tensions = np.array([starts[f"tension[{i}]"] for i in range(1, 5)])
    assert np.allclose(tensions, eq.tensions, rtol=0, atol=1e-9)
    assert np.all(tensions > default.tensions)  # heavier: every cable pulls harder
    assert starts["alpha0"] == pytest.approx(float(eq.pose[3]), abs=1e-12)
    assert "<code>mass</code> = 35" in zipfile.ZipFile(out).read("documentation/index.html").decode()
    assert validate_fmu(str(out)) == []


def test_param_in_fmi3_sets_the_array_element(tmp_path: Path) -> None:
    spec = load_spec("cdpr_plant")
    out = tmp_path / "modelDescription.xml"
    out.write_text(model_description3_xml(spec, resolve_starts(spec, {"anchor[2].z": 3.02})))
    variables = {v.name: v for v in read_model_description(str(out)).modelVariables}
    anchor = [float(x) for x in str(variables["anchor"].start).split()] if isinstance(variables["anchor"].start, str) \
        else list(variables["anchor"].start)
    assert len(anchor) == 12 and anchor[3 * 1 + 2] == 3.02 and anchor[2] == 3.0  # row-major [i][j]


@pytest.mark.parametrize(("args", "message"), [
    (["--param", "nosuch=1"], "no variable 'nosuch'"),
    (["--param", "mass=heavy"], "'heavy' is not a number"),
    (["--param", "x=1"], "'x' is an output"),
    (["--param", "mass"], "expected NAME=VALUE"),
    (["--param", "mass=nan"], "not a finite number"),
    (["--param", "integrator_step=0"], "below the minimum"),
])
def test_bad_param_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture, args: list[str],
                                          message: str) -> None:
    out = tmp_path / "p.fmu"
    assert cli.main(["export", "plant", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err
    assert not out.exists()


def test_controller_param_and_impossible_geometry(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["export", "controller", "--out", str(tmp_path / "c.fmu"), "--param", "tension[1]=3"]) == 2
    assert "'tension[1]' is an output of cdpr_controller" in capsys.readouterr().err
    assert cli.main(["export", "plant", "--out", str(tmp_path / "p.fmu"), "--param", "anchor[1].z=0.5"]) == 2
    assert "no feasible static equilibrium" in capsys.readouterr().err
    assert cli.main(["export", "plant", "--out", str(tmp_path / "p.zip")]) == 2
    assert "must end in .fmu" in capsys.readouterr().err


def test_fmi3_arrays_keep_the_fmi2_storage_layout() -> None:
    spec = load_spec("cdpr_plant")
    starts = resolve_starts(spec)
    variables = fmi3_variables(spec)
    by_name = {v.name: v for v in variables}
    assert variables[0].name == "time" and variables[0].causality == "independent"
    assert by_name["tension"].dims == (4,) and by_name["cable_length"].dims == (4,)
    assert by_name["anchor"].dims == (4, 3) and by_name["attach"].dims == (4, 3)
    assert [v.vr for v in variables] == list(range(len(variables)))  # unique over all types
    scalars = {v.name: v for v in spec.variables}
    for var in variables[1:]:  # every FMI 2.0 scalar is one element, at its FMI 2.0 storage index
        for k, member in enumerate(var.members):
            assert member.vr == var.offset + k and scalars[member.name] is member
    assert sum(v.count for v in variables[1:]) == len(spec.variables)
    header = c_header3(spec, starts, "{token}")
    assert '{"tension", FMI3_T_FLOAT64, 0, 4}' in header
    assert header.startswith(c_header(spec, starts, "{token}").split("#endif")[0])


def test_fmi2_header_is_unchanged_by_the_fmi3_view() -> None:
    spec = load_spec("cdpr_plant")
    starts = resolve_starts(spec)
    text = c_header(spec, starts, guid_for(spec, starts))
    assert "FMI3" not in text and text.endswith("#endif /* CDPR_PLANT_VARS_H */\n")


# ---------------------------------------------------------------------------------------------- SSP

def test_export_ssp_of_a_scenario(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scenario = tmp_path / "moved.toml"
    scenario.write_text('[run]\nname = "moved"\nstop_time = 4.0\n[trajectory]\nend = [1.5, 1.5, 1.2, 0.0]\n'
                        '[controller]\npoles = [-8.0, -12.0]\n[geometry.parameters]\nmass = 32.0\n'
                        '[[noise]]\ninputs = "plant.tension"\npower = 0.001\nsample_time = 0.001\n')
    out = tmp_path / "moved.ssp"
    assert cli.main(["export", "ssp", "--scenario", str(scenario), "--out", str(out)]) == 0
    assert "[[noise]] is not in the SSP" in capsys.readouterr().err
    names = zipfile.ZipFile(out).namelist()
    for member in ("SystemStructure.ssd", "resources/cdpr_plant.fmu", "resources/cdpr_controller.fmu",
                   "resources/cdpr_trajectory.fmu", "resources/plant.ssv", "resources/controller.ssv",
                   "resources/trajectory.ssv"):
        assert member in names
    ssd = read_ssd(str(out))  # validates against the SSP 1.0 schema
    components = {c.name: c for c in ssd.system.elements}
    assert set(components) == {"plant", "controller", "trajectory"}
    connections = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert len(connections) == 4 + 24
    assert ("controller", "tension[3]", "plant", "tension[3]") in connections
    assert ("trajectory", "ax_des", "controller", "ax_des") in connections
    assert ("plant", "dgamma", "controller", "dgamma") in connections
    from cdpr_cosim.scenario.parse import load_scenario

    sc = load_scenario(scenario)
    expected = robot_loop.component_parameters(sc, robot_loop.start_equilibrium(sc))
    for inst in components:
        values = {p.name: float(p.value) for p in read_ssv(str(out), f"resources/{inst}.ssv").parameters}
        assert values == expected[inst]  # written with repr(): exact
    assert expected["trajectory"]["x_end"] == 1.5 and expected["controller"]["pole1_x"] == -8.0
    assert expected["plant"]["mass"] == 32.0
    with zipfile.ZipFile(out) as archive:  # the same values baked into the FMUs as start values
        plant_md = read_model_description(archive.open("resources/cdpr_plant.fmu"))
    starts = {v.name: float(v.start) for v in plant_md.modelVariables if v.start is not None}
    for key, value in expected["plant"].items():
        assert starts[key] == value, key


def test_export_ssp_with_a_connection_override(exports: dict, tmp_path: Path) -> None:
    """Given FMU files (here the exported defaults) are copied into the package, not rebuilt."""
    fmus = {t: exports[(t, "2.0")] for t in TARGETS}
    sc = Scenario(connections=[("plant.x", "controller.x_des")], fmus=fmus)
    out, _ = export_ssp(sc, tmp_path / "o.ssp")
    connections = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
                   for c in read_ssd(str(out)).system.connections}
    assert ("plant", "x", "controller", "x_des") in connections
    assert ("trajectory", "x_des", "controller", "x_des") not in connections
    assert len(connections) == 28
    with zipfile.ZipFile(out) as archive:
        assert archive.read("resources/cdpr_plant.fmu") == fmus["plant"].read_bytes()
    sc3 = Scenario(fmus={**fmus, "plant": exports[("plant", "3.0")]})
    with pytest.raises(ExportError, match="FMI 2.0 FMUs, not FMI 3.0"):
        export_ssp(sc3, tmp_path / "three.ssp")


def test_export_ssp_needs_a_scenario(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["export", "ssp", "--out", str(tmp_path / "a.ssp")]) == 2
    assert "--scenario" in capsys.readouterr().err
    missing = tmp_path / "missing.toml"
    assert cli.main(["export", "ssp", "--scenario", str(missing), "--out", str(tmp_path / "a.ssp")]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_fmi3_api_arrays_refusals_and_fmu_state(exports: dict, tmp_path: Path) -> None:
    """The FMI 3.0 wrapper directly: array get/set by one value reference, refused calls change nothing,
    an FMU state restores the exact trajectory."""
    import fmpy
    from fmpy.fmi3 import FMU3Slave, fmi3Float64, fmi3ValueReference

    path = exports[("plant", "3.0")]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages: list[str] = []
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path), str(tmp_path / "u")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant3")

    def log(env, status, category, message):  # noqa: ANN001
        messages.append(message.decode())

    fmu.instantiate(logMessage=log)
    try:
        fmu.enterInitializationMode(startTime=0.0, stopTime=1.0)
        start = fmu.getFloat64([vr["tension"]], 4)
        expected = [float(t) for t in str(md.modelVariables[vr["tension"]].start).split()] \
            if isinstance(md.modelVariables[vr["tension"]].start, str) else list(md.modelVariables[vr["tension"]].start)
        assert start == expected
        assert len(fmu.getFloat64([vr["anchor"]], 12)) == 12
        fmu.exitInitializationMode()
        assert fmu.getFloat64([vr["time"]]) == [0.0]
        raw = fmu.dll.fmi3GetFloat64
        buf = (fmi3Float64 * 3)()
        assert raw(fmu.component, (fmi3ValueReference * 1)(vr["tension"]), 1, buf, 3) == 3  # 4 values, not 3
        assert "nValues = 3" in messages[-1]
        set_raw = fmu.dll.fmi3SetFloat64
        values = (fmi3Float64 * 4)(1.0, 2.0, 3.0, 4.0)
        assert set_raw(fmu.component, (fmi3ValueReference * 1)(vr["cable_length"]), 1, values, 4) == 3
        assert "cannot be set" in messages[-1]
        assert fmu.getFloat64([vr["tension"]], 4) == expected  # unchanged
        pushed = [expected[0] + 25.0, *expected[1:]]
        fmu.setFloat64([vr["tension"]], pushed)
        state = fmu.getFMUState()
        for k in range(100):
            fmu.doStep(k * 0.001, 0.001)
        after = fmu.getFloat64([vr["x"], vr["z"], vr["alpha"]])
        assert abs(after[1] - fmu.getFloat64([vr["z0"]])[0]) > 1e-6  # it moved
        # der(...) are evaluated when read, also here: those of the current state under the applied tension
        names = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
        state_now = np.array(fmu.getFloat64([vr[n] for n in names]))
        der = np.array(fmu.getFloat64([vr[f"der({n})"] for n in names]))
        np.testing.assert_array_equal(der[:6], state_now[6:])
        np.testing.assert_allclose(der[6:], state_derivative(preset("crossed"), state_now, np.array(pushed))[6:],
                                   rtol=1e-9, atol=1e-9)
        blob = fmu.serializeFMUState(state)
        fmu.setFMUState(fmu.deserializeFMUState(blob))
        assert fmu.getFloat64([vr["time"]]) == [0.0]
        for k in range(100):
            fmu.doStep(k * 0.001, 0.001)
        assert fmu.getFloat64([vr["x"], vr["z"], vr["alpha"]]) == after
        # an intact header over a corrupt machine state (offset 76: magic, size, token[64], is_cs) is refused
        corrupt = bytearray(blob)
        corrupt[76:80] = (3).to_bytes(4, "little")  # two states at once
        import ctypes

        size = len(corrupt)
        out = ctypes.c_void_p()
        status = fmu.dll.fmi3DeserializeFMUState(fmu.component, (ctypes.c_uint8 * size)(*corrupt), size,
                                                 ctypes.byref(out))
        assert status == 3 and "corrupt" in messages[-1]
        fmu.freeFMUState(state)
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_the_exported_plant_holds_still_over_its_default_experiment(tmp_path):
    """FMPy's simulate_fmu with the plant's own default experiment (10 s): the open-loop equilibrium is
    unstable, but over that experiment the platform holds (tilt within 1e-4 deg of its start)."""
    from fmpy import simulate_fmu

    from cdpr_cosim.cli import main

    path = tmp_path / "plant.fmu"
    assert main(["export", "plant", "--out", str(path)]) == 0
    experiment = read_model_description(str(path)).defaultExperiment
    assert float(experiment.stopTime) == 10.0 and float(experiment.stepSize) == 0.001
    r = simulate_fmu(str(path), output=["x", "alpha", "beta"])
    assert r["time"][-1] == 10.0
    for angle in ("alpha", "beta"):
        assert np.degrees(np.abs(r[angle] - r[angle][0])).max() < 1e-4
