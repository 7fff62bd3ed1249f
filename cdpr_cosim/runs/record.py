"""run.json: the record of a run (everything needed to replay it exactly), and the scenario it describes."""

from __future__ import annotations

import hashlib
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

from cdpr_cosim import __version__
from cdpr_cosim.cosim.component import file_sha256
from cdpr_cosim.cosim.recorder import Results
from cdpr_cosim.fmu.catalog import INSTANCES
from cdpr_cosim.scenario.parse import noise_seeds, parse_scenario, scenario_to_dict
from cdpr_cosim.scenario.schema import Scenario


def _robot_sha256(sc: Scenario) -> str:
    """The SHA-256 of the robot file the scenario ran: the bytes it read (the file may have changed since)."""
    return sc.robot.sha256 if sc.robot is not None and sc.robot.sha256 else file_sha256(sc.robot_file)


def scenario_digest(sc: Scenario) -> str:
    """SHA-256 (16 hex digits) of everything a scenario's runs depend on except its seed (a census varies it):
    its canonical form, its robot file's content (the file as the scenario read it, not only its path) and the
    content of the SSP package its [system] names."""
    import json

    data = scenario_to_dict(sc)
    data["run"].pop("seed", None)
    if sc.robot is not None:
        data["robot_sha256"] = sc.robot.sha256
    if sc.system_ssp is not None:
        data["system_ssp_sha256"] = file_sha256(sc.system_ssp)
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version(), "cdpr-cosim": __version__}
    for name in ("fmpy", "numpy", "scipy", "matplotlib"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def run_record(sc: Scenario, results: Results) -> dict:
    """Everything needed to replay the run exactly (run.json)."""
    info = results.info
    return {
        "status": results.status,
        "reason": results.reason,
        "failure_time": results.failure_time,
        "scenario": {"file": str(sc.source) if sc.source else None, "name": sc.name,
                     "effective": scenario_to_dict(sc)},
        "fmus": {inst: {"path": str(path), "sha256": info.fmu_sha256[inst]} for inst, path in info.fmu_files.items()},
        **({"robot": {"file": str(sc.robot_file), "sha256": _robot_sha256(sc)}} if sc.robot_file else {}),
        "seeds": {"run": sc.seed, "noise": noise_seeds(sc)},
        "versions": package_versions(),
        "machine": {"platform": platform.platform(), "processor": platform.processor()},
        "stopped_by": info.stopped_by,
        "retries": [vars(r) for r in info.retries],
        **({"events": info.events} if sc.events else {}),
        "real_time": info.real_time,
        "wall_time_s": info.wall_time,
        "steps_done": info.steps_done,
        "rows": len(results.time),
        "units": info.units,
        **({"bonds": info.bonds} if info.bonds else {}),
        **({"step_control": info.step_control} if info.step_control else {}),
        "command": sys.argv,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def scenario_from_record(record: dict, origin: str | None = None) -> Scenario:
    """The scenario a run.json describes, exactly as it ran (command-line overrides included), with the FMU
    files it ran with. The effective scenario goes through :func:`parse_scenario`'s checks like a file;
    ``origin`` names it in their messages (default: the scenario file it came from)."""
    sc_info = record["scenario"]
    sc = parse_scenario(sc_info["effective"], origin or sc_info.get("file") or "<run.json>")
    sc.fmus = {inst: Path(info["path"]) for inst, info in record["fmus"].items() if inst in INSTANCES}
    sc.source = Path(sc_info["file"]) if sc_info.get("file") else None
    return sc
