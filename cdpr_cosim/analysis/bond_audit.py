"""The energy audit of a run's power bonds: what each side of a bond saw pass, and what the coupling made.

A power bond (:mod:`cdpr_cosim.system.bonds`) joins a force ``A.f -> B.g`` and a velocity ``B.v -> A.w``. Each
side integrates its own power over its own internal steps, in an output ``bond_work`` (indexed as the side's
bond variable: the plant's ``tension[i]`` has ``bond_work[i]``, a winch's unindexed ``rest_length_rate`` has
``bond_work``), with its integrator's own quadrature:

- the force side A: ``W_A = int f_A(t) w_received dt`` (its own force at every RK4 stage, the velocity it was
  given): the elastic-cable plant's ``bond_work[i]`` = int tension_i rest_length_rate_i dt;
- the velocity side B: ``W_B = int g_received v_B(t) dt``: a winch's ``bond_work`` = int tension rest_length_rate.

Both count the energy that flows from A to B through the bond (for a cable and its winch: into the winch,
positive paying out under tension, negative reeling in against it). In a monolithic model the two are equal;
in co-simulation each side holds the other's value over an exchange step, and the difference

    residual = W_B - W_A  [J]

is the energy the coupling created (> 0: B received more than A gave) or destroyed (< 0). The recorded
exchange values cannot show it (both sides record the same numbers): only the sides' own integrals can.

A bond whose sides have no ``bond_work`` output (a drive's motor torque against its winch's drum speed) is
listed, not audited.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cdpr_cosim.cosim.connections import Connection
from cdpr_cosim.cosim.recorder import Results

__all__ = ["BondAudit", "audit", "bond_records", "bond_summary", "motor_work", "work_column"]

_INDEX = re.compile(r"(\[\d+\])$")


def work_column(instance: str, variable: str) -> str:
    """The column of ``instance``'s bond work for its bond variable ``variable``: ``("plant", "tension[2]")`` ->
    ``"plant.bond_work[2]"``, ``("winch1", "rest_length_rate")`` -> ``"winch1.bond_work"``."""
    m = _INDEX.search(variable)
    return f"{instance}.bond_work{m.group(1) if m else ''}"


def bond_records(bonds: Sequence, columns: Sequence[str]) -> list[dict[str, str | None]]:
    """The bonds (:class:`~cdpr_cosim.system.bonds.PowerBond`) as run.json stores them: ``force`` and
    ``velocity`` (the connections as text), ``unit`` (the force's), ``force_work`` and ``velocity_work`` (the
    sides' bond-work columns, None where ``columns`` has none)."""
    out = []
    for b in bonds:
        f: Connection = b.force
        fw, vw = work_column(f.src, f.src_var), work_column(b.velocity.src, b.velocity.src_var)
        out.append({"force": str(f), "velocity": str(b.velocity), "unit": b.unit,
                    "force_work": fw if fw in columns else None, "velocity_work": vw if vw in columns else None})
    return out


@dataclass(frozen=True)
class BondAudit:
    """One audited bond from the first to the last recorded row [J]: ``force_side`` (the force side's own
    integral), ``velocity_side`` (the velocity side's), ``residual`` = velocity_side - force_side;
    ``cumulative`` (rows,): the residual from the first row to each row."""

    force: str
    velocity: str
    force_side: float
    velocity_side: float
    residual: float
    cumulative: np.ndarray

    def as_dict(self) -> dict[str, float | str]:
        return {"force": self.force, "velocity": self.velocity, "force_side_J": self.force_side,
                "velocity_side_J": self.velocity_side, "residual_J": self.residual}


def audit(results: Results, bonds: Sequence[Mapping[str, str | None]]) -> list[BondAudit]:
    """The audit of every bond of ``bonds`` (:func:`bond_records`) whose two bond-work columns ``results`` has,
    in their order; the others are left out."""
    out = []
    for b in bonds:
        fw, vw = b.get("force_work"), b.get("velocity_work")
        if not fw or not vw or fw not in results or vw not in results or len(results.time) == 0:
            continue
        wf = np.asarray(results[fw], dtype=float) - float(results[fw][0])
        wv = np.asarray(results[vw], dtype=float) - float(results[vw][0])
        cumulative = wv - wf
        out.append(BondAudit(str(b["force"]), str(b["velocity"]), float(wf[-1]), float(wv[-1]),
                             float(cumulative[-1]), cumulative))
    return out


def motor_work(results: Results) -> float | None:
    """The motors' work from the first to the last row [J]: the sum of every ``*.motor_work`` column's change
    (None without one)."""
    cols = [c for c in results.columns if c.endswith(".motor_work")]
    if not cols or len(results.time) == 0:
        return None
    return float(sum(results[c][-1] - results[c][0] for c in cols))


def bond_summary(results: Results) -> dict[str, float]:
    """The summary's keys of the audit of ``results``'s bonds (``results.info.bonds``), none without an audited
    bond: ``bond_residual_J``, the residuals' sum over the bonds [J], and ``bond_residual_over_motor_work``, that
    sum over the motors' work (nan without a motor or with none done)."""
    audited = audit(results, results.info.bonds)
    if not audited:
        return {}
    total = float(sum(a.residual for a in audited))
    work = motor_work(results)
    return {"bond_residual_J": total, "bond_residual_over_motor_work": total / work if work else float("nan")}
