"""``$CDPR_COSIM_EXTRA_CFLAGS`` (cdpr_cosim.cache.extra_cflags): flags appended to the compiler's for every library
built at run time, the native plan executor and the FMUs, and part of their cache keys, so that a sanitized build
(.ci/sanitize_native.sh) never shares an entry with the default one; unset, nothing changes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cdpr_cosim.cache import EXTRA_CFLAGS, CacheError, extra_cflags

REPO = Path(__file__).resolve().parents[1]
#: a flag whose effect can be read in the binary: the shared library's DT_SONAME
MARK = "-Wl,-soname,cdpr_extra_cflags_mark.so"

BUILD = """
import zipfile
from cdpr_cosim.cosim.native import _build
from cdpr_cosim.fmu.build import fmu_path
archive = fmu_path("cdpr_winch")
with zipfile.ZipFile(archive) as z:
    binary = next(z.read(n) for n in z.namelist() if n.endswith(".so"))
print(_build(), archive, b"cdpr_extra_cflags_mark" in binary)
"""


def _built(cache: Path, flags: str | None) -> tuple[Path, Path, bool]:
    """(the native executor's cache entry, cdpr_winch's archive, whether its binary carries MARK) built in a fresh
    process with ``$CDPR_COSIM_EXTRA_CFLAGS`` = ``flags`` (None: unset)."""
    env = {k: v for k, v in os.environ.items() if k != EXTRA_CFLAGS}
    env.update(PYTHONPATH=str(REPO), CDPR_COSIM_CACHE=str(cache))
    if flags is not None:
        env[EXTRA_CFLAGS] = flags
    proc = subprocess.run([sys.executable, "-c", BUILD], capture_output=True, text=True, cwd=REPO, env=env,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    plan, archive, marked = proc.stdout.split()
    return Path(plan), Path(archive), marked == "True"


def test_the_flags_reach_the_compiler_and_the_cache_keys(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    plan, archive, marked = _built(cache, None)
    assert not marked
    assert _built(cache, "") == (plan, archive, False)  # empty: the default build, the same entries
    marked_plan, marked_archive, marked = _built(cache, MARK)
    assert marked and marked_plan != plan and marked_archive != archive
    assert b"cdpr_extra_cflags_mark" in marked_plan.read_bytes()
    assert b"cdpr_extra_cflags_mark" not in plan.read_bytes()


def test_a_value_that_is_no_list_of_words_is_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(EXTRA_CFLAGS, '-DNAME="unterminated')
    with pytest.raises(CacheError, match=r"^CDPR_COSIM_EXTRA_CFLAGS: No closing quotation$"):
        extra_cflags()
    monkeypatch.setenv(EXTRA_CFLAGS, "  -g   -DA='1 2'  ")
    assert extra_cflags() == ("-g", "-DA=1 2")
    monkeypatch.delenv(EXTRA_CFLAGS)
    assert extra_cflags() == ()
