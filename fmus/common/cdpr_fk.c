/*
 * cdpr_fk.c - forward kinematics of the n-cable CDPR by Levenberg-Marquardt (cdpr_fk.h).
 *
 * Unknowns z: the pose X (6). Residual r(z): the n length errors L_i(X) - L_i,measured, and for n < 6 the six
 * statics rows J^T(X) s - e_z of the scaled tensions s = tau / (m g) that balance the weight best at X (least
 * squares; variable projection: the NumPy reference has s as unknowns, this eliminates them, which converges
 * from farther away near the ill-conditioned level poses). Same roots. Each iteration solves
 * (A^T A + lambda diag(A^T A)) dz = -A^T r (Marquardt's scaling), A = dr/dz by central differences, and takes the
 * step when it lowers |r|^2 (lambda / 3), else raises lambda (x 4). Stops at a root (max |r| < tol), when the
 * step or the gradient vanishes (a least-squares minimum for n > 6), or after max_iter iterations.
 */
#include <math.h>
#include <string.h>

#include "cdpr_fk.h"
#include "cdpr_linalg.h"

#define PI_ 3.14159265358979323846

static int n_residuals(void) { return CDPR_NCABLES < 6 ? 6 + CDPR_NCABLES : CDPR_NCABLES; }

/* The scaled tensions s (n) that best balance the weight at X, s = argmin |J^T s - e_z| (the normal equations
 * J J^T s = J e_z), and the statics rows J^T s - e_z (6); returns -1 when J J^T is singular. n < 6 only. */
static int best_tensions(const double JT[CDPR_NDOF][CDPR_NCABLES], double s[CDPR_NCABLES], double w[6])
{
    double G[CDPR_NCABLES * CDPR_NCABLES], b[CDPR_NCABLES];
    int i, j, k;
    for (i = 0; i < CDPR_NCABLES; i++) {
        for (j = 0; j < CDPR_NCABLES; j++) {
            double acc = 0.0;
            for (k = 0; k < 6; k++) acc += JT[k][i] * JT[k][j];
            G[i * CDPR_NCABLES + j] = acc;
        }
        b[i] = JT[2][i];
    }
    if (cdpr_spd_solve(CDPR_NCABLES, G, b) != 0) return -1;
    for (k = 0; k < 6; k++) {
        double acc = 0.0;
        for (i = 0; i < CDPR_NCABLES; i++) acc += JT[k][i] * b[i];
        w[k] = acc - (k == 2 ? 1.0 : 0.0);
    }
    for (i = 0; i < CDPR_NCABLES; i++) s[i] = b[i];
    return 0;
}

/* r(X): the length errors, for n < 6 also the statics rows of the best tensions (variable projection: the
 * tensions are eliminated, the unknowns are the pose alone); s (may be NULL) gets those tensions. Returns -1
 * when the wrench matrix is undefined (a zero-length cable), singular, or a value is not finite. */
static int residual(const CdprParams *p, const double Lm[CDPR_NCABLES], const double *z, double *r, double *s)
{
    double L[CDPR_NCABLES];
    int i, k, m = n_residuals();
    if (CDPR_NCABLES < 6) {
        double JT[CDPR_NDOF][CDPR_NCABLES], sb[CDPR_NCABLES];
        if (cdpr_wrench_matrix(p, z, JT, L) != 0) return -1;
        if (best_tensions((const double (*)[CDPR_NCABLES])JT, sb, r + CDPR_NCABLES) != 0) return -1;
        if (s != NULL)
            for (i = 0; i < CDPR_NCABLES; i++) s[i] = sb[i];
    } else {
        cdpr_cable_lengths(p, z, L);
    }
    for (i = 0; i < CDPR_NCABLES; i++) r[i] = L[i] - Lm[i];
    for (k = 0; k < m; k++)
        if (!isfinite(r[k])) return -1;
    return 0;
}

static double max_abs(const double *v, int n)
{
    double m = 0.0;
    int k;
    for (k = 0; k < n; k++) m = fabs(v[k]) > m ? fabs(v[k]) : m;
    return m;
}

static double sum_sq(const double *v, int n)
{
    double s = 0.0;
    int k;
    for (k = 0; k < n; k++) s += v[k] * v[k];
    return s;
}

int cdpr_spd_solve(int n, double *A, double *b)
{
    if (cdpr_cholesky(n, A) != 0) return -1;
    cdpr_cholesky_solve(n, A, b);
    return 0;
}

static double wrap(double a)
{
    double w = remainder(a, 2.0 * PI_);
    return w == -PI_ ? PI_ : w;
}

void cdpr_canonical_angles(double theta[3])
{
    double a = theta[0], b = remainder(theta[1], 2.0 * PI_), g = theta[2];
    if (fabs(b) > 0.5 * PI_) {
        a += PI_;
        b = copysign(PI_, b) - b;
        g += PI_;
    }
    theta[0] = wrap(a);
    theta[1] = wrap(b);
    theta[2] = wrap(g);
}

int cdpr_fk_solve(const CdprParams *p, const double lengths[CDPR_NCABLES], const double X0[6], int max_iter,
                  double tol, double X[6], double tau[CDPR_NCABLES], CdprFkInfo *info)
{
    double z[CDPR_FK_MAX], zt[CDPR_FK_MAX], r[CDPR_FK_MAX], rt[CDPR_FK_MAX];
    double A[CDPR_FK_MAX][CDPR_FK_MAX], N[CDPR_FK_MAX * CDPR_FK_MAX], g[CDPR_FK_MAX], dz[CDPR_FK_MAX];
    double lambda = 1e-3, cost;
    int nu = 6, m = n_residuals(), i, j, k, it, status = -1;
    CdprFkInfo dummy;
    if (info == NULL) info = &dummy;
    info->converged = 0;
    info->iterations = 0;
    info->residual = INFINITY;
    for (k = 0; k < 6; k++) X[k] = X0[k];
    for (k = 0; k < 6; k++)
        if (!isfinite(X0[k])) return -1;
    for (i = 0; i < CDPR_NCABLES; i++)
        if (!isfinite(lengths[i]) || !(lengths[i] > 0.0)) return -1;
    for (k = 0; k < 6; k++) z[k] = X0[k];
    if (residual(p, lengths, z, r, NULL) != 0) return -1;
    cost = sum_sq(r, m);
    for (it = 0; it < max_iter; it++) {
        double gmax, step;
        info->iterations = it;
        if (max_abs(r, m) < tol) {
            status = 0;
            break;
        }
        for (j = 0; j < nu; j++) { /* A = dr/dz, central differences */
            double h = 1e-6 * (1.0 + fabs(z[j]));
            memcpy(zt, z, sizeof z);
            zt[j] = z[j] + h;
            if (residual(p, lengths, zt, rt, NULL) != 0) return -1;
            zt[j] = z[j] - h;
            if (residual(p, lengths, zt, dz, NULL) != 0) return -1;
            for (i = 0; i < m; i++) A[i][j] = (rt[i] - dz[i]) / (2.0 * h);
        }
        gmax = 0.0;
        for (j = 0; j < nu; j++) {
            double s = 0.0;
            for (i = 0; i < m; i++) s += A[i][j] * r[i];
            g[j] = s;
            gmax = fabs(s) > gmax ? fabs(s) : gmax;
        }
        if (CDPR_NCABLES > 6 && gmax < 1e-13) { /* a least-squares minimum */
            status = 0;
            break;
        }
        for (;;) {
            for (j = 0; j < nu; j++) {
                for (k = 0; k < nu; k++) {
                    double s = 0.0;
                    for (i = 0; i < m; i++) s += A[i][j] * A[i][k];
                    N[j * nu + k] = s;
                }
                N[j * nu + j] += lambda * (N[j * nu + j] > 1e-12 ? N[j * nu + j] : 1e-12);
                dz[j] = -g[j];
            }
            if (cdpr_spd_solve(nu, N, dz) == 0) {
                double ct;
                for (j = 0; j < nu; j++) zt[j] = z[j] + dz[j];
                if (fabs(cos(zt[4])) > 1e-6 && residual(p, lengths, zt, rt, NULL) == 0 && (ct = sum_sq(rt, m)) < cost) {
                    memcpy(z, zt, sizeof z);
                    memcpy(r, rt, sizeof r);
                    cost = ct;
                    lambda = lambda / 3.0 > 1e-12 ? lambda / 3.0 : 1e-12;
                    break;
                }
            }
            lambda *= 4.0;
            if (lambda > 1e12) break;
        }
        step = max_abs(dz, nu);
        if (lambda > 1e12 || step < 1e-15 * (1.0 + max_abs(z, nu))) {
            /* no descent left: a minimum (n > 6), or stuck (n <= 6 unless the residual is a root) */
            if (CDPR_NCABLES > 6) status = 0;
            else if (max_abs(r, m) < tol) status = 0;
            break;
        }
    }
    if (it == max_iter && max_abs(r, m) < tol) status = 0;
    for (k = 0; k < 6; k++) X[k] = z[k];
    cdpr_canonical_angles(X + 3);
    if (tau != NULL && CDPR_NCABLES < 6) {
        double sb[CDPR_NCABLES], rb[CDPR_FK_MAX];
        if (residual(p, lengths, z, rb, sb) != 0) return -1;
        for (i = 0; i < CDPR_NCABLES; i++) tau[i] = sb[i] * p->mass * p->g;
    }
    info->residual = max_abs(r, m);
    info->converged = status == 0;
    return status;
}
