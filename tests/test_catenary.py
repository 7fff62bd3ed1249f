"""The elastic catenary of one cable (cdpr_cosim/model/catenary.py and its C twin fmus/common/cdpr_catenary.c).

(1) C and Python agree over a grid of spans, heights, lengths, stiffnesses and densities (sagging and taut);
(2) the solutions satisfy Irvine's closure equations, and match independent references: the inextensible
catenary's closed form y = a cosh(x / a) (level and inclined spans), the parabolic sag w DX^2 / (8 H) with its
leading error term, the stretched length and the sag by quadrature and by sampling the curve;
(3) the limits w -> 0 (the straight elastic cable, or for a slack cable the zero-force limit shape) and
EA -> infinity (the inextensible catenary), with first-order convergence asserted over decades;
(4) CoGiRo's eight cables at its start set point with 4 mm steel wire rope;
(5) every bad input gives its documented error (Python, C status, CLI exit status 2 and one line).
The C source is compiled here into a small shared library (the FMUs' flags) and called with ctypes.
"""

from __future__ import annotations

import ctypes
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq, minimize_scalar

from cdpr_cosim.cli import main
from cdpr_cosim.model.catenary import (
    CatenaryError,
    CatenaryResult,
    closure,
    closure_jacobian,
    rest_length_for_tension,
    solve_catenary,
)

ROOT = Path(__file__).resolve().parent.parent
FIELDS = ("H", "V_lower", "V_upper", "T_lower", "T_upper", "stretched_length", "sag", "sag_x")
#: C status -> the parameter Python names (cdpr_catenary.h)
STATUS_PARAMETER = {1: "span", 2: "height", 3: "rest_length", 4: "stiffness", 5: "linear_density", 6: "gravity",
                    7: "solver", 8: "solver"}
#: 4 mm steel wire rope (a 6x19 / 7x19 class rope): mass about 0.06-0.07 kg/m, metallic area about 8 mm^2 and a
#: rope modulus about 100-130 GPa, EA about 0.8-1.0e6 N. Representative catalogue figures, not one datasheet's.
STEEL_RHO = 0.07  # [kg/m]
STEEL_EA = 1.0e6  # [N]


class Result(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in FIELDS] + [("iterations", ctypes.c_int)]


@pytest.fixture(scope="module")
def clib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """fmus/common/cdpr_catenary.c alone, compiled with the FMUs' flags (-std=c99 -Wall -Wextra -Werror ...)."""
    from cdpr_cosim.fmu.build import CFLAGS, compiler

    out = tmp_path_factory.mktemp("catenary") / "libcdpr_catenary.so"
    flags = [f for f in CFLAGS if f != "-fvisibility=hidden"]
    subprocess.run([compiler(), *flags, str(ROOT / "fmus" / "common" / "cdpr_catenary.c"), "-lm", "-o", str(out)],
                   check=True, capture_output=True, text=True)
    lib = ctypes.CDLL(str(out))
    lib.cdpr_catenary_solve.argtypes = [ctypes.c_double] * 6 + [ctypes.POINTER(ctypes.c_double),
                                                                 ctypes.POINTER(Result)]
    lib.cdpr_catenary_solve.restype = ctypes.c_int
    lib.cdpr_catenary_forces.argtypes = lib.cdpr_catenary_solve.argtypes
    lib.cdpr_catenary_forces.restype = ctypes.c_int
    lib.cdpr_catenary_status_message.restype = ctypes.c_char_p
    return lib


def c_solve(lib: ctypes.CDLL, *args: float, warm: tuple[float, float] | None = None) -> tuple[int, Result]:
    out = Result()
    w = (ctypes.c_double * 2)(*warm) if warm is not None else None
    status = lib.cdpr_catenary_solve(*(float(a) for a in args), w, ctypes.byref(out))
    return status, out


def grid() -> list[tuple[float, float, float, float, float]]:
    """(DX, DZ, L0, EA, rho): taut (L0 below the chord), nearly straight and sagging cables, vertical ones."""
    cases = []
    for DX in (0.0, 0.5, 3.0, 10.0, 40.0):
        for DZ in (-20.0, -3.0, 0.0, 2.0, 15.0):
            C = math.hypot(DX, DZ)
            for k in ((0.98, 0.999, 1.0, 1.001, 1.05, 1.5, 3.0) if C > 0 else (1.0, 5.0)):
                for EA in (1e3, 1e6, 1e10):
                    for rho in (0.0, 0.07, 2.0):
                        cases.append((DX, DZ, (C if C > 0 else 1.0) * k, EA, rho))
    return cases


def _close(a: float, b: float, scale: float, rel: float) -> bool:
    return abs(a - b) <= rel * max(abs(a), abs(b), scale)


def test_c_and_python_agree(clib: ctypes.CDLL) -> None:
    worst, sagging, taut = 0.0, 0, 0
    for case in grid():
        DX, DZ, L0, EA, rho = case
        py = solve_catenary(*case)
        status, c = c_solve(clib, *case, 9.81)
        assert status == 0, (case, clib.cdpr_catenary_status_message(status))
        force = max(py.T_lower, py.T_upper, 9.81 * rho * L0, 1e-300)
        for name in FIELDS:
            scale = force if name[0] in "HVT" else L0
            a, b = getattr(py, name), getattr(c, name)
            assert _close(a, b, scale, 1e-10), (case, name, a, b)
            worst = max(worst, abs(a - b) / max(abs(a), abs(b), scale))
        assert c.iterations == py.iterations, case
        sagging += py.sag > 1e-3 * L0
        taut += L0 < math.hypot(DX, DZ)
        if DX > 0 and rho > 0:  # the warm start from the solution: the same solution in 0 or 1 iterations
            status, cw = c_solve(clib, *case, 9.81, warm=(py.H, py.V_lower))
            pw = solve_catenary(*case, warm=(py.H, py.V_lower))
            assert status == 0 and pw.iterations <= 1 and cw.iterations == pw.iterations, case
            assert _close(cw.H, pw.H, force, 1e-10) and _close(cw.V_lower, pw.V_lower, force, 1e-10), case
            # against the cold start: within what the closure tolerance pins down, its residual (~1e-13 of the
            # lengths) times the forces' sensitivity EA / L0 to it (a stiff, nearly straight cable)
            kappa = EA * (L0 + DX + abs(DZ)) / (L0 * force)
            for name in ("H", "V_lower"):
                assert _close(getattr(pw, name), getattr(py, name), force, 1e-10 + 1e-12 * kappa), case
    print(f"\nC vs Python over {len(grid())} cases ({sagging} sagging, {taut} taut): largest relative "
          f"difference {worst:.2e}")
    assert sagging > 300 and taut > 200  # the grid covers both regimes


def test_closure_equations_and_curve() -> None:
    """Irvine's two closure equations to 1e-10 m; the stretched length by quadrature of T(s); the sag by maximizing
    the curve's distance below the chord numerically - both independent of the solver's closed forms."""
    checked = 0
    for DX, DZ, L0, EA, rho in grid():
        if DX > 0.0 and rho > 0.0:
            _check_curve(DX, DZ, L0, EA, rho)
            checked += 1
    assert checked > 800


def _check_curve(DX: float, DZ: float, L0: float, EA: float, rho: float) -> None:
    r = solve_catenary(DX, DZ, L0, EA, rho)
    w = rho * 9.81
    x, z = closure(r.H, r.V_lower, L0, EA, w)
    assert abs(x - DX) <= 1e-10 and abs(z - DZ) <= 1e-10, (DX, DZ, L0, EA, rho, x - DX, z - DZ)
    assert abs(r.V_upper - r.V_lower - w * L0) <= 4e-16 * max(abs(r.V_lower), abs(r.V_upper))  # V_l + w L0
    low = -r.V_lower / w  # the lowest point (T = H there: a sharp bend of T(s) when H is small)
    integral = quad(lambda s: math.hypot(r.H, r.V_lower + w * s), 0.0, L0, epsabs=0, epsrel=1e-13, limit=200,
                    points=[low] if 0.0 < low < L0 else None)[0]
    assert r.stretched_length == pytest.approx(L0 + integral / EA, rel=1e-11)

    def below(si: float) -> float:  # the curve's vertical distance below the chord at arc length si
        x, z = closure(r.H, r.V_lower, L0, EA, w, si)
        return DZ / DX * x - z

    samples = np.linspace(0.0, L0, 101)
    k = int(np.argmax([below(si) for si in samples]))
    best = minimize_scalar(lambda si: -below(si), bounds=(samples[max(k - 1, 0)], samples[min(k + 1, 100)]),
                           method="bounded", options={"xatol": 1e-10 * L0})
    assert -best.fun == pytest.approx(r.sag, rel=1e-8, abs=1e-11 * L0), (DX, DZ, L0, EA, rho)


@pytest.mark.parametrize("H, V, L0, EA, w", [(10.0, -3.0, 12.0, 1e4, 2.0), (10.0, 5.0, 12.0, 1e4, 2.0),
                                            (0.3, -40.0, 30.0, 1e3, 3.0), (500.0, 0.0, 9.0, 1e6, 1e-9),
                                            (2.0, -1.0, 10.0, 1e6, 0.2)])
def test_jacobian(H: float, V: float, L0: float, EA: float, w: float) -> None:
    """Newton's analytic Jacobian against central differences of the closure (same, opposite and zero signs of
    V at the two ends; a nearly weightless cable)."""
    J = closure_jacobian(H, V, L0, EA, w)
    for k, (dH, dV) in enumerate(((1e-5 * H, 0.0), (0.0, 1e-5 * max(H, abs(V))))):
        plus, minus = closure(H + dH, V + dV, L0, EA, w), closure(H - dH, V - dV, L0, EA, w)
        step = dH + dV
        for i in range(2):
            fd = (plus[i] - minus[i]) / (2 * step)
            assert J[i][k] == pytest.approx(fd, rel=1e-6, abs=1e-9 * L0 / max(H, abs(V))), (i, k)


@pytest.mark.parametrize("L0, DX0, DZ0, gain", [(12.0, 10.0, 4.0, 0.75), (9.653, 9.0, 3.5, None)])
def test_warm_start_along_a_path(clib: ctypes.CDLL, L0: float, DX0: float, DZ0: float, gain: float | None) -> None:
    """A cable whose end moves in 1 mm steps (as the plant will call it), warm-started from the previous step's
    solution: the same cable as from the initial guess, in C and Python alike. A sagging cable converges in
    fewer iterations; a taut steel one (EA 1e6 N) does not gain: 1 mm changes its tension by EA 1e-3 / L0 ~ 100 N,
    which the guess's straight elastic term already predicts. A garbage warm start is ignored."""
    warm, cold_its, warm_its = None, 0, 0
    for k in range(50):
        DX, DZ = DX0 + 1e-3 * k, DZ0 - 5e-4 * k
        cold = solve_catenary(DX, DZ, L0, 1e6, 0.07)
        hot = solve_catenary(DX, DZ, L0, 1e6, 0.07, warm=warm)
        status, c_hot = c_solve(clib, DX, DZ, L0, 1e6, 0.07, 9.81, warm=warm)
        assert status == 0 and c_hot.iterations == hot.iterations and c_hot.H == hot.H
        assert hot.H == pytest.approx(cold.H, rel=1e-9) and hot.V_lower == pytest.approx(cold.V_lower, rel=1e-9)
        cold_its, warm_its = cold_its + cold.iterations, warm_its + hot.iterations
        warm = (hot.H, hot.V_lower)
    print(f"\nL0 {L0} m, 50 steps of 1 mm: {cold_its} iterations cold, {warm_its} warm")
    if gain is not None:
        assert warm_its < gain * cold_its
    assert warm_its <= cold_its
    garbage = solve_catenary(DX0, DZ0, L0, 1e6, 0.07, warm=(1e-6, 1e6))
    assert garbage.iterations == solve_catenary(DX0, DZ0, L0, 1e6, 0.07).iterations


def _inextensible(DX: float, DZ: float, L: float, w: float) -> tuple[float, float, float]:
    """The inextensible catenary z = a cosh(x / a) + const through (0, 0) and (DX, DZ) of length L: (H, V_lower,
    sag). sqrt(L^2 - DZ^2) = 2 a sinh(DX / 2a); sinh(m) = DZ / (2 a sinh(DX / 2a)), the ends at x / a = m -+
    DX / 2a; the sag where the slope is DZ / DX."""
    chord = math.sqrt(L * L - DZ * DZ)
    u = brentq(lambda u: math.sinh(u) / u - chord / DX, 1e-12, 50.0, xtol=1e-15, rtol=1e-15)  # u = DX / 2a
    a = DX / (2.0 * u)
    m = math.asinh(DZ / (2.0 * a * math.sinh(u)))
    xa = a * (m - u)  # the lower end's abscissa in the catenary's own frame
    xs = a * math.asinh(DZ / DX)  # where the slope equals the chord's
    sag = DZ / DX * (xs - xa) - a * (math.cosh(xs / a) - math.cosh(xa / a))
    return w * a, w * a * math.sinh(m - u), sag


@pytest.mark.parametrize("DX, DZ, L", [(10.0, 0.0, 12.0), (10.0, 4.0, 12.0), (6.0, -5.0, 20.0), (30.0, 2.0, 30.5)])
def test_inextensible_closed_form(DX: float, DZ: float, L: float) -> None:
    """A very stiff cable (EA = 1e14 N: strains ~ 1e-14) against y = a cosh(x / a)."""
    H, Va, sag = _inextensible(DX, DZ, L, 2.0 * 9.81)
    r = solve_catenary(DX, DZ, L, 1e14, 2.0)
    assert r.H == pytest.approx(H, rel=1e-9)
    assert r.V_lower == pytest.approx(Va, rel=1e-9, abs=1e-9 * H)
    assert r.sag == pytest.approx(sag, rel=1e-9)
    if DZ == 0.0:
        assert r.V_lower == pytest.approx(-0.5 * 2.0 * 9.81 * L, rel=1e-12)  # symmetric: half the weight each


@pytest.mark.parametrize("sag_ratio", [0.01, 0.03])
def test_parabolic_sag(sag_ratio: float) -> None:
    """A shallow level span: sag = a (cosh(u) - 1) = w DX^2 / (8 H) (1 + (w DX / H)^2 / 48 + O(u^4)), u = w DX / 2H.
    The parabola's relative error is its leading term to within 2 % (the next term is ~ u^2 / 30 of it)."""
    DX, rho, w = 20.0, 0.5, 0.5 * 9.81
    L = brentq(lambda L: solve_catenary(DX, 0.0, L, 1e14, rho).sag - sag_ratio * DX, DX * 1.00001, DX * 1.2)
    r = solve_catenary(DX, 0.0, L, 1e14, rho)
    parabola = w * DX ** 2 / (8.0 * r.H)
    lead = (w * DX / r.H) ** 2 / 48.0
    assert (r.sag - parabola) / parabola == pytest.approx(lead, rel=0.02)


def _rates(errors: list[float]) -> list[float]:
    return [a / b for a, b in zip(errors[:-1], errors[1:], strict=True)]


def _table(title: str, head: str, rows: list[tuple[float, ...]]) -> str:
    return "\n".join([title, head] + ["  ".join(f"{v:11.3e}" for v in row) for row in rows])


def test_weightless_limit_taut() -> None:
    """w -> 0 of a taut cable: the straight elastic cable, tension EA (C - L0) / L0 along the chord (the w = 0
    case is exactly that); the error in the forces (relative to it) and the sag shrink like w."""
    DX, DZ, EA = 8.0, 3.0, 1e5
    C = math.hypot(DX, DZ)
    L0 = 0.999 * C
    T = EA * (C - L0) / L0
    exact = solve_catenary(DX, DZ, L0, EA, 0.0)
    assert (exact.H, exact.V_lower, exact.T_upper, exact.sag) == pytest.approx((T * DX / C, T * DZ / C, T, 0.0))
    rows, errors = [], []
    # rho >= 1e-2 is not yet the asymptotic regime: Irvine's parameter lambda^2 = (w L0 / H)^2 L0 / (H L0 / EA),
    # the sag's geometric effect against the elastic stretch, is 0.06 at rho = 1e-2 (the first decade's rate 11.9)
    for rho in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
        r = solve_catenary(DX, DZ, L0, EA, rho)
        e = max(abs(r.H - T * DX / C), abs(r.V_lower - T * DZ / C), abs(r.V_upper - T * DZ / C),
                abs(r.T_lower - T), abs(r.T_upper - T)) / T
        rows.append((rho * 9.81, e, r.sag, abs(r.stretched_length - C) / C))
        errors.append(e)
    print("\n" + _table("w -> 0, taut (DX 8 m, DZ 3 m, L0 = 0.999 C, EA 1e5 N, T = 100.1 N)",
                        "      w [N/m]  force error/T     sag [m]  |L - C| / C", rows))
    for rate in _rates(errors) + _rates([row[2] for row in rows]):
        assert 9.0 < rate < 11.0  # first order: a tenth of the weight, a tenth of the error


def test_weightless_limit_slack() -> None:
    """w -> 0 of a slack cable: the forces vanish like w, and the sag tends (like w) to that of the w = 0 result,
    the inextensible catenary's (the shape of a hanging inextensible cable does not depend on w)."""
    DX, DZ, L0, EA = 10.0, 4.0, 12.0, 1e4
    zero = solve_catenary(DX, DZ, L0, EA, 0.0)
    assert zero.H == zero.T_upper == 0.0 and zero.stretched_length == L0
    assert zero.sag == pytest.approx(_inextensible(DX, DZ, L0, 1.0)[2], rel=1e-10)
    rows = []
    for rho in (1e-1, 1e-2, 1e-3, 1e-4):
        r = solve_catenary(DX, DZ, L0, EA, rho)
        rows.append((rho * 9.81, r.T_upper, abs(r.sag - zero.sag), r.stretched_length - L0))
    print("\n" + _table("w -> 0, slack (DX 10 m, DZ 4 m, L0 12 m, EA 1e4 N)",
                        "      w [N/m]   T_upper [N]  |sag - sag0|      L - L0", rows))
    for k in (1, 2):
        for rate in _rates([row[k] for row in rows]):
            assert 9.0 < rate < 11.0


def test_inextensible_limit() -> None:
    """EA -> infinity: the inextensible catenary (closed form), errors ~ 1/EA; the stretch L - L0 ~ 1/EA."""
    DX, DZ, L0, rho = 10.0, 4.0, 12.0, 1.0
    H, Va, sag = _inextensible(DX, DZ, L0, rho * 9.81)
    rows, columns = [], []
    for EA in (1e4, 1e5, 1e6, 1e7, 1e8):  # (EA = 1e3: strains of 7 %, not yet the asymptotic regime)
        r = solve_catenary(DX, DZ, L0, EA, rho)
        rows.append((EA, abs(r.H - H) / H, abs(r.V_lower - Va) / H, abs(r.sag - sag) / sag, r.stretched_length - L0))
    print("\n" + _table("EA -> infinity (DX 10 m, DZ 4 m, L0 12 m, rho 1 kg/m)",
                        "       EA [N]   |dH| / H   |dV_lower|/H  |dsag|/sag     L - L0", rows))
    for k in (1, 2, 3, 4):
        columns.append(_rates([row[k] for row in rows]))
    for rate in (rate for column in columns for rate in column):
        assert 9.0 < rate < 11.0


def test_vertical_cable() -> None:
    """DX = 0: taut upwards (V_lower = EA (DZ - L0) / L0 - w L0 / 2, the mean tension gives the stretch), a
    loop of zero width (sag: depth of its lowest point below the lower end), taut downwards; continuous in DZ."""
    L0, EA, rho = 5.0, 1e4, 1.0
    w = rho * 9.81
    up = solve_catenary(0.0, 5.1, L0, EA, rho)
    assert up.V_lower == pytest.approx(EA * 0.1 / L0 - 0.5 * w * L0, rel=1e-12) and up.H == 0.0
    assert up.stretched_length == pytest.approx(5.1, rel=1e-14) and up.sag == 0.0
    loop = solve_catenary(0.0, 1.0, L0, EA, rho)
    s_low = -loop.V_lower / w  # the lower branch's length: both branches hang from their ends, free at the bottom
    drop = lambda s: s + w * s * s / (2 * EA)  # noqa: E731 - a hanging length s stretches under its own weight
    assert drop(L0 - s_low) - drop(s_low) == pytest.approx(1.0, rel=1e-12)
    assert loop.sag == pytest.approx(drop(s_low), rel=1e-12)
    down = solve_catenary(0.0, -5.2, L0, EA, rho)
    assert down.V_upper == pytest.approx(-EA * 0.2 / L0 + 0.5 * w * L0, rel=1e-12)
    g0 = L0 + w * L0 * L0 / (2 * EA)  # the branches meet: V_lower -> 0 at DZ = g0
    for DZ in (g0 * (1 - 1e-12), g0 * (1 + 1e-12)):
        assert abs(solve_catenary(0.0, DZ, L0, EA, rho).V_lower) < 1e-6
    # the limit DX -> 0+ of the forces is the vertical cable's
    near = solve_catenary(1e-9, 1.0, L0, EA, rho)
    assert near.V_lower == pytest.approx(loop.V_lower, rel=1e-6) and near.H < 1e-6 * w * L0


def test_cogiro_static_sag() -> None:
    """CoGiRo's eight cables at its start set point, 4 mm steel wire rope: each rest length is chosen so that the
    catenary's tension at the platform (lower) end equals the rigid model's tension there."""
    from cdpr_cosim.model.dynamics import cable_vectors, rotation
    from cdpr_cosim.model.equilibrium_n import require_equilibrium_at
    from cdpr_cosim.scenario.robot import load_robot

    robot = load_robot(ROOT / "robots" / "cogiro_8.toml")
    geom = robot.geometry
    eq = require_equilibrium_at(geom, robot.setpoints["start"])
    X = np.asarray(eq.pose)
    _, lengths, units = cable_vectors(geom, X, rotation(X[3:]))
    d = units * lengths[:, None]  # attachment point -> exit point
    w = STEEL_RHO * geom.g
    lines = ["cable  chord [m]  DX [m]   DZ [m]   rigid T [N]  L0 [m]      C - L0 [mm]  sag [mm]  H [N]    "
             "V_lower [N]  V_upper [N]  T_upper [N]"]
    for i, (tau, di) in enumerate(zip(eq.tensions, d, strict=True)):
        DX, DZ = math.hypot(di[0], di[1]), di[2]
        C = math.hypot(DX, DZ)
        L0 = rest_length_for_tension(DX, DZ, tau, STEEL_EA, STEEL_RHO, geom.g)
        r = solve_catenary(DX, DZ, L0, STEEL_EA, STEEL_RHO, geom.g)
        lines.append(f"{i + 1:5d}  {C:9.4f}  {DX:7.4f}  {DZ:7.4f}  {tau:11.3f}  {L0:10.6f}  {1e3 * (C - L0):11.4f}  "
                     f"{1e3 * r.sag:8.3f}  {r.H:7.2f}  {r.V_lower:11.3f}  {r.V_upper:11.3f}  {r.T_upper:11.3f}")
        assert r.T_lower == pytest.approx(tau, rel=1e-9)
        assert abs(r.V_upper - r.V_lower - w * L0) <= 4e-16 * abs(r.V_upper)  # the cable's whole weight
        assert 0.0 < r.sag < 0.01 * C  # a taut steel cable: sag below 1 % of the chord
        assert L0 < C < r.stretched_length  # stretched beyond the chord, which it exceeds by its curvature
        mean = 0.5 * (r.T_lower + r.T_upper)  # T(s) is nearly linear along a shallow cable
        assert (r.stretched_length - L0) / L0 == pytest.approx(mean / STEEL_EA, rel=1e-4)  # Hooke
        sag_perpendicular = r.sag * DX / C  # a shallow parabola's arc exceeds its chord by 8 d^2 / (3 C)
        assert r.stretched_length - C == pytest.approx(8.0 * sag_perpendicular ** 2 / (3.0 * C), rel=0.02)
        # the parabola of an inclined shallow cable: the weight per horizontal length w C / DX, sag w C DX / (8 H)
        assert r.sag == pytest.approx(w * C * DX / (8.0 * r.H), rel=0.01)
        # T_upper - T_lower = w int dz / (1 + T / EA): w DZ within the strain
        assert abs(r.T_upper - r.T_lower - w * DZ) <= w * abs(DZ) * 1.01 * r.T_upper / STEEL_EA + 1e-9 * tau
        assert r.V_lower > 0.0  # the cable leaves the platform upwards: its lowest point is the attachment
    print("\nCoGiRo at its start set point, 4 mm steel rope (rho 0.07 kg/m, EA 1.0e6 N)\n" + "\n".join(lines))


BAD = [  # (DX, DZ, L0, EA, rho, g) -> the parameter named
    ((-1.0, 1.0, 2.0, 1e6, 0.1, 9.81), "span"),
    ((math.nan, 1.0, 2.0, 1e6, 0.1, 9.81), "span"),
    ((math.inf, 1.0, 2.0, 1e6, 0.1, 9.81), "span"),
    ((1.0, math.nan, 2.0, 1e6, 0.1, 9.81), "height"),
    ((1.0, -math.inf, 2.0, 1e6, 0.1, 9.81), "height"),
    ((1.0, 1.0, 0.0, 1e6, 0.1, 9.81), "rest_length"),
    ((1.0, 1.0, -2.0, 1e6, 0.1, 9.81), "rest_length"),
    ((1.0, 1.0, math.inf, 1e6, 0.1, 9.81), "rest_length"),
    ((1.0, 1.0, 2.0, 0.0, 0.1, 9.81), "stiffness"),
    ((1.0, 1.0, 2.0, -1e6, 0.1, 9.81), "stiffness"),
    ((1.0, 1.0, 2.0, math.inf, 0.1, 9.81), "stiffness"),
    ((1.0, 1.0, 2.0, 1e6, -0.1, 9.81), "linear_density"),
    ((1.0, 1.0, 2.0, 1e6, math.nan, 9.81), "linear_density"),
    ((1.0, 1.0, 2.0, 1e6, 1e308, 10.0), "linear_density"),  # the weight overflows
    ((1.0, 1.0, 2.0, 1e6, 0.1, -9.81), "gravity"),
    ((1.0, 1.0, 2.0, 1e6, 0.1, math.inf), "gravity"),
    ((1e300, 1e300, 1e-300, 1e300, 0.0, 9.81), "stiffness"),  # the straight cable's tension overflows
]


@pytest.mark.parametrize("args, parameter", BAD)
def test_bad_input(clib: ctypes.CDLL, args: tuple[float, ...], parameter: str) -> None:
    with pytest.raises(CatenaryError) as info:
        solve_catenary(*args)
    assert info.value.parameter == parameter
    status, out = c_solve(clib, *args)
    assert STATUS_PARAMETER[status] == parameter and math.isnan(out.H) and out.iterations == -1


def test_c_forces_only_are_the_full_solutions_forces_bit_for_bit(clib: ctypes.CDLL) -> None:
    """cdpr_catenary_forces (the plant's RK4 stages: no sag, no stretched length) gives cdpr_catenary_solve's
    forces and status exactly, cold and warm started, over the grid and random or extreme inputs; the shape's
    fields are NaN where it skipped them (a cable with weight and span)."""
    rng = np.random.default_rng(11)
    cases = [(*case, 9.81) for case in grid()]
    cases += [tuple(10.0 ** rng.uniform(-6, 6) for _ in range(6)) for _ in range(1000)]
    skipped = 0
    for case in cases:
        for warm in (None, (case[0] + 1.0, 0.5)):
            w1 = (ctypes.c_double * 2)(*warm) if warm is not None else None
            w2 = (ctypes.c_double * 2)(*warm) if warm is not None else None
            full, forces = Result(), Result()
            s1 = clib.cdpr_catenary_solve(*(float(a) for a in case), w1, ctypes.byref(full))
            s2 = clib.cdpr_catenary_forces(*(float(a) for a in case), w2, ctypes.byref(forces))
            assert s1 == s2, case
            for name in ("H", "V_lower", "V_upper", "T_lower", "T_upper"):
                a, b = getattr(full, name), getattr(forces, name)
                assert a == b or (math.isnan(a) and math.isnan(b)), (case, name, a, b)
            assert full.iterations == forces.iterations
            if s1 == 0 and case[0] > 0 and case[4] * case[5] > 0:
                assert math.isnan(forces.sag) and math.isnan(forces.stretched_length)
                skipped += 1
    assert skipped > 1000


def test_c_never_crashes(clib: ctypes.CDLL) -> None:
    """Random and extreme inputs: the C solver returns a status (and Python the same verdict), never a crash."""
    rng = np.random.default_rng(7)
    specials = [0.0, -0.0, 1e-300, 1e300, -1e300, math.inf, -math.inf, math.nan, 1.0, -1.0, 5e-324]
    solved = 0
    for _ in range(3000):
        args = [rng.choice(specials) if rng.random() < 0.05 else 10.0 ** rng.uniform(-8, 8) *
                (-1.0 if rng.random() < 0.03 else 1.0) for _ in range(6)]
        status, out = c_solve(clib, *args)
        try:
            py: CatenaryResult | None = solve_catenary(*args)
        except CatenaryError as exc:
            assert status != 0 and STATUS_PARAMETER[status] == exc.parameter, (args, status, exc)
            continue
        assert status == 0 and py is not None, (args, status)
        assert all(math.isfinite(getattr(out, name)) for name in FIELDS)
        solved += 1
    assert solved > 1500
    assert clib.cdpr_catenary_solve(1.0, 1.0, 2.0, 1.0, 1.0, 9.81, None, None) == 9  # NULL result


def test_cli(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["catenary", "--span", "10", "2", "--rest-length", "10.3", "--stiffness", "1e6", "--linear-density",
            "0.07"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    r = solve_catenary(10.0, 2.0, 10.3, 1e6, 0.07)
    assert f"{r.H:.10g} N" in text and f"{r.sag:.10g} m" in text and "stretched length" in text
    assert main([*argv, "--gravity", "9.81", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {name: data[name] for name in FIELDS} == {name: getattr(r, name) for name in FIELDS}


@pytest.mark.parametrize("argv, option", [
    (["--span", "-1", "2", "--rest-length", "1", "--stiffness", "1e6", "--linear-density", "0.1"], "--span"),
    (["--span", "1", "nan", "--rest-length", "1", "--stiffness", "1e6", "--linear-density", "0.1"], "--span"),
    (["--span", "1", "2", "--rest-length", "0", "--stiffness", "1e6", "--linear-density", "0.1"], "--rest-length"),
    (["--span", "1", "2", "--rest-length", "1", "--stiffness", "inf", "--linear-density", "0.1"], "--stiffness"),
    (["--span", "1", "2", "--rest-length", "1", "--stiffness", "1e6", "--linear-density", "-1"], "--linear-density"),
    (["--span", "1", "2", "--rest-length", "1", "--stiffness", "1e6", "--linear-density", "1e308", "--gravity",
      "10"], "--linear-density"),
    (["--span", "1", "2", "--rest-length", "1", "--stiffness", "1e6", "--linear-density", "1", "--gravity", "-1"],
     "--gravity"),
    (["--span", "1", "2", "--rest-length", "1", "--stiffness", "1e6"], "--linear-density"),
])
def test_cli_bad_input(capsys: pytest.CaptureFixture[str], argv: list[str], option: str) -> None:
    assert main(["catenary", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.strip().splitlines()) == 1 and option in captured.err


def test_cli_process_no_traceback() -> None:
    """The real process: a refused input is one line and exit status 2, no traceback."""
    proc = subprocess.run([sys.executable, "-m", "cdpr_cosim.cli", "catenary", "--span", "1", "2", "--rest-length",
                           "-3", "--stiffness", "1e6", "--linear-density", "0.1"], capture_output=True, text=True,
                          cwd=ROOT)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "--rest-length" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
