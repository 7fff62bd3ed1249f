"""The stability cap of an adaptive step (``step_control.cap = "stability"``, cdpr_cosim.analysis.step_cap):
the settings (range, table read back uncapped), the cap applied to a run (steps never above cap_safety x the
boundary, run.json and summary.txt record it, a replay recomputes it), the rigid loop's boundary against the
along-path analysis it comes from, and the refusals (the paper's law has no boundary; a cap below min_step)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cdpr_cosim.analysis import step_cap
from cdpr_cosim.cli import main
from cdpr_cosim.cosim.step_control import StepControlError, step_control_from_table
from cdpr_cosim.runs.run import run_scenario
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, scenario_to_dict

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _scenario(name: str, stop_time: float, **control):  # noqa: ANN003, ANN202
    path = SCENARIOS / name
    data = scenario_to_dict(load_scenario(path))
    data["run"].update(stop_time=stop_time, step_control=control)
    return parse_scenario(data, str(path), path.parent)


@pytest.mark.parametrize("table, key", [
    ({"method": "ecco", "cap": "yes"}, "run.step_control.cap"),
    ({"method": "ecco", "cap": "stability", "cap_safety": 1.5}, "run.step_control.cap_safety"),
    ({"method": "ecco", "cap": "stability", "cap_safety": 0.0}, "run.step_control.cap_safety"),
])
def test_bad_cap_settings_are_refused_naming_the_key(table: dict, key: str) -> None:
    with pytest.raises(StepControlError, match=key.replace(".", r"\.")):
        step_control_from_table(table, 0.001)


def test_capped_lowers_max_and_initial_step_and_reads_back_uncapped() -> None:
    c = step_control_from_table({"method": "ecco", "max_step": 0.004, "initial_step": 0.003, "cap": "stability",
                                 "cap_safety": 0.5}, 0.001)
    capped = c.capped({"boundary_s": 0.004})
    assert (capped.max_step, capped.initial_step, capped.min_step) == (0.002, 0.002, c.min_step)
    assert capped.table() == c.table()  # a replay reads the settings as given and computes the cap again
    assert capped.cap_record["uncapped"] == {"max_step": 0.004, "initial_step": 0.003}
    loose = c.capped({"boundary_s": 1.0})  # a boundary far above max_step changes nothing
    assert (loose.max_step, loose.initial_step) == (0.004, 0.003)
    with pytest.raises(StepControlError, match="below min_step"):
        c.capped({"boundary_s": c.min_step})


def test_a_capped_run_steps_under_the_cap_records_it_and_replays(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                                                  ) -> None:
    """The cap's plumbing with a given boundary (the analysis itself in the slow tests below): winch_paper with
    ECCO up to 4 ms and a boundary of 2 ms: no step above 1.6 ms, some at it; run.json and summary.txt record
    it; a replay (the cap applied again) is bit for bit the run."""
    from cdpr_cosim.runs.replay import replay

    record = {"boundary_s": 0.002, "loop": "winch", "algorithm": "gauss-seidel", "where": "given", "how": "test"}
    monkeypatch.setattr(step_cap, "stability_boundary", lambda sc: dict(record))
    sc = _scenario("winch_paper.toml", 0.3, method="ecco", rtol=3e-2, initial_step=0.004, max_step=0.004,
                   cap="stability")
    outcome = run_scenario(step_cap.apply_stability_cap(sc), tmp_path / "run", plots=False)
    assert outcome.exit_code == 0, outcome.results.reason
    steps = outcome.results["step"][1:-1]
    assert steps.max() == 0.8 * 0.002 and steps[0] == 0.8 * 0.002  # the initial step lowered to the cap too
    saved = json.loads((tmp_path / "run" / "run.json").read_text())
    assert saved["step_control"]["settings"]["cap_record"]["cap_s"] == 0.8 * 0.002
    assert saved["scenario"]["effective"]["run"]["step_control"]["max_step"] == 0.004  # as given
    summary = (tmp_path / "run" / "summary.txt").read_text()
    assert "stability_boundary_s" in summary and "step_cap_s" in summary
    verdict = replay(tmp_path / "run" / "run.json", tmp_path / "replay")
    assert verdict.identical, verdict.differences


@pytest.mark.slow
def test_the_rigid_loops_cap_is_the_worst_boundary_along_the_path(tmp_path: Path) -> None:
    """damped_nominal (sway-damping law) with error control: the boundary is the along-path analysis' worst
    (the README's 3.87 ms at the start, Gauss-Seidel); every step the run takes is within 0.8 of it; run.json and
    summary.txt record both; a replay computes the cap again and reproduces the run bit for bit."""
    from cdpr_cosim.analysis.along_path import along_path

    sc = _scenario("damped_nominal.toml", 1.0, method="error", rtol=1e-2, max_step=0.01, cap="stability")
    outcome = run_scenario(step_cap.apply_stability_cap(sc), tmp_path / "run", plots=False)
    assert outcome.exit_code == 0, outcome.results.reason
    worst = along_path(sc, step_cap.PATH_POINTS, sc.step, [sc.algorithm], max_step=step_cap.SEARCH_MAX)
    boundary = worst.worst[sc.algorithm]["boundary_step"]
    assert 3e-3 < boundary < 5e-3
    record = json.loads((tmp_path / "run" / "run.json").read_text())["step_control"]
    cap = record["settings"]["cap_record"]
    assert cap["boundary_s"] == boundary and cap["cap_s"] == pytest.approx(0.8 * boundary, rel=1e-15)
    steps = outcome.results["step"][1:]
    assert steps.max() <= cap["cap_s"] and steps.max() > 0.9 * cap["cap_s"]  # the cap bound the steps
    summary = (tmp_path / "run" / "summary.txt").read_text()
    assert "stability_boundary_s" in summary and "step_cap_s" in summary
    from cdpr_cosim.runs.replay import replay

    verdict = replay(tmp_path / "run" / "run.json", tmp_path / "replay")  # the cap computed again, the same
    assert verdict.identical, verdict.differences


def test_the_paper_law_has_no_boundary_to_cap_at(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    text = (SCENARIOS / "paper_nominal.toml").read_text().replace(
        "[run]\n", '[run]\nstep_control = { method = "error", cap = "stability" }\n', 1)
    path = tmp_path / "s.toml"
    path.write_text(text.replace('file = "../robots/', f'file = "{SCENARIOS.parent}/robots/'))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and "run.step_control.cap" in err, err
    assert "no boundary" in err


def test_a_run_built_without_the_cap_is_refused() -> None:
    """The cap is computed by the scenario runner; a CoSimulation given cap = "stability" without it refuses."""
    from cdpr_cosim.system import robot_loop

    sc = _scenario("winch_paper.toml", 0.1, method="ecco", cap="stability")
    with pytest.raises(Exception, match="run.step_control.cap"):
        robot_loop.build(sc).close()


@pytest.mark.slow
def test_the_winch_loops_cap_bounds_ecco(tmp_path: Path) -> None:
    """winch_damped_ecco over 1 s: the whole winch loop's boundary (identified, start and hold) lies between the
    README's 1.51 ms at the start (Gauss-Seidel) and its 1.98 ms at the hold; ECCO never steps above 0.8 of it."""
    sc = _scenario("winch_damped_ecco.toml", 1.0, method="ecco", rtol=1e-3, min_step=1e-5, max_step=0.002,
                   cap="stability")
    outcome = run_scenario(step_cap.apply_stability_cap(sc), tmp_path / "run", plots=False)
    assert outcome.exit_code == 0, outcome.results.reason
    cap = outcome.results.info.step_control["settings"]["cap_record"]
    assert 1.4e-3 < cap["boundary_s"] < 1.6e-3 and cap["where"] == "the start (t = 0)"
    assert outcome.results["step"][1:].max() <= cap["cap_s"]
