"""A scenario naming an SSP package as its system (``[system] ssp``), with the scenario's [run] (coupling
keys included): equal to the package's own run, to the robot's scenario with the same keys, replayable;
refused sections and keys."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cli import main
from cdpr_cosim.cosim.recorder import read_csv
from cdpr_cosim.scenario.parse import load_scenario
from cdpr_cosim.scenario.validation import ScenarioError

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.fixture(scope="module")
def paper_ssp(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The SSP that ``cdpr-cosim export ssp`` writes for the nominal scenario cut to 1 s, and that scenario."""
    tmp = tmp_path_factory.mktemp("ssp")
    scenario = tmp / "paper1.toml"
    scenario.write_text((SCENARIOS / "paper_nominal.toml").read_text().replace("stop_time = 20.0", "stop_time = 1.0"))
    assert main(["export", "ssp", "--scenario", str(scenario), "--out", str(tmp / "paper.ssp")]) == 0
    return tmp / "paper.ssp", scenario


def _write(tmp_path: Path, run: str, extra: str = "") -> Path:
    path = tmp_path / "system.toml"
    path.write_text(f'[system]\nssp = "paper.ssp"\n[run]\n{run}\n{extra}')
    return path


def test_a_scenario_naming_the_ssp_is_the_ssp_run(paper_ssp: tuple, tmp_path: Path) -> None:
    ssp, _ = paper_ssp
    (tmp_path / "paper.ssp").write_bytes(ssp.read_bytes())
    path = _write(tmp_path, "")
    sc = load_scenario(path)
    assert sc.system_ssp == (tmp_path / "paper.ssp").resolve() and sc.stop_time == 1.0 and sc.algorithm == "jacobi"
    assert main(["run", str(path), "--out", str(tmp_path / "a")]) == 0
    assert main(["run", str(ssp), "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()
    record = json.loads((tmp_path / "a" / "run.json").read_text())
    assert record["ssp"]["scenario"] == str(path)


@pytest.mark.parametrize(("keys", "algorithm"), [("component_steps = { controller = 0.01 }", "gauss-seidel"),
                                                 ('extrapolation = "linear"', "jacobi"),
                                                 ("real_time_factor = 50.0", "jacobi")])
def test_the_coupling_keys_apply_to_the_ssp_system_and_replay(paper_ssp: tuple, tmp_path: Path, keys: str,
                                                              algorithm: str) -> None:
    """The SSP system with [run]'s coupling keys gives the robot's scenario with the same keys (the package's
    FMUs are the project's, built with the scenario's values), and its replay is identical."""
    ssp, scenario = paper_ssp
    (tmp_path / "paper.ssp").write_bytes(ssp.read_bytes())
    path = _write(tmp_path, f'{keys}\nalgorithm = "{algorithm}"')
    assert main(["run", str(path), "--out", str(tmp_path / "a")]) == 0
    robot = tmp_path / "robot.toml"
    robot.write_text(scenario.read_text().replace("[run]\n", f"[run]\n{keys}\n", 1))
    assert main(["run", str(robot), "--out", str(tmp_path / "b"), "--algorithm", algorithm, "--quiet",
                 "--no-plots"]) == 0
    a, b = read_csv(tmp_path / "a" / "results.csv"), read_csv(tmp_path / "b" / "results.csv")
    assert a.columns == b.columns and float(np.max(np.abs(a.data - b.data))) <= 1e-12
    record = json.loads((tmp_path / "a" / "run.json").read_text())
    key = keys.split(" ")[0]
    assert key in record["ssp"]["settings"]
    if key == "real_time_factor":
        assert record["real_time"]["factor"] == 50.0
    assert main(["replay", str(tmp_path / "a" / "run.json"), "--out", str(tmp_path / "r")]) == 0


@pytest.mark.parametrize(("text", "message"), [
    ('[system]\nssp = "missing.ssp"\n', r"system.ssp: SSP file .*missing.ssp does not exist"),
    ('[system]\nssp = "paper.ssp"\n[geometry]\npreset = "crossed"\n', r"geometry: not with \[system\] ssp"),
    ('[system]\nssp = "paper.ssp"\nfmu = "x"\n', r"system.fmu: unknown key \(allowed: ssp\)"),
    ('[system]\nssp = "paper.ssp"\n[run]\nrecord_every = 2\n', r"run.record_every: an SSP system"),
    ('[system]\nssp = "paper.ssp"\n[run]\ncomponent_steps = { winch = 0.01 }\n',
     r"component_steps.winch: no component 'winch' \(known: plant, trajectory, controller\)"),
])
def test_bad_ssp_scenarios_are_refused_in_one_line(paper_ssp: tuple, tmp_path: Path, capsys: pytest.CaptureFixture,
                                                   text: str, message: str) -> None:
    (tmp_path / "paper.ssp").write_bytes(paper_ssp[0].read_bytes())
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "s.toml" in err and not (tmp_path / "o").exists()


def test_a_sigterm_while_the_ssp_run_writes_its_files_is_held_off(paper_ssp: tuple, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGTERM that arrives while results.csv and run.json are written waits for them (the run is complete and
    committed), and as the process's own command the run then leaves the signals ignored (no death by -15)."""
    import hashlib
    import json
    import os
    import signal

    import cdpr_cosim.ssp.run as ssp_run

    ssp, _ = paper_ssp
    real = ssp_run.write_json

    def signalled(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(ssp_run, "write_json", signalled)
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        outcome = ssp_run.run_ssp(ssp, tmp_path / "run", exiting=True)
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["status"] == outcome.results.status == "completed"
    assert hashlib.sha256((tmp_path / "run" / "results.csv").read_bytes()).hexdigest() == record["results_sha256"]
