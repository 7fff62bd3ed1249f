"""The per-process caches that make a sweep's runs cheap: FMU archives are unpacked once per content (and
removed when the process ends), start equilibria are solved once per geometry and start point. A cache
must never hand out something else than a fresh computation would."""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.cosim.component import Component
from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.model.equilibrium import require_equilibrium
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system import robot_loop


def test_instances_of_one_archive_share_one_extraction(tmp_path: Path) -> None:
    path = fmu_path("cdpr_plant")
    a, b = Component("a", path), Component("b", path)
    try:
        assert a.unzip_dir == b.unzip_dir and a.model_description is b.model_description
        copy = tmp_path / "copy.fmu"  # the same content under another name: the same extraction
        shutil.copyfile(path, copy)
        c = Component("c", copy)
        assert c.unzip_dir == a.unzip_dir
        c.close()
        other = Component("d", fmu_path("cdpr_controller"))  # other content: its own
        assert other.unzip_dir != a.unzip_dir and other.model_description.modelName != a.model_description.modelName
        other.close()
    finally:
        a.close()
        b.close()


def test_a_removed_extraction_is_unpacked_again() -> None:
    path = fmu_path("cdpr_trajectory")
    first = Component("t1", path)
    first.close()
    shutil.rmtree(first.unzip_dir)
    second = Component("t2", path)  # must not trust the vanished directory
    try:
        assert Path(second.unzip_dir).is_dir()
        second.initialize(0.0, 1.0)
        assert second.do_step(0.0, 0.01) == 0
    finally:
        second.close()


def test_extractions_are_removed_when_the_process_ends(tmp_path: Path) -> None:
    code = ("import sys; from cdpr_cosim.cosim.component import Component; from cdpr_cosim.fmu.build import "
            "fmu_path; c = Component('p', fmu_path('cdpr_plant')); c.close(); print(c.unzip_dir)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parent.parent)
    unzip_dir = Path(out.stdout.strip().splitlines()[-1])
    assert unzip_dir.name and not unzip_dir.exists()


def test_start_equilibrium_is_solved_once_and_equals_a_fresh_solve() -> None:
    sc = Scenario()
    eq = robot_loop.start_equilibrium(sc)
    assert robot_loop.start_equilibrium(replace(sc, step=0.005)) is eq  # another step, same start: reused
    fresh = require_equilibrium(robot_loop.plant_geometry(sc), *sc.start)
    np.testing.assert_array_equal(eq.pose, fresh.pose)
    np.testing.assert_array_equal(eq.tensions, fresh.tensions)
    with pytest.raises(ValueError):
        eq.pose[0] = 0.0  # shared between runs: read-only
    moved = robot_loop.start_equilibrium(replace(sc, start=(1.5, 1.5, 1.2, 0.0)))
    assert moved is not eq and moved.pose[0] == pytest.approx(1.5)
    heavier = robot_loop.start_equilibrium(replace(sc, geometry_parameters={"mass": 36.0}))
    assert heavier is not eq and not np.array_equal(heavier.tensions, eq.tensions)


def test_an_infeasible_start_is_refused_every_time() -> None:
    sc = replace(Scenario(), preset="radial", start=(2.0, 2.0, 1.5, 0.0))
    for _ in range(2):
        with pytest.raises(ScenarioError, match="plant.start"):
            robot_loop.start_equilibrium(sc)


def test_components_opened_from_several_threads_leave_the_working_directory_alone() -> None:
    """FMPy's loaders change the working directory while they load a binary; the master's components load one
    at a time and put it back, so threads (a Dask worker's) opening FMUs at once cannot leave it elsewhere."""
    import os
    import threading

    before = os.getcwd()
    opened: list[Component] = []
    errors: list[BaseException] = []
    names = ["cdpr_plant", "cdpr_controller", "cdpr_trajectory"] * 4

    def work(k: int) -> None:
        try:
            opened.append(Component(f"t{k}", fmu_path(names[k])))
        except BaseException as exc:  # noqa: BLE001 (reported below)
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(len(names))]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    try:
        assert not errors and len(opened) == len(names)
        assert os.getcwd() == before
    finally:
        for c in opened:
            c.close()
