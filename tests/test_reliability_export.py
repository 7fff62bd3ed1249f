"""``export`` refuses what a scenario refuses: every ``--param`` goes through the checks
of the scenario's key for the same quantity, the model must be physical, and the built FMU is initialized once
before it is written, so that no exported FMU fails its own ExitInitializationMode. ``export ssp`` refuses a
broken FMU of the scenario with one line."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.fmu.build import fmu_path, load_spec, resolve_starts
from cdpr_cosim.fmu.export import ExportError, check_value, export_fmu, parse_params
from cdpr_cosim.scenario.parse import parse_scenario
from cdpr_cosim.scenario.validation import ScenarioError

#: (FMU, --param, fragment of the refusal): values the scenario refuses for the same quantity, and values
#: only the FMU itself refuses at initialization
REFUSED = [
    ("cdpr_plant", "inertia.xy=5", "positive definite"),
    ("cdpr_plant", "inertia.xx=1e-300", "positive definite"),
    ("cdpr_plant", "tension[1]=1e308", "must be <= 1e+09"),
    ("cdpr_plant", "mass=1e-9", "must be >= 1e-06"),
    ("cdpr_plant", "mass=-3", "below the minimum 0"),
    ("cdpr_plant", "g=-9.81", "must be >= 0"),
    ("cdpr_plant", "anchor[1].z=1e300", "must be <= 1000"),
    ("cdpr_plant", "integrator_step=1e-300", "below the minimum 1e-09"),
    ("cdpr_plant", "x0=nan", "not a finite number"),
    ("cdpr_plant", "gamma0=1e6", "must be <="),
    ("cdpr_plant", "beta0=1.5707963267948966", "refuses to initialize"),
    ("cdpr_controller", "pole1_x=3", "a pole must be < 0"),
    ("cdpr_controller", "pole2_gamma=-1e9", "must be >= -1e+06"),
    ("cdpr_controller", "tension_min=600", "must be below tension_max"),
    ("cdpr_controller", "tension_max=1e12", "must be <= 1e+09"),
    ("cdpr_controller", "max_condition_number=1e300", "must be <= 1e+16"),
    ("cdpr_controller", "vx=1e300", "must be <= 1e+06"),
    ("cdpr_trajectory", "duration=5e-324", "must be >= 1e-09"),
    ("cdpr_trajectory", "shaper_damping1=1", "must be < 1"),
    ("cdpr_trajectory", "shaper_frequency1=1e300", "must be <= 1e+06"),
    ("cdpr_trajectory", "circle_turns=1e300", "must be <= 10000"),
    ("cdpr_trajectory", "n_via=2.5", "refuses to initialize"),
]


@pytest.mark.parametrize(("fmu", "param", "fragment"), REFUSED, ids=[r[1] for r in REFUSED])
@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_a_value_the_scenario_or_the_fmu_refuses_is_not_exported(tmp_path: Path, fmu: str, param: str,
                                                                 fragment: str, fmi: str) -> None:
    out = tmp_path / "x.fmu"
    with pytest.raises(ExportError) as info:
        export_fmu(fmu, out, fmi, parse_params([param], fmu))
    assert fragment in str(info.value) and "\n" not in str(info.value), str(info.value)
    assert not out.exists() and list(tmp_path.iterdir()) == []  # nothing written, no temporary file


@pytest.mark.parametrize(("key", "value"), [("mass", 1e-9), ("mass", 2e6), ("inertia.xx", 1e7), ("g", -1.0),
                                            ("anchor[2].x", 1e4), ("mass", 30.0), ("g", 9.81)])
def test_export_and_the_scenario_agree_on_model_parameters(key: str, value: float) -> None:
    try:
        parse_scenario({"geometry": {"parameters": {key: value}}}, "s.toml")
        scenario_ok = True
    except ScenarioError:
        scenario_ok = False
    try:
        check_value(key, "m", value)
        export_ok = True
    except ExportError:
        export_ok = False
    assert scenario_ok == export_ok


def test_every_default_start_value_passes_the_export_checks() -> None:
    for fmu in ("cdpr_plant", "cdpr_controller", "cdpr_trajectory"):
        spec = load_spec(fmu)
        starts = resolve_starts(spec)
        for var in spec.variables:
            if var.causality in ("parameter", "input") and var.name in starts:
                assert check_value(var.name, var.unit, starts[var.name]) == starts[var.name], var.name


def test_an_accepted_export_initializes_and_is_written(tmp_path: Path) -> None:
    out = export_fmu("cdpr_plant", tmp_path / "p.fmu", "3.0", parse_params(["mass=35"], "cdpr_plant"))
    assert zipfile.ZipFile(out).testzip() is None


@pytest.mark.parametrize("damage", ["truncated", "not-a-zip", "truncated-binary"])
def test_export_ssp_with_a_broken_fmu_is_a_one_line_error(tmp_path: Path, capsys, damage: str) -> None:
    good = fmu_path("cdpr_plant")
    bad = tmp_path / "bad.fmu"
    if damage == "truncated":
        bad.write_bytes(good.read_bytes()[:3000])
    elif damage == "not-a-zip":
        bad.write_text("hello")
    else:
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
            for item in src.infolist():
                data = src.read(item)
                dst.writestr(item, data[: len(data) // 3] if item.filename.endswith(".so") else data)
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'[run]\nstop_time = 1.0\n[fmus]\nplant = "{bad}"\n')
    assert main(["export", "ssp", "--scenario", str(scenario), "--out", str(tmp_path / "x.ssp")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fmus.plant" in err[0] and str(bad) in err[0], err
    assert not (tmp_path / "x.ssp").exists()
