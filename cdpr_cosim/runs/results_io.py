"""The results table of a run in three file formats, and reading a run directory back.

``results.csv`` (default; :func:`cdpr_cosim.cosim.recorder.write_csv`): a ``time`` column then one column per
recorded variable, named ``<instance>.<variable>``, every value ``repr``-exact.

``results.mat`` (MATLAB 5 format through :func:`scipy.io.savemat`, zlib-compressed): one column vector (n x 1
double) per column, under a valid MATLAB name (:func:`matlab_name`: every run of characters other than
letters, digits and ``_`` becomes ``_``, a trailing ``_`` is dropped, a name not starting with a letter gets
the prefix ``v_``, at most 63 characters, a clash gets ``_2``, ``_3`` ...). So ``plant.x`` -> ``plant_x``,
``plant.tension[1]`` -> ``plant_tension_1``, ``noise.plant.tension[1]`` -> ``noise_plant_tension_1``,
``time`` -> ``time``. Three cell arrays give the mapping: ``column_names`` (the original names, in the order of
results.csv, ``time`` first), ``variable_names`` (the MATLAB variable of each) and ``column_units`` (the unit
of each, as the FMU declares it: ``m``, ``rad``, ``N`` ..., "" for none). In MATLAB::

    S = load('results.mat'); plot(S.time, S.plant_x)

``results.parquet`` (Apache Parquet through pyarrow, the optional extra ``cdpr-cosim[parquet]``): one float64
column per column under its original name, ``time`` first, each field's unit in its metadata (key ``unit``);
``pandas.read_parquet('results.parquet')``, ``pyarrow.parquet.read_schema(path).field('plant.x').metadata``.
``run.json`` has the same units map (``units``) for every format, results.csv's included.

A results.mat is read within bounds: only the variables its ``variable_names`` lists, each a column of at most
:data:`~cdpr_cosim.cosim.algorithm.MAX_ROWS` rows, at most :data:`MAX_RESULT_VALUES` values in all, checked
from the file's headers before anything is loaded.

All three hold the same float64 numbers bit for bit (the CSV's ``repr`` round-trips exactly; the binary
formats store the doubles themselves). Every writer writes under a temporary name and renames.

:func:`read_run` reads a run directory (``run.json`` + its results file in any of the formats), checks that the
results file is the one run.json describes (row count and sha256), and returns the table with the run's status.
Every problem raises :class:`ResultsFormatError` (a ``ValueError``) with a one-line message naming the file.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.algorithm import MAX_ROWS
from cdpr_cosim.cosim.recorder import Results, RunInfo, read_csv, write_csv
from cdpr_cosim.errors import UserError
from cdpr_cosim.runs.mat_index import MatFormatError, mat_index, mat_subset
from cdpr_cosim.scenario.validation import ScenarioError, read_text_file, shown

#: format name -> file name in a run directory
#: bounds of a results table read from a file: columns, and values in all (about what a run of MAX_ROWS rows
#: of an 8-cable robot's loop writes)
MAX_RESULT_COLUMNS = 10_000
MAX_RESULT_VALUES = 150_000_000
RESULTS_FILES: dict[str, str] = {"csv": "results.csv", "mat": "results.mat", "parquet": "results.parquet"}
FORMATS: tuple[str, ...] = tuple(RESULTS_FILES)
#: the longest variable name MATLAB accepts (namelengthmax)
MATLAB_NAME_MAX = 63
#: the MAT file's own variables besides the columns
MAT_INDEX_VARIABLES = ("column_names", "variable_names")


class ResultsFormatError(UserError, ValueError):
    """A results file or run directory that cannot be read or written as asked (one-line message)."""


# ------------------------------------------------------------------------------------------------- formats

def check_format(fmt: str) -> None:
    """Raise :class:`ResultsFormatError` unless ``fmt`` is a known format whose library is installed."""
    if fmt not in RESULTS_FILES:
        raise ResultsFormatError(f"unknown results format '{fmt}' (valid: {', '.join(FORMATS)})")
    if fmt == "parquet":
        try:
            import pyarrow  # noqa: F401
            import pyarrow.parquet  # noqa: F401
        except ImportError:
            raise ResultsFormatError("the parquet format needs pyarrow: pip install 'cdpr-cosim[parquet]' "
                                     "(or pip install pyarrow)") from None


def format_of(path: Path) -> str:
    """The format of a results file, from its suffix (``.csv``, ``.mat``, ``.parquet``)."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in RESULTS_FILES:
        raise ResultsFormatError(f"{path}: unknown results file type '.{suffix}' (valid: "
                                 f"{', '.join('.' + f for f in FORMATS)})")
    return suffix


def matlab_name(column: str, taken: set[str] | None = None) -> str:
    """A valid MATLAB variable name for the column ``column`` (rules in the module docstring), not in ``taken``
    (which it is added to)."""
    name = re.sub(r"[^A-Za-z0-9_]+", "_", column).rstrip("_") or "v"
    if not name[0].isalpha():
        name = "v_" + name
    name = name[:MATLAB_NAME_MAX]
    if taken is not None:
        base, k = name, 2
        while name in taken:
            suffix = f"_{k}"
            name = base[: MATLAB_NAME_MAX - len(suffix)] + suffix
            k += 1
        taken.add(name)
    return name


def matlab_names(columns: list[str]) -> list[str]:
    """The MATLAB variable names of ``time`` and ``columns``, in that order (see :func:`matlab_name`)."""
    taken = set(MAT_INDEX_VARIABLES)
    return [matlab_name(c, taken) for c in ["time", *columns]]


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def _replace(tmp: Path, path: Path) -> None:
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _units(results: Results, names: list[str]) -> list[str]:
    """The unit of each of ``names`` (``time`` first) as the run recorded it (``results.info.units``; "" for
    none or unknown)."""
    units = results.info.units
    return ["s" if name == "time" else units.get(name, "") for name in names]


def write_mat(results: Results, path: Path) -> None:
    """results.mat: one (n, 1) double per column under :func:`matlab_names`, plus ``column_names``,
    ``variable_names`` and ``column_units`` (cell arrays of strings, one per column, ``time`` first; a unit
    as the FMU declares it, "" for none), written atomically."""
    from scipy.io import savemat

    path = Path(path)
    names = ["time", *results.columns]
    variables = matlab_names(results.columns)
    table = results.data if results.columns else np.empty((len(results.time), 0))
    content: dict[str, object] = {"time": np.ascontiguousarray(results.time, dtype=float)}
    for j, var in enumerate(variables[1:]):
        content[var] = np.ascontiguousarray(table[:, j], dtype=float)
    content["column_names"] = np.array(names, dtype=object)
    content["variable_names"] = np.array(variables, dtype=object)
    content["column_units"] = np.array(_units(results, names), dtype=object)
    tmp = _tmp(path)
    try:
        savemat(tmp, content, do_compression=True, oned_as="column")
        _replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _strings(cell: np.ndarray) -> list[str]:
    """A cell array of strings as loadmat returns it, as a list of str."""
    out = []
    for item in np.asarray(cell, dtype=object).ravel():
        item = np.asarray(item)
        out.append(str(item.ravel()[0]) if item.size else "")
    return out


def read_mat(path: Path) -> Results:
    """Read a results.mat written by :func:`write_mat` (columns in the order of ``column_names``)."""
    from scipy.io import loadmat

    try:
        found = {v.name: v for v in mat_index(path)}  # headers only: nothing is decompressed or allocated yet
    except MatFormatError as exc:
        raise ResultsFormatError(f"{path}: not a results.mat of cdpr-cosim ({exc})") from None
    index = [found[n] for n in ("column_names", "variable_names", "column_units") if n in found]
    for var in index:
        if math.prod(var.shape) > MAX_RESULT_COLUMNS + 1:
            raise ResultsFormatError(f"{path}: {var.name} has {math.prod(var.shape)} entries; a results table "
                                     f"has at most {MAX_RESULT_COLUMNS} columns")
    mat = loadmat(mat_subset(path, index))
    try:
        names, variables = _strings(mat["column_names"]), _strings(mat["variable_names"])
    except KeyError as exc:
        raise ResultsFormatError(f"{path}: not a results.mat of cdpr-cosim (no {exc} variable)") from None
    if len(names) != len(variables) or not names or names[0] != "time":
        raise ResultsFormatError(f"{path}: column_names and variable_names do not describe a results table")
    for var in variables:
        if var not in found:
            raise ResultsFormatError(f"{path}: variable '{var}' (of variable_names) is missing")
        shape = found[var].shape
        if len(shape) != 2 or min(shape) > 1 or math.prod(shape) > MAX_ROWS:
            raise ResultsFormatError(f"{path}: variable '{var}' is {'x'.join(map(str, shape))}, not a column of "
                                     f"at most {MAX_ROWS} rows")
    if sum(math.prod(found[v].shape) for v in variables) > MAX_RESULT_VALUES:
        raise ResultsFormatError(f"{path}: the table holds more than {MAX_RESULT_VALUES} values")
    mat.update(loadmat(mat_subset(path, [found[v] for v in dict.fromkeys(variables)])))  # the table alone
    columns = [np.asarray(mat[var], dtype=float).ravel() for var in variables]
    n = len(columns[0])
    if any(len(c) != n for c in columns):
        raise ResultsFormatError(f"{path}: the columns have different lengths")
    data = np.column_stack(columns[1:]) if len(columns) > 1 else np.empty((n, 0))
    units = _strings(mat["column_units"]) if "column_units" in mat else []
    info = RunInfo(units=dict(zip(names, units, strict=True))) if len(units) == len(names) else None
    return Results(columns[0], names[1:], data, info=info)


def write_parquet(results: Results, path: Path) -> None:
    """results.parquet: one float64 column per column under its original name, ``time`` first, each field's
    metadata ``unit`` its unit (as the FMU declares it, "" for none), atomically."""
    check_format("parquet")
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    table = results.data if results.columns else np.empty((len(results.time), 0))
    arrays = [pa.array(np.asarray(results.time, dtype=float))]
    arrays += [pa.array(np.ascontiguousarray(table[:, j], dtype=float)) for j in range(table.shape[1])]
    names = ["time", *results.columns]
    schema = pa.schema([pa.field(name, pa.float64(), metadata={"unit": unit})
                        for name, unit in zip(names, _units(results, names), strict=True)])
    tmp = _tmp(path)
    try:
        pq.write_table(pa.Table.from_arrays(arrays, schema=schema), tmp)
        _replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_parquet(path: Path) -> Results:
    """Read a results.parquet written by :func:`write_parquet`."""
    check_format("parquet")
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    names = table.column_names
    if not names or names[0] != "time":
        raise ResultsFormatError(f"{path}: not a results table (its first column is not 'time')")
    columns = [np.asarray(table.column(j).to_numpy(zero_copy_only=False), dtype=float) for j in range(len(names))]
    n = len(columns[0])
    data = np.column_stack(columns[1:]) if len(columns) > 1 else np.empty((n, 0))
    units = {f.name: (f.metadata or {}).get(b"unit", b"").decode("utf-8", "replace") for f in table.schema}
    return Results(columns[0], list(names[1:]), data, info=RunInfo(units=units))


def write_results(results: Results, out_dir: Path, fmt: str = "csv") -> Path:
    """Write the table into ``out_dir`` as ``results.<fmt>`` (:data:`RESULTS_FILES`); returns the path."""
    check_format(fmt)
    path = Path(out_dir) / RESULTS_FILES[fmt]
    {"csv": write_csv, "mat": write_mat, "parquet": write_parquet}[fmt](results, path)
    return path


def read_results(path: Path) -> Results:
    """Read a results file of any format (by its suffix). A file that is missing, truncated or not a results
    table raises :class:`ResultsFormatError`. The status lives in run.json (see :func:`read_run`)."""
    path = Path(path)
    fmt = format_of(path)
    reader = {"csv": read_csv, "mat": read_mat, "parquet": read_parquet}[fmt]
    if fmt == "parquet":
        check_format(fmt)
    try:
        results = reader(path)
    except ResultsFormatError:
        raise
    except FileNotFoundError:
        raise ResultsFormatError(f"{path}: no such file") from None
    except Exception as exc:  # noqa: BLE001 (each library fails its own way on a damaged file)
        detail = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise ResultsFormatError(f"{path}: cannot read the results ({detail}): truncated or not a {fmt} "
                                 "results file of cdpr-cosim") from None
    check_time(results.time, path)
    return results


def check_time(time: np.ndarray, path: Path) -> None:
    """A results table's ``time`` column must be finite and strictly increasing (ResultsFormatError naming the
    first row that is not): every reader and plot relies on it."""
    time = np.asarray(time, dtype=float)
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        raise ResultsFormatError(f"{path}: time of row {int(bad[0])} is {float(time[bad[0]])!r}: a results "
                                 "table's time is finite")
    back = np.flatnonzero(np.diff(time) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise ResultsFormatError(f"{path}: time of row {k} ({float(time[k])!r} s) does not follow row {k - 1}'s "
                                 f"({float(time[k - 1])!r} s): a results table's time increases")


# ------------------------------------------------------------------------------------------- run directory

def results_file(record: dict, run_dir: Path) -> Path:
    """The results file a run.json describes: its ``results_file`` entry, else the one results file present
    (results.csv when there is none: the error then names it)."""
    run_dir = Path(run_dir)
    name = record.get("results_file")
    if name:
        return run_dir / Path(str(name)).name
    present = [run_dir / n for n in RESULTS_FILES.values() if (run_dir / n).is_file()]
    return present[0] if present else run_dir / RESULTS_FILES["csv"]


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_record(run_dir: Path) -> dict:
    """run.json of a run directory; :class:`ResultsFormatError` when it is not one."""
    run_dir = Path(run_dir)
    path = run_dir / "run.json"
    if not run_dir.is_dir():
        raise ResultsFormatError(f"{run_dir}: not a run directory of cdpr-cosim (no such directory)")
    if not path.exists():
        raise ResultsFormatError(f"{run_dir}: not a run directory of cdpr-cosim (no run.json)")
    try:
        record = json.loads(read_text_file(path, "run.json"))
    except ScenarioError as exc:  # not a regular UTF-8 file, or too large
        raise ResultsFormatError(str(exc)) from None
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:  # not JSON, nested or numbered beyond reason
        detail = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise ResultsFormatError(f"{path}: not a run.json of cdpr-cosim ({detail})") from None
    if isinstance(record, dict) and "ssp" in record and "scenario" not in record:
        raise ResultsFormatError(f"{path}: the run of an SSP package, which has no scenario (robot, reference, "
                                 "limits) to analyze it with; `cdpr-cosim replay` replays it, and its results.csv "
                                 "is the table")
    if not isinstance(record, dict) or "scenario" not in record or "status" not in record:
        raise ResultsFormatError(f"{path}: not a run.json of cdpr-cosim (no scenario or status)")
    check_record(record, path)
    return record


_NUMBER = (int, float)
#: the type(s) of every entry of run.json that a reader relies on (an entry may be absent; a boolean is no number)
RECORD_TYPES: dict[str, tuple[type, ...]] = {
    "status": (str,), "reason": (str, type(None)), "failure_time": (*_NUMBER, type(None)), "scenario": (dict,),
    "ssp": (dict,), "fmus": (dict,), "seeds": (dict,), "versions": (dict,), "machine": (dict,),
    "stopped_by": (str, type(None)), "retries": (list,), "wall_time_s": (*_NUMBER, type(None)),
    "steps_done": (int, type(None)), "rows": (int,), "command": (list,), "created": (str,), "results_file": (str,),
    "results_sha256": (str,), "summary": (dict,), "log": (list,),
}


def check_record(record: dict, path: Path) -> None:
    """Refuse (ResultsFormatError, one line naming ``path`` and the entry) a run.json entry of the wrong type:
    the readers (replay, analyze, report, animate) can then use every entry present as what it says it is."""
    for key, types in RECORD_TYPES.items():
        if key in record:
            value = record[key]
            if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
                names = " or ".join("null" if t is type(None) else t.__name__ for t in types)
                raise ResultsFormatError(f"{path}: {key}: expected {names}, got {shown(value)}")
    fmus = record.get("fmus", {})
    if not all(isinstance(v, dict) and isinstance(v.get("path", v.get("source", "")), str) for v in fmus.values()):
        raise ResultsFormatError(f"{path}: fmus: expected a table of {{path, sha256}} entries, got {shown(fmus)}")
    scenario = record.get("scenario")
    if scenario is not None and not (isinstance(scenario.get("effective", {}), dict)
                                     and isinstance(scenario.get("file") or "", str)):
        raise ResultsFormatError(f"{path}: scenario: expected file and effective (a table), got {shown(scenario)}")


def read_run(run_dir: Path, verify: bool = True) -> tuple[dict, Results]:
    """(run.json, results) of a run directory, the results carrying the run's ``status``, ``reason`` and
    ``failure_time``. With ``verify``, the results file must have run.json's row count and sha256 (a
    truncated or replaced file is refused)."""
    run_dir = Path(run_dir)
    record = read_record(run_dir)
    path = results_file(record, run_dir)
    if not path.is_file():
        raise ResultsFormatError(f"{run_dir}: not a run directory of cdpr-cosim (no {path.name})")
    if verify and record.get("results_sha256") and file_sha256(path) != record["results_sha256"]:
        raise ResultsFormatError(f"{path}: does not match run.json (sha256 differs): truncated or changed since "
                                 "the run")
    results = read_results(path)
    rows = record.get("rows")
    if verify and isinstance(rows, int) and rows != len(results.time):
        raise ResultsFormatError(f"{path}: {len(results.time)} rows, run.json says {rows}: truncated")
    results.status = str(record.get("status", "completed"))
    results.reason = str(record.get("reason") or "")
    results.failure_time = record.get("failure_time")
    return record, results
