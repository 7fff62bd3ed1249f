"""A scenario's ``[[bond]]`` tables (cdpr_cosim.scenario.bonds, cdpr_cosim.system.bonds.declared_bonds): the bonds
declared by hand replace the ones the units give, in the ``bonds`` verb, a run's audit and ``ecco`` step
control; a declaration that the wiring or the units contradict is one line, exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system.robot_loop import build

ROOT = Path(__file__).resolve().parents[1]
CABLE_BONDS = "".join(f'\n[[bond]]\nforce = "plant.tension[{i}]"\nvelocity = "winch{i}.rest_length_rate"\n'
                      for i in range(1, 5))


def _scenario(tmp_path: Path, extra: str, run: str = "", file: str = "bonds.toml") -> Path:
    text = (ROOT / "scenarios" / "winch_damped.toml").read_text()
    text = text.replace('file = "../robots/', f'file = "{ROOT}/robots/')
    text = text.replace("stop_time = 20.0", "stop_time = 0.2", 1).replace("[run]\n", f"[run]\n{run}", 1)
    path = tmp_path / file
    path.write_text(text + extra)
    return path


def test_declared_bonds_replace_the_units_rule(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The four cable bonds declared: the verb lists those four (the units give eight: the drives' torque pairs
    too), the run records and audits them, with the residuals of the same bonds found by the units."""
    declared = _scenario(tmp_path, CABLE_BONDS)
    sc = load_scenario(declared)
    assert sc.bonds == tuple((f"plant.tension[{i}]", f"winch{i}.rest_length_rate") for i in range(1, 5))
    assert main(["bonds", str(declared)]) == 0
    text = capsys.readouterr().out
    assert "4 power bond(s)" in text and "declared by its [[bond]] tables" in text
    assert main(["bonds", str(ROOT / "scenarios" / "winch_damped.toml")]) == 0
    assert "8 power bond(s)" in capsys.readouterr().out
    out_declared, out_units = tmp_path / "declared", tmp_path / "units"
    assert main(["run", str(declared), "--out", str(out_declared), "--quiet", "--no-plots"]) == 0
    assert main(["run", str(_scenario(tmp_path, "", file="units.toml")), "--out", str(out_units), "--quiet",
                 "--no-plots"]) == 0
    capsys.readouterr()
    rec_d = json.loads((out_declared / "run.json").read_text())
    rec_u = json.loads((out_units / "run.json").read_text())
    assert len(rec_d["bonds"]) == 4 and len(rec_u["bonds"]) == 8
    assert rec_d["bonds"] == [b for b in rec_u["bonds"] if b["force_work"]]
    assert rec_d["summary"]["bond_residual_J"] == rec_u["summary"]["bond_residual_J"]
    assert (out_declared / "results.csv").read_bytes() == (out_units / "results.csv").read_bytes()
    # the scenario round-trips with its declarations (the replay's scenario)
    assert main(["replay", str(out_declared / "run.json"), "--out", str(tmp_path / "replay"), "--quiet"]) == 0


def test_ecco_steers_on_the_declared_bonds(tmp_path: Path) -> None:
    """ecco with only cable 1's bond declared takes other steps than with all four (its residual steers)."""
    one = CABLE_BONDS.split("\n[[bond]]")[1]
    steps = {}
    for label, extra in (("one", "\n[[bond]]" + one), ("all", CABLE_BONDS)):
        path = _scenario(tmp_path, extra, 'step_control = { method = "ecco" }\nengine = "python"\n')
        cosim = build(load_scenario(path))
        try:
            assert cosim.bonds.shape == ((1, 2) if label == "one" else (4, 2))
            cosim.initialize()
            res = cosim.run()
        finally:
            cosim.close()
        assert res.status == "completed"
        steps[label] = res["step"]
    assert len(steps["one"]) != len(steps["all"]) or (steps["one"] != steps["all"]).any()


@pytest.mark.parametrize(("extra", "message"), [
    ('\n[[bond]]\nforce = "plant.tension[1]"\n', r"bond\[1\]\.velocity: required"),
    ('\n[[bond]]\nforce = "plant.tension[1]"\nvelocity = "winch1.rest_length_rate"\nunit = "N"\n', "unit"),
    ('\n[[bond]]\nforce = "nobody.tension[1]"\nvelocity = "winch1.rest_length_rate"\n', "nobody.tension"),
    ('\n[[bond]]\nforce = "plant.tension[1]"\nvelocity = "plant.cable_length_rate[1]"\n', "one instance"),
    ('\n[[bond]]\nforce = "plant.tension[1]"\nvelocity = 3\n', "expected"),
    (CABLE_BONDS + CABLE_BONDS.split("\n[[bond]]")[1].join(["\n[[bond]]", ""]), "declared twice"),
])
def test_a_bad_declaration_is_refused_where_it_is_read(tmp_path: Path, extra: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        load_scenario(_scenario(tmp_path, extra))


@pytest.mark.parametrize(("force", "velocity", "message"), [
    ("plant.tension[1]", "winch1.rest_length", r"the units do not pair: .* in N, so its velocity must be in m/s"),
    ("winch1.rest_length_rate", "plant.tension[1]", "not a force"),
    ("plant.tension[1]", "winch2.rest_length_rate", "connected to 0 inputs"),
])
def test_a_declaration_the_wiring_contradicts_is_one_line_exit_2(tmp_path: Path, force: str, velocity: str,
                                                                   message: str) -> None:
    path = _scenario(tmp_path, f'\n[[bond]]\nforce = "{force}"\nvelocity = "{velocity}"\n')
    with pytest.raises(ScenarioError, match=message):
        build(load_scenario(path)).close()
    proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "run", str(path), "--quiet", "--no-plots",
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert "[[bond]] 1" in proc.stderr
