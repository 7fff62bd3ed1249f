"""Robustness study: the perturbed controller model, the study file's validation, a short study."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis.robustness import Case, controller_model, load_study, run_study
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.scenario import ScenarioError

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def test_controller_model_of_a_perturbed_payload_and_depth() -> None:
    exact = controller_model("crossed", Case("exact"))
    ref = preset("crossed").fmu_parameters()
    assert exact == pytest.approx(ref, abs=1e-12)
    heavy = controller_model("crossed", Case("heavy", payload_mass_scale=1.2))
    assert heavy["mass"] == pytest.approx(34.0)
    d = (10 * 0.2 + 24 * 0.6) / 34  # combined CoM depth below the attachment plane
    assert heavy["attach[1].z"] == pytest.approx(d)
    deep = controller_model("crossed", Case("deep", com_depth_scale=1.2))
    assert deep["attach[1].z"] == pytest.approx(1.2 * ref["attach[1].z"])
    assert deep["inertia.xx"] > ref["inertia.xx"]
    off = controller_model("crossed", Case("off", anchor_offset={"anchor[2].x": 0.03}))
    assert off["anchor[2].x"] == pytest.approx(5.03) and off["anchor[1].x"] == 0.0


def test_study_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[study]\nscenario = "{SCENARIOS / "paper_nominal.toml"}"\n[[case]]\nname = "x"\n'
                   'anchor_offset = { "mass" = 1.0 }\n')
    with pytest.raises(ScenarioError, match=r"case\[0\]\.anchor_offset\.mass: unknown parameter"):
        load_study(bad)
    bad.write_text(f'[study]\nscenario = "{SCENARIOS / "paper_nominal.toml"}"\n[[case]]\npayload_mass_scale = -1\n')
    with pytest.raises(ScenarioError, match=r"payload_mass_scale: must be > 0"):
        load_study(bad)
    assert len(load_study(SCENARIOS / "robustness.toml").cases) >= 8


def test_short_study_orders_the_errors(tmp_path: Path) -> None:
    base = tmp_path / "base.toml"
    base.write_text("[run]\nstop_time = 3.0\n[trajectory]\nduration = 3.0\nend = [1.3, 1.3, 1.15, 0.0]\n")
    study = tmp_path / "study.toml"
    study.write_text('[study]\nname = "short"\nscenario = "base.toml"\n[[case]]\nname = "exact"\n'
                     '[[case]]\nname = "light"\npayload_mass_scale = 0.8\n')
    rows, files = run_study(load_study(study), tmp_path / "out")
    exact, light = rows
    assert exact.status == light.status == "completed"
    assert exact.max_tracking_error_m < 1e-4
    assert light.max_tracking_error_m > 10 * exact.max_tracking_error_m
    assert np.isfinite(light.min_tension_margin_N) and light.min_tension_margin_N > 0
    assert (tmp_path / "out" / "robustness.md").read_text().count("| completed |") == 2
    assert {f.name for f in files} == {"robustness.csv", "robustness.md", "robustness.png"}
