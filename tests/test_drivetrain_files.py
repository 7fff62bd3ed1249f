"""The robot as it is built in a robot file: [cables] (rigid or elastic, EA and D), [winch] and [drive] tables and
their per-cable overrides, checked against the FMUs' own variable tables; refusals name the file and the key."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from cdpr_cosim.fmu.build import load_spec
from cdpr_cosim.scenario.drivetrain import cable_defaults
from cdpr_cosim.scenario.robot import RobotError, load_robot, parse_robot

ROOT = Path(__file__).resolve().parent.parent
CROSSED = tomllib.loads((ROOT / "robots" / "paper_crossed.toml").read_text())


def _robot(**tables):  # noqa: ANN003, ANN202
    data = {**CROSSED, **{k: v for k, v in tables.items() if k != "cable_overrides"}}
    overrides = tables.get("cable_overrides", {})
    data["cable"] = [{**c, **overrides.get(i, {})} for i, c in enumerate(CROSSED["cable"])]
    return parse_robot(data, "r.toml")


def test_the_default_is_the_rigid_robot_without_winches() -> None:
    robot = load_robot(ROOT / "robots" / "paper_crossed.toml")
    assert robot.drivetrain is not None and robot.drivetrain.model == "rigid" and not robot.elastic


def test_elastic_cables_with_winch_and_drive_values_and_per_cable_overrides() -> None:
    robot = _robot(cables={"model": "elastic", "stiffness": 2e6}, winch={"drum_radius": 0.04},
                   drive={"stretch_damping": 120.0},
                   cable_overrides={2: {"stiffness": 1.5e6, "damping": 10.0, "winch": {"gear_ratio": 20.0}}})
    d = robot.drivetrain
    DEFAULT_STIFFNESS, DEFAULT_DAMPING = cable_defaults()  # noqa: N806
    assert (DEFAULT_STIFFNESS, DEFAULT_DAMPING) == (1.0e6, 2000.0)
    assert robot.elastic and d.stiffness == (2e6, 2e6, 1.5e6, 2e6)
    assert d.damping == (DEFAULT_DAMPING, DEFAULT_DAMPING, 10.0, DEFAULT_DAMPING)
    assert d.winch[0] == {"drum_radius": 0.04} and d.winch[2] == {"drum_radius": 0.04, "gear_ratio": 20.0}
    assert all(v == {"stretch_damping": 120.0} for v in d.drive)
    assert _robot(cables={"model": "elastic"}).drivetrain.stiffness == (DEFAULT_STIFFNESS,) * 4


def test_every_settable_parameter_is_one_of_the_fmus() -> None:
    from cdpr_cosim.scenario.drivetrain import settable_parameters

    for fmu in ("cdpr_winch", "cdpr_drive"):
        names = {v.name for v in load_spec(fmu).variables if v.causality == "parameter"}
        assert set(settable_parameters(fmu)) <= names and settable_parameters(fmu)


REFUSED = [
    ({"cables": {"model": "stretchy"}}, "cables.model"),
    ({"cables": {"model": "elastic", "stiffness": 0.0}}, "cables.stiffness: must be > 0"),
    ({"cables": {"model": "elastic", "damping": -1.0}}, "cables.damping"),
    ({"cables": {"model": "elastic", "colour": 1}}, "cables.colour: unknown key"),
    ({"cables": {"stiffness": 1e6}}, "cables.stiffness: a rigid cable has no stiffness"),
    ({"winch": {"drum_radius": 0.05}}, "winch: a robot with rigid cables takes no [winch] table"),
    ({"cables": {"model": "elastic"}, "winch": {"drum_size": 0.05}}, "winch.drum_size: not a parameter of cdpr_winch"),
    ({"cables": {"model": "elastic"}, "winch": {"drum_radus": 0.05}},
     "winch.drum_radus: not a parameter of cdpr_winch (did you mean 'drum_radius'?)"),
    ({"cables": {"model": "elastic"}, "winch": {"rest_length_start": 2.0}}, "winch.rest_length_start: derived"),
    ({"cables": {"model": "elastic"}, "winch": {"drum_radius": 0.0}}, "winch.drum_radius: 0 must be > 0"),
    ({"cables": {"model": "elastic"}, "winch": {"viscous_friction": -1.0}}, "winch.viscous_friction: -1 must be >= 0"),
    ({"cables": {"model": "elastic"}, "drive": {"tension_gain": "high"}}, "drive.tension_gain: expected a number"),
    ({"cables": {"model": "elastic"}, "cable_overrides": {1: {"winch": {"gear_ratio": -2.0}}}},
     "cable[1].winch.gear_ratio"),
    ({"cable_overrides": {0: {"stiffness": 1e6}}}, "cable[0].stiffness: only for elastic cables"),
]


@pytest.mark.parametrize(("tables", "message"), REFUSED)
def test_bad_drivetrain_values_are_refused_naming_the_key(tables: dict, message: str) -> None:
    with pytest.raises(RobotError) as info:
        _robot(**tables)
    text = str(info.value)
    assert message in text and text.startswith("r.toml: ") and "\n" not in text
