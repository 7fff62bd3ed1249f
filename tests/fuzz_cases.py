"""Scenario-key fuzzing shared by tests/test_reliability_fuzz.py and tests/reliability_table.py.

Every leaf key of three base scenarios (the paper's quintic move with noise, shaping and every limit; a via
path; a circle), every model parameter of ``[geometry.parameters]`` and ``[controller.model]`` included, is
set in turn to each value of :data:`NASTY`: integers near 2**31, 2**63 and 2**64 (and one beyond any float),
huge, tiny and subnormal floats, NaN, infinities, booleans, strings, nested tables and lists.
:func:`classify` says what :func:`cdpr_cosim.scenario.parse.parse_scenario` did with it: refused cleanly (a
one-line ScenarioError naming the file and the key), accepted within the documented bounds, or neither
(a crash or a silent acceptance of an out-of-range value). :func:`run_in_child` runs an accepted one through
the command line in a forked child, so that a signal (SIGSEGV, SIGFPE, SIGABRT) is seen, not suffered.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import sys
import tempfile
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from cdpr_cosim.model.geometry import FMU_PARAMETER_NAMES

FILE = "gen.toml"
BIG = 10**400  # beyond any float: only JSON (an edited run.json) can give it
NASTY: tuple[Any, ...] = (
    2**31 - 1, 2**31, -(2**31) - 1, 2**63 - 1, 2**63, -(2**63) - 1, 2**64 - 1, 2**64, 2**64 + 1, BIG, -BIG,
    1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324, 1e-300, 2.2250738585072014e-308,
    math.nan, math.inf, -math.inf, True, False, "x", "", "1e3", {"a": {"b": 1}}, [1, [2, [3]]], [], 0, -1, 0.0,
)
SECTIONS = ("run", "limits", "geometry", "plant", "trajectory", "controller", "fmus", "noise", "connection")


def bases() -> dict[str, dict]:
    """The base scenarios (short runs: 0.02 s), every optional key present."""
    quintic = {
        "run": {"name": "fuzz", "description": "d", "stop_time": 0.02, "step": 0.001, "algorithm": "gauss-seidel",
                "record_every": 2, "seed": 7, "engine": "auto", "on_discard": "stop", "min_step": 0.0005},
        "limits": {"tilt_max_deg": 45.0, "room": True, "stop_on_singular": False, "stop_on_saturation": False},
        "geometry": {"preset": "crossed", "parameters": {"mass": 30.0}},
        "plant": {"start": [1.0, 1.0, 1.0, 0.0], "integrator_step": 0.001, "rtol": 1e-8, "atol": 1e-10},
        "trajectory": {"end": [2.0, 2.0, 1.5, 0.0], "t_start": 0.0, "duration": 10.0, "shaper_frequency": [0.5],
                       "shaper_damping": [0.1], "shaper_type": "zv"},
        "controller": {"poles": {k: [-10.0, -10.0] for k in ("x", "y", "z", "gamma")}, "tension_min": 1.0,
                       "tension_max": 500.0, "max_condition_number": 1e6, "model": {"mass": 30.0}, "law": "paper",
                       "design": "continuous"},
        "noise": [{"inputs": "plant.tension", "power": 1e-3, "sample_time": 0.002, "seed": 3}],
        "connection": [{"from": "plant.x", "to": "controller.x"}],
    }
    via = copy.deepcopy(quintic)
    via["trajectory"] = {"end": [2.0, 2.0, 1.5, 0.0], "duration": 10.0, "path": "via",
                         "via": [[1.5, 1.5, 1.2, 0.0, 5.0]]}
    circle = copy.deepcopy(quintic)
    circle["trajectory"] = {"duration": 10.0, "path": "circle", "circle_center": [2.0, 2.0, 1.0],
                            "circle_axis": [0.0, 0.0, 1.0], "circle_turns": 1.0}
    return {"quintic": quintic, "via": via, "circle": circle}


def leaves(data: Any, path: tuple = ()) -> Iterator[tuple]:
    """The path of every key and list element of ``data`` (lists themselves too), depth first."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield path + (k,)
            yield from leaves(v, path + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield path + (i,)
            yield from leaves(v, path + (i,))


def key_paths() -> list[tuple[str, tuple]]:
    """(base name, path) of every key to fuzz: each leaf of each base, and each model parameter (of the
    geometry and the controller's model) in the quintic base."""
    out = []
    for name, base in bases().items():
        out += [(name, p) for p in leaves(base)]
    out += [("quintic", (section, table, key)) for section, table in (("geometry", "parameters"),
                                                                       ("controller", "model"))
            for key in FMU_PARAMETER_NAMES]
    return out


def mutate(base: str, path: tuple, value: Any) -> dict:
    """A copy of base scenario ``base`` with the key at ``path`` set to ``value``."""
    data = copy.deepcopy(bases()[base])
    node = data
    for p in path[:-1]:
        node = node[p]
    if isinstance(node, list) and path[-1] >= len(node):
        node.append(value)
    else:
        node[path[-1]] = value
    return data


def key_name(path: tuple) -> str:
    """The key as a message names it: ``noise[0].seed``, ``trajectory.via[0][4]``."""
    text = ""
    for p in path:
        text += f"[{p}]" if isinstance(p, int) else (f".{p}" if text else p)
    return text


#: keys whose value is checked together with another's, so that a refusal may name either
RELATED = {"run.stop_time": ("run.step", "run.record_every"), "run.step": ("run.record_every",),  # the row bound
           "controller.tension_max": ("controller.tension_min",), "trajectory.duration": ("trajectory.via",),
           "plant.start": ("trajectory.end", "trajectory.circle_center"),
           "trajectory.shaper_frequency": ("trajectory.shaper_damping", "trajectory.shaper_type"),
           # the circle is its center, axis and turns together: its checks (radius, points in the room) name the center
           "trajectory.circle_axis": ("trajectory.circle_center",),
           "trajectory.circle_turns": ("trajectory.circle_center",)}


def names_key(message: str, path: tuple) -> bool:
    """Does a refusal name the file and the key at ``path`` (or the list or table it belongs to, or a key it is
    checked together with: :data:`RELATED`)?"""
    if not message.startswith(f"{FILE}: ") or "\n" in message:
        return False
    candidates = {key_name(path[:n]) for n in range(min(2, len(path)), len(path) + 1)}
    candidates |= {r for c in list(candidates) for r in RELATED.get(c, ())}
    return any(message.startswith(f"{FILE}: {c}") for c in candidates)


def out_of_bounds(sc: Any) -> str | None:
    """What an accepted scenario holds out of the documented bounds (None: nothing): every number finite and
    within them, every integer a signed 64-bit one, record_every within MAX_STEPS."""
    from cdpr_cosim.cosim.algorithm import MAX_STEPS
    from cdpr_cosim.scenario import bounds as s
    from cdpr_cosim.scenario.parse import scenario_to_dict

    def walk(value: Any, where: str) -> Iterator[str]:
        if isinstance(value, bool) or value is None or isinstance(value, str):
            return
        if isinstance(value, int) and not -(2**63) <= value < 2**63:
            yield f"{where} = {value} is not a 64-bit integer"
        elif isinstance(value, float) and not math.isfinite(value):
            yield f"{where} = {value} is not finite"
        elif isinstance(value, dict):
            for k, v in value.items():
                yield from walk(v, f"{where}.{k}")
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                yield from walk(v, f"{where}[{i}]")

    problems = list(walk(scenario_to_dict(sc), "scenario"))
    checks = [
        (1 <= sc.record_every <= MAX_STEPS, "record_every"), (0 <= sc.seed <= s.MAX_SEED, "seed"),
        (s.MIN_TIME <= sc.step <= s.MAX_TIME and 0 < sc.stop_time <= s.MAX_TIME, "step / stop_time"),
        (s.MIN_TIME <= sc.integrator_step <= s.MAX_TIME, "integrator_step"),
        (sc.min_step is None or s.MIN_TIME <= sc.min_step <= sc.step, "min_step"),
        (all(-s.MAX_POLE <= p < 0 for pair in sc.poles.values() for p in pair), "poles"),
        (0 <= sc.tension_min < sc.tension_max <= s.MAX_TENSION, "tensions"),
        (1 <= sc.max_condition_number <= s.MAX_CONDITION, "max_condition_number"),
        (all(abs(v) <= s.MAX_LENGTH for v in (*sc.start[:3], *sc.end[:3])), "start / end"),
        (abs(sc.start[3]) <= s.MAX_ANGLE and abs(sc.end[3]) <= s.MAX_ANGLE, "gamma"),
        (all(e.power <= s.MAX_NOISE_POWER and 0 <= (e.seed or 0) <= s.MAX_SEED for e in sc.noise), "noise"),
        (all(f == 0 or s.FREQUENCY_RANGE[0] <= f <= s.FREQUENCY_RANGE[1] for f in sc.shaper_frequency), "shaper"),
        (0 <= sc.t_start <= s.MAX_TIME and s.MIN_TIME <= sc.duration <= s.MAX_TIME, "t_start / duration"),
    ]
    for params in (sc.geometry_parameters, sc.controller_model):
        checks += [(s.parameter_bounds(k)[0] <= v <= s.parameter_bounds(k)[1], k) for k, v in params.items()]
    problems += [f"{what} out of bounds" for ok, what in checks if not ok]
    return "; ".join(problems) or None


def classify(base: str, path: tuple, value: Any) -> tuple[str, str]:
    """("refused" | "accepted" | "crashed" | "unclear" | "silent", detail) of one mutation through
    parse_scenario: refused = a one-line ScenarioError naming the file and the key; unclear = a refusal that
    does not; silent = accepted out of bounds."""
    from cdpr_cosim.scenario.parse import parse_scenario
    from cdpr_cosim.scenario.validation import ScenarioError

    data = mutate(base, path, value)
    try:
        sc = parse_scenario(data, FILE)
    except ScenarioError as exc:
        return ("refused" if names_key(str(exc), path) else "unclear"), str(exc)
    except Exception as exc:  # noqa: BLE001 (what the test is about)
        return "crashed", f"{type(exc).__name__}: {exc}"
    problem = out_of_bounds(sc)
    return ("silent", problem) if problem else ("accepted", "")


def run_in_child(argv: list[str], timeout: float = 120.0, cwd: Path | None = None) -> tuple[int, str]:
    """``cdpr_cosim.cli.main(argv)`` in a forked child (in directory ``cwd``, default this one): (exit status,
    or minus the signal that ended it, SIGALRM after ``timeout`` s; its stderr). An exception escaping main is a
    traceback on stderr and status 99."""
    import signal

    from cdpr_cosim.cli import main

    with tempfile.TemporaryFile("w+") as err:
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            code = 99
            try:
                signal.alarm(int(timeout))
                if cwd is not None:
                    os.chdir(cwd)
                sys.stderr = err
                with contextlib.redirect_stdout(io.StringIO()):
                    code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 99
            except BaseException:  # noqa: BLE001
                traceback.print_exc(file=err)
                code = 99
            finally:
                err.flush()
                os._exit(code)
        _, status = os.waitpid(pid, 0)
        err.seek(0)
        text = err.read()
    return (-os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)), text


def prepare_parent() -> None:
    """Build the project's FMUs and the native loop once, here, so that every forked child finds them."""
    from cdpr_cosim.cosim.native import native_available
    from cdpr_cosim.scenario.schema import Scenario
    from cdpr_cosim.system.robot_loop import fmu_files

    fmu_files(Scenario())
    native_available()


def write_toml(data: dict, path: Path) -> Path:
    """``data`` as a TOML file (the few types the bases use; NaN and infinities as TOML's nan / inf)."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, int):
            return str(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return "{" + ", ".join(f'"{k}" = {value(x)}' for k, x in v.items()) + "}"

    lines = [f"{section} = {value(table)}" for section, table in data.items() if not isinstance(table, dict)]
    for section, table in data.items():
        if isinstance(table, dict):
            lines += [f"[{section}]"] + [f'"{k}" = {value(v)}' for k, v in table.items()]
    path.write_text("\n".join(lines) + "\n")
    return path
