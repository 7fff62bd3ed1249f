"""A system is data: further FMU instances and their wiring come from a scenario file alone, and run through
both engines.

The loop's own columns must not notice an instance that changes nothing: a second trajectory with the same
values, wired to the controller in place of the first, gives the plain run's numbers bit for bit; one with
another end point moves the robot there (the controller really reads it). ``{i}`` templates expand to the
default wiring made explicit (bit-identical again); a file FMU is the same as the project's kind.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, scenario_to_dict
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

#: the paper's move, cut to 2 s (the start of the move, where every signal changes)
BASE = """
[run]
stop_time = 2.0
step = 0.001
engine = "{engine}"

[plant]
start = [1.0, 1.0, 1.0, 0.0]

[trajectory]
end = [2.0, 2.0, 1.5, 0.0]
duration = 10.0
"""
#: a second trajectory with the values the loop's own gets, between the plant and the controller in the order
SAME_REFERENCE = """
[[instance]]
name = "reference"
kind = "trajectory"
after = "plant"

[instance.parameters]
x_start = 1.0
y_start = 1.0
z_start = 1.0
gamma_start = 0.0
x_end = 2.0
y_end = 2.0
z_end = 1.5
gamma_end = 0.0
t_start = 0.0
duration = 10.0

[[connection]]
from = "reference.*"
to = "controller.*"
"""


def _scenario(tmp_path: Path, text: str, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_scenario(path)


def _completed(sc):
    results = simulate(sc)
    assert results.status == "completed", results.reason
    return results


def _columns(results, names: list[str]) -> np.ndarray:
    return np.column_stack([results.data[:, results.columns.index(c)] for c in names])


@pytest.mark.parametrize("engine", ["native", "python"])
def test_an_instance_that_changes_nothing_leaves_the_loop_bit_identical(tmp_path: Path, engine: str) -> None:
    plain = _completed(_scenario(tmp_path, BASE.format(engine=engine), "plain.toml"))
    sc = _scenario(tmp_path, BASE.format(engine=engine) + SAME_REFERENCE)
    cosim = robot_loop.build(sc)
    try:
        assert list(cosim.components) == ["plant", "reference", "trajectory", "controller"]
        fed = {(c.dst_var, c.src) for c in cosim.connections if c.dst == "controller"}
        assert ("x_des", "reference") in fed and ("ax_des", "reference") in fed and ("x", "plant") in fed
        assert not any(c.src == "trajectory" for c in cosim.connections)
    finally:
        cosim.close()
    extra = _completed(sc)
    assert extra.info.engine == engine
    assert [c for c in extra.columns if not c.startswith("reference.")] == plain.columns
    assert _columns(extra, plain.columns).tobytes() == plain.data.tobytes()
    # the extra instance is recorded, and its outputs are the loop trajectory's
    assert _columns(extra, ["reference.x_des"]).tobytes() == _columns(plain, ["trajectory.x_des"]).tobytes()


@pytest.mark.parametrize("engine", ["native", "python"])
def test_the_controller_follows_the_extra_instance(tmp_path: Path, engine: str) -> None:
    text = BASE.format(engine=engine).replace("stop_time = 2.0", "stop_time = 6.0") + \
        SAME_REFERENCE.replace("x_end = 2.0", "x_end = 1.2").replace("y_end = 2.0", "y_end = 1.2") \
        .replace("z_end = 1.5", "z_end = 1.1").replace("duration = 10.0\n", "duration = 4.0\n")
    results = _completed(_scenario(tmp_path, text))
    x, y, z, x_loop = _columns(results, ["plant.x", "plant.y", "plant.z", "trajectory.x_des"])[-1]
    assert abs(x - 1.2) < 1e-6 and abs(y - 1.2) < 1e-6 and abs(z - 1.1) < 1e-6
    assert x_loop > 1.3  # the loop's own trajectory (unconnected) runs on towards (2, 2, 1.5)


def test_index_templates_expand_to_the_default_wiring(tmp_path: Path) -> None:
    plain = _completed(_scenario(tmp_path, BASE.format(engine="auto"), "plain.toml"))
    sc = _scenario(tmp_path, BASE.format(engine="auto") +
                   '[[connection]]\nfrom = "controller.tension[{i}]"\nto = "plant.tension[{i}]"\n')
    assert sc.connections == [(f"controller.tension[{i}]", f"plant.tension[{i}]") for i in range(1, 5)]
    results = _completed(sc)
    assert results.columns == plain.columns and results.data.tobytes() == plain.data.tobytes()


def test_a_family_of_instances_and_its_templates(tmp_path: Path) -> None:
    text = BASE.format(engine="auto") + """
[[instance]]
name = "ref"
kind = "trajectory"
count = 2
parameters = { x_end = [2.0, 1.5] }

[[noise]]
inputs = "ref{i}.x_des"
power = 1e-3
sample_time = 1e-3
"""
    with pytest.raises(ScenarioError, match=r"noise\[0\]\.inputs\[0\]"):  # a template only in connections
        _scenario(tmp_path, text)
    ambiguous = _scenario(tmp_path, text.split("[[noise]]")[0])
    with pytest.raises(ScenarioError, match=r"controller\.x_des: several outputs of that name \(trajectory, ref1, "):
        robot_loop.build(ambiguous)
    rule = '[[connection]]\nfrom = "trajectory.*"\nto = "controller.*"\n'
    sc = _scenario(tmp_path, text.split("[[noise]]")[0] + rule)
    desc = robot_loop.describe(sc)
    assert desc.order == ["plant", "trajectory", "controller", "ref1", "ref2"]
    assert desc.instance("ref1").parameters == {"x_end": 2.0} and desc.instance("ref2").parameters == {"x_end": 1.5}
    results = _completed(sc)
    assert _columns(results, ["ref2.x_des"])[-1, 0] < _columns(results, ["ref1.x_des"])[-1, 0]


def test_an_fmu_file_is_the_same_as_the_projects_kind(tmp_path: Path) -> None:
    by_kind = _completed(_scenario(tmp_path, BASE.format(engine="auto") + SAME_REFERENCE))
    shutil.copyfile(fmu_path("cdpr_trajectory"), tmp_path / "reference.fmu")
    by_file = _completed(_scenario(tmp_path, BASE.format(engine="auto") +
                                   SAME_REFERENCE.replace('kind = "trajectory"', 'fmu = "reference.fmu"')))
    assert by_file.columns == by_kind.columns and by_file.data.tobytes() == by_kind.data.tobytes()


def test_the_canonical_form_reads_back_equal(tmp_path: Path) -> None:
    sc = _scenario(tmp_path, BASE.format(engine="auto") + SAME_REFERENCE)
    again = parse_scenario(scenario_to_dict(sc), "again")
    assert again.instances == sc.instances and again.connections == sc.connections


def test_a_run_with_an_extra_instance_replays_bit_for_bit(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE.format(engine="auto").replace("stop_time = 2.0", "stop_time = 0.5") + SAME_REFERENCE)
    assert main(["run", str(path), "--out", str(tmp_path / "run"), "--quiet", "--no-plots"]) == 0
    assert main(["replay", str(tmp_path / "run" / "run.json"), "--out", str(tmp_path / "again")]) == 0
    assert "identical" in capsys.readouterr().out.lower()


REFUSED = [
    ('name = "plant"\nkind = "trajectory"', "instance[0].name: the instance name 'plant' is taken"),
    ('name = "noise"\nkind = "trajectory"', "instance[0].name: 'noise' is reserved"),
    ('name = "9x"\nkind = "trajectory"', "instance[0].name: '9x' is not an instance name"),
    ('name = "r"', "instance[0]: give either kind"),
    ('name = "r"\nkind = "trajectory"\nfmu = "x.fmu"', "instance[0]: give either kind"),
    ('name = "r"\nkind = "gearbox"', "instance[0].kind"),
    ('name = "r"\nfmu = "missing.fmu"', "instance[0].fmu: FMU file"),
    ('name = "r"\nkind = "trajectory"\nafter = "observer"', "instance[0].after: no instance 'observer'"),
    ('name = "r"\nkind = "trajectory"\ncount = 0', "instance[0].count"),
    ('name = "r"\nkind = "trajectory"\ncount = 2\nparameters = { x_end = [1.0] }',
     r"instance\[0\]\.parameters\.x_end: 1 values for 2 instance"),
    ('name = "r"\nkind = "trajectory"\ninterface = "quantum"', "instance[0].interface"),
    ('name = "r"\nkind = "trajectory"\ncolour = 1', "instance[0].colour: unknown key"),
]


@pytest.mark.parametrize(("entry", "message"), REFUSED)
def test_bad_instance_entries_are_refused_with_the_key(tmp_path: Path, entry: str, message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        _scenario(tmp_path, BASE.format(engine="auto") + "[[instance]]\n" + entry + "\n")
    text = str(info.value)
    assert "\n" not in text and "s.toml" in text
    assert message in text or __import__("re").search(message, text), text


CONNECTIONS_REFUSED = [
    ('from = "reference.*"\nto = "controller.x"', "give both sides as .* or neither"),
    ('from = "ref{i}.x_des"\nto = "controller.x"', "must end the name of an [[instance]] entry with count >= 2"),
    ('from = "reference.*"\nto = "controller.*"\nextrapolation = "linear"', "not on a rule"),
]


@pytest.mark.parametrize(("entry", "message"), CONNECTIONS_REFUSED)
def test_bad_connection_templates_are_refused(tmp_path: Path, entry: str, message: str) -> None:
    text = BASE.format(engine="auto") + SAME_REFERENCE.split("[[connection]]")[0] + "[[connection]]\n" + entry + "\n"
    with pytest.raises(ScenarioError, match=None) as info:
        _scenario(tmp_path, text)
    assert message in str(info.value) and "connection[0]" in str(info.value)


def test_a_rule_between_instances_with_nothing_in_common_is_refused_when_built(tmp_path: Path) -> None:
    sc = _scenario(tmp_path, BASE.format(engine="auto") + SAME_REFERENCE.replace('to = "controller.*"',
                                                                                'to = "trajectory.*"'))
    with pytest.raises(ScenarioError, match=r"connection\[0\]: reference has no output named like an input"):
        robot_loop.build(sc)


def test_an_ssp_export_of_a_scenario_with_further_instances_is_refused(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE.format(engine="auto") + SAME_REFERENCE)
    assert main(["export", "ssp", "--scenario", str(path), "--out", str(tmp_path / "s.ssp")]) == 2
    err = capsys.readouterr().err.strip()
    assert "instance[0]" in err and "not exported yet" in err and "\n" not in err
    assert not (tmp_path / "s.ssp").exists()


def test_the_summary_measures_against_the_reference_the_controller_followed() -> None:
    from cdpr_cosim.runs.metrics import summarize

    sc = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "extra_reference.toml")
    results = _completed(sc)
    assert results.info.sources["controller.x_des"] == "reference.x_des"
    assert results.info.sources["plant.tension[1]"] == "controller.tension[1]"
    summary = summarize(results, sc)
    # the robot ends at the reference's (1.2, 1.2, 1.1), not at [trajectory] end = (2, 2, 1.5)
    assert summary["final_position_error_m"] < 1e-6 and summary["max_tracking_error_m"] < 1e-5
    x, y, z = _columns(results, ["plant.x", "plant.y", "plant.z"])[-1]
    assert np.allclose((x, y, z), (1.2, 1.2, 1.1), atol=1e-6)
