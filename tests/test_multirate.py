"""Multi-rate co-simulation: a component with its own step, a whole multiple of the exchange step
(``[run] component_steps``): the timing semantics of cosim/plan.py on both couplings, both engines bit for
bit, the single-rate plan unchanged, refused keys, replay."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.recorder import read_csv
from cdpr_cosim.runs.run import run_scenario, simulate
from cdpr_cosim.scenario.parse import parse_scenario
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

ROOT = Path(__file__).resolve().parents[1]

M = 5  # the controller's step in exchange steps
H = 0.002


def _sc(algorithm: str, engine: str = "native", m: int = M, **kw) -> Scenario:
    steps = {"controller": m * H} if m > 1 else {}
    return Scenario(stop_time=0.2, step=H, algorithm=algorithm, engine=engine, component_steps=steps, **kw)


def _controller_outputs(results) -> np.ndarray:  # noqa: ANN001
    cols = [i for i, n in enumerate(results.columns) if n in ("controller.tension[1]", "controller.tension[2]",
                                                              "controller.tension[3]", "controller.tension[4]")]
    return results.data[:, cols]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_engines_agree_bit_for_bit(algorithm: str) -> None:
    native, python = simulate(_sc(algorithm)), simulate(_sc(algorithm, "python"))
    assert native.status == python.status == "completed" and native.info.engine == "native"
    assert native.columns == python.columns and native.data.tobytes() == python.data.tobytes()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_slow_outputs_change_only_at_its_own_exchange_points(algorithm: str) -> None:
    u = _controller_outputs(simulate(_sc(algorithm)))
    changed = np.flatnonzero(np.any(np.diff(u, axis=0) != 0, axis=1)) + 1
    assert len(changed) > 0 and np.all(changed % M == 0)  # rows t_jm only, held in between


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_slow_component_steps_its_own_intervals(algorithm: str) -> None:
    """doStep(t_jm, m H) for j = 0, 1, ...: recorded from the component's own calls (Python engine)."""
    cosim = robot_loop.build(_sc(algorithm, "python"))
    calls = []
    controller = cosim.components["controller"]
    do_step = controller.do_step

    def spy(t: float, h: float) -> int:
        calls.append((t, h))
        return do_step(t, h)

    controller.do_step = spy
    try:
        cosim.initialize()
        assert cosim.run().status == "completed"
    finally:
        cosim.close()
    n = round(0.2 / H) // M
    assert calls == [(j * M * H, H * M) for j in range(n)]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_slow_controller_samples_like_the_single_rate_run_at_its_step(algorithm: str) -> None:
    """The controller at m H with the plant at H reads the plant and the trajectory where the single-rate run at
    m H does (Gauss-Seidel: at the end of its step; Jacobi: at its start): the two runs agree at t_jm up to
    the plant's internal rounding (its RK4 substeps are H / 1 against m H / m)."""
    multi = simulate(replace(_sc(algorithm), integrator_step=H))
    single = simulate(Scenario(stop_time=0.2, step=M * H, algorithm=algorithm, integrator_step=H))
    assert multi.columns == single.columns
    np.testing.assert_allclose(_controller_outputs(multi)[::M], _controller_outputs(single), rtol=0, atol=1e-8)


def test_a_step_equal_to_the_exchange_step_is_the_single_rate_plan() -> None:
    sc = parse_scenario({"run": {"stop_time": 0.2, "step": H, "component_steps": {"controller": H}}})
    assert sc.component_steps == {}
    cosim = robot_loop.build(sc)
    try:
        assert cosim.plan.schedule is None
    finally:
        cosim.close()
    multi = robot_loop.build(_sc("gauss-seidel"))
    try:
        assert multi.plan.schedule is not None and multi.plan.rates == {"controller": M}
    finally:
        multi.close()


@pytest.mark.parametrize(("steps", "extra", "message"), [
    ({"controller": 0.003}, {}, r"component_steps.controller: 0.003 s is not a whole multiple"),
    ({"controller": 0.03}, {}, r"stop time 0.2 s is not a whole multiple of 0.03 s"),
    ({"winch": 0.01}, {}, r"component_steps.winch: no component 'winch'"),
    ({"controller": "fast"}, {}, r"component_steps.controller: expected a number"),
    ({"controller": 0.01}, {"on_discard": "retry"}, r"run.component_steps: on_discard = \"retry\" cannot"),
])
def test_bad_component_steps_are_refused(steps: dict, extra: dict, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_scenario({"run": {"stop_time": 0.2, "step": H, "component_steps": steps, **extra}}, "s.toml")


def test_cli_refuses_a_bad_component_step_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[run]\nstop_time = 0.2\nstep = 0.002\ncomponent_steps = { controller = 0.005 }\n")
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "s.toml: run.component_steps.controller" in err
    assert not (tmp_path / "o").exists()


def test_replay_of_a_multi_rate_run_is_bit_identical(tmp_path: Path) -> None:
    outcome = run_scenario(_sc("jacobi"), tmp_path / "run", plots=False)
    assert outcome.exit_code == 0
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["scenario"]["effective"]["run"]["component_steps"] == {"controller": M * H}
    assert main(["replay", str(tmp_path / "run" / "run.json"), "--out", str(tmp_path / "again"), "--quiet"]) == 0
    np.testing.assert_array_equal(read_csv(tmp_path / "again" / "results.csv").data,
                                  read_csv(tmp_path / "run" / "results.csv").data)


def test_the_multirate_verb_tabulates_and_refuses_bad_steps(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text((ROOT / "scenarios" / "paper_nominal.toml").read_text().replace("stop_time = 20.0",
                                                                                        "stop_time = 0.5"))
    assert main(["multirate", str(scenario), "--steps", "5", "--out", str(tmp_path / "mr")]) == 0
    table = (tmp_path / "mr" / "multirate.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| gauss-seidel") or line.startswith("| jacobi")]
    assert len(rows) == 6 and all("completed" in r for r in rows), table  # base, multi, single per coupling
    for bad in ("nan", "0", "-2", "x", "3.3"):
        capsys.readouterr()
        assert main(["multirate", str(scenario), "--steps", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
