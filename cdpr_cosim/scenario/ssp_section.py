"""A scenario whose system is an SSP package: ``[system] ssp = "paper.ssp"``.

The package gives the components, their parameter bindings and the wiring (:mod:`cdpr_cosim.ssp.read`); the
scenario gives the run: ``[run]``'s ``stop_time`` and ``step`` (default: the package's DefaultExperiment stop
time and OSP step), ``algorithm`` (default ``"jacobi"``, as for ``cdpr-cosim run SYSTEM.ssp``), ``engine``,
``component_steps`` (by the package's component names), ``extrapolation`` and ``real_time_factor``. The
sections that describe the project's own robot (geometry, plant, trajectory, controller, fmus, noise,
connection, limits) do not apply and are refused, as are ``record_every`` other than 1 and ``on_discard =
"retry"``. The run is an SSP run: its run.json is the one of ``cdpr-cosim run SYSTEM.ssp`` (its ``settings``
hold the coupling keys too) and ``replay`` reproduces it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from cdpr_cosim.scenario.validation import ScenarioError, check_keys, expect_string, expect_table

if TYPE_CHECKING:
    from cdpr_cosim.scenario.schema import Scenario
    from cdpr_cosim.ssp.read import SspSystem

#: the sections a scenario with [system] ssp may have
SSP_SECTIONS = ("run", "system")


def parse_system(sc: Scenario, data: dict, base_dir: Path | None, where: Callable[[str], str]) -> SspSystem | None:
    """The ``[system]`` section: None without one; else the package read (SspError for one that cannot run),
    ``sc.system_ssp`` set to its absolute path and the run's defaults taken from it (stop time, step,
    coupling). Refuses the sections that do not apply."""
    from cdpr_cosim.ssp.read import read_ssp

    if "system" not in data:
        return None
    table = expect_table(data["system"], where("system"))
    check_keys(table, ("ssp",), where("system"))
    if "ssp" not in table:
        raise ScenarioError(f"{where('system.ssp')}: required")
    path = Path(expect_string(table["ssp"], where("system.ssp")))
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not path.is_file():
        raise ScenarioError(f"{where('system.ssp')}: SSP file {path} does not exist")
    for key in data:
        if key not in SSP_SECTIONS:
            raise ScenarioError(f"{where(key)}: not with [system] ssp (the package gives the components, their "
                                "parameters and the wiring; the scenario only [run])")
    run = data.get("run", {})
    if isinstance(run, dict):
        if run.get("record_every", 1) != 1:
            raise ScenarioError(f"{where('run.record_every')}: an SSP system records every exchange point (1)")
        if run.get("on_discard", "stop") != "stop":
            raise ScenarioError(f"{where('run.on_discard')}: an SSP system runs with on_discard = \"stop\"")
    system = read_ssp(path.resolve())
    sc.system_ssp = system.path
    sc.stop_time = system.stop_time if system.stop_time is not None else sc.stop_time
    sc.step = system.step if system.step is not None else sc.step
    sc.algorithm = "jacobi"
    return system
