"""Fused pure-Python kernels of the plant dynamics and of the decoupling (the closed loop's hot loops).

The closed-loop simulators evaluate the plant and the decoupling matrix tens of thousands of times on single
states; at that size NumPy's per-call overhead dominates. These kernels do the same arithmetic on Python
floats in one function each, with the geometry's constants bound once:

* :func:`make_plant_rhs` - ds/dt of M Xdd + N = J^T tau, as :func:`cdpr_cosim.model.dynamics.state_derivative`
  but with tau used as given (the caller clamps negative tensions);
* :func:`make_decoupling` - (A, f) with y'' = f + A tau, as :func:`cdpr_cosim.model.dynamics.decoupling`;
* :func:`fused_rk4_step` - one classic RK4 step with tau held, as :func:`cdpr_cosim.model.dynamics.rk4_step`.

They reproduce the NumPy functions to rounding, not bit for bit (``tests/test_closed_loop_reference.py``).
Conventions, units and the state layout are those of :mod:`cdpr_cosim.model.dynamics`: state
s = [x, y, z, alpha, beta, gamma, and their rates] (12 floats) [m, rad, m/s, rad/s], tensions tau (4 floats)
[N], outputs y = (x, y, z, gamma). Zero-length cables raise ``ValueError`` like the NumPy model; at the
Euler-angle singularity cos(beta) = 0 the plant kernel raises ``ZeroDivisionError``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from .dynamics import MIN_CABLE_LENGTH, ZERO_LENGTH_CABLE_ERROR
from .geometry import Geometry

__all__ = ["DecouplingKernel", "PlantRhs", "fused_rk4_step", "make_decoupling", "make_plant_rhs"]

#: rhs(s, tau) -> ds/dt: the plant's state derivative, s 12 floats, tau 4 floats [N], result a 12-tuple.
PlantRhs = Callable[[Sequence[float], Sequence[float]], tuple[float, ...]]
#: dec(s) -> (A, f): the decoupling y'' = f + A tau, s 12 floats, A 4 rows of 4 floats, f 4 floats.
DecouplingKernel = Callable[[Sequence[float]], tuple[list[list[float]], list[float]]]


def _geometry_constants(geom: Geometry) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...], tuple[float, ...]]:
    """(per cable (a_x, a_y, a_z, b_x, b_y, b_z), I_body row-major (9 floats), I_body^-1 row-major (9 floats))."""
    cables = tuple(tuple(float(v) for v in (*a, *b)) for a, b in zip(geom.anchors, geom.attach, strict=True))
    inertia = tuple(float(v) for v in geom.inertia.ravel())
    inv = tuple(float(v) for v in np.linalg.inv(geom.inertia).ravel())
    return cables, inertia, inv


def make_plant_rhs(geom: Geometry) -> PlantRhs:
    """rhs(s, tau) -> ds/dt (12-tuple) of M Xdd + N = J^T tau, tau used as given (the caller clamps).

    Same equations as :func:`cdpr_cosim.model.dynamics.state_derivative`, written as Euler's equations in
    the body frame: I_b wb' = R^T m - wb x I_b wb, omega' = R wb', E thetadd = omega' - Edot thetad.
    """
    cables, (i00, i01, i02, i10, i11, i12, i20, i21, i22), inv = _geometry_constants(geom)
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = inv
    m, g = geom.mass, geom.g
    sin, cos, sqrt = math.sin, math.cos, math.sqrt

    def rhs(s: Sequence[float], tau: Sequence[float]) -> tuple[float, ...]:
        x, y, z, a, b, c, xd, yd, zd, ad, bd, cd = s
        sa, ca, sb, cb, sc, cc = sin(a), cos(a), sin(b), cos(b), sin(c), cos(c)
        r00, r01, r02 = cb * cc, cc * sa * sb - ca * sc, ca * cc * sb + sa * sc
        r10, r11, r12 = cb * sc, ca * cc + sa * sb * sc, -cc * sa + ca * sb * sc
        r20, r21, r22 = -sb, cb * sa, ca * cb
        fx = fy = fz = mx = my = mz = 0.0
        for (px, py, pz, bx, by, bz), t in zip(cables, tau, strict=True):
            rx = r00 * bx + r01 * by + r02 * bz
            ry = r10 * bx + r11 * by + r12 * bz
            rz = r20 * bx + r21 * by + r22 * bz
            dx, dy, dz = px - x - rx, py - y - ry, pz - z - rz
            L = sqrt(dx * dx + dy * dy + dz * dz)
            if L <= MIN_CABLE_LENGTH:
                raise ValueError(ZERO_LENGTH_CABLE_ERROR)
            k = t / L
            ux, uy, uz = dx * k, dy * k, dz * k
            fx += ux
            fy += uy
            fz += uz
            mx += ry * uz - rz * uy
            my += rz * ux - rx * uz
            mz += rx * uy - ry * ux
        # angular velocity, base frame (omega = E thetad) and body frame (R^T omega)
        w0, w1, w2 = cb * cc * ad - sc * bd, cb * sc * ad + cc * bd, cd - sb * ad
        wb0 = r00 * w0 + r10 * w1 + r20 * w2
        wb1 = r01 * w0 + r11 * w1 + r21 * w2
        wb2 = r02 * w0 + r12 * w1 + r22 * w2
        h0 = i00 * wb0 + i01 * wb1 + i02 * wb2
        h1 = i10 * wb0 + i11 * wb1 + i12 * wb2
        h2 = i20 * wb0 + i21 * wb1 + i22 * wb2
        q0 = r00 * mx + r10 * my + r20 * mz - (wb1 * h2 - wb2 * h1)
        q1 = r01 * mx + r11 * my + r21 * mz - (wb2 * h0 - wb0 * h2)
        q2 = r02 * mx + r12 * my + r22 * mz - (wb0 * h1 - wb1 * h0)
        p0 = j00 * q0 + j01 * q1 + j02 * q2
        p1 = j10 * q0 + j11 * q1 + j12 * q2
        p2 = j20 * q0 + j21 * q1 + j22 * q2
        # E thetadd = omega' - Edot thetad
        e0 = r00 * p0 + r01 * p1 + r02 * p2 - ((-sb * bd * cc - cb * sc * cd) * ad - cc * cd * bd)
        e1 = r10 * p0 + r11 * p1 + r12 * p2 - ((-sb * bd * sc + cb * cc * cd) * ad - sc * cd * bd)
        e2 = r20 * p0 + r21 * p1 + r22 * p2 + cb * bd * ad
        add = (cc * e0 + sc * e1) / cb
        return (xd, yd, zd, ad, bd, cd, fx / m, fy / m, fz / m - g, add, cc * e1 - sc * e0, e2 + sb * add)

    return rhs


def make_decoupling(geom: Geometry) -> DecouplingKernel:
    """dec(s) -> (A as 4 rows of 4 floats, f as 4 floats): y'' = f + A tau for y = (x, y, z, gamma).

    Same as :func:`cdpr_cosim.model.dynamics.decoupling`. The gamma row of M_rot^-1 = E^-1 I_P^-1 is
    e_g^T I_P^-1 with e_g = (sb cc / cb, sb sc / cb, 1) the gamma row of E^-1.
    """
    cables, (i00, i01, i02, i10, i11, i12, i20, i21, i22), inv = _geometry_constants(geom)
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = inv
    m, g = geom.mass, geom.g
    sin, cos, sqrt = math.sin, math.cos, math.sqrt

    def dec(s: Sequence[float]) -> tuple[list[list[float]], list[float]]:
        x, y, z, a, b, c, xd, yd, zd, ad, bd, cd = s
        sa, ca, sb, cb, sc, cc = sin(a), cos(a), sin(b), cos(b), sin(c), cos(c)
        r00, r01, r02 = cb * cc, cc * sa * sb - ca * sc, ca * cc * sb + sa * sc
        r10, r11, r12 = cb * sc, ca * cc + sa * sb * sc, -cc * sa + ca * sb * sc
        r20, r21, r22 = -sb, cb * sa, ca * cb
        # k = I_P^-1 e_g = R I_b^-1 R^T e_g (body frame: kb = I_b^-1 R^T e_g)
        g0, g1 = sb * cc / cb, sb * sc / cb
        eb0 = r00 * g0 + r10 * g1 + r20
        eb1 = r01 * g0 + r11 * g1 + r21
        eb2 = r02 * g0 + r12 * g1 + r22
        kb0 = j00 * eb0 + j01 * eb1 + j02 * eb2
        kb1 = j10 * eb0 + j11 * eb1 + j12 * eb2
        kb2 = j20 * eb0 + j21 * eb1 + j22 * eb2
        k0 = r00 * kb0 + r01 * kb1 + r02 * kb2
        k1 = r10 * kb0 + r11 * kb1 + r12 * kb2
        k2 = r20 * kb0 + r21 * kb1 + r22 * kb2
        row_x, row_y, row_z, row_g = [], [], [], []
        for px, py, pz, bx, by, bz in cables:
            rx = r00 * bx + r01 * by + r02 * bz
            ry = r10 * bx + r11 * by + r12 * bz
            rz = r20 * bx + r21 * by + r22 * bz
            dx, dy, dz = px - x - rx, py - y - ry, pz - z - rz
            L = sqrt(dx * dx + dy * dy + dz * dz)
            if L <= MIN_CABLE_LENGTH:
                raise ValueError(ZERO_LENGTH_CABLE_ERROR)
            ux, uy, uz = dx / L, dy / L, dz / L
            row_x.append(ux / m)
            row_y.append(uy / m)
            row_z.append(uz / m)
            row_g.append(k0 * (ry * uz - rz * uy) + k1 * (rz * ux - rx * uz) + k2 * (rx * uy - ry * ux))
        # f_gamma = -e_g . (Edot thetad + I_P^-1 (omega x I_P omega)); the last term is kb . (wb x I_b wb)
        w0, w1, w2 = cb * cc * ad - sc * bd, cb * sc * ad + cc * bd, cd - sb * ad
        wb0 = r00 * w0 + r10 * w1 + r20 * w2
        wb1 = r01 * w0 + r11 * w1 + r21 * w2
        wb2 = r02 * w0 + r12 * w1 + r22 * w2
        h0 = i00 * wb0 + i01 * wb1 + i02 * wb2
        h1 = i10 * wb0 + i11 * wb1 + i12 * wb2
        h2 = i20 * wb0 + i21 * wb1 + i22 * wb2
        edt0 = (-sb * bd * cc - cb * sc * cd) * ad - cc * cd * bd
        edt1 = (-sb * bd * sc + cb * cc * cd) * ad - sc * cd * bd
        edt2 = -cb * bd * ad
        f_g = -(
            g0 * edt0
            + g1 * edt1
            + edt2
            + kb0 * (wb1 * h2 - wb2 * h1)
            + kb1 * (wb2 * h0 - wb0 * h2)
            + kb2 * (wb0 * h1 - wb1 * h0)
        )
        return [row_x, row_y, row_z, row_g], [0.0, 0.0, -g, f_g]

    return dec


def fused_rk4_step(rhs: PlantRhs, s: list[float], tau: Sequence[float], h: float) -> list[float]:
    """One classic RK4 step of length h with tau held constant (same update as the model's rk4_step)."""
    h2 = 0.5 * h
    k1 = rhs(s, tau)
    k2 = rhs([a + h2 * b for a, b in zip(s, k1, strict=True)], tau)
    k3 = rhs([a + h2 * b for a, b in zip(s, k2, strict=True)], tau)
    k4 = rhs([a + h * b for a, b in zip(s, k3, strict=True)], tau)
    h6 = h / 6.0
    return [a + h6 * (p + 2.0 * (q + r) + w) for a, p, q, r, w in zip(s, k1, k2, k3, k4, strict=True)]
