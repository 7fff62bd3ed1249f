"""The controller's `condition_number` output and `singular` flag against NumPy, and the model core's
cdpr_condition_number4 (QR with column pivoting + Jacobi on R R^T) on matrices NumPy sees identically.

Through the controller FMU: random states in the workspace of the default and of random geometries, poses
crafted at 1e5..1e12, exactly singular poses (the cap), poses where two singular values coincide (the top
two, and the bottom two), and `singular` flipping exactly at max_condition_number. The FMU's decoupling
matrix is the C model's and differs from NumPy's by rounding, which moves the condition number by up to
~cond * |dA| / |A|; the tolerance below allows that, RTOL + K_FMU eps cond.

Directly (ctypes on the model core compiled with the project's flags): the same matrices as NumPy, so the
method's own accuracy shows: relative error <= 1e-12 for cond <= 1e4 and ~eps cond beyond, repeated and
clustered singular values, exact scale invariance, NaN / inf / zero / rank-deficient matrices (the cap).
"""

from __future__ import annotations

import ctypes
import math
from decimal import Decimal, localcontext
from pathlib import Path

import fmpy
import numpy as np
import pytest
from conftest import Instance, PlantFMU, random_geometry_overrides
from scipy.optimize import brentq
from scipy.stats import ortho_group

from cdpr_cosim.fmu.build import fmu_path
from cdpr_cosim.model import decoupling, preset
from cdpr_cosim.model.control_law import CONDITION_NUMBER_CAP, control_law
from cdpr_cosim.model.geometry import Geometry

CAP = 1e16
EPS = float(np.finfo(float).eps)
STATES = ("x", "y", "z", "alpha", "beta", "gamma", "vx", "vy", "vz", "dalpha", "dbeta", "dgamma")
RTOL = 1e-13  # FMU vs NumPy: rounding of a well-conditioned matrix ...
K_FMU = 12.0  # ... plus K_FMU eps cond for the C and NumPy decoupling matrices' difference (<= 6 seen)
CENTRE = (2.5, 2.5)  # of the 5 m x 5 m room: the presets are symmetric about the vertical axis there


def numpy_cond(A: np.ndarray) -> float:
    """2-norm condition number from NumPy's SVD, capped like the controller (inf and NaN -> the cap)."""
    sv = np.linalg.svd(A, compute_uv=False)
    cond = sv[0] / sv[-1] if sv[-1] > 0.0 else math.inf
    return cond if cond < CAP else CAP


def exact_cond(A: np.ndarray) -> float:
    """The condition number of the double matrix A to ~1e-40 relative (for cond < 1e10): A^T A formed exactly
    in 60-digit decimal arithmetic, its eigenvalues by cyclic Jacobi in that arithmetic. NumPy's SVD, like
    any double-precision method, is itself off by up to ~eps cond (1.5e-12 at cond 1e4 has been seen), so
    accuracy is judged against this. About 2 ms a matrix."""
    with localcontext() as ctx:
        ctx.prec = 60
        a = [[Decimal(float(x)) for x in row] for row in np.asarray(A)]
        h = [[sum(a[k][i] * a[k][j] for k in range(4)) for j in range(4)] for i in range(4)]
        norm2 = sum(h[i][j] ** 2 for i in range(4) for j in range(4))
        if norm2 == 0:
            return math.inf
        for _ in range(60):
            if sum(h[i][j] ** 2 for i in range(4) for j in range(4) if i != j) <= norm2 * Decimal(10) ** -100:
                break
            for p in range(3):
                for q in range(p + 1, 4):
                    if h[p][q] == 0:
                        continue
                    theta = (h[q][q] - h[p][p]) / (2 * h[p][q])
                    t = 1 / (abs(theta) + (theta * theta + 1).sqrt())
                    t = -t if theta < 0 else t
                    c = 1 / (t * t + 1).sqrt()
                    s = t * c
                    for k in range(4):
                        h[k][p], h[k][q] = c * h[k][p] - s * h[k][q], s * h[k][p] + c * h[k][q]
                    for k in range(4):
                        h[p][k], h[q][k] = c * h[p][k] - s * h[q][k], s * h[p][k] + c * h[q][k]
        w = sorted(h[i][i] for i in range(4))
        return math.inf if w[0] <= 0 else float((w[3] / w[0]).sqrt())


def fmu_tolerance(cond: float) -> float:
    return RTOL + K_FMU * EPS * cond


# ----------------------------------------------------------------------------------------------------------------
# The controller FMU
# ----------------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def controller(tmp_path_factory) -> PlantFMU:
    archive = Path(fmu_path("cdpr_controller"))
    return PlantFMU(archive, Path(fmpy.extract(str(archive), str(tmp_path_factory.mktemp("cdpr_controller")))))


class Probe:
    """An initialized controller instance: condition_number and singular at any state."""

    def __init__(self, controller: PlantFMU, parameters: dict[str, float] | None = None, name: str = "ctrl"):
        self.inst = Instance(controller, name=name).initialize(parameters or {})
        self.vr_singular = controller.vr["singular"]
        self.vr_saturated = controller.vr["saturated"]

    def __call__(self, state: np.ndarray) -> tuple[float, bool, bool]:
        self.inst.set(dict(zip(STATES, state, strict=True)))
        cond = float(self.inst.get(["condition_number"])[0])
        singular, saturated = self.inst.fmu.getBoolean([self.vr_singular, self.vr_saturated])
        return cond, bool(singular), bool(saturated)

    def free(self) -> None:
        self.inst.free()


@pytest.fixture
def probe(controller):
    created: list[Probe] = []

    def factory(parameters: dict[str, float] | None = None) -> Probe:
        p = Probe(controller, parameters, name=f"ctrl{len(created)}")
        created.append(p)
        return p

    yield factory
    for p in created:
        p.free()


def _random_state(rng: np.random.Generator) -> np.ndarray:
    """Position in the room away from the anchors, angles within +-30 deg, rates +-2 (A depends on the pose)."""
    pos = np.r_[rng.uniform(0.5, 4.5, 2), rng.uniform(0.3, 2.0)]
    angles = rng.uniform(-math.radians(30.0), math.radians(30.0), 3)
    return np.r_[pos, angles, rng.uniform(-2.0, 2.0, 6)]


def _reference(geom: Geometry, state: np.ndarray) -> float:
    return numpy_cond(decoupling(geom, state[:6], state[6:])[0])


def _check(probe: Probe, geom: Geometry, state: np.ndarray, max_cond: float = 1e6) -> tuple[float, float]:
    """FMU vs NumPy at one state; returns (relative error, NumPy's cond)."""
    cond, singular, saturated = probe(state)
    ref = _reference(geom, state)
    err = abs(cond - ref) / ref
    assert err <= fmu_tolerance(ref), (state.tolist(), cond, ref)
    if abs(ref / max_cond - 1.0) > 1e-6:  # away from the threshold both sides decide alike
        assert singular == (ref > max_cond), (state.tolist(), cond, ref)
    assert saturated or not singular
    return err, ref


def test_default_geometry_random_states_match_numpy(probe):
    geom = preset()
    p = probe()
    rng = np.random.default_rng(20261212)
    errs, conds = zip(*(_check(p, geom, _random_state(rng)) for _ in range(300)), strict=True)
    errs, conds = np.array(errs), np.array(conds)
    # the sample is meaningful: well- and ill-conditioned poses of the workspace
    assert conds.min() < 30.0 and conds.max() > 1e3
    # against the exact condition number of NumPy's decoupling matrix (so without NumPy's own SVD error, but
    # with the C and NumPy decoupling matrices' difference): no error above 1e-12 below cond 1e4
    rng = np.random.default_rng(20261212)
    for _ in range(60):
        state = _random_state(rng)
        exact = exact_cond(decoupling(geom, state[:6], state[6:])[0])
        assert abs(p(state)[0] - exact) / exact <= (1e-12 if exact <= 1e4 else 2.0 * K_FMU * EPS * exact)
    print(f"300 random states: cond {conds.min():.3g}..{conds.max():.3g}, max relative error {errs.max():.2e}, "
          f"max error / (eps cond) {(errs / (EPS * conds)).max():.2f}")


def test_random_geometries_random_states_match_numpy(probe):
    rng = np.random.default_rng(7)
    base = preset()
    worst = 0.0
    for _ in range(6):
        values = random_geometry_overrides(rng, base)
        geom = base.with_parameters(values)
        p = probe(values)
        for _ in range(40):
            err, ref = _check(p, geom, _random_state(rng))
            worst = max(worst, err / (EPS * ref))
    print(f"6 random geometries x 40 states: max error / (eps cond) {worst:.2f}")


@pytest.mark.parametrize("name", ["crossed", "radial"])
def test_near_singular_poses_1e5_to_1e12(probe, name):
    """crossed: centre, no tilt, small yaw gamma (cond ~ 0.028 / gamma); radial: centre, yaw 0.2, small roll
    alpha (cond ~ 40 / alpha^2). The FMU follows NumPy over seven decades and increases monotonically."""
    geom = preset(name)
    p = probe(geom.fmu_parameters())
    if name == "crossed":
        poses = [np.r_[CENTRE, 1.5, 0.0, 0.0, g] for g in np.logspace(-6.5, -13.7, 29)]
    else:
        poses = [np.r_[CENTRE, 1.5, a, 0.0, 0.2] for a in np.logspace(-1.7, -5.25, 29)]
    conds, refs = [], []
    for pose in poses:
        state = np.r_[pose, np.zeros(6)]
        cond, singular, _ = p(state)
        ref = _reference(geom, state)
        assert abs(cond - ref) / ref <= fmu_tolerance(ref), (pose.tolist(), cond, ref)
        assert singular == (ref > 1e6)
        conds.append(cond)
        refs.append(ref)
    assert refs[0] < 1e5 * 1.5 and 1e12 < refs[-1] < 1e14  # the family spans the range it is meant to
    assert all(np.isfinite(conds)) and max(conds) < CAP
    assert np.all(np.diff(conds) > 0.0), conds


@pytest.mark.parametrize(("name", "pose"), [
    ("crossed", (*CENTRE, 1.5, 0.0, 0.0, 0.0)),  # the centre without tilt or yaw: a cable mode acts on no output
    ("crossed", (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)),  # any untilted pose of the crossed preset (sigma_min ~ 1e-17)
    ("radial", (*CENTRE, 1.5, 0.0, 0.0, 0.3)),  # radial centre: also a repeated pair of singular values
    ("radial", (*CENTRE, 1.5, 0.0, 0.0, 0.0)),
])
def test_singular_poses_report_the_cap(probe, name, pose):
    geom = preset(name)
    p = probe(geom.fmu_parameters())
    state = np.r_[pose, np.zeros(6)]
    assert _reference(geom, state) == CAP  # NumPy: singular to working precision
    cond, singular, saturated = p(state)
    assert cond == CAP
    assert singular and saturated
    _, ref_cond, ref_saturated, ref_singular = control_law(geom, state[:6], state[6:], state[[0, 1, 2, 5]],
                                                           np.zeros(4), np.zeros(4))
    assert ref_cond == CONDITION_NUMBER_CAP == CAP and ref_singular and ref_saturated


def _crossing_pose(which: str) -> np.ndarray:
    """A pose of the crossed preset at the centre without tilt where two singular values of A coincide:
    A splits into an (x, y) block and a (z, gamma) block there (180-degree symmetry), whose singular values
    cross as the yaw (top pair) or the height (bottom pair, at yaw 1 rad) varies."""
    geom = preset("crossed")
    odd = np.array([[1.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, -1.0]]) / math.sqrt(2.0)
    even = np.abs(odd)

    def blocks(pose):
        A = decoupling(geom, np.asarray(pose, dtype=float), np.zeros(6))[0]
        return (np.linalg.svd(A[[0, 1]] @ odd.T, compute_uv=False),
                np.linalg.svd(A[[2, 3]] @ even.T, compute_uv=False))

    if which == "top":
        def f(g):
            o, e = blocks((*CENTRE, 1.5, 0.0, 0.0, g))
            return e[0] - o[0]
        g = brentq(f, 0.015, 0.035, xtol=1e-16, rtol=4 * EPS)
        return np.array([*CENTRE, 1.5, 0.0, 0.0, g])

    def h(z):
        o, e = blocks((*CENTRE, z, 0.0, 0.0, 1.0))
        return o[1] - e[1]
    z = brentq(h, 0.2, 0.3, xtol=1e-16, rtol=4 * EPS)
    return np.array([*CENTRE, z, 0.0, 0.0, 1.0])


@pytest.mark.parametrize("which", ["top", "bottom"])
def test_two_equal_singular_values(probe, which):
    geom = preset("crossed")
    p = probe(geom.fmu_parameters())
    pose = _crossing_pose(which)
    sv = np.linalg.svd(decoupling(geom, pose, np.zeros(6))[0], compute_uv=False)
    i = 0 if which == "top" else 2
    assert abs(sv[i] - sv[i + 1]) <= 1e-13 * sv[i]  # the precondition: a repeated pair
    assert sv[0] / sv[-1] < 100.0
    for offset in (0.0, 1e-9, -1e-9, 1e-6):  # at the crossing and just beside it
        state = np.r_[pose, np.zeros(6)]
        state[5 if which == "top" else 2] += offset
        cond, singular, _ = p(state)
        ref = _reference(geom, state)
        assert abs(cond - ref) / ref <= 1e-12, (which, offset, cond, ref)
        assert not singular


def test_singular_flips_exactly_at_max_condition_number(probe):
    geom = preset()
    state = np.r_[2.0, 2.0, 1.5, 0.05, -0.05, 0.0, np.zeros(6)]
    cond, singular, _ = probe()(state)  # max_condition_number = 1e6
    assert 500.0 < cond < 5000.0 and not singular
    assert abs(cond - _reference(geom, state)) / cond <= 1e-12
    for max_cond, expected in ((cond, False), (math.nextafter(cond, math.inf), False),
                               (math.nextafter(cond, 0.0), True), (0.5 * cond, True), (2.0 * cond, False)):
        c, singular, saturated = probe({"max_condition_number": max_cond})(state)
        assert c == cond  # the parameter does not change the number, only the decision
        assert singular is expected, (max_cond, cond)
        assert saturated or not expected
        ref_singular = control_law(geom, state[:6], state[6:], state[[0, 1, 2, 5]], np.zeros(4), np.zeros(4),
                                   max_condition_number=max_cond)[3]
        if max_cond != cond and abs(max_cond / cond - 1.0) > 1e-12:  # NumPy's cond differs in the last bits
            assert ref_singular is expected


# ----------------------------------------------------------------------------------------------------------------
# cdpr_condition_number4 itself, on exactly the matrices NumPy sees
# ----------------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cond4(model_core):
    """cdpr_condition_number4 from fmus/common/cdpr_condition.c, built with the FMUs' flags (symbols visible)."""
    f = model_core.cdpr_condition_number4
    f.restype = ctypes.c_double
    f.argtypes = [ctypes.POINTER(ctypes.c_double)]

    def call(A) -> float:
        a = np.ascontiguousarray(A, dtype=np.float64)
        assert a.shape == (4, 4)
        return f(a.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    return call


def _with_singular_values(rng: np.random.Generator, sv) -> np.ndarray:
    U = ortho_group.rvs(4, random_state=rng)
    V = ortho_group.rvs(4, random_state=rng)
    return U @ np.diag(np.asarray(sv, dtype=float)) @ V.T


def test_accuracy_on_random_matrices(cond4):
    """Random singular vectors, cond log-uniform in [1, 1e12]: against the exact value the error is <= 1e-12
    up to cond 1e4 and a few eps cond beyond (2.0 eps cond the most seen); NumPy is within its own error."""
    rng = np.random.default_rng(3)
    worst_low = worst_scaled = worst_numpy = 0.0
    for _ in range(300):
        c = 10.0 ** rng.uniform(0.0, 12.0)
        sv = np.r_[1.0, np.sort(10.0 ** rng.uniform(-math.log10(c), 0.0, 2))[::-1], 1.0 / c]
        A = _with_singular_values(rng, sv)
        exact = exact_cond(A)
        got = cond4(A)
        err = abs(got - exact) / exact
        if exact <= 1e4:
            worst_low = max(worst_low, err)
        worst_scaled = max(worst_scaled, err / (EPS * exact))
        worst_numpy = max(worst_numpy, abs(numpy_cond(A) - exact) / exact / (EPS * exact))
        assert abs(got - numpy_cond(A)) / exact <= 8.0 * EPS * exact + 1e-15
    assert worst_low <= 1e-12
    assert worst_scaled <= 4.0
    print(f"random matrices: max relative error {worst_low:.2e} (cond <= 1e4), max error / (eps cond) "
          f"{worst_scaled:.2f} (NumPy: {worst_numpy:.2f})")


def test_decoupling_matrices_same_input(cond4):
    """NumPy's decoupling matrices at 2 x 100 random poses, given to both: against the exact value
    cdpr_condition_number4 is within 1e-12 below cond 1e4 (NumPy's SVD is not always: 1.5e-12 seen)."""
    rng = np.random.default_rng(11)
    worst = worst_numpy = 0.0
    for name in ("crossed", "radial"):
        geom = preset(name)
        for _ in range(100):
            A = decoupling(geom, _random_state(rng)[:6], np.zeros(6))[0]
            exact = exact_cond(A)
            err = abs(cond4(A) - exact) / exact
            assert err <= 1e-12 if exact <= 1e4 else err <= 2.0 * EPS * exact, (name, exact, err)
            assert abs(cond4(A) - numpy_cond(A)) / exact <= 4.0 * EPS * exact + 1e-15
            worst = max(worst, err / (EPS * exact))
            worst_numpy = max(worst_numpy, abs(numpy_cond(A) - exact) / exact / (EPS * exact))
    print(f"decoupling matrices, same input: max error / (eps cond) {worst:.2f} (NumPy: {worst_numpy:.2f})")


@pytest.mark.parametrize("side", ["rows", "columns"])
def test_graded_matrices(cond4, side):
    """Rows (or columns) scaled over twelve decades: the QR is of A^T, so row scaling is what its backward
    error, relative to each row, ignores; without the column pivoting rows graded this way lose everything."""
    rng = np.random.default_rng(12 if side == "rows" else 13)
    worst = 0.0
    for _ in range(60):
        D = np.diag(10.0 ** rng.uniform(-6.0, 6.0, 4))
        B = rng.standard_normal((4, 4))
        A = D @ B if side == "rows" else B @ D
        exact = exact_cond(A)
        if exact > 1e15:
            continue
        err = abs(cond4(A) - exact) / exact
        worst = max(worst, err / (EPS * exact))
        assert err <= 4.0 * EPS * exact, (side, exact, err)
    print(f"graded {side}: max error / (eps cond) {worst:.2f}")


@pytest.mark.parametrize("pattern", [
    (1.0, 1.0, 1.0, 1.0), (1.0, 1.0, 1.0, 1e-3), (1.0, 1e-3, 1e-3, 1e-3), (1.0, 1.0, 1e-6, 1e-6),
    (1.0, 0.5, 0.5, 1e-4), (1.0, 1.0 - 1e-9, 1e-5 * (1.0 + 1e-9), 1e-5), (1.0, 1e-4, 1e-4 * (1.0 + 1e-12), 1e-8),
])
def test_repeated_and_clustered_singular_values(cond4, pattern):
    rng = np.random.default_rng(len(pattern) + int(1e3 * sum(pattern)))
    expected = pattern[0] / pattern[-1]
    for _ in range(20):
        A = _with_singular_values(rng, pattern)
        ref = numpy_cond(A)
        got = cond4(A)
        assert abs(got - ref) / ref <= max(1e-12, 8.0 * EPS * ref), (pattern, got, ref)
        assert abs(got - expected) / expected <= max(1e-12, 8.0 * EPS * expected)


def test_exact_cases(cond4):
    assert cond4(np.eye(4)) == 1.0
    assert cond4(np.diag([1.0, 2.0, 3.0, 4.0])) == 4.0
    assert cond4(np.diag([-1.0, 2.0, -3.0, 4.0])[[2, 0, 3, 1]]) == 4.0  # a signed permutation of it
    assert cond4(np.diag([1.0, 1.0, 1.0, 1e-8])) == pytest.approx(1e8, rel=4 * EPS)
    assert cond4(np.diag([1.0, 1.0, 1.0, 1e-15])) == pytest.approx(1e15, rel=4 * EPS)
    assert cond4(np.diag([1.0, 1e-17, 3.0, 4.0])) == CAP  # above the cap
    rng = np.random.default_rng(5)
    for _ in range(10):
        Q = ortho_group.rvs(4, random_state=rng)
        assert abs(cond4(Q) - 1.0) <= 8 * EPS


def test_scale_invariance_is_exact(cond4):
    """Powers of two scale every operation exactly, and far-out norms are rescaled by a power of two: the
    result does not depend on the scale at all, from 2^-1000 (entries ~1e-303) to 2^1000."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        A = _with_singular_values(rng, [1.0, 0.3, 0.1, 10.0 ** rng.uniform(-8.0, -1.0)])
        base = cond4(A)
        for k in (-1000, -700, -400, -170, -60, 60, 170, 400, 700, 1000):
            assert cond4(np.ldexp(A, k)) == base, k
    # subnormal entries only (the smallest double is 2^-1074), and entries near the largest double
    assert cond4(np.ldexp(np.diag([8.0, 4.0, 2.0, 1.0]), -1074)) == 8.0
    assert cond4(np.ldexp(np.eye(4), -1074)) == 1.0
    assert cond4(np.diag([1.7e308, -1.7e308, 1.7e308, 1.7e300])) == pytest.approx(1e8, rel=4 * EPS)


def test_non_finite_zero_and_rank_deficient_matrices_give_the_cap(cond4):
    rng = np.random.default_rng(9)
    A = rng.standard_normal((4, 4))
    for bad in (math.nan, math.inf, -math.inf):
        for i, j in ((0, 0), (3, 2), (1, 3)):
            B = A.copy()
            B[i, j] = bad
            assert cond4(B) == CAP, (bad, i, j)
    assert cond4(np.zeros((4, 4))) == CAP
    assert cond4(np.ones((4, 4))) == CAP
    B = A.copy()
    B[:, 2] = 0.0
    assert cond4(B) == CAP  # a zero column
    B = A.copy()
    B[1] = 0.0
    assert cond4(B) == CAP  # a zero row
    # numerically rank-deficient: NumPy finds cond > 1e15 too; never below that, never inf or NaN
    for rank in (1, 2, 3):
        for _ in range(10):
            M = rng.standard_normal((4, rank)) @ rng.standard_normal((rank, 4))
            got = cond4(M)
            assert 1e15 <= got <= CAP and numpy_cond(M) >= 1e15, (rank, got)


def test_monotone_and_capped_up_to_singular(cond4):
    rng = np.random.default_rng(10)
    U = ortho_group.rvs(4, random_state=rng)
    V = ortho_group.rvs(4, random_state=rng)
    prev = 0.0
    for e in np.logspace(0, -20, 81):
        got = cond4(U @ np.diag([1.0, 0.5, 0.3, e * 0.3]) @ V.T)
        assert math.isfinite(got) and got <= CAP
        assert got >= prev  # non-decreasing as the matrix approaches singularity
        prev = got
    assert prev == CAP
