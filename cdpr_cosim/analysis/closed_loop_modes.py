"""The linearized closed loop at a set point, for either control law, and where each law can hold the platform.

:func:`closed_loop_modes` linearizes the whole 12-state closed loop (plant of :mod:`cdpr_cosim.model.dynamics`
and the controller's law, its outputs at the set point, tension limits off) at the static equilibrium of a set
point by central differences of the closed-loop vector field s -> [Xd, Xdd(X, Xd, tau(s))], and returns its
eigenvalues: the continuous loop, and optionally the sampled one (zero-order hold of the command over the
exchange step H, as the Gauss-Seidel co-simulation runs it), expressed as log(mu) / H [1/s].

* ``law = "paper"``: :func:`~cdpr_cosim.model.closed_loop.control_law`. The eight output poles (-10, double,
  per output) and the four zero-dynamics eigenvalues (:mod:`cdpr_cosim.analysis.zero_dynamics`): neutral on the
  diagonal x = y, unstable off it.
* ``law = "sway-damping"``: :class:`~cdpr_cosim.model.sway_damping.SwayDampingLaw` with its gains computed at
  the set point; the Jacobian equals A_p - B_p K of the design.

:func:`holdable` evaluates every feasible point of a workspace map (:mod:`cdpr_cosim.analysis.workspace`):
the largest real part of the closed-loop eigenvalues per law, the layer "where each law can hold the platform".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdpr_cosim.analysis.workspace import WorkspaceMap
from cdpr_cosim.model.control_law import SingularDecouplingError, control_law, require_regular_decoupling
from cdpr_cosim.model.dynamics import forward_dynamics
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.model.geometry import Geometry
from cdpr_cosim.model.sway_damping import LAWS, ScheduleError, SwayDampingLaw, SwayDampingSettings

__all__ = ["ClosedLoopModes", "STABLE_TOL", "closed_loop_modes", "holdable", "law_field", "plot_holdable"]

#: a loop counts as stable (not unstable) when its largest real part is at most this [1/s]: the paper's zero
#: dynamics on the diagonal are neutral, and their finite-difference real parts are of order 1e-9
STABLE_TOL = 1e-6
_STEP = 1e-6  # central-difference step of the closed-loop Jacobian [m, rad, m/s, rad/s]
_NO_LIMIT = 1e12


@dataclass(frozen=True, eq=False)
class ClosedLoopModes:
    """The linearized closed loop of one law at one set point.

    Attributes:
        law: ``"paper"`` or ``"sway-damping"``. point: (4,) (x, y, z, gamma) [m, rad].
        pose: (6,) the static equilibrium there.
        jacobian: (12, 12) d(ds/dt)/ds of the continuous closed loop.
        eigenvalues: (12,) its eigenvalues [1/s], by increasing real part.
        sampled_eigenvalues: (12,) log(mu) / step of the sampled loop's eigenvalues mu [1/s] (same order), or
            None without a step. step: the exchange step [s] or None.
    """

    law: str
    point: np.ndarray
    pose: np.ndarray
    jacobian: np.ndarray
    eigenvalues: np.ndarray
    sampled_eigenvalues: np.ndarray | None
    step: float | None

    @property
    def max_real(self) -> float:
        """The largest real part of the continuous loop's eigenvalues [1/s]."""
        return float(self.eigenvalues.real.max())

    @property
    def stable(self) -> bool:
        """Not unstable: :attr:`max_real` <= :data:`STABLE_TOL`."""
        return self.max_real <= STABLE_TOL


def law_field(geom: Geometry, law: str, pose: np.ndarray, settings: SwayDampingSettings | None = None,
              controller_geometry: Geometry | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """tau(s) (4,) [N] of the law held at the set point of the equilibrium ``pose`` (6,) (reference at rest
    there), tension limits off. ``controller_geometry`` is the controller's model (default ``geom``).
    Raises ValueError for an unknown law, ScheduleError when the sway-damping law has no gains there,
    SingularDecouplingError when the paper's law is undefined there (its decoupling matrix singular)."""
    if law not in LAWS:
        raise ValueError(f"unknown control law {law!r}; valid: {', '.join(LAWS)}")
    cg = geom if controller_geometry is None else controller_geometry
    ref = np.asarray(pose, dtype=float)[[0, 1, 2, 5]]
    zero = np.zeros(4)
    if law == "paper":
        require_regular_decoupling(cg, pose)
        return lambda s: control_law(cg, s[:6], s[6:], ref, zero, zero, tension_min=-_NO_LIMIT,
                                     tension_max=_NO_LIMIT, max_condition_number=1e15)[0]
    sway = SwayDampingLaw(cg, settings, -_NO_LIMIT, _NO_LIMIT)
    sway.start(np.concatenate((pose, np.zeros(6))), ref)
    return lambda s: sway.output(s, ref, zero, zero)[0]


def closed_loop_modes(geom: Geometry, x: float, y: float, z: float, gamma: float = 0.0, law: str = "sway-damping",
                      *, settings: SwayDampingSettings | None = None, step: float | None = None) -> ClosedLoopModes:
    """The linearized closed loop of ``law`` at the static equilibrium of (x, y, z, gamma) [m, rad].

    Central differences (step 1e-6) of the closed-loop field for the continuous loop; with ``step`` H [s] also
    the sampled loop s_k+1 = Phi s_k + Gamma tau_k, tau_k = tau(s_k) linearized, Phi = exp(A_p H) and Gamma =
    int_0^H exp(A_p t) dt B_p of the plant's own linearization (A_p, B_p) under the equilibrium tensions.

    Raises:
        EquilibriumError: no feasible equilibrium there; ScheduleError: no sway-damping gains there;
        SingularDecouplingError: the paper's law is undefined there (singular decoupling matrix).
    """
    eq = require_equilibrium(geom, x, y, z, gamma)
    pose = np.array(eq.pose, dtype=float)
    tau_of = law_field(geom, law, pose, settings)
    s0 = np.concatenate((pose, np.zeros(6)))
    tau0 = tau_of(s0)

    def field(s: np.ndarray) -> np.ndarray:
        return np.concatenate((s[6:], forward_dynamics(geom, s[:6], s[6:], tau_of(s))))

    J = np.empty((12, 12))
    Kt = np.empty((4, 12))  # d tau / d s
    for k in range(12):
        e = np.zeros(12)
        e[k] = _STEP
        J[:, k] = (field(s0 + e) - field(s0 - e)) / (2.0 * _STEP)
        Kt[:, k] = (tau_of(s0 + e) - tau_of(s0 - e)) / (2.0 * _STEP)
    w = np.linalg.eigvals(J)
    order = np.lexsort((w.imag, w.real))
    sampled = None
    if step is not None:
        import scipy.linalg

        from cdpr_cosim.model.sway_damping import plant_linearization

        A, B = plant_linearization(geom, pose, tau0)
        M = np.zeros((16, 16))
        M[:12, :12], M[:12, 12:] = A, B
        E = scipy.linalg.expm(M * step)
        mu = np.linalg.eigvals(E[:12, :12] + E[:12, 12:] @ Kt)
        sampled = np.log(mu.astype(complex)) / step
        sampled = sampled[np.lexsort((sampled.imag, sampled.real))]
    return ClosedLoopModes(law, np.array([x, y, z, gamma], dtype=float), pose, J, w[order], sampled,
                           None if step is None else float(step))


def holdable(geom: Geometry, ws: WorkspaceMap, laws: Sequence[str] = LAWS,
             settings: SwayDampingSettings | None = None) -> dict[str, np.ndarray]:
    """Per law, the largest real part [1/s] of the linearized closed loop at every feasible point of ``ws``
    (its equilibrium, computed there), shape (ny, nx); NaN where the point is infeasible, +inf where the
    sway-damping law has no gains or the paper's decoupling matrix is singular. A point is holdable where the
    value is <= :data:`STABLE_TOL`."""
    out = {law: np.full(ws.feasible.shape, np.nan) for law in laws}
    for j, yv in enumerate(ws.ys):
        for i, xv in enumerate(ws.xs):
            if not ws.feasible[j, i]:
                continue
            pose = np.array([xv, yv, ws.z, ws.alpha[j, i], ws.beta[j, i], ws.gamma])
            s0 = np.concatenate((pose, np.zeros(6)))
            for law in laws:
                try:
                    tau_of = law_field(geom, law, pose, settings)
                except (ScheduleError, SingularDecouplingError):
                    out[law][j, i] = math.inf
                    continue

                def field(s: np.ndarray, tau_of: Callable = tau_of) -> np.ndarray:
                    return np.concatenate((s[6:], forward_dynamics(geom, s[:6], s[6:], tau_of(s))))

                J = np.empty((12, 12))
                for k in range(12):
                    e = np.zeros(12)
                    e[k] = _STEP
                    J[:, k] = (field(s0 + e) - field(s0 - e)) / (2.0 * _STEP)
                out[law][j, i] = float(np.linalg.eigvals(J).real.max())
    return out


def plot_holdable(ws: WorkspaceMap, layers: dict[str, np.ndarray], path: Path,
                  path_xy: np.ndarray | None = None) -> Path:
    """PNG: per law the feasible points coloured by the largest closed-loop real part (green: stable, red:
    unstable; grey: no feasible equilibrium), with the paper's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    fig, axes = plt.subplots(1, len(layers), figsize=(4.6 * len(layers), 4.2), squeeze=False, constrained_layout=True)
    dx, dy = ws.xs[1] - ws.xs[0], ws.ys[1] - ws.ys[0]
    extent = (ws.xs[0] - dx / 2, ws.xs[-1] + dx / 2, ws.ys[0] - dy / 2, ws.ys[-1] + dy / 2)
    for ax, (law, maxre) in zip(axes[0], layers.items(), strict=True):
        ax.set_facecolor("0.75")
        data = np.clip(np.where(np.isfinite(maxre), maxre, 30.0), -30.0, 30.0)
        im = ax.imshow(np.where(ws.feasible, data, np.nan), origin="lower", extent=extent, cmap="RdYlGn_r",
                       norm=TwoSlopeNorm(vcenter=0.0, vmin=-30.0, vmax=30.0))
        fig.colorbar(im, ax=ax, shrink=0.8, label="largest real part [1/s] (clipped at +-30)")
        if path_xy is not None:
            ax.plot(path_xy[:, 0], path_xy[:, 1], color="k", lw=1.5, label="paper's path")
        n_feas = int(ws.feasible.sum())
        n_ok = int(np.sum(ws.feasible & (maxre <= STABLE_TOL)))
        ax.set_title(f"{law}: stable at {n_ok} of {n_feas} feasible points ({100 * n_ok / max(n_feas, 1):.1f}%)",
                     fontsize=9)
        ax.set_xlim(0, 5)
        ax.set_ylim(0, 5)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.suptitle(f"Where each law holds the platform: linearized closed loop at the static equilibria, "
                 f"{ws.geometry}, z = {ws.z:g} m", fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return Path(path)
