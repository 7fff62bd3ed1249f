"""Run monitors: conditions on the recorded rows that end a run as failed (a scenario's ``[limits]``).

The master checks them in Python on the rows recorded by each chunk of exchange steps, whichever engine ran
the chunk (native or Python), so both engines stop at the same row and stay bit-identical. A violation
truncates the results after the first violating row: that row is the last one kept, and its time is the
failure time.

Each monitor reads recorded columns by name (``plant.alpha``, ``controller.singular``, ...): Real columns from
``Recorder.real``, Boolean columns from ``Recorder.boolean``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


class MonitorStop(Exception):
    """A monitor found a violation at recorded row ``row``; ``reason`` says which limit and what value."""

    def __init__(self, reason: str, row: int, key: str) -> None:
        super().__init__(reason)
        self.reason = reason
        self.row = row
        self.key = key


@dataclass
class Monitor:
    """One limit on recorded columns.

    ``kind`` is ``"abs_max"`` (every column's |value| <= ``bound``; ``scale`` converts to the unit of the
    message, e.g. rad -> deg), ``"box"`` (column j within the open interval (0, ``bound[j]``)) or ``"flag"``
    (a Boolean column that must stay false). ``key`` is the scenario key that asked for it.
    """

    key: str
    kind: str
    columns: tuple[str, ...]
    bound: float | tuple[float, ...] = 0.0
    unit: str = ""
    scale: float = 1.0
    _index: list[int] = field(default_factory=list, repr=False)
    _boolean: bool = field(default=False, repr=False)

    def bind(self, real_columns: list[str], boolean_columns: list[str]) -> None:
        """Resolve the columns in the recorder's layout; ValueError naming a missing column."""
        self._boolean = self.kind == "flag"
        names = boolean_columns if self._boolean else real_columns
        missing = [c for c in self.columns if c not in names]
        if missing:
            raise ValueError(f"{self.key}: the monitored variable {missing[0]} is not recorded (no such "
                             f"{'Boolean' if self._boolean else 'Real'} output)")
        self._index = [names.index(c) for c in self.columns]

    def first_violation(self, real: np.ndarray, boolean: np.ndarray) -> tuple[int, str] | None:
        """(row index within the given rows, message) of the first violating row, or None."""
        block = (boolean if self._boolean else real)[:, self._index]
        if self.kind == "flag":
            bad = block != 0
        elif self.kind == "abs_max":
            bad = ~(np.abs(block) <= self.bound)  # NaN counts as a violation
        else:
            size = np.asarray(self.bound)
            bad = ~((block > 0.0) & (block < size))
        rows = np.flatnonzero(bad.any(axis=1))
        if not len(rows):
            return None
        row = int(rows[0])
        j = int(np.flatnonzero(bad[row])[0])
        name, value = self.columns[j], block[row, j]
        if self.kind == "flag":
            return row, f"{self.key}: {name} became true"
        if self.kind == "abs_max":
            return row, (f"{self.key}: |{name}| = {abs(value) * self.scale:.6g} {self.unit} exceeds "
                         f"{self.bound * self.scale:g} {self.unit}")
        return row, f"{self.key}: {name} = {value:.6g} m is outside the room (0..{self.bound[j]:g} m)"


def scenario_monitors(tilt_max_deg: float | None, room: tuple[float, float, float] | None, stop_on_singular: bool,
                      stop_on_saturation: bool) -> list[Monitor]:
    """The monitors of a scenario's [limits]: tilt bound [deg], room size [m] (None: off), controller flags."""
    monitors = []
    if tilt_max_deg is not None:
        monitors.append(Monitor("limits.tilt_max_deg", "abs_max", ("plant.alpha", "plant.beta"),
                                math.radians(tilt_max_deg), "deg", 180.0 / math.pi))
    if room is not None:
        monitors.append(Monitor("limits.room", "box", ("plant.x", "plant.y", "plant.z"), tuple(map(float, room))))
    if stop_on_singular:
        monitors.append(Monitor("limits.stop_on_singular", "flag", ("controller.singular",)))
    if stop_on_saturation:
        monitors.append(Monitor("limits.stop_on_saturation", "flag", ("controller.saturated",)))
    return monitors


def check_rows(monitors: list[Monitor], real: np.ndarray, boolean: np.ndarray, lo: int, hi: int) -> None:
    """Raise :class:`MonitorStop` for the earliest violation among recorded rows lo .. hi - 1 (any monitor)."""
    if not monitors or hi <= lo:
        return
    first: tuple[int, str, str] | None = None
    for monitor in monitors:
        found = monitor.first_violation(real[lo:hi], boolean[lo:hi])
        if found is not None and (first is None or found[0] < first[0]):
            first = (found[0], found[1], monitor.key)
    if first is not None:
        raise MonitorStop(first[1], lo + first[0], first[2])
