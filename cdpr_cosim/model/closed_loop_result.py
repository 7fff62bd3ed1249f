"""The result of a closed-loop simulation of :mod:`cdpr_cosim.model.closed_loop`.

All arrays are sampled on the simulation's grid t_k = k H, k = 0..n (n + 1 points; the applied tensions,
held over the n intervals, have n rows). Units: SI (m, rad, s, N); state rows [X, Xd] with
X = [x, y, z, alpha, beta, gamma]; 4-vectors ordered (x, y, z, gamma) (indices
:data:`~cdpr_cosim.model.dynamics.OUTPUT_INDICES` of X).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import OUTPUT_INDICES

__all__ = ["ClosedLoopResult"]


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """Result of :func:`~cdpr_cosim.model.closed_loop.simulate_sampled` or
    :func:`~cdpr_cosim.model.closed_loop.simulate_continuous` on the grid t_k = k H, k = 0..n.

    Attributes:
        time: (n+1,) t_k [s].
        state: (n+1, 12) plant state [X, Xd] at t_k [m, rad, m/s, rad/s].
        reference_pos, reference_vel, reference_acc: (n+1, 4) reference (x, y, z, gamma) and its
            derivatives at t_k.
        tension_cmd: (n+1, 4) controller command computed at t_k from state[k] and the reference at t_k
            (after saturation) [N]; the last row is computed at t_n.
        tension_applied: (n, 4) tension given to the plant over [t_k, t_k+1) [N]: the (possibly delayed)
            command plus noise, before the plant clamps negative values to 0. In continuous mode the applied
            tension varies inside the interval; this row is its value at t_k.
        condition_number: (n+1,) 2-norm condition number of the decoupling matrix at t_k (capped at
            :data:`~cdpr_cosim.model.control_law.CONDITION_NUMBER_CAP`).
        saturated: (n+1,) the command at t_k was clipped (or computed with the pseudo-inverse).
        singular: (n+1,) the decoupling matrix at t_k was near-singular (pseudo-inverse used).
        mode: ``"sampled"`` or ``"continuous"``.
        step: the exchange step H (sampled) or the output step (continuous) [s].
    """

    time: np.ndarray
    state: np.ndarray
    reference_pos: np.ndarray
    reference_vel: np.ndarray
    reference_acc: np.ndarray
    tension_cmd: np.ndarray
    tension_applied: np.ndarray
    condition_number: np.ndarray
    saturated: np.ndarray
    singular: np.ndarray
    mode: str
    step: float

    @property
    def output(self) -> np.ndarray:
        """(n+1, 4) the controlled outputs y = (x, y, z, gamma) [m, rad]."""
        return self.state[:, list(OUTPUT_INDICES)]

    @property
    def tracking_error(self) -> np.ndarray:
        """(n+1, 4) e = y_des - y [m, rad]."""
        return self.reference_pos - self.output
