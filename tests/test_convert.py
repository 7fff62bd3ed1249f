"""`cdpr-cosim convert`: a run's table in another format with its units, optionally its angles in degrees."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.recorder import read_csv
from cdpr_cosim.runs.results_io import read_results

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("convert") / "run"
    assert main(["run", str(ROOT / "scenarios" / "paper_nominal.toml"), "--stop-time", "0.05", "--out", str(out),
                 "--quiet", "--no-plots"]) == 0
    return out


def test_degrees_convert_exactly_the_angle_columns(run, tmp_path):
    assert main(["convert", str(run), "--out", str(tmp_path / "deg.csv"), "--degrees"]) == 0
    units = json.loads((tmp_path / "deg.units.json").read_text())
    recorded = json.loads((run / "run.json").read_text())["units"]
    raw, deg = read_csv(run / "results.csv"), read_csv(tmp_path / "deg.csv")
    assert deg.columns == raw.columns and np.array_equal(deg.time, raw.time)
    for column in raw.columns:
        if recorded[column].startswith("rad"):
            assert units[column] == recorded[column].replace("rad", "deg")
            assert np.array_equal(deg[column], raw[column] * (180.0 / math.pi)), column
        else:
            assert units[column] == recorded[column] and np.array_equal(deg[column], raw[column]), column
    assert units["plant.alpha"] == "deg" and units["plant.dgamma"] == "deg/s" and units["plant.x"] == "m"


def test_a_mat_copy_keeps_the_numbers_and_the_units(run, tmp_path):
    assert main(["convert", str(run), "--out", str(tmp_path / "r.mat")]) == 0
    table, raw = read_results(tmp_path / "r.mat"), read_csv(run / "results.csv")
    assert np.array_equal(table.data.view(np.int64), raw.data.view(np.int64))
    assert table.info.units == json.loads((run / "run.json").read_text())["units"]


@pytest.mark.parametrize("out, words", [("x.txt", "a results file ends in one of"), (".", "is a directory")])
def test_bad_outputs_are_one_line(run, tmp_path, capsys, out, words):
    target = tmp_path / out if out != "." else tmp_path / "d.csv"
    if out == ".":
        target.mkdir()
    assert main(["convert", str(run), "--out", str(target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]


def test_degrees_of_a_run_without_units_is_refused(run, tmp_path, capsys):
    import shutil

    old = tmp_path / "old"
    shutil.copytree(run, old)
    record = json.loads((old / "run.json").read_text())
    del record["units"]
    (old / "run.json").write_text(json.dumps(record))
    assert main(["convert", str(old), "--out", str(tmp_path / "o.csv"), "--degrees"]) == 2
    assert "has no units map" in capsys.readouterr().err
