"""Recording: results of a run in memory, and their files (results.csv, run.json) written atomically."""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: rows per block of :meth:`_Parts.take` (2048 rows of 33 columns: 0.5 MB)
TAKE_BLOCK = 2048


def finite_rows(table: np.ndarray) -> np.ndarray:
    """(n,) bool of an (n, m) table: is every value of the row finite? (``np.isfinite(table).all(axis=1)``, bit
    for bit, without its slow reduction over short rows: the rows of the non-finite values marked instead)"""
    ok = np.ones(len(table), dtype=bool)
    if table.ndim == 2 and table.shape[1]:
        ok[np.flatnonzero(~np.isfinite(table)) // table.shape[1]] = False
    return ok


class _Parts:
    """The columns of a run's table as the recorder holds them, assembled into one array only on demand.

    ``real`` (n, a) and ``boolean`` (n, b) are the recorded rows; the input columns are derived, each the
    source output ``real[:, gather[i]]`` plus ``noise[:, i]`` (when there is noise); ``extra`` are further
    (n,) columns. Column j of :meth:`table` and :meth:`column` ``(j)`` are the same numbers, bit for bit.
    """

    def __init__(self, real: np.ndarray, boolean: np.ndarray, gather: np.ndarray, noise: np.ndarray | None,
                 extra: list[np.ndarray], holds: dict[int, list[tuple[int, int | None, float]]] | None = None,
                 every: int = 1) -> None:
        self.real, self.boolean, self.gather, self.noise, self.extra = real, boolean, gather, noise, extra
        self.n_real, self.n_bool, self.n_in = real.shape[1], boolean.shape[1], len(gather)
        #: frozen inputs (scenario events): input j's source reads ``value`` over exchange steps [k0, k1)
        self.holds, self.every = holds or {}, every

    def _source(self, j: int) -> np.ndarray:
        source = self.real[:, self.gather[j]]
        if j not in self.holds:
            return source
        source = source.copy()
        k = np.arange(len(source)) * self.every
        for k0, k1, value in self.holds[j]:
            source[(k >= k0) & (k < (k1 if k1 is not None else len(source) * self.every + 1))] = value
        return source

    def column(self, j: int) -> np.ndarray:
        if j < self.n_real:
            return self.real[:, j]
        j -= self.n_real
        if j < self.n_bool:
            return self.boolean[:, j].astype(float)
        j -= self.n_bool
        if j < self.n_in:
            source = self._source(j)
            return source + self.noise[:, j] if self.noise is not None else source.copy()
        return self.extra[j - self.n_in]

    def take(self, js: list[int]) -> np.ndarray:
        """Columns ``js`` as the rows of one (len(js), n) C-contiguous array, row i bit for bit :meth:`column`
        ``(js[i])``: the real columns and the noised inputs (source plus noise) are gathered block of rows by
        block (a column of a wide row-major table costs a cache line per row: one pass for all, not one per
        column; a block small enough to stay in the cache while it is transposed into the rows)."""
        out = np.empty((len(js), len(self.real)))
        first = self.n_real + self.n_bool
        reals = [(i, j) for i, j in enumerate(js) if j < self.n_real]
        noised = [(i, j - first) for i, j in enumerate(js) if self.noise is not None and 0 <= j - first < self.n_in
                  and j - first not in self.holds]
        for i, j in enumerate(js):  # the other kinds (Boolean, an input without noise or held, extra) one by one
            if j >= self.n_real and (i, j - first) not in noised:
                out[i] = self.column(j)
        real_rows, real_cols = [i for i, _ in reals], [j for _, j in reals]
        in_rows = [i for i, _ in noised]
        in_sources, in_noise = [int(self.gather[k]) for _, k in noised], [k for _, k in noised]
        for r0 in range(0, len(self.real), TAKE_BLOCK):
            rows = slice(r0, r0 + TAKE_BLOCK)
            block = self.real[rows]
            if real_rows:
                out[real_rows, rows] = block[:, real_cols].T
            if in_rows:
                out[in_rows, rows] = block[:, in_sources].T + self.noise[rows][:, in_noise].T
        return out

    def table(self) -> np.ndarray:
        n_columns = self.n_real + self.n_bool + self.n_in + len(self.extra)
        return np.column_stack([self.column(j) for j in range(n_columns)]) if n_columns else \
            np.empty((len(self.real), 0))

    def all_finite(self) -> bool:
        return bool(np.isfinite(self.real).all() and (self.noise is None or np.isfinite(self.noise).all())
                    and all(np.isfinite(e).all() for e in self.extra))

    def finite_rows(self) -> np.ndarray:
        """(n,) bool: is every value of the row finite? (an input is finite where its source and noise are)"""
        ok = finite_rows(self.real)
        if self.noise is not None:
            ok &= finite_rows(self.noise)
        for e in self.extra:
            ok &= np.isfinite(e)
        return ok

    def head(self, n: int) -> _Parts:
        """The first ``n`` rows (views, nothing copied; the held inputs of frozen connections kept)."""
        return _Parts(self.real[:n], self.boolean[:n], self.gather, None if self.noise is None else self.noise[:n],
                      [e[:n] for e in self.extra], self.holds, self.every)


@dataclass
class RunInfo:
    """How a run went, beside its table: filled by the master (:class:`~cdpr_cosim.cosim.algorithm.CoSimulation`)
    and the runner (:func:`cdpr_cosim.runs.run.simulate`); a table read back from a file has the defaults."""

    #: the engine that executed the plan: "native" or "python" ("" when nothing ran)
    engine: str = ""
    #: wall-clock time of the stepping loop [s]
    wall_time: float | None = None
    #: CPU time of the stepping loop in the thread that ran it [s] (what it cost, whatever else the machine ran)
    cpu_time: float | None = None
    #: exchange steps done
    steps_done: int | None = None
    #: what ended a failed run: "component" (an FMU call or a non-finite output) or "monitor" ([limits])
    stopped_by: str | None = None
    #: steps redone in substeps (cosim.retry.Retry)
    retries: list = field(default_factory=list)
    #: real-time pacing (cosim.pacing.Pacer.record), None when the run was not paced
    real_time: dict | None = None
    #: the components' log messages, as dicts (instance, status, category, message)
    log: list[dict] = field(default_factory=list)
    #: the FMU archive and its SHA-256 of every component, by instance name
    fmu_files: dict[str, Path] = field(default_factory=dict)
    fmu_sha256: dict[str, str] = field(default_factory=dict)
    #: the output column that feeds each connected input column (``"controller.x_des"`` -> ``"trajectory.x_des"``)
    sources: dict[str, str] = field(default_factory=dict)
    #: the scenario events that fired, in order (cosim.events.EventRunner.fired: index, name, time, step,
    #: trigger, action)
    events: list[dict] = field(default_factory=list)
    #: the unit of every column (``"time"`` included) as the FMUs declare it ("" for none: a count, a flag)
    units: dict[str, str] = field(default_factory=dict)
    #: the power bonds of the wiring and their sides' bond-work columns (cdpr_cosim.analysis.bond_audit.bond_records)
    bonds: list[dict] = field(default_factory=list)
    #: an adaptive run's step control (cosim.adaptive.StepRecord.as_dict); None for a fixed step
    step_control: dict | None = None


class Results:
    """Recorded signals of one run.

    ``time`` has shape (n,); ``data`` has shape (n, len(columns)), column names ``<instance>.<variable>``
    (``noise.<instance>.<variable>`` for the noise injected into that input). Row k holds the outputs at
    ``time[k]`` and, for every connected input, the value on its connection at ``time[k]`` (the source
    output plus any injected noise): for the plant, the tension it applies from ``time[k]`` to the next
    exchange point. ``status`` is
    ``completed``, ``failed`` or ``interrupted``; ``reason`` and ``failure_time`` say why and when.

    A run's results keep the recorded rows as they are and assemble ``data`` (a copy with the derived
    input columns) only when it is first read; ``results[column]`` and :meth:`all_finite` never need it.
    """

    def __init__(self, time: np.ndarray, columns: list[str], data: np.ndarray | None = None,
                 status: str = "completed", reason: str = "", failure_time: float | None = None,
                 info: RunInfo | None = None, *, parts: _Parts | None = None) -> None:
        if (data is None) == (parts is None):
            raise ValueError("Results needs exactly one of data and parts")
        self.time, self.columns = time, columns
        self._data, self._parts = data, parts
        self.status, self.reason, self.failure_time = status, reason, failure_time
        self.info = RunInfo() if info is None else info
        self._index = {c: i for i, c in enumerate(self.columns)}

    @property
    def data(self) -> np.ndarray:
        if self._data is None:
            self._data = self._parts.table()
            self._parts = None
        return self._data

    def __getitem__(self, column: str) -> np.ndarray:
        try:
            j = self._index[column]
        except KeyError:
            raise KeyError(f"no recorded column '{column}'") from None
        return self._data[:, j] if self._data is not None else self._parts.column(j)

    def __contains__(self, column: str) -> bool:
        return column in self._index

    def __repr__(self) -> str:
        return (f"Results({len(self.time)} rows x {len(self.columns)} columns, status={self.status!r}, "
                f"reason={self.reason!r}, failure_time={self.failure_time!r})")

    def stack(self, columns: list[str]) -> np.ndarray:
        """Several columns as an (n, len(columns)) array."""
        return np.column_stack([self[c] for c in columns])

    def gather(self, columns: list[str]) -> np.ndarray:
        """Several columns as the rows of one (len(columns), n) C-contiguous array (row i bit for bit
        ``self[columns[i]]``), read in one pass over the recorded rows rather than one per column."""
        js = []
        for column in columns:
            if column not in self._index:
                raise KeyError(f"no recorded column '{column}'")
            js.append(self._index[column])
        if self._data is not None:
            return np.ascontiguousarray(self._data[:, js].T)
        return self._parts.take(js)

    def recorded_rows(self) -> tuple[np.ndarray, np.ndarray | None, dict[str, tuple[int, int]],
                                     list[np.ndarray]] | None:
        """The rows as the recorder holds them, for a reader that takes its columns in one pass of its own (a
        census row's metrics): (``real`` (n, a), ``noise`` (n, inputs) or None, where each Real output and each
        noised input lives, ``column -> (column of real, column of noise or -1)``: an input is its source plus
        its noise, and the extra columns, (n,) each); None once :attr:`data` is assembled. Boolean columns
        and held inputs (scenario events) are not in the map."""
        parts = self._parts
        if parts is None:
            return None
        where = {c: (j, -1) for j, c in enumerate(self.columns[:parts.n_real])}
        first = parts.n_real + parts.n_bool
        for k, column in enumerate(self.columns[first:first + parts.n_in]):
            if k not in parts.holds:
                where[column] = (int(parts.gather[k]), -1 if parts.noise is None else k)
        return parts.real, parts.noise, where, parts.extra

    def all_finite(self) -> bool:
        """Is every recorded value finite?"""
        if self._data is None:
            return self._parts.all_finite()
        return bool(np.isfinite(self._data).all())

    def finite_rows(self) -> np.ndarray:
        """(n,) bool: is every value of the row finite? (without assembling :attr:`data`)"""
        if self._data is None:
            return self._parts.finite_rows()
        return finite_rows(self._data)

    def head(self, n: int) -> Results:
        """The first ``n`` rows as results of their own (same status, reason, info; nothing assembled)."""
        kwargs = {"parts": self._parts.head(n)} if self._data is None else {"data": self._data[:n]}
        return Results(self.time[:n], list(self.columns), status=self.status, reason=self.reason,
                       failure_time=self.failure_time, info=self.info, **kwargs)


class Recorder:
    """Preallocated storage for the outputs at every ``every``-th exchange point of a run of ``n_steps`` steps.

    ``real`` (rows x Real outputs) and ``boolean`` (rows x Boolean outputs, int32) are filled row by row by the
    executor; the inputs are derived at the end (each is a copy of its source output plus the noise injected
    on its connection), so recording costs one row copy per step.
    """

    def __init__(self, real_columns: list[str], boolean_columns: list[str], n_steps: int, every: int = 1) -> None:
        if every < 1:
            raise ValueError("record every must be >= 1")
        self.every = every
        self.real_columns = real_columns
        self.boolean_columns = boolean_columns
        n_rows = n_steps // every + 1
        self.real = np.full((n_rows, len(real_columns)), np.nan)
        self.boolean = np.zeros((n_rows, max(len(boolean_columns), 1)), dtype=np.int32)
        self.rows = 0  # rows recorded so far

    def results(self, t0: float, step: float, inputs: tuple[list[str], np.ndarray, np.ndarray | None],
                extra: dict[str, np.ndarray] | None = None, status: str = "completed", reason: str = "",
                failure_time: float | None = None, info: RunInfo | None = None,
                holds: dict[int, list[tuple[int, int | None, float]]] | None = None) -> Results:
        """The recorded rows as :class:`Results`.

        ``inputs`` is (column names, indices of their source outputs, values injected over exchange steps or
        None); ``extra`` columns are arrays over exchange steps, subsampled like the rest; ``holds``: input j's
        source held at a value over exchange steps [k0, k1) (a frozen connection, :mod:`.events`).
        """
        n = self.rows
        every = self.every
        names, gather, noise = inputs
        columns = self.real_columns + self.boolean_columns + names
        extras = []
        for name, values in (extra or {}).items():
            columns.append(name)
            extras.append(values[::every][:n])
        parts = _Parts(self.real[:n], self.boolean[:n, : len(self.boolean_columns)], np.asarray(gather, dtype=int),
                       None if noise is None else noise[::every][:n], extras, holds, every)
        time = t0 + np.arange(n) * (every * step) if every == 1 else t0 + (np.arange(n) * every) * step
        return Results(time, columns, status=status, reason=reason, failure_time=failure_time, info=info,
                       parts=parts)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old file or the whole new one, never a part: into
    ``.<name>.tmp<pid>`` beside it (newlines as given), flushed to disk, then renamed over ``path``."""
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
    atomic_write_text(Path(path), buf.getvalue())


def write_json(data: dict, path: Path) -> None:
    atomic_write_text(Path(path), json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


def read_csv(path: Path) -> Results:
    """Read a results.csv written by :func:`write_csv` (the status lives in run.json, not here)."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [[float(v) for v in row] for row in reader]
    table = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return Results(table[:, 0], header[1:], table[:, 1:])
