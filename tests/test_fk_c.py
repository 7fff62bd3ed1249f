"""The forward kinematics in C (fmus/common/cdpr_fk.c, the estimator FMU's initialization) against the NumPy
reference (cdpr_cosim.model.forward_kinematics) for the 4-, 6- and 8-cable robots: the same solution from the same
start, exact and quantized lengths; a non-finite input refused."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cdpr_cosim.model.dynamics import cable_lengths
from cdpr_cosim.model.equilibrium_n import equilibrium_at
from cdpr_cosim.model.forward_kinematics import encoder_quantum, forward_kinematics, quantize
from cdpr_cosim.scenario.robot import load_robot

ROOT = Path(__file__).resolve().parent.parent
COMMON = ROOT / "fmus" / "common"
SOURCES = [ROOT / "tests" / "c" / "fk_driver.c"] + [COMMON / f for f in (
    "cdpr_fk.c", "cdpr_kinematics.c", "cdpr_model.c", "cdpr_linalg.c")]
ROBOTS = {4: "robots/paper_crossed.toml", 6: "robots/robocrane_6.toml", 8: "robots/cogiro_8.toml"}
D = ctypes.POINTER(ctypes.c_double)


@pytest.fixture(scope="module")
def libs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, ctypes.CDLL]:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    out = {}
    for n in ROBOTS:
        so = tmp_path_factory.mktemp(f"fk{n}") / "fk.so"
        subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
                        f"-DCDPR_NCABLES={n}", f"-I{COMMON}", *map(str, SOURCES), "-o", str(so), "-lm"], check=True)
        lib = ctypes.CDLL(str(so))
        lib.fk_driver.restype = ctypes.c_int
        out[n] = lib
    return out


def _c_fk(lib: ctypes.CDLL, geom, lengths: np.ndarray, X0: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, float]:  # noqa: ANN001
    n = geom.ncables
    arr = [np.ascontiguousarray(a, dtype=float) for a in (geom.anchors, geom.attach, geom.inertia, lengths, X0)]
    X, tau, res, its = np.zeros(6), np.zeros(n), ctypes.c_double(), ctypes.c_int()
    status = lib.fk_driver(arr[0].ctypes.data_as(D), arr[1].ctypes.data_as(D), ctypes.c_double(geom.mass),
                           arr[2].ctypes.data_as(D), ctypes.c_double(geom.g), arr[3].ctypes.data_as(D),
                           arr[4].ctypes.data_as(D), 200, X.ctypes.data_as(D), tau.ctypes.data_as(D),
                           ctypes.byref(res), ctypes.byref(its))
    return status, X, tau, res.value


def _poses(n: int) -> list[np.ndarray]:
    robot = load_robot(ROBOTS[n])
    out = []
    for which in ("start", "end"):
        X = np.array(equilibrium_at(robot.geometry, robot.setpoints[which]).pose)
        if n >= 6 and which == "end":
            X[3:5] = [0.04, -0.03]
        out.append(X)
    return out


@pytest.mark.parametrize("n", [4, 6, 8])
@pytest.mark.parametrize("counts", [0, 1024])
def test_c_matches_numpy(libs: dict[int, ctypes.CDLL], n: int, counts: int) -> None:
    geom = load_robot(ROBOTS[n]).geometry
    q = 0.0 if counts == 0 else encoder_quantum(counts, 0.05)
    for X in _poses(n):
        L = quantize(cable_lengths(geom, X), q)
        # the estimator starts it at the last estimate, near the answer; for 4 cables near the room's centre the
        # statics have a local minimum 7 mm away (test_c_says_when_it_is_stuck), so start within 5 mm there
        start = X + (0.005 if n < 6 else 0.03) * np.array([1.0, -0.7, 0.7, 0.7, -0.3, 0.7])
        status, Xc, tau, res = _c_fk(libs[n], geom, L, start)
        assert status == 0, (n, counts, X, res)
        ref = forward_kinematics(geom, L, near=start)[0]
        assert np.max(np.abs(Xc[:3] - ref.pose[:3])) < 1e-8
        assert np.max(np.abs(Xc[3:] - ref.pose[3:])) < 1e-8
        if n < 6:
            assert ref.tensions is not None
            np.testing.assert_allclose(tau, ref.tensions, rtol=1e-6)
        if counts == 0:
            assert np.max(np.abs(Xc - X)) < 1e-8


def test_c_refuses_non_finite(libs: dict[int, ctypes.CDLL]) -> None:
    geom = load_robot(ROBOTS[4]).geometry
    X = _poses(4)[0]
    L = cable_lengths(geom, X)
    L[1] = np.nan
    assert _c_fk(libs[4], geom, L, X)[0] == -1
    assert _c_fk(libs[4], geom, cable_lengths(geom, X), np.full(6, np.inf))[0] == -1


def test_c_says_when_it_is_stuck(libs: dict[int, ctypes.CDLL]) -> None:
    """From 3 cm off the level pose near the room's centre the 4-cable statics stall in a local minimum of the
    residual (NumPy's MINPACK does not converge from there either): C returns -1 with that residual, no pose."""
    geom = load_robot(ROBOTS[4]).geometry
    X = _poses(4)[1]
    start = X + 0.03 * np.array([1.0, -0.7, 0.7, 0.7, -0.3, 0.7])
    status, Xc, _, res = _c_fk(libs[4], geom, cable_lengths(geom, X), start)
    assert status == -1 and res > 1e-6


@pytest.mark.parametrize("n, size", [pytest.param(4, 5, marks=pytest.mark.slow), (6, 3), (8, 3)])
def test_c_matches_numpy_on_the_grid(libs: dict[int, ctypes.CDLL], n: int, size: int) -> None:
    """The README's forward-kinematics table, through the C path: on every pose of its grid
    (cdpr_cosim.analysis.fk_cli.grid_poses, the sizes the table uses), exact and quantized lengths (16384 and 1024
    counts per turn of a 0.05 m drum), started at the true pose as the table's NumPy solver is: the C pose is
    NumPy's to 1e-8 (so its error against the true pose is the table's), and exact lengths give the true pose.
    The 4-cable grid (132 static-equilibrium solutions in NumPy, about 80 s of CPU) is slow."""
    from cdpr_cosim.analysis.fk_cli import grid_poses

    geom = load_robot(ROBOTS[n]).geometry
    poses = grid_poses(geom, size)
    assert len(poses) == {4: 44, 6: 36, 8: 44}[n]  # the table's pose counts
    for counts in (0, 16384, 1024):
        q = 0.0 if counts == 0 else encoder_quantum(counts, 0.05)
        for X in poses:
            L = quantize(cable_lengths(geom, X), q)
            status, Xc, _, res = _c_fk(libs[n], geom, L, X)
            assert status == 0, (n, counts, X, res)
            ref = forward_kinematics(geom, L, near=X)[0]
            assert np.max(np.abs(Xc - ref.pose)) < 1e-8, (n, counts, X, Xc - ref.pose)
            if counts == 0:
                assert np.max(np.abs(Xc - X)) < 1e-8
