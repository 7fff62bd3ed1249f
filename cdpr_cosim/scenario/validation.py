"""Checks shared by the user-file schemas: :mod:`cdpr_cosim.scenario` and :mod:`cdpr_cosim.studies.study`.

Each validator takes the raw value (as read from TOML) and ``where``, the prefix of the error message that
names the file and the key (``"study.toml: steps.min"``), and returns the value in its checked type or raises
:class:`ScenarioError` with a one-line message ``"<where>: <what is wrong>"``. The study schema turns these
errors into its own :class:`~cdpr_cosim.studies.study.StudyError` (a subclass).

:class:`ScenarioError` is defined here (so that this module needs nothing from the schemas) and re-exported
by :mod:`cdpr_cosim.scenario`, where callers import it from.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from cdpr_cosim.errors import UserError

__all__ = [
    "ScenarioError",
    "argument",
    "check_keys",
    "expect_boolean",
    "expect_integer",
    "expect_name",
    "expect_number",
    "expect_string",
    "expect_table",
    "expect_vector",
    "read_text_file",
    "read_toml",
    "shown",
]

#: the largest integer any key takes (a signed 64-bit integer: what C and NumPy hold without wrapping)
INT64_MAX = 2**63 - 1
#: user files (scenarios, studies, run.json) larger than this are refused unread [bytes]
MAX_FILE_BYTES = 16 * 2**20
#: the longest shown excerpt of a refused value in a message [characters]
SHOWN_CHARS = 60
#: the deepest nesting of arrays / tables, or the most parts of a dotted key, that a user file may have (the
#: TOML parser recurses on the one and takes quadratic time on the other)
MAX_NESTING = 200
#: the longest name that becomes a directory (run, study and robustness names) [bytes of UTF-8]
MAX_NAME_BYTES = 200


class ScenarioError(UserError, ValueError):
    """A scenario file (or a command-line override of one) is invalid; the message is one line naming the
    file and the key."""


def shown(value: Any) -> str:
    """``repr(value)`` for a message, cut to SHOWN_CHARS characters (a huge string, table or integer stays one
    short line)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"{'-' if value < 0 else ''}<an integer of {value.bit_length()} bits>"
    text = repr(value)
    return text if len(text) <= SHOWN_CHARS else text[:SHOWN_CHARS - 3] + "..."


def expect_number(value: Any, where: str, *, positive: bool = False, nonneg: bool = False,
                  low: float | None = None, high: float | None = None) -> float:
    """A finite number (an integer or a float, not a boolean) as float; ``positive``: > 0, ``nonneg``: >= 0,
    ``low`` / ``high``: within [low, high] (in the key's unit)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where}: expected a number, got {type(value).__name__} {shown(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise ScenarioError(f"{where}: {shown(value)} is out of range for a number") from None
    if not math.isfinite(number):
        raise ScenarioError(f"{where}: {number} is not a finite number")
    if positive and not number > 0:
        raise ScenarioError(f"{where}: must be > 0, got {number:g}")
    if nonneg and number < 0:
        raise ScenarioError(f"{where}: must be >= 0, got {number:g}")
    if low is not None and number < low:
        raise ScenarioError(f"{where}: must be >= {low:g}, got {number:g}")
    if high is not None and number > high:
        raise ScenarioError(f"{where}: must be <= {high:g}, got {number:g}")
    return number


def expect_integer(value: Any, where: str, minimum: int, maximum: int = INT64_MAX) -> int:
    """An integer (not a boolean) in [``minimum``, ``maximum``] (default: at most a signed 64-bit integer)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(f"{where}: expected an integer, got {shown(value)}")
    if value < minimum:
        raise ScenarioError(f"{where}: must be >= {minimum}, got {shown(value)}")
    if value > maximum:
        raise ScenarioError(f"{where}: must be <= {maximum}, got {shown(value)}")
    return value


def expect_name(value: Any, where: str) -> str:
    """A name that becomes one directory under ``results/`` (a run's, a study's): the one rule for every name
    that becomes a path. Non-empty, not ``.`` or ``..``, no ``/``, ``\\``, NUL or other control character, no
    leading or trailing space, at most MAX_NAME_BYTES bytes of UTF-8 (``"../../x"`` is refused, never a path
    outside ``results/``)."""
    name = expect_string(value, where)
    problem = None
    if not name.strip() or name in (".", ".."):
        problem = "it is empty or a relative directory"
    elif any(c in name for c in "/\\") or any(ord(c) < 32 or ord(c) == 127 for c in name):
        problem = "no /, \\ or control characters"
    elif name != name.strip():
        problem = "no leading or trailing space"
    elif len(name.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        problem = f"at most {MAX_NAME_BYTES} bytes"
    if problem:
        raise ScenarioError(f"{where}: {shown(name)} cannot name a results directory ({problem})")
    return name


def expect_string(value: Any, where: str, allowed: tuple[str, ...] | None = None) -> str:
    """A string, one of ``allowed`` when given."""
    if not isinstance(value, str):
        raise ScenarioError(f"{where}: expected a string, got {shown(value)}")
    if allowed is not None and value not in allowed:
        raise ScenarioError(f"{where}: {shown(value)} is not one of {', '.join(allowed)}")
    return value


def expect_vector(value: Any, where: str, n: int, *, low: float | None = None,
                  high: float | None = None) -> tuple[float, ...]:
    """A list of exactly ``n`` finite numbers (each within [``low``, ``high``] when given), as a tuple of floats
    (elements named ``<where>[i]``)."""
    if not isinstance(value, list) or len(value) != n:
        raise ScenarioError(f"{where}: expected a list of {n} numbers, got {shown(value)}")
    return tuple(expect_number(v, f"{where}[{i}]", low=low, high=high) for i, v in enumerate(value))


def expect_boolean(value: Any, where: str) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise ScenarioError(f"{where}: expected true or false, got {shown(value)}")
    return value


def expect_table(value: Any, where: str) -> dict:
    """A TOML table (a dict), returned as it is."""
    if not isinstance(value, dict):
        raise ScenarioError(f"{where}: expected a table, got {shown(value)}")
    return value


def check_keys(table: dict, allowed: tuple[str, ...], where: str) -> None:
    """Refuse the first key of ``table`` that is not in ``allowed`` (named ``<where>.<key>``)."""
    for key in table:
        if key not in allowed:
            name = key if key.isprintable() else shown(key)  # a newline or control character: escaped, one line
            raise ScenarioError(f"{where}.{name}: unknown key{did_you_mean(str(key), allowed)} (allowed: "
                                f"{', '.join(allowed)})")


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the choice closest to a mistyped ``word``, or "" when none is close."""
    import difflib

    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def table_entries(data: dict, section: str, allowed: tuple[str, ...], required: tuple[str, ...],
                  where: Callable[[str], str], first: int = 0,
                  error: type[ScenarioError] = ScenarioError) -> Iterator[tuple[str, dict]]:
    """The entries of the array of tables ``[[section]]`` of ``data`` as (``"section[i]"``, table), i counted
    from ``first``, each checked for unknown and missing keys just before it is yielded (so that entry i is
    reported before entry i + 1); ``error``: the class of the refusals of a missing section list or key."""
    entries = data.get(section, [])
    if not isinstance(entries, list):
        raise error(f"{where(section)}: expected [[{section}]] entries")
    for i, entry in enumerate(entries, start=first):
        key = f"{section}[{i}]"
        entry = expect_table(entry, where(key))
        check_keys(entry, allowed, where(key))
        for name in required:
            if name not in entry:
                raise error(f"{where(f'{key}.{name}')}: required")
        yield key, entry


def argument(kind: type = float, *, positive: bool = False, nonneg: bool = False, low: float | None = None,
             high: float | None = None) -> Callable[[str], Any]:
    """An argparse ``type=`` for a command-line number: ``kind`` int or float (finite: "nan" and "inf" are
    refused), > 0 with ``positive``, >= 0 with ``nonneg``, within [``low``, ``high``] when given. A bad value is
    an :class:`argparse.ArgumentTypeError` (argparse names the option)."""
    import argparse

    def convert(text: str) -> Any:
        try:
            value = int(text) if kind is int else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got "
                                             f"{shown(text)}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} is not a finite number")
        if positive and not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {value:g}")
        if nonneg and value < 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {value:g}")
        if low is not None and value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low:g}, got {value:g}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"must be <= {high:g}, got {value:g}")
        return value

    convert.__name__ = kind.__name__  # argparse's "invalid <name> value" messages
    return convert


def angle_argument(unit: str, limit_deg: float = 360.0) -> Callable[[str], float]:
    """An argparse ``type=`` for an angle on the command line, returned in ``unit`` ("rad" or "deg"): a bare
    number is in ``unit``; a number with the suffix ``deg`` (or ``°``) or ``rad`` is in that unit, whatever the
    option's own (``--gamma 0.5rad``, ``gamma 30deg``); within +-``limit_deg`` degrees."""
    import argparse

    def convert(text: str) -> float:
        body = text.strip().lower()
        given = unit
        for suffix, name in (("deg", "deg"), ("\u00b0", "deg"), ("rad", "rad")):
            if body.endswith(suffix):
                body, given = body[:-len(suffix)].strip(), name
                break
        try:
            value = float(body)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an angle (a number, optionally with deg or rad), got "
                                             f"{shown(text)}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} is not a finite number")
        degrees = value if given == "deg" else math.degrees(value)
        if abs(degrees) > limit_deg:
            raise argparse.ArgumentTypeError(f"must be within +-{limit_deg:g} deg, got {shown(text)}")
        return value if given == unit else (math.radians(value) if unit == "rad" else degrees)

    convert.__name__ = "angle"
    return convert


def add_set_point_arguments(parser: Any) -> None:
    """The positional set point ``x y z [gamma]`` of the analysis verbs: position [m] of the platform's centre
    of mass in the base frame, yaw gamma [rad, or with a deg suffix] (default 0)."""
    coordinate = argument(low=-1e3, high=1e3)
    for name in ("x", "y", "z"):
        parser.add_argument(name, type=coordinate, help=f"set point {name} of the platform's centre of mass [m], "
                                                          "base frame")
    parser.add_argument("gamma", type=angle_argument("rad"), nargs="?", default=0.0,
                        help="yaw [rad; or with a suffix: 30deg, 0.5rad] (default 0)")


def read_text_file(path: Path, what: str, error: type[ScenarioError] = ScenarioError,
                   limit: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of the user's file ``path`` (``what`` names the kind of file in messages).

    Only a regular file is read (a FIFO, a device such as /dev/zero or a directory is refused unread), at most
    ``limit`` bytes of it; a file that is not UTF-8 (UTF-16, Latin-1, binary) is refused with the byte offset.
    Every refusal is ``error`` with one line naming the file."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = ("a directory" if stat.S_ISDIR(info.st_mode) else "a FIFO" if stat.S_ISFIFO(info.st_mode)
                    else "a device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode) else "not a file")
            raise error(f"{path}: the {what} file is {kind}, not a regular file")
        if info.st_size > limit:
            raise error(f"{path}: the {what} file has {info.st_size} bytes; at most {limit} are read")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise error(f"{path}: the {what} file has more than {limit} bytes")
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise error(f"{path}: the {what} file is UTF-16 text; save it as UTF-8")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: the {what} file is not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r})"
                    ) from None
    return text.removeprefix("\ufeff")


def nesting_depth(text: str) -> int:
    """The deepest nesting of brackets and braces, or the most dots in one line, outside quoted strings and
    comments: a cheap bound checked before the TOML parser sees a hostile file."""
    deepest = depth = dots = 0
    quote = None
    escaped = False
    for ch in text:
        if quote is not None:
            if escaped:
                escaped = False
            elif ch == "\\" and quote == '"':
                escaped = True
            elif ch == quote:
                quote = None
            elif ch == "\n" and quote == "#":
                quote, dots = None, 0
            continue
        if ch in "\"'":
            quote = ch
        elif ch == "#":
            quote = "#"
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth = max(depth - 1, 0)
        elif ch == ".":
            dots += 1
            deepest = max(deepest, dots)
        elif ch == "\n":
            dots = 0
    return deepest


def read_toml(path: Path, what: str, error: type[ScenarioError] = ScenarioError) -> dict:
    """The TOML document in the file ``path`` (read by :func:`read_text_file`); ``what`` names the kind of file
    (``"scenario"``) in the message of the ``error`` raised when it cannot be read or is not valid TOML (a
    syntax error, an integer of thousands of digits, tables nested too deeply to parse)."""
    text = read_text_file(path, what, error)
    if nesting_depth(text) > MAX_NESTING:
        raise error(f"{path}: not valid TOML here (arrays, tables or dotted keys nested more than {MAX_NESTING} "
                    "deep)")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML ({exc})") from None
    except ValueError as exc:  # an integer beyond Python's digit limit
        raise error(f"{path}: not valid TOML ({' '.join(str(exc).split()[:8])} ...)") from None
    except RecursionError:
        raise error(f"{path}: not valid TOML (arrays or tables nested too deeply)") from None
