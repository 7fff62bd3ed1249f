"""Smoke test of the performance benchmark (benchmarks/run.py --quick): every case runs on a tiny horizon,
the JSON has the keys the issue asks for, and the ratios are finite positive numbers."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "run.py"

# ~40 s on the 2-core machine (13 cases and 3 studies, one fresh subprocess each): not in the default run
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out)], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:] + proc.stdout[-3000:]
    assert "targets:" in proc.stdout
    return json.loads(out.read_text())


RATIOS = ("ratio_vs_libcosim", "ratio_vs_floor", "ratio_vs_floor_python", "ratio_vs_dostep_only_floor",
          "ratio_vs_get_outputs_floor",
          "ratio_vs_fmpy_loop", "plant_vs_numpy_speedup", "closed_loop_vs_numpy_speedup")


def test_quick_benchmark_reports_finite_ratios(report: dict) -> None:
    for key in RATIOS:
        assert math.isfinite(report[key]) and report[key] > 0, key
    for algorithm in ("gauss-seidel", "jacobi"):
        assert math.isfinite(report["ratio_vs_libcosim_by_algorithm"][algorithm])
    # the headline ratios are the per-step medians of the cases they name
    cases = report["cases"]
    assert report["ratio_vs_libcosim"] == pytest.approx(
        cases["ours_gs_native"]["us_per_step"] / cases["libcosim"]["us_per_step"])
    assert report["ratio_vs_floor"] == pytest.approx(
        cases["ours_gs_native"]["us_per_step"] / cases["floor_c_fmu_work"]["us_per_step"])
    # the floors order as their work does: doSteps alone <= doStep + 1 output <= doStep + all outputs
    assert cases["floor_c_dostep"]["us_per_step"] < cases["floor_c_fmu_work"]["us_per_step"]


def test_quick_benchmark_has_machine_versions_and_raw_timings(report: dict) -> None:
    assert report["machine"]["cpu_model"] and report["machine"]["cores"] >= 1
    for pkg in ("numpy", "fmpy", "libcosimpy", "libcosim"):
        assert report["versions"][pkg]
    assert report["quick"] is True and report["scenario"]["n_steps"] == 200
    for label, runs in report["raw"]["cases"].items():
        assert runs and all(r["wall_s"] > 0 and r["n_steps"] > 0 for r in runs), label
    # every closed loop records the same Real outputs at every step (33 Reals; ours and FMPy also 2 Booleans)
    assert report["scenario"]["recorded_by_libcosim"] == 33
    assert report["scenario"]["recorded_by_ours"] == report["scenario"]["recorded_by_fmpy_loop"] == 35
    # libcosim runs the same system: with its Jacobi-type coupling it agrees with ours to rounding
    assert report["libcosim_check"]["max_abs_diff_vs_ours_jacobi_m"] < 1e-9
    assert report["libcosim_check"]["connections"] == 28


def test_quick_benchmark_has_the_scaling_studies(report: dict) -> None:
    assert [p["substeps"] for p in report["plant_substeps"]["points"]] == [1, 2, 4, 10]
    for mode in ("one_rk4_per_step", "integrator_1ms"):
        fit = report["scaling"][mode]["fit_vs_steps"]
        assert math.isfinite(fit["us_per_step"]) and fit["r2"] <= 1.0
    assert set(report["per_fmu_breakdown_us"]) == {"plant", "trajectory", "controller"}
    assert {t["target"] for t in report["targets"]} >= {
        "time per exchange step <= libcosim's (ratio <= 1.0)", "at least 3x faster than the FMPy loop"}


def test_plant_cost_benchmark_runs_and_reports_its_ratios(tmp_path: Path) -> None:
    """benchmarks/plant_cost.py on a tiny horizon, one round, with a baseline FMU (this tree's own elastic plant:
    the A/B ratio of a plant against itself is about 1): the table and the ratios, side by side, and the JSON."""
    from cdpr_cosim.fmu.build import fmu_path

    out = tmp_path / "plant_cost.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "plant_cost.py"), "--repeats", "1",
                           "--stop-time", "0.2", "--baseline", str(fmu_path("cdpr_plant_elastic")), "--out",
                           str(out)], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:] + proc.stdout[-3000:]
    assert "plant_elastic_fmu_c/plant_fmu_c" in proc.stdout and "cpu: median/round" in proc.stdout
    record = json.loads(out.read_text())
    for name, ratio in record["ratios"].items():
        assert math.isfinite(ratio["cpu_median_of_per_round_ratios"]) and ratio["median_of_per_round_ratios"] > 0, name
    assert set(record["cases"]) >= {"plant_fmu_c", "plant_elastic_fmu_c", "baseline_elastic_fmu_c"}
