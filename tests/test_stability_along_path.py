"""``cdpr-cosim stability --along-path / --delay-margin`` (cdpr_cosim.analysis.along_path): the frozen-time
linearization along the path against the hold-point analysis of cdpr_cosim.analysis.exact, the delay chain's
structure, the command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.analysis import exact
from cdpr_cosim.analysis.along_path import FrozenLoop, along_path, path_points
from cdpr_cosim.scenario.parse import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def test_the_path_ends_agree_with_the_exact_hold_analysis() -> None:
    """The first and last points of the path are where the reference rests (before the move, at the hold
    point): their composed-derivative spectral radius equals the exact analysis's (central differences of the
    whole exchange map) within its stated error, for both designs and couplings."""
    for name in ("damped_noise.toml", "damped_sampled.toml"):
        sc = load_scenario(SCENARIOS / name)
        times, positions = path_points(sc, 3)
        assert times[0] == sc.t_start and np.allclose(positions[-1], exact.hold_reference(sc))
        for at, pos in ((0.0, positions[0]), (None, positions[-1])):
            loop = FrozenLoop(sc, pos)
            for alg in exact.ALGORITHMS:
                ref = exact.analyze(sc, 0.005, alg, at)
                assert abs(loop.radius(0.005, alg) - ref.spectral_radius) <= max(3 * ref.spectral_radius_error, 1e-9)


def test_jacobi_is_gauss_seidel_with_one_step_of_delay() -> None:
    """For a law that reads the state only (the continuous design), Jacobi's loop is Gauss-Seidel's with one
    step of measurement delay: the same spectral radius at every delay, so the margins differ by one."""
    sc = load_scenario(SCENARIOS / "damped_noise.toml")
    loop = FrozenLoop(sc, path_points(sc, 2)[1][0])
    for d in range(4):
        assert loop.radius(0.001, "jacobi", d) == pytest.approx(loop.radius(0.001, "gauss-seidel", d + 1), abs=1e-12)
    assert loop.delay_margin(0.001, "gauss-seidel") == loop.delay_margin(0.001, "jacobi") + 1


def test_boundary_brackets_the_spectral_radius() -> None:
    sc = load_scenario(SCENARIOS / "damped_noise.toml")
    res = along_path(sc, 2, 0.001, ["gauss-seidel"], max_step=0.02)
    for p in res.points:
        b = p["gauss-seidel"]["boundary"]
        loop = FrozenLoop(sc, np.array(p["position"]))
        assert loop.radius(b["largest_stable_step"], "gauss-seidel") <= 1.0
        assert loop.radius(b["smallest_unstable_step"], "gauss-seidel") > 1.0
        assert b["smallest_unstable_step"] / b["largest_stable_step"] <= 1.001
    w = res.worst["gauss-seidel"]
    assert w["boundary_step"] == min(p["gauss-seidel"]["boundary"]["largest_stable_step"] for p in res.points)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "stability", *args], capture_output=True, text=True,
                          cwd=ROOT)


def test_command_line(tmp_path: Path) -> None:
    proc = _cli(str(SCENARIOS / "damped_noise.toml"), "--along-path", "--delay-margin", "--points", "3",
                "--algorithm", "gauss-seidel", "--max-step", "0.02", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "stability_along_path.json").read_text())
    assert len(data["points"]) == 3 and "delay_margin_steps" in data["worst"]["gauss-seidel"]
    assert (tmp_path / "stability_along_path.png").stat().st_size > 1000
    assert "worst over the path, gauss-seidel" in proc.stdout
    for args, text in ((["--along-path", "--points", "1"], "--points"), (["--along-path", "--at", "5"], "--at"),
                       (["--along-path", "--step", "0.001", "0.002"], "one --step"),
                       (["--design-step", "0.01"], "--design-step"),
                       (["--along-path", "--method", "identify"], "--method")):
        proc = _cli(str(SCENARIOS / "damped_noise.toml"), *args, "--out", str(tmp_path / "bad"))
        assert proc.returncode == 2, (args, proc.stderr)
        assert text in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_a_fixed_sampled_design_is_stable_on_an_interval_around_its_step() -> None:
    """The Jacobi design for 10 ms (damped_sampled_fixed.toml) at the hold point: stable at its step, unstable
    well below it (its gain on the held command is meant for 10 ms) and above; the search brackets both ends."""
    sc = load_scenario(SCENARIOS / "damped_sampled_fixed.toml")
    assert sc.design_step == 0.01
    loop = FrozenLoop(sc, exact.hold_reference(sc))
    b = loop.boundary("jacobi", 0.1)
    lo, hi = b["smallest_stable_step"], b["largest_stable_step"]
    assert lo < 0.01 < hi
    assert loop.radius(lo, "jacobi") <= 1.0 < loop.radius(lo / 1.01, "jacobi")
    assert loop.radius(hi, "jacobi") <= 1.0 < loop.radius(hi * 1.01, "jacobi")
    assert loop.radius(0.00025, "jacobi") > 1.0


def test_the_sweep_reports_the_boundary_along_the_path() -> None:
    """[stability] along_path_points: LinearPredictions.along_path is along_path's worst boundary; the key is
    checked."""
    from cdpr_cosim.studies.linear import LinearPredictions
    from cdpr_cosim.studies.study import StudyError, parse_study

    sc = load_scenario(SCENARIOS / "damped_noise.toml")
    entry = LinearPredictions(sc).along_path("gauss-seidel", [0.001, 0.02], 2)
    worst = along_path(sc, 2, 0.001, ["gauss-seidel"], max_step=0.02).worst["gauss-seidel"]
    assert entry["largest_stable_step"] == worst["boundary_step"] and entry["time"] == 0.0
    study = {"study": {"name": "s", "scenario": str(SCENARIOS / "damped_nominal.toml")},
             "steps": {"values": [0.001, 0.002]}, "stability": {"along_path_points": 5}}
    assert parse_study(study).along_path_points == 5
    with pytest.raises(StudyError, match="along_path_points"):
        parse_study({**study, "stability": {"along_path_points": 1}})


def test_the_runs_agree_with_the_boundary_along_the_path() -> None:
    """damped_sampled_fixed.toml (Gauss-Seidel gains for 10 ms): the worst linearized boundary along the path is
    at the start of the move; a run 3 % below it never touches a tension limit, one 5 % above it (unstable at
    the start only) chatters at the limits there."""
    from cdpr_cosim.runs.metrics import summarize
    from cdpr_cosim.runs.run import simulate
    from cdpr_cosim.scenario.parse import with_overrides

    sc = load_scenario(SCENARIOS / "damped_sampled_fixed.toml")
    res = along_path(sc, 3, 0.01, ["gauss-seidel"], max_step=0.05)
    w = res.worst["gauss-seidel"]
    assert w["boundary_time"] == 0.0 and 0.015 < w["boundary_step"] < 0.02
    at_limit = []
    for factor in (0.97, 1.05):
        h = round(w["boundary_step"] * factor, 4)
        n = round(12.0 / h)
        run = with_overrides(sc, step=h, stop_time=round(n * h, 9))
        at_limit.append(summarize(simulate(run), run)["time_at_tension_limit_s"])
    assert at_limit[0] == 0.0 and at_limit[1] > 0.5
