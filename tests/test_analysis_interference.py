"""Cable-cable distances, tension margins and the analyze verb on a short run."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis.interference import analyze_dir, segment_distance
from cdpr_cosim.cli import main
from cdpr_cosim.runs.run import run_scenario
from cdpr_cosim.scenario.parse import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def test_segment_distance_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    p1, q1, p2, q2 = (rng.normal(size=(40, 3)) for _ in range(4))
    q2[:5] = p2[:5] + (q1[:5] - p1[:5])  # parallel pairs
    d, s, t = segment_distance(p1, q1, p2, q2)
    u = np.linspace(0.0, 1.0, 401)
    for k in range(40):
        a = p1[k] + u[:, None] * (q1[k] - p1[k])
        b = p2[k] + u[:, None] * (q2[k] - p2[k])
        brute = np.linalg.norm(a[:, None] - b[None], axis=2).min()
        assert d[k] <= brute + 1e-12 and d[k] == pytest.approx(brute, abs=5e-3)
        c1, c2 = p1[k] + s[k] * (q1[k] - p1[k]), p2[k] + t[k] * (q2[k] - p2[k])
        assert np.linalg.norm(c1 - c2) == pytest.approx(d[k], abs=1e-12)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    sc = replace(load_scenario(SCENARIOS / "paper_nominal.toml"), stop_time=0.5)
    run_scenario(sc, out, plots=False)
    return out


def test_crossed_cables_2_and_4_are_reported_within_millimetres(short_run: Path, tmp_path: Path) -> None:
    analysis, files = analyze_dir(short_run, tmp_path)
    c = analysis.closest
    assert c["cables"] == [2, 4]
    assert 1e-3 < c["distance"] < 1e-2  # 5.2 mm at the start point (docs/model.md: "within millimetres")
    assert 0.0 < c["from_attachment_a"] < 1.0  # in the lower part of the cables, above the plate
    others = [v for k, v in c["pair_min"].items() if k != "2-4"]
    assert min(others) > 0.25
    assert any("cables 2 and 4 come within" in w for w in analysis.warnings)
    assert analysis.margin_applied.min() > 50.0
    assert np.all(analysis.condition_number > 100.0)
    assert {f.name for f in files} == {"analysis.csv", "analysis.json", "analysis.png"}


def test_analyze_cli(short_run: Path, tmp_path: Path, capsys) -> None:
    assert main(["analyze", str(short_run), "--out", str(tmp_path)]) == 0
    assert "cables 2 and 4" in capsys.readouterr().out
    assert main(["analyze", str(tmp_path / "nowhere")]) == 2
    assert "not a run directory" in capsys.readouterr().err
