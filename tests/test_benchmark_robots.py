"""The per-robot benchmark (benchmarks/robots.py) runs on a tiny horizon and reports a finite ratio of our
master to the FMUs' own work for an n-cable robot (timings are not asserted: that is the benchmark's job)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_robot_benchmark_reports_a_ratio_per_scenario(tmp_path: Path) -> None:
    out = tmp_path / "robots.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "robots.py"),
                           str(ROOT / "scenarios" / "robot_robocrane_6.toml"), "--repeats", "1", "--stop-time", "0.05",
                           "--out", str(out)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads(out.read_text())["rows"]
    assert [r["scenario"] for r in rows] == ["robot_robocrane_6.toml"]
    assert math.isfinite(rows[0]["ratio_ours_vs_floor"]) and rows[0]["floor_us_per_step"] > 0.0
    assert "robot_robocrane_6.toml" in proc.stdout


def test_a_missing_scenario_is_refused() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "robots.py"), "nope.toml"],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and "no such scenario file" in proc.stderr
