"""The FMU cache: an entry is installed atomically and sealed, and used only while its seal
matches; a truncated or garbage cached FMU is rebuilt (on the main of be58caf: BadZipFile in every later run),
a cache variable that names a file is a one-line error, and no temporary file outlives a failed write."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cdpr_cosim.cache import verified
from cdpr_cosim.fmu import build
from cdpr_cosim.fmu.build import BuildError, fmu_path, fmu_path_from, zip_dir

REPO = Path(__file__).resolve().parents[1]
FAULTY = REPO / "tests" / "fmus" / "faulty" / "variables.toml"


def _cli(args: list[str], cache: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", *args], capture_output=True, text=True, cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO), "CDPR_COSIM_CACHE": str(cache)}, timeout=600)


def _whole(archive: Path) -> bool:
    with zipfile.ZipFile(archive) as z:
        return z.testzip() is None and "modelDescription.xml" in z.namelist()


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "cache"
    monkeypatch.setenv("CDPR_COSIM_CACHE", str(path))
    return path


def _damages(data: bytes) -> dict[str, bytes]:
    return {"empty": b"", "truncated": data[: len(data) // 3], "cut-at-the-end": data[:-22],
            "garbage": os.urandom(len(data)), "text": b"not an FMU\n" * 100}


@pytest.mark.parametrize("damage", ["empty", "truncated", "cut-at-the-end", "garbage", "text"])
def test_a_damaged_cached_fmu_is_rebuilt_not_loaded(cache: Path, damage: str) -> None:
    first = fmu_path("cdpr_trajectory")
    good = first.read_bytes()
    assert verified(first) and _whole(first)
    first.write_bytes(_damages(good)[damage])  # a full disk, a crash, any later damage
    again = fmu_path("cdpr_trajectory")
    assert again == first and verified(again) and _whole(again)
    assert again.read_bytes() == good  # rebuilt, the same archive bit for bit


def test_an_unsealed_entry_is_rebuilt(cache: Path) -> None:
    entry = fmu_path("cdpr_trajectory")
    Path(f"{entry}.sha256").unlink()  # a crash between the entry and its seal, or a cache of an older version
    entry.write_bytes(entry.read_bytes()[:1000])
    assert _whole(fmu_path("cdpr_trajectory"))


def test_a_damaged_fmu_of_a_test_double_is_rebuilt(cache: Path) -> None:
    first = fmu_path_from(FAULTY)
    first.write_bytes(first.read_bytes()[:500])
    assert _whole(fmu_path_from(FAULTY)) and verified(first)


def test_a_run_after_the_cache_was_damaged_completes(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    scenario = tmp_path / "s.toml"
    scenario.write_text("[run]\nstop_time = 0.05\n")
    first = _cli(["run", str(scenario), "--out", str(tmp_path / "a"), "--quiet", "--no-plots"], cache)
    assert first.returncode == 0, first.stderr
    for entry in cache.glob("*.fmu"):
        entry.write_bytes(entry.read_bytes()[:2000])
    proc = _cli(["run", str(scenario), "--out", str(tmp_path / "b"), "--quiet", "--no-plots"], cache)
    assert proc.returncode == 0, proc.stderr  # before: a BadZipFile traceback in this and every later run
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()


@pytest.mark.parametrize("kind", ["file", "under-a-file"])
def test_a_cache_variable_that_names_a_file_is_a_one_line_error(tmp_path: Path, kind: str) -> None:
    target = tmp_path / "afile"
    target.write_text("x")
    cache = target if kind == "file" else target / "cache"
    scenario = tmp_path / "s.toml"
    scenario.write_text("[run]\nstop_time = 0.05\n")
    proc = _cli(["run", str(scenario), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"], cache)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "CDPR_COSIM_CACHE" in lines[0] and str(cache) in lines[0], lines[0]
    assert not (tmp_path / "o").exists()


def test_a_failed_archive_write_leaves_no_temporary_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    src = tmp_path / "tree"
    (src / "sub").mkdir(parents=True)
    (src / "sub" / "a.txt").write_text("a" * 10000)
    out = tmp_path / "out" / "x.fmu"
    out.parent.mkdir()
    out.write_bytes(b"the previous archive")

    def full(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(zipfile.ZipFile, "writestr", full)
    with pytest.raises(BuildError, match="No space left on device"):
        zip_dir(src, out)
    assert sorted(p.name for p in out.parent.iterdir()) == ["x.fmu"]
    assert out.read_bytes() == b"the previous archive"


def test_a_cache_that_fills_up_while_installing_keeps_no_entry(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import cdpr_cosim.cache as cache_module

    real = cache_module.os.fsync

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(cache_module.os, "fsync", full)
    with pytest.raises(BuildError, match="No space left on device"):
        fmu_path("cdpr_trajectory")
    assert not [p for p in cache.iterdir() if p.name.endswith(".fmu") or ".tmp" in p.name]
    monkeypatch.setattr(cache_module.os, "fsync", real)
    assert _whole(fmu_path("cdpr_trajectory"))


def test_a_build_into_a_directory_or_under_a_file_is_a_one_line_error(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    for out in (tmp_path, tmp_path / "f" / "x.fmu"):
        with pytest.raises(BuildError) as info:
            build.build_fmu("cdpr_trajectory", out)
        assert "\n" not in str(info.value) and str(out) in str(info.value)
