"""The ``bonds`` and ``energy`` verbs of the ``cdpr-cosim`` command line (registered by :func:`add_parsers`):

    cdpr-cosim bonds SCENARIO                 the power bonds of the scenario's wiring (cdpr_cosim.system.bonds)
    cdpr-cosim energy RUN_DIR [--json]        the energy budget of a run of the robot as it is built

``energy`` reads a run's directory (run.json and its results file) and prints the budget of
:mod:`cdpr_cosim.analysis.energy_budget`: the motors' work, their friction, the change of the platform's
kinetic and gravitational energy, of the drums' kinetic energy and of the cables' strain, the cables' damping
and paid-out strain, and the residual the coupling and the quadrature leave. A run without elastic cables,
winches and drives has no such budget: one line, exit status 2.

Below the budget, the audit of the run's power bonds (:mod:`cdpr_cosim.analysis.bond_audit`, from run.json's
``bonds``): per bond the energy each side saw pass (its own ``bond_work``) and the residual, the velocity side's
minus the force side's, the energy the coupling created (> 0) or destroyed (< 0); their sum and its ratio to the
motor work. A run with sagging cables has the audit without the budget. ``--json`` adds ``bonds`` (a list of
``force``, ``velocity``, ``force_side_J``, ``velocity_side_J``, ``residual_J``), ``bond_residual_J`` and
``bond_residual_over_motor_work`` and, with the budget, ``budget_residual_beyond_bonds_J``: the budget's residual
plus the bonds' residual sum, what the coupling does not explain of it (the trapezoids of the recorded rows).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cdpr_cosim.errors import UserError

#: the budget's terms as printed: (field, label)
TERMS = (("motor_work", "motor work (the winches' motors)"), ("friction_loss", "friction loss (the winches)"),
         ("platform_energy_change", "platform: kinetic + gravitational change"),
         ("drum_kinetic_change", "drums: kinetic change"), ("strain_energy_change", "cables: strain energy change"),
         ("damper_dissipation", "cables: damping dissipation"), ("paid_out_strain", "cables: paid-out strain"),
         ("residual", "residual (coupling and quadrature)"))


def _cmd_bonds(args: argparse.Namespace) -> int:
    from cdpr_cosim.scenario.parse import load_scenario
    from cdpr_cosim.system.robot_loop import build

    cosim = build(load_scenario(args.scenario))
    try:
        bonds = cosim.wiring_bonds
    finally:
        cosim.close()
    how = "declared by its [[bond]] tables" if cosim.declared_bonds else "by the FMUs' units"
    print(f"{args.scenario}: {len(bonds)} power bond(s) (a force one way, a velocity back, {how})")
    for bond in bonds:
        print(f"  {bond}")
    return 0


def _cmd_energy(args: argparse.Namespace) -> int:
    import numpy as np

    from cdpr_cosim.analysis.bond_audit import audit, motor_work
    from cdpr_cosim.analysis.energy_budget import budget
    from cdpr_cosim.runs.record import scenario_from_record
    from cdpr_cosim.runs.replay import load_record
    from cdpr_cosim.runs.results_io import read_results, results_file
    from cdpr_cosim.system.drivetrain import winch_inertia, winch_parameters
    from cdpr_cosim.system.robot_loop import plant_geometry

    run_dir = Path(args.run_dir)
    record = load_record(run_dir / "run.json")
    if "scenario" not in record:
        raise UserError(f"{run_dir}: an SSP run has no energy budget here (its robot is the package's)")
    sc = scenario_from_record(record)
    robot = sc.robot
    if robot is None or not robot.elastic:
        raise UserError(f"{run_dir}: the run's robot has rigid cables (an ideal tension source): no motors, drums "
                        "or cable strain to account for")
    d = robot.drivetrain
    results = read_results(results_file(record, run_dir))
    audited = audit(results, record.get("bonds", []))
    if d.catenary and not audited:
        raise UserError(f"{run_dir}: the run's cables sag (catenary): the budget models straight elastic cables "
                        "(their strain energy EA (L - l0)^2 / 2 l0), and the run has no bond-work columns")
    values: dict = {}
    if not d.catenary:
        inertia = [winch_inertia(winch_parameters(d, i)) for i in range(robot.ncables)]
        try:
            b = budget(results, plant_geometry(sc), np.array(d.stiffness), np.array(d.damping), np.array(inertia))
        except (KeyError, ValueError) as exc:
            raise UserError(f"{run_dir}: the results lack what the budget needs ({exc})") from None
        values = {**b.as_dict(), "residual_relative": b.residual / b.motor_work if b.motor_work else None}
    work = motor_work(results)
    total = float(sum(a.residual for a in audited)) if audited else None
    bonds = {"bonds": [a.as_dict() for a in audited], "bond_residual_J": total,
             "bond_residual_over_motor_work": total / work if total is not None and work else None}
    if values and total is not None:  # what the coupling leaves of the budget's residual: the rows' quadrature
        bonds["budget_residual_beyond_bonds_J"] = values["residual"] + total
    if args.json:
        print(json.dumps({"run": str(run_dir), "start_s": float(results.time[0]), "end_s": float(results.time[-1]),
                          **values, **bonds}))
        return 0
    span = f"from {results.time[0]:g} s to {results.time[-1]:g} s [J]"
    if values:
        print(f"energy budget of {run_dir} {span}:")
        for field, label in TERMS:
            print(f"  {label:<44} {values[field]: .6g}")
        if values["residual_relative"] is not None:
            print(f"  {'residual / motor work':<44} {values['residual_relative']: .3g}")
    else:
        print(f"{run_dir}: no energy budget (the cables sag: the budget models straight elastic cables)")
    if not audited:
        print("power bonds: none audited (the run recorded no bond-work columns)")
        return 0
    print(f"power bonds {span} (each side's own integral of its force times its velocity; residual: the "
          "velocity side's minus the force side's, the energy the coupling created > 0 or destroyed < 0):")
    width = max(len(a.force) for a in audited)
    print(f"  {'force':<{width}} {'force side':>13} {'velocity side':>13} {'residual':>11}")
    for a in audited:
        print(f"  {a.force:<{width}} {a.force_side: 13.6g} {a.velocity_side: 13.6g} {a.residual: 11.4g}")
    print(f"  {'sum of the residuals':<{width}} {'':>13} {'':>13} {total: 11.4g}")
    if bonds["bond_residual_over_motor_work"] is not None:
        print(f"  {'residual sum / motor work':<{width}} {'':>13} {'':>13} "
              f"{bonds['bond_residual_over_motor_work']: 11.3g}")
    if "budget_residual_beyond_bonds_J" in bonds:
        print(f"the budget's residual is the coupling's (minus the bonds' sum) but for "
              f"{bonds['budget_residual_beyond_bonds_J']:.3g} J (the quadrature of the recorded rows)")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``bonds`` and ``energy``."""
    bp = sub.add_parser("bonds", help="list the power bonds of a scenario's wiring (force one way, velocity back)")
    bp.add_argument("scenario", help="scenario TOML file")
    bp.set_defaults(func=_cmd_bonds)
    ep = sub.add_parser("energy", help="the energy budget of a run of the robot as it is built (winches, cables)")
    ep.add_argument("run_dir", help="a run's output directory (run.json and its results file)")
    ep.add_argument("--json", action="store_true", help="print the budget as one JSON object")
    ep.set_defaults(func=_cmd_energy)
