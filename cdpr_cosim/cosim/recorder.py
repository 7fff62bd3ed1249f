"""Recording: results of a run in memory, and their files (results.csv, run.json) written atomically."""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Results:
    """Recorded signals of one run.

    ``time`` has shape (n,); ``data`` has shape (n, len(columns)), column names ``<instance>.<variable>``
    (``noise.<instance>.<variable>`` for the noise injected into that input). Row k holds the outputs at
    ``time[k]`` and, for every connected input, the value on its connection at ``time[k]`` (the source
    output plus any injected noise): for the plant, the tension it applies from ``time[k]`` to the next
    exchange point. ``status`` is
    ``completed``, ``failed`` or ``interrupted``; ``reason`` and ``failure_time`` say why and when.
    """

    time: np.ndarray
    columns: list[str]
    data: np.ndarray
    status: str = "completed"
    reason: str = ""
    failure_time: float | None = None
    info: dict = field(default_factory=dict)

    def __getitem__(self, column: str) -> np.ndarray:
        try:
            return self.data[:, self._index[column]]
        except KeyError:
            raise KeyError(f"no recorded column '{column}'") from None

    def __post_init__(self) -> None:
        self._index = {c: i for i, c in enumerate(self.columns)}

    def __contains__(self, column: str) -> bool:
        return column in self._index

    def stack(self, columns: list[str]) -> np.ndarray:
        """Several columns as an (n, len(columns)) array."""
        return np.column_stack([self[c] for c in columns])


class Recorder:
    """Preallocated storage for every ``every``-th exchange step of a run of ``n_steps`` steps."""

    def __init__(self, out_columns: list[str], in_columns: list[str], n_steps: int, every: int = 1) -> None:
        if every < 1:
            raise ValueError("record every must be >= 1")
        self.every = every
        self.out_columns = out_columns
        self.in_columns = in_columns
        n_rows = n_steps // every + 1
        self.outputs = np.full((n_rows, len(out_columns)), np.nan)
        self.inputs = np.full((n_rows, len(in_columns)), np.nan)
        self.time = np.full(n_rows, np.nan)
        self.rows = 0  # rows recorded so far

    def results(self, extra: dict[str, np.ndarray] | None = None, status: str = "completed", reason: str = "",
                failure_time: float | None = None) -> Results:
        """The recorded rows (only complete ones) as :class:`Results`; ``extra`` columns are full-length arrays
        over exchange steps, subsampled like the rest."""
        n = self.rows
        columns = self.out_columns + self.in_columns
        data = np.hstack([self.outputs[:n], self.inputs[:n]])
        if extra:
            for name, values in extra.items():
                columns.append(name)
                data = np.hstack([data, values[:: self.every][:n, None]])
        return Results(self.time[:n].copy(), columns, data, status, reason, failure_time)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_csv(results: Results, path: Path) -> None:
    """``time`` then one column per variable, full double precision (``repr``-exact), written atomically."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["time", *results.columns])
    table = np.column_stack([results.time, results.data]) if len(results.time) else np.empty((0, 1))
    for row in table:
        writer.writerow([repr(float(v)) for v in row])
    _atomic_write(Path(path), buf.getvalue())


def write_json(data: dict, path: Path) -> None:
    _atomic_write(Path(path), json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


def read_csv(path: Path) -> Results:
    """Read a results.csv written by :func:`write_csv` (the status lives in run.json, not here)."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [[float(v) for v in row] for row in reader]
    table = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return Results(table[:, 0], header[1:], table[:, 1:])
