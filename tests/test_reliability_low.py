"""The low-priority families of round two (tests/reliability_families.py): non-UTF-8 and deeply nested user
files, FIFOs and devices, malformed run.json and results files, bad numbers and huge requests on the command
line, a broken stdout pipe, SIGTERM while plotting, a full disk, algebraic self-loops, names that become paths.
The default suite tries an evenly spread sample of every family; ``-m slow`` tries every member."""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzz_cases import prepare_parent
from reliability_families import FAMILIES, counts

LINUX_ONLY = {"a FIFO, a device, a directory or a dangling link as a user file"}


@pytest.fixture(scope="module")
def parent() -> None:
    prepare_parent()


def _check(name: str, tmp: Path, quick: bool) -> None:
    if name in LINUX_ONLY and not Path("/dev/zero").exists():
        pytest.skip("needs /dev/zero and FIFOs")
    verdicts = FAMILIES[name](tmp, quick)
    tried, clean, crashed, lost, silent = counts(verdicts)
    assert tried >= (2 if quick else 4)
    assert (crashed, lost, silent) == (0, 0, 0), [v for v in verdicts if v.outcome != "clean"][:5]
    assert clean == tried


@pytest.mark.parametrize("name", list(FAMILIES))
def test_a_sample_of_every_family_is_handled_cleanly(parent, tmp_path: Path, name: str) -> None:
    _check(name, tmp_path, quick=True)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(FAMILIES))
def test_every_member_of_every_family_is_handled_cleanly(parent, tmp_path: Path, name: str) -> None:
    _check(name, tmp_path, quick=False)
