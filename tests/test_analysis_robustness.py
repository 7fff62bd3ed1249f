"""Robustness study: the perturbed controller model, the study file's validation, a short study."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis.robustness import Case, controller_model, load_study, run_study
from cdpr_cosim.analysis.robustness_random import settles
from cdpr_cosim.model.geometry import preset
from cdpr_cosim.scenario.validation import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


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


def _random_study(tmp_path: Path, random: str, cases: str = "", base: str | None = None) -> Path:
    scenario = base or str(SCENARIOS / "paper_nominal.toml")
    path = tmp_path / "random.toml"
    path.write_text(f'[study]\nname = "drawn"\nscenario = "{scenario}"\n{cases}[random]\n{random}\n')
    return path


@pytest.mark.parametrize(("table", "message"), [
    ("seed = 1", r"random\.draws: required"),
    ("draws = 3", r"random\.seed: required"),
    ("draws = 0\nseed = 1", r"random\.draws: must be >= 1"),
    ("draws = 1001\nseed = 1", r"random\.draws: must be <= 1000"),
    ("draws = true\nseed = 1", r"random\.draws: expected an integer"),
    ("draws = 2\nseed = -1", r"random\.seed: must be >= 0"),
    ("draws = 2\nseed = 1\nspread = 3", r"random\.spread: unknown key"),
    ("draws = 2\nseed = 1\npayload_mass_scale = 1.2", r"random\.payload_mass_scale: expected \[low, high\]"),
    ("draws = 2\nseed = 1\npayload_mass_scale = [1.2, 0.8]", r"payload_mass_scale: low 1\.2 is above high 0\.8"),
    ("draws = 2\nseed = 1\ncom_depth_scale = [0, 1]", r"com_depth_scale\[0\]: must be > 0"),
    ("draws = 2\nseed = 1\nanchor_offset = -0.01", r"random\.anchor_offset: must be >= 0"),
    ("draws = 2\nseed = 1\nanchor_offset = 2.0", r"random\.anchor_offset: must be <= 1"),
])
def test_random_table_errors(tmp_path: Path, table: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        load_study(_random_study(tmp_path, table))


def test_random_draws_fill_the_case_limit_at_most(tmp_path: Path) -> None:
    fixed = '[[case]]\nname = "exact"\n'
    with pytest.raises(ScenarioError, match=r"random\.draws: must be <= 999"):
        load_study(_random_study(tmp_path, "draws = 1000\nseed = 1", fixed))
    assert len(load_study(_random_study(tmp_path, "draws = 999\nseed = 1", fixed)).cases) == 1000


def test_random_draws_are_reproducible_and_within_their_ranges(tmp_path: Path) -> None:
    spec = "seed = 5\npayload_mass_scale = [0.8, 1.2]\ncom_depth_scale = [0.9, 0.9]\nanchor_offset = 0.02"
    ten = load_study(_random_study(tmp_path, f"draws = 10\n{spec}")).cases
    five = load_study(_random_study(tmp_path, f"draws = 5\n{spec}")).cases
    assert ten[:5] == five  # a draw does not depend on how many follow it
    assert [c.name for c in ten] == [f"draw {k}" for k in range(1, 11)]
    assert all(0.8 <= c.payload_mass_scale <= 1.2 and c.com_depth_scale == 0.9 for c in ten)
    assert len({c.payload_mass_scale for c in ten}) == 10
    offsets = np.array([list(c.anchor_offset.values()) for c in ten])
    assert offsets.shape == (10, 12) and np.all(np.abs(offsets) <= 0.02) and np.ptp(offsets) > 0.02
    other = load_study(_random_study(tmp_path, f"draws = 10\n{spec.replace('seed = 5', 'seed = 6')}")).cases
    assert other[0] != ten[0]


def test_short_random_study_writes_its_census(tmp_path: Path) -> None:
    base = tmp_path / "base.toml"
    base.write_text("[run]\nstop_time = 2.0\n[trajectory]\nduration = 2.0\nend = [1.2, 1.2, 1.1, 0.0]\n")
    study = load_study(_random_study(tmp_path, "draws = 3\nseed = 2\npayload_mass_scale = [0.95, 1.05]",
                                     '[[case]]\nname = "exact"\n', str(base)))
    rows, files = run_study(study, tmp_path / "out")
    assert [r.name for r in rows] == ["exact", "draw 1", "draw 2", "draw 3"]
    assert {f.name for f in files} == {"robustness.csv", "robustness.md", "robustness.png", "robustness_draws.csv"}
    md = (tmp_path / "out" / "robustness.md").read_text()
    held = sum(r.status == "completed" and r.max_tilt_deg < 90 for r in rows[1:])
    assert f"| holds | {held} | {held / 3:.3f} |" in md and "### drawn cases: 3 cases" in md
    settled = sum(settles(r) for r in rows[1:])
    assert f"| holds and settles (within 10 mm, residual sway below 0.05 deg) | {settled} |" in md
    assert "### fixed cases: 1 cases" in md
    draws = (tmp_path / "out" / "robustness_draws.csv").read_text().splitlines()
    assert len(draws) == 5 and draws[0].startswith("case,payload_mass_scale,com_depth_scale,anchor[1].x")
    assert float(draws[2].split(",")[1]) == pytest.approx(study.cases[1].payload_mass_scale, rel=1e-15)


def test_a_case_whose_controller_cannot_start_is_a_failed_row(tmp_path: Path) -> None:
    # anchor errors of about 2 cm (a draw found by a random study) for which the sway-damping law finds no static
    # equilibrium of its model near the platform's start tilt: the run fails in its initialization, without rows
    offsets = [0.016625, -0.018134, -0.018788, -0.019191, -0.009889, -0.010057, -0.0125, 0.002682, -0.018441,
               0.003616, -0.01336, 0.007115]
    names = [f"anchor[{i}].{c}" for i in range(1, 5) for c in "xyz"]
    table = ", ".join(f'"{n}" = {v}' for n, v in zip(names, offsets, strict=True))
    study = tmp_path / "study.toml"
    study.write_text(f'[study]\nname = "nostart"\nscenario = "{SCENARIOS / "paper_nominal.toml"}"\n[[case]]\n'
                     f'name = "no start"\npayload_mass_scale = 1.151077\ncom_depth_scale = 1.009322\n'
                     f'anchor_offset = {{ {table} }}\n')
    (row,), _ = run_study(load_study(study), tmp_path / "out", law="sway-damping")
    assert row.status != "completed" and np.isnan(row.min_tension_margin_N) and np.isnan(row.max_tilt_deg)
    assert "| no start | failed" in (tmp_path / "out" / "robustness.md").read_text()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_study_stopped_by_a_signal_writes_the_cases_done(tmp_path: Path, sig: signal.Signals) -> None:
    """SIGTERM or Ctrl-C ends a study after the case it arrives in: exit status 130, one line, the tables of the
    cases done saying so (before, every case's run took the signal for itself and the study went on)."""
    base = tmp_path / "base.toml"
    base.write_text("[run]\nstop_time = 2.0\n[trajectory]\nduration = 2.0\nend = [1.2, 1.2, 1.1, 0.0]\n")
    study = _random_study(tmp_path, "draws = 400\nseed = 3\npayload_mass_scale = [0.9, 1.1]", base=str(base))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cdpr_cosim.cli", "robustness", str(study), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.stderr is not None
    line = proc.stderr.readline()  # the first progress line: 40 cases done
    assert "40 of 400 cases" in line, line
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    name = "Ctrl-C" if sig == signal.SIGINT else "SIGTERM"
    done = int(stderr.split(f"interrupted ({name}) after ")[1].split(" of 400")[0])
    assert 40 <= done < 400 and "Traceback" not in stderr and stdout == ""
    md = (out / "robustness.md").read_text()
    assert f"**Interrupted ({name}) after {done} of 400 cases: these tables cover those.**" in md
    assert f"### drawn cases: {done} cases" in md
    assert len((out / "robustness_draws.csv").read_text().splitlines()) == done + 1
    assert len((out / "robustness.csv").read_text().splitlines()) == done + 1
