"""The ``[[event]]`` entries of a scenario (semantics: :mod:`cdpr_cosim.cosim.events`, keys: docs/scenarios.md).

What the file alone can tell is checked here (keys and types, one trigger, at least one action, a time on the
exchange-step grid within the run, a condition that parses, instance names, a cable index within the robot's
cables); what needs the FMUs (a variable exists, a parameter is tunable) when the system is built
(:func:`cdpr_cosim.cosim.events.check_events`). Every message names the entry as ``[[event]] N`` (N from 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from cdpr_cosim.cosim.events import Event, EventError, event_step, parse_condition
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import (
    ScenarioError,
    expect_boolean,
    expect_integer,
    expect_number,
    expect_string,
    expect_table,
    shown,
)

EVENT_KEYS = ("name", "at", "when", "set", "freeze", "duration", "bias", "drift", "break_cable", "stop")
ACTIONS = ("set", "freeze", "bias", "drift", "break_cable", "stop")


def parse_events(sc: Scenario, data: dict, instances: tuple[str, ...], where: Callable[[str], str]) -> None:
    """Fill ``sc.events`` from ``data["event"]`` (after [run] and the robot are known)."""
    entries = data.get("event", [])
    if not isinstance(entries, list):
        raise ScenarioError(f"{where('event')}: expected [[event]] entries")
    ncables = sc.robot.ncables if sc.robot is not None else 4
    n_steps = round(sc.stop_time / sc.step)
    for i, entry in enumerate(entries, start=1):
        label = where(f"[[event]] {i}")
        sc.events.append(_event(i, entry, label, instances, ncables, sc.step, n_steps))


def _endpoint(value: Any, label: str, key: str, instances: tuple[str, ...]) -> str:
    text = expect_string(value, f"{label}: {key}")
    inst, sep, var = text.partition(".")
    if not sep or not var:
        raise ScenarioError(f"{label}: {key}: {shown(text)} is not <instance>.<variable>")
    if inst not in instances:
        raise ScenarioError(f"{label}: {key}: {shown(text)}: no instance '{inst}' (instances: {', '.join(instances)})")
    return text


def _values(value: Any, label: str, key: str, instances: tuple[str, ...]) -> tuple[tuple[str, float], ...]:
    table = expect_table(value, f"{label}: {key}")
    if not table:
        raise ScenarioError(f"{label}: {key}: an empty table")
    return tuple((_endpoint(k, label, key, instances), expect_number(v, f"{label}: {key}.{k}"))
                 for k, v in table.items())


def _event(i: int, entry: Any, label: str, instances: tuple[str, ...], ncables: int, step: float,
           n_steps: int) -> Event:
    entry = expect_table(entry, label)
    unknown = [k for k in entry if k not in EVENT_KEYS]
    if unknown:
        raise ScenarioError(f"{label}: unknown key {shown(unknown[0])} (allowed: {', '.join(EVENT_KEYS)})")
    if ("at" in entry) == ("when" in entry):
        raise ScenarioError(f"{label}: give exactly one trigger, at = <time> or when = \"<inst>.<var> OP <value>\"")
    if not any(k in entry for k in ACTIONS):
        raise ScenarioError(f"{label}: no action (give one or more of {', '.join(ACTIONS)})")
    name = expect_string(entry.get("name", f"event{i}"), f"{label}: name")
    at = when = None
    if "at" in entry:
        at = expect_number(entry["at"], f"{label}: at")
    else:
        try:
            when = parse_condition(expect_string(entry["when"], f"{label}: when"))
        except ValueError as exc:
            raise ScenarioError(f"{label}: when: {exc}") from None
        if when.instance not in instances:
            raise ScenarioError(f"{label}: when: no instance '{when.instance}' (instances: {', '.join(instances)})")
    freeze: tuple[str, ...] = ()
    if "freeze" in entry:
        value = entry["freeze"]
        items = [value] if isinstance(value, str) else value
        if not isinstance(items, list) or not items:
            raise ScenarioError(f"{label}: freeze: expected an output <instance>.<variable> or a list of them")
        freeze = tuple(_endpoint(v, label, "freeze", instances) for v in items)
    duration = None
    if "duration" in entry:
        if not freeze:
            raise ScenarioError(f"{label}: duration: only with freeze (how long the output is held)")
        duration = expect_number(entry["duration"], f"{label}: duration", positive=True)
    break_cable = None
    if "break_cable" in entry:
        value = entry["break_cable"]
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= ncables:
            raise ScenarioError(f"{label}: break_cable: {shown(value)} is not a cable of the robot: cables are "
                                f"numbered 1..{ncables} like its [[cable]] entries")
        break_cable = expect_integer(value, f"{label}: break_cable", 1, ncables)
    stop = expect_boolean(entry.get("stop", False), f"{label}: stop")
    if "stop" in entry and not stop and not any(k in entry for k in ACTIONS if k != "stop"):
        raise ScenarioError(f"{label}: stop = false and no other action: the event would do nothing")
    event = Event(i, name, at, when,
                  _values(entry["set"], label, "set", instances) if "set" in entry else (), freeze, duration,
                  _values(entry["bias"], label, "bias", instances) if "bias" in entry else (),
                  _values(entry["drift"], label, "drift", instances) if "drift" in entry else (), break_cable, stop)
    try:
        event_step(event, step, n_steps)
    except EventError as exc:
        raise ScenarioError(f"{label}: {str(exc).split(': ', 1)[1]}") from None
    if duration is not None:
        d = duration / step
        if not math.isfinite(d) or round(d) < 1 or abs(d - round(d)) > 1e-9 * max(1.0, d):
            raise ScenarioError(f"{label}: duration: {duration!r} s is not a whole number of exchange steps of "
                                f"{step!r} s")
    return event
