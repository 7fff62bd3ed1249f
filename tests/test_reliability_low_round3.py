"""The low families of round three: options an SSP run would ignore, an SSP run given to analyze, an empty scheduler
address, export values the controller cannot mean. Each a one-line refusal with exit status 2, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from cdpr_cosim.cli import main

ROOT = Path(__file__).resolve().parent.parent
NOMINAL = ROOT / "scenarios" / "paper_nominal.toml"


def _refused(capsys, argv: list[str], *words: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in words:
        assert word in err[0], err[0]


@pytest.fixture(scope="module")
def package(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ssp") / "nominal.ssp"
    assert main(["export", "ssp", "--scenario", str(NOMINAL), "--out", str(path)]) == 0
    return path


@pytest.mark.parametrize("option, words", [(["--format", "mat"], "--format mat: an SSP run writes results.csv"),
                                           (["--animate"], "--animate: an SSP run has no robot")])
def test_an_ssp_run_refuses_the_options_it_would_ignore(package, tmp_path, capsys, option, words):
    _refused(capsys, ["run", str(package), *option, "--out", str(tmp_path / "o"), "--quiet"], str(package), words)
    assert not (tmp_path / "o").exists()


def test_analyze_of_an_ssp_run_says_what_it_is(package, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(package), "--stop-time", "0.05", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    _refused(capsys, ["analyze", str(out)], "the run of an SSP package", "replay")


@pytest.mark.parametrize("address", ["", "  "])
def test_an_empty_scheduler_address_is_refused(tmp_path, capsys, address):
    _refused(capsys, ["census", str(ROOT / "scenarios" / "damped_noise.toml"), "--seeds", "2", "--scheduler", address,
                      "--out", str(tmp_path / "c"), "--quiet"], "--scheduler: an empty address")
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("params, words", [
    (["identify_count=2.5", "law=1"], "--param identify_count=2.5: must be an integer"),
    (["identify_every=1.5", "law=1"], "'identify_every' = 1.5 (an integer >= 1)"),
    (["identify_count=2"], "a setting of the sway-damping law (law = 1)"),
])
def test_export_refuses_controller_values_it_cannot_mean(tmp_path, capsys, params, words):
    argv = ["export", "controller", "--out", str(tmp_path / "c.fmu")]
    for p in params:
        argv += ["--param", p]
    _refused(capsys, argv, words)
    assert not (tmp_path / "c.fmu").exists()


@pytest.mark.parametrize("argv, words", [
    (["robot", str(ROOT / "robots" / "cogiro_8.toml"), "--out", "{tmp}/r.txt"], "a picture file ends in one of"),
    (["equilibria", "2", "2", "1.5", "--out", "/proc/no/such"], "--out /proc/no/such: cannot "),
    (["equilibria", "2", "2", "1.5", "--out", "/dev/null"], "--out /dev/null: exists and is not a directory"),
    (["stability", str(ROOT / "scenarios" / "damped_nominal.toml"), "--out", "/dev/null"],
     "--out /dev/null: exists and is not a directory"),
])
def test_special_output_paths_are_refused_in_one_line(tmp_path, capsys, argv, words):
    _refused(capsys, [a.replace("{tmp}", str(tmp_path)) for a in argv], words)


@pytest.mark.parametrize("edit, words", [("nan", "time of row 0 is nan"), ("back", "time of row 2 (0.0 s) does not "
                                                                                  "follow row 1's")])
@pytest.mark.parametrize("verb", ["analyze", "report", "animate"])
def test_a_results_table_whose_time_is_not_finite_and_increasing_is_refused(tmp_path, capsys, edit, words, verb):
    """Result files with NaN times reached the plots (a traceback in report); every reader now checks the
    time column where the table is read."""
    import hashlib
    import json

    out = tmp_path / "run"
    assert main(["run", str(NOMINAL), "--stop-time", "0.01", "--out", str(out), "--quiet", "--no-plots"]) == 0
    capsys.readouterr()
    lines = (out / "results.csv").read_text().splitlines()
    rows = [lines[0]] + lines[1:]
    if edit == "nan":
        rows[1] = "nan" + rows[1][rows[1].index(","):]
    else:
        rows[3] = "0.0" + rows[3][rows[3].index(","):]
    (out / "results.csv").write_text("\n".join(rows) + "\n")
    record = json.loads((out / "run.json").read_text())
    record["results_sha256"] = hashlib.sha256((out / "results.csv").read_bytes()).hexdigest()
    (out / "run.json").write_text(json.dumps(record))
    _refused(capsys, [verb, str(out)], "results.csv: ", words)


@pytest.mark.parametrize("scenario, words", [("winch_damped.toml", "elastic cables with their winches and drives"),
                                             ("robot_cogiro_8.toml", "this robot has 8 cables")])
def test_export_ssp_of_a_robot_it_cannot_hold_says_so(tmp_path, capsys, scenario, words):
    _refused(capsys, ["export", "ssp", "--scenario", str(ROOT / "scenarios" / scenario), "--out",
                      str(tmp_path / "p.ssp")], "an SSP package of this project holds the rigid 4-cable", words)
    assert not (tmp_path / "p.ssp").exists()
