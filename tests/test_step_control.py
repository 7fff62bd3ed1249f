"""Adaptive exchange steps (``[run] step_control``, cdpr_cosim.cosim.step_control and .adaptive) on the robot as
it is built (scenarios/winch_paper.toml, shortened): ECCO's step sequence against a NumPy re-implementation of
libcosim's PI law on the residuals the run recorded; a rejected and retaken step against a fixed-step run with
that smaller step from the same state (bit for bit); a replay bit for bit; the bounds; the refusals (one line,
exit 2)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.step_control import StepControlError, step_control_from_table
from cdpr_cosim.runs.replay import replay
from cdpr_cosim.runs.run import run_scenario, simulate
from cdpr_cosim.runs.step_plot import plot_steps
from cdpr_cosim.scenario.parse import load_scenario, parse_scenario, scenario_to_dict
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
WINCH = SCENARIOS / "winch_paper.toml"


def winch_scenario(stop_time: float = 0.3, **control):  # noqa: ANN003, ANN201
    """winch_paper.toml over ``stop_time`` [s] in the Python engine, with ``[run] step_control = control``
    (none when empty)."""
    data = scenario_to_dict(load_scenario(WINCH))
    data["run"].update(stop_time=stop_time, engine="python")
    if control:
        data["run"]["step_control"] = control
    return parse_scenario(data, str(WINCH), WINCH.parent)


def pi_law_numpy(h0: float, eps: np.ndarray, p: dict) -> np.ndarray:
    """libcosim's ECCO step law (ecco_algorithm::adjust_step_size) written again: the step after each of the
    steps whose estimates are ``eps``, starting from ``h0``."""
    out, h, prev = [], h0, 0.0
    for e in eps:
        if e == 0.0 or prev == 0.0:
            new = h
        else:
            gain = np.clip(p["safety"] * np.power(e, -p["i_gain"] - p["p_gain"]) * np.power(prev, p["p_gain"]),
                           p["min_change_rate"], p["max_change_rate"])
            new = float(np.clip(gain * h, p["min_step"], p["max_step"]))
        prev = e
        out.append(new)
        h = new
    return np.array(out)


@pytest.fixture(scope="module")
def ecco_results():  # noqa: ANN201
    return simulate(winch_scenario(0.4, method="ecco", rtol=1e-3, max_step=0.004))


def test_eccos_steps_follow_the_pi_law_on_the_recorded_bond_residuals(ecco_results) -> None:  # noqa: ANN001
    """From the recorded bond-work columns alone: each step's energy residual over the bonds (velocity side's
    own work minus the force side's, relative to atol + rtol * the larger), then the PI law in NumPy: the
    steps the run took, except the last (cut to end at stop_time)."""
    r = ecco_results
    assert r.status == "completed", r.reason
    p = r.info.step_control["settings"]
    pairs = [(b["force_work"], b["velocity_work"]) for b in r.info.bonds if b["force_work"] and b["velocity_work"]]
    assert len(pairs) == 4  # the four cables against their winches
    d_force = np.diff(np.column_stack([r[f] for f, _ in pairs]), axis=0)
    d_vel = np.diff(np.column_stack([r[v] for _, v in pairs]), axis=0)
    e = np.abs(d_vel - d_force) / (p["atol"] + p["rtol"] * np.maximum(np.abs(d_force), np.abs(d_vel)))
    eps = np.sqrt(np.mean(e**2, axis=1))
    steps = r["step"][1:]
    predicted = pi_law_numpy(p["initial_step"], eps, p)
    assert steps[0] == p["initial_step"]
    np.testing.assert_allclose(steps[1:-1], predicted[:-2], rtol=1e-12, atol=0)
    assert np.ptp(steps[:-1]) > 0.5 * p["initial_step"]  # the law did move the step
    assert r.time[-1] == 0.4 and np.all(np.diff(r.time) > 0)
    assert r.info.step_control["rejected"] == 0  # ECCO never rolls back
    assert np.all(steps[:-1] <= p["max_step"]) and np.all(steps[:-1] >= p["min_step"])


def test_a_rejected_step_retaken_is_the_fixed_step_run_with_that_step() -> None:
    """The first step of 4 ms fails the input tolerance and is retaken, smaller, from the saved FMU states: its
    row is bit for bit the first row of a fixed-step run at that step (Python engine, same start)."""
    sc = winch_scenario(0.05, method="error", initial_step=0.004, max_step=0.004, min_step=1e-4, rtol=1e-3)
    adaptive = simulate(sc)
    assert adaptive.status == "completed", adaptive.reason
    assert adaptive.info.step_control["rejected"] >= 1
    h1 = float(adaptive["step"][1])
    assert h1 < 0.004
    cosim = robot_loop.build(sc)
    try:
        cosim.step_control = None
        fixed_cosim = type(cosim)(cosim.components, cosim.connections, h1, h1, cosim.algorithm, cosim.order,
                                  engine="python")
        fixed_cosim.initialize()
        fixed = fixed_cosim.run()
    finally:
        cosim.close()
    assert fixed.status == "completed", fixed.reason
    cols = fixed.columns
    a = np.array([adaptive[c][1] for c in cols])
    b = np.array([fixed[c][1] for c in cols])
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    assert adaptive.time[1] == fixed.time[1]


def test_an_adaptive_run_replays_bit_for_bit_and_records_its_steps(tmp_path: Path) -> None:
    sc = winch_scenario(0.2, method="error", rtol=2e-3)
    outcome = run_scenario(sc, tmp_path / "run", plots=False)
    assert outcome.exit_code == 0
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["step_control"]["method"] == "error"
    assert record["scenario"]["effective"]["run"]["step_control"]["method"] == "error"
    summary = (tmp_path / "run" / "summary.txt").read_text()
    assert "steps_rejected" in summary and "steps_accepted" in summary
    assert plot_steps(outcome.results, tmp_path / "step.png", "t").stat().st_size > 1000
    header = (tmp_path / "run" / "results.csv").read_text().split("\n", 1)[0].split(",")
    assert header[-1] == "step"
    verdict = replay(tmp_path / "run" / "run.json", tmp_path / "replay")
    assert verdict.identical, verdict.differences


def test_a_fixed_step_run_has_no_step_column() -> None:
    r = simulate(winch_scenario(0.01))
    assert "step" not in r.columns and r.info.step_control is None


@pytest.mark.parametrize("table, key", [
    ({"method": "ecco", "min_step": 0.01, "max_step": 0.001}, "run.step_control.min_step"),
    ({"method": "error", "rtol": 0.0}, "run.step_control.rtol"),
    ({"method": "error", "atol": -1e-3}, "run.step_control.atol"),
    ({"method": "ecco", "gain": 1.0}, "run.step_control.gain"),
    ({"method": "adaptive"}, "run.step_control.method"),
    ({"rtol": 1e-3}, "run.step_control.method"),
    ({"method": "ecco", "at_min_step": "maybe"}, "run.step_control.at_min_step"),
])
def test_bad_settings_are_refused_naming_the_key(table: dict, key: str) -> None:
    with pytest.raises(StepControlError, match=key.replace(".", r"\.")):
        step_control_from_table(table, 0.001)


def test_defaults_follow_the_runs_step() -> None:
    c = step_control_from_table({"method": "ecco"}, 0.002)
    assert (c.initial_step, c.min_step, c.max_step) == (0.002, 0.0002, 0.02)
    assert (c.safety, c.p_gain, c.i_gain, c.min_change_rate, c.max_change_rate) == (0.99, 0.2, 0.15, 0.2, 1.5)


def _scenario_file(tmp_path: Path, run_extra: str, base: Path = WINCH) -> Path:
    text = base.read_text().replace("[run]\n", f"[run]\n{run_extra}\n", 1)
    text = text.replace('file = "../robots/', f'file = "{SCENARIOS.parent}/robots/')
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("extra, words", [
    ('step_control = { method = "ecco", min_step = 0.01, max_step = 0.001 }', "run.step_control.min_step"),
    ('step_control = { method = "error", rtol = 0 }', "run.step_control.rtol"),
    ('step_control = { method = "error", speed = 1 }', "run.step_control.speed"),
    ('extrapolation = "linear"\nstep_control = { method = "ecco" }', "run.extrapolation"),
    ('record_every = 2\nstep_control = { method = "ecco" }', "run.record_every"),
    ('component_steps = { controller = 0.002 }\nstep_control = { method = "ecco" }', "run.component_steps"),
])
def test_the_command_line_refuses_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture, extra: str,
                                              words: str) -> None:
    path = _scenario_file(tmp_path, extra)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and words in err, err


def test_ecco_without_a_power_bond_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The rigid-cable paper scenario has no winch: no bond, nothing for ECCO to measure."""
    path = _scenario_file(tmp_path, 'step_control = { method = "ecco" }', SCENARIOS / "paper_nominal.toml")
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "power bond" in err and "run.step_control.method" in err, err


def test_the_sweeps_step_control_variants() -> None:
    """``[steps] algorithms = ["gauss-seidel", "gauss-seidel+ecco", "jacobi+error"]``: the adaptive variants carry
    the method with the sweep's step as initial step; the plain one has none (cdpr_cosim.studies.variants)."""
    from cdpr_cosim.studies.variants import VARIANTS, split_variant, variant_scenario

    assert {"gauss-seidel+ecco", "gauss-seidel+error", "jacobi+ecco", "jacobi+error"} <= set(VARIANTS)
    assert split_variant("jacobi+error") == ("jacobi", None)
    base = winch_scenario(0.4, method="error", rtol=5e-3)
    ecco = variant_scenario(base, 0.002, None, "gauss-seidel+ecco")
    assert (ecco.algorithm, ecco.step_control.method, ecco.step_control.initial_step) == ("gauss-seidel", "ecco", 0.002)
    assert ecco.step_control.rtol == 5e-3  # the scenario's own tolerance kept
    err = variant_scenario(base, 0.001, None, "jacobi+error")
    assert (err.algorithm, err.step_control.method, err.step_control.max_step) == ("jacobi", "error", 0.01)
    assert variant_scenario(base, 0.001, None, "gauss-seidel").step_control is None


def test_the_sweeps_energy_correction_variant() -> None:
    """``"gauss-seidel+energy"``: the fixed step with the bonds' energy correction (no step control); the plain
    variant keeps the scenario's own correction; the native engine is refused in one line naming the variant.
    Run over 0.3 s of winch_paper, the corrected variant's bond residual is smaller than the plain one's."""
    from cdpr_cosim.analysis.bond_audit import audit
    from cdpr_cosim.studies.variants import VARIANTS, variant_correction, variant_scenario

    assert {"gauss-seidel+energy", "jacobi+energy"} <= set(VARIANTS)
    assert variant_correction("jacobi+energy") == "energy" and variant_correction("jacobi+ecco") is None
    base = winch_scenario(0.3, method="ecco")
    corrected = variant_scenario(base, 0.001, None, "gauss-seidel+energy")
    assert (corrected.correction, corrected.step_control, corrected.step) == ("energy", None, 0.001)
    plain = variant_scenario(base, 0.001, None, "gauss-seidel")
    assert (plain.correction, plain.step_control) == ("none", None)
    residual = {}
    for name, sc in (("plain", plain), ("energy", corrected)):
        res = simulate(sc)
        assert res.status == "completed"
        residual[name] = sum(abs(a.residual) for a in audit(res, res.info.bonds))
    assert 0.0 < residual["energy"] < 0.8 * residual["plain"], residual  # measured 0.59 (2 s: 0.005)
    native = copy.deepcopy(base)
    native.engine = "native"
    with pytest.raises(ScenarioError, match=r"^[^\n]*'native' cannot run the variant jacobi\+energy"):
        variant_scenario(native, 0.001, None, "jacobi+energy")


def test_the_loops_estimate_is_the_numpy_formula() -> None:
    """error_estimate (Python floats, in the loop) against residual_error and input_error (NumPy) on random
    output vectors: the same estimate to rounding, for both methods."""
    from cdpr_cosim.cosim.step_control import error_estimate, input_error, residual_error

    rng = np.random.default_rng(3)
    y0, y1 = rng.normal(size=40), rng.normal(size=40)
    bonds, sources = np.array([[3, 7], [11, 2], [30, 31]]), np.array([0, 5, 9, 17, 39])
    for method, expected in (
            ("ecco", lambda c: residual_error(c, y1[bonds[:, 0]] - y0[bonds[:, 0]], y1[bonds[:, 1]] - y0[bonds[:, 1]])),
            ("error", lambda c: input_error(c, y0[sources], y1[sources]))):
        c = step_control_from_table({"method": method, "rtol": 1e-2, "atol": 1e-3}, 0.001)
        assert error_estimate(c, y0, y1, bonds, sources) == pytest.approx(expected(c), rel=1e-13)
        assert expected(c) > 1.0  # not a trivial value


def test_the_buffered_input_estimate_is_the_loops_float_for_float() -> None:
    """InputErrorEstimate (NumPy over reused buffers, what the error loop calls) gives error_estimate's eps bit for
    bit, call after call on the same buffers, over values of many magnitudes (the order of the sum matters at
    the last bit: it must add left to right as the Python loop does); no sources: 0."""
    from cdpr_cosim.cosim.step_control import InputErrorEstimate, error_estimate

    rng = np.random.default_rng(5)
    sources = np.unique(rng.integers(0, 90, 70))
    c = step_control_from_table({"method": "error", "rtol": 1e-3, "atol": 1e-6}, 0.001)
    estimate = InputErrorEstimate(c, sources)
    no_bonds = np.zeros((0, 2), dtype=int)
    for _ in range(200):
        y0 = rng.normal(size=90) * 10.0 ** rng.integers(-6, 6, 90)
        y1 = y0 * (1 + rng.normal(size=90) * 10.0 ** rng.integers(-8, 0))
        assert estimate(y0, y1) == error_estimate(c, y0, y1, no_bonds, sources)
    assert InputErrorEstimate(c, np.zeros(0, dtype=int))(y0, y1) == 0.0


def test_events_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = _scenario_file(tmp_path, 'step_control = { method = "ecco" }')
    path.write_text(path.read_text() + '\n[[event]]\nat = 0.5\nbias = { "plant.x" = 0.0 }\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "[[event]]" in err and "run.step_control" in err, err


@pytest.mark.parametrize("run_extra, key", [
    ('step_control = { method = "error" }', "run.step_control.method"),
    # the native engine (tests/test_native_adaptive.py) cannot call a component the master integrates
    ('engine = "native"\nstep_control = { method = "ecco" }', "run.engine"),
])
def test_error_control_refuses_a_model_exchange_component(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                          run_extra: str, key: str) -> None:
    """A Model Exchange plant is integrated by the master: its FMU state alone cannot take a step back."""
    path = tmp_path / "me.toml"
    path.write_text(f'[run]\nstop_time = 0.2\nstep = 0.001\n{run_extra}\n[plant]\ninterface = "model-exchange"\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Model Exchange" in err and key in err, err


def test_a_step_override_moves_the_default_bounds_but_not_the_given_ones() -> None:
    """``--step`` (with_overrides) re-derives the defaults (initial step, min_step = H / 10) from the new step;
    a bound the file gave stays."""
    from cdpr_cosim.scenario.parse import with_overrides

    sc = winch_scenario(0.4, method="ecco", max_step=0.004)
    moved = with_overrides(sc, step=0.0005)
    c = moved.step_control
    assert (c.initial_step, c.min_step, c.max_step) == (0.0005, 0.00005, 0.004)
    assert parse_scenario(scenario_to_dict(sc), str(WINCH), WINCH.parent).step_control == sc.step_control


def test_the_step_control_study_compares_every_coupling(tmp_path: Path) -> None:
    """The study's rows (cdpr_cosim.studies.step_control_study) on 0.3 s of winch_paper: one row per variant and
    setting, each measured against the reference; at the same step the energy-corrected row has less bond
    residual than the plain one, and the table and the three-panel figure are written."""
    from cdpr_cosim.studies.step_control_study import StudySettings, plot_study, run_study, write_table

    s = StudySettings(gauss_seidel=(0.001,), jacobi=(), corrected_gauss_seidel=(0.001,), corrected_jacobi=(),
                      ecco=(1e-3,), error=(), stop_time=0.3, reference_step=2.5e-4, fixed_engine="python")
    rows = run_study(WINCH, s, progress=False)
    by = {r["variant"]: r for r in rows}
    assert list(by) == ["fixed gauss-seidel", "corrected gauss-seidel", "ecco (gauss-seidel)"]
    assert all(r["status"] == "completed" and r["cpu_s"] > 0 and 0 < r["max_deviation_m"] < 1e-3 for r in rows)
    assert by["fixed gauss-seidel"]["steps"] == by["corrected gauss-seidel"]["steps"] == 300
    assert by["corrected gauss-seidel"]["bond_residual_abs_J"] < by["fixed gauss-seidel"]["bond_residual_abs_J"]
    write_table(rows, tmp_path)
    assert (tmp_path / "step_control.md").read_text().count("\n") == 2 + len(rows)
    assert plot_study(rows, tmp_path / "step_control.png", "test").stat().st_size > 10_000
