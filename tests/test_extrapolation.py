"""Input extrapolation per connection (``[run] extrapolation``, ``[[connection]] extrapolation``): exact on
linear and quadratic signals, what a run applies, both engines bit for bit, hold unchanged, refused keys,
replay."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.interpreter import extrapolate
from cdpr_cosim.cosim.plan import Extrapolator, lagrange_weights
from cdpr_cosim.cosim.recorder import read_csv
from cdpr_cosim.runs.metrics import summarize
from cdpr_cosim.runs.run import run_scenario, simulate
from cdpr_cosim.scenario.parse import parse_scenario, with_overrides
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

H = 0.002
TENSIONS = [f"tension[{i}]" for i in range(1, 5)]


def _sc(algorithm: str, extrapolation: str, engine: str = "native", **kw) -> Scenario:
    return Scenario(stop_time=0.2, step=H, algorithm=algorithm, engine=engine, extrapolation=extrapolation, **kw)


@pytest.mark.parametrize(("order", "signal"), [
    (1, lambda t: 3.0 - 2.0 * t),
    (2, lambda t: 1.0 + 0.5 * t - 0.25 * t * t),
])
def test_extrapolation_is_exact_for_polynomials_of_its_order(order: int, signal) -> None:  # noqa: ANN001
    """After order + 1 exchanges the value is the signal at the middle of the next step, exactly (binary
    fractions on an integer grid); before, it uses the values there are (hold, then linear)."""
    y = np.zeros(1)
    plan = SimpleNamespace(y=y)
    weights = np.array([[lagrange_weights(min(r, order), 0.5)] for r in range(3)])
    e = Extrapolator(np.zeros(1), np.zeros(1, dtype=np.intp), None, np.zeros((3, 1)), weights,
                     np.zeros(1, dtype=np.int64))
    for k in range(6):
        y[0] = signal(float(k))
        extrapolate(plan, e, k)
        if k == 0:
            assert e.dst[0] == signal(0.0)
        if k >= order:
            assert e.dst[0] == signal(k + 0.5)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("extrapolation", ["linear", "quadratic"])
def test_engines_agree_bit_for_bit(algorithm: str, extrapolation: str) -> None:
    native, python = simulate(_sc(algorithm, extrapolation)), simulate(_sc(algorithm, extrapolation, "python"))
    assert native.status == python.status == "completed" and native.info.engine == "native"
    assert native.data.tobytes() == python.data.tobytes()
    hold = simulate(_sc(algorithm, "hold"))
    assert hold.data.tobytes() != native.data.tobytes()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_hold_is_the_plan_without_extrapolation(algorithm: str) -> None:
    explicit = parse_scenario({"run": {"stop_time": 0.2, "step": H, "algorithm": algorithm, "extrapolation": "hold"}})
    cosim = robot_loop.build(explicit)
    try:
        assert cosim.plan.extrapolators == []
    finally:
        cosim.close()
    assert simulate(explicit).data.tobytes() == simulate(_sc(algorithm, "hold")).data.tobytes()


def test_the_plant_applies_the_linear_extrapolation_of_the_commands() -> None:
    """Jacobi, linear: over [t_k, t_k+1) the plant gets 1.5 u(t_k) - 0.5 u(t_k-1) of the controller's recorded
    outputs (u(t_0) alone at k = 0), read from the set buffer when the plant steps (Python engine)."""
    cosim = robot_loop.build(_sc("jacobi", "linear", "python"))
    plant = cosim.components["plant"]
    (e,) = [e for e in cosim.plan.extrapolators if len(e.dst) == 4]
    applied = []
    do_step = plant.do_step

    def spy(t: float, h: float) -> int:
        applied.append(e.dst.copy())
        return do_step(t, h)

    plant.do_step = spy
    try:
        cosim.initialize()
        results = cosim.run()
    finally:
        cosim.close()
    u = results.data[:, [results.columns.index(f"controller.{v}") for v in TENSIONS]]
    applied = np.array(applied)
    assert np.array_equal(applied[0], u[0])
    assert np.array_equal(applied[1:], 1.5 * u[1:-1] + -0.5 * u[:-2] + 0.0 * u[:-2])


def test_an_order_names_its_extrapolation() -> None:
    assert parse_scenario({"run": {"stop_time": 0.2, "extrapolation": 2}}).extrapolation == "quadratic"


def test_a_connection_entry_extrapolates_that_input_only() -> None:
    data = {"run": {"stop_time": 0.2, "step": H, "algorithm": "jacobi"},
            "connection": [{"from": "controller.tension[1]", "to": "plant.tension[1]", "extrapolation": "linear"}]}
    sc = parse_scenario(data)
    assert sc.connection_extrapolation == {"plant.tension[1]": "linear"}
    cosim = robot_loop.build(sc)
    try:
        (e,) = cosim.plan.extrapolators
        rows = e.weights[2]  # with three values known: linear for tension[1], hold for the others
        assert rows[0].tolist() == [1.5, -0.5, 0.0] and all(r.tolist() == [1.0, 0.0, 0.0] for r in rows[1:4])
    finally:
        cosim.close()


@pytest.mark.parametrize(("data", "message"), [
    ({"run": {"extrapolation": "cubic"}}, r"run.extrapolation: .*cubic"),
    ({"run": {"extrapolation": 3}}, r"run.extrapolation: extrapolation order 3 is out of range"),
    ({"run": {"extrapolation": 1.5}}, r"run.extrapolation: expected a string"),
    ({"run": {"extrapolation": "linear", "on_discard": "retry"}}, r"run.extrapolation: on_discard = \"retry\""),
    ({"run": {"extrapolation": "linear", "step": H, "component_steps": {"controller": 0.01}}},
     r"run.extrapolation: \"linear\" is not combined with run.component_steps"),
    ({"connection": [{"from": "controller.tension[1]", "to": "plant.tension[1]", "extrapolation": "cubic"}]},
     r"connection\[0\].extrapolation"),
])
def test_bad_extrapolation_keys_are_refused(data: dict, message: str) -> None:
    data = {"run": {"stop_time": 0.2, **data.get("run", {})}, **{k: v for k, v in data.items() if k != "run"}}
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(data, "s.toml")


def test_cli_refuses_an_unknown_extrapolation_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "s.toml"
    path.write_text('[run]\nstop_time = 0.2\nextrapolation = "cubic"\n')
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "s.toml: run.extrapolation" in err
    assert not (tmp_path / "o").exists()


def test_replay_of_an_extrapolated_run_is_bit_identical(tmp_path: Path) -> None:
    outcome = run_scenario(_sc("jacobi", "quadratic"), tmp_path / "run", plots=False)
    assert outcome.exit_code == 0
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["scenario"]["effective"]["run"]["extrapolation"] == "quadratic"
    assert main(["replay", str(tmp_path / "run" / "run.json"), "--out", str(tmp_path / "again"), "--quiet"]) == 0
    np.testing.assert_array_equal(read_csv(tmp_path / "again" / "results.csv").data,
                                  read_csv(tmp_path / "run" / "results.csv").data)


def test_extrapolation_is_a_sweep_axis(tmp_path: Path) -> None:
    """``[steps] algorithms = ["jacobi", "jacobi+linear"]``: each variant its own rows, the variant's runs are
    the runs of the scenario with that extrapolation (bit for bit), no linearized prediction for it."""
    import shutil

    from cdpr_cosim.studies import load_study, run_sweep
    from cdpr_cosim.studies.executors import SerialExecutor
    from cdpr_cosim.studies.rows import read_rows

    data = Path(__file__).resolve().parent / "data"
    shutil.copy(data / "short_move.toml", tmp_path / "short_move.toml")
    (tmp_path / "study.toml").write_text(
        "[study]\nname = 'ex'\nscenario = 'short_move.toml'\nreference = 'finest'\n[steps]\nvalues = [0.01, 0.02]\n"
        "algorithms = ['jacobi', 'jacobi+linear']\n[stability]\nboundary = false\n[plots]\nenabled = false\n")
    study = load_study(tmp_path / "study.toml")
    run_sweep(study, tmp_path / "out", SerialExecutor())
    rows = read_rows(tmp_path / "out" / "sweep.csv")
    by = {(r["algorithm"], r["step"]): r for r in rows if r["phase"] == "sweep"}
    assert set(by) == {(a, h) for a in ("jacobi", "jacobi+linear") for h in (0.01, 0.02)}
    hold, linear = by[("jacobi", 0.02)], by[("jacobi+linear", 0.02)]
    assert linear["max_reference_deviation_m"] != hold["max_reference_deviation_m"]
    assert "held inputs only" in linear["predicted_growth_note"]
    sc = with_overrides(study.scenario, step=0.02, algorithm="jacobi", extrapolation="linear")
    assert summarize(simulate(sc), sc)["max_tracking_error_m"] == linear["max_tracking_error_m"]


def test_a_bad_sweep_variant_is_refused(tmp_path: Path) -> None:
    import shutil

    from cdpr_cosim.studies import StudyError, load_study

    shutil.copy(Path(__file__).resolve().parent / "data" / "short_move.toml", tmp_path / "short_move.toml")
    (tmp_path / "study.toml").write_text("[study]\nscenario = 'short_move.toml'\n[steps]\nvalues = [0.01]\n"
                                         "algorithms = ['jacobi+cubic']\n")
    with pytest.raises(StudyError, match=r"study.toml: steps.algorithms\[0\]: .*jacobi\+cubic"):
        load_study(tmp_path / "study.toml")
