"""The robot as it is built (elastic plant, 4 winches, 4 drives, controller, trajectory) in OSP libcosim beside
our master: fixed step and ECCO on the same FMUs and the same four cable bonds.

    PYTHONPATH=. python benchmarks/ecco_libcosim_winch.py [--scenario scenarios/winch_paper.toml]
        [--stop-time 2] [--step 0.0005] [--tolerances 1e-2 1e-3] [--max-step 0.002] [--min-step 1e-5]
        [--out FILE.json]

The libcosim execution is built from our own system description (:func:`cdpr_cosim.system.robot_loop.describe`:
the FMU archives and start values of every instance) and the connections our master makes of it (those of
:func:`cdpr_cosim.system.robot_loop.build`, every one of them), so both tools run the same FMUs wired alike:

- libcosim's fixed step (Jacobi) at ``--step``, against our Jacobi at that step: the largest difference of
  the platform's position over the run (they agree to rounding, as on the quarter-car and the rigid robot);
- libcosim's ECCO (``create_ecco_algorithm``, ``add_power_bond`` for each cable bond ``plant.tension[k] ->
  winchk.tension``, ``winchk.rest_length_rate -> plant.rest_length_rate[k]``, the bonds whose two sides report
  ``bond_work``, which are the ones our ECCO steers by) and ours (``step_control``, Jacobi as libcosim, and
  Gauss-Seidel), from ``--step``, in [``--min-step``, ``--max-step``], atol = rtol = each of ``--tolerances``,
  the controller's other values libcosim's own tests' (``LIBCOSIM_CONTROLLER``, our defaults too).

Per run: exchange steps, the largest distance of the platform from our fixed Gauss-Seidel run at H = 0.1 ms
(:func:`~cdpr_cosim.studies.metrics.reference_deviation`), the sum over the four cable bonds of |velocity side's
bond work - force side's| at the end [J], the wall time of the stepping loop [s]. A Markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.ecco_libcosim import LIBCOSIM_CONTROLLER, OURS, libcosim_execution, read_series  # noqa: E402
from cdpr_cosim.analysis.bond_audit import work_column  # noqa: E402
from cdpr_cosim.cosim.step_control import step_control_from_table  # noqa: E402
from cdpr_cosim.errors import run_command  # noqa: E402
from cdpr_cosim.runs.metrics import POSITION  # noqa: E402
from cdpr_cosim.runs.run import simulate  # noqa: E402
from cdpr_cosim.scenario.parse import load_scenario  # noqa: E402
from cdpr_cosim.scenario.schema import Scenario  # noqa: E402
from cdpr_cosim.studies.metrics import reference_deviation  # noqa: E402
from cdpr_cosim.system import robot_loop  # noqa: E402


def system_of(sc: Scenario) -> tuple[list, list, list]:
    """The scenario's instances (:class:`~cdpr_cosim.system.description.Instance`, Gauss-Seidel order), every
    connection our master makes, and its power bonds whose two sides report bond work (force side, velocity
    side), from our own build (closed again, never initialized)."""
    cs = robot_loop.build(sc)
    try:
        connections = list(cs.connections)
        columns = set(cs.real_columns)
        bonds = [b for b in cs.wiring_bonds if work_column(b.force.src, b.force.src_var) in columns
                 and work_column(b.velocity.src, b.velocity.src_var) in columns]
    finally:
        cs.close()
    return list(robot_loop.describe(sc).instances), connections, bonds


def libcosim_robot(sc: Scenario, ecco: dict | None = None) -> dict:
    """The scenario's system in libcosim: fixed step ``sc.step`` [s], or ECCO (``ecco``: EccoParams' fields)
    from it, to ``sc.stop_time``. Returns ``time`` (rows,) [s], ``position`` (rows, 3) [m], ``residual_J`` (the
    sum of |bond residual| at the end), ``steps``, ``wall_time_s``."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    instances, connections, bonds = system_of(sc)
    ex, algorithm = libcosim_execution(sc.step, ecco)
    index, refs = {}, {}
    for inst in instances:
        index[inst.name] = ex.add_local_slave(CosimLocalSlave(fmu_path=str(inst.fmu), instance_name=inst.name))
        refs[inst.name] = {v.name.decode(): (v.reference, v.type) for v in ex.slave_variables(index[inst.name])}
        for name, value in inst.parameters.items():
            ref, vtype = refs[inst.name][name]
            ok = (ex.real_initial_value(index[inst.name], ref, float(value)) if vtype == CosimVariableType.REAL.value
                  else ex.integer_initial_value(index[inst.name], ref, int(value))
                  if vtype == CosimVariableType.INTEGER.value
                  else ex.boolean_initial_value(index[inst.name], ref, bool(value)))
            if not ok:
                raise RuntimeError(f"libcosim: cannot set {inst.name}.{name} = {value!r}")

    def ref(inst: str, name: str) -> int:
        return refs[inst][name][0]

    for c in connections:
        connect = (ex.connect_real_variables if refs[c.src][c.src_var][1] == CosimVariableType.REAL.value
                   else ex.connect_integer_variables if refs[c.src][c.src_var][1] == CosimVariableType.INTEGER.value
                   else ex.connect_boolean_variables)
        if connect(index[c.src], ref(c.src, c.src_var), index[c.dst], ref(c.dst, c.dst_var)) != 0:
            raise RuntimeError(f"libcosim: cannot connect {c}")
    observed = [("plant", v) for v in ("x", "y", "z")]
    for b in bonds:
        a, v = b.force, b.velocity  # a: A.f -> B.g, v: B.v -> A.w
        observed += [(a.src, observed_work(a)), (v.src, observed_work(v)),
                     # ECCO reads the bond's inputs too: exposed for getting by observing them
                     (a.src, a.src_var), (a.src, v.dst_var), (v.src, v.src_var), (v.src, a.dst_var)]
        if algorithm is not None and algorithm.add_power_bond(
                index[a.src], ref(a.src, a.src_var), ref(a.src, v.dst_var),
                index[v.src], ref(v.src, v.src_var), ref(v.src, a.dst_var)) != 0:
            raise RuntimeError(f"libcosim refused the power bond {b}")
    min_step = ecco["min_step_size"] if ecco else sc.step
    n_max = int(sc.stop_time / min_step) + 10
    observer = CosimObserver.create_time_series(buffer_size=n_max)
    ex.add_observer(observer)
    for inst, name in dict.fromkeys(observed):
        if not observer.start_time_series(index[inst], ref(inst, name), CosimVariableType.REAL):
            raise RuntimeError(f"libcosim: cannot observe {inst}.{name}")
    wall = time.perf_counter()
    ok = ex.simulate_until(target_time=round(sc.stop_time * 1e9))
    wall = time.perf_counter() - wall
    if not ok:
        raise RuntimeError("libcosim: simulate_until failed")

    def series(inst: str, name: str) -> np.ndarray:
        return read_series(observer, index[inst], ref(inst, name), n_max)[1]

    t = read_series(observer, index["plant"], ref("plant", "x"), n_max)[0]
    position = np.column_stack([series("plant", v) for v in ("x", "y", "z")])
    residual = sum(abs(series(b.velocity.src, observed_work(b.velocity))[-1]
                       - series(b.force.src, observed_work(b.force))[-1]) for b in bonds)
    return {"time": t, "position": position, "residual_J": float(residual), "steps": len(t) - 1,
            "wall_time_s": wall, "bonds": len(bonds)}


def observed_work(side: object) -> str:
    """The bond-work output's name (without the instance) of a bond side's source connection."""
    return work_column(side.src, side.src_var)[len(side.src) + 1:]


def ours(sc: Scenario) -> dict:
    """The scenario in our master, the same keys as :func:`libcosim_robot` (the residual from the run's audit)."""
    from cdpr_cosim.studies.step_control_study import bond_residual_abs

    res = simulate(sc)
    if res.status != "completed":
        raise RuntimeError(f"our master: {res.status}: {res.reason}")
    return {"time": np.asarray(res.time), "position": res.stack(list(POSITION)), "residual_J": bond_residual_abs(res),
            "steps": len(res.time) - 1, "wall_time_s": float(res.info.wall_time or math.nan),
            "engine": res.info.engine}


def fixed_agreement(sc: Scenario) -> dict:
    """libcosim's fixed step against our Jacobi at ``sc.step``: the largest |position difference| [m] over the
    rows, both runs' results (:func:`libcosim_robot`, :func:`ours`)."""
    theirs = libcosim_robot(sc)
    mine = ours(dataclasses.replace(sc, algorithm="jacobi", step_control=None))
    n = min(len(theirs["time"]), len(mine["time"]))
    assert np.allclose(theirs["time"][:n], mine["time"][:n], rtol=0, atol=1e-9)
    diff = float(np.abs(theirs["position"][:n] - mine["position"][:n]).max())
    return {"max_abs_diff_m": diff, "rows": n, "libcosim": theirs, "ours": mine}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "winch_paper.toml")
    ap.add_argument("--stop-time", type=float, default=2.0)
    ap.add_argument("--step", type=float, default=0.0005)
    ap.add_argument("--tolerances", nargs="+", type=float, default=[1e-2, 1e-3])
    ap.add_argument("--max-step", type=float, default=0.002)
    ap.add_argument("--min-step", type=float, default=1e-5)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    sc = dataclasses.replace(load_scenario(args.scenario), stop_time=args.stop_time, step=args.step,
                             step_control=None)
    reference = ours(dataclasses.replace(sc, step=1e-4, algorithm="gauss-seidel", engine="auto"))
    rows = []

    def emit(tool: str, method: str, r: dict, note: str = "") -> None:
        dev = reference_deviation(r["time"], r["position"], reference["time"], reference["position"])
        h = np.diff(r["time"])
        row = {"tool": tool, "method": method, "steps": r["steps"], "min_h": float(h.min()), "max_h": float(h.max()),
               "deviation_m": dev, "residual_J": r["residual_J"], "wall_time_s": r["wall_time_s"],
               "final_time": float(r["time"][-1]), "note": note}
        rows.append(row)
        print(f"| {tool} | {method} | {row['min_h'] * 1e3:.3g} .. {row['max_h'] * 1e3:.3g} ms | {r['steps']} | "
              f"{dev:.3e} | {r['residual_J']:.3e} | {r['wall_time_s']:.2f} | {note} |", flush=True)

    print(f"{args.scenario.name}, {args.stop_time:g} s; deviation from our Gauss-Seidel at 0.1 ms")
    print("| tool | method | H | steps | deviation [m] | sum abs bond residual [J] | wall [s] | note |")
    print("|---|---|---|---|---|---|---|---|")
    fixed = fixed_agreement(sc)
    emit("libcosim", "fixed (Jacobi)", fixed["libcosim"], f"{fixed['libcosim']['bonds']} cable bonds audited")
    emit("cdpr-cosim", "fixed Jacobi", fixed["ours"],
         f"{fixed['ours']['engine']}; max |position - libcosim's| {fixed['max_abs_diff_m']:.1e} m")
    emit("cdpr-cosim", "fixed Gauss-Seidel", ours(dataclasses.replace(sc, algorithm="gauss-seidel")))
    for tol in args.tolerances:
        params = {"abs_tolerance": tol, "rel_tolerance": tol, "min_step_size": args.min_step,
                  "max_step_size": args.max_step, **LIBCOSIM_CONTROLLER}
        try:
            emit("libcosim", "ECCO", libcosim_robot(sc, params), f"tolerance {tol:g}")
        except RuntimeError as exc:
            print(f"| libcosim | ECCO | - | - | - | - | - | tolerance {tol:g}: {exc} |", flush=True)
        table = {"method": "ecco", **{OURS[k]: v for k, v in params.items()}}
        for algorithm in ("jacobi", "gauss-seidel"):
            control = step_control_from_table(table, sc.step)
            try:
                r = ours(dataclasses.replace(sc, algorithm=algorithm, engine="python", step_control=control))
                emit("cdpr-cosim", f"ECCO ({algorithm})", r, f"tolerance {tol:g}")
            except RuntimeError as exc:
                print(f"| cdpr-cosim | ECCO ({algorithm}) | - | - | - | - | - | tolerance {tol:g}: {exc} |")
    if args.out:
        args.out.write_text(json.dumps({"scenario": str(args.scenario), "rows": rows}, indent=1))


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/ecco_libcosim_winch.py"))
