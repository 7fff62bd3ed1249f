"""Damaged binaries never reach the loader: a truncated FMU binary is a one-line error (exit 2), a damaged
cache entry of the native executor is rebuilt, and the ELF check itself refuses every truncation."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cdpr_cosim.cache import install, verified
from cdpr_cosim.cosim.binary_check import BinaryError, check_shared_library
from cdpr_cosim.fmu.build import fmu_path

REPO = Path(__file__).resolve().parents[1]


def _plant_binary() -> tuple[Path, str]:
    archive = fmu_path("cdpr_plant")
    with zipfile.ZipFile(archive) as z:
        name = next(n for n in z.namelist() if n.startswith("binaries/linux64/") and n.endswith(".so"))
    return archive, name


def _cli(args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", *args], capture_output=True, text=True,
                          cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})}, timeout=300)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ELF binaries")
def test_every_truncation_of_a_shared_library_is_refused(tmp_path) -> None:
    archive, name = _plant_binary()
    data = zipfile.ZipFile(archive).read(name)
    whole = tmp_path / "whole.so"
    whole.write_bytes(data)
    check_shared_library(whole)  # the intact library passes
    for size in (0, 3, 40, 63, 64, 1000, len(data) // 2, len(data) - 4096, len(data) - 1):
        cut = tmp_path / f"cut{size}.so"
        cut.write_bytes(data[:size])
        with pytest.raises(BinaryError, match=str(cut.name)):
            check_shared_library(cut)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ELF binaries")
def test_a_user_fmu_with_a_truncated_binary_is_a_one_line_error(tmp_path) -> None:
    archive, name = _plant_binary()
    bad = tmp_path / "bad_plant.fmu"
    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            content = src.read(item)
            dst.writestr(item, content[: len(content) // 3] if item.filename == name else content)
    scenario = tmp_path / "bad.toml"
    scenario.write_text(f'[run]\nstop_time = 0.1\n[fmus]\nplant = "{bad}"\n')
    proc = _cli(["run", str(scenario), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"])
    assert proc.returncode == 2, proc.stderr  # before: the process died of SIGBUS (-7)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "truncated ELF" in lines[0] and "fmus.plant" in lines[0]


def test_a_cache_entry_is_trusted_only_with_its_seal(tmp_path) -> None:
    entry = install(b"0123456789" * 100, tmp_path / "thing.so")
    assert verified(entry)
    entry.write_bytes(entry.read_bytes()[:500])  # truncated by a full disk, say
    assert not verified(entry)
    install(b"abc", tmp_path / "other.so")
    (tmp_path / "other.so.sha256").unlink()  # a crash between the entry and its seal
    assert not verified(tmp_path / "other.so")
    assert not verified(tmp_path / "missing.so")


def test_a_truncated_native_executor_in_the_cache_is_rebuilt(tmp_path) -> None:
    cache = tmp_path / "cache"
    env = {"CDPR_COSIM_CACHE": str(cache)}
    code = "from cdpr_cosim.cosim.native import _build; print(_build())"
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                           env={**os.environ, "PYTHONPATH": str(REPO), **env}, timeout=300)
    library = Path(first.stdout.strip())
    assert library.is_file() and verified(library), first.stderr
    library.write_bytes(library.read_bytes()[:2000])  # what a full disk left (before: SIGBUS in every later run)
    scenario = tmp_path / "short.toml"
    scenario.write_text('[run]\nstop_time = 0.05\nengine = "native"\n')
    fmu_path("cdpr_plant")  # the FMUs come from the test session's cache, built already
    proc = _cli(["run", str(scenario), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"], env)
    assert proc.returncode == 0, proc.stderr
    assert verified(library) and library.stat().st_size > 2000
