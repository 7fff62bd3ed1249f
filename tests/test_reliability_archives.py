"""Archives and files without a size bound: an SSP package is read within bounds. Only the members its
SystemStructure.ssd uses are extracted (an unused member of any size never reaches the cache); a used member,
the members together, the package file, the XML files and the member count are bounded; the package is
hashed streaming (never read whole). Each refusal is one line naming the package, exit status 2."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

import cdpr_cosim.ssp.read as ssp_read
from cdpr_cosim.cli import main

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.fixture(scope="module")
def paper_ssp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("ssp")
    scenario = tmp / "short.toml"
    scenario.write_text((SCENARIOS / "paper_nominal.toml").read_text().replace("stop_time = 20.0", "stop_time = 0.1"))
    assert main(["export", "ssp", "--scenario", str(scenario), "--out", str(tmp / "paper.ssp")]) == 0
    return tmp / "paper.ssp"


def _with_member(ssp: Path, out: Path, name: str, size: int) -> Path:
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        dst.writestr(name, b"\0" * size)
    return out


def test_an_unused_member_is_never_extracted(paper_ssp: Path, tmp_path: Path, monkeypatch) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setenv("CDPR_COSIM_CACHE", str(cache))
    big = _with_member(paper_ssp, tmp_path / "big.ssp", "unused/blob.bin", 8 * 2**20)
    assert main(["run", str(big), "--out", str(tmp_path / "run")]) == 0
    extracted = [p for p in cache.rglob("*") if p.is_file() and "ssp-" in str(p.relative_to(cache))]
    assert extracted and not any(p.name == "blob.bin" for p in extracted)
    assert sum(p.stat().st_size for p in extracted) < 4 * 2**20  # the three FMUs, the SSD, the parameter sets


@pytest.mark.parametrize(("bound", "value", "make", "message"), [
    ("MAX_MEMBER_BYTES", 10_000, "used", "member 'resources/cdpr_plant.fmu' is"),
    ("MAX_EXTRACTED_BYTES", 10_000, "used", "the members the package uses hold"),
    ("MAX_SSP_BYTES", 10_000, "used", "an SSP package of at most 10000 bytes is read"),
    ("MAX_XML_BYTES", 100, "used", "SystemStructure.ssd is"),
    ("MAX_MEMBERS", 5, "used", "members; a package of at most 5 is read"),
])
def test_every_bound_refuses_in_one_line(paper_ssp: Path, tmp_path: Path, monkeypatch, capsys, bound: str,
                                         value: int, make: str, message: str) -> None:
    monkeypatch.setenv("CDPR_COSIM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(ssp_read, bound, value)
    assert main(["run", str(paper_ssp), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and str(paper_ssp) in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()
    assert not list((tmp_path / "cache").glob("ssp-*"))  # nothing half-extracted stays


def test_the_package_is_hashed_streaming(paper_ssp: Path, monkeypatch) -> None:
    def whole(self):  # noqa: ANN001, ANN202
        raise AssertionError(f"{self} read whole")

    monkeypatch.setattr(Path, "read_bytes", whole)
    assert ssp_read.read_ssp(paper_ssp).sha256 == ssp_read._file_sha256(paper_ssp)


def test_a_refused_package_leaves_nothing_in_the_cache(paper_ssp: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    """A package extracted and then refused (here: its SSD names a component of an unsupported type) leaves no
    extraction behind (refused packages stayed in the cache forever)."""
    monkeypatch.setenv("CDPR_COSIM_CACHE", str(tmp_path / "cache"))
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(paper_ssp) as src, zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "SystemStructure.ssd":
                data = data.replace(b'type="application/x-fmu-sharedlibrary"', b'type="application/x-other"', 1)
            dst.writestr(info, data)
    assert main(["run", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert "only FMUs are supported" in capsys.readouterr().err
    assert not list((tmp_path / "cache").glob("ssp-*"))


def test_only_the_most_recently_used_packages_stay_in_the_cache(paper_ssp: Path, tmp_path: Path,
                                                                monkeypatch) -> None:
    """Every distinct package read leaves its extraction, up to MAX_CACHED_PACKAGES: beyond, the least recently
    used ones older than the grace period go."""
    import os

    cache = tmp_path / "cache"
    monkeypatch.setenv("CDPR_COSIM_CACHE", str(cache))
    monkeypatch.setattr(ssp_read, "MAX_CACHED_PACKAGES", 3)
    for k in range(5):
        variant = _with_member(paper_ssp, tmp_path / f"v{k}.ssp", f"note{k}.txt", k + 1)
        ssp_read.read_ssp(variant)
        for old in cache.glob("ssp-*"):  # every extraction so far is old enough to go
            os.utime(old, (1.0, 1.0))
    assert len(list(cache.glob("ssp-*"))) == 3
    ssp_read.read_ssp(tmp_path / "v4.ssp")  # still there: read from the cache again
    assert len(list(cache.glob("ssp-*"))) == 3


def test_a_scenario_names_its_ssp_package_by_content(paper_ssp: Path, tmp_path: Path) -> None:
    """Every input a run depends on by content: a scenario whose [system] is an SSP package has a digest
    (census journals, study.json) that changes with the package's bytes, not only with its path."""
    import shutil

    from cdpr_cosim.runs.record import scenario_digest
    from cdpr_cosim.scenario.parse import load_scenario

    package = tmp_path / "system.ssp"
    shutil.copy(paper_ssp, package)
    scenario = tmp_path / "system.toml"
    scenario.write_text('[run]\nstop_time = 0.1\n[system]\nssp = "system.ssp"\n')
    before = scenario_digest(load_scenario(scenario))
    assert scenario_digest(load_scenario(scenario)) == before
    _with_member(paper_ssp, package, "notes.txt", 10)  # the same system, other bytes
    assert scenario_digest(load_scenario(scenario)) != before
