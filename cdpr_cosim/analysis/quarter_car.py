"""The quarter-car: a two-FMU linear oscillator with a closed form (docs/quarter_car.md).

The chassis FMU (``cdpr_quarter_chassis``, mass m_c on the suspension spring k_s and damper d_s) and the wheel
FMU (``cdpr_quarter_wheel``, mass m_w on the tyre spring k_t and damper d_t to the road) are joined by one power
bond: the chassis sends the suspension force F [N] to the wheel, the wheel sends its velocity v_w [m/s] back
(the chassis integrates it to the suspension's lower end). With the state X = (x_c, v_c, x_w, v_w)

    x_c' = v_c,   m_c v_c' = -F,   x_w' = v_w,   m_w v_w' = F - k_t x_w - d_t v_w,
    F = k_s (x_c - x_w) + d_s (v_c - v_w),

the monolithic system is X' = A X and its exact solution X(t) = expm(A t) X(0) (:func:`closed_form`). The co-
simulation holds F and v_w over each exchange step H; its error against the closed form and the bond's energy
residual (the wheel's ``bond_work`` minus the chassis', :mod:`cdpr_cosim.analysis.bond_audit`) are what
:func:`run_case` measures, for Jacobi and Gauss-Seidel, with and without the energy correction
(:mod:`cdpr_cosim.cosim.correction`). The total energy E = E_c + E_w + dissipated_c + dissipated_w is constant in
the monolithic system; in co-simulation E(t) - E(0), from the FMUs' own ``energy`` outputs (the chassis' spring
stretched to the lower end it integrated), equals the bond residual (each side's own balance closes to its RK4's
order), which :func:`run_case` reports as ``energy_drift_J``.

A case file (scenarios/quarter_car.toml) has ``[run]`` (stop_time, step, algorithm, correction, order, fmi,
step_control) and ``[chassis]`` / ``[wheel]`` (the FMUs' parameters by name); :func:`load_case` checks it.
"""

from __future__ import annotations

import dataclasses
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from cdpr_cosim.errors import UserError

__all__ = ["CHASSIS", "WHEEL", "QuarterCar", "closed_form", "load_case", "run_case", "system_matrix"]

CHASSIS, WHEEL = "cdpr_quarter_chassis", "cdpr_quarter_wheel"
#: the instance names and their FMUs
INSTANCES = {"chassis": CHASSIS, "wheel": WHEEL}
RUN_KEYS = ("stop_time", "step", "algorithm", "correction", "order", "fmi", "step_control", "engine")


@dataclass
class QuarterCar:
    """A quarter-car case: the run's settings and each FMU's parameters (name -> value; absent: the FMU's
    start value). ``step`` and ``stop_time`` [s]; ``step_control``: the adaptive master's setting, passed on
    where the master has one (None: the fixed step)."""

    stop_time: float = 5.0
    step: float = 1e-3
    algorithm: str = "jacobi"
    correction: str = "none"
    order: tuple[str, str] = ("chassis", "wheel")
    fmi: str = "2.0"
    engine: str = "auto"
    step_control: dict | None = None
    chassis: dict[str, float] = field(default_factory=dict)
    wheel: dict[str, float] = field(default_factory=dict)

    def parameters(self) -> dict[str, float]:
        """Every parameter of both FMUs: their start values with this case's overrides."""
        from cdpr_cosim.fmu.build import load_spec

        out: dict[str, float] = {}
        for inst, name in INSTANCES.items():
            spec = load_spec(name)
            own = {v.name: float(v.start) for v in spec.variables if v.causality == "parameter"}
            own.update(getattr(self, inst))
            out.update({f"{inst}.{k}": v for k, v in own.items()})
        return out


def load_case(path: str | Path) -> QuarterCar:
    """Read and check a case file (one-line :class:`UserError` naming the file and key)."""
    from cdpr_cosim.fmu.build import load_spec

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{path}: {exc}") from None
    unknown = set(data) - {"run", *INSTANCES}
    if unknown:
        raise UserError(f"{path}: unknown section(s) {sorted(unknown)} (known: run, chassis, wheel)")
    run = data.get("run", {})
    bad = set(run) - set(RUN_KEYS)
    if bad:
        raise UserError(f"{path}: run.{sorted(bad)[0]}: unknown key (known: {', '.join(RUN_KEYS)})")
    case = QuarterCar()
    for key in ("stop_time", "step"):
        if key in run:
            value = run[key]
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < 1e4:
                raise UserError(f"{path}: run.{key}: must be a number of seconds in (0, 1e4), got {value!r:.40}")
            setattr(case, key, float(value))
    choices = {"algorithm": ("jacobi", "gauss-seidel"), "correction": ("none", "energy"), "fmi": ("2.0", "3.0"),
               "engine": ("auto", "native", "python")}
    for key, allowed in choices.items():
        if key in run:
            if run[key] not in allowed:
                raise UserError(f"{path}: run.{key}: {run[key]!r:.40} is not one of {', '.join(allowed)}")
            setattr(case, key, run[key])
    if "order" in run:
        if sorted(run["order"]) != sorted(INSTANCES):
            raise UserError(f"{path}: run.order: must list chassis and wheel once each")
        case.order = tuple(run["order"])
    if "step_control" in run:
        if not isinstance(run["step_control"], dict):
            raise UserError(f"{path}: run.step_control: must be a table, e.g. {{ method = \"ecco\" }}")
        case.step_control = dict(run["step_control"])
    for inst, name in INSTANCES.items():
        table = data.get(inst, {})
        known = {v.name for v in load_spec(name).variables if v.causality == "parameter"}
        for key, value in table.items():
            if key not in known:
                raise UserError(f"{path}: {inst}.{key}: no parameter of {name} (known: {', '.join(sorted(known))})")
            if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
                raise UserError(f"{path}: {inst}.{key}: must be a finite number, got {value!r:.40}")
        setattr(case, inst, {k: float(v) for k, v in table.items()})
    return case


def system_matrix(p: dict[str, float]) -> np.ndarray:
    """A (4, 4) of the monolithic system X' = A X, X = (x_c [m], v_c [m/s], x_w [m], v_w [m/s]), from the
    parameters of :meth:`QuarterCar.parameters`."""
    mc, ks, ds = p["chassis.chassis_mass"], p["chassis.suspension_stiffness"], p["chassis.suspension_damping"]
    mw, kt, dt = p["wheel.wheel_mass"], p["wheel.tire_stiffness"], p["wheel.tire_damping"]
    return np.array([[0.0, 1.0, 0.0, 0.0],
                     [-ks / mc, -ds / mc, ks / mc, ds / mc],
                     [0.0, 0.0, 0.0, 1.0],
                     [ks / mw, ds / mw, -(ks + kt) / mw, -(ds + dt) / mw]])


def initial_state(p: dict[str, float]) -> np.ndarray:
    """X(0) (4,) from the FMUs' start parameters (the chassis' wheel_position_start is the wheel's)."""
    return np.array([p["chassis.chassis_position_start"], p["chassis.chassis_velocity_start"],
                     p["wheel.wheel_position_start"], p["wheel.wheel_velocity_start"]])


def closed_form(times: np.ndarray, p: dict[str, float]) -> np.ndarray:
    """The exact states (len(times), 4) at ``times`` [s] (from 0): expm(A t) X(0)."""
    a, x0 = system_matrix(p), initial_state(p)
    return np.array([scipy.linalg.expm(a * t) @ x0 for t in np.asarray(times, dtype=float)])


def total_energy(x: np.ndarray, p: dict[str, float]) -> np.ndarray:
    """The stored energy [J] of states x (..., 4): both masses' kinetic and both springs' energy."""
    xc, vc, xw, vw = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    return 0.5 * (p["chassis.chassis_mass"] * vc**2 + p["chassis.suspension_stiffness"] * (xc - xw)**2
                  + p["wheel.wheel_mass"] * vw**2 + p["wheel.tire_stiffness"] * xw**2)


def build(case: QuarterCar):  # noqa: ANN201 (a CoSimulation; imported late)
    """The master's co-simulation of the case (components opened, parameters set, the bond wired)."""
    from cdpr_cosim.cosim.algorithm import CoSimulation
    from cdpr_cosim.cosim.connections import Connection
    from cdpr_cosim.cosim.loading import open_component
    from cdpr_cosim.cosim.step_control import step_control_from_table
    from cdpr_cosim.fmu.build import fmu_path

    if case.wheel.get("wheel_position_start", 0.0) != case.chassis.get("wheel_position_start", 0.0):
        raise UserError("quarter car: chassis.wheel_position_start must equal wheel.wheel_position_start")
    components = {inst: open_component(inst, Path(fmu_path(name, fmi_version=case.fmi)))
                  for inst, name in INSTANCES.items()}
    for inst in INSTANCES:
        components[inst].set_parameters(getattr(case, inst))
    connections = [Connection("chassis", "suspension_force", "wheel", "suspension_force"),
                   Connection("wheel", "wheel_velocity", "chassis", "wheel_velocity")]
    try:
        control = None if case.step_control is None else step_control_from_table(case.step_control, case.step)
        return CoSimulation(components, connections, case.step, case.stop_time, case.algorithm, list(case.order),
                            engine=case.engine, correction=case.correction, step_control=control)
    except ValueError as exc:  # a StepControlError too
        for c in components.values():
            c.close()
        raise UserError(f"quarter car: {exc}") from None


def run_case(case: QuarterCar) -> dict[str, Any]:
    """Run the case and measure it against the closed form: ``error_m`` (the largest |x - x_exact| of both
    positions over the run [m]), ``bond_residual_J`` (the wheel's bond work minus the chassis' at the end [J]),
    ``max_bond_residual_J`` (its largest magnitude), ``energy_drift_J`` (E(T) + dissipated - E(0)),
    ``steps`` (exchange steps taken), ``wall_time_s``, ``status`` and the time series (``time``, ``states``
    (rows, 4), ``exact``, ``residual``)."""
    p = case.parameters()
    cosim = build(case)
    try:
        cosim.initialize()
        wall = time.perf_counter()
        res = cosim.run()
        wall = time.perf_counter() - wall
    finally:
        cosim.close()
    t = np.asarray(res.time, dtype=float)
    states = np.column_stack([res["chassis.chassis_position"], res["chassis.chassis_velocity"],
                              res["wheel.wheel_position"], res["wheel.wheel_velocity"]])
    exact = closed_form(t - t[0], p)
    residual = np.asarray(res["wheel.bond_work"]) - np.asarray(res["chassis.bond_work"])
    # the sides' own energies (the chassis' spring as it sees it: stretched to the end it integrated)
    stored = sum(np.asarray(res[f"{inst}.{name}"]) for inst in INSTANCES for name in ("energy", "dissipated"))
    error = np.abs(states[:, [0, 2]] - exact[:, [0, 2]]).max()
    return {"algorithm": case.algorithm, "correction": case.correction, "step": case.step,
            "steps": int(res.info.steps_done), "status": res.status, "error_m": float(error),
            "bond_residual_J": float(residual[-1]), "max_bond_residual_J": float(np.abs(residual).max()),
            "energy_drift_J": float(stored[-1] - total_energy(initial_state(p), p)),
            "energy_J": float(total_energy(initial_state(p), p)), "wall_time_s": wall, "engine": res.info.engine,
            "time": t, "states": states, "exact": exact, "residual": residual}


def study(case: QuarterCar, steps: list[float]) -> list[dict[str, Any]]:
    """:func:`run_case` for every step of ``steps`` [s] x (jacobi, gauss-seidel) x (none, energy), the time
    series left out."""
    rows = []
    for h in steps:
        for algorithm in ("jacobi", "gauss-seidel"):
            for correction in ("none", "energy"):
                r = run_case(dataclasses.replace(case, step=h, algorithm=algorithm, correction=correction))
                rows.append({k: v for k, v in r.items() if not isinstance(v, np.ndarray)})
    return rows
