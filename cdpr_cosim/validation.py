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
import tomllib
from pathlib import Path
from typing import Any

from cdpr_cosim.errors import UserError

__all__ = [
    "ScenarioError",
    "check_keys",
    "expect_boolean",
    "expect_integer",
    "expect_number",
    "expect_string",
    "expect_table",
    "expect_vector",
    "read_toml",
]


class ScenarioError(UserError, ValueError):
    """A scenario file (or a command-line override of one) is invalid; the message is one line naming the
    file and the key."""


def expect_number(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """A finite number (an integer or a float, not a boolean) as float; ``positive``: > 0, ``nonneg``: >= 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(f"{where}: {value} is not a finite number")
    if positive and not value > 0:
        raise ScenarioError(f"{where}: must be > 0, got {value:g}")
    if nonneg and value < 0:
        raise ScenarioError(f"{where}: must be >= 0, got {value:g}")
    return value


def expect_integer(value: Any, where: str, minimum: int) -> int:
    """An integer (not a boolean) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(f"{where}: expected an integer, got {value!r}")
    if value < minimum:
        raise ScenarioError(f"{where}: must be >= {minimum}, got {value}")
    return value


def expect_string(value: Any, where: str, allowed: tuple[str, ...] | None = None) -> str:
    """A string, one of ``allowed`` when given."""
    if not isinstance(value, str):
        raise ScenarioError(f"{where}: expected a string, got {value!r}")
    if allowed is not None and value not in allowed:
        raise ScenarioError(f"{where}: '{value}' is not one of {', '.join(allowed)}")
    return value


def expect_vector(value: Any, where: str, n: int) -> tuple[float, ...]:
    """A list of exactly ``n`` finite numbers, as a tuple of floats (elements named ``<where>[i]``)."""
    if not isinstance(value, list) or len(value) != n:
        raise ScenarioError(f"{where}: expected a list of {n} numbers, got {value!r}")
    return tuple(expect_number(v, f"{where}[{i}]") for i, v in enumerate(value))


def expect_boolean(value: Any, where: str) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise ScenarioError(f"{where}: expected true or false, got {value!r}")
    return value


def expect_table(value: Any, where: str) -> dict:
    """A TOML table (a dict), returned as it is."""
    if not isinstance(value, dict):
        raise ScenarioError(f"{where}: expected a table, got {value!r}")
    return value


def check_keys(table: dict, allowed: tuple[str, ...], where: str) -> None:
    """Refuse the first key of ``table`` that is not in ``allowed`` (named ``<where>.<key>``)."""
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"{where}.{key}: unknown key (allowed: {', '.join(allowed)})")


def read_toml(path: Path, what: str, error: type[ScenarioError] = ScenarioError) -> dict:
    """The TOML document in the file ``path``; ``what`` names the kind of file (``"scenario"``) in the message
    of the ``error`` raised when it cannot be read or is not valid TOML."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file ({exc.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML ({exc})") from None
