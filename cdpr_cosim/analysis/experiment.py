"""The identification experiment through the master: the scenario's FMUs at a fixed point, impulses injected
into their connections, the responses recorded (for :func:`cdpr_cosim.analysis.identify.identify_modes`).

The master owns the connections, so it can perturb any of them without knowing what the FMUs compute: an
:class:`~cdpr_cosim.cosim.plan.Injection` adds a value to a connection over one exchange interval, the same
hook that injects the noise. :func:`master_experiment` returns experiment(channel, amplitude) -> responses:

* the co-simulation is the scenario's own (its FMU files, Co-Simulation or Model Exchange interfaces,
  connection overrides, engine, limits; :func:`cdpr_cosim.system.robot_loop.build`) at exchange step H and
  coupling order C, without noise, holding: the trajectory starts and ends at the hold reference;
* the plant starts at the fixed point z* of the loop (its pose at rest, the held command as its tension
  inputs' start values, through the same start values every run sets; :func:`cdpr_cosim.system.robot_loop.build`'s
  ``start``). The loop does not settle there from the scenario's move (at the paper's hold point no H > 0 is
  asymptotically stable), so the experiment starts from it; the unperturbed run checks it (its drift is
  :attr:`MasterExperiment.drift`);
* ``channel`` is a connected input ``<instance>.<variable>`` (e.g. ``plant.tension[1]``, a cable's tension as
  the plant receives it, or ``controller.alpha``, a measurement); ``amplitude`` (its unit) is added over
  [t_0, t_1) (an impulse of amplitude * H);
* the responses are the recorded ``outputs`` at t_k, k = 0..n-1 (row 0 the start, before the impulse acts);
  a run that fails (a limit, a diverging FMU) gives the rows before the failure.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cdpr_cosim.analysis.modes import STATE_NAMES
from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.plan import Injection
from cdpr_cosim.errors import UserError
from cdpr_cosim.model.equilibrium import Equilibrium
from cdpr_cosim.scenario.schema import Scenario

__all__ = ["DEFAULT_CHANNELS", "MasterExperiment", "ExperimentError", "hold_scenario", "master_experiment"]

#: channels excited by default: the tensions of cables 1 and 2 as the plant receives them (each excites both
#: sway modes; the NumPy reference experiment's default too)
DEFAULT_CHANNELS = ("plant.tension[1]", "plant.tension[2]")


class ExperimentError(UserError, ValueError):
    """The experiment cannot be run as asked (unknown channel or output, the FMUs fail at the start)."""


def hold_scenario(sc: Scenario, step: float, algorithm: str, pos: Sequence[float], duration: float) -> Scenario:
    """The scenario ``sc`` holding at the reference ``pos`` (4,) [m, rad] for ``duration`` [s] (rounded up to
    whole exchange steps H = ``step`` [s]) with coupling ``algorithm``: a point-to-point path from ``pos`` to
    ``pos`` (no via points, no shaper), no noise, every row recorded; everything else (FMU files, interfaces,
    connections, engine, limits, poles, models) as in ``sc``."""
    n = max(2, int(math.ceil(duration / step - 1e-9)))
    p = tuple(float(v) for v in pos)
    return dataclasses.replace(sc, name=f"{sc.name} hold H={step:g}s {algorithm}", step=float(step),
                               algorithm=algorithm, stop_time=n * float(step), record_every=1, start=p, end=p,
                               t_start=0.0, path="quintic", via=[], shaper_frequency=(), shaper_damping=(),
                               shaper_type=(), noise=[], fmus=dict(sc.fmus), raw={})


@dataclasses.dataclass
class MasterExperiment:
    """experiment(channel, amplitude) -> (n_steps, len(outputs)) on the scenario's FMUs (module docstring).

    Attributes:
        scenario: the hold scenario (:func:`hold_scenario`). start: the plant's start (the fixed point).
        outputs: the recorded columns (``<instance>.<variable>``). channels: the connected inputs that can
            be excited. runs: the co-simulations run so far. drift: max over the unperturbed run (amplitude
            0) of |output(t_k) - output(t_0)| per output (None before it ran): how well the start is a fixed
            point of the FMUs' loop. engine: the engine that ran. failures: reasons of runs that ended early.
    """

    scenario: Scenario
    start: Equilibrium
    outputs: list[str]
    channels: list[str]
    runs: int = 0
    drift: np.ndarray | None = None
    engine: str = ""
    failures: list[str] = dataclasses.field(default_factory=list)

    def __call__(self, channel: str, amplitude: float) -> np.ndarray:
        from cdpr_cosim.system.robot_loop import build

        inst, var = self.channel(channel).split(".", 1)
        values = np.zeros((round(self.scenario.stop_time / self.scenario.step) + 1, 1))
        values[0, 0] = float(amplitude)
        cosim = build(self.scenario, [Injection("impulse", ((inst, var),), values)], start=self.start)
        try:
            cosim.initialize()
            res = cosim.run()
        except ComponentError as exc:
            raise ExperimentError(f"the FMUs cannot start at the fixed point: {exc}") from None
        finally:
            cosim.close()
        self.runs += 1
        self.engine = res.info.engine
        if res.status != "completed":
            self.failures.append(f"{channel} {amplitude:+g}: {res.status} at t = {res.failure_time}: {res.reason}")
            if len(res.time) < 2:
                raise ExperimentError(f"the co-simulation at the fixed point fails at once ({res.reason})")
        y = res.stack(self.outputs)[: len(res.time) - 1]
        if amplitude == 0.0:
            self.drift = np.abs(y - y[0]).max(axis=0)
        return y

    def channel(self, name: str) -> str:
        """The connected input ``name`` (``<instance>.<variable>``, or a variable name only one instance's
        connected inputs have); ExperimentError for anything else."""
        if name in self.channels:
            return name
        matches = [c for c in self.channels if c.split(".", 1)[1] == name]
        if len(matches) == 1:
            return matches[0]
        raise ExperimentError(f"channel {name!r} is not a connected input (valid: {', '.join(self.channels)})")

    def to_dict(self) -> dict:
        """JSON-ready description (for stability.json)."""
        return {"kind": "master", "fmus": "the scenario's FMUs, run by the co-simulation master",
                "fmu_files": {inst: Path(path).name for inst, path in self.scenario.fmus.items()},
                "interfaces": {inst: "model-exchange" if inst in self.scenario.model_exchange else "co-simulation"
                               for inst in self.scenario.fmus},
                "engine": self.engine, "runs": self.runs, "window_s": self.scenario.stop_time,
                "outputs": self.outputs, "start_pose": self.start.pose.tolist(),
                "start_tensions_N": self.start.tensions.tolist(),
                "fixed_point_drift": None if self.drift is None else float(self.drift.max()),
                "failures": self.failures}


def master_experiment(sc: Scenario, step: float, algorithm: str, pos: Sequence[float], fixed: np.ndarray,
                      duration: float, outputs: Sequence[str] | None = None) -> MasterExperiment:
    """The experiment on scenario ``sc``'s FMUs at step H = ``step`` [s], coupling ``algorithm``, holding at
    the reference ``pos`` (4,), the plant starting at the fixed point ``fixed`` (12,) or (16,) (the state
    [pose, rates], the held command appended for Jacobi; e.g. :func:`cdpr_cosim.analysis.exact.fixed_point`'s),
    each response ``duration`` [s] long.

    ``outputs``: recorded columns (default the plant's 12 state outputs ``plant.<name>``, :data:`STATE_NAMES`,
    when it has them, else every Real output). Raises ExperimentError for an unknown output.
    """
    from cdpr_cosim.system.robot_loop import build, fmu_files

    z = np.asarray(fixed, dtype=float)
    hold = hold_scenario(sc, step, algorithm, pos, duration)
    hold.fmus = fmu_files(sc)  # found (or built) once, not per run
    if z.size > 12:
        tensions = z[12:16]
    else:  # the Gauss-Seidel fixed point's command: the control law at z* (exact.ExchangeMap.command)
        from cdpr_cosim.analysis.exact import loop_map

        tensions = loop_map(sc, step, algorithm, pos).command(z[:12].tolist())[0]
    start = Equilibrium(z[:6], np.asarray(tensions, dtype=float), 0.0, True, "")
    probe = build(hold, start=start)  # the columns and connected inputs (instantiated, never initialized)
    try:
        columns, inputs = list(probe.real_columns), list(probe.plan.inputs.names)
    finally:
        probe.close()
    if outputs is None:
        state = [f"plant.{name}" for name in STATE_NAMES]
        outputs = state if set(state) <= set(columns) else columns
    unknown = [o for o in outputs if o not in columns]
    if unknown:
        raise ExperimentError(f"output(s) {', '.join(unknown)} are not recorded outputs (valid: {', '.join(columns)})")
    return MasterExperiment(hold, start, list(outputs), inputs)
