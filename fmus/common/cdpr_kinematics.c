/*
 * cdpr_kinematics.c - the kinematics of the n-cable CDPR: rotation R, the Euler-rate matrix E and its
 * derivative, cable lengths and the wrench matrix J^T (declared in cdpr_model.h; conventions there and in
 * docs/model.md).
 *
 * Strict C99, no global or static mutable state, no allocation, no I/O: every function is pure and
 * thread-safe.
 */
#include "cdpr_internal.h"

#include <stddef.h>

/* A cable is degenerate when its length is not above this many ulps of the magnitude of the two
 * points whose difference gives it (then the direction u_i is rounding noise). */
#define CDPR_LENGTH_REL_TOL (16.0 * CDPR_EPS)

void cdpr_rotation(const double theta[3], double R[3][3])
{
    Trig t;
    trig_of(theta, &t);
    rotation_of(&t, R);
}

void cdpr_euler_rate_matrix(const double theta[3], double E[3][3])
{
    Trig t;
    trig_of(theta, &t);
    euler_rate_of(&t, E);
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

int cdpr_wrench_at(const CdprParams *p, const double X[6], const double *R, double JT[CDPR_NDOF][CDPR_NCABLES],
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
    return cdpr_wrench_at(p, X, &R[0][0], JT, lengths);
}

/* The elastic-cable plant's length rates (cdpr_model.h): J^T's columns and omega = E theta_dot, from one
 * evaluation of the Euler angles' trig. */
int cdpr_cable_length_rates(const CdprParams *p, const double X[6], const double Xd[6],
                            double lengths[CDPR_NCABLES], double rates[CDPR_NCABLES])
{
    double R[3][3], E[3][3], JT[CDPR_NDOF][CDPR_NCABLES], twist[CDPR_NDOF];
    Trig t;
    int i, k, status;
    trig_of(X + 3, &t);
    rotation_of(&t, R);
    euler_rate_of(&t, E);
    for (k = 0; k < 3; ++k) {
        twist[k] = Xd[k];
        twist[3 + k] = E[k][0] * Xd[3] + E[k][1] * Xd[4] + E[k][2] * Xd[5];
    }
    status = cdpr_wrench_at(p, X, &R[0][0], JT, lengths);
    for (i = 0; i < CDPR_NCABLES; ++i) {
        double s = 0.0;
        for (k = 0; k < CDPR_NDOF; ++k) {
            s += JT[k][i] * twist[k];
        }
        rates[i] = -s;
    }
    return status;
}
