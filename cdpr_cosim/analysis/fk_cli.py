"""The ``fk`` verb of the ``cdpr-cosim`` command line (registered by :func:`add_parsers`):

    cdpr-cosim fk ROBOT.toml --lengths L1 L2 ... [--near x y z a b g] [--tolerance M] [--json]
    cdpr-cosim fk ROBOT.toml --grid [--counts-per-turn N ...] [--drum-radius R] [--json]

The first form prints every forward-kinematics solution found for the cable lengths [m]
(:func:`cdpr_cosim.model.forward_kinematics.forward_kinematics`; for a robot with fewer than 6 cables the
static-equilibrium pose with those lengths), or with ``--near`` the solutions sorted by their distance from that
pose (the nearest first). With more than 6 cables the lengths may admit no pose (a least-squares minimum whose
residual exceeds ``--tolerance``, default 1 mm): then no solution is printed, only that minimum as a hint, and the
exit status is 1, as where nothing is found. The second prints the table of the forward kinematics' error
against the true pose over a grid of workspace poses, the lengths quantized by an encoder of ``--counts-per-turn``
counts per drum turn on a drum of ``--drum-radius`` (0 counts: exact lengths).
Bad input: one line naming the option, exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from cdpr_cosim.errors import UserError
from cdpr_cosim.scenario.validation import argument

#: the grid's span as fractions of the anchors' box along x and y, and of the height below the lowest anchor along z
GRID_XY = (0.3, 0.7)
GRID_Z = (0.35, 0.75)
#: the orientations of the grid's poses of a robot with 6 cables or more [rad] (fewer: set by the statics)
GRID_ANGLES = ((0.0, 0.0, 0.0), (0.05, -0.05, 0.1))


def grid_poses(geom, size: int = 3) -> list[np.ndarray]:  # noqa: ANN001 (a Geometry)
    """The workspace poses of the error table (6,) each [m, rad]: positions on a size^3 grid inside the anchors'
    box below the lowest anchor (:data:`GRID_XY`, :data:`GRID_Z`); for n < 6 the static equilibrium there (gamma =
    0 where the set point gives it), except where its tensions are not unique (the level platform at the room's
    centre: the statics cannot tell its pose from the lengths); for n >= 6 the orientations :data:`GRID_ANGLES`;
    only poses with a feasible static equilibrium."""
    from cdpr_cosim.model.equilibrium_n import equilibrium_at, setpoint_indices

    n = geom.ncables
    lo, hi = geom.anchors.min(axis=0), geom.anchors.max(axis=0)
    top = min(float(lo[2]), float(geom.room[2]))
    out = []
    fxy = np.linspace(*GRID_XY, size)
    fzs = np.linspace(*GRID_Z, size)
    for fx in fxy:
        for fy in fxy:
            for fz in fzs:
                p = [lo[0] + fx * (hi[0] - lo[0]), lo[1] + fy * (hi[1] - lo[1]), fz * top]
                if n < 6:
                    given = setpoint_indices(n)
                    full = p + [0.0, 0.0, 0.0]
                    eq = equilibrium_at(geom, [full[k] for k in given])
                    if eq.feasible and eq.unique:
                        out.append(np.array(eq.pose))
                    continue
                for angles in GRID_ANGLES:
                    X = np.array(p + list(angles))
                    if equilibrium_at(geom, X).feasible:
                        out.append(X)
    return out


def _cmd_fk(args: argparse.Namespace) -> int:
    from cdpr_cosim.scenario.robot import load_robot

    robot = load_robot(args.robot)
    geom = robot.geometry
    if args.grid:
        return _grid(args, robot)
    if args.lengths is None:
        raise UserError("fk: give --lengths L1 .. Ln (or --grid for the error table)")
    from cdpr_cosim.model.forward_kinematics import forward_kinematics

    n = geom.ncables
    if len(args.lengths) != n:
        raise UserError(f"--lengths: {args.robot} has {n} cables, got {len(args.lengths)} lengths")
    found = forward_kinematics(geom, args.lengths, near=args.near)
    sols = [s for s in found if s.residual <= args.tolerance]
    # n > 6: lengths no pose has (a flat least-squares minimum, found from several starts): the best one, as a hint
    nearest = min(found, key=lambda s: s.residual) if found and not sols else None
    names = ("x", "y", "z", "alpha", "beta", "gamma")

    def row(s) -> dict:  # noqa: ANN001 (an FkSolution)
        return {"pose": dict(zip(names, s.pose.tolist(), strict=True)), "residual_m": s.residual,
                "tensions_N": None if s.tensions is None else s.tensions.tolist()}

    if args.json:
        print(json.dumps({"robot": str(args.robot), "lengths": list(args.lengths), "near": args.near,
                          "tolerance_m": args.tolerance, "solutions": [row(s) for s in sols],
                          "nearest_inconsistent": None if nearest is None else row(nearest)}))
        return 0 if sols else 1
    kind = "static equilibrium with these lengths" if n < 6 else "pose with these lengths"
    print(f"{args.robot}: {len(sols)} solution(s) ({kind}{', nearest first' if args.near else ''})")
    for k, s in enumerate(sols, 1):
        pose = ", ".join(f"{nm} = {v:.6f}" for nm, v in zip(names, s.pose, strict=True))
        extra = "" if s.tensions is None else "; tensions " + ", ".join(f"{t:.2f}" for t in s.tensions) + " N"
        print(f"  {k}: {pose} (m, rad); residual {s.residual:.2e} m{extra}")
    if nearest is not None:
        pose = ", ".join(f"{nm} = {v:.6f}" for nm, v in zip(names, nearest.pose, strict=True))
        print(f"  no pose has these lengths within --tolerance {args.tolerance:g} m: the least-squares pose nearest "
              f"them ({pose} (m, rad)) leaves {nearest.residual:.3g} m on a cable")
    return 0 if sols else 1


def _grid(args: argparse.Namespace, robot) -> int:  # noqa: ANN001 (a Robot)
    from cdpr_cosim.model.dynamics import cable_lengths
    from cdpr_cosim.model.forward_kinematics import encoder_quantum, forward_kinematics, quantize

    geom = robot.geometry
    poses = grid_poses(geom, args.grid_size)
    if not poses:
        raise UserError(f"{args.robot}: no grid pose has a feasible static equilibrium")
    rows = []
    for counts in args.counts_per_turn:
        q = 0.0 if counts == 0 else encoder_quantum(counts, args.drum_radius)
        errs, t0 = [], time.perf_counter()
        for X in poses:
            sols = forward_kinematics(geom, quantize(cable_lengths(geom, X), q), near=X)
            errs.append(sols[0].pose - X if sols else np.full(6, np.nan))
        dt = (time.perf_counter() - t0) / len(poses)
        E = np.array(errs)
        ok = np.all(np.isfinite(E), axis=1)
        pos = np.linalg.norm(E[ok, :3], axis=1)
        ang = np.max(np.abs(E[ok, 3:]), axis=1)
        rows.append({"counts_per_turn": counts, "quantum_um": q * 1e6, "poses": len(poses), "found": int(ok.sum()),
                     "pos_err_rms_mm": float(np.sqrt(np.mean(pos ** 2)) * 1e3) if ok.any() else math.nan,
                     "pos_err_max_mm": float(pos.max() * 1e3) if ok.any() else math.nan,
                     "ang_err_max_deg": float(math.degrees(ang.max())) if ok.any() else math.nan,
                     "ms_per_fk": dt * 1e3})
    if args.json:
        print(json.dumps({"robot": str(args.robot), "ncables": geom.ncables, "drum_radius": args.drum_radius,
                          "rows": rows}))
        return 0
    print(f"{args.robot} ({geom.ncables} cables): FK error over {len(poses)} workspace poses, drum radius "
          f"{args.drum_radius:g} m")
    print(f"  {'counts/turn':>11} {'quantum um':>10} {'found':>7} {'pos rms mm':>10} {'pos max mm':>10} "
          f"{'ang max deg':>11} {'ms/FK':>7}")
    for r in rows:
        print(f"  {r['counts_per_turn']:>11g} {r['quantum_um']:>10.2f} {r['found']:>3}/{r['poses']:<3} "
              f"{r['pos_err_rms_mm']:>10.4f} {r['pos_err_max_mm']:>10.4f} {r['ang_err_max_deg']:>11.4f} "
              f"{r['ms_per_fk']:>7.1f}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``fk`` on the command line's sub-parsers."""
    p = sub.add_parser("fk", help="forward kinematics: the pose from the cable lengths (or its error table)")
    p.add_argument("robot", metavar="ROBOT.toml", help="robot file (robots/*.toml)")
    p.add_argument("--lengths", nargs="+", type=argument(positive=True), metavar="L",
                   help="the measured cable lengths [m], one per cable")
    p.add_argument("--near", nargs=6, type=argument(), metavar=("x", "y", "z", "a", "b", "g"),
                   help="sort the solutions by their distance from this pose [m, rad] (the nearest first)")
    p.add_argument("--tolerance", type=argument(positive=True), default=1e-3, metavar="M",
                   help="more than 6 cables: a least-squares pose counts as a solution when no cable's length is "
                   "further than this from the measured one [m] (default 0.001; quantized lengths leave about the "
                   "encoder's quantum)")
    p.add_argument("--grid", action="store_true",
                   help="print the error table over a grid of workspace poses instead")
    p.add_argument("--counts-per-turn", nargs="+", type=argument(nonneg=True), default=[0.0, 16384.0, 4096.0, 1024.0],
                   metavar="N", help="--grid: encoder resolutions [counts per drum turn] (0: exact lengths; "
                   "default 0 16384 4096 1024)")
    p.add_argument("--grid-size", type=argument(int, positive=True, high=9), default=3, metavar="N",
                   help="--grid: N x N x N positions (default 3)")
    p.add_argument("--drum-radius", type=argument(positive=True), default=0.05, metavar="R",
                   help="--grid: drum radius [m] (default 0.05, the winch model's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_fk)
