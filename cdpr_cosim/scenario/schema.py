"""The :class:`Scenario` a scenario file becomes (:mod:`cdpr_cosim.scenario.parse` reads and checks it).

Plain data: every field has its default here, the keys that set it are documented in ``docs/scenarios.md``.
The section readers (:mod:`cdpr_cosim.scenario.coupling`, :mod:`~cdpr_cosim.scenario.trajectory`,
:mod:`~cdpr_cosim.scenario.ssp_section`) fill it; nothing here imports them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from cdpr_cosim.model.sway_identify import IdentifySettings
from cdpr_cosim.scenario.recovery import RecoverySettings
from cdpr_cosim.scenario.sensing import SensingSettings

if TYPE_CHECKING:
    from cdpr_cosim.cosim.events import Event
    from cdpr_cosim.cosim.step_control import StepControl
    from cdpr_cosim.scenario.instances import InstanceEntry
    from cdpr_cosim.scenario.robot import Robot


@dataclass(frozen=True)
class NoiseEntry:
    inputs: tuple[str, ...]
    power: float
    sample_time: float
    seed: int | None


@dataclass
class Scenario:
    """A validated scenario. ``source`` is the file it came from (None when built in code)."""

    name: str = "scenario"
    description: str = ""
    stop_time: float = 20.0
    step: float = 0.001
    algorithm: str = "gauss-seidel"
    record_every: int = 1
    seed: int = 0
    engine: str = "auto"
    on_discard: str = "stop"
    min_step: float | None = None
    #: a component's own step [s] (multi-rate: a whole multiple of ``step``), by instance; only those > step
    component_steps: dict[str, float] = field(default_factory=dict)
    #: the default input extrapolation of every connection ("hold", "linear", "quadratic")
    extrapolation: str = "hold"
    #: a ``[[connection]]`` entry's own extrapolation, by its ``to`` endpoint
    connection_extrapolation: dict[str, str] = field(default_factory=dict)
    #: real-time pacing: simulated seconds per wall second (None: off)
    real_time_factor: float | None = None
    #: an adaptive exchange step (``[run] step_control``, cdpr_cosim.cosim.step_control.StepControl); None: fixed
    step_control: StepControl | None = None
    #: the power bonds' energy correction: "none" or "energy" (cosim.correction)
    correction: str = "none"
    #: the SSP package that is the system (``[system] ssp``, absolute), None: the project's robot
    system_ssp: Path | None = None
    tilt_max_deg: float | None = None
    room_limit: bool = False
    stop_on_singular: bool = False
    stop_on_saturation: bool = False
    preset: str = "crossed"
    #: the robot file of ``[robot] file`` (absolute), which replaces the preset; None: the preset
    robot_file: Path | None = None
    #: the robot file as read when the scenario was (None: the preset); what every later step uses
    robot: Robot | None = field(default=None, compare=False, repr=False)
    geometry_parameters: dict[str, float] = field(default_factory=dict)
    start: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 0.0)
    integrator_step: float = 0.001
    #: instances run through their Model Exchange interface (the others: Co-Simulation)
    model_exchange: tuple[str, ...] = ()
    me_integrator: str = "rk4"
    me_rtol: float = 1e-8
    me_atol: float = 1e-10
    end: tuple[float, float, float, float] = (2.0, 2.0, 1.5, 0.0)
    t_start: float = 0.0
    duration: float = 10.0
    path: str = "quintic"
    via: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    circle_center: tuple[float, ...] = (2.5, 2.5, 1.0)
    circle_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    circle_turns: float = 1.0
    shaper_frequency: tuple[float, ...] = ()
    shaper_damping: tuple[float, ...] = ()
    shaper_type: tuple[str, ...] = ()
    poles: dict[str, tuple[float, float]] = field(
        default_factory=lambda: {k: (-10.0, -10.0) for k in ("x", "y", "z", "gamma")})
    tension_min: float = 1.0
    tension_max: float = 500.0
    max_condition_number: float = 1e6
    controller_model: dict[str, float] = field(default_factory=dict)
    law: str = "paper"
    #: the sway-damping law's design: "continuous" or "sampled" (for the run's step and coupling)
    design: str = "continuous"
    #: the step [s] a sampled design is made for (None: the run's step, also under --step)
    design_step: float | None = None
    identify: IdentifySettings = field(default_factory=IdentifySettings)
    #: ``[controller] on_cable_loss`` and its settings: what the controller does on a lost cable
    recovery: RecoverySettings = field(default_factory=RecoverySettings)
    #: ``[sensing]``: sensors and an estimator between plant and controller (off: the loop as it was)
    sensing: SensingSettings = field(default_factory=SensingSettings)
    fmus: dict[str, Path] = field(default_factory=dict)
    noise: list[NoiseEntry] = field(default_factory=list)
    connections: list[tuple[str, str]] = field(default_factory=list)
    #: the further instances of ``[[instance]]`` entries (cdpr_cosim.scenario.instances), in file order
    instances: list[InstanceEntry] = field(default_factory=list)
    #: the ``[[event]]`` entries (cdpr_cosim.cosim.events), in file order
    events: list[Event] = field(default_factory=list)
    #: the ``[[bond]]`` entries (cdpr_cosim.scenario.bonds): (force output, velocity output) pairs declared by
    #: hand; empty: the bonds the FMUs' units give
    bonds: tuple[tuple[str, str], ...] = ()
    source: Path | None = None
    raw: dict = field(default_factory=dict)
