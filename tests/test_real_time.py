"""Real-time pacing (``[run] real_time_factor``, ``--real-time``): the wall time it takes, the record in run.json,
the results unchanged, refused values."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.pacing import chunk_steps
from cdpr_cosim.runs.run import run_scenario, simulate
from cdpr_cosim.scenario.parse import parse_scenario
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError


@pytest.mark.parametrize("engine", ["native", "python"])
def test_a_paced_run_takes_its_simulated_time_and_changes_nothing(engine: str) -> None:
    paced = simulate(Scenario(stop_time=0.5, engine=engine, real_time_factor=1.0))
    plain = simulate(Scenario(stop_time=0.5, engine=engine))
    assert paced.data.tobytes() == plain.data.tobytes()
    rt = paced.info.real_time
    assert rt["factor"] == 1.0 and rt["chunk_steps"] <= chunk_steps(0.001, 1.0) == 10
    assert abs(paced.info.wall_time - 0.5) < 0.5 * 0.1 and abs(rt["achieved_factor"] - 1.0) < 0.1
    assert rt["chunks"] == -(-500 // rt["chunk_steps"]) and rt["worst_lateness_s"] >= 0.0
    assert plain.info.real_time is None


def test_a_factor_the_machine_cannot_keep_up_with_reports_late_chunks() -> None:
    res = simulate(Scenario(stop_time=0.2, engine="python", real_time_factor=1e5))
    rt = res.info.real_time
    assert rt["late_chunks"] > 0 and rt["worst_lateness_s"] > 0 and rt["achieved_factor"] < 1e5


def test_run_json_records_the_pacing_and_replay_reproduces_it(tmp_path: Path) -> None:
    outcome = run_scenario(Scenario(name="rt", stop_time=0.2, real_time_factor=2.0), tmp_path / "run", plots=False)
    assert outcome.exit_code == 0
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["scenario"]["effective"]["run"]["real_time_factor"] == 2.0
    assert record["real_time"]["factor"] == 2.0 and record["real_time"]["simulated_time_s"] == pytest.approx(0.2)
    assert main(["replay", str(tmp_path / "run" / "run.json"), "--out", str(tmp_path / "again"), "--quiet"]) == 0


@pytest.mark.parametrize(("value", "message"), [(0, "must be > 0"), (-1.0, "must be > 0"),
                                                ("fast", "expected a number"), (1e9, "real_time_factor")])
def test_bad_real_time_factors_are_refused(value: object, message: str) -> None:
    with pytest.raises(ScenarioError, match=rf"s.toml: run.real_time_factor: .*{message}|{message}"):
        parse_scenario({"run": {"real_time_factor": value}}, "s.toml")


def test_the_cli_option_is_checked_and_names_itself(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[run]\nstop_time = 0.1\n")
    assert main(["run", str(path), "--real-time", "-2", "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    assert "--real-time" in capsys.readouterr().err
    assert main(["run", str(path), "--real-time", "1e9", "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--real-time" in err and not (tmp_path / "o").exists()


def test_a_stop_request_ends_a_long_paced_wait_at_once() -> None:
    """A 0.5 s step at factor 0.01 waits 50 s after each step: a stop request (SIGTERM, Ctrl-C) is seen
    within the pacer's sleep slice, not when the wait is over."""
    import time

    from cdpr_cosim.system.robot_loop import build

    cosim = build(Scenario(stop_time=1.0, step=0.5, integrator_step=0.001, real_time_factor=0.01))
    cosim.initialize()
    t0 = time.perf_counter()
    try:
        results = cosim.run(should_stop=lambda: time.perf_counter() - t0 > 0.3)
    finally:
        cosim.close()
    assert results.status == "interrupted"
    assert time.perf_counter() - t0 < 2.0  # not 50 s
