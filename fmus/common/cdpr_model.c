/*
 * cdpr_model.c - rigid-body model of the 4-cable CDPR (see cdpr_model.h and docs/model.md): dynamics,
 * the RK4 step and the input-output decoupling; the kinematics are in cdpr_kinematics.c, the linear algebra
 * in cdpr_linalg.c.
 *
 * Strict C99, no global or static mutable state, no allocation, no I/O: every function is pure and
 * thread-safe. Only <math.h> and <string.h> are used.
 *
 * Numerical notes
 *   - Forward dynamics uses the block structure of M = blockdiag(m I3, I_P E):
 *       translational block: divide by m;
 *       rotational block:    (I_P E)^-1 v = E^-1 (R (I_body^-1 (R^T v))),
 *     where I_body^-1 (constant) is computed once per parameter set by cdpr_params_prepare (Gaussian
 *     elimination with partial pivoting on the identity, cdpr_solve's singularity criterion) and E^-1 is
 *     applied in closed form (E = Rz(gamma) F(beta), F lower triangular, see apply_inv_E). I_P E is never
 *     formed or inverted; the error is governed by cond(I_body) and 1/|cos(beta)| separately instead of by
 *     their product.
 *   - N's rotational part is evaluated in the body frame, R (I_body e_b + w_b x I_body w_b), so that I_P
 *     is not formed either (see bias_body_of).
 *   - Xdd = M^-1 (J^T tau - N) is evaluated literally: the right-hand side J^T tau - N is formed first
 *     and M^-1 applied once. cdpr_decoupling applies the same M^-1 to each column of J^T and to N,
 *     so that f + A tau equals the forward-dynamics result up to rounding in the linear combination.
 */
#include "cdpr_internal.h"

#include <string.h>

#include "cdpr_linalg.h"

/* |cos(beta)| at or below this value is treated as the Euler-angle singularity: E^-1 would amplify by
 * more than 1e12. (cos of the double nearest pi/2 is 6.1e-17, well below.) */
#define CDPR_COS_BETA_MIN 1e-12

/* I_P = R I_body R^T (base frame). */
static void inertia_base(const CdprParams *p, const double *R, double IP[3][3])
{
    double RI[3][3];
    int i, j, k;
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            double s = 0.0;
            for (k = 0; k < 3; ++k) {
                s += R[3 * i + k] * p->inertia[k][j];
            }
            RI[i][j] = s;
        }
    }
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            double s = 0.0;
            for (k = 0; k < 3; ++k) {
                s += RI[i][k] * R[3 * j + k];
            }
            IP[i][j] = s;
        }
    }
}

/* ---------------------------------------------------------------------------------------------- */
/* dynamics                                                                                       */

/* I_body^-1 by elimination with partial pivoting on the identity (so "singular" means what it means for
 * cdpr_solve), once per parameter set instead of one solve per right-hand side. */
int cdpr_params_prepare(CdprParams *p)
{
    static const double identity[3][3] = {{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}};
    if (cdpr_solve_multi(3, &p->inertia[0][0], 3, &identity[0][0], &p->inertia_inv[0][0]) != 0) {
        memset(p->inertia_inv, 0, sizeof p->inertia_inv);
        p->inertia_singular = 1;
        return -1;
    }
    p->inertia_singular = 0;
    return 0;
}

void cdpr_mass_matrix(const CdprParams *p, const double X[6], double M[CDPR_NDOF][CDPR_NDOF])
{
    double R[3][3], E[3][3], IP[3][3];
    int i, j, k;

    cdpr_rotation(X + 3, R);
    cdpr_euler_rate_matrix(X + 3, E);
    inertia_base(p, &R[0][0], IP);

    for (i = 0; i < CDPR_NDOF; ++i) {
        for (j = 0; j < CDPR_NDOF; ++j) {
            M[i][j] = 0.0;
        }
    }
    for (i = 0; i < 3; ++i) {
        M[i][i] = p->mass;
    }
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            double s = 0.0;
            for (k = 0; k < 3; ++k) {
                s += IP[i][k] * E[k][j];
            }
            M[3 + i][3 + j] = s;
        }
    }
}

/* The rotational part of N in the body frame, R^T N[3..5], with R = R(theta) and t = trig_of(theta) given. */
static CDPR_INLINE void bias_body_of(const CdprParams *p, const double *R, const Trig *t, const double Xd[6], double nb[3])
{
    double E[3][3], Edot[3][3];
    double w[3], Ed_td[3], v[3], wb[3], Iwb[3], eb[3], Ieb[3];
    int k;

    euler_rate_of(t, E);
    euler_rate_dot_of(t, Xd + 3, Edot);

    /* With I_P = R I_body R^T: I_P Edot theta_dot + omega x (I_P omega) = R (I_body e_b + w_b x (I_body w_b)),
     * w_b = R^T omega and e_b = R^T Edot theta_dot (body frame; a rotation preserves the cross product). */
    mat3_vec(&E[0][0], Xd + 3, w);        /* omega = E theta_dot */
    mat3_vec(&Edot[0][0], Xd + 3, Ed_td); /* Edot theta_dot */
    mat3T_vec(R, w, wb);
    mat3T_vec(R, Ed_td, eb);
    mat3_vec(&p->inertia[0][0], wb, Iwb);
    mat3_vec(&p->inertia[0][0], eb, Ieb);
    cross3(wb, Iwb, v);
    for (k = 0; k < 3; ++k) {
        nb[k] = Ieb[k] + v[k];
    }
}

/* N with R = R(theta) and t = trig_of(theta) given: see cdpr_bias_vector. */
static CDPR_INLINE void bias_of(const CdprParams *p, const double *R, const Trig *t, const double Xd[6], double N[CDPR_NDOF])
{
    double nb[3];
    bias_body_of(p, R, t, Xd, nb);
    N[0] = 0.0;
    N[1] = 0.0;
    N[2] = p->mass * p->g;
    mat3_vec(R, nb, N + 3);
}

void cdpr_bias_vector(const CdprParams *p, const double X[6], const double Xd[6], double N[CDPR_NDOF])
{
    double R[3][3];
    Trig t;
    trig_of(X + 3, &t);
    rotation_of(&t, R);
    bias_of(p, &R[0][0], &t, Xd, N);
}

/* out = E^-1 v. E = Rz(gamma) F with F = [[cb,0,0],[0,1,0],[-sb,0,1]], so
 * E^-1 v = F^-1 (Rz^T v): forward substitution on the lower-triangular F. The caller has checked cb. */
static void apply_inv_E(double cb, double sb, double cg, double sg, const double v[3], double out[3])
{
    double r0 = cg * v[0] + sg * v[1];
    double r1 = -sg * v[0] + cg * v[1];
    double r2 = v[2];
    out[0] = r0 / cb;
    out[1] = r1;
    out[2] = r2 + sb * out[0];
}

/* Everything needed to apply M^-1 at one pose. */
typedef struct {
    double R[3][3];
    double cb, sb, cg, sg;
    double mass;
    const double *inertia_inv; /* I_body^-1, row-major 3x3 */
} MinvCtx;

static int minv_init(const CdprParams *p, const double *R, const Trig *t, MinvCtx *c)
{
    memcpy(c->R, R, sizeof c->R);
    c->cb = t->cb;
    c->sb = t->sb;
    c->cg = t->cg;
    c->sg = t->sg;
    c->mass = p->mass;
    c->inertia_inv = &p->inertia_inv[0][0];
    if (p->inertia_singular) {
        return -1; /* I_body singular to working precision (cdpr_params_prepare) */
    }
    if (!(fabs(c->cb) > CDPR_COS_BETA_MIN)) {
        return -1; /* Euler-angle singularity (or NaN) */
    }
    if (!(c->mass > 0.0)) {
        return -1; /* non-positive or NaN mass: the translational block is singular/invalid */
    }
    return 0;
}

/* out = M^-1 v (6-vectors). */
static CDPR_INLINE int minv_apply(const MinvCtx *c, const double v[6], double out[6])
{
    double y[3], z[3], wdot[3];
    int k;
    for (k = 0; k < 3; ++k) {
        out[k] = v[k] / c->mass;
    }
    /* I_P^-1 v_rot = R I_body^-1 R^T v_rot */
    mat3T_vec(&c->R[0][0], v + 3, y);
    mat3_vec(c->inertia_inv, y, z);
    mat3_vec(&c->R[0][0], z, wdot);
    apply_inv_E(c->cb, c->sb, c->cg, c->sg, wdot, out + 3);
    return 0;
}

/* Xdd = M^-1 (J^T tau - N) with R = R(t), t the trig of X's Euler angles and J^T at X given; -1 when M is
 * singular (Xdd zero). The tail of forward_dynamics_at, and of cdpr_rk4_step_cables's stages. */
static CDPR_INLINE int dynamics_with_JT(const CdprParams *p, const double Xd[6], const double *R, const Trig *t,
                                        const double JT[CDPR_NDOF][CDPR_NCABLES], const double tau[CDPR_NCABLES],
                                        double Xdd[CDPR_NDOF])
{
    double N[CDPR_NDOF], rhs[CDPR_NDOF];
    MinvCtx c;
    int i, k;

    if (minv_init(p, R, t, &c) != 0) {
        memset(Xdd, 0, CDPR_NDOF * sizeof(double));
        return -1;
    }
    bias_of(p, R, t, Xd, N);
    for (k = 0; k < CDPR_NDOF; ++k) {
        double s = 0.0;
        for (i = 0; i < CDPR_NCABLES; ++i) {
            s += JT[k][i] * tau[i];
        }
        rhs[k] = s - N[k];
    }
    minv_apply(&c, rhs, Xdd);
    return 0;
}

/* Forward dynamics with the sines and cosines of X's Euler angles given (t = trig_of(X + 3) or as accurate). */
static int forward_dynamics_at(const CdprParams *p, const double X[6], const double Xd[6],
                               const double tau[CDPR_NCABLES], const Trig *t, double Xdd[CDPR_NDOF])
{
    double JT[CDPR_NDOF][CDPR_NCABLES], R[3][3];

    rotation_of(t, R); /* the Euler angles' sines and cosines once for J^T, M^-1 and N */
    if (cdpr_wrench_at(p, X, &R[0][0], JT, NULL) != 0) {
        memset(Xdd, 0, CDPR_NDOF * sizeof(double));
        return -1;
    }
    return dynamics_with_JT(p, Xd, &R[0][0], t, JT, tau, Xdd);
}

int cdpr_forward_dynamics(const CdprParams *p, const double X[6], const double Xd[6],
                          const double tau[CDPR_NCABLES], double Xdd[CDPR_NDOF])
{
    Trig t;
    trig_of(X + 3, &t);
    return forward_dynamics_at(p, X, Xd, tau, &t, Xdd);
}

int cdpr_forward_dynamics_wrench(const CdprParams *p, const double X[6], const double Xd[6],
                                 const double wrench[CDPR_NDOF], double Xdd[CDPR_NDOF])
{
    double N[CDPR_NDOF], rhs[CDPR_NDOF], R[3][3];
    MinvCtx c;
    Trig t;
    int k;

    trig_of(X + 3, &t);
    rotation_of(&t, R);
    if (minv_init(p, &R[0][0], &t, &c) != 0) {
        memset(Xdd, 0, CDPR_NDOF * sizeof(double));
        return -1;
    }
    bias_of(p, &R[0][0], &t, Xd, N);
    for (k = 0; k < CDPR_NDOF; ++k) rhs[k] = wrench[k] - N[k];
    minv_apply(&c, rhs, Xdd);
    return 0;
}

/* |delta| up to which trig_shifted uses the series below: their first omitted terms, delta^9 / 9! and
 * delta^10 / 10!, are below 1e-20 of the terms kept. Beyond it (fast spin or long steps) the library's sincos. */
#define CDPR_TRIG_SHIFT_MAX 0.015625

/* sin(theta1) and cos(theta1) from s0 = sin(theta0) and c0 = cos(theta0): with delta = theta1 - theta0
 * (exact when the two angles are within a factor of 2 of each other, Sterbenz's lemma; else rounded by half
 * an ulp of delta), sin(theta0 + delta) = s0 + (s0 (cos(delta) - 1) + c0 sin(delta)) and cos(theta0 + delta)
 * = c0 + (c0 (cos(delta) - 1) - s0 sin(delta)), with sin(delta) and cos(delta) - 1 from their Taylor series
 * (Horner in delta^2): within about an ulp of the library's values (tests/test_rk4_core.py), at a fraction
 * of the cost. */
static CDPR_INLINE void sincos_shifted(double s0, double c0, double theta0, double theta1, double *s1, double *c1)
{
    double d = theta1 - theta0;
    if (!(fabs(d) <= CDPR_TRIG_SHIFT_MAX)) { /* also NaN */
        sincos_of(theta1, s1, c1);
        return;
    }
    {
        double d2 = d * d;
        double sd = d + d * d2 * (-1.0 / 6.0 + d2 * (1.0 / 120.0 + d2 * (-1.0 / 5040.0)));
        double cm1 = d2 * (-0.5 + d2 * (1.0 / 24.0 + d2 * (-1.0 / 720.0 + d2 * (1.0 / 40320.0))));
        *s1 = s0 + (s0 * cm1 + c0 * sd);
        *c1 = c0 + (c0 * cm1 - s0 * sd);
    }
}

/* The Trig of the angles theta1 from the Trig t0 of the nearby angles theta0 (see sincos_shifted). */
static CDPR_INLINE void trig_shifted(const Trig *t0, const double theta0[3], const double theta1[3], Trig *t)
{
    sincos_shifted(t0->sa, t0->ca, theta0[0], theta1[0], &t->sa, &t->ca);
    sincos_shifted(t0->sb, t0->cb, theta0[1], theta1[1], &t->sb, &t->cb);
    sincos_shifted(t0->sg, t0->cg, theta0[2], theta1[2], &t->sg, &t->cg);
}

/* ds/dt = [Xd; Xdd] of the state s = [X; Xd] with its Euler angles' trig t. */
static int state_rate_at(const CdprParams *p, const double s[12], const double tau[CDPR_NCABLES], const Trig *t,
                         double ds[12])
{
    int k;
    for (k = 0; k < 6; ++k) {
        ds[k] = s[6 + k];
    }
    return forward_dynamics_at(p, s, s + 6, tau, t, ds + 6);
}

int cdpr_state_rate(const CdprParams *p, const double s[12], const double tau[CDPR_NCABLES], double ds[12])
{
    Trig t;
    trig_of(s + 3, &t);
    return state_rate_at(p, s, tau, &t, ds);
}

int cdpr_rk4_step(const CdprParams *p, const double s[12], const double tau[CDPR_NCABLES], double dt,
                  double out[12])
{
    double k1[12], k2[12], k3[12], k4[12], tmp[12];
    Trig t0, t;
    int k, bad;

    trig_of(s + 3, &t0);
    bad = state_rate_at(p, s, tau, &t0, k1);
    for (k = 0; k < 12; ++k) {
        tmp[k] = s[k] + 0.5 * dt * k1[k];
    }
    trig_shifted(&t0, s + 3, tmp + 3, &t);
    bad |= state_rate_at(p, tmp, tau, &t, k2);
    for (k = 0; k < 12; ++k) {
        tmp[k] = s[k] + 0.5 * dt * k2[k];
    }
    trig_shifted(&t0, s + 3, tmp + 3, &t);
    bad |= state_rate_at(p, tmp, tau, &t, k3);
    for (k = 0; k < 12; ++k) {
        tmp[k] = s[k] + dt * k3[k];
    }
    trig_shifted(&t0, s + 3, tmp + 3, &t);
    bad |= state_rate_at(p, tmp, tau, &t, k4);
    for (k = 0; k < 12; ++k) {
        out[k] = s[k] + dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);
    }
    for (k = 0; k < 12; ++k) {
        bad |= !isfinite(out[k]);
    }
    return bad ? -1 : 0;
}

/* One stage of cdpr_rk4_step_cables: ds/dt of s with its trig t; the chords and their rates from one J^T (as
 * cdpr_cable_length_rates computes them), the tensions from the caller, J^T reused by the dynamics. */
static int cable_stage(const CdprParams *p, const double s[12], const Trig *t, int stage,
                       CdprStageTensions tensions, void *ctx, double ds[12])
{
    double R[3][3], E[3][3], JT[CDPR_NDOF][CDPR_NCABLES], twist[CDPR_NDOF], L[CDPR_NCABLES], Ld[CDPR_NCABLES],
        tau[CDPR_NCABLES];
    int i, k, status;
    rotation_of(t, R);
    euler_rate_of(t, E);
    for (k = 0; k < 3; ++k) {
        twist[k] = s[6 + k];
        twist[3 + k] = E[k][0] * s[9] + E[k][1] * s[10] + E[k][2] * s[11];
    }
    if (cdpr_wrench_at(p, s, &R[0][0], JT, L) != 0) {
        return -1;
    }
    for (i = 0; i < CDPR_NCABLES; ++i) {
        double sum = 0.0;
        for (k = 0; k < CDPR_NDOF; ++k) {
            sum += JT[k][i] * twist[k];
        }
        Ld[i] = -sum;
    }
    status = tensions(ctx, stage, L, Ld, tau);
    if (status != 0) {
        return status;
    }
    for (k = 0; k < 6; ++k) {
        ds[k] = s[6 + k];
    }
    return dynamics_with_JT(p, s + 6, &R[0][0], t, JT, tau, ds + 6);
}

int cdpr_rk4_step_cables(const CdprParams *p, const double s[12], double dt, CdprStageTensions tensions, void *ctx,
                         double out[12])
{
    static const double at[4] = {0.0, 0.5, 0.5, 1.0};
    double k[4][12], tmp[12];
    Trig t0, t;
    int stage, j, status;

    trig_of(s + 3, &t0);
    for (stage = 0; stage < 4; ++stage) {
        if (stage == 0) {
            memcpy(tmp, s, sizeof tmp);
            t = t0;
        } else {
            for (j = 0; j < 12; ++j) {
                tmp[j] = s[j] + at[stage] * dt * k[stage - 1][j];
            }
            trig_shifted(&t0, s + 3, tmp + 3, &t);
        }
        status = cable_stage(p, tmp, &t, stage, tensions, ctx, k[stage]);
        if (status != 0) {
            return status;
        }
    }
    for (j = 0; j < 12; ++j) {
        out[j] = s[j] + dt / 6.0 * (k[0][j] + 2.0 * k[1][j] + 2.0 * k[2][j] + k[3][j]);
    }
    for (j = 0; j < 12; ++j) {
        if (!isfinite(out[j])) {
            return -1;
        }
    }
    return 0;
}

#if CDPR_NCABLES == 4
/* A column i = S M^-1 (J^T column i), f = -S M^-1 N: one block-structured M^-1 application per
 * column (five in all); no inverse is formed. On failure A and f are set to zero. */
int cdpr_decoupling(const CdprParams *p, const double X[6], const double Xd[6],
                    double A[CDPR_NCABLES][CDPR_NCABLES], double f[CDPR_NCABLES])
{
    const int sel[CDPR_NCABLES] = {0, 1, 2, 5};
    double JT[CDPR_NDOF][CDPR_NCABLES], N[CDPR_NDOF], col[CDPR_NDOF], out[CDPR_NDOF], R[3][3];
    MinvCtx c;
    Trig t;
    int i, k;

    trig_of(X + 3, &t);
    rotation_of(&t, R);
    if (cdpr_wrench_at(p, X, &R[0][0], JT, NULL) != 0 || minv_init(p, &R[0][0], &t, &c) != 0) {
        memset(A, 0, sizeof(double) * CDPR_NCABLES * CDPR_NCABLES);
        memset(f, 0, sizeof(double) * CDPR_NCABLES);
        return -1;
    }
    for (i = 0; i < CDPR_NCABLES; ++i) {
        for (k = 0; k < CDPR_NDOF; ++k) {
            col[k] = JT[k][i];
        }
        if (minv_apply(&c, col, out) != 0) {
            memset(A, 0, sizeof(double) * CDPR_NCABLES * CDPR_NCABLES);
            memset(f, 0, sizeof(double) * CDPR_NCABLES);
            return -1;
        }
        for (k = 0; k < CDPR_NCABLES; ++k) {
            A[k][i] = out[sel[k]];
        }
    }
    bias_of(p, &R[0][0], &t, Xd, N);
    if (minv_apply(&c, N, out) != 0) {
        memset(A, 0, sizeof(double) * CDPR_NCABLES * CDPR_NCABLES);
        memset(f, 0, sizeof(double) * CDPR_NCABLES);
        return -1;
    }
    for (k = 0; k < CDPR_NCABLES; ++k) {
        f[k] = -out[sel[k]];
    }
    return 0;
}
#endif
