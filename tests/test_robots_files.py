"""Robot files (robots/*.toml, docs/robots.md): the paper's presets as files bit for bit, every refused input as
one line naming the file and the key (exit status 2), ``[robot] file`` in scenarios, ``export plant --robot``."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cdpr_cosim import cli
from cdpr_cosim.errors import UserError
from cdpr_cosim.model.equilibrium_n import equilibrium_at
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario
from cdpr_cosim.scenario.robot import RobotError, library_robots, load_robot, parse_robot
from cdpr_cosim.system.robot_loop import plant_geometry

ROOT = Path(__file__).resolve().parent.parent
CROSSED = ROOT / "robots" / "paper_crossed.toml"


@pytest.mark.parametrize("name", ["crossed", "radial"])
def test_the_paper_robot_files_are_the_presets_bit_for_bit(name: str) -> None:
    robot = load_robot(ROOT / "robots" / f"paper_{name}.toml")
    geometry = preset(name)
    assert dataclasses.replace(robot.geometry, name=geometry.name) == geometry  # every array equal, not close
    assert robot.ncables == 4 and robot.coordinates == ("x", "y", "z", "gamma")


def test_every_library_robot_loads_with_a_source_and_feasible_set_points() -> None:
    counts = set()
    for path in library_robots():
        robot = load_robot(path)
        counts.add(robot.ncables)
        assert robot.source and robot.setpoints, path
        if robot.name != "paper_radial":  # radial's end point shows its degeneracy (docs/robots.md)
            for name, point in robot.setpoints.items():
                assert equilibrium_at(robot.geometry, point).feasible, (path, name)
    assert {3, 4, 6, 8} <= counts


def _data() -> dict:
    return tomllib.loads(CROSSED.read_text())


def _refused(data: dict, *needles: str) -> str:
    with pytest.raises(RobotError) as info:
        parse_robot(data, "r.toml")
    message = str(info.value)
    assert isinstance(info.value, UserError) and "\n" not in message and message.startswith("r.toml: ")
    for needle in needles:
        assert needle in message, message
    return message


def test_an_unknown_key_is_named() -> None:
    data = _data()
    data["colour"] = "red"
    _refused(data, "colour", "unknown key")
    data = _data()
    data["cable"][1]["length"] = 3.0
    _refused(data, "cable[2].length", "unknown key")


def test_a_wrong_shape_is_named() -> None:
    data = _data()
    data["cable"][2]["anchor"] = [1.0, 2.0]
    _refused(data, "cable[3].anchor", "3 numbers")
    data = _data()
    data["body"][0]["inertia"] = [1.0, 2.0]
    _refused(data, "body[1].inertia")


def test_fewer_than_three_or_more_than_twelve_cables() -> None:
    data = _data()
    data["cable"] = data["cable"][:2]
    _refused(data, "cable", "2 cables", "3 to 12")
    data = _data()
    data["cable"] = data["cable"] * 4
    _refused(data, "16 cables")


def test_a_zero_length_cable_at_a_set_point() -> None:
    data = _data()
    data["cable"][0]["attach"] = [0.0, 0.0, 0.0]  # the plate's centre, 0.4667 m above the combined CoM
    data["cable"][0]["anchor"] = [1.0, 1.0, 1.0 + 0.46666666666666673]  # exactly there at the set point
    data["setpoints"] = {"bad": [1.0, 1.0, 1.0, 0.0]}
    _refused(data, "setpoints.bad", "cable[1]", "zero length")


def test_a_singular_or_indefinite_inertia() -> None:
    data = _data()
    data["body"] = [{"mass": 5.0, "com": [0.0, 0.0, 0.0]}]  # one point mass: no rotational inertia
    _refused(data, "body", "singular")
    data = _data()
    data["body"][0]["inertia"] = [1.0, 1.0, -3.0, 0.0, 0.0, 0.0]
    _refused(data, "body[1].inertia", "positive semi-definite")
    data = _data()
    data["body"][0]["inertia"] = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    _refused(data, "body[1].inertia", "symmetric")


def test_what_the_bodies_combine_to_has_the_bounds_of_the_same_parameter_anywhere_else() -> None:
    """Each body's mass is within bounds, but their total (or the combined inertia, through the parallel
    axis terms) need not be; the robot file refuses what `--param mass=...` or [controller.model] refuses."""
    data = _data()
    data["body"] = [{"mass": 9e5, "com": [0.0, 0.0, 0.0], "inertia": [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]},
                    {"mass": 9e5, "com": [0.0, 0.0, 0.1]}]
    _refused(data, "body", "the combined bodies give mass = 1.8e+06, outside [1e-06, 1e+06]")
    data = _data()
    data["body"] = [{"mass": 1e5, "com": [-5.0, 0.0, 0.0], "inertia": [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]},
                    {"mass": 1e5, "com": [5.0, 0.0, 0.0]}]
    _refused(data, "body", "inertia.yy = 5e+06, outside [-1e+06, 1e+06]")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers(value: float) -> None:
    data = _data()
    data["body"][1]["mass"] = value
    _refused(data, "body[2].mass")
    data = _data()
    data["cable"][3]["attach"][2] = value
    _refused(data, "cable[4].attach[2]")


def test_tension_limits_and_room() -> None:
    data = _data()
    data["cable"][0]["tension_min"] = 600.0
    _refused(data, "cable[1].tension_min", "below tension_max")
    data = _data()
    data["setpoints"]["out"] = [6.0, 1.0, 1.0, 0.0]
    _refused(data, "setpoints.out", "outside the room")


def test_a_bad_robot_file_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(CROSSED.read_text().replace("mass = 20.0", "mass = nan"))
    assert cli.main(["export", "plant", "--robot", str(bad), "--out", str(tmp_path / "p.fmu")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(bad) in err and "body[2].mass" in err
    scenario = tmp_path / "s.toml"
    scenario.write_text('[robot]\nfile = "bad.toml"\n')
    assert cli.main(["run", str(scenario), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "robot.file" in err and "body[2].mass" in err


def test_a_scenario_names_a_robot_file_relative_to_itself(tmp_path: Path) -> None:
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "mine.toml").write_text(CROSSED.read_text())
    scenario = tmp_path / "s.toml"
    scenario.write_text('[robot]\nfile = "robots/mine.toml"\n')
    sc = load_scenario(scenario)
    assert sc.robot_file == (tmp_path / "robots" / "mine.toml").resolve()
    assert dataclasses.replace(plant_geometry(sc), name="crossed") == preset("crossed")
    with pytest.raises(UserError, match="not both"):
        parse_scenario({"robot": {"file": str(CROSSED)}, "geometry": {"preset": "crossed"}}, "s.toml")


def test_the_paper_laws_other_than_the_generalized_one_are_refused_for_other_robots(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="controller.law") as info:
        parse_scenario({"robot": {"file": str(ROOT / "robots" / "robocrane_6.toml")},
                        "controller": {"law": "sway-damping"}}, "s.toml")
    assert "\n" not in str(info.value) and "6 cables" in str(info.value)


def test_a_scenario_naming_the_crossed_robot_gives_the_default_results_bit_for_bit(tmp_path: Path) -> None:
    text = (ROOT / "scenarios" / "paper_nominal.toml").read_text()
    short = text.replace("stop_time = 20.0", "stop_time = 2.0").replace('[geometry]\npreset = "crossed"\n', "")
    assert "preset" not in short and "stop_time = 2.0" in short
    (tmp_path / "a.toml").write_text(short)
    (tmp_path / "b.toml").write_text(f'[robot]\nfile = "{CROSSED}"\n\n' + short)
    for name in ("a", "b"):
        assert cli.main(["run", str(tmp_path / f"{name}.toml"), "--out", str(tmp_path / name), "--quiet",
                         "--no-plots"]) == 0
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_export_plant_for_a_robot_file_validates(tmp_path: Path, fmi: str) -> None:
    out = tmp_path / "crane.fmu"
    assert cli.main(["export", "plant", "--robot", str(ROOT / "robots" / "robocrane_6.toml"), "--out", str(out),
                     "--fmi", fmi]) == 0
    assert validate_fmu(str(out)) == []
    md = fmpy.read_model_description(str(out))
    names = {v.name for v in md.modelVariables}
    if fmi == "2.0":
        assert {f"tension[{i}]" for i in range(1, 7)} <= names and "tension[7]" not in names
        assert {"anchor[6].z", "attach[6].x", "cable_length[6]"} <= names
    else:
        tension = next(v for v in md.modelVariables if v.name == "tension")
        assert [d.start for d in tension.dimensions] == [6]
    result = fmpy.simulate_fmu(str(out), stop_time=0.5, output=["x", "z", "gamma"])
    robot = load_robot(ROOT / "robots" / "robocrane_6.toml")
    np.testing.assert_allclose(result["z"], robot.setpoints["start"][2], atol=1e-9)  # at rest


def test_the_robot_command_prints_the_set_points_and_draws_the_robot(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "crane.png"
    assert cli.main(["robot", str(ROOT / "robots" / "robocrane_6.toml"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "6 cables" in text and "set point start" in text and "equilibrium" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["robot", str(CROSSED), "--setpoint", "nowhere", "--out", str(out)]) == 2
    assert "nowhere" in capsys.readouterr().err


def test_the_analyses_take_a_four_cable_robot_file_and_refuse_others(capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["equilibria", "1", "1", "1", "--robot", str(CROSSED)]) == 0
    by_file = capsys.readouterr().out
    assert cli.main(["equilibria", "1", "1", "1"]) == 0
    by_preset = capsys.readouterr().out
    assert by_file.replace("paper_crossed", "crossed") == by_preset  # the same model, the same table
    assert cli.main(["zero-dynamics", "1", "1", "1", "--robot", str(ROOT / "robots" / "cogiro_8.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "8 cables" in err and "zero-dynamics" in err


def test_replay_refuses_a_run_whose_robot_file_changed(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    robot = tmp_path / "mine.toml"
    robot.write_text((ROOT / "robots" / "paper_crossed.toml").read_text())
    scenario = tmp_path / "s.toml"
    scenario.write_text('[robot]\nfile = "mine.toml"\n[run]\nstop_time = 0.05\n')
    out = tmp_path / "run"
    assert cli.main(["run", str(scenario), "--out", str(out), "--quiet", "--no-plots", "--no-report"]) == 0
    record = json.loads((out / "run.json").read_text())
    assert record["robot"]["file"] == str(robot.resolve()) and len(record["robot"]["sha256"]) == 64
    assert cli.main(["replay", str(out / "run.json"), "--out", str(tmp_path / "again")]) == 0
    robot.write_text(robot.read_text().replace("gravity = 9.81", "gravity = 9.80"))
    capsys.readouterr()
    assert cli.main(["replay", str(out / "run.json"), "--out", str(tmp_path / "third")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "robot file" in err and "changed since the run" in err, err
