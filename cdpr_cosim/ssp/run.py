"""Running an SSP package (:func:`run_ssp`): ``cdpr-cosim run SYSTEM.ssp``, or a scenario with ``[system] ssp``.

The package is read by :mod:`cdpr_cosim.ssp.read` (what it accepts, how it is checked, how it is coupled);
this module runs it and writes results.csv and run.json. It is apart from the reader so that the scenario
schema can read a package without importing the runner.
"""

from __future__ import annotations

import hashlib
import platform
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.algorithm import ALGORITHMS, CoSimulation, whole_steps
from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.engines import ENGINES
from cdpr_cosim.cosim.recorder import Results, RunInfo, write_csv, write_json
from cdpr_cosim.runs.run import EXIT_CODES, StopFlag
from cdpr_cosim.ssp.read import SspError, SspSystem, open_components, read_ssp


@dataclass
class SspRun:
    """The outcome of :func:`run_ssp`: results, the settings used, the files written."""

    results: Results
    settings: dict
    out_dir: Path | None
    files: list[Path] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.results.status]


def settings_for(ssp: SspSystem, stop_time: float | None, step: float | None, algorithm: str | None,
                 engine: str | None) -> dict:
    """The run's settings: the command line's, else the package's (stop time, OSP step), else refused."""
    where = str(ssp.path)
    step = step if step is not None else ssp.step
    if step is None:
        raise SspError(f"{where}: the package gives no exchange step (no osp:FixedStepAlgorithm): use --step H")
    stop = stop_time if stop_time is not None else ssp.stop_time
    if stop is None:
        raise SspError(f"{where}: the package gives no stop time (DefaultExperiment stopTime): use --stop-time T")
    algorithm = algorithm or "jacobi"
    engine = engine or "auto"
    if algorithm not in ALGORITHMS or engine not in ENGINES:
        raise SspError(f"{where}: algorithm must be one of {ALGORITHMS}, engine one of {ENGINES}")
    try:
        whole_steps(stop - ssp.start_time, step, where)
    except ValueError as exc:
        raise SspError(str(exc)) from None
    return {"start_time": ssp.start_time, "stop_time": stop, "step": step, "algorithm": algorithm, "engine": engine}


def run_ssp(path: Path, out_dir: Path | None, stop_time: float | None = None, step: float | None = None,
            algorithm: str | None = None, engine: str | None = None, extras: dict | None = None,
            scenario: Path | None = None, exiting: bool = False) -> SspRun:
    """Read, check and run the SSP package ``path``; write results.csv and run.json into ``out_dir``.

    A SIGTERM or Ctrl-C stops the run and is held off while the files are written (as for a scenario's run);
    ``exiting``: the caller ends the process once this returns, and the signals are left ignored then.

    ``extras``: the coupling keys of a scenario naming the package (:mod:`cdpr_cosim.scenario.ssp_section`):
    ``component_steps``, ``extrapolation``, ``real_time_factor``, recorded in the settings; ``scenario`` that
    scenario's file (recorded)."""
    from cdpr_cosim.runs.output_dir import RunDirectory
    from cdpr_cosim.runs.record import package_versions
    from cdpr_cosim.scenario.coupling import coupling_arguments

    ssp = read_ssp(path)
    settings = settings_for(ssp, stop_time, step, algorithm, engine)
    extras = dict(extras or {})
    n_steps = whole_steps(settings["stop_time"] - settings["start_time"], settings["step"], str(path))
    coupling = coupling_arguments(extras, settings["step"], n_steps, [c.name for c in ssp.components],
                                  ssp.connections, f"{path}: settings")
    settings.update(extras)
    staging = RunDirectory(out_dir) if out_dir is not None else None
    try:
        wired = open_components(ssp)
        try:
            cosim = CoSimulation(wired.components, wired.connections, settings["step"], settings["stop_time"],
                                 settings["algorithm"], [c.name for c in ssp.components],
                                 start_time=settings["start_time"], engine=settings["engine"], **coupling)
        except ValueError as exc:
            wired.close()
            raise SspError(f"{ssp.path}: {exc}") from None
        with StopFlag(on_exit=signal.SIG_IGN if exiting else None) as flag:
            # from here a stop request ends the run and waits until the files are complete
            try:
                try:
                    cosim.initialize()
                    results = cosim.run(should_stop=lambda: flag.stop)
                except ComponentError as exc:
                    results = Results(time=np.empty(0), columns=[], data=np.empty((0, 0)), status="failed",
                                      reason=f"initialization: {exc}", failure_time=settings["start_time"],
                                      info=RunInfo())
            finally:
                log = [vars(r) for c in cosim.components.values() for r in c.log]
                fmus = {n: {"source": c.source, "sha256": cosim.components[n].sha256,
                            "fmi_version": cosim.components[n].fmi_version} for n, c in
                        ((c.name, c) for c in ssp.components)}
                cosim.close()
            outcome = SspRun(results, settings, None if staging is None else staging.target)
            if staging is None:
                return outcome
            stage = staging.path
            write_csv(results, stage / "results.csv")
            record = {
                "status": results.status, "reason": results.reason, "failure_time": results.failure_time,
                "ssp": {"file": str(ssp.path), "sha256": ssp.sha256, "name": ssp.name, "settings": settings,
                        **({"scenario": str(scenario)} if scenario is not None else {})},
                "real_time": results.info.real_time,
                "fmus": fmus, "versions": package_versions(),
                "machine": {"platform": platform.platform(), "processor": platform.processor()},
                "engine": results.info.engine, "wall_time_s": results.info.wall_time,
                "steps_done": results.info.steps_done, "rows": len(results.time), "command": sys.argv,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "results_sha256": hashlib.sha256((stage / "results.csv").read_bytes()).hexdigest(), "log": log,
            }
            write_json(record, stage / "run.json")
            staging.commit()
            flag.ignore_from_now()  # nothing follows the files: a signal now has nothing left to stop
            outcome.files = [staging.target / n for n in ("results.csv", "run.json")]
            return outcome
    finally:
        if staging is not None:
            staging.close()
