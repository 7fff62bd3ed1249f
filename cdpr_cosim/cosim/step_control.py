"""Adaptive exchange steps: what a scenario's ``[run] step_control`` asks for, and the step-size laws.

Two methods choose the exchange step H_n of every macro step t_n -> t_n + H_n (the loop is in
:mod:`cdpr_cosim.cosim.adaptive`):

- ``ecco``: the energy-conservation-based co-simulation of Sadjina et al. (2017), "Energy conservation in
  co-simulation of non-linear mechanical systems", as OSP libcosim's ``ecco_algorithm`` implements it. After
  every step, for every power bond b (:mod:`cdpr_cosim.system.bonds`) with its two sides' own energy over
  the step, dW_A (the force side's ``bond_work`` increment) and dW_B (the velocity side's) [J]:

      e_b = |dW_B - dW_A| / (atol + rtol * max(|dW_A|, |dW_B|)),    eps = sqrt(mean_b e_b**2)

  (libcosim forms dW from the two sides' power at the step's end times H; here each side's own integral over
  the step is used, as the bond audit does). The PI law then gives the next step

      H_{n+1} = clip(clip(safety * eps_n**-(i_gain + p_gain) * eps_{n-1}**p_gain, min_change_rate,
                          max_change_rate) * H_n, min_step, max_step)

  and keeps H_n unchanged while eps_n or eps_{n-1} is zero (libcosim's rule). As in ECCO, no step is
  rejected: the residual steers the next step, it does not redo this one.
- ``error``: a local error estimate of the exchanged inputs. An input held over the step (zero-order hold)
  differs from the value received at its end by e_i = |u_i(t_n + H_n) - u_i(t_n)| (the hold's error, first order
  in H); eps = sqrt(mean_i (e_i / (atol + rtol * max(|u_i(t_n)|, |u_i(t_n + H_n)|)))**2) over every connected
  Real input. A step with eps > 1 is rejected: every FMU goes back to its state saved at t_n (get/set FMU
  state) and the step is retaken with H_n * max(min_change_rate, safety / eps). An accepted step sets the next
  one with the same PI law as ``ecco``.

Bounds: a step is never above ``max_step``; it is never below ``min_step`` except the last one, which ends the
run exactly at ``stop_time`` (as libcosim: "the remainder can be below the minimum"). A step at ``min_step``
that still fails the tolerance (``error``) is accepted and counted (``at_min_step = "accept"``, the default),
or fails the run with a reason naming the time and the estimate (``at_min_step = "fail"``).

Parameters and defaults (:class:`StepControl`); the controller's values are libcosim's (its ECCO tests:
safety 0.99, change rates 0.2 .. 1.5, p_gain 0.2, i_gain 0.15); the tolerances are ours (libcosim's 1e-6 are
for its test models' energies; a cable robot's bond moves about 1e-3 J per millisecond):

======================  ==============  =====================================================================
key                     default         meaning
======================  ==============  =====================================================================
``method``              (required)      ``"ecco"`` or ``"error"``
``initial_step``        ``run.step``    the first exchange step [s]
``min_step``            run.step / 10   the smallest step [s] (> 0, <= initial_step)
``max_step``            run.step * 10   the largest step [s] (>= initial_step)
``rtol``                1e-3            relative tolerance (> 0)
``atol``                1e-6            absolute tolerance [J for ecco; the inputs' units for error] (> 0)
``safety``              0.99            safety factor in (0, 1]
``p_gain``              0.2             proportional exponent of the PI law (>= 0)
``i_gain``              0.15            integral exponent of the PI law (> 0)
``min_change_rate``     0.2             smallest step ratio H_{n+1} / H_n (in (0, 1])
``max_change_rate``     1.5             largest step ratio (>= 1)
``at_min_step``         ``"accept"``    ``"accept"`` (counted) or ``"fail"`` a step at min_step over tolerance
``cap``                 ``"none"``      ``"stability"``: max_step capped at cap_safety x the loop's stability
                                        boundary (:mod:`cdpr_cosim.analysis.step_cap`, computed once before the
                                        run; initial_step lowered to the cap too)
``cap_safety``          0.8             the cap's fraction of the boundary (in (0, 1])
======================  ==============  =====================================================================

Not combined (refused in one line by :func:`check_plan`): component steps of their own (multi-rate), input
extrapolation other than hold, scenario events, noise or other injections, ``record_every`` > 1,
``on_discard = "retry"``, real-time pacing. Both engines run it (:mod:`cdpr_cosim.cosim.native_adaptive`).
With ``cap = "stability"`` the step never exceeds cap_safety times the boundary ``cdpr-cosim stability`` computes
for the loop (where that analysis applies; refused in one line elsewhere).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

__all__ = ["METHODS", "InputErrorEstimate", "StepControl", "StepControlError", "check_plan", "error_estimate",
           "input_error", "pi_step", "residual_error", "step_control_from_table"]

#: the step-control methods of ``[run] step_control``
METHODS = ("ecco", "error")
#: what happens to a step at min_step that fails the tolerance
AT_MIN_STEP = ("accept", "fail")
#: what caps max_step besides the key itself: nothing, or the loop's stability boundary
CAPS = ("none", "stability")


class StepControlError(ValueError):
    """A step-control setting that cannot be used; the message names the key."""


@dataclass(frozen=True)
class StepControl:
    """The settings of an adaptive exchange step (see the module docstring for each, its unit and default)."""

    method: str
    initial_step: float
    min_step: float
    max_step: float
    rtol: float = 1e-3
    atol: float = 1e-6
    safety: float = 0.99
    p_gain: float = 0.2
    i_gain: float = 0.15
    min_change_rate: float = 0.2
    max_change_rate: float = 1.5
    at_min_step: str = "accept"
    cap: str = "none"
    cap_safety: float = 0.8
    #: with cap = "stability", after :meth:`capped`: the boundary [s], where and how it was found, the cap [s],
    #: and the max_step / initial_step before the cap (None: not capped yet)
    cap_record: dict | None = field(default=None, compare=False)
    #: the keys the table gave (the others are defaults, min_step and max_step from the run's step)
    given: tuple[str, ...] = field(default=(), compare=False)

    def as_dict(self) -> dict:
        """Every setting, resolved (run.json's record of what the controller used)."""
        out = asdict(self)
        del out["given"]
        if out["cap_record"] is None:
            del out["cap_record"]
        return out

    def table(self) -> dict:
        """The settings as ``[run] step_control`` gave them (read back with the same run step, the same
        settings; with another step, as the file would give at that step)."""
        uncapped = {**self.as_dict(), **(self.cap_record or {}).get("uncapped", {})}
        return {k: v for k, v in uncapped.items() if k == "method" or k in self.given}

    def capped(self, boundary: dict) -> StepControl:
        """These settings with max_step (and initial_step, where above it) lowered to cap_safety x
        ``boundary["boundary_s"]`` [s]; ``boundary`` (the analysis' record, :mod:`cdpr_cosim.analysis.step_cap`)
        is kept in :attr:`cap_record` with the cap and the settings before it. StepControlError when the cap
        falls below min_step."""
        cap = self.cap_safety * float(boundary["boundary_s"])
        if cap < self.min_step:
            raise StepControlError(f"run.step_control.cap: cap_safety x the stability boundary = {self.cap_safety:g} x "
                                   f"{boundary['boundary_s']:.4g} s = {cap:.4g} s is below min_step = "
                                   f"{self.min_step:g} s")
        record = {**boundary, "cap_safety": self.cap_safety, "cap_s": cap,
                  "uncapped": {"max_step": self.max_step, "initial_step": self.initial_step}}
        return replace(self, max_step=min(self.max_step, cap), initial_step=min(self.initial_step, cap),
                       cap_record=record)


_RANGES = {  # key: (low, high, low inclusive)
    "rtol": (0.0, 1.0, False), "atol": (0.0, 1e6, False), "safety": (0.0, 1.0, False),
    "p_gain": (0.0, 10.0, True), "i_gain": (0.0, 10.0, False), "min_change_rate": (0.0, 1.0, False),
    "max_change_rate": (1.0, 1e3, True), "cap_safety": (0.0, 1.0, False),
}


def _number(value: object, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise StepControlError(f"{key}: expected a finite number, got {value!r:.40}")
    return float(value)


def step_control_from_table(table: object, step: float, where: str = "run.step_control") -> StepControl:
    """``[run] step_control`` (a TOML table) as :class:`StepControl`, with ``step`` [s] the run's step (the
    default initial step; min_step and max_step default to step / 10 and step * 10). Raises
    :class:`StepControlError` naming ``where.<key>`` for an unknown key, a value of the wrong type or range,
    min_step > max_step, or an initial step outside [min_step, max_step]."""
    if not isinstance(table, dict):
        raise StepControlError(f"{where}: expected a table {{ method = \"ecco\" | \"error\", ... }}, got "
                               f"{table!r:.40}")
    known = [f.name for f in fields(StepControl) if f.name not in ("given", "cap_record")]
    for key in table:
        if key not in known:
            raise StepControlError(f"{where}.{key}: unknown key (allowed: {', '.join(known)})")
    if "method" not in table:
        raise StepControlError(f"{where}.method: missing (one of {', '.join(METHODS)})")
    if table["method"] not in METHODS:
        raise StepControlError(f"{where}.method: {table['method']!r:.40} is not one of {', '.join(METHODS)}")
    if table.get("at_min_step", "accept") not in AT_MIN_STEP:
        raise StepControlError(f"{where}.at_min_step: {table['at_min_step']!r:.40} is not one of "
                               f"{', '.join(AT_MIN_STEP)}")
    if table.get("cap", "none") not in CAPS:
        raise StepControlError(f"{where}.cap: {table['cap']!r:.40} is not one of {', '.join(CAPS)}")
    values: dict = {"method": table["method"], "at_min_step": table.get("at_min_step", "accept"),
                    "cap": table.get("cap", "none")}
    for key in ("initial_step", "min_step", "max_step"):
        if key in table:
            values[key] = _number(table[key], f"{where}.{key}")
            if values[key] <= 0:
                raise StepControlError(f"{where}.{key}: {values[key]:g} s must be > 0")
    values.setdefault("initial_step", float(step))
    values.setdefault("min_step", float(step) / 10)
    values.setdefault("max_step", float(step) * 10)
    if values["min_step"] > values["max_step"]:
        raise StepControlError(f"{where}.min_step: {values['min_step']:g} s is above max_step = "
                               f"{values['max_step']:g} s")
    if not values["min_step"] <= values["initial_step"] <= values["max_step"]:
        key = "initial_step" if "initial_step" in table else "min_step" if values["min_step"] > step else "max_step"
        raise StepControlError(f"{where}.{key}: the initial step {values['initial_step']:g} s must lie in "
                               f"[min_step, max_step] = [{values['min_step']:g}, {values['max_step']:g}] s")
    for key, (low, high, inclusive) in _RANGES.items():
        if key in table:
            v = _number(table[key], f"{where}.{key}")
            if not ((v >= low) if inclusive else (v > low)) or v > high:
                raise StepControlError(f"{where}.{key}: {v:g} is out of range ({'[' if inclusive else '('}"
                                       f"{low:g}, {high:g}])")
            values[key] = v
    return StepControl(**values, given=tuple(k for k in known if k in table))


def pi_step(control: StepControl, h: float, eps: float, eps_prev: float) -> float:
    """The next step [s] after a step of ``h`` [s] with error estimate ``eps`` (1 is the tolerance) and the
    previous accepted step's ``eps_prev`` (libcosim's ECCO law, module docstring): h itself while either is 0."""
    if eps == 0.0 or eps_prev == 0.0:
        return h
    gain = control.safety * eps ** (-control.i_gain - control.p_gain) * eps_prev ** control.p_gain
    gain = min(max(gain, control.min_change_rate), control.max_change_rate)
    return min(max(gain * h, control.min_step), control.max_step)


def rejected_step(control: StepControl, h: float, eps: float) -> float:
    """The step [s] to retake a rejected step of ``h`` [s] with estimate ``eps`` > 1: h * max(min_change_rate,
    safety / eps), not below min_step."""
    return max(h * max(control.min_change_rate, control.safety / eps), control.min_step)


def residual_error(control: StepControl, d_force: np.ndarray, d_velocity: np.ndarray) -> float:
    """ECCO's estimate eps over the bonds: ``d_force`` and ``d_velocity`` (bonds,) are the force and the velocity
    side's own energy over the step [J] (module docstring)."""
    level = np.maximum(np.abs(d_force), np.abs(d_velocity))
    e = np.abs(d_velocity - d_force) / (control.atol + control.rtol * level)
    return float(np.sqrt(np.mean(e * e)))


def input_error(control: StepControl, held: np.ndarray, received: np.ndarray) -> float:
    """The ``error`` method's eps: the inputs ``held`` over the step against those ``received`` at its end
    (both (inputs,), any units; module docstring)."""
    scale = control.atol + control.rtol * np.maximum(np.abs(held), np.abs(received))
    e = (received - held) / scale
    return float(np.sqrt(np.mean(e * e)))


def error_estimate(control: StepControl, y0: np.ndarray, y1: np.ndarray, bonds: np.ndarray,
                   sources: np.ndarray) -> float:
    """eps of a step that took the outputs from ``y0`` to ``y1`` (the master's output vectors): for ``ecco``
    over the bond-work index pairs ``bonds`` (bonds, 2) [force side, velocity side]; for ``error`` over the
    output indices ``sources`` that feed Real inputs. The same sums as :func:`residual_error` and
    :func:`input_error`, in Python floats (a few values: cheaper than NumPy's per-call cost). The adaptive
    loop calls it for ``ecco``; for ``error`` (every connected input, some 50 on the robot) it calls
    :class:`InputErrorEstimate`, which gives the same float."""
    atol, rtol = control.atol, control.rtol
    total = 0.0
    if control.method == "ecco":
        f, v = bonds[:, 0], bonds[:, 1]
        for f0, f1, v0, v1 in zip(y0.take(f).tolist(), y1.take(f).tolist(), y0.take(v).tolist(),
                                  y1.take(v).tolist(), strict=True):
            d_force, d_velocity = f1 - f0, v1 - v0
            e = abs(d_velocity - d_force) / (atol + rtol * max(abs(d_force), abs(d_velocity)))
            total += e * e
        return math.sqrt(total / len(f)) if len(f) else 0.0
    for held, received in zip(y0.take(sources).tolist(), y1.take(sources).tolist(), strict=True):
        e = (received - held) / (atol + rtol * max(abs(held), abs(received)))
        total += e * e
    return math.sqrt(total / len(sources)) if len(sources) else 0.0


class InputErrorEstimate:
    """The ``error`` method's eps of :func:`error_estimate`, bit for bit, over preallocated buffers: ``sources``
    (inputs,) are the output indices that feed Real inputs. Each call gathers the held and the received values
    and forms e_i and the sum of e_i**2 in NumPy calls with ``out=`` (no allocation per step); the sum is
    ``np.add.accumulate``, left to right as the Python loop adds, so eps is the same float."""

    def __init__(self, control: StepControl, sources: np.ndarray) -> None:
        self.atol, self.rtol = control.atol, control.rtol
        self.sources = np.ascontiguousarray(sources, dtype=np.intp)
        n = len(self.sources)
        self.n = n
        self.values = np.empty((2, n))  # held, received
        self.held, self.received = self.values[0], self.values[1]
        self.magnitude = np.empty((2, n))
        self.magnitude_held, self.magnitude_received = self.magnitude[0], self.magnitude[1]
        self.scale = np.empty(n)
        self.e = np.empty(n)

    def __call__(self, y0: np.ndarray, y1: np.ndarray) -> float:
        """eps of a step that took the master's outputs from ``y0`` to ``y1`` (both (outputs,))."""
        if not self.n:
            return 0.0
        held, received, scale, e = self.held, self.received, self.scale, self.e
        np.take(y0, self.sources, out=held)
        np.take(y1, self.sources, out=received)
        np.abs(self.values, out=self.magnitude)
        np.maximum(self.magnitude_held, self.magnitude_received, out=scale)
        np.multiply(scale, self.rtol, out=scale)
        np.add(scale, self.atol, out=scale)
        np.subtract(received, held, out=e)
        np.divide(e, scale, out=e)
        np.multiply(e, e, out=e)
        return math.sqrt(float(np.add.accumulate(e, out=e)[-1]) / self.n)


def check_plan(control: StepControl, *, rates: dict, extrapolation: dict, events: Sequence, injections: Sequence,
               record_every: int, on_discard: str, real_time_factor: float | None,
               n_bonds: int, states: bool, correction: str = "none") -> None:
    """Refuse (StepControlError, one line naming the key) what adaptive steps are not combined with (module
    docstring); ``n_bonds``: the audited power bonds (ecco needs one); ``states``: can every component's state
    be saved and restored whole (error needs it; not a Model Exchange component, whose integrator lives in the
    master)?"""
    where = "run.step_control"
    refusals = [
        (bool(rates), "run.component_steps", "components with their own step (multi-rate)"),
        (bool(extrapolation), "run.extrapolation", "extrapolated inputs (the weights assume equal steps)"),
        (bool(events), "[[event]]", "scenario events (they are placed on the fixed grid)"),
        (bool(injections), "[[noise]]", "noise or injected inputs (generated on the fixed grid)"),
        (record_every != 1, "run.record_every", "record_every > 1 (every accepted step is recorded)"),
        (on_discard != "stop", "run.on_discard", "on_discard = \"retry\""),
        (real_time_factor is not None, "run.real_time_factor", "real-time pacing"),
        (correction != "none", "run.correction", "the energy correction (it corrects over a fixed step)"),
    ]
    for refused, key, what in refusals:
        if refused:
            raise StepControlError(f"{where}: not combined with {what} ({key})")
    if control.cap == "stability" and control.cap_record is None:
        raise StepControlError(f"{where}.cap: \"stability\" needs the loop's boundary computed before the run "
                               "(cdpr-cosim run, replay and the step-control study do it: cdpr_cosim.analysis."
                               "step_cap.apply_stability_cap); this run was built without it")
    if control.method == "ecco" and n_bonds == 0:
        raise StepControlError(f"{where}.method: \"ecco\" needs a power bond whose two sides report bond_work "
                               "(cdpr-cosim bonds lists them); this scenario has none")
    if control.method == "error" and not states:
        raise StepControlError(f"{where}.method: \"error\" rolls steps back from saved FMU states; a component "
                               "here cannot save its state (Model Exchange): use \"ecco\"")
