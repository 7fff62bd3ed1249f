"""Every verb that writes a study's directory (--out) checks it before it runs anything: a path under a file,
an existing file, a name too long give one line naming --out and exit 2; two censuses into the same directory at
the same time: the second is refused. (A run's own --out: tests/test_reliability_outputs.py.)"""

from __future__ import annotations

import fcntl
from pathlib import Path

import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.runs.output_dir import DirectoryLock, OutputError, prepare_directory

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"

VERBS = {
    "census": ["census", str(SCEN / "paper_noise.toml"), "--seeds", "2", "--quiet"],
    "sweep": ["sweep", str(SCEN / "step_sweep.toml")],
    "robustness": ["robustness", str(SCEN / "robustness.toml")],
    "sway": ["sway", str(SCEN / "paper_nominal.toml")],
    "workspace": ["workspace"],
}


def _bad_outs(tmp_path: Path) -> dict[str, Path]:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory\n")
    return {"under a file": blocker / "out", "an existing file": blocker, "a name too long": tmp_path / ("n" * 300)}


@pytest.mark.parametrize("verb", sorted(VERBS))
@pytest.mark.parametrize("kind", ["under a file", "an existing file", "a name too long"])
def test_bad_out_is_one_line_before_any_run(verb: str, kind: str, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = _bad_outs(tmp_path)[kind]
    code = main([*VERBS[verb], "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "--out" in err and "Traceback" not in err, err


def test_prepare_directory_creates_and_refuses(tmp_path: Path) -> None:
    made = prepare_directory(tmp_path / "x" / "y")
    assert made.is_dir() and made == (tmp_path / "x" / "y").resolve()
    with pytest.raises(OutputError, match="not a directory"):
        prepare_directory(_bad_outs(tmp_path)["under a file"])


def test_a_second_census_into_a_locked_directory_is_refused(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = prepare_directory(tmp_path / "census")
    with DirectoryLock(out):  # another census holds it
        code = main([*VERBS["census"], "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "another run is writing into it" in err, err
    assert not (out / "census_rows.csv").exists()
    with open(out.parent / f".{out.name}.lock", "a") as f:  # released: the lock can be taken again
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
