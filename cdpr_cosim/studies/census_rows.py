"""The rows of a noise census on disk: an append-only journal that makes a census resumable, and census.csv.

``census_rows.csv`` (the journal) starts with one line ``# census <JSON>``: the arguments the rows depend on
(each scenario's name and digest, the seeds, the criteria, the SHA-256 of every FMU file), then a CSV header
of :data:`COLUMNS`, then one row per finished run, in the order the runs finish, each flushed when its job
returns. A census started again with the same arguments reads the journal, keeps its rows (a last line cut
short by an interruption is dropped) and runs only the missing seeds; a journal written with other arguments
is refused (:class:`CensusError`), never mixed. ``census.csv`` holds the same rows sorted by scenario and
seed, written atomically at the end: its bytes do not depend on the number of workers, the executor, or on
whether the census was interrupted and resumed. Floats are ``repr``-exact.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any

from cdpr_cosim.cosim.recorder import atomic_write_text
from cdpr_cosim.errors import UserError
from cdpr_cosim.studies.census_runner import CENSUS_NAMES, SUMMARY_KEYS

JOURNAL = "census_rows.csv"
TABLE = "census.csv"
MARK = "# census "
#: the columns of a row, in order
COLUMNS = ("scenario", "seed", "outcome", *(CENSUS_NAMES.get(k, k) for k in SUMMARY_KEYS), "sway_final_window_deg")
TEXT_COLUMNS = ("scenario", "outcome", "status", "reason")


class CensusError(UserError, ValueError):
    """A census that cannot run as asked (bad seeds, a scenario without noise, an output directory holding a
    census with other arguments)."""


def cell(value: Any) -> str:
    """A row's value as written: floats ``repr``-exact."""
    if isinstance(value, float):
        return repr(value)
    return str(value).replace("\r", " ").replace("\n", " ")  # one line per row


def row_line(row: dict, name: str) -> str:
    """One CSV line (with its newline) of a worker's row for the scenario called ``name``."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([cell(name if c == "scenario" else row[c]) for c in COLUMNS])
    return buf.getvalue()


def parse_line(line: str) -> dict:
    """A journal or census.csv line back into a row (numbers as float, seed as int)."""
    values = next(csv.reader([line]))
    if len(values) != len(COLUMNS):
        raise ValueError(f"{len(values)} fields, expected {len(COLUMNS)}")
    row: dict = {}
    for key, value in zip(COLUMNS, values, strict=True):
        row[key] = value if key in TEXT_COLUMNS else int(value) if key == "seed" else float(value)
    return row


class Journal:
    """The append-only journal of a census in ``out_dir`` (see the module docstring).

    ``lines`` holds the finished rows' lines by (scenario name, seed); ``file_name`` is the journal's name in
    ``out_dir`` (another study reusing the journal gives its own)."""

    file_name = JOURNAL

    def __init__(self, out_dir: Path, arguments: dict) -> None:
        self.path = Path(out_dir) / self.file_name
        self.arguments = arguments
        self.lines: dict[tuple[str, int], str] = {}
        head = MARK + json.dumps(arguments, sort_keys=True) + "\n"
        header = ",".join(COLUMNS) + "\n"
        if self.path.is_file():
            self._resume(head, header)
        elif self.path.exists() or self.path.is_symlink():
            raise CensusError(f"{self.path}: not a regular file (a census journal is one); use another --out")
        else:
            atomic_write_text(self.path, head + header)
        self._fh = open(self.path, "a", newline="")

    def _resume(self, head: str, header: str) -> None:
        try:
            text = self.path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CensusError(f"{self.path}: not a census journal (byte {exc.start} is not UTF-8 text); use another "
                              "--out or remove the file") from None
        lines = text.splitlines(keepends=True)
        if not lines or not lines[0].startswith(MARK):
            raise CensusError(f"{self.path}: not a census journal; use another --out or remove the file")
        try:
            theirs = json.loads(lines[0][len(MARK):])
        except json.JSONDecodeError:
            raise CensusError(f"{self.path}: its first line is damaged; use another --out or remove the file") from None
        if theirs != self.arguments:
            differ = sorted(k for k in set(theirs) | set(self.arguments) if theirs.get(k) != self.arguments.get(k))
            raise CensusError(f"{self.path} holds a census with other arguments ({', '.join(differ)} differ); "
                              "use another --out, or the same arguments to resume it")
        if len(lines) < 2 or lines[1] != header:
            raise CensusError(f"{self.path}: its columns are not those of this version's census rows; use another "
                              "--out or remove the file")
        kept = [head, header]
        for line in lines[2:]:
            if not line.endswith("\n"):
                break  # cut short by an interruption: that run is done again
            try:
                row = parse_line(line)
            except ValueError:
                break
            problem = self._foreign(row)
            if problem:
                raise CensusError(f"{self.path}: line {len(kept) + 1}: {problem}: the journal was changed by hand "
                                  "or damaged; use another --out or remove the file")
            self.lines[(row["scenario"], row["seed"])] = line
            kept.append(line)
        if len(kept) - 2 != len(lines) - 2:
            atomic_write_text(self.path, "".join(kept))

    def _foreign(self, row: dict) -> str:
        """Why a journal row is not one this census wrote ("" when it is): an unknown scenario, a seed outside
        the census's range or seen twice, an outcome that is not one, or not the one its metrics give."""
        from cdpr_cosim.studies.census_runner import OUTCOMES, CensusCriteria, outcome

        args = self.arguments
        names = [entry["name"] for entry in args["scenarios"]]
        first, n = args["first"], args["seeds"]
        if row["scenario"] not in names:
            return f"scenario '{row['scenario']}' is not one of this census ({', '.join(names)})"
        if not first <= row["seed"] < first + n:
            return f"seed {row['seed']} is outside the census's seeds {first}..{first + n - 1}"
        if (row["scenario"], row["seed"]) in self.lines:
            return f"seed {row['seed']} of {row['scenario']} is there twice"
        if row["outcome"] not in OUTCOMES:
            return f"outcome '{row['outcome']}' is not one of {', '.join(OUTCOMES)}"
        expected = outcome(row, CensusCriteria(**args["criteria"]))
        if row["outcome"] != expected:
            return f"outcome '{row['outcome']}' is not what its metrics give ('{expected}')"
        return ""

    def done(self, name: str, seed: int) -> bool:
        return (name, seed) in self.lines

    def append(self, rows: list[tuple[str, dict]]) -> None:
        """Add finished rows ((scenario name, row) pairs) and flush them to disk."""
        text = []
        for name, row in rows:
            line = row_line(row, name)
            self.lines[(name, row["seed"])] = line
            text.append(line)
        self._fh.write("".join(text))
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()

    def rows(self, names: list[str]) -> list[dict]:
        """Every finished row, sorted by scenario (in ``names`` order) and seed."""
        order = {n: i for i, n in enumerate(names)}
        keys = sorted(self.lines, key=lambda k: (order.get(k[0], math.inf), k[1]))
        return [parse_line(self.lines[k]) for k in keys]

    def write_table(self, names: list[str], out_dir: Path) -> Path:
        """census.csv: the header and every row, sorted as :meth:`rows`; written atomically."""
        order = {n: i for i, n in enumerate(names)}
        keys = sorted(self.lines, key=lambda k: (order.get(k[0], math.inf), k[1]))
        path = Path(out_dir) / TABLE
        atomic_write_text(path, ",".join(COLUMNS) + "\n" + "".join(self.lines[k] for k in keys))
        return path
