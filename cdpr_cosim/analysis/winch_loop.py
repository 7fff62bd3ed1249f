"""Stability of the co-simulated winch system: the elastic-cable plant, one winch and one drive per cable, the
controller and the trajectory, as the master couples them (``cdpr-cosim stability`` on a scenario whose robot
file has ``[cables] model = "elastic"``).

Two views, compared in README ("The robot as it is built", "The whole loop's stability"):

* :func:`analyze` - the whole loop, identified: impulses into every winch's tension input (the tension as the
  winch receives it, held over an exchange step) of the scenario's own FMUs run by the master at a fixed point
  (:func:`cdpr_cosim.analysis.experiment.master_experiment`), eigensystem realization on the platform's 12
  state outputs (:func:`cdpr_cosim.analysis.identify.identify_modes`). The fixed point is the rigid loop's
  (:func:`cdpr_cosim.analysis.exact.operating_point`): at rest the elastic cables pull the same tensions at the
  same pose (the rest lengths follow from them), the drives' integrals are 0 and the winches still; the
  unperturbed run's drift says how well the FMUs rest there.
* :func:`cable_modes` - what sets the boundary, per cable at the operating pose: the platform's modes on its
  cables with the drums locked (the first axial cable mode among them), each drum's mode on its cable with the
  platform held (sqrt(k r^2 / J), k = EA / l0), the drive loop's continuous modes
  (:func:`cdpr_cosim.model.drive.continuous_loop`) and the first unstable step of the one-cable exchange map
  (:func:`cdpr_cosim.model.drive.coupled_loop`, the chord held; ``delayed`` for Jacobi).

Catenary cables are refused: their loop's fixed point is not the rigid loop's (the cables pull off the chord,
with weight) and the controller's model does not know it. There is no exact linearization of the winch loop
(``--method exact``): the one-step map assembled from the NumPy references is not built (a clear error).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from cdpr_cosim.analysis.exact import StabilityError
from cdpr_cosim.analysis.identify import Identification
from cdpr_cosim.model.drive import DriveParams
from cdpr_cosim.model.winch import WinchParams
from cdpr_cosim.scenario.schema import Scenario

__all__ = ["CableModes", "analyze", "boundary_step", "cable_modes", "check_supported", "drive_and_winch",
           "envelope_radius", "is_winch_system", "largest_stable_step", "winch_channels"]

#: the fixed point's drift (max |output(t_k) - output(t_0)|, m and rad) above which a stable loop's
#: identification is not trusted: the FMUs do not rest at the fixed point
DRIFT_LIMIT = 1e-6


def is_winch_system(sc: Scenario) -> bool:
    """Does the scenario run the robot as it is built (elastic or catenary cables, winches, drives)?"""
    return sc.robot is not None and sc.robot.elastic


def check_supported(sc: Scenario, method: str, experiment: str) -> None:
    """StabilityError (one line) where the winch loop cannot be analysed: catenary cables, [[instance]]
    entries, ``--method exact``, ``--experiment reference``."""
    dt = sc.robot.drivetrain
    if dt.catenary:
        raise StabilityError("stability of the winch loop with catenary cables is not built: the loop's fixed point "
                             "is not the rigid loop's (the cables pull off the chord, with weight); analyse the same "
                             "robot with [cables] model = \"elastic\", or sweep the step")
    if sc.instances:
        raise StabilityError("stability of the winch loop: the scenario's [[instance]] entries are not modelled")
    if method != "identify":
        raise StabilityError("the exact linearization of the winch loop (elastic plant, winches, drives) is not "
                             "built; use --method identify (impulse responses of the scenario's FMUs)")
    if experiment != "master":
        raise StabilityError("--experiment reference is the NumPy loop of the rigid plant; the winch loop is "
                             "identified on the scenario's FMUs (--experiment master)")


def winch_channels(sc: Scenario) -> list[str]:
    """The identification's channels: every winch's tension input ``winch<i>.tension``."""
    return [f"winch{i}.tension" for i in range(1, sc.robot.ncables + 1)]


def analyze(sc: Scenario, step: float, algorithm: str, at: float | None = None, *, impulse: float = 1e-4,
            skip_time: float = 0.5, data_time: float = 2.0) -> Identification:
    """The identified modes of scenario ``sc``'s winch loop at exchange step H = ``step`` [s], coupling
    ``algorithm``, at the hold point (``at`` None) or the fixed point at time ``at`` [s] (the reference
    at rest there): impulses of ``impulse`` [N s] into each :func:`winch_channels`, ERA from ``skip_time`` [s]
    over ``data_time`` [s] of the 12 platform state outputs.

    Where the responses grow out of the linear range before the window ends (an unstable loop: ERA then has
    few samples and can return spurious fast modes), the spectral radius is the responses' own growth per
    step instead (:func:`envelope_radius`, a lower bound that is the radius itself when one mode dominates);
    ``experiment["radius_from"]`` says which ("ERA" or "response envelope") and
    ``experiment["envelope_radius"]`` gives the envelope's in both cases. StabilityError where the FMUs do not
    rest at the fixed point although the loop is stable (drift above :data:`DRIFT_LIMIT`)."""
    from cdpr_cosim.analysis.exact import check_step, operating_point
    from cdpr_cosim.analysis.experiment import master_experiment
    from cdpr_cosim.analysis.identify import identify_modes
    from cdpr_cosim.analysis.modes import growth_per_second

    H = check_step(sc, step)
    emap, fp = operating_point(sc, H, algorithm, at)
    run = master_experiment(sc, H, algorithm, emap.pos, fp.z, skip_time + data_time)
    runs: dict[tuple[str, float], np.ndarray] = {}

    def experiment(channel: str, amplitude: float) -> np.ndarray:
        runs[channel, amplitude] = y = run(channel, amplitude)
        return y

    chans = winch_channels(sc)
    ident = identify_modes(experiment, chans, impulse / H, H, outputs=run.outputs, skip_time=skip_time)
    rows = ident.n_steps
    amps = ident.amplitudes
    Y = np.stack([(runs[c, a][:rows] - runs[c, -a][:rows]) / (2.0 * a) for c, a in zip(chans, amps, strict=True)],
                 axis=2)
    env = envelope_radius(Y)
    available = len(runs[chans[0], 0.0])
    info = run.to_dict()
    info.update(envelope_radius=env, radius_from="ERA")
    if rows < 0.9 * available and env > 1.0:
        info["radius_from"] = "response envelope"
        info["era_spectral_radius"] = ident.spectral_radius
        ident.spectral_radius, ident.growth_per_second = env, growth_per_second(env, H)
    ident.experiment = info
    drift = info.get("fixed_point_drift")
    if ident.spectral_radius < 1.0 and drift is not None and drift > DRIFT_LIMIT:
        raise StabilityError(f"step {step:g} s, {algorithm}: the FMUs do not rest at the fixed point (drift "
                             f"{drift:.3g} over the unperturbed run): the identification is not trusted")
    return ident


def envelope_radius(responses: np.ndarray) -> float:
    """The growth per step of impulse responses ``responses`` (n_steps, n_outputs, n_inputs): for each output
    and input, the running maximum of |Y| over the last half of the steps (the upper envelope of an
    oscillation) and the exponential of the least-squares slope of its log; the median over the outputs and
    inputs (a channel a decaying transient dominates gives less, one the onset of nonlinearity at the end
    more). For Y_k = C A^(k-1) B with one dominant mode it tends to the spectral radius of A as k grows."""
    Y = np.abs(np.asarray(responses, dtype=float))
    k = np.arange(Y.shape[0] // 2, Y.shape[0])
    if k.size < 2:
        return math.nan
    env = np.maximum.accumulate(Y[k], axis=0).reshape(k.size, -1)
    rates = [math.exp(np.polyfit(k, np.log(col), 1)[0]) for col in env.T if col[0] > 0.0]
    return float(np.median(rates)) if rates else math.nan


def largest_stable_step(sc: Scenario, algorithm: str, at: float | None = None, lo: float = 2.5e-4,
                        hi: float | None = None, rel_tol: float = 1e-2, limit: float = 0.05) -> tuple[float, float]:
    """(largest stable, smallest unstable) exchange step [s] of the winch loop (:func:`analyze`'s spectral
    radius <= 1 or not) at the hold point (``at`` None) or time ``at`` [s]: from ``lo`` doubling (or the
    bracket [lo, hi] given), then geometric bisection until their ratio is within 1 + ``rel_tol``. Assumes
    one transition. StabilityError when ``lo`` is already unstable or no step up to ``limit`` is."""
    def stable(h: float) -> bool:
        return analyze(sc, h, algorithm, at).spectral_radius <= 1.0

    if not stable(lo):
        raise StabilityError(f"{algorithm}: the winch loop is already unstable at {lo:g} s")
    if hi is None:
        hi = 2.0 * lo
        while stable(hi):
            if hi > limit:
                raise StabilityError(f"{algorithm}: the winch loop is stable at every step up to {limit:g} s")
            lo, hi = hi, 2.0 * hi
    elif stable(hi):
        raise StabilityError(f"{algorithm}: the winch loop is stable at {hi:g} s (the bracket's top)")
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo, hi


@dataclass
class CableModes:
    """What sets the winch loop's step boundary at one pose (see the module docstring).

    Attributes:
        pose: (6,) [m, rad]. tensions (n,) [N], rest_lengths (n,) [m], stiffness (n,) EA / l0 [N/m].
        platform_hz: the platform's modes on its cables, drums locked, ascending [Hz] (damping ratios in
            platform_damping); the highest min(n, 6) are axial (cable stretch), the rest pendulum sway.
        first_axial_hz: the lowest axial mode of the platform [Hz].
        drum_hz: (n,) each drum on its cable, the platform held, sqrt(k r^2 / J) / 2 pi [Hz].
        drive_hz, drive_damping: (n,) the drive loop's continuous oscillatory mode (0 Hz and None when the
            loop is overdamped) and its damping ratio.
        boundary_gs, boundary_jacobi: (n,) the first unstable step [s] of each cable's one-cable exchange map
            (:func:`boundary_step`; NaN where every step of the scan is stable).
    """

    pose: np.ndarray
    tensions: np.ndarray
    rest_lengths: np.ndarray
    stiffness: np.ndarray
    platform_hz: np.ndarray
    platform_damping: np.ndarray
    first_axial_hz: float
    drum_hz: np.ndarray
    drive_hz: np.ndarray
    drive_damping: list[float | None]
    boundary_gs: np.ndarray
    boundary_jacobi: np.ndarray

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"pose": self.pose.tolist(), "tensions_N": self.tensions.tolist(),
                "rest_lengths_m": self.rest_lengths.tolist(), "stiffness_EA_over_l0_N_per_m": self.stiffness.tolist(),
                "platform_modes_hz": self.platform_hz.tolist(), "platform_damping": self.platform_damping.tolist(),
                "first_axial_mode_hz": self.first_axial_hz, "drum_mode_hz": self.drum_hz.tolist(),
                "drive_loop_hz": self.drive_hz.tolist(), "drive_loop_damping": self.drive_damping,
                "one_cable_boundary_s": {"gauss-seidel": self.boundary_gs.tolist(),
                                         "jacobi": self.boundary_jacobi.tolist()}}


def _params(cls: type, values: dict[str, float]) -> DriveParams | WinchParams:
    names = {f.name for f in fields(cls)}
    return cls(**{k: float(v) for k, v in values.items() if k in names})


def drive_and_winch(sc: Scenario, cable: int) -> tuple[DriveParams, WinchParams]:
    """The :class:`~cdpr_cosim.model.drive.DriveParams` and :class:`~cdpr_cosim.model.winch.WinchParams` of
    cable ``cable`` (0-based), as the scenario's instances get them."""
    from cdpr_cosim.system.drivetrain import DRIVE_COPIES, fmu_defaults, winch_inertia, winch_parameters

    dt = sc.robot.drivetrain
    winch = winch_parameters(dt, cable)
    drive = {**fmu_defaults("cdpr_drive"), **{k: winch[k] for k in DRIVE_COPIES}, "inertia": winch_inertia(winch),
             **dt.drive[cable]}
    return _params(DriveParams, drive), _params(WinchParams, winch)


def boundary_step(matrix_eigs: Callable[[float], np.ndarray], lo: float = 2e-5, hi: float = 0.05, points: int = 120,
                  rel_tol: float = 1e-4) -> float:
    """The first step [s] at which ``matrix_eigs(H)`` (eigenvalues per step) has a modulus above 1: a
    geometric scan of ``points`` steps over [lo, hi], then bisection to ``rel_tol``; NaN when none is."""
    def unstable(h: float) -> bool:
        return bool(np.abs(matrix_eigs(h)).max() > 1.0)

    grid = np.geomspace(lo, hi, points)
    prev = None
    for h in grid:
        if unstable(float(h)):
            if prev is None:
                return float(h)
            a, b = prev, float(h)
            while b / a > 1.0 + rel_tol:
                mid = math.sqrt(a * b)
                a, b = (a, mid) if unstable(mid) else (mid, b)
            return b
        prev = float(h)
    return math.nan


def _rate_jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of f at x (steps scaled to x)."""
    cols = []
    for j in range(x.size):
        h = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = h
        cols.append((f(x + e) - f(x - e)) / (2.0 * h))
    return np.column_stack(cols)


def cable_modes(sc: Scenario, pos: Sequence[float], with_boundaries: bool = True) -> CableModes:
    """:class:`CableModes` of scenario ``sc``'s robot at rest at the static equilibrium of the set point
    ``pos`` (x, y, z, gamma) [m, rad]."""
    from cdpr_cosim.model import drive as drive_model
    from cdpr_cosim.model import elastic
    from cdpr_cosim.model.equilibrium import require_equilibrium
    from cdpr_cosim.system.robot_loop import plant_geometry

    geom = plant_geometry(sc)
    dt = sc.robot.drivetrain
    eq = require_equilibrium(geom, *[float(v) for v in pos])
    cables = elastic.Cables(np.asarray(dt.stiffness, dtype=float), np.asarray(dt.damping, dtype=float))
    L, _ = elastic.cable_length_rates(geom, eq.pose, np.zeros(6))
    l0 = elastic.equilibrium_rest_lengths(cables.EA, L, eq.tensions)
    zero = np.zeros_like(l0)
    state = np.concatenate((np.asarray(eq.pose, dtype=float), np.zeros(6)))
    A = _rate_jacobian(lambda s: elastic.state_rate(geom, cables, s, l0, zero), state)
    lam = np.linalg.eigvals(A)
    osc = lam[lam.imag > 0.0]
    order = np.argsort(np.abs(osc))
    osc = osc[order]
    platform_hz = np.abs(osc) / (2.0 * math.pi)
    damping = -osc.real / np.abs(osc)
    n_axial = min(geom.ncables, 6)
    first_axial = float(platform_hz[-n_axial]) if platform_hz.size >= n_axial else math.nan
    k = cables.EA / l0
    c = cables.D / l0
    drum_hz, drive_hz, drive_zeta, b_gs, b_j = [], [], [], [], []
    for i in range(geom.ncables):
        dp, wp = drive_and_winch(sc, i)
        drum_hz.append(math.sqrt(k[i] * wp.drum_radius ** 2 / wp.inertia) / (2.0 * math.pi))
        ev = drive_model.continuous_loop(dp, wp, float(k[i]), float(c[i]))
        ev = ev[np.argmax(np.abs(ev.imag))]
        drive_hz.append(abs(ev) / (2.0 * math.pi) if ev.imag != 0.0 else 0.0)
        drive_zeta.append(float(-ev.real / abs(ev)) if ev.imag != 0.0 else None)
        if with_boundaries:
            ki, ci = float(k[i]), float(c[i])
            b_gs.append(boundary_step(lambda h, dp=dp, wp=wp, ki=ki, ci=ci:
                                      drive_model.coupled_loop(dp, wp, ki, h, ci)))
            b_j.append(boundary_step(lambda h, dp=dp, wp=wp, ki=ki, ci=ci:
                                     drive_model.coupled_loop(dp, wp, ki, h, ci, delayed=True)))
        else:
            b_gs.append(math.nan)
            b_j.append(math.nan)
    return CableModes(np.asarray(eq.pose, dtype=float), np.asarray(eq.tensions, dtype=float), l0, k, platform_hz,
                      damping, first_axial, np.asarray(drum_hz), np.asarray(drive_hz), drive_zeta,
                      np.asarray(b_gs), np.asarray(b_j))
