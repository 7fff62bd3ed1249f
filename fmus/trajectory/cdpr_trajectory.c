/*
 * cdpr_trajectory.c - reference of the controlled outputs (x, y, z, gamma) and their first two derivatives.
 *
 * path = 0 (default, the paper's move): rest-to-rest quintic
 *   s(u) = 10 u^3 - 15 u^4 + 6 u^5,  u = clamp((t - t_start) / duration, 0, 1),
 *   q(t) = q_start + (q_end - q_start) s(u), with q' and q'' from s'(u) / duration and s''(u) / duration^2.
 * path = 1: through n_via via points at t_start + via[k].t: quintic Hermite segments between the knots
 *   start, via[1..n], end, with zero acceleration at every knot, zero velocity at start and end and the
 *   velocity (q[k+1] - q[k-1]) / (t[k+1] - t[k-1]) at a via point (C2 continuous, rest to rest).
 * path = 2: a circle through the start point in the plane normal to circle_axis (default (0, 0, 1):
 *   horizontal) about the axis through (circle_x, circle_y, circle_z): angle 2 pi circle_turns s(u) from the
 *   start point; z_end - z_start is added along z with s(u) (a helix), gamma moves from start to end.
 * Input shaping (shaper_frequency1/2 > 0): the output is sum_j A_j q(t - t_j), the impulses (A_j, t_j) of a
 *   ZV shaper per mode (order 2, 3: ZVD, ZVDD = ZV convolved with itself) convolved over the two modes;
 *   sum_j A_j = 1, so the end point is unchanged, and the derivatives are exact.
 * The outputs are a function of time only; a step just advances the time.
 */
#include <math.h>

#include "fmu_instance.h"

#define MAX_VIA 8
#define MAX_IMPULSES 16 /* (3 + 1) impulses per mode, two modes */

static const double PI = 3.14159265358979323846;

static const unsigned int START_VRS[4] = {VR_X_START, VR_Y_START, VR_Z_START, VR_GAMMA_START};
static const unsigned int END_VRS[4] = {VR_X_END, VR_Y_END, VR_Z_END, VR_GAMMA_END};
static const unsigned int POS_VRS[4] = {VR_X_DES, VR_Y_DES, VR_Z_DES, VR_GAMMA_DES};
static const unsigned int VEL_VRS[4] = {VR_VX_DES, VR_VY_DES, VR_VZ_DES, VR_DGAMMA_DES};
static const unsigned int ACC_VRS[4] = {VR_AX_DES, VR_AY_DES, VR_AZ_DES, VR_DDGAMMA_DES};
static const unsigned int SHAPER_VRS[2][3] = {{VR_SHAPER_FREQUENCY1, VR_SHAPER_DAMPING1, VR_SHAPER_ORDER1},
                                              {VR_SHAPER_FREQUENCY2, VR_SHAPER_DAMPING2, VR_SHAPER_ORDER2}};

/* s(u), s'(u), s''(u) of the rest-to-rest quintic in time units: u = (t - t0) / T clamped to [0, 1]. */
static void quintic(double t, double t0, double T, double *s, double *ds, double *dds) {
    double u = (t - t0) / T;
    if (u <= 0.0) {
        *s = *ds = *dds = 0.0;
    } else if (u >= 1.0) {
        *s = 1.0;
        *ds = *dds = 0.0;
    } else {
        *s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
        *ds = u * u * (30.0 + u * (-60.0 + 30.0 * u)) / T;
        *dds = u * (60.0 + u * (-180.0 + 120.0 * u)) / (T * T);
    }
}

/* Knot k = 0..n+1 of the via-point path: time, position (4) and velocity (4). */
static void via_knot(const double *r, int n, int k, double *t, double q[4]) {
    int c;
    if (k == 0) {
        *t = r[VR_T_START];
        for (c = 0; c < 4; c++) q[c] = r[START_VRS[c]];
    } else if (k == n + 1) {
        *t = r[VR_T_START] + r[VR_DURATION];
        for (c = 0; c < 4; c++) q[c] = r[END_VRS[c]];
    } else {
        *t = r[VR_T_START] + r[VRA_VIA[k - 1][4]];
        for (c = 0; c < 4; c++) q[c] = r[VRA_VIA[k - 1][c]];
    }
}

static void via_velocity(const double *r, int n, int k, double v[4]) {
    double ta, tb, qa[4], qb[4];
    int c;
    if (k == 0 || k == n + 1) {
        for (c = 0; c < 4; c++) v[c] = 0.0;
        return;
    }
    via_knot(r, n, k - 1, &ta, qa);
    via_knot(r, n, k + 1, &tb, qb);
    for (c = 0; c < 4; c++) v[c] = (qb[c] - qa[c]) / (tb - ta);
}

static void path_via(const double *r, double t, double pos[4], double vel[4], double acc[4]) {
    int n = (int)r[VR_N_VIA], k = 0, c;
    double t0, t1, q0[4], q1[4], v0[4], v1[4], T, u, u2, u3;
    via_knot(r, n, 0, &t0, q0);
    via_knot(r, n, n + 1, &t1, q1);
    if (t <= t0 || t >= t1) {
        const double *q = t <= t0 ? q0 : q1;
        for (c = 0; c < 4; c++) {
            pos[c] = q[c];
            vel[c] = acc[c] = 0.0;
        }
        return;
    }
    for (k = 0; k <= n; k++) { /* the segment [knot k, knot k+1] containing t */
        via_knot(r, n, k + 1, &t1, q1);
        if (t < t1 || k == n) break;
    }
    via_knot(r, n, k, &t0, q0);
    via_velocity(r, n, k, v0);
    via_velocity(r, n, k + 1, v1);
    T = t1 - t0;
    u = (t - t0) / T;
    u2 = u * u;
    u3 = u2 * u;
    {
        /* quintic Hermite basis with zero end accelerations (p0, T v0, p1, T v1) and its u-derivatives */
        double h0 = 1.0 + u3 * (-10.0 + u * (15.0 - 6.0 * u)), dh0 = u2 * (-30.0 + u * (60.0 - 30.0 * u));
        double ddh0 = u * (-60.0 + u * (180.0 - 120.0 * u));
        double h1 = u + u3 * (-6.0 + u * (8.0 - 3.0 * u)), dh1 = 1.0 + u2 * (-18.0 + u * (32.0 - 15.0 * u));
        double ddh1 = u * (-36.0 + u * (96.0 - 60.0 * u));
        double h3 = u3 * (-4.0 + u * (7.0 - 3.0 * u)), dh3 = u2 * (-12.0 + u * (28.0 - 15.0 * u));
        double ddh3 = u * (-24.0 + u * (84.0 - 60.0 * u));
        for (c = 0; c < 4; c++) {
            double d = q1[c] - q0[c];
            pos[c] = q0[c] + d * (1.0 - h0) + T * (v0[c] * h1 + v1[c] * h3);
            vel[c] = (-d * dh0) / T + v0[c] * dh1 + v1[c] * dh3;
            acc[c] = (-d * ddh0) / (T * T) + (v0[c] * ddh1 + v1[c] * ddh3) / T;
        }
    }
}

/* The circle's frame: centre c (on the plane of the start point), unit vectors u (centre -> start), v = n x u;
 * returns the radius (0 if the start point lies on the axis). */
static double circle_frame(const double *r, double c[3], double u[3], double v[3]) {
    double n[3] = {r[VR_CIRCLE_AXIS_X], r[VR_CIRCLE_AXIS_Y], r[VR_CIRCLE_AXIS_Z]};
    double d[3], nn = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), h, rad;
    int k;
    if (!(nn > 0.0)) return 0.0;
    for (k = 0; k < 3; k++) n[k] /= nn;
    d[0] = r[VR_X_START] - r[VR_CIRCLE_X];
    d[1] = r[VR_Y_START] - r[VR_CIRCLE_Y];
    d[2] = r[VR_Z_START] - r[VR_CIRCLE_Z];
    h = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
    c[0] = r[VR_CIRCLE_X] + h * n[0];
    c[1] = r[VR_CIRCLE_Y] + h * n[1];
    c[2] = r[VR_CIRCLE_Z] + h * n[2];
    for (k = 0; k < 3; k++) d[k] -= h * n[k];
    rad = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (!(rad > 0.0)) return 0.0;
    for (k = 0; k < 3; k++) u[k] = d[k] / rad;
    v[0] = n[1] * u[2] - n[2] * u[1];
    v[1] = n[2] * u[0] - n[0] * u[2];
    v[2] = n[0] * u[1] - n[1] * u[0];
    return rad;
}

static void path_circle(const double *r, double t, double pos[4], double vel[4], double acc[4]) {
    double s, ds, dds, c[3], u[3], v[3], rad, th, dth, ddth, ct, st, dz, dg;
    int k;
    quintic(t, r[VR_T_START], r[VR_DURATION], &s, &ds, &dds);
    rad = circle_frame(r, c, u, v);
    th = 2.0 * PI * r[VR_CIRCLE_TURNS] * s;
    dth = 2.0 * PI * r[VR_CIRCLE_TURNS] * ds;
    ddth = 2.0 * PI * r[VR_CIRCLE_TURNS] * dds;
    ct = cos(th);
    st = sin(th);
    for (k = 0; k < 3; k++) {
        pos[k] = c[k] + rad * (ct * u[k] + st * v[k]);
        vel[k] = rad * dth * (-st * u[k] + ct * v[k]);
        acc[k] = rad * (ddth * (-st * u[k] + ct * v[k]) - dth * dth * (ct * u[k] + st * v[k]));
    }
    dz = r[VR_Z_END] - r[VR_Z_START]; /* a helix: z also moves from start to end */
    pos[2] += dz * s;
    vel[2] += dz * ds;
    acc[2] += dz * dds;
    dg = r[VR_GAMMA_END] - r[VR_GAMMA_START];
    pos[3] = r[VR_GAMMA_START] + dg * s;
    vel[3] = dg * ds;
    acc[3] = dg * dds;
}

/* The unshaped path at time t. */
static void path(const double *r, double t, double pos[4], double vel[4], double acc[4]) {
    int kind = (int)r[VR_PATH], k;
    double s, ds, dds;
    if (kind == 1) {
        path_via(r, t, pos, vel, acc);
        return;
    }
    if (kind == 2) {
        path_circle(r, t, pos, vel, acc);
        return;
    }
    quintic(t, r[VR_T_START], r[VR_DURATION], &s, &ds, &dds);
    for (k = 0; k < 4; k++) {
        double delta = r[END_VRS[k]] - r[START_VRS[k]];
        pos[k] = r[START_VRS[k]] + delta * s;
        vel[k] = delta * ds;
        acc[k] = delta * dds;
    }
}

/* The shaper's impulses (amplitude, delay [s]); returns their number (1: no shaping). */
static int shaper_impulses(const double *r, double amp[MAX_IMPULSES], double delay[MAX_IMPULSES]) {
    int n = 1, m, j, i, o;
    amp[0] = 1.0;
    delay[0] = 0.0;
    for (m = 0; m < 2; m++) {
        double f = r[SHAPER_VRS[m][0]], zeta = r[SHAPER_VRS[m][1]];
        int order = (int)r[SHAPER_VRS[m][2]];
        double root, K, half, a0, a1;
        if (!(f > 0.0)) continue;
        root = sqrt(1.0 - zeta * zeta);
        K = exp(-zeta * PI / root);
        half = 1.0 / (2.0 * f * root); /* half the damped period */
        a0 = 1.0 / (1.0 + K);
        a1 = K / (1.0 + K);
        for (o = 0; o < order; o++) { /* convolve with one ZV shaper: n -> 2 n impulses, merged below */
            double na[MAX_IMPULSES], nd[MAX_IMPULSES];
            int nn = 0;
            for (j = 0; j < n; j++) {
                double cand_a[2] = {amp[j] * a0, amp[j] * a1}, cand_d[2] = {delay[j], delay[j] + half};
                for (i = 0; i < 2; i++) {
                    int q, found = 0;
                    for (q = 0; q < nn; q++) {
                        if (fabs(nd[q] - cand_d[i]) <= 1e-12 * (1.0 + cand_d[i])) {
                            na[q] += cand_a[i];
                            found = 1;
                            break;
                        }
                    }
                    if (!found && nn < MAX_IMPULSES) {
                        na[nn] = cand_a[i];
                        nd[nn] = cand_d[i];
                        nn++;
                    }
                }
            }
            for (j = 0; j < nn; j++) {
                amp[j] = na[j];
                delay[j] = nd[j];
            }
            n = nn;
        }
    }
    return n;
}


ModelStatus model_initialize(ModelInstance *inst) {
    const double *r = inst->d.r;
    int m, k;
    if (!(r[VR_DURATION] > 0.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'duration' = %g must be > 0", r[VR_DURATION]);
        return MODEL_ERROR;
    }
    if (!fmu_whole_number(r[VR_PATH], 0.0, 2.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'path' = %g must be 0 (quintic), 1 (via points) or 2 "
                "(circle)", r[VR_PATH]);
        return MODEL_ERROR;
    }
    if (!fmu_whole_number(r[VR_N_VIA], 0.0, (double)MAX_VIA)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'n_via' = %g must be a whole number 0..%d", r[VR_N_VIA],
                MAX_VIA);
        return MODEL_ERROR;
    }
    if ((int)r[VR_PATH] == 1) {
        double previous = 0.0;
        for (k = 0; k < (int)r[VR_N_VIA]; k++) {
            double t = r[VRA_VIA[k][4]];
            if (!(t > previous && t < r[VR_DURATION])) {
                fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'via[%d].t' = %g must be > %g and < duration = "
                        "%g", k + 1, t, previous, r[VR_DURATION]);
                return MODEL_ERROR;
            }
            previous = t;
        }
    }
    if ((int)r[VR_PATH] == 2) {
        double c[3], u[3], v[3];
        if (!(circle_frame(r, c, u, v) > 0.0)) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "the circle of path = 2 has radius 0 (the start point lies on "
                    "its axis) or circle_axis is zero");
            return MODEL_ERROR;
        }
    }
    for (m = 0; m < 2; m++) {
        double f = r[SHAPER_VRS[m][0]], zeta = r[SHAPER_VRS[m][1]], order = r[SHAPER_VRS[m][2]];
        if (!(f >= 0.0) || !(zeta >= 0.0 && zeta < 1.0) || !fmu_whole_number(order, 1.0, 3.0)) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "shaper of mode %d: need shaper_frequency%d = %g >= 0, "
                    "0 <= shaper_damping%d = %g < 1 and shaper_order%d = %g in 1, 2, 3", m + 1, m + 1, f, m + 1, zeta,
                    m + 1, order);
            return MODEL_ERROR;
        }
    }
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst) {
    double *r = inst->d.r;
    double amp[MAX_IMPULSES], delay[MAX_IMPULSES], pos[4], vel[4], acc[4];
    int n = shaper_impulses(r, amp, delay), j, k;
    if (n == 1) {
        path(r, inst->d.time, pos, vel, acc);
    } else {
        for (k = 0; k < 4; k++) pos[k] = vel[k] = acc[k] = 0.0;
        for (j = 0; j < n; j++) {
            double p[4], v[4], a[4];
            path(r, inst->d.time - delay[j], p, v, a);
            for (k = 0; k < 4; k++) {
                pos[k] += amp[j] * p[k];
                vel[k] += amp[j] * v[k];
                acc[k] += amp[j] * a[k];
            }
        }
    }
    for (k = 0; k < 4; k++) {
        r[POS_VRS[k]] = pos[k];
        r[VEL_VRS[k]] = vel[k];
        r[ACC_VRS[k]] = acc[k];
    }
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    (void)inst;
    (void)h;
    return MODEL_OK;
}
