/*
 * cdpr_model.c - rigid-body model of the 4-cable CDPR (see cdpr_model.h and DESIGN.md).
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
#if defined(__linux__) && !defined(_GNU_SOURCE)
#define _GNU_SOURCE /* sincos (glibc), see trig_of */
#endif
#include <math.h>
#include <string.h>

#include "cdpr_model.h"

/* Machine epsilon of IEEE double (DBL_EPSILON; <float.h> is deliberately not used). */
#define CDPR_EPS 2.220446049250313e-16

/* |cos(beta)| at or below this value is treated as the Euler-angle singularity: E^-1 would amplify by
 * more than 1e12. (cos of the double nearest pi/2 is 6.1e-17, well below.) */
#define CDPR_COS_BETA_MIN 1e-12

/* A cable is degenerate when its length is not above this many ulps of the magnitude of the two
 * points whose difference gives it (then the direction u_i is rounding noise). */
#define CDPR_LENGTH_REL_TOL (16.0 * CDPR_EPS)

/* ---------------------------------------------------------------------------------------------- */
/* small 3-vector / 3x3 helpers                                                                   */

/* The helpers below are called a dozen times per right-hand side; GCC's -O2 size heuristics would keep them
 * out of line, and the calls cost more than the arithmetic. Forcing them inline does not change a result. */
#if defined(__GNUC__)
#define CDPR_INLINE inline __attribute__((always_inline))
#else
#define CDPR_INLINE inline
#endif

/* 3x3 matrices are passed to the helpers as row-major `const double *` (&A[0][0]): ISO C before C2X
 * does not convert `double (*)[3]` to `const double (*)[3]` implicitly. */

/* out = A v */
static CDPR_INLINE void mat3_vec(const double *A, const double v[3], double out[3])
{
    int i;
    for (i = 0; i < 3; ++i) {
        out[i] = A[3 * i] * v[0] + A[3 * i + 1] * v[1] + A[3 * i + 2] * v[2];
    }
}

/* out = A^T v */
static CDPR_INLINE void mat3T_vec(const double *A, const double v[3], double out[3])
{
    int i;
    for (i = 0; i < 3; ++i) {
        out[i] = A[i] * v[0] + A[3 + i] * v[1] + A[6 + i] * v[2];
    }
}

static CDPR_INLINE void cross3(const double a[3], const double b[3], double out[3])
{
    double c0 = a[1] * b[2] - a[2] * b[1];
    double c1 = a[2] * b[0] - a[0] * b[2];
    double c2 = a[0] * b[1] - a[1] * b[0];
    out[0] = c0;
    out[1] = c1;
    out[2] = c2;
}

static CDPR_INLINE double norm3(const double v[3])
{
    return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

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
/* kinematics                                                                                     */

/* Cosines and sines of the Euler angles theta = [alpha, beta, gamma], evaluated once per pose and shared by
 * R, E and dE/dt (the values are those each of them would compute itself: results are unchanged). */
typedef struct {
    double ca, sa, cb, sb, cg, sg;
} Trig;

/* sin(x) and cos(x); glibc's sincos returns exactly its sin and cos, with one argument reduction */
static CDPR_INLINE void sincos_of(double x, double *s, double *c)
{
#if defined(__GLIBC__)
    sincos(x, s, c);
#else
    *s = sin(x);
    *c = cos(x);
#endif
}

static void trig_of(const double theta[3], Trig *t)
{
    sincos_of(theta[0], &t->sa, &t->ca);
    sincos_of(theta[1], &t->sb, &t->cb);
    sincos_of(theta[2], &t->sg, &t->cg);
}

static void rotation_of(const Trig *t, double R[3][3])
{
    double ca = t->ca, sa = t->sa, cb = t->cb, sb = t->sb, cg = t->cg, sg = t->sg;

    /* paper eq. 2 */
    R[0][0] = cb * cg;
    R[0][1] = cg * sa * sb - ca * sg;
    R[0][2] = ca * cg * sb + sa * sg;
    R[1][0] = cb * sg;
    R[1][1] = ca * cg + sa * sb * sg;
    R[1][2] = -cg * sa + ca * sb * sg;
    R[2][0] = -sb;
    R[2][1] = cb * sa;
    R[2][2] = ca * cb;
}

void cdpr_rotation(const double theta[3], double R[3][3])
{
    Trig t;
    trig_of(theta, &t);
    rotation_of(&t, R);
}

static void euler_rate_of(const Trig *t, double E[3][3])
{
    double cb = t->cb, sb = t->sb, cg = t->cg, sg = t->sg;

    /* paper eq. 5 (alpha does not enter) */
    E[0][0] = cb * cg;
    E[0][1] = -sg;
    E[0][2] = 0.0;
    E[1][0] = cb * sg;
    E[1][1] = cg;
    E[1][2] = 0.0;
    E[2][0] = -sb;
    E[2][1] = 0.0;
    E[2][2] = 1.0;
}

void cdpr_euler_rate_matrix(const double theta[3], double E[3][3])
{
    Trig t;
    trig_of(theta, &t);
    euler_rate_of(&t, E);
}

static void euler_rate_dot_of(const Trig *t, const double theta_dot[3], double Edot[3][3])
{
    double cb = t->cb, sb = t->sb, cg = t->cg, sg = t->sg;
    double bd = theta_dot[1], gd = theta_dot[2];

    Edot[0][0] = -sb * cg * bd - cb * sg * gd;
    Edot[0][1] = -cg * gd;
    Edot[0][2] = 0.0;
    Edot[1][0] = -sb * sg * bd + cb * cg * gd;
    Edot[1][1] = -sg * gd;
    Edot[1][2] = 0.0;
    Edot[2][0] = -cb * bd;
    Edot[2][1] = 0.0;
    Edot[2][2] = 0.0;
}

void cdpr_euler_rate_matrix_dot(const double theta[3], const double theta_dot[3], double Edot[3][3])
{
    Trig t;
    trig_of(theta, &t);
    euler_rate_dot_of(&t, theta_dot, Edot);
}

/* Cable vector d_i = a_i - p - R b_i, with rb = R b_i, and the scale |a_i| + |p + R b_i| used to
 * judge whether its length is meaningful. */
static void cable_vector(const CdprParams *p, const double X[6], const double *R, int i,
                         double rb[3], double d[3], double *scale)
{
    double q[3];
    int k;
    mat3_vec(R, p->attach[i], rb);
    for (k = 0; k < 3; ++k) {
        q[k] = X[k] + rb[k];
        d[k] = p->anchor[i][k] - q[k];
    }
    *scale = norm3(p->anchor[i]) + norm3(q);
}

void cdpr_cable_lengths(const CdprParams *p, const double X[6], double lengths[CDPR_NCABLES])
{
    double R[3][3];
    int i;
    cdpr_rotation(X + 3, R);
    for (i = 0; i < CDPR_NCABLES; ++i) {
        double rb[3], d[3], scale;
        cable_vector(p, X, &R[0][0], i, rb, d, &scale);
        lengths[i] = norm3(d);
    }
}

/* J^T at pose X with R = R(X): see cdpr_wrench_matrix. */
static int wrench_of(const CdprParams *p, const double X[6], const double *R, double JT[CDPR_NDOF][CDPR_NCABLES],
                     double lengths[CDPR_NCABLES])
{
    int i, k, status = 0;
    for (i = 0; i < CDPR_NCABLES; ++i) {
        double rb[3], d[3], u[3], m[3], q[3], L2, s2, L, inv_L;
        mat3_vec(R, p->attach[i], rb);
        for (k = 0; k < 3; ++k) {
            q[k] = X[k] + rb[k];
            d[k] = p->anchor[i][k] - q[k];
        }
        L2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        L = sqrt(L2);
        if (lengths != NULL) {
            lengths[i] = L;
        }
        /* Fast acceptance without the two norms of the scale |a_i| + |q| <= sqrt(2 (|a_i|^2 + |q|^2)): with the
         * factor 4 (not 2) the test implies L > sqrt(2) tol scale, far from any rounding of the exact test.
         * Anything else (short, NaN, inf) takes the exact test of cable_vector's scale. */
        s2 = p->anchor[i][0] * p->anchor[i][0] + p->anchor[i][1] * p->anchor[i][1] + p->anchor[i][2] * p->anchor[i][2]
             + q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
        if (!(isfinite(L2) && L2 > 4.0 * CDPR_LENGTH_REL_TOL * CDPR_LENGTH_REL_TOL * s2)) {
            double scale = norm3(p->anchor[i]) + norm3(q);
            /* NaN and inf fail too */
            if (!isfinite(L) || !(L > 0.0) || !(L > CDPR_LENGTH_REL_TOL * scale)) {
                for (k = 0; k < CDPR_NDOF; ++k) {
                    JT[k][i] = 0.0;
                }
                status = -1;
                continue;
            }
        }
        inv_L = 1.0 / L;
        for (k = 0; k < 3; ++k) {
            u[k] = d[k] * inv_L;
        }
        cross3(rb, u, m);
        for (k = 0; k < 3; ++k) {
            JT[k][i] = u[k];
            JT[k + 3][i] = m[k];
        }
    }
    return status;
}

/* On failure (-1) the column of a degenerate cable is set to zero; the others are still valid. */
int cdpr_wrench_matrix(const CdprParams *p, const double X[6], double JT[CDPR_NDOF][CDPR_NCABLES],
                       double lengths[CDPR_NCABLES])
{
    double R[3][3];
    cdpr_rotation(X + 3, R);
    return wrench_of(p, X, &R[0][0], JT, lengths);
}

/* ---------------------------------------------------------------------------------------------- */
/* dynamics                                                                                       */

static int solve_multi(int n, const double *A, int m, const double *B, double *X);

/* I_body^-1 by elimination with partial pivoting on the identity (so "singular" means what it means for
 * cdpr_solve), once per parameter set instead of one solve per right-hand side. */
int cdpr_params_prepare(CdprParams *p)
{
    static const double identity[3][3] = {{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}};
    if (solve_multi(3, &p->inertia[0][0], 3, &identity[0][0], &p->inertia_inv[0][0]) != 0) {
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

/* Forward dynamics with the sines and cosines of X's Euler angles given (t = trig_of(X + 3) or as accurate). */
static int forward_dynamics_at(const CdprParams *p, const double X[6], const double Xd[6],
                               const double tau[CDPR_NCABLES], const Trig *t, double Xdd[CDPR_NDOF])
{
    double JT[CDPR_NDOF][CDPR_NCABLES], N[CDPR_NDOF], rhs[CDPR_NDOF], R[3][3];
    MinvCtx c;
    int i, k;

    rotation_of(t, R); /* the Euler angles' sines and cosines once for J^T, M^-1 and N */
    if (wrench_of(p, X, &R[0][0], JT, NULL) != 0 || minv_init(p, &R[0][0], t, &c) != 0) {
        memset(Xdd, 0, CDPR_NDOF * sizeof(double));
        return -1;
    }
    bias_of(p, &R[0][0], t, Xd, N);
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

int cdpr_forward_dynamics(const CdprParams *p, const double X[6], const double Xd[6],
                          const double tau[CDPR_NCABLES], double Xdd[CDPR_NDOF])
{
    Trig t;
    trig_of(X + 3, &t);
    return forward_dynamics_at(p, X, Xd, tau, &t, Xdd);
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
    if (wrench_of(p, X, &R[0][0], JT, NULL) != 0 || minv_init(p, &R[0][0], &t, &c) != 0) {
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

/* ---------------------------------------------------------------------------------------------- */
/* linear algebra                                                                                 */

#define CDPR_NMAX 6

/* Cyclic Jacobi. The matrix is copied, symmetrized (S_ij/2 + S_ji/2, exact for a symmetric S) and
 * scaled by a power of two (exact).
 * Sweeps over all pairs (p < q) until the off-diagonal Frobenius norm is <= 1e-15 of the Frobenius
 * norm of S, at most 50 sweeps (in practice at most 7 for n <= 6). Each rotation zeroes a_pq, using the
 * stable smaller-angle formulas (t = tan of the rotation angle, |t| <= 1; Rutishauser / Numerical
 * Recipes). An a_pq below 1e-18 of both |a_pp| and |a_qq| is simply set to zero.
 * Eigenvalues are returned ascending; the eigenvector columns of V are permuted with them and each
 * column's sign is fixed so that its largest-magnitude component (the first one on ties) is positive.
 * For n < 1 or n > 6 nothing is written. */
void cdpr_symmetric_eigen(int n, const double *S, double *w, double *V)
{
    double a[CDPR_NMAX][CDPR_NMAX], v[CDPR_NMAX][CDPR_NMAX], d[CDPR_NMAX];
    double frob2 = 0.0, tol2, amax = 0.0, scale = 1.0;
    int i, j, k, sweep, pp, qq, e2 = 0;

    if (n < 1 || n > CDPR_NMAX) {
        return;
    }
    for (i = 0; i < n; ++i) {
        for (j = 0; j < n; ++j) {
            a[i][j] = 0.5 * S[i * n + j] + 0.5 * S[j * n + i];
            v[i][j] = (i == j) ? 1.0 : 0.0;
            if (fabs(a[i][j]) > amax) {
                amax = fabs(a[i][j]);
            }
        }
    }
    /* Scale by an exact power of two so that the largest entry is in [0.5, 1): the squared norms below
     * can then neither overflow nor underflow. Undone on the eigenvalues at the end. */
    if (amax > 0.0 && isfinite(amax)) {
        (void)frexp(amax, &e2);
        scale = ldexp(1.0, -e2);
        for (i = 0; i < n; ++i) {
            for (j = 0; j < n; ++j) {
                a[i][j] *= scale;
            }
        }
    } else {
        e2 = 0;
    }
    for (i = 0; i < n; ++i) {
        for (j = 0; j < n; ++j) {
            frob2 += a[i][j] * a[i][j];
        }
    }
    tol2 = 1e-30 * frob2; /* (1e-15)^2 */

    for (sweep = 0; sweep < 50; ++sweep) {
        double off2 = 0.0;
        for (i = 0; i < n; ++i) {
            for (j = 0; j < n; ++j) {
                if (i != j) {
                    off2 += a[i][j] * a[i][j];
                }
            }
        }
        if (!(off2 > tol2)) { /* also stops on NaN */
            break;
        }
        for (pp = 0; pp < n - 1; ++pp) {
            for (qq = pp + 1; qq < n; ++qq) {
                double apq = a[pp][qq];
                double app = a[pp][pp], aqq = a[qq][qq];
                double theta, t, cs, sn;
                if (!(fabs(apq) > 0.0)) {
                    continue; /* already zero (or NaN: nothing sensible to do) */
                }
                /* negligible against both diagonal entries: 100 |a_pq| below half an ulp of each */
                if (fabs(apq) <= 1e-18 * fabs(app) && fabs(apq) <= 1e-18 * fabs(aqq)) {
                    a[pp][qq] = 0.0;
                    a[qq][pp] = 0.0;
                    continue;
                }
                theta = (aqq - app) / (2.0 * apq);
                if (fabs(theta) > 1e150) {
                    t = 0.5 / theta;
                } else {
                    t = 1.0 / (fabs(theta) + sqrt(theta * theta + 1.0));
                    if (theta < 0.0) {
                        t = -t;
                    }
                }
                cs = 1.0 / sqrt(t * t + 1.0);
                sn = t * cs;
                /* A <- J^T A J with J the rotation in the (p, q) plane: columns then rows */
                for (k = 0; k < n; ++k) {
                    double akp = a[k][pp], akq = a[k][qq];
                    a[k][pp] = cs * akp - sn * akq;
                    a[k][qq] = sn * akp + cs * akq;
                }
                for (k = 0; k < n; ++k) {
                    double apk = a[pp][k], aqk = a[qq][k];
                    a[pp][k] = cs * apk - sn * aqk;
                    a[qq][k] = sn * apk + cs * aqk;
                }
                /* exact values on the pivot entries (standard Jacobi update) */
                a[pp][pp] = app - t * apq;
                a[qq][qq] = aqq + t * apq;
                a[pp][qq] = 0.0;
                a[qq][pp] = 0.0;
                for (k = 0; k < n; ++k) {
                    double vkp = v[k][pp], vkq = v[k][qq];
                    v[k][pp] = cs * vkp - sn * vkq;
                    v[k][qq] = sn * vkp + cs * vkq;
                }
            }
        }
    }

    for (i = 0; i < n; ++i) {
        d[i] = ldexp(a[i][i], e2);
    }
    /* selection sort, ascending, columns of v follow */
    for (i = 0; i < n - 1; ++i) {
        int imin = i;
        for (j = i + 1; j < n; ++j) {
            if (d[j] < d[imin]) {
                imin = j;
            }
        }
        if (imin != i) {
            double tmp = d[i];
            d[i] = d[imin];
            d[imin] = tmp;
            for (k = 0; k < n; ++k) {
                tmp = v[k][i];
                v[k][i] = v[k][imin];
                v[k][imin] = tmp;
            }
        }
    }
    /* sign convention */
    for (j = 0; j < n; ++j) {
        int kmax = 0;
        for (k = 1; k < n; ++k) {
            if (fabs(v[k][j]) > fabs(v[kmax][j])) {
                kmax = k;
            }
        }
        if (v[kmax][j] < 0.0) {
            for (k = 0; k < n; ++k) {
                v[k][j] = -v[k][j];
            }
        }
    }
    for (i = 0; i < n; ++i) {
        w[i] = d[i];
        for (j = 0; j < n; ++j) {
            V[i * n + j] = v[i][j];
        }
    }
}

/* Gaussian elimination with partial pivoting on local copies of A and b (so x may alias b).
 * Singular to working precision: a pivot (the largest remaining entry of its column) of magnitude
 * <= n * eps * max|A_ij| (eps = 2.22e-16), or a zero / non-finite matrix. With partial pivoting such a
 * pivot means cond(A) >~ 1 / (n eps), i.e. the solution would carry no correct digits.
 * For n < 1 or n > 6, or when singular, returns -1 and x is left untouched.
 * solve_multi does this for the m right-hand sides of B (n x m, row-major) at once into X (n x m); each
 * column goes through exactly the operations of a single-right-hand-side solve. */
static int solve_multi(int n, const double *A, int m, const double *B, double *X)
{
    double a[CDPR_NMAX][CDPR_NMAX], r[CDPR_NMAX][CDPR_NMAX];
    double scale = 0.0, tol;
    int i, j, k, c;

    if (n < 1 || n > CDPR_NMAX || m < 1 || m > CDPR_NMAX) {
        return -1;
    }
    for (i = 0; i < n; ++i) {
        for (j = 0; j < n; ++j) {
            double aij = A[i * n + j];
            a[i][j] = aij;
            if (fabs(aij) > scale) {
                scale = fabs(aij);
            }
        }
        for (c = 0; c < m; ++c) {
            r[i][c] = B[i * m + c];
        }
    }
    if (!(scale > 0.0) || !isfinite(scale)) {
        return -1; /* zero matrix, or inf/NaN (a NaN entry is caught at its pivot below) */
    }
    tol = (double)n * CDPR_EPS * scale;

    for (k = 0; k < n; ++k) {
        int piv = k;
        double pmax = fabs(a[k][k]);
        for (i = k + 1; i < n; ++i) {
            if (fabs(a[i][k]) > pmax) {
                pmax = fabs(a[i][k]);
                piv = i;
            }
        }
        if (!(pmax > tol)) { /* also catches NaN */
            return -1;
        }
        if (piv != k) {
            double tmp;
            for (j = k; j < n; ++j) {
                tmp = a[k][j];
                a[k][j] = a[piv][j];
                a[piv][j] = tmp;
            }
            for (c = 0; c < m; ++c) {
                tmp = r[k][c];
                r[k][c] = r[piv][c];
                r[piv][c] = tmp;
            }
        }
        for (i = k + 1; i < n; ++i) {
            double l = a[i][k] / a[k][k];
            for (j = k + 1; j < n; ++j) {
                a[i][j] -= l * a[k][j];
            }
            for (c = 0; c < m; ++c) {
                r[i][c] -= l * r[k][c];
            }
            a[i][k] = 0.0;
        }
    }
    for (c = 0; c < m; ++c) {
        for (i = n - 1; i >= 0; --i) {
            double s = r[i][c];
            for (j = i + 1; j < n; ++j) {
                s -= a[i][j] * r[j][c];
            }
            r[i][c] = s / a[i][i];
        }
    }
    for (i = 0; i < n; ++i) {
        for (c = 0; c < m; ++c) {
            X[i * m + c] = r[i][c];
        }
    }
    return 0;
}

int cdpr_solve(int n, const double *A, const double *b, double *x)
{
    return solve_multi(n, A, 1, b, x);
}

/* ---------------------------------------------------------------------------------------------- */
/* 2-norm condition number of a 4 x 4 matrix                                                      */

/* Largest finite double (DBL_MAX; <float.h> is deliberately not used). */
#define CDPR_DBL_MAX 1.7976931348623157e308
/* Cyclic Jacobi on H: a pair (p, q) is left alone when h_pq^2 <= CDPR_COND_TOL2 h_pp h_qq (|h_pq| below
 * 1e-15 of sqrt(h_pp h_qq), Demmel-Veselic's relative criterion); at most CDPR_COND_MAXSWEEP sweeps. */
#define CDPR_COND_TOL2 1e-30
#define CDPR_COND_MAXSWEEP 30

static CDPR_INLINE void cond4_range(double a, double b, double c, double d, double *lo, double *hi)
{
    double lo1 = a < b ? a : b, hi1 = a < b ? b : a, lo2 = c < d ? c : d, hi2 = c < d ? d : c;
    *lo = lo1 < lo2 ? lo1 : lo2;
    *hi = hi1 < hi2 ? hi2 : hi1;
}

static CDPR_INLINE void cond4_swap(double *x, double *y)
{
    double t;
    t = x[0]; x[0] = y[0]; y[0] = t;
    t = x[1]; x[1] = y[1]; y[1] = t;
    t = x[2]; x[2] = y[2]; y[2] = t;
    t = x[3]; x[3] = y[3]; y[3] = t;
}

/* Householder reflector of the column x on its rows k..3 (squared norm vv > 0 there): returns R_kk =
 * -sign(x_k) |x| (no cancellation in v0 = x_k - R_kk) and sets v0 and beta, H = I - beta v v^T with
 * v = (v0, x_k+1, ..., x_3). */
static CDPR_INLINE double cond4_house(double xk, double vv, double *v0, double *beta)
{
    double alpha = (xk > 0.0) ? -sqrt(vv) : sqrt(vv);
    *v0 = xk - alpha;
    *beta = 1.0 / (vv - alpha * xk);
    return alpha;
}

/* y <- H y on rows k..3 for the reflector (x, v0, beta) of cond4_house; the length-4, -3 and -2 cases */
static CDPR_INLINE void cond4_reflect4(const double *x, double *y, double v0, double beta)
{
    double t = beta * (v0 * y[0] + x[1] * y[1] + x[2] * y[2] + x[3] * y[3]);
    y[0] -= t * v0;
    y[1] -= t * x[1];
    y[2] -= t * x[2];
    y[3] -= t * x[3];
}

static CDPR_INLINE void cond4_reflect3(const double *x, double *y, double v0, double beta)
{
    double t = beta * (v0 * y[1] + x[2] * y[2] + x[3] * y[3]);
    y[1] -= t * v0;
    y[2] -= t * x[2];
    y[3] -= t * x[3];
}

static CDPR_INLINE void cond4_reflect2(const double *x, double *y, double v0, double beta)
{
    double t = beta * (v0 * y[2] + x[3] * y[3]);
    y[2] -= t * v0;
    y[3] -= t * x[3];
}

/* One Jacobi rotation of the symmetric H in the (p, q) plane, zeroing PQ = h_pq (stable smaller-angle
 * formulas, t = tan theta, |t| <= 1); (X1, Y1) and (X2, Y2) are (h_kp, h_kq) for the two other k. */
#define CDPR_COND_JACOBI(PP, QQ, PQ, X1, Y1, X2, Y2)                                        \
    do {                                                                                   \
        double g_ = (PQ), g2_ = g_ * g_;                                                   \
        if (g2_ > CDPR_COND_TOL2 * (PP) * (QQ)) {                                          \
            double hd_ = (QQ) - (PP), r_ = sqrt(hd_ * hd_ + 4.0 * g2_), t_, cs_, sn_, x_, y_; \
            t_ = (g_ + g_) / (hd_ >= 0.0 ? hd_ + r_ : hd_ - r_);                           \
            cs_ = 1.0 / sqrt(1.0 + t_ * t_);                                               \
            sn_ = t_ * cs_;                                                                \
            t_ *= g_;                                                                      \
            (PP) -= t_;                                                                    \
            (QQ) += t_;                                                                    \
            (PQ) = 0.0;                                                                    \
            x_ = (X1);                                                                     \
            y_ = (Y1);                                                                     \
            (X1) = cs_ * x_ - sn_ * y_;                                                    \
            (Y1) = sn_ * x_ + cs_ * y_;                                                    \
            x_ = (X2);                                                                     \
            y_ = (Y2);                                                                     \
            (X2) = cs_ * x_ - sn_ * y_;                                                    \
            (Y2) = sn_ * x_ + cs_ * y_;                                                    \
            rotated = 1;                                                                   \
        }                                                                                  \
    } while (0)

/* Method: A^T P = Q R (Householder QR of A^T with column pivoting, i.e. of the rows of A; R has the singular
 * values of A), then the eigenvalues of H = R R^T, the squared singular values, by cyclic Jacobi without
 * eigenvectors; cond = sqrt(max / min of them).
 *
 * Accuracy: R R^T from the rows of a pivoted R does not square the condition number as A^T A does
 * (Demmel-Veselic; it is what one-sided Jacobi on R^T computes): the Jacobi stage with its relative
 * stopping criterion has a relative error O(eps kappa(D^-1 R)^2), D = diag(row norms of R), and D^-1 R is
 * well conditioned after column pivoting (diagonal ~1, entries of magnitude <= ~1). What remains is the
 * QR's backward error, O(eps) relative to each row of A, so the result has a relative error O(eps cond(A))
 * like an SVD (numpy.linalg.cond). Measured against an 80-digit reference on 2600 matrices (decoupling
 * matrices of random states and geometries, near-singular poses, matrices of prescribed singular values with
 * repeated and clustered ones, graded, scaled and exactly singular ones): at most 2.0 eps cond(A), 3.5e-13
 * for cond <= 1e4, 0.44 eps cond(A) on the decoupling matrices (numpy.linalg.cond: 2.0 and 0.99 eps
 * cond(A)). The eigenvalues of A^T A (cdpr_symmetric_eigen) instead have errors ~eps cond(A)^2 in
 * sigma_min^2 (1e-8 at cond 1e4) and stall near 1e8 for a singular A.
 * Robustness: A is scaled by a power of two when its Frobenius norm is outside [1e-50, 1e50] (then no
 * overflow or underflow inside); a non-finite or zero A, a zero pivot column and a diagonal entry of H below
 * 1e-32 of the largest (which proves cond > 1e16: lambda_min <= min diag H, max diag H <= lambda_max)
 * return the cap at once. Repeated or clustered singular values need no special care in Jacobi. At most 30
 * sweeps; 5 were the most seen (the last one only checks), 4 typical.
 * Cost (callgrind, x86-64, gcc -O2): about 1600 instructions for a decoupling matrix of the controller and
 * 1200 for a random matrix; the eigen-decomposition of A^T A by cdpr_symmetric_eigen took 8800 and 6900. */
double cdpr_condition_number4(const double A[4][4])
{
    double c[4][4], s = 0.0, n0, n1, n2, n3, v0, beta, r00, r11, r22, q;
    double h00, h01, h02, h03, h11, h12, h13, h22, h23, h33;
    int i, j, sweep;

    for (j = 0; j < 4; ++j) { /* c[j] is row j of A: the QR below is that of A^T */
        c[j][0] = A[j][0];
        c[j][1] = A[j][1];
        c[j][2] = A[j][2];
        c[j][3] = A[j][3];
        s += (c[j][0] * c[j][0] + c[j][1] * c[j][1]) + (c[j][2] * c[j][2] + c[j][3] * c[j][3]);
    }
    if (!(s >= 1e-100 && s <= 1e100)) { /* also zero, inf and NaN */
        double amax = 0.0;
        int e;
        for (j = 0; j < 4; ++j) {
            for (i = 0; i < 4; ++i) {
                double v = fabs(c[j][i]);
                if (!(v <= CDPR_DBL_MAX)) {
                    return CDPR_COND_CAP; /* inf or NaN */
                }
                if (v > amax) {
                    amax = v;
                }
            }
        }
        if (!(amax > 0.0)) {
            return CDPR_COND_CAP;
        }
        (void)frexp(amax, &e); /* the largest entry becomes [0.5, 1); exact, also from subnormals (2^-e */
        for (j = 0; j < 4; ++j) { /* itself may overflow: e down to -1073) */
            for (i = 0; i < 4; ++i) {
                c[j][i] = ldexp(c[j][i], -e);
            }
        }
    }

    /* Householder QR with column pivoting (the remaining column of largest norm first). Afterwards R_kk =
     * r00, r11, r22, c[3][3] and R_kj = c[j][k] for j > k. A zero pivot column means A is singular. */
    n0 = c[0][0] * c[0][0] + c[0][1] * c[0][1] + c[0][2] * c[0][2] + c[0][3] * c[0][3];
    n1 = c[1][0] * c[1][0] + c[1][1] * c[1][1] + c[1][2] * c[1][2] + c[1][3] * c[1][3];
    n2 = c[2][0] * c[2][0] + c[2][1] * c[2][1] + c[2][2] * c[2][2] + c[2][3] * c[2][3];
    n3 = c[3][0] * c[3][0] + c[3][1] * c[3][1] + c[3][2] * c[3][2] + c[3][3] * c[3][3];
    if (n1 > n0 || n2 > n0 || n3 > n0) {
        if (n1 >= n2 && n1 >= n3) {
            cond4_swap(c[0], c[1]);
            n0 = n1;
        } else if (n2 >= n3) {
            cond4_swap(c[0], c[2]);
            n0 = n2;
        } else {
            cond4_swap(c[0], c[3]);
            n0 = n3;
        }
    }
    if (!(n0 > 0.0)) {
        return CDPR_COND_CAP;
    }
    r00 = cond4_house(c[0][0], n0, &v0, &beta);
    cond4_reflect4(c[0], c[1], v0, beta);
    cond4_reflect4(c[0], c[2], v0, beta);
    cond4_reflect4(c[0], c[3], v0, beta);

    n1 = c[1][1] * c[1][1] + c[1][2] * c[1][2] + c[1][3] * c[1][3];
    n2 = c[2][1] * c[2][1] + c[2][2] * c[2][2] + c[2][3] * c[2][3];
    n3 = c[3][1] * c[3][1] + c[3][2] * c[3][2] + c[3][3] * c[3][3];
    if (n2 > n1 || n3 > n1) {
        if (n2 >= n3) {
            cond4_swap(c[1], c[2]);
            n1 = n2;
        } else {
            cond4_swap(c[1], c[3]);
            n1 = n3;
        }
    }
    if (!(n1 > 0.0)) {
        return CDPR_COND_CAP;
    }
    r11 = cond4_house(c[1][1], n1, &v0, &beta);
    cond4_reflect3(c[1], c[2], v0, beta);
    cond4_reflect3(c[1], c[3], v0, beta);

    n2 = c[2][2] * c[2][2] + c[2][3] * c[2][3];
    n3 = c[3][2] * c[3][2] + c[3][3] * c[3][3];
    if (n3 > n2) {
        cond4_swap(c[2], c[3]);
        n2 = n3;
    }
    if (!(n2 > 0.0)) {
        return CDPR_COND_CAP;
    }
    r22 = cond4_house(c[2][2], n2, &v0, &beta);
    cond4_reflect2(c[2], c[3], v0, beta);
    if (c[3][3] == 0.0) {
        return CDPR_COND_CAP;
    }

    /* H = R R^T (upper triangle) */
    h00 = r00 * r00 + c[1][0] * c[1][0] + c[2][0] * c[2][0] + c[3][0] * c[3][0];
    h01 = c[1][0] * r11 + c[2][0] * c[2][1] + c[3][0] * c[3][1];
    h02 = c[2][0] * r22 + c[3][0] * c[3][2];
    h03 = c[3][0] * c[3][3];
    h11 = r11 * r11 + c[2][1] * c[2][1] + c[3][1] * c[3][1];
    h12 = c[2][1] * r22 + c[3][1] * c[3][2];
    h13 = c[3][1] * c[3][3];
    h22 = r22 * r22 + c[3][2] * c[3][2];
    h23 = c[3][2] * c[3][3];
    h33 = c[3][3] * c[3][3];

    for (sweep = 0; sweep < CDPR_COND_MAXSWEEP; ++sweep) {
        int rotated = 0;
        double dmin, dmax;
        CDPR_COND_JACOBI(h00, h11, h01, h02, h12, h03, h13);
        CDPR_COND_JACOBI(h00, h22, h02, h01, h12, h03, h23);
        CDPR_COND_JACOBI(h00, h33, h03, h01, h13, h02, h23);
        CDPR_COND_JACOBI(h11, h22, h12, h01, h02, h13, h23);
        CDPR_COND_JACOBI(h11, h33, h13, h01, h03, h12, h23);
        CDPR_COND_JACOBI(h22, h33, h23, h02, h03, h12, h13);
        if (!rotated) {
            break;
        }
        /* lambda_min <= min diag H and max diag H <= lambda_max: a tiny (or, from rounding, negative)
         * diagonal entry proves cond > 1e16, and saves the sweeps that would converge to it */
        cond4_range(h00, h11, h22, h33, &dmin, &dmax);
        if (!(dmin > dmax / (CDPR_COND_CAP * CDPR_COND_CAP))) {
            return CDPR_COND_CAP;
        }
    }
    /* the diagonal is the spectrum now (or, after the sweep limit, its best estimate) */
    {
        double dmin, dmax;
        cond4_range(h00, h11, h22, h33, &dmin, &dmax);
        if (!(dmin > 0.0)) {
            return CDPR_COND_CAP;
        }
        q = dmax / dmin;
    }
    if (!(q <= CDPR_COND_CAP * CDPR_COND_CAP)) {
        return CDPR_COND_CAP;
    }
    return sqrt(q);
}
#undef CDPR_COND_JACOBI
