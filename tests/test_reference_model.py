"""Physics tests of the NumPy reference model (cdpr_cosim.model) on its own."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_cosim.model import (
    DEFAULT_PRESET,
    FMU_PARAMETER_NAMES,
    PRESET_NAMES,
    EquilibriumError,
    bias_vector,
    build_geometry,
    cable_lengths,
    decoupling,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    forward_dynamics,
    kinetic_energy,
    mass_matrix,
    potential_energy,
    preset,
    require_equilibrium,
    rk4_step,
    rotation,
    state_derivative,
    static_equilibrium,
    wrench_matrix,
)

CORNERS = np.array([[-0.25, -0.25, 0.0], [0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0]])
ANCHORS = np.array([[0.0, 0.0, 3.0], [5.0, 0.0, 3.0], [5.0, 5.0, 3.0], [0.0, 5.0, 3.0]])
COM_DEPTH = 14.0 / 30.0  # (10 kg * 0.2 m + 20 kg * 0.6 m) / 30 kg below the attachment plane


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(b: float) -> np.ndarray:
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(g: float) -> np.ndarray:
    c, s = math.cos(g), math.sin(g)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _quintic_point(s: float) -> np.ndarray:
    """The paper's path from (1, 1, 1) to (2, 2, 1.5) at normalized time s in [0, 1]."""
    q = 10 * s**3 - 15 * s**4 + 6 * s**5
    return np.array([1.0, 1.0, 1.0]) + q * np.array([1.0, 1.0, 0.5])


@pytest.fixture(scope="module")
def geom():
    return preset("crossed")


# ---------------------------------------------------------------------------------------------- geometry


def test_presets_reproduce_design_numbers():
    assert DEFAULT_PRESET == "crossed"
    assert set(PRESET_NAMES) == {"crossed", "radial"}
    for name, mapping in (("crossed", (0, 3, 2, 1)), ("radial", (0, 1, 2, 3))):
        g = preset(name)
        assert g.name == name
        assert g.mass == pytest.approx(30.0)
        np.testing.assert_allclose(g.anchors, ANCHORS)
        np.testing.assert_allclose(g.inertia, np.diag([1.275, 1.275, 5.0 / 12.0]), atol=1e-12)
        np.testing.assert_allclose(g.attach[:, 2], COM_DEPTH, atol=1e-12)
        assert g.attach[0, 2] == pytest.approx(0.46667, abs=1e-5)
        np.testing.assert_allclose(g.attach[:, :2], CORNERS[list(mapping), :2])
        assert g.g == 9.81 and g.tension_min == 1.0 and g.tension_max == 500.0
        assert g.tilt_max == pytest.approx(math.radians(30))
        np.testing.assert_allclose(g.room, [5, 5, 3])
    assert preset() == preset("crossed")
    assert preset("crossed") != preset("radial")
    assert hash(preset()) == hash(preset())


def test_unknown_preset_lists_valid_names():
    with pytest.raises(ValueError, match=r"crossed.*radial"):
        preset("nope")


def test_geometry_arrays_are_read_only(geom):
    for arr in (geom.anchors, geom.attach, geom.inertia, geom.room):
        with pytest.raises(ValueError):
            arr[0] = 1.0


def test_build_geometry_parallel_axis_against_point_mass_discretization():
    # A rectangular plate: compare with a fine point-mass discretization of plate + payload.
    g = build_geometry("t", ANCHORS, CORNERS * [1.6, 1.0, 1.0], (1, 2, 3, 4), 7.0, 0.1, (0.8, 0.5), 3.0, 0.3)
    n = 400
    xs = (np.arange(n) + 0.5) / n * 0.8 - 0.4
    ys = (np.arange(n) + 0.5) / n * 0.5 - 0.25
    px, py = np.meshgrid(xs, ys)
    pts = np.column_stack([px.ravel(), py.ravel(), np.full(px.size, -0.1)])
    masses = np.full(len(pts), 7.0 / len(pts))
    pts = np.vstack([pts, [0.0, 0.0, -0.4]])
    masses = np.append(masses, 3.0)
    com = masses @ pts / masses.sum()
    rel = pts - com
    inertia = np.einsum("k,kij->ij", masses, np.einsum("ki,ki->k", rel, rel)[:, None, None] * np.eye(3))
    inertia -= np.einsum("k,ki,kj->ij", masses, rel, rel)
    np.testing.assert_allclose(g.inertia, inertia, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(g.attach, CORNERS * [1.6, 1.0, 1.0] - com, atol=1e-12)
    with pytest.raises(ValueError, match="permutation"):
        build_geometry("t", ANCHORS, CORNERS, (0, 3, 2, 1), 10.0, 0.2, 0.5, 20.0, 0.4)


def test_fmu_parameters_contract(geom):
    params = geom.fmu_parameters()
    assert tuple(params) == FMU_PARAMETER_NAMES
    assert len(FMU_PARAMETER_NAMES) == 12 + 12 + 1 + 6 + 1
    assert params["anchor[2].x"] == 5.0 and params["anchor[4].y"] == 5.0 and params["anchor[1].z"] == 3.0
    assert params["attach[2].x"] == -0.25 and params["attach[2].y"] == 0.25  # crossed: cable 2 -> c4
    assert params["attach[3].z"] == pytest.approx(COM_DEPTH)
    assert params["mass"] == 30.0 and params["g"] == 9.81
    assert params["inertia.xx"] == pytest.approx(1.275) and params["inertia.xy"] == 0.0
    assert geom.with_parameters(params) == geom
    g2 = geom.with_parameters({"mass": 31.0, "inertia.xz": 0.01, "attach[1].x": -0.3, "g": 9.8})
    assert g2.mass == 31.0 and g2.g == 9.8 and g2.attach[0, 0] == -0.3
    assert g2.inertia[0, 2] == g2.inertia[2, 0] == 0.01
    assert g2.fmu_parameters()["inertia.xz"] == 0.01
    assert geom.mass == 30.0  # the original is untouched
    with pytest.raises(ValueError, match=r"inertia\.qq"):
        geom.with_parameters({"inertia.qq": 1.0})


# -------------------------------------------------------------------------------------------- kinematics


def test_rotation_orthonormal_and_zyx_order():
    rng = np.random.default_rng(1)
    for theta in rng.uniform(-3, 3, size=(20, 3)):
        R = rotation(theta)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(R, _rz(theta[2]) @ _ry(theta[1]) @ _rx(theta[0]), atol=1e-15)


def test_euler_rate_matrix_from_finite_differences_of_R():
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(10):
        theta = rng.uniform(-1.2, 1.2, 3)
        thd = rng.uniform(-2, 2, 3)
        Rdot = (rotation(theta + h * thd) - rotation(theta - h * thd)) / (2 * h)
        W = Rdot @ rotation(theta).T  # omega_skew
        np.testing.assert_allclose(W, -W.T, atol=1e-8)
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(euler_rate_matrix(theta) @ thd, omega, atol=1e-8)


def test_euler_rate_matrix_dot_from_finite_differences():
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(10):
        theta = rng.uniform(-1.2, 1.2, 3)
        thd = rng.uniform(-2, 2, 3)
        fd = (euler_rate_matrix(theta + h * thd) - euler_rate_matrix(theta - h * thd)) / (2 * h)
        np.testing.assert_allclose(euler_rate_matrix_dot(theta, thd), fd, atol=1e-8)


def test_wrench_matrix_against_independent_computation(geom):
    rng = np.random.default_rng(4)
    for _ in range(10):
        X = np.concatenate([rng.uniform([0.5, 0.5, 0.5], [4.5, 4.5, 2.0]), rng.uniform(-0.5, 0.5, 3)])
        R = _rz(X[5]) @ _ry(X[4]) @ _rx(X[3])
        JT = wrench_matrix(geom, X)
        assert JT.shape == (6, 4)
        units, lengths = [], []
        for i in range(4):
            rb = R @ geom.attach[i]
            d = geom.anchors[i] - (X[:3] + rb)
            lengths.append(np.linalg.norm(d))
            u = d / lengths[-1]
            units.append(u)
            np.testing.assert_allclose(JT[:3, i], u, atol=1e-15)
            np.testing.assert_allclose(JT[3:, i], np.cross(rb, u), atol=1e-15)
        np.testing.assert_allclose(JT[:3] @ np.ones(4), np.sum(units, axis=0), atol=1e-14)
        np.testing.assert_allclose(cable_lengths(geom, X), lengths, atol=1e-14)


def test_cable_length_rates_are_minus_wrench_transpose_times_twist(geom):
    # Virtual work: dL_i/dt = -[u_i ; (R b_i) x u_i] . [p_dot ; omega].
    X = np.array([1.2, 2.1, 1.1, 0.2, -0.3, 0.4])
    Xd = np.array([0.3, -0.2, 0.1, 0.5, -0.4, 0.7])
    h = 1e-6
    fd = (cable_lengths(geom, X + h * Xd) - cable_lengths(geom, X - h * Xd)) / (2 * h)
    twist = np.concatenate([Xd[:3], euler_rate_matrix(X[3:]) @ Xd[3:]])
    np.testing.assert_allclose(fd, -wrench_matrix(geom, X).T @ twist, atol=1e-8)


# ---------------------------------------------------------------------------------------------- dynamics


def test_free_fall(geom):
    for X in (np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]), np.array([2.0, 3.0, 1.5, 0.3, -0.2, 1.0])):
        Xdd = forward_dynamics(geom, X, np.zeros(6), np.zeros(4))
        np.testing.assert_allclose(Xdd, [0, 0, -9.81, 0, 0, 0])
        sd = state_derivative(geom, np.concatenate([X, np.zeros(6)]), np.zeros(4))
        np.testing.assert_allclose(sd, [0] * 6 + [0, 0, -9.81, 0, 0, 0])


def test_equation_of_motion_and_decoupling_consistent(geom):
    X = np.array([1.5, 2.0, 1.2, 0.1, -0.2, 0.3])
    Xd = np.array([0.1, -0.3, 0.2, 0.4, -0.1, 0.6])
    tau = np.array([120.0, 80.0, 60.0, 90.0])
    Xdd = forward_dynamics(geom, X, Xd, tau)
    M = mass_matrix(geom, X)
    np.testing.assert_allclose(M @ Xdd + bias_vector(geom, X, Xd), wrench_matrix(geom, X) @ tau, atol=1e-12)
    R = rotation(X[3:])
    I_P = R @ geom.inertia @ R.T
    np.testing.assert_allclose(M[:3, :3], 30.0 * np.eye(3))
    np.testing.assert_allclose(M[3:, 3:], I_P @ euler_rate_matrix(X[3:]), atol=1e-15)
    A, f = decoupling(geom, X, Xd)
    np.testing.assert_allclose(f + A @ tau, Xdd[[0, 1, 2, 5]], atol=1e-12)
    # Negative tensions push in forward_dynamics but are clamped to zero in state_derivative.
    state = np.concatenate([X, Xd])
    neg = np.array([120.0, -50.0, 60.0, 90.0])
    clamped = forward_dynamics(geom, X, Xd, [120.0, 0.0, 60.0, 90.0])
    np.testing.assert_allclose(state_derivative(geom, state, neg)[6:], clamped)
    assert not np.allclose(forward_dynamics(geom, X, Xd, neg), clamped)


def test_forward_dynamics_solves_equation_of_motion_at_random_states(geom):
    rng = np.random.default_rng(5)
    for _ in range(50):
        X = np.concatenate([rng.uniform([0.5, 0.5, 0.3], [4.5, 4.5, 2.0]), rng.uniform(-1.0, 1.0, 3)])
        Xd = rng.uniform(-2.0, 2.0, 6)
        tau = rng.uniform(-100.0, 400.0, 4)
        rhs = wrench_matrix(geom, X) @ tau - bias_vector(geom, X, Xd)
        np.testing.assert_allclose(
            forward_dynamics(geom, X, Xd, tau),
            np.linalg.solve(mass_matrix(geom, X), rhs),
            rtol=1e-12,
            atol=1e-12,
        )


@pytest.mark.parametrize("name", ["crossed", "radial"])
def test_level_poses_have_rank_deficient_wrench_matrix(name):
    # With gamma = 0 and the platform level, cables 1, 3 and cables 2, 4 are coplanar pairs: rank 3,
    # and the decoupling matrix is singular (for both presets).
    g = preset(name)
    X = np.array([1.3, 2.2, 1.1, 0.0, 0.0, 0.0])
    sv = np.linalg.svd(wrench_matrix(g, X), compute_uv=False)
    assert sv[3] < 1e-12 * sv[0]
    assert np.linalg.cond(decoupling(g, X, np.zeros(6))[0]) > 1e12


def test_torque_free_tumbling_conserves_kinetic_energy(geom):
    g0 = geom.with_parameters({"g": 0.0, "inertia.xy": 0.05, "inertia.yz": -0.03})  # asymmetric body
    state = np.array([2.0, 2.0, 1.0, 0.1, -0.2, 0.3, 0.2, -0.1, 0.05, 1.5, -1.0, 2.0])
    ke0 = kinetic_energy(g0, state[:6], state[6:])
    R = rotation(state[3:6])
    L0 = R @ g0.inertia @ R.T @ (euler_rate_matrix(state[3:6]) @ state[9:])
    worst = 0.0
    for _ in range(1000):
        state = rk4_step(g0, state, np.zeros(4), 1e-3)
        worst = max(worst, abs(kinetic_energy(g0, state[:6], state[6:]) / ke0 - 1.0))
    assert abs(state[4]) < 1.2  # stayed away from the Euler-angle singularity
    assert worst < 1e-8
    R = rotation(state[3:6])
    L1 = R @ g0.inertia @ R.T @ (euler_rate_matrix(state[3:6]) @ state[9:])
    np.testing.assert_allclose(L1, L0, rtol=1e-8, atol=1e-10)  # angular momentum about the CoM
    np.testing.assert_allclose(state[:3], [2.2, 1.9, 1.05], atol=1e-12)  # uniform translation


def test_energy_balance_with_constant_tensions(geom):
    eq = static_equilibrium(geom, 2.0, 2.0, 1.2)
    tau = eq.tensions * np.array([1.05, 0.95, 1.1, 0.97])  # off-equilibrium: the platform moves
    state = np.concatenate([eq.pose, np.zeros(6)])
    L0 = cable_lengths(geom, state[:6])
    e0 = kinetic_energy(geom, state[:6], state[6:]) + potential_energy(geom, state[:6])
    h, n = 1e-3, 1000

    def power(s):  # sum_i tau_i (-dL_i/dt)
        twist = np.concatenate([s[6:9], euler_rate_matrix(s[3:6]) @ s[9:]])
        return float(tau @ (wrench_matrix(geom, s[:6]).T @ twist))

    p = [power(state)]
    for _ in range(n):
        state = rk4_step(geom, state, tau, h)
        p.append(power(state))
    p = np.array(p)
    work = h / 3.0 * (p[0] + p[-1] + 4 * p[1:-1:2].sum() + 2 * p[2:-1:2].sum())  # Simpson
    e1 = kinetic_energy(geom, state[:6], state[6:]) + potential_energy(geom, state[:6])
    assert np.linalg.norm(state[:3] - eq.pose[:3]) > 0.05  # it really moved
    work_exact = float(tau @ (L0 - cable_lengths(geom, state[:6])))  # constant tensions
    assert work == pytest.approx(work_exact, rel=1e-8)
    assert e1 - e0 == pytest.approx(work_exact, rel=1e-8)


# ------------------------------------------------------------------------------------------- equilibrium


def test_equilibrium_at_start_crossed(geom):
    eq = static_equilibrium(geom, 1.0, 1.0, 1.0)
    assert eq.feasible and eq.reason == "" and eq.unique
    assert eq.residual < 1e-10
    assert np.all(eq.tensions >= 1.0) and np.all(eq.tensions <= 500.0)
    np.testing.assert_allclose(eq.pose[[0, 1, 2, 5]], [1, 1, 1, 0])
    assert max(abs(eq.pose[3]), abs(eq.pose[4])) < math.radians(12.5)
    # Independent check of the balance, and the platform really does not accelerate.
    w = wrench_matrix(geom, eq.pose) @ eq.tensions
    np.testing.assert_allclose(w, [0, 0, 30 * 9.81, 0, 0, 0], atol=1e-10)
    assert np.max(np.abs(forward_dynamics(geom, eq.pose, np.zeros(6), eq.tensions))) < 1e-12
    assert require_equilibrium(geom, 1.0, 1.0, 1.0).tensions == pytest.approx(eq.tensions)


@pytest.mark.parametrize("s", [0.0, 0.2, 0.4, 0.5, 0.6, 0.8, 1.0])
def test_equilibrium_along_paper_path(geom, s):
    eq = static_equilibrium(geom, *_quintic_point(s))
    assert eq.feasible, eq.reason
    assert eq.residual < 1e-10
    assert eq.tensions.min() > 50.0 and eq.tensions.max() < 345.0
    assert max(abs(eq.pose[3]), abs(eq.pose[4])) < math.radians(12.5)


def test_equilibrium_with_yaw(geom):
    eq = static_equilibrium(geom, 2.0, 1.5, 1.3, gamma=0.2)
    assert eq.feasible, eq.reason
    assert eq.pose[5] == 0.2 and eq.residual < 1e-10


@pytest.mark.parametrize("xy", [1.0, 1.5, 2.0])
def test_radial_along_diagonal_infeasible(xy):
    g = preset("radial")
    eq = static_equilibrium(g, xy, xy, 1.0 + 0.5 * (xy - 1.0))
    assert not eq.feasible
    assert "cable 2" in eq.reason and "cable 4" in eq.reason and "below tension_min" in eq.reason
    assert eq.tensions[1] < 1.0 and eq.tensions[3] < 1.0
    assert eq.residual < 1e-10  # it is an equilibrium, only not one that cables can hold
    with pytest.raises(EquilibriumError, match="cable 2"):
        require_equilibrium(g, xy, xy, 1.0)


@pytest.mark.parametrize("pos", [(2.0, 2.0, 3.5), (-0.5, 2.0, 1.0), (2.0, 5.5, 1.0)])
def test_infeasible_outside_room(geom, pos):
    eq = static_equilibrium(geom, *pos)
    assert not eq.feasible
    assert "outside the room" in eq.reason
    with pytest.raises(EquilibriumError, match="outside the room"):
        require_equilibrium(geom, *pos)


def test_equilibrium_at_room_centre_is_degenerate(geom):
    # Level platform at the centre: the wrench matrix has rank 3, the tensions are not unique.
    eq = static_equilibrium(geom, 2.5, 2.5, 1.5)
    assert eq.feasible and not eq.unique
    assert abs(eq.pose[3]) < 1e-9 and abs(eq.pose[4]) < 1e-9
    assert eq.residual < 1e-10
