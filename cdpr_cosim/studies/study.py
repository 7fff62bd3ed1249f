"""Study files (TOML) for step-size sensitivity sweeps: the schema, its validation, and :class:`Study`.

Like :mod:`cdpr_cosim.scenario`, every key is checked (type, range, allowed values) and a mistake raises
:class:`StudyError` with a one-line message naming the file and the key, before anything runs.

Sections and keys (units in brackets; defaults in parentheses):

``[study]``: ``name`` (the file's stem); ``description``; ``scenario``: the base scenario file, a path
relative to the study file (required); ``reference`` ("continuous" | "finest"): what the deviation of
every run is measured against, either :func:`cdpr_cosim.model.closed_loop.simulate_continuous` on the same
scenario (control evaluated continuously inside the ODE, DOP853 with ``reference_rtol`` (1e-10) and
``reference_atol`` (1e-12)) or the sweep's finest step of the same coupling order and seed;
``scheduler``: a dask.distributed scheduler address (default: local processes); ``workers`` (one per
core): local worker processes, 0 runs everything in this process; ``keep_runs`` (false): write every run's
results.csv under ``runs/``.
``[steps]``: ``values``: a list of exchange steps [s], each of which must divide the stop time (and every
noise sample time) exactly; or a log-range ``min`` [s] (0.0005), ``max`` [s] (0.2), ``count`` (14): ``count``
log-spaced targets, each rounded to the nearest step that divides the stop time (and the noise sample
times) exactly on a 1 microsecond grid (see :func:`divisor_steps`), duplicates dropped;
``algorithms``: coupling orders to sweep (the scenario's), each optionally with an input extrapolation
(``"jacobi+linear"``: :mod:`~cdpr_cosim.studies.variants`); ``seeds``: noise seeds, a further axis (only
with ``[[noise]]`` whose seeds follow the run's seed).
``[stability]``: a run is *stable* when it completed (no FMU error), every recorded value is finite, the
tilt stayed within ``tilt_limit_deg`` (30), and it *settled* on the end point: over the last
``settle_window`` [s] (1.0) of the run the position stayed within ``settle_tolerance`` [m] (0.001) of the end
point, gamma within ``gamma_tolerance`` [rad] (0.001), and the tension commands within their limits (not
saturated: a diverging loop slams the cables between the limits while the platform's inertia still keeps
it near the point), and after the first second of the run no commanded tension spent more than
``limit_time`` [s] (0.1) at a limit in all (a loop chattering between the limits during the move is no
stable loop, even where it ends near the point; the summary's ``time_at_tension_limit_after_1s_s``);
optionally ``taut`` (false): also require every cable taut over the settle window (the plant's
``tension[i]`` outputs of an elastic-cable robot above 0 N), and ``max_sway_growth``: also require the residual
sway amplitude in the last quarter of the hold to be at most this multiple of the one in its first quarter.
``boundary`` (true): search the largest stable step by bisection; ``boundary_tolerance`` (0): stop when the
bracket's relative width is at most this (0: bisect until the two steps are adjacent on the grid H = T / n).
``along_path_points`` (0: off): also the linearized loop's boundary along the path, the worst over this many
points of the reference path (:mod:`cdpr_cosim.analysis.along_path`, searched up to the sweep's largest step),
beside the hold point's.
``[fit]``: ``min_step``, ``max_step`` [s]: the range of stable steps used to fit the convergence order
(default: the stable steps at most a quarter of the smallest unstable step of the sweep, all stable steps
when none is unstable).
``[plots]``: ``enabled`` (true); ``trajectories``: steps [s] whose runs are overlaid (default: the finest
step and, per coupling order, the two steps that bracket the stability boundary).

Limits that keep a study finite: at most MAX_SWEEP_STEPS steps (listed, or ``count``), MAX_SEEDS seeds,
MAX_SWEEP_RUNS runs in all (steps x coupling orders x seeds), MAX_WORKERS local workers, MAX_TRAJECTORIES
overlaid steps; ``name`` follows the rule of every name that becomes a directory
(:func:`cdpr_cosim.scenario.validation.expect_name`); the tolerances the ranges of the scenario's.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cdpr_cosim.scenario.bounds import ATOL_RANGE, MAX_SEED, RTOL_RANGE
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError, read_toml, shown
from cdpr_cosim.scenario.validation import check_keys as _keys
from cdpr_cosim.scenario.validation import expect_boolean as _bool
from cdpr_cosim.scenario.validation import expect_integer as _integer
from cdpr_cosim.scenario.validation import expect_name as _name
from cdpr_cosim.scenario.validation import expect_number as _number
from cdpr_cosim.scenario.validation import expect_string as _string
from cdpr_cosim.scenario.validation import expect_table as _table
from cdpr_cosim.studies.variants import VARIANTS
from cdpr_cosim.timegrid import whole_ratio

REFERENCES = ("continuous", "finest")
#: Steps of a log-range are chosen on a grid of 1 / QUANTA_PER_SECOND s: an integer number of microseconds.
QUANTA_PER_SECOND = 1_000_000
DEFAULT_MIN_STEP = 0.0005
DEFAULT_MAX_STEP = 0.2
DEFAULT_COUNT = 14
#: bounds that keep a study finite: steps of a sweep (listed or log-spaced), seeds, runs of the whole sweep
#: (every step x coupling order x seed), local worker processes, overlaid trajectories
MAX_SWEEP_STEPS = 1000
MAX_SEEDS = 100
MAX_SWEEP_RUNS = 10_000
MAX_WORKERS = 256
MAX_TRAJECTORIES = 20


class StudyError(ScenarioError):
    """A study file is invalid; the message is one line naming the file and the key."""


@dataclass
class Criteria:
    """What makes a run stable (see the module docstring); lengths in m, angles in rad unless ``_deg``."""

    settle_tolerance: float = 1e-3
    gamma_tolerance: float = 1e-3
    settle_window: float = 1.0
    tilt_limit_deg: float = 30.0
    max_sway_growth: float | None = None
    limit_time: float = 0.1
    #: also require every cable taut over the settle window (an elastic cable's tension > 0 N): a loop past its
    #: boundary chatters its cables between slack and high tension while the platform still ends near the point
    taut: bool = False


@dataclass
class Study:
    """A validated study. ``steps`` are sorted ascending; ``steps_note`` says how they were chosen."""

    name: str
    scenario: Scenario
    scenario_path: Path
    steps: list[float]
    steps_note: str
    algorithms: list[str]
    seeds: list[int | None] = field(default_factory=lambda: [None])
    description: str = ""
    reference: str = "continuous"
    reference_rtol: float = 1e-10
    reference_atol: float = 1e-12
    scheduler: str | None = None
    workers: int | None = None
    keep_runs: bool = False
    criteria: Criteria = field(default_factory=Criteria)
    boundary: bool = True
    boundary_tolerance: float = 0.0
    along_path_points: int = 0
    fit_min_step: float | None = None
    fit_max_step: float | None = None
    plots: bool = True
    trajectory_steps: list[float] | None = None
    source: Path | None = None

    @property
    def stop_time(self) -> float:
        return self.scenario.stop_time

    def default_workers(self) -> int:
        return self.workers if self.workers is not None else (os.cpu_count() or 1)


# ------------------------------------------------------------------------------------------- step grids

def _quanta(value: float, what: str, where: str) -> int:
    q = round(value * QUANTA_PER_SECOND)
    if q < 1 or abs(value * QUANTA_PER_SECOND - q) > 1e-6:
        raise StudyError(f"{where}: {what} {value:g} s is not a whole number of microseconds; give steps.values")
    return q


def _divisors(n: int) -> list[int]:
    small, large = [], []
    d = 1
    while d * d <= n:
        if n % d == 0:
            small.append(d)
            if d * d != n:
                large.append(n // d)
        d += 1
    return small + large[::-1]


def divisor_steps(stop_time: float, sample_times: list[float], where: str = "<study>") -> list[float]:
    """Every step [s] on the 1 us grid that divides ``stop_time`` and each noise sample time, ascending."""
    g = _quanta(stop_time, "the stop time", where)
    for s in sample_times:
        g = math.gcd(g, _quanta(s, "the noise sample time", where))
    return [d / QUANTA_PER_SECOND for d in _divisors(g)]


def log_range_steps(lo: float, hi: float, count: int, stop_time: float, sample_times: list[float],
                    where: str = "<study>") -> list[float]:
    """``count`` log-spaced targets from ``lo`` to ``hi`` [s], each rounded (in log distance) to the nearest
    step of :func:`divisor_steps` within [lo, hi]; duplicates dropped; ascending."""
    candidates = [h for h in divisor_steps(stop_time, sample_times, where) if lo * (1 - 1e-9) <= h <= hi * (1 + 1e-9)]
    if not candidates:
        extra = " and the noise sample time(s)" if sample_times else ""
        raise StudyError(f"{where}: no step in [{lo:g}, {hi:g}] s divides the stop time {stop_time:g} s{extra} "
                         "exactly")
    targets = [lo] if count == 1 else [lo * (hi / lo) ** (k / (count - 1)) for k in range(count)]
    chosen = {min(candidates, key=lambda h, t=t: abs(math.log(h / t))) for t in targets}
    return sorted(chosen)


def _nearest_divisors(stop_time: float, step: float) -> str:
    try:
        divisors = divisor_steps(stop_time, [])
    except StudyError:
        return ""
    below = [h for h in divisors if h < step]
    above = [h for h in divisors if h > step]
    picks = ([f"{below[-1]:g}"] if below else []) + ([f"{above[0]:g}"] if above else [])
    return f" (nearest steps that do: {' or '.join(picks)} s)" if picks else ""


def check_step_divides(stop_time: float, step: float, sample_times: list[float], where: str) -> int:
    """Refuse a step that does not divide the stop time (or a noise sample time); returns T / H."""
    n = whole_ratio(stop_time / step)
    if n is None:
        raise StudyError(f"{where}: the step {step:g} s does not divide the stop time {stop_time:g} s "
                         f"({stop_time / step:.6g} steps){_nearest_divisors(stop_time, step)}")
    for s in sample_times:
        if whole_ratio(s / step) is None:
            raise StudyError(f"{where}: the step {step:g} s does not divide the noise sample time {s:g} s of the "
                             "scenario (noise is never resampled)")
    return n


# ------------------------------------------------------------------------------------------- parsing

SECTIONS = ("study", "steps", "stability", "fit", "plots")


def _list(value: Any, where: str, limit: int = MAX_SWEEP_STEPS) -> list:
    if not isinstance(value, list) or not value:
        raise StudyError(f"{where}: expected a non-empty list, got {shown(value)}")
    if len(value) > limit:
        raise StudyError(f"{where}: {len(value)} entries; at most {limit}")
    return value


def _opt_number(table: dict, key: str, where: str, **kw) -> float | None:
    return _number(table[key], f"{where}.{key}", **kw) if key in table else None


def _dividing_steps(value: Any, key: str, stop_time: float, sample_times: list[float],
                    w: Callable[[str], str], limit: int = MAX_SWEEP_STEPS) -> list[float]:
    """``key``'s non-empty list of at most ``limit`` steps [s], each > 0 and dividing the stop time and every
    noise sample time (:func:`check_step_divides`), in the order given; ``w(key)`` names a key in the messages."""
    steps = []
    for i, v in enumerate(_list(value, w(key), limit)):
        h = _number(v, w(f"{key}[{i}]"), positive=True)
        check_step_divides(stop_time, h, sample_times, w(f"{key}[{i}]"))
        steps.append(h)
    return steps


def parse_study(data: dict, path: str = "<study>", base_dir: Path | None = None,
                scenario: Scenario | None = None) -> Study:
    """Validate a study given as a dict (as read from TOML). ``scenario`` replaces loading ``study.scenario``
    (for studies built in code)."""
    try:
        return _parse(data, path, base_dir, scenario)
    except StudyError:
        raise
    except ScenarioError as exc:  # the shared validators raise the scenario's error type
        raise StudyError(str(exc)) from None


def _parse(data: dict, path: str, base_dir: Path | None, scenario: Scenario | None) -> Study:
    for key in data:
        if key not in SECTIONS:
            raise StudyError(f"{path}: {key}: unknown section (allowed: {', '.join(SECTIONS)})")
    w = lambda key: f"{path}: {key}"  # noqa: E731

    st = _table(data.get("study", {}), w("study"))
    _keys(st, ("name", "description", "scenario", "reference", "reference_rtol", "reference_atol", "scheduler",
               "workers", "keep_runs"), w("study"))
    if scenario is None:
        if "scenario" not in st:
            raise StudyError(f"{w('study.scenario')}: required (the base scenario file, relative to the study file)")
        sc_path = Path(_string(st["scenario"], w("study.scenario")))
        if not sc_path.is_absolute() and base_dir is not None:
            sc_path = base_dir / sc_path
        if not sc_path.is_file():
            raise StudyError(f"{w('study.scenario')}: scenario file {sc_path} does not exist")
        scenario = load_scenario(sc_path)
    else:
        sc_path = scenario.source or Path("<scenario>")
    name = _name(st.get("name", Path(path).stem), w("study.name"))
    reference = _string(st.get("reference", "continuous"), w("study.reference"), REFERENCES)
    rtol = _number(st.get("reference_rtol", 1e-10), w("study.reference_rtol"), positive=True, low=RTOL_RANGE[0],
                   high=RTOL_RANGE[1])
    atol = _number(st.get("reference_atol", 1e-12), w("study.reference_atol"), positive=True, low=ATOL_RANGE[0],
                   high=ATOL_RANGE[1])
    scheduler = _string(st["scheduler"], w("study.scheduler")) if "scheduler" in st else None
    workers = _integer(st["workers"], w("study.workers"), 0, MAX_WORKERS) if "workers" in st else None
    keep_runs = _bool(st.get("keep_runs", False), w("study.keep_runs"))
    if reference == "continuous":
        if scenario.noise:
            raise StudyError(f"{w('study.reference')}: 'continuous' is not available for a scenario with [[noise]] "
                             f"({sc_path}); use reference = \"finest\"")
        if scenario.connections:
            raise StudyError(f"{w('study.reference')}: 'continuous' models the default wiring only, and {sc_path} "
                             "rewires inputs with [[connection]]; use reference = \"finest\"")
        if scenario.instances or (scenario.robot is not None and scenario.robot.elastic):
            raise StudyError(f"{w('study.reference')}: 'continuous' models the paper's rigid plant, trajectory and "
                             f"controller only, and {sc_path} has further instances (elastic cables, winches, "
                             "[[instance]] entries); use reference = \"finest\"")
        if scenario.robot is not None and scenario.robot.ncables != 4:
            raise StudyError(f"{w('study.reference')}: 'continuous' models the paper's 4-cable robot and controller "
                             f"only, and {sc_path} runs {scenario.robot_file.name}; use reference = \"finest\"")

    sample_times = [e.sample_time for e in scenario.noise]
    T = scenario.stop_time
    steps_t = _table(data.get("steps", {}), w("steps"))
    _keys(steps_t, ("values", "min", "max", "count", "algorithms", "seeds"), w("steps"))
    if "values" in steps_t:
        for key in ("min", "max", "count"):
            if key in steps_t:
                raise StudyError(f"{w(f'steps.{key}')}: give either steps.values or the log-range min/max/count")
        steps = _dividing_steps(steps_t["values"], "steps.values", T, sample_times, w)
        if len(set(steps)) != len(steps):
            raise StudyError(f"{w('steps.values')}: a step is listed twice")
        steps.sort()
        note = f"the listed steps, each dividing the stop time {T:g} s"
    else:
        lo = _number(steps_t.get("min", DEFAULT_MIN_STEP), w("steps.min"), positive=True)
        hi = _number(steps_t.get("max", DEFAULT_MAX_STEP), w("steps.max"), positive=True)
        count = _integer(steps_t.get("count", DEFAULT_COUNT), w("steps.count"), 1, MAX_SWEEP_STEPS)
        if not lo <= hi:
            raise StudyError(f"{w('steps.min')}: {lo:g} s must not exceed steps.max = {hi:g} s")
        if hi > T:
            raise StudyError(f"{w('steps.max')}: {hi:g} s exceeds the stop time {T:g} s")
        steps = log_range_steps(lo, hi, count, T, sample_times, w("steps"))
        divides = f"the stop time {T:g} s" + (" and every noise sample time" if sample_times else "")
        note = (f"{count} log-spaced targets from {lo:g} s to {hi:g} s, each rounded to the nearest step that "
                f"divides {divides} exactly (on a 1 us grid); {len(steps)} distinct steps")
    algorithms = [scenario.algorithm]
    if "algorithms" in steps_t:
        raw = _list(steps_t["algorithms"], w("steps.algorithms"))
        algorithms = [_string(a, w(f"steps.algorithms[{i}]"), VARIANTS) for i, a in enumerate(raw)]
        if len(set(algorithms)) != len(algorithms):
            raise StudyError(f"{w('steps.algorithms')}: a coupling order is listed twice")
    seeds: list[int | None] = [None]
    if "seeds" in steps_t:
        raw = _list(steps_t["seeds"], w("steps.seeds"), MAX_SEEDS)
        seeds = [_integer(s, w(f"steps.seeds[{i}]"), 0, MAX_SEED) for i, s in enumerate(raw)]
        if len(set(seeds)) != len(seeds):
            raise StudyError(f"{w('steps.seeds')}: a seed is listed twice")
        if not scenario.noise:
            raise StudyError(f"{w('steps.seeds')}: the scenario {sc_path} has no [[noise]], so seeds change nothing")
        fixed = [i for i, e in enumerate(scenario.noise) if e.seed is not None]
        if len(fixed) == len(scenario.noise):
            raise StudyError(f"{w('steps.seeds')}: every [[noise]] entry of {sc_path} has its own seed "
                             f"(noise[{fixed[0]}].seed), so the run's seed changes nothing")

    runs = len(steps) * len(algorithms) * len(seeds)
    if runs > MAX_SWEEP_RUNS:
        raise StudyError(f"{w('steps')}: {len(steps)} steps x {len(algorithms)} coupling order(s) x {len(seeds)} "
                         f"seed(s) = {runs} runs; at most {MAX_SWEEP_RUNS}")

    stab = _table(data.get("stability", {}), w("stability"))
    _keys(stab, ("settle_tolerance", "gamma_tolerance", "settle_window", "tilt_limit_deg", "max_sway_growth",
                 "limit_time", "taut", "boundary", "boundary_tolerance", "along_path_points"), w("stability"))
    crit = Criteria()
    crit.settle_tolerance = _number(stab.get("settle_tolerance", crit.settle_tolerance),
                                    w("stability.settle_tolerance"), positive=True)
    crit.gamma_tolerance = _number(stab.get("gamma_tolerance", crit.gamma_tolerance), w("stability.gamma_tolerance"),
                                   positive=True)
    crit.settle_window = _number(stab.get("settle_window", crit.settle_window), w("stability.settle_window"),
                                 nonneg=True)
    if crit.settle_window >= T:
        raise StudyError(f"{w('stability.settle_window')}: {crit.settle_window:g} s must be shorter than the stop "
                         f"time {T:g} s")
    crit.tilt_limit_deg = _number(stab.get("tilt_limit_deg", crit.tilt_limit_deg), w("stability.tilt_limit_deg"),
                                  positive=True, high=90.0)
    crit.max_sway_growth = _opt_number(stab, "max_sway_growth", w("stability"), positive=True)
    crit.limit_time = _number(stab.get("limit_time", crit.limit_time), w("stability.limit_time"), nonneg=True)
    crit.taut = _bool(stab.get("taut", False), w("stability.taut"))
    boundary = _bool(stab.get("boundary", True), w("stability.boundary"))
    btol = _number(stab.get("boundary_tolerance", 0.0), w("stability.boundary_tolerance"), nonneg=True)
    along = _integer(stab.get("along_path_points", 0), w("stability.along_path_points"), 0, 1000)
    if along == 1:
        raise StudyError(f"{w('stability.along_path_points')}: 0 (off) or at least 2 points, got 1")
    if btol >= 1:
        raise StudyError(f"{w('stability.boundary_tolerance')}: a relative width, must be < 1, got {btol:g}")

    fit = _table(data.get("fit", {}), w("fit"))
    _keys(fit, ("min_step", "max_step"), w("fit"))
    fmin = _opt_number(fit, "min_step", w("fit"), positive=True)
    fmax = _opt_number(fit, "max_step", w("fit"), positive=True)
    if fmin is not None and fmax is not None and not fmin < fmax:
        raise StudyError(f"{w('fit.min_step')}: {fmin:g} s must be below fit.max_step = {fmax:g} s")

    pl = _table(data.get("plots", {}), w("plots"))
    _keys(pl, ("enabled", "trajectories"), w("plots"))
    plots = _bool(pl.get("enabled", True), w("plots.enabled"))
    traj = None
    if "trajectories" in pl:
        traj = _dividing_steps(pl["trajectories"], "plots.trajectories", T, sample_times, w, MAX_TRAJECTORIES)

    return Study(name=name, scenario=scenario, scenario_path=Path(sc_path), steps=steps, steps_note=note,
                 algorithms=algorithms, seeds=seeds, description=_string(st.get("description", ""),
                                                                          w("study.description")),
                 reference=reference, reference_rtol=rtol, reference_atol=atol, scheduler=scheduler,
                 workers=workers, keep_runs=keep_runs, criteria=crit, boundary=boundary, boundary_tolerance=btol,
                 along_path_points=along, fit_min_step=fmin, fit_max_step=fmax, plots=plots, trajectory_steps=traj)


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (and its base scenario)."""
    path = Path(path)
    study = parse_study(read_toml(path, "study", StudyError), str(path), path.parent)
    study.source = path
    return study
