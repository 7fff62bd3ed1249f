"""Help and naming: did-you-mean for mistyped commands and scenario keys, help texts with units for the
set point arguments, one angle convention (the verb's unit, or a deg/rad suffix)."""

from __future__ import annotations

import argparse
import math

import pytest

from cdpr_cosim.cli import main, parser
from cdpr_cosim.scenario.validation import angle_argument


def test_a_mistyped_command_names_the_one_meant(capsys):
    assert main(["rnu", "scenarios/paper_nominal.toml"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown command 'rnu' (did you mean 'run'?)" in err[0]
    assert main(["zzzz"]) == 2
    err = capsys.readouterr().err
    assert "unknown command 'zzzz' (commands: build, run" in err and "did you mean" not in err


def test_a_mistyped_scenario_key_names_the_one_meant(tmp_path, capsys):
    path = tmp_path / "typo.toml"
    path.write_text("[run]\nstop_tme = 2.0\n")
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "run.stop_tme: unknown key (did you mean 'stop_time'?) (allowed: " in capsys.readouterr().err


@pytest.mark.parametrize("verb", ["zero-dynamics", "closed-loop-modes", "equilibria"])
def test_the_set_point_arguments_have_help_with_units(verb):
    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction)).choices[verb]
    helps = {a.dest: a.help or "" for a in sub._actions}
    for name in ("x", "y", "z"):
        assert "[m]" in helps[name], (verb, name, helps[name])
    assert "[rad; or with a suffix: 30deg, 0.5rad]" in helps["gamma"]
    replay = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction)).choices["replay"]
    assert all(a.help for a in replay._actions)


@pytest.mark.parametrize("unit, text, value", [
    ("rad", "0.5", 0.5), ("rad", "30deg", math.radians(30.0)), ("rad", "30 deg", math.radians(30.0)),
    ("rad", "0.5rad", 0.5), ("deg", "30", 30.0), ("deg", "0.5rad", math.degrees(0.5)), ("deg", "-45\u00b0", -45.0),
])
def test_an_angle_is_read_in_the_unit_it_names(unit, text, value):
    assert angle_argument(unit)(text) == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize("text", ["400deg", "7rad", "nan", "1e999", "thirty", "deg"])
def test_a_bad_angle_is_refused(text):
    with pytest.raises(argparse.ArgumentTypeError):
        angle_argument("rad")(text)
