"""Step-size studies: the study schema, step grids, bisection and fits, executors (serial, local processes,
Dask), the sweep's files, and the stability boundary checked against independent runs."""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_cosim.cli import main
from cdpr_cosim.runs.run import simulate
from cdpr_cosim.scenario.parse import load_scenario, with_overrides
from cdpr_cosim.studies import StudyError, load_study, run_sweep
from cdpr_cosim.studies.convergence import Bisection, admissible_n, fit_order
from cdpr_cosim.studies.executors import LocalExecutor, SerialExecutor, WorkerDied
from cdpr_cosim.studies.rows import COLUMNS, TIMING_COLUMNS, read_rows
from cdpr_cosim.studies.study import divisor_steps, log_range_steps

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"
SHORT_STUDY = DATA / "short_study.toml"
PAPER = ROOT / "scenarios" / "paper_nominal.toml"
STEP_SWEEP = ROOT / "scenarios" / "step_sweep.toml"
END = np.array([2.0, 2.0, 1.5])


def _study(tmp_path: Path, text: str, name: str = "study.toml"):
    """A study file in tmp_path whose base scenario is tests/data/short_move.toml."""
    shutil.copy(DATA / "short_move.toml", tmp_path / "short_move.toml")
    path = tmp_path / name
    path.write_text(text)
    return path


def _comparable(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    """Equal row for row, float for float (nan equal to nan), timing columns aside."""
    if len(a) != len(b):
        return False
    for ra, rb in zip(_comparable(a), _comparable(b), strict=True):
        if ra.keys() != rb.keys():
            return False
        for k in ra:
            x, y = ra[k], rb[k]
            if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
                continue
            if x != y:
                return False
    return True


# ------------------------------------------------------------------------------------------ schema

def test_the_shipped_study_files_load():
    study = load_study(STEP_SWEEP)
    assert study.algorithms == ["gauss-seidel", "jacobi"]
    assert study.reference == "continuous"
    assert study.steps[0] == pytest.approx(0.0005) and study.steps[-1] == pytest.approx(0.2)
    for h in study.steps:  # every step divides the 20 s exactly
        assert abs(20.0 / h - round(20.0 / h)) < 1e-9
    assert len(load_study(SHORT_STUDY).steps) == 4


@pytest.mark.parametrize("text, key, words", [
    ("[study]\nscenario = 'short_move.toml'\n[steps]\nvalues = [0.01, 0.003]\n", "steps.values[1]",
     "does not divide the stop time"),
    ("[study]\nscenario = 'short_move.toml'\nfoo = 1\n", "study.foo", "unknown key"),
    ("[study]\nscenario = 'short_move.toml'\n[stabilty]\n", "stabilty", "unknown section"),
    ("[study]\nscenario = 'missing.toml'\n", "study.scenario", "does not exist"),
    ("[steps]\nvalues = [0.01]\n", "study.scenario", "required"),
    ("[study]\nscenario = 'short_move.toml'\nreference = 'exact'\n", "study.reference", "not one of"),
    ("[study]\nscenario = 'short_move.toml'\n[steps]\nalgorithms = ['jacobi', 'newton']\n", "steps.algorithms[1]",
     "not one of"),
    ("[study]\nscenario = 'short_move.toml'\n[steps]\nseeds = [1, 2]\n", "steps.seeds", "no [[noise]]"),
    ("[study]\nscenario = 'short_move.toml'\n[steps]\nvalues = [0.01]\nmin = 0.001\n", "steps.min", "either"),
    ("[study]\nscenario = 'short_move.toml'\n[steps]\nmin = 0.1\nmax = 0.01\n", "steps.min", "must not exceed"),
    ("[study]\nscenario = 'short_move.toml'\n[stability]\nsettle_tolerance = -1\n", "stability.settle_tolerance",
     "> 0"),
    ("[study]\nscenario = 'short_move.toml'\n[stability]\nsettle_window = 5.0\n", "stability.settle_window",
     "shorter than the stop time"),
    ("[study]\nscenario = 'short_move.toml'\n[plots]\ntrajectories = [0.007]\n", "plots.trajectories[0]",
     "does not divide"),
    ("[study]\nscenario = 'short_move.toml'\nworkers = -1\n", "study.workers", ">= 0"),
])
def test_a_bad_study_is_refused_in_one_line_naming_file_and_key(tmp_path, text, key, words):
    path = _study(tmp_path, text)
    with pytest.raises(StudyError) as info:
        load_study(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path)), message
    assert key in message and words in message, message


def test_a_step_that_does_not_divide_names_the_nearest_that_do(tmp_path):
    path = _study(tmp_path, "[study]\nscenario = 'short_move.toml'\n[steps]\nvalues = [0.003]\n")
    with pytest.raises(StudyError, match=r"nearest steps that do: 0\.0025 or 0\.003125 s"):
        load_study(path)


def test_continuous_reference_is_refused_with_noise(tmp_path):
    scenario = (DATA / "short_move.toml").read_text() + \
        "\n[[noise]]\ninputs = 'plant.tension'\npower = 0.001\nsample_time = 0.01\n"
    (tmp_path / "noisy.toml").write_text(scenario)
    path = tmp_path / "s.toml"
    path.write_text("[study]\nscenario = 'noisy.toml'\n[steps]\nvalues = [0.01]\nseeds = [1, 2]\n")
    with pytest.raises(StudyError, match=r"study\.reference: 'continuous' is not available .*\[\[noise\]\]"):
        load_study(path)
    path.write_text("[study]\nscenario = 'noisy.toml'\nreference = 'finest'\n[steps]\nvalues = [0.002, 0.01]\n"
                    "seeds = [1, 2]\n")
    study = load_study(path)
    assert study.seeds == [1, 2]
    path.write_text("[study]\nscenario = 'noisy.toml'\nreference = 'finest'\n[steps]\nvalues = [0.02]\n")
    with pytest.raises(StudyError, match=r"steps\.values\[0\]: .*does not divide the noise sample time 0\.01 s"):
        load_study(path)


def test_the_cli_refuses_a_bad_study_with_exit_status_2(tmp_path, capsys):
    path = _study(tmp_path, "[study]\nscenario = 'short_move.toml'\n[steps]\nvalues = [0.03]\n")
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "steps.values[0]" in err and "Traceback" not in err
    assert not (tmp_path / "out" / "sweep.csv").exists()


# ------------------------------------------------------------------------------------------ step grids

def test_divisor_steps_of_20_s():
    steps = divisor_steps(20.0, [])
    assert len(steps) == 72  # 20 s = 2^8 5^7 us
    assert 0.0005 in steps and 0.2 in steps and 0.0625 in steps and 0.003 not in steps
    assert divisor_steps(20.0, [0.001]) == [h for h in steps if h <= 0.001 and round(1000 * h, 9) in
                                            (0.001, 0.002, 0.004, 0.005, 0.008, 0.01, 0.02, 0.025, 0.04, 0.05,
                                             0.1, 0.125, 0.2, 0.25, 0.5, 1.0)]


@settings(max_examples=60, deadline=None)
@given(stop=st.sampled_from([1.0, 4.0, 10.0, 20.0, 30.0, 12.5]),
       lo_exp=st.floats(-4.0, -2.0), span=st.floats(0.3, 2.5), count=st.integers(1, 20))
def test_log_range_steps_divide_the_stop_time_and_stay_in_range(stop, lo_exp, span, count):
    lo = 10.0 ** lo_exp
    hi = min(lo * 10.0**span, stop)
    try:
        steps = log_range_steps(lo, hi, count, stop, [])
    except StudyError:  # no divisor in the range: said so, never a wrong step
        assert not [h for h in divisor_steps(stop, []) if lo * (1 - 1e-9) <= h <= hi * (1 + 1e-9)]
        return
    assert steps == sorted(set(steps)) and 1 <= len(steps) <= count
    for h in steps:
        assert lo * (1 - 1e-9) <= h <= hi * (1 + 1e-9)
        n = stop / h
        assert abs(n - round(n)) < 1e-9 * n


# ------------------------------------------------------------------------------------------ bisection, fit

@settings(max_examples=80, deadline=None)
@given(n_unstable=st.integers(1, 500), gap=st.integers(2, 3000), data=st.data())
def test_bisection_finds_the_exact_threshold_on_the_grid(n_unstable, gap, data):
    n_stable = n_unstable + gap
    threshold = data.draw(st.integers(n_unstable + 1, n_stable))  # stable iff n >= threshold
    chain = Bisection(20.0, n_stable, n_unstable, lambda n: True)
    probes = 0
    while (n := chain.next_n()) is not None:
        chain.record(n, n >= threshold)
        probes += 1
    assert (chain.n_stable, chain.n_unstable) == (threshold, threshold - 1)
    assert chain.largest_stable_step == 20.0 / threshold
    assert probes <= math.ceil(math.log2(gap)) + 1


def test_bisection_keeps_to_admissible_steps_and_honours_the_tolerance():
    ok = admissible_n(20.0, [0.1])  # H = 20 / n must divide 0.1 s: n a multiple of 200
    assert [n for n in range(1, 1001) if ok(n)] == [200, 400, 600, 800, 1000]
    chain = Bisection(20.0, 1000, 200, ok)
    tried = []
    while (n := chain.next_n()) is not None:
        tried.append(n)
        chain.record(n, n >= 600)
    assert all(n % 200 == 0 for n in tried)
    assert (chain.n_stable, chain.n_unstable) == (600, 400)
    loose = Bisection(20.0, 1000, 900, lambda n: True, tolerance=0.2)
    assert loose.next_n() is None  # 1000 / 900 - 1 = 0.11 <= 0.2


@pytest.mark.parametrize("order", [0.5, 1.0, 2.0])
def test_fit_order_recovers_a_power_law(order):
    steps = [0.001, 0.002, 0.005, 0.01, 0.02]
    errors = [3.0 * h**order for h in steps]
    fit = fit_order(steps, errors)
    assert fit["order"] == pytest.approx(order, abs=1e-9)
    assert fit["constant"] == pytest.approx(3.0, rel=1e-9)
    assert fit["points"] == 5
    # against the finest run (h = 0.001): e = C (H^p - h^p); the plain line would be biased
    biased = [3.0 * (h**order - 0.001**order) for h in steps]
    assert fit_order(steps, biased, reference_step=0.001)["order"] == pytest.approx(order, abs=1e-6)
    assert abs(fit_order(steps[1:], biased[1:])["order"] - order) > 0.05
    assert math.isnan(fit_order([0.01], [1e-3])["order"])


def test_fit_order_of_errors_that_do_not_shrink_with_the_step():
    """Deviations that fall as H grows (a controller redesigned for each step) give a line of negative slope:
    the fit against the finest run starts inside its bounds and ends at the smallest order allowed."""
    steps = [0.002, 0.004, 0.008, 0.016]
    fit = fit_order(steps, [4e-3, 3e-3, 2e-3, 1e-3], reference_step=0.001)
    assert fit["points"] == 4 and fit["order"] == pytest.approx(0.05)


# ------------------------------------------------------------------------------------------ executors

def test_local_executor_survives_a_worker_that_dies():
    ex = LocalExecutor(2)
    try:
        tickets = {ex.submit(math.sqrt, 4.0): 2.0, ex.submit(os._exit, 3): None, ex.submit(math.sqrt, 9.0): 3.0,
                   ex.submit(math.sqrt, -1.0): "error", ex.submit(math.sqrt, 16.0): 4.0}
        seen = {}
        while ex.pending:
            ticket, value, error = ex.next_done()
            seen[ticket] = (value, error)
    finally:
        ex.close()
    assert set(seen) == set(tickets)
    for ticket, expected in tickets.items():
        value, error = seen[ticket]
        if expected is None:
            assert isinstance(error, WorkerDied)
        elif expected == "error":
            assert isinstance(error, ValueError)
        else:
            assert error is None and value == expected


class _Faulty:
    """An executor that reports an error for the ``bad``-th job collected and, after ``stop_after`` jobs,
    raises KeyboardInterrupt (a Ctrl-C in the middle of a sweep)."""

    def __init__(self, bad: int | None = None, stop_after: int | None = None) -> None:
        self.inner = SerialExecutor()
        self.name = "faulty serial"
        self.bad, self.stop_after, self.count = bad, stop_after, 0

    def submit(self, fn, arg):
        return self.inner.submit(fn, arg)

    @property
    def pending(self):
        return self.inner.pending

    def next_done(self):
        if self.stop_after is not None and self.count >= self.stop_after:
            raise KeyboardInterrupt
        ticket, value, error = self.inner.next_done()
        self.count += 1
        if self.count == self.bad:
            return ticket, None, RuntimeError("injected failure")
        return ticket, value, error

    def close(self, cancel=False):
        self.inner.close()


def _paper_study(tmp_path: Path, steps: list[float], algorithms: list[str], boundary: bool,
                 reference: str = "finest"):
    shutil.copy(PAPER, tmp_path / "paper_nominal.toml")
    text = (f"[study]\nname = 'paper_coarse'\nscenario = 'paper_nominal.toml'\nreference = '{reference}'\n"
            f"[steps]\nvalues = {steps}\nalgorithms = {algorithms}\n[stability]\nboundary = {str(boundary).lower()}\n"
            "[plots]\nenabled = false\n")
    (tmp_path / "study.toml").write_text(text)
    return load_study(tmp_path / "study.toml")


def test_a_failing_job_is_a_row_and_the_sweep_goes_on(tmp_path):
    study = load_study(SHORT_STUDY)
    study.algorithms = ["gauss-seidel"]
    result = run_sweep(study, tmp_path, _Faulty(bad=3))  # job 1 is the reference, then the runs
    rows = read_rows(tmp_path / "sweep.csv")
    assert len(rows) == 4
    errors = [r for r in rows if r["status"] == "error"]
    assert len(errors) == 1 and errors[0]["reason"] == "error: RuntimeError: injected failure"
    assert not errors[0]["stable"]
    assert sum(r["status"] == "completed" and r["stable"] for r in rows) == 3
    assert len(result.errors) == 1


def test_finished_runs_are_on_disk_when_the_sweep_is_interrupted(tmp_path):
    study = load_study(SHORT_STUDY)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(study, tmp_path, _Faulty(stop_after=4))  # the reference and three runs
    rows = read_rows(tmp_path / "sweep.csv")
    assert len(rows) == 3
    assert all(r["status"] == "completed" and r["max_reference_deviation_m"] > 0 for r in rows)


# ------------------------------------------------------------------------------------------ the sweep

@pytest.fixture(scope="module")
def serial_short(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(load_study(SHORT_STUDY), out, SerialExecutor()), out


def test_sweep_files_and_zero_order_hold_convergence(serial_short):
    result, out = serial_short
    rows = read_rows(out / "sweep.csv")
    header = (out / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header == list(COLUMNS) and "step" in header and "stable" in header
    assert len(rows) == 8 and all(r["stable"] for r in rows)
    for alg in ("gauss-seidel", "jacobi"):
        group = sorted((r for r in rows if r["algorithm"] == alg), key=lambda r: r["step"])
        dev = [r["max_reference_deviation_m"] for r in group]
        assert all(b > a for a, b in zip(dev, dev[1:], strict=False))  # the error grows with the step
        fit = next(f for f in result.fits if f["algorithm"] == alg)
        assert 0.9 < fit["order"] < 1.1, fit  # zero-order hold: first order
        assert fit["points"] == 4
        # the deviation from the continuous loop is the tracking error here (the continuous loop tracks exactly)
        for r in group:
            assert r["max_tracking_error_m"] == pytest.approx(r["max_reference_deviation_m"], rel=1e-3)
    # Jacobi's extra one-step delay costs about three times the error of Gauss-Seidel at the same step
    gs = {r["step"]: r["max_reference_deviation_m"] for r in rows if r["algorithm"] == "gauss-seidel"}
    ja = {r["step"]: r["max_reference_deviation_m"] for r in rows if r["algorithm"] == "jacobi"}
    assert all(2.5 < ja[h] / gs[h] < 3.5 for h in gs)
    md = (out / "sweep.md").read_text()
    assert "## Convergence order" in md and "simulate_continuous" in md and md.count("| sweep |") == 8


def test_local_parallel_runs_equal_serial_runs_bit_for_bit(serial_short, tmp_path):
    serial, serial_out = serial_short
    parallel = run_sweep(load_study(SHORT_STUDY), tmp_path, LocalExecutor(2))
    assert parallel.executor.startswith("local processes (2 workers")
    assert _same_rows(serial.rows, parallel.rows)
    assert _same_rows(read_rows(serial_out / "sweep.csv"), read_rows(tmp_path / "sweep.csv"))
    assert [f["order"] for f in serial.fits] == [f["order"] for f in parallel.fits]


def test_dask_runs_equal_local_runs(serial_short, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    serial, _ = serial_short
    study = load_study(SHORT_STUDY)
    study.algorithms = ["jacobi"]
    study.steps = [0.005, 0.02]
    local = run_sweep(study, None, LocalExecutor(2))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        study.scheduler = cluster.scheduler_address
        dask = run_sweep(study, tmp_path)  # the study's scheduler: the same path as --scheduler
    assert dask.executor.startswith(f"dask cluster at {cluster.scheduler_address}")
    assert len(dask.rows) == 2
    assert _same_rows(local.rows, dask.rows)
    assert _same_rows([r for r in serial.rows if r["algorithm"] == "jacobi" and r["step"] in (0.005, 0.02)],
                      dask.rows)


def test_the_cli_runs_a_sweep(tmp_path, capsys):
    path = _study(tmp_path, "[study]\nscenario = 'short_move.toml'\nreference = 'finest'\n"
                            "[steps]\nvalues = [0.01, 0.02]\n[stability]\nboundary = false\n")
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "0", "--quiet", "--keep-runs"]) == 0
    out = capsys.readouterr().out
    assert "convergence order" in out and "results in" in out
    files = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"sweep.csv", "sweep.md", "study.json", "error_vs_step.png", "margins_vs_step.png",
            "trajectories_position_error.png"} <= files
    rows = read_rows(tmp_path / "out" / "sweep.csv")
    assert [r["max_reference_deviation_m"] == 0.0 for r in rows] == [True, False]  # the finest is the reference
    kept = sorted(p.name for p in (tmp_path / "out" / "runs").iterdir())
    assert kept == ["sweep_gauss-seidel_n200_seed0", "sweep_gauss-seidel_n400_seed0"]
    assert all((tmp_path / "out" / "runs" / k / "results.csv").is_file() for k in kept)


# ------------------------------------------------------------------------------------------ the boundary

def _settles(step: float, algorithm: str, scenario_path: Path = PAPER, tol: float = 1e-3) -> bool:
    """An independent run of the scenario: it completed and, over its last second, stayed within ``tol`` of the
    end point, held there by commands within the tension limits (a run whose cables slam between the limits
    is diverging, even while the platform's inertia still keeps it near the point)."""
    sc = with_overrides(load_scenario(scenario_path), step=step, algorithm=algorithm)
    results = simulate(sc)
    if results.status != "completed":
        return False
    last = results.time >= sc.stop_time - 1.0 - 1e-9
    p = results.stack(["plant.x", "plant.y", "plant.z"])[last]
    near = bool(np.all(np.linalg.norm(p - np.asarray(sc.end[:3]), axis=1) <= tol))
    return near and not np.any(results["controller.saturated"][last] > 0.5)


def _check_boundary(result, algorithm: str) -> dict:
    b = next(b for b in result.boundaries if b["algorithm"] == algorithm)
    assert b["found"], b
    assert b["n_stable"] == b["n_unstable"] + 1  # adjacent on the grid H = 20 s / n
    assert b["largest_stable_step"] == 20.0 / b["n_stable"]
    assert _settles(b["largest_stable_step"], algorithm), "just below the boundary it must settle on (2, 2, 1.5)"
    assert not _settles(b["smallest_unstable_step"], algorithm), "just above the boundary it must not"
    return b


def test_boundary_is_real_on_the_paper_scenario_gauss_seidel(tmp_path):
    """Fast variant: Gauss-Seidel only, coarse steps (the runs at 10..100 ms take a fraction of a second)."""
    study = _paper_study(tmp_path, [0.01, 0.05, 0.1], ["gauss-seidel"], boundary=True)
    result = run_sweep(study, None, SerialExecutor())
    rows = {r["step"]: r for r in result.rows if r["phase"] == "sweep"}
    assert rows[0.01]["stable"] and rows[0.05]["stable"]
    assert not rows[0.1]["stable"] and rows[0.1]["status"] == "failed"
    assert rows[0.1]["reason"].startswith("failed at t = ")
    b = _check_boundary(result, "gauss-seidel")
    assert 0.05 < b["largest_stable_step"] < 0.1
    assert b["runs"] == sum(r["phase"] == "boundary" for r in result.rows)


@pytest.mark.slow
def test_default_study_on_the_paper_scenario(tmp_path):
    """The shipped study: order about one for both coupling orders, boundaries real for both."""
    result = run_sweep(load_study(STEP_SWEEP), tmp_path)
    for fit in result.fits:
        assert 0.9 < fit["order"] < 1.1, fit
        assert fit["points"] >= 5
    gs = _check_boundary(result, "gauss-seidel")
    ja = _check_boundary(result, "jacobi")
    assert ja["largest_stable_step"] < gs["largest_stable_step"]  # Jacobi's one-step delay costs stability
    assert {"sweep.csv", "sweep.md", "error_vs_step.png", "margins_vs_step.png"} <= \
        {p.name for p in tmp_path.iterdir()}


def test_a_bad_scheduler_address_is_a_one_line_error(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    assert main(["sweep", str(SHORT_STUDY), "--out", str(tmp_path), "--scheduler", "bogus://nowhere", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cdpr-cosim: error: cannot connect to the Dask scheduler at bogus://nowhere")
    assert "\n" not in err


def test_noise_seeds_are_an_axis(tmp_path):
    scenario = (DATA / "short_move.toml").read_text() + \
        "\n[[noise]]\ninputs = 'plant.tension'\npower = 0.001\nsample_time = 0.01\n"
    (tmp_path / "noisy.toml").write_text(scenario)
    (tmp_path / "s.toml").write_text("[study]\nscenario = 'noisy.toml'\nreference = 'finest'\n[steps]\n"
                                     "values = [0.005, 0.01]\nseeds = [1, 2]\n[stability]\nboundary = false\n"
                                     "[plots]\nenabled = false\n")
    result = run_sweep(load_study(tmp_path / "s.toml"), tmp_path / "out", SerialExecutor())
    rows = read_rows(tmp_path / "out" / "sweep.csv")
    assert [(r["seed"], r["step"]) for r in rows] == [(1, 0.005), (1, 0.01), (2, 0.005), (2, 0.01)]
    assert all(r["stable"] for r in rows)
    by = {(r["seed"], r["step"]): r for r in rows}
    assert by[(1, 0.005)]["max_reference_deviation_m"] == 0.0 == by[(2, 0.005)]["max_reference_deviation_m"]
    assert by[(1, 0.01)]["max_reference_deviation_m"] > 0
    # the noise differs between seeds, so do the runs; each seed is its own group with its own fit
    assert by[(1, 0.01)]["rms_tracking_error_m"] != by[(2, 0.01)]["rms_tracking_error_m"]
    assert [(f["seed"], f["points"]) for f in result.fits] == [(1, 1), (2, 1)]


def test_a_run_chattering_at_the_tension_limits_is_not_stable():
    """The sweep's verdict reads the time at a tension limit after the first second against
    ``[stability] limit_time`` (0.1 s): a loop that ends near the point while it chatters between the limits
    is unstable, with that reason."""
    from cdpr_cosim.studies.metrics import classify
    from cdpr_cosim.studies.study import Criteria

    row = {"status": "completed", "failure_time_s": math.nan, "run_reason": "", "max_tilt_deg": 1.0,
           "settle_saturated_rows": 0.0, "settle_position_error_m": 1e-5, "settle_gamma_error_rad": 1e-6,
           "sway_growth": 1.0, "time_at_tension_limit_after_1s_s": 0.05}
    assert classify(row, Criteria(), True) == (True, "")
    stable, reason = classify({**row, "time_at_tension_limit_after_1s_s": 5.1}, Criteria(), True)
    assert not stable and reason == "5.1 s at a tension limit after the first second (limit 0.1 s)"
    assert classify({**row, "time_at_tension_limit_after_1s_s": 5.1}, Criteria(limit_time=6.0), True)[0]


# ------------------------------------------------------------------------------ every cable taut ([stability] taut)

def test_the_taut_criterion_refuses_a_run_whose_cables_chatter() -> None:
    """winch_damped (winch_step_sweep.toml's scenario, 16 s) at H = 2 ms with Gauss-Seidel: past the whole loop's
    linear boundary (1.51 ms at the start) the cables chatter between slack and high tension, while the platform
    still ends within the sweep's 1 mm: settled by position alone, refused with ``taut``; at 1.6 ms, below the
    sweep's taut boundary (1.805 ms), the cables stay taut and the run passes both."""
    from dataclasses import replace

    from cdpr_cosim.studies.metrics import run_metrics

    study = load_study(ROOT / "scenarios" / "winch_step_sweep.toml")
    assert study.criteria.taut
    loose = replace(study.criteria, taut=False)
    chatter = with_overrides(study.scenario, step=0.002)
    row_taut, row_loose = (run_metrics(simulate(chatter), chatter, c) for c in (study.criteria, loose))
    assert row_loose["stable"], row_loose["reason"]
    assert not row_taut["stable"] and "a cable went slack in the last 1 s" in row_taut["reason"]
    assert row_taut["settle_min_tension_N"] == 0.0
    calm = with_overrides(study.scenario, step=0.0016)
    row = run_metrics(simulate(calm), calm, study.criteria)
    assert row["stable"], row["reason"]
    assert row["settle_min_tension_N"] > 10.0


def test_the_taut_key_is_a_boolean(tmp_path: Path) -> None:
    text = (ROOT / "scenarios" / "winch_step_sweep.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text.replace("taut = true", "taut = 2").replace('scenario = "winch_damped.toml"',
                                                                    f'scenario = "{ROOT}/scenarios/winch_damped.toml"'))
    with pytest.raises(StudyError, match="stability.taut"):
        load_study(path)
    path.write_text(text.replace("taut = true", "").replace('scenario = "winch_damped.toml"',
                                                            f'scenario = "{ROOT}/scenarios/winch_damped.toml"'))
    assert not load_study(path).criteria.taut  # off by default: every other study as it was
