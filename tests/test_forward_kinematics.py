"""Forward kinematics (cdpr_cosim.model.forward_kinematics, the ``fk`` verb): the pose back from its own cable
lengths for the 4-, 6- and 8-cable robots (for 4 cables: the static equilibrium, its tensions too), the error of
quantized lengths within the linearized bound, one representation per orientation, the verb's refusals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cdpr_cosim import cli
from cdpr_cosim.model.dynamics import cable_lengths, rotation
from cdpr_cosim.model.equilibrium_n import equilibrium_at
from cdpr_cosim.model.forward_kinematics import (
    _length_jacobian,
    canonical_angles,
    encoder_quantum,
    forward_kinematics,
    quantize,
)
from cdpr_cosim.scenario.robot import load_robot

ROBOTS = {4: "robots/paper_crossed.toml", 6: "robots/robocrane_6.toml", 8: "robots/cogiro_8.toml"}


def _pose(n: int, which: str) -> np.ndarray:
    robot = load_robot(ROBOTS[n])
    eq = equilibrium_at(robot.geometry, robot.setpoints[which])
    assert eq.feasible
    X = np.array(eq.pose)
    if n >= 6 and which == "end":
        X[3:5] = [0.04, -0.03]  # a tilted pose: any pose has lengths for n >= 6
    return X


@pytest.mark.parametrize("n", [6, 8])
@pytest.mark.parametrize("which", ["start", "end"])
def test_fully_constrained_recovers_the_pose(n: int, which: str) -> None:
    geom = load_robot(ROBOTS[n]).geometry
    X = _pose(n, which)
    start = X + np.array([0.05, -0.04, 0.03, 0.02, -0.02, 0.03])  # not the answer
    sols = forward_kinematics(geom, cable_lengths(geom, X), near=start)
    assert sols and np.max(np.abs(sols[0].pose - X)) < 1e-9
    assert sols[0].residual < 1e-10


@pytest.mark.parametrize("which", ["start", "end"])
def test_four_cables_give_the_static_equilibrium(which: str) -> None:
    geom = load_robot(ROBOTS[4]).geometry
    robot = load_robot(ROBOTS[4])
    eq = equilibrium_at(geom, robot.setpoints[which])
    X = np.array(eq.pose)
    sols = forward_kinematics(geom, cable_lengths(geom, X), near=X + 0.02)
    assert sols and np.max(np.abs(sols[0].pose - X)) < 1e-8
    assert sols[0].tensions is not None
    np.testing.assert_allclose(sols[0].tensions, eq.tensions, rtol=1e-7)


@pytest.mark.parametrize("n", [6, 8])
def test_quantized_lengths_within_the_linearized_bound(n: int) -> None:
    """|dX| <= |pinv(dL/dX)|_inf q / 2 to first order (the least-squares pose of lengths off by <= q / 2)."""
    geom = load_robot(ROBOTS[n]).geometry
    X = _pose(n, "end")
    q = encoder_quantum(1024, 0.05)
    Lq = quantize(cable_lengths(geom, X), q)
    assert np.max(np.abs(Lq - cable_lengths(geom, X))) <= q / 2 + 1e-15
    err = forward_kinematics(geom, Lq, near=X)[0].pose - X
    P = np.linalg.pinv(_length_jacobian(geom, X)[1])
    bound = np.sum(np.abs(P), axis=1) * q / 2
    assert np.all(np.abs(err) <= 1.05 * bound)
    assert np.max(np.abs(err[:3])) > 0.0  # quantization did move it


def test_canonical_angles_keep_the_rotation() -> None:
    for theta in ([0.3, 2.0, -1.0], [-2.5, -1.9, 3.0], [0.1, 0.2, 0.3]):
        c = canonical_angles(theta)
        assert abs(c[1]) <= math.pi / 2
        np.testing.assert_allclose(rotation(c), rotation(np.array(theta)), atol=1e-14)


def test_fk_verb(capsys: pytest.CaptureFixture[str]) -> None:
    geom = load_robot(ROBOTS[6]).geometry
    X = _pose(6, "start")
    L = cable_lengths(geom, X)
    assert cli.main(["fk", ROBOTS[6], "--lengths", *map(repr, L.tolist()), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    best = out["solutions"][0]["pose"]
    assert abs(best["x"] - X[0]) < 1e-9 and abs(best["z"] - X[2]) < 1e-9
    assert cli.main(["fk", ROBOTS[6], "--lengths", "1", "2"]) == 2
    assert "6 cables, got 2" in capsys.readouterr().err
    assert cli.main(["fk", ROBOTS[6]]) == 2
    assert cli.main(["fk", ROBOTS[6], "--lengths", *(["-1"] * 6)]) == 2


def test_fk_verb_lengths_no_pose_has(capsys: pytest.CaptureFixture[str]) -> None:
    """8 cables: lengths a pose has (quantized to 1024 counts on a 0.05 m drum) give it back within the quantum's
    reach; lengths no pose has (every cable 3 m in CoGiRo's hall) are no solution but one least-squares hint whose
    residual, recomputed from its pose, is the metres it says, and exit 1; a --tolerance above it accepts it."""
    geom = load_robot(ROBOTS[8]).geometry
    X = _pose(8, "start")
    L = quantize(cable_lengths(geom, X), encoder_quantum(1024, 0.05))
    assert cli.main(["fk", ROBOTS[8], "--lengths", *map(repr, L.tolist()), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["solutions"]) >= 1 and out["nearest_inconsistent"] is None
    assert abs(out["solutions"][0]["pose"]["z"] - X[2]) < 1e-3
    assert cli.main(["fk", ROBOTS[8], "--lengths", *(["3"] * 8)]) == 1
    text = capsys.readouterr().out
    assert "0 solution(s)" in text and "no pose has these lengths within --tolerance 0.001 m" in text
    assert cli.main(["fk", ROBOTS[8], "--lengths", *(["3"] * 8), "--json"]) == 1
    hint = json.loads(capsys.readouterr().out)["nearest_inconsistent"]
    pose = np.array([hint["pose"][k] for k in ("x", "y", "z", "alpha", "beta", "gamma")])
    resid = float(np.max(np.abs(cable_lengths(geom, pose) - 3.0)))
    assert resid > 1.0 and abs(resid - hint["residual_m"]) < 1e-9
    assert cli.main(["fk", ROBOTS[8], "--lengths", *(["3"] * 8), "--tolerance", str(2 * resid)]) == 0
    assert "no pose has" not in capsys.readouterr().out


def test_grid_table(capsys: pytest.CaptureFixture[str]) -> None:
    """The error table: exact lengths give the poses back; coarser counts give larger errors, within half a count
    times the pose's sensitivity (well under a millimetre at 1024 counts on a 0.05 m drum)."""
    assert cli.main(["fk", ROBOTS[6], "--grid", "--counts-per-turn", "0", "16384", "1024", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    exact, fine, coarse = rows
    assert exact["found"] == exact["poses"] > 10 and exact["pos_err_max_mm"] < 1e-6
    assert 0.0 < fine["pos_err_rms_mm"] < coarse["pos_err_rms_mm"] < 1.0
    assert cli.main(["fk", ROBOTS[6], "--grid", "--grid-size", "0"]) == 2
