"""The quasi-static elastic catenary of one cable (Irvine, Cable Structures, MIT Press 1981, ch. 1), plain Python.

One cable hangs in a vertical plane between its *lower* end A, the origin, and its *upper* end B at horizontal
span ``DX >= 0`` [m] and height ``DZ`` [m] above A (any sign: with DZ < 0 the "upper" end is the lower one;
the names follow the robot, where A is the platform attachment and B the winch exit point). The cable has the
unstretched (rest) length ``L0`` [m], the axial stiffness ``EA`` [N] (Hooke's law: strain = tension / EA) and
the weight per unit unstretched length ``w = rho g`` [N/m] (``rho`` [kg/m], ``g`` [m/s^2], acting along -z).

Conventions and signs. ``s`` in [0, L0] is the unstretched arc length from A. The tension at s is the vector
(H, V(s)), pointing along the tangent towards B; the horizontal component H >= 0 is constant and

    V(s) = V_lower + w s,   V_upper = V(L0) = V_lower + w L0   (exactly),   T(s) = sqrt(H^2 + V(s)^2).

``V_lower`` > 0: the cable leaves A upwards and pulls A up (towards B); V_lower < 0: the cable leaves A
downwards (its lowest point lies inside the span, or B is below A). ``V_upper`` > 0: the cable arrives at B
from below and pulls B down (B carries weight). The force of the cable on A is (+H, +V_lower) in the frame
(x towards B, z up); on B it is (-H, -V_upper).

Irvine's closure equations (his eqs. 1.13-1.14 in these variables, elastic catenary, Lagrangian coordinate):

    x(s) = H s / EA + (H / w) [asinh(V(s) / H) - asinh(V_lower / H)]
    z(s) = (V_lower s + w s^2 / 2) / EA + (T(s) - T(0)) / w

and the solution (H, V_lower) satisfies x(L0) = DX, z(L0) = DZ. They are evaluated in forms without
cancellation (e.g. (T(s) - T(0)) / w = s (V(0) + V(s)) / (T(0) + T(s))), so that w -> 0 is smooth.

Outputs (:class:`CatenaryResult`): H, V_lower, V_upper, the tension magnitudes T_lower = T(0), T_upper = T(L0)
[N], the stretched length L0 + (1/EA) int_0^L0 T(s) ds [m], and the **sag**: the largest vertical distance of
the curve below the chord AB, max over the span of (DZ x / DX - z) [m], reached where the tangent is parallel
to the chord (V(s) = H DZ / DX), at the horizontal distance ``sag_x`` from A. For DX = 0 (a vertical cable)
the chord is vertical; there the sag is the depth of the cable's lowest point below the lower of the two end
points (nonzero only for a slack vertical cable, which hangs as a loop of zero width; this is not the limit
DX -> 0+ of the first definition).

Solver: Newton on (H, V_lower) with the analytic (symmetric) Jacobian, from the initial values of Peyrot and
Goulois (1979) as used by Kozak, Zhou and Wang (Static analysis of cable-driven manipulators with
non-negligible cable mass, IEEE Trans. Robotics 22(3), 2006): lambda0 = sqrt(3 ((L0^2 - DZ^2) / DX^2 - 1)) for
a cable longer than its chord, 0.2 otherwise (here: at least 0.2), H0 = w DX / (2 lambda0), V_upper0 = (w / 2)
(DZ coth(lambda0) + L0); for a cable shorter than its chord the straight elastic cable's forces, EA (C - L0) / L0
along the chord C, are added. A warm start (H, V_lower) of a previous solution is used instead when its
residual is smaller. Each step is limited so that H keeps at least a tenth of its value and is halved until
the residual norm decreases (Armijo). Converged: both closure residuals <= TOLERANCE * (L0 + DX + |DZ| + L0 (H +
|V_lower| + w L0) / EA), the size of the terms summed; then one more step when it reduces the residual. The
C twin, fmus/common/cdpr_catenary.c, performs the same floating-point operations (bit-identical results).

Special cases (closed form, no iteration): DX = 0 (H = 0, the vertical cable: piecewise linear in V_lower);
w = 0 (the weightless cable): taut (chord C >= L0) the straight elastic cable, tension EA (C - L0) / L0 along
the chord; slack (C < L0) zero forces, stretched length L0 and the sag of the limit w -> 0+, which is the
inextensible catenary of length L0 through A and B (its shape does not depend on w).

Errors (:class:`CatenaryError`, naming the parameter): DX < 0, L0 <= 0, EA <= 0, rho < 0, g < 0, a non-finite
input, a product or result that overflows, no convergence within MAX_ITERATIONS. A slack cable is no error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from cdpr_cosim.errors import UserError

__all__ = ["MAX_ITERATIONS", "TOLERANCE", "CatenaryError", "CatenaryResult", "closure", "closure_jacobian",
           "rest_length_for_tension", "solve_catenary"]

#: the most Newton iterations before "no convergence"
MAX_ITERATIONS = 100
#: converged: each closure residual <= TOLERANCE * (L0 + DX + |DZ| + L0 (H + |V_lower| + w L0) / EA) [m / m]
TOLERANCE = 1e-13
_MAX_HALVINGS = 60  # step halvings of the line search
_SMALL_D = 1e-4  # below it asinh(d) / d by its series


class CatenaryError(UserError, ValueError):
    """Bad input or no solution; ``parameter`` names the input at fault (``span``, ``height``,
    ``rest_length``, ``stiffness``, ``linear_density``, ``gravity``) or ``solver``."""

    def __init__(self, parameter: str, message: str) -> None:
        super().__init__(message)
        self.parameter = parameter


@dataclass(frozen=True)
class CatenaryResult:
    """The static cable (signs in the module docstring). Forces [N], lengths [m]."""

    H: float  #: horizontal tension component, >= 0
    V_lower: float  #: vertical tension component at the lower end A (> 0: pulls A up)
    V_upper: float  #: vertical tension component at the upper end B, V_lower + w L0 (> 0: pulls B down)
    T_lower: float  #: tension magnitude at A
    T_upper: float  #: tension magnitude at B
    stretched_length: float  #: length of the loaded cable
    sag: float  #: largest vertical distance below the chord (DX = 0: depth below the lower end point)
    sag_x: float  #: horizontal distance from A where the sag is reached
    iterations: int  #: Newton iterations (0 for a closed-form case)


def _hyp(a: float, b: float) -> float:
    """sqrt(a^2 + b^2), the operations of the C twin (math.hypot rounds differently from C's hypot)."""
    return math.sqrt(a * a + b * b)


def _pieces(H: float, Va: float, w: float, s: float) -> tuple[float, ...]:
    """The catenary parts of x(s), z(s) (without the elastic terms) and their derivatives in H and V_lower:
    (Xc, Zc, dXc/dH, dXc/dV, dZc/dV, int_0^s T) for H > 0. dZc/dH = dXc/dV."""
    Vb = Va + w * s
    Ta, Tb = _hyp(H, Va), _hyp(H, Vb)
    ws = w * s
    if ws == 0.0:  # the straight limit: constant V
        Xc, G, Zc, integral = s * H / Ta, s * H * H / (Ta * Ta * Ta), s * Va / Ta, s * Ta
    elif Va * Vb > 0.0:  # same sign: differences rewritten without cancellation
        P = Vb * Ta + Va * Tb
        d = ws * (Va + Vb) / P  # asinh(Vb/H) - asinh(Va/H) = asinh(d)
        ratio = 1.0 - d * d / 6.0 + 0.075 * (d * d * d * d) if abs(d) < _SMALL_D else math.asinh(d) / d
        Xc = s * H * (Va + Vb) / P * ratio
        G = H * H * s * (Va + Vb) / (Ta * Tb * P)
        Zc = s * (Va + Vb) / (Ta + Tb)
        integral = 0.5 * (s * (Va + Vb) * (H * H + Va * Va + Vb * Vb) / (Vb * Tb + Va * Ta) + H * Xc)
    else:  # opposite signs (or one zero): the direct differences add terms of one sign
        Xc = H / w * (math.asinh(Vb / H) - math.asinh(Va / H))
        G = (Vb / Tb - Va / Ta) / w
        Zc = s * (Va + Vb) / (Ta + Tb)
        integral = 0.5 * ((Vb * Tb - Va * Ta) / w + H * Xc)
    dXV = -H * s * (Va + Vb) / ((Ta + Tb) * Ta * Tb) if ws != 0.0 else -s * H * Va / (Ta * Ta * Ta)
    return Xc, Zc, Xc / H - G, dXV, G, integral


def closure(H: float, V_lower: float, rest_length: float, stiffness: float, w: float,
            s: float | None = None) -> tuple[float, float]:
    """Irvine's closure: the point (x(s), z(s)) [m] of the elastic catenary with forces H > 0, V_lower [N],
    rest length L0 [m], stiffness EA [N] (math.inf: inextensible) and weight w [N/m], at the unstretched arc
    length s from the lower end (default L0: the upper end)."""
    return _point(H, V_lower, 1.0 / stiffness, w, rest_length if s is None else s)


def closure_jacobian(H: float, V_lower: float, rest_length: float, stiffness: float,
                     w: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The Jacobian of :func:`closure` at s = L0 that Newton uses: ((dx/dH, dx/dV), (dz/dH, dz/dV)) [m/N],
    symmetric (dx/dV = dz/dH)."""
    f = _residual(H, V_lower, 0.0, 0.0, rest_length, 1.0 / stiffness, w)
    return (f[2], f[3]), (f[3], f[4])


def _point(H: float, Va: float, c: float, w: float, s: float) -> tuple[float, float]:
    Xc, Zc = _pieces(H, Va, w, s)[:2]
    return H * s * c + Xc, (Va * s + 0.5 * w * s * s) * c + Zc


def _residual(H: float, Va: float, DX: float, DZ: float, L0: float, c: float, w: float) -> tuple[float, ...]:
    Xc, Zc, dXH, dXV, dZV, _ = _pieces(H, Va, w, L0)
    return (H * L0 * c + Xc - DX, (Va * L0 + 0.5 * w * L0 * L0) * c + Zc - DZ, dXH + L0 * c, dXV, dZV + L0 * c)


def _norm(f: tuple[float, ...]) -> float:
    return _hyp(f[0], f[1])


def _divide(a: float, b: float) -> float:
    """a / b as IEEE 754 (and C) divide: a signed infinity or NaN for b = 0 (DX^2 underflows for DX < 1e-162)."""
    if b != 0.0:
        return a / b
    return math.nan if a == 0.0 or math.isnan(a) else math.copysign(math.inf, a) * math.copysign(1.0, b)


def _guess(DX: float, DZ: float, L0: float, c: float, w: float) -> tuple[float, float]:
    """Kozak et al. (2006)'s initial guess, plus the straight elastic cable's forces when taut."""
    C = _hyp(DX, DZ)
    q = 3.0 * (_divide(L0 * L0 - DZ * DZ, DX * DX) - 1.0)  # lambda0^2 of a slack cable
    lam = math.sqrt(q) if L0 > C and q > 0.04 else 0.2  # at least the taut cable's 0.2
    H = w * DX / (2.0 * lam)
    Va = 0.5 * w * (DZ / math.tanh(lam) + L0) - w * L0
    if C > L0 and c > 0.0:
        T = (C - L0) / L0 / c
        H, Va = H + T * DX / C, Va + T * DZ / C
    return H, Va


def _newton(DX: float, DZ: float, L0: float, c: float, w: float,
            warm: Sequence[float] | None) -> tuple[float, float, int]:
    """(H, V_lower, iterations) of the catenary with DX > 0, w > 0 (c = 1/EA, 0: inextensible)."""
    H, Va = _guess(DX, DZ, L0, c, w)
    f = _residual(H, Va, DX, DZ, L0, c, w)
    if warm is not None and len(warm) == 2 and all(math.isfinite(v) for v in warm) and warm[0] > 0.0:
        fw = _residual(float(warm[0]), float(warm[1]), DX, DZ, L0, c, w)
        if _norm(fw) < _norm(f):
            H, Va, f = float(warm[0]), float(warm[1]), fw
    if not (all(math.isfinite(v) for v in (H, Va, *f)) and H > 0.0):
        raise CatenaryError("solver", "the catenary's forces overflow (inputs out of range)")
    it = 0
    while True:
        tol = TOLERANCE * (L0 + DX + abs(DZ) + L0 * c * (H + abs(Va) + w * L0))  # the terms' size
        small = abs(f[0]) <= tol and abs(f[1]) <= tol
        if it == MAX_ITERATIONS:
            return _done(H, Va, it, small, f)
        det = f[2] * f[4] - f[3] * f[3]
        dH = -(f[4] * f[0] - f[3] * f[1]) / det if det > 0.0 else math.nan
        dV = -(f[2] * f[1] - f[3] * f[0]) / det if det > 0.0 else math.nan
        if not (math.isfinite(dH) and math.isfinite(dV)):
            return _done(H, Va, it, small, f)
        alpha = 0.9 * H / -dH if H + dH < 0.1 * H else 1.0  # H keeps at least a tenth of its value
        norm = _norm(f)
        for _ in range(_MAX_HALVINGS):
            fn = _residual(H + alpha * dH, Va + alpha * dV, DX, DZ, L0, c, w)
            if _norm(fn) <= (1.0 - 1e-4 * alpha) * norm:
                break
            alpha *= 0.5
        else:  # no decrease: the rounding floor (fine when within the tolerance) or stuck
            return _done(H, Va, it, small, f)
        H, Va, f, it = H + alpha * dH, Va + alpha * dV, fn, it + 1
        if small:  # the one polishing step after convergence
            return H, Va, it


def _done(H: float, Va: float, it: int, small: bool, f: tuple[float, ...]) -> tuple[float, float, int]:
    if small:
        return H, Va, it
    raise CatenaryError("solver", f"no convergence after {it} Newton iterations (limit {MAX_ITERATIONS}; "
                        f"closure residual {max(abs(f[0]), abs(f[1])):.3g} m)")


def _vertical(DZ: float, L0: float, c: float, w: float) -> tuple[float, float, float]:
    """DX = 0, w > 0: (V_lower, sag, int T ds). The three branches of the piecewise linear height z(L0)."""
    g0 = L0 + 0.5 * c * w * L0 * L0
    if DZ >= g0:  # taut upwards
        Va = (DZ - L0) / L0 / c - 0.5 * w * L0 if c > 0.0 else math.inf
        return Va, 0.0, L0 * (Va + 0.5 * w * L0)
    if DZ <= -g0:  # taut downwards: B hangs below A
        Va = (DZ + L0) / L0 / c - 0.5 * w * L0 if c > 0.0 else -math.inf
        return Va, 0.0, -L0 * (Va + 0.5 * w * L0)
    Va = DZ / (2.0 / w + c * L0) - 0.5 * w * L0  # a loop: the lowest point at s* = -V_lower / w
    s_low = -Va / w
    z_low = -s_low - 0.5 * c * w * s_low * s_low
    Vb = Va + w * L0
    return Va, (DZ if DZ < 0.0 else 0.0) - z_low, (Va * Va + Vb * Vb) / (2.0 * w)


def _sag(H: float, Va: float, DX: float, DZ: float, L0: float, c: float, w: float) -> tuple[float, float]:
    s = (H * DZ / DX - Va) / w  # where the tangent is parallel to the chord
    s = L0 if s > L0 else (s if s > 0.0 else 0.0)  # (NaN: 0)
    x, z = _point(H, Va, c, w, s)
    sag = (DZ * x - DX * z) / DX
    return (sag if sag > 0.0 else 0.0), x


def _check(name: str, value: float, low: float, strict: bool) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise CatenaryError(name, f"{name}: {value} is not a finite number")
    if strict and not value > low:
        raise CatenaryError(name, f"{name}: must be > {low:g}, got {value:g}")
    if not strict and value < low:
        raise CatenaryError(name, f"{name}: must be >= {low:g}, got {value:g}")
    return value


def solve_catenary(span: float, height: float, rest_length: float, stiffness: float, linear_density: float,
                   gravity: float = 9.81, warm: Sequence[float] | None = None) -> CatenaryResult:
    """The static elastic catenary (module docstring).

    Args:
        span: horizontal span DX >= 0 [m].
        height: height DZ of the upper end above the lower end [m], any sign.
        rest_length: unstretched length L0 > 0 [m].
        stiffness: axial stiffness EA > 0 [N].
        linear_density: mass per unit unstretched length rho >= 0 [kg/m].
        gravity: gravitational acceleration g >= 0 [m/s^2].
        warm: (H, V_lower) [N] of a previous solution, used when it is closer than the initial guess.

    Raises:
        CatenaryError: a bad input (naming it) or no convergence.
    """
    DX = _check("span", span, 0.0, False)
    DZ = _check("height", height, -math.inf, False)
    L0 = _check("rest_length", rest_length, 0.0, True)
    EA = _check("stiffness", stiffness, 0.0, True)
    rho = _check("linear_density", linear_density, 0.0, False)
    g = _check("gravity", gravity, 0.0, False)
    w, c = rho * g, 1.0 / EA
    if not (math.isfinite(w) and math.isfinite(w * L0) and c > 0.0):
        raise CatenaryError("linear_density", "linear_density: the cable's weight rho g L0 overflows")
    try:
        return _solve(DX, DZ, L0, c, w, warm)
    except (ZeroDivisionError, OverflowError) as exc:  # C's inf / NaN: out of range
        raise CatenaryError("solver", f"the catenary's forces overflow (inputs out of range: {exc})") from None


def _solve(DX: float, DZ: float, L0: float, c: float, w: float, warm: Sequence[float] | None) -> CatenaryResult:
    C = _hyp(DX, DZ)
    iterations = 0
    if w == 0.0:
        if C >= L0:  # the straight elastic cable
            T = (C - L0) / L0 / c
            H, Va, Vb, sag, sag_x, stretched = T * DX / C, T * DZ / C, T * DZ / C, 0.0, 0.0, C
            if not math.isfinite(T):
                raise CatenaryError("stiffness", "stiffness: the cable's tension overflows")
            return CatenaryResult(H, Va, Vb, abs(T), abs(T), stretched, sag, sag_x, 0)
        if DX == 0.0:  # weightless slack: zero forces, the shape of the limit w -> 0+
            sag = _vertical(DZ, L0, 0.0, 1.0)[1]
            return CatenaryResult(0.0, 0.0, 0.0, 0.0, 0.0, L0, sag, 0.0, 0)
        Hs, Vs, iterations = _newton(DX, DZ, L0, 0.0, 1.0, None)
        sag, sag_x = _sag(Hs, Vs, DX, DZ, L0, 0.0, 1.0)
        return CatenaryResult(0.0, 0.0, 0.0, 0.0, 0.0, L0, sag, sag_x, iterations)
    if DX == 0.0:
        H, sag_x = 0.0, 0.0
        Va, sag, integral = _vertical(DZ, L0, c, w)
    else:
        H, Va, iterations = _newton(DX, DZ, L0, c, w, warm)
        integral = _pieces(H, Va, w, L0)[5]
        sag, sag_x = _sag(H, Va, DX, DZ, L0, c, w)
    Vb = Va + w * L0
    result = CatenaryResult(H, Va, Vb, _hyp(H, Va), _hyp(H, Vb), L0 + c * integral, sag, sag_x,
                            iterations)
    if not all(math.isfinite(v) for v in (H, Va, Vb, result.T_lower, result.T_upper, result.stretched_length,
                                          sag)):
        raise CatenaryError("solver", "the catenary's forces overflow (inputs out of range)")
    return result


def rest_length_for_tension(span: float, height: float, tension: float, stiffness: float, linear_density: float,
                            gravity: float = 9.81) -> float:
    """The rest length L0 [m] whose catenary has the tension magnitude ``tension`` [N] > 0 at its lower end
    (T_lower decreases as L0 grows); bisection to rounding. Raises CatenaryError when no L0 in (0, 100 C]
    gives it (DX > 0 required)."""
    T = _check("tension", tension, 0.0, True)
    C = _hyp(_check("span", span, 0.0, True), float(height))

    def excess(L0: float) -> float:
        return solve_catenary(span, height, L0, stiffness, linear_density, gravity).T_lower - T

    lo, hi = C / (1.0 + 2.0 * T / stiffness), C
    while excess(lo) < 0.0:
        lo *= 0.5
        if lo < 1e-6 * C:
            raise CatenaryError("tension", f"tension: {T:g} N is out of reach of every rest length")
    while excess(hi) > 0.0:
        hi *= 2.0
        if hi > 100.0 * C:
            raise CatenaryError("tension", f"tension: {T:g} N is below the tension of any rest length up to "
                                f"100 chords")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if excess(mid) > 0.0 else (lo, mid)
    return 0.5 * (lo + hi)
