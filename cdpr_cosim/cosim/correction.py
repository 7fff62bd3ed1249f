"""Energy-conserving input correction of power bonds: ``[run] correction = "energy"`` (Python engine).

The idea is NEPCE's (Benedikt, Watzenig & Hofer 2013, "nearly energy-preserving coupling element"): the energy
a held coupling signal created or destroyed over the past steps is fed back as a correction of the next step's
input, so that the energy exchanged across the bond stays balanced instead of drifting. The form used here:

A power bond (:mod:`cdpr_cosim.system.bonds`) joins a force ``A.f -> B.g`` and a velocity ``B.v -> A.w``; both
sides integrate their own bond power in a ``bond_work`` output (:mod:`cdpr_cosim.analysis.bond_audit`), so the
bond's residual up to now is measured, not estimated:

    R_k = (W_B - W_B(t0)) - (W_A - W_A(t0))   [J]   (the latest values in the output vector)

Before B steps over [t_k, t_k+1) the force it receives is replaced by

    g_k = f + delta_k,   delta_k = -GAIN (R_k + [A stepped first] f v H) v / (H (v^2 + eps_k^2))   [N or N m]
    then clipped to |delta_k| <= CAP max |f| (the largest |f| of the steps so far)

with f the force as exchanged (held), v B's own velocity at t_k (B will receive about g v H over the step, so the
correction moves GAIN R_k into the next step), eps_k = EPS_FRACTION times the largest |v| of the steps so far (the
correction fades where the bond carries no power instead of dividing by zero: |delta_k| <= GAIN |R_k| / (2 H
eps_k)), and the bracket for Gauss-Seidel with A stepped before B, where W_A is already at t_k+1 (then g_k, for |v|
>> eps_k, is the mean force A applied over the same step). Feeding back the whole measured residual, which includes
the corrections' own energy, is NEPCE's "residual of the last step, added to the next" with the correction counted:
R stays of the size of a few steps' coupling error instead of accumulating. GAIN = 1, EPS_FRACTION = 0.25 and CAP =
0.01 were chosen on the quarter-car and winch_damped (docs/quarter_car.md): with EPS_FRACTION = 0.1 the correction
loop itself goes unstable at H = 5 ms on the quarter-car; without the clip, or with CAP = 0.05, the winches' stiff
drum-and-cable loop turns the correction into an energy source (the residual grows 20 .. 1000 times over 0.5 s). The
clip makes the correction a slow one: it removes a residual of R over about R / (CAP max|f| |v| H) steps.

Only the velocity side's force input is corrected; the force side, the recorded input columns (they show the
exchanged value f) and every other input are as without correction. The correction is an operation of the
exchange plan (:data:`OP_CORRECT`), run by the Python engine; the native engine and ``on_discard = "retry"``
refuse it, multi-rate components and extrapolated or noisy bond inputs are refused (ValueError, one line).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_cosim.analysis.bond_audit import work_column
from cdpr_cosim.cosim.component import IOBlock
from cdpr_cosim.cosim.plan import OP_DOSTEP, ExchangePlan
from cdpr_cosim.system.bonds import PowerBond

__all__ = ["CORRECTIONS", "EPS_FRACTION", "OP_CORRECT", "BondCorrection", "add_energy_correction", "correct",
           "reset_corrections"]

#: the correction choices of ``[run] correction``
CORRECTIONS = ("none", "energy")
#: the operation code of a bond correction (Python engine only; native/plan.c has no such operation)
OP_CORRECT = 9
#: the share of the residual fed back per step
GAIN = 1.0
#: |delta| <= CAP * the largest |f| so far
CAP = 0.01
#: eps = EPS_FRACTION * max |v| so far: the velocity below which the correction fades
EPS_FRACTION = 0.25


@dataclass
class BondCorrection:
    """One corrected bond: indices into the plan's output vector of the force ``f`` (A's), the velocity ``v``
    (B's) and the two sides' bond work; ``block`` sets B's force input ``g`` alone from ``value`` (1,);
    ``offset`` (2,): W_A, W_B at the start; ``vmax`` (2,): the largest |v| and |f| so far;
    ``label``: the bond as text."""

    label: str
    force: int
    velocity: int
    work_a: int
    work_b: int
    block: IOBlock
    value: np.ndarray
    offset: np.ndarray
    vmax: np.ndarray
    #: the force side has stepped before this correction runs (Gauss-Seidel, A before B): its bond work is
    #: already at t_k+1
    fresh: bool = False


def add_energy_correction(plan: ExchangePlan, bonds: list[PowerBond],
                          extrapolation: dict[tuple[str, str], int] | None = None) -> list[str]:
    """Add a correction of every power bond of the wiring (``bonds``:
    :attr:`~cdpr_cosim.cosim.algorithm.CoSimulation.wiring_bonds`) whose two sides have a ``bond_work`` output to
    ``plan`` (an OP_CORRECT before the velocity side's doStep); returns the corrected bonds as text.
    ValueError (one line) when there is none, or for a multi-rate plan or a bond input that is extrapolated
    (``extrapolation``: the plan's orders by input) or injected into."""
    if not bonds:
        raise ValueError("run.correction = \"energy\": the wiring has no power bond (a force in N or N.m one way, "
                         "its velocity in m/s or rad/s back)")
    if plan.schedule is not None:
        raise ValueError("run.correction = \"energy\" is not combined with run.component_steps (multi-rate)")
    position = {name: j for j, name in enumerate(plan.real_columns)}
    index = {c.name: k for k, c in enumerate(plan.components)}
    components = {c.name: c for c in plan.components}
    labels = []
    for b in bonds:
        f, v = b.force, b.velocity
        wa, wb = work_column(f.src, f.src_var), work_column(v.src, v.src_var)
        if wa not in position or wb not in position:
            continue
        target = f"{f.dst}.{f.dst_var}"
        if (extrapolation or {}).get((f.dst, f.dst_var), 0):
            raise ValueError(f"run.correction = \"energy\": {target} is extrapolated; the correction replaces the "
                             "held force (use extrapolation = \"hold\" on it)")
        if _injected(plan, target):
            raise ValueError(f"run.correction = \"energy\": {target} has noise or injected values; not corrected")
        value = np.zeros(1)
        c = BondCorrection(f"{f} / {v}", position[f"{f.src}.{f.src_var}"], position[f"{v.src}.{v.src_var}"],
                           position[wa], position[wb], components[f.dst].io_block([f.dst_var], "Real", value),
                           value, np.zeros(2), np.zeros(2),
                           plan.algorithm == "gauss-seidel" and index[f.src] < index[f.dst])
        plan.corrections.append(c)
        at = plan.ops.index((OP_DOSTEP, index[f.dst]))
        plan.ops.insert(at, (OP_CORRECT, len(plan.corrections) - 1))
        labels.append(c.label)
    if not labels:
        raise ValueError("run.correction = \"energy\": no power bond of the wiring has a bond_work output on both "
                         "sides (the measured residual the correction feeds back)")
    return labels


def _injected(plan: ExchangePlan, target: str) -> bool:
    """Is anything injected into input ``target`` (noise, identification impulses, events)?"""
    if target in {f"{i}.{v}" for i, v in plan.event_slots}:
        return True
    inj = plan.inputs.injected
    if inj is None or target not in plan.inputs.names:
        return False
    return bool(np.any(inj[:, plan.inputs.names.index(target)]))


def reset_corrections(plan: ExchangePlan) -> None:
    """Start the bonds' residuals from the outputs as they are now (after initialization)."""
    for c in plan.corrections:
        c.offset[0], c.offset[1] = plan.y[c.work_a], plan.y[c.work_b]
        c.vmax[:] = 0.0


def correct(plan: ExchangePlan, arg: int) -> float:
    """The OP_CORRECT operation: set the velocity side's force input to the corrected value (see the module
    docstring); returns the correction delta [N or N m]."""
    c = plan.corrections[arg]
    y = plan.y
    residual = (y[c.work_b] - c.offset[1]) - (y[c.work_a] - c.offset[0])
    v = y[c.velocity]
    c.vmax[0] = max(c.vmax[0], abs(v))
    c.vmax[1] = max(c.vmax[1], abs(y[c.force]))
    eps = EPS_FRACTION * c.vmax[0]
    den = plan.step * (v * v + eps * eps)
    if c.fresh:  # W_A is at t_k+1 already: the held force's own energy f v H is part of the prediction
        residual += y[c.force] * v * plan.step
    delta = -GAIN * residual * v / den if den > 0.0 else 0.0
    cap = CAP * c.vmax[1]
    delta = min(max(delta, -cap), cap)
    c.value[0] = y[c.force] + delta
    status = c.block.set()
    if status > 1:
        c.block.component.check(status, c.block.set_function)
    return delta
