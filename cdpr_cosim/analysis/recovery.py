"""What a run does after it loses a cable (docs/recovery.md): the figures the README
compares with and without a recovery strategy, from a run's results and its scenario.

From the first ``break_cable`` event on (its time from the run's events): the peak speed of the CoM and the peak
kinetic energy (translation and rotation, :func:`cdpr_cosim.model.dynamics.kinetic_energy`), the peak tilt (the
angle between the platform's z axis and the vertical, 0..180 deg: Euler angles that wrap say nothing), the
largest deviation from the path (the trajectory's x_des, y_des, z_des), the applied tension range of the cables
left, and, when the CoM gets down to ``height`` [m], the time it does, its speed and kinetic energy there. A
failed run counts up to the row where it diverged (:func:`cdpr_cosim.runs.metrics.diverged_row`).

    python -m cdpr_cosim.analysis.recovery SCENARIO RUN_DIR [SCENARIO RUN_DIR ...] [--height Z] [--plot PNG]
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdpr_cosim.errors import run_command
from cdpr_cosim.model.dynamics import kinetic_energy, tilt_angle
from cdpr_cosim.model.geometry import Geometry

__all__ = ["RecoveryFigures", "main", "recovery_figures", "run_figures", "tilt_angle"]


@dataclass(frozen=True)
class RecoveryFigures:
    """Times [s], speeds [m/s], energies [J], angles [deg], lengths [mm], tensions [N] (see the module)."""

    break_time: float
    end_time: float
    peak_speed: float
    peak_kinetic_energy: float
    peak_tilt: float
    max_deviation: float
    tension_min: float
    tension_max: float
    height_time: float | None
    height_speed: float | None
    height_kinetic_energy: float | None

    def rows(self) -> list[tuple[str, str]]:
        """(label, value) pairs for a table."""
        def opt(v: float | None, fmt: str) -> str:
            return "not reached" if v is None else format(v, fmt)
        return [("cable lost at", f"{self.break_time:g} s"), ("run ends at", f"{self.end_time:g} s"),
                ("peak speed after", f"{self.peak_speed:.3f} m/s"),
                ("peak kinetic energy after", f"{self.peak_kinetic_energy:.1f} J"),
                ("peak tilt after", f"{self.peak_tilt:.1f} deg"),
                ("max deviation from the path", f"{self.max_deviation:.1f} mm"),
                ("applied tensions of the cables left", f"{self.tension_min:.1f}..{self.tension_max:.1f} N"),
                ("down to the height at", opt(self.height_time, ".3f")),
                ("speed there", opt(self.height_speed, ".3f")),
                ("kinetic energy there", opt(self.height_kinetic_energy, ".2f"))]


def recovery_figures(geom: Geometry, time: np.ndarray, columns: dict[str, np.ndarray], break_time: float,
                     lost: int, height: float | None = None) -> RecoveryFigures:
    """The figures of one run: ``columns`` its recorded columns (plant.x .. plant.dgamma, trajectory.x_des ..,
    plant.tension[i]) over ``time`` (k), cable ``lost`` (1..n) gone at ``break_time`` [s]; ``height`` [m] the
    height whose crossing downward is timed (None: not timed)."""
    names = ("x", "y", "z", "alpha", "beta", "gamma")
    rates = ("vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
    after = time >= break_time
    pose = np.column_stack([columns[f"plant.{n}"] for n in names])[after]
    vel = np.column_stack([columns[f"plant.{n}"] for n in rates])[after]
    speed = np.linalg.norm(vel[:, :3], axis=1)
    energy = np.array([kinetic_energy(geom, X, Xd) for X, Xd in zip(pose, vel, strict=True)])
    path = np.column_stack([columns[f"trajectory.{c}_des"] for c in ("x", "y", "z")])[after]
    deviation = np.linalg.norm(pose[:, :3] - path, axis=1)
    left = [i for i in range(1, geom.ncables + 1) if i != lost]
    tensions = np.column_stack([columns[f"plant.tension[{i}]"] for i in left])[after]
    h_time = h_speed = h_energy = None
    if height is not None:
        below = np.flatnonzero(pose[:, 2] <= height)
        if below.size:
            k = int(below[0])
            h_time, h_speed, h_energy = float(time[after][k]), float(speed[k]), float(energy[k])
    return RecoveryFigures(break_time, float(time[-1]), float(speed.max()), float(energy.max()),
                           float(np.degrees(tilt_angle(pose).max())), float(1e3 * deviation.max()),
                           float(tensions.min()), float(tensions.max()), h_time, h_speed, h_energy)


def run_figures(scenario: Path, run_dir: Path, height: float | None = None) -> RecoveryFigures:
    """:func:`recovery_figures` of the run in ``run_dir`` (results.csv, events.csv) of ``scenario``: the first
    fired break_cable event gives the time and the cable (ValueError when none fired)."""
    from cdpr_cosim.runs.metrics import diverged_row
    from cdpr_cosim.runs.results_io import read_run
    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.system.robot_loop import plant_geometry

    sc = load_scenario(scenario)
    _, results = read_run(run_dir)
    if results.status == "failed":  # the rows after it diverged mean nothing (the metrics' rule)
        k = diverged_row(results)
        results = results.head(k) if k is not None else results
    with open(run_dir / "events.csv", newline="") as f:
        fired = [row for row in csv.DictReader(f) if row["action"].startswith("break_cable")]
    if not fired:
        raise ValueError(f"{run_dir}: no break_cable event fired (events.csv)")
    lost = int(fired[0]["action"].split()[1])
    wanted = [c for c in results.columns if c.startswith(("plant.", "trajectory."))]
    columns = {c: results[c] for c in wanted}
    return recovery_figures(plant_geometry(sc), results.time, columns, float(fired[0]["time"]), lost, height)


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module): one column per (scenario, run) pair; exit 2 with one line for a
    missing run or event, or an odd number of paths."""
    ap = argparse.ArgumentParser(prog="python -m cdpr_cosim.analysis.recovery", description=__doc__.split("\n")[0])
    ap.add_argument("pairs", type=Path, nargs="+", metavar="SCENARIO RUN_DIR")
    ap.add_argument("--height", type=float, default=None, help="time the CoM's way down to this height [m]")
    ap.add_argument("--plot", type=Path, default=None, help="a PNG of height, speed and tilt against time")
    args = ap.parse_args(argv)
    if len(args.pairs) % 2:
        print("recovery: give SCENARIO RUN_DIR pairs (an odd number of paths was given)", file=sys.stderr)
        return 2
    pairs = list(zip(args.pairs[::2], args.pairs[1::2], strict=True))
    try:
        figures = [run_figures(sc, run, args.height) for sc, run in pairs]
    except (OSError, ValueError) as exc:
        print(f"recovery: {exc}", file=sys.stderr)
        return 2
    print(f"{'':40s} " + " | ".join(run.name for _, run in pairs))
    for j, (label, _) in enumerate(figures[0].rows()):
        print(f"{label:40s} " + " | ".join(f.rows()[j][1] for f in figures))
    if args.plot is not None:
        from cdpr_cosim.analysis.recovery_plot import plot_runs

        print(f"plot: {plot_runs(pairs, args.plot, args.height)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python -m cdpr_cosim.analysis.recovery"))
