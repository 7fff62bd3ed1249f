"""A run's results in another format, optionally with its angles in degrees: ``cdpr-cosim convert``.

The run directory is read and checked as every reader does (:func:`~cdpr_cosim.runs.results_io.read_run`); the
table is written to ``out`` in the format its suffix names (``.csv``, ``.mat``, ``.parquet``), with the units of
run.json's ``units`` map: in the ``.mat`` file's ``column_units``, the ``.parquet`` fields' metadata, or, for a
``.csv`` (which has no place for them), a ``<name>.units.json`` beside it. With ``degrees`` every column in
``rad``, ``rad/s`` or ``rad/s2`` is converted to ``deg``, ``deg/s``, ``deg/s2`` (times 180 / pi) and its unit
says so; nothing else changes. The run directory itself is never touched.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.recorder import Results, RunInfo, atomic_write_text, write_csv
from cdpr_cosim.errors import UserError
from cdpr_cosim.runs.results_io import RESULTS_FILES, check_format, read_run, write_mat, write_parquet

__all__ = ["ANGLE_UNITS", "convert_run", "in_degrees"]

#: radian units -> their degree units
ANGLE_UNITS = {"rad": "deg", "rad/s": "deg/s", "rad/s2": "deg/s2"}


def in_degrees(results: Results, units: dict[str, str]) -> tuple[Results, dict[str, str]]:
    """``results`` with every column of a radian unit (:data:`ANGLE_UNITS`) in degrees, and the new units."""
    data = np.array(results.data, dtype=float, copy=True)
    new_units = dict(units)
    for j, column in enumerate(results.columns):
        unit = units.get(column, "")
        if unit in ANGLE_UNITS:
            data[:, j] *= 180.0 / math.pi
            new_units[column] = ANGLE_UNITS[unit]
    info = RunInfo(units=new_units)
    return Results(results.time, list(results.columns), data, results.status, results.reason, results.failure_time,
                   info), new_units


def convert_run(run_dir: Path, out: Path, degrees: bool = False) -> list[Path]:
    """Write run ``run_dir``'s table to ``out`` (format by suffix; see the module docstring); returns the files
    written. UserError (one line) for a suffix that is no results format or a file that cannot be written."""
    out = Path(out)
    formats = {Path(name).suffix: fmt for fmt, name in RESULTS_FILES.items()}
    fmt = formats.get(out.suffix.lower())
    if fmt is None:
        raise UserError(f"--out {out}: a results file ends in one of {', '.join(formats)}")
    check_format(fmt)
    record, results = read_run(Path(run_dir))
    units = {"time": "s", **(record.get("units") or {}), **results.info.units}
    if degrees and not set(results.columns) & set(units):
        raise UserError(f"{run_dir}: --degrees: its run.json has no units map (a run recorded before units were); "
                        "`cdpr-cosim replay` it to get one")
    if degrees:
        results, units = in_degrees(results, units)
    else:
        results = Results(results.time, list(results.columns), results.data, info=RunInfo(units=units))
    if out.exists() and out.is_dir():
        raise UserError(f"--out {out}: is a directory")
    files = [out]
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        {"csv": write_csv, "mat": write_mat, "parquet": write_parquet}[fmt](results, out)
        if fmt == "csv":
            sidecar = out.with_name(out.stem + ".units.json")
            atomic_write_text(sidecar, json.dumps({"time": "s", **{c: units.get(c, "") for c in results.columns}},
                                                  indent=2) + "\n")
            files.append(sidecar)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot write ({exc.strerror or exc})") from None
    return files
