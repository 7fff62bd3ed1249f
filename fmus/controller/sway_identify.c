/*
 * sway_identify.c - the model fit of the sway-damping law's identification (see sway_identify.h and the
 * NumPy reference cdpr_cosim/model/sway_identify.py: the same residual, prior, constants and
 * Levenberg-Marquardt steps). The Jacobian is never stored: J^T J and J^T r are accumulated sample by sample
 * from the residuals at theta and at its 22 forward-difference neighbours (23 corrected models, prepared once
 * per iteration). The damped normal equations (22 x 22, positive definite thanks to the prior) are solved by
 * Cholesky. Cost of a fit on n samples: at most 2 passes x 8 iterations x 23 x n RK4 steps of the model.
 */
#include <math.h>
#include <string.h>

#include "cdpr_linalg.h"
#include "sway_identify.h"

#define N SWAY_ID_NTHETA
#define JACOBIAN_STEP 1e-6
#define ITERATIONS 8
#define TRIES 8
#define LAMBDA0 1e-3
#define LAMBDA_MIN 1e-9
#define PRIOR_WEIGHT 0.01 /* the weak prior of the first pass */
#define SIGNIFICANCE 10.0
#define BOUND_ANCHOR 0.1
#define BOUND_MASS 0.5
#define BOUND_COM 0.2

static const double SCALE[6] = {1.0, 1.0, 1.0, 0.3, 0.3, 0.3};

static double sigma(int j)
{
    if (j < 12) return 0.02;
    if (j == 12) return 0.2;
    if (j < 16) return 0.05;
    return 0.3;
}

int sway_id_corrected(const CdprParams *base, const double theta[N], CdprParams *out)
{
    double unit = (base->inertia[0][0] + base->inertia[1][1] + base->inertia[2][2]) / 3.0;
    int i, k;
    *out = *base;
    for (i = 0; i < CDPR_NCABLES; i++) {
        for (k = 0; k < 3; k++) {
            out->anchor[i][k] = base->anchor[i][k] + theta[3 * i + k];
            out->attach[i][k] = base->attach[i][k] - theta[13 + k];
        }
    }
    out->mass = base->mass * (1.0 + theta[12]);
    for (k = 0; k < 3; k++) out->inertia[k][k] = base->inertia[k][k] + theta[16 + k] * base->inertia[k][k];
    out->inertia[0][1] = out->inertia[1][0] = base->inertia[0][1] + theta[19] * unit;
    out->inertia[0][2] = out->inertia[2][0] = base->inertia[0][2] + theta[20] * unit;
    out->inertia[1][2] = out->inertia[2][1] = base->inertia[1][2] + theta[21] * unit;
    return cdpr_params_prepare(out);
}

int sway_id_admissible(const CdprParams *base, const double theta[N])
{
    CdprParams p;
    double w[3], V[9];
    int j;
    for (j = 0; j < N; j++)
        if (!isfinite(theta[j])) return 0;
    for (j = 0; j < 12; j++)
        if (fabs(theta[j]) > BOUND_ANCHOR) return 0;
    if (fabs(theta[12]) > BOUND_MASS) return 0;
    for (j = 13; j < 16; j++)
        if (fabs(theta[j]) > BOUND_COM) return 0;
    if (sway_id_corrected(base, theta, &p) != 0) return 0;
    cdpr_symmetric_eigen(3, &p.inertia[0][0], w, V);
    return w[0] > 0.0;
}

/* The scaled residual (6) of one sample under the model p: the velocities after one RK4 step of the model
 * against the measured ones, over h; 0, or -1 when the dynamics are undefined. */
static int sample_residual(const CdprParams *p, const double *row, double r[6])
{
    double next[12], h = row[22];
    int k;
    if (cdpr_rk4_step(p, row, row + 18, h, next) != 0) return -1;
    for (k = 0; k < 6; k++) r[k] = (next[6 + k] - row[12 + k]) / h / SCALE[k];
    return 0;
}

/* The cost (sum of squares, the prior with weight w included) of theta; inf when undefined. */
static double cost_of(const CdprParams *base, const double theta[N], const double *samples, int n, double w)
{
    CdprParams p;
    double c = 0.0, r[6];
    int i, k;
    if (sway_id_corrected(base, theta, &p) != 0) return INFINITY;
    for (i = 0; i < n; i++) {
        if (sample_residual(&p, samples + (long)i * SWAY_ID_ROW, r) != 0) return INFINITY;
        for (k = 0; k < 6; k++) c += r[k] * r[k];
    }
    for (k = 0; k < N; k++) {
        double q = w * theta[k] / sigma(k);
        c += q * q;
    }
    return isfinite(c) ? c : INFINITY;
}

/* J^T J (N x N) and J^T r (N) at theta; 0, or -1 when a model is undefined. */
static int normal_equations(const CdprParams *base, const double theta[N], const double *samples, int n,
                            double w, double JTJ[N][N], double g[N])
{
    CdprParams p0, pj[N];
    double r0[6], rj[6], J[6][N];
    int i, j, k, l;
    if (sway_id_corrected(base, theta, &p0) != 0) return -1;
    for (j = 0; j < N; j++) {
        double e[N];
        memcpy(e, theta, sizeof e);
        e[j] += JACOBIAN_STEP;
        if (sway_id_corrected(base, e, &pj[j]) != 0) return -1;
    }
    memset(JTJ, 0, sizeof(double) * N * N);
    memset(g, 0, sizeof(double) * N);
    for (i = 0; i < n; i++) {
        const double *row = samples + (long)i * SWAY_ID_ROW;
        if (sample_residual(&p0, row, r0) != 0) return -1;
        for (j = 0; j < N; j++) {
            if (sample_residual(&pj[j], row, rj) != 0) return -1;
            for (k = 0; k < 6; k++) J[k][j] = (rj[k] - r0[k]) / JACOBIAN_STEP;
        }
        for (j = 0; j < N; j++) {
            for (l = j; l < N; l++) {
                double s = 0.0;
                for (k = 0; k < 6; k++) s += J[k][j] * J[k][l];
                JTJ[j][l] += s;
            }
            for (k = 0; k < 6; k++) g[j] += J[k][j] * r0[k];
        }
    }
    for (j = 0; j < N; j++) { /* the prior's residual w theta_j / sigma_j, differenced as the samples' */
        double r = w * theta[j] / sigma(j);
        double d = (w * (theta[j] + JACOBIAN_STEP) / sigma(j) - r) / JACOBIAN_STEP;
        JTJ[j][j] += d * d;
        g[j] += d * r;
    }
    for (j = 0; j < N; j++)
        for (l = 0; l < j; l++) JTJ[j][l] = JTJ[l][j];
    return 0;
}

/* Solve the symmetric positive definite system A x = b (N x N) by Cholesky; 0, or -1 when A is not positive
 * definite to working precision. */
static int cholesky_solve(double A[N][N], const double b[N], double x[N])
{
    double L[N][N], y[N];
    int i, j, k;
    for (i = 0; i < N; i++) {
        for (j = 0; j <= i; j++) {
            double s = A[i][j];
            for (k = 0; k < j; k++) s -= L[i][k] * L[j][k];
            if (i == j) {
                if (!(s > 0.0)) return -1;
                L[i][i] = sqrt(s);
            } else {
                L[i][j] = s / L[j][j];
            }
        }
    }
    for (i = 0; i < N; i++) {
        double s = b[i];
        for (k = 0; k < i; k++) s -= L[i][k] * y[k];
        y[i] = s / L[i][i];
    }
    for (i = N - 1; i >= 0; i--) {
        double s = y[i];
        for (k = i + 1; k < N; k++) s -= L[k][i] * x[k];
        x[i] = s / L[i][i];
    }
    return 0;
}

int sway_id_fit(const CdprParams *base, double theta[N], const double *samples, int n, double w, double *cost0,
                double *cost1)
{
    double th[N], JTJ[N][N], g[N], lambda = LAMBDA0, cost;
    int it, tr, j, l;
    memcpy(th, theta, sizeof th);
    cost = cost_of(base, th, samples, n, w);
    *cost0 = *cost1 = cost;
    if (!isfinite(cost)) return -1;
    for (it = 0; it < ITERATIONS; it++) {
        int accepted = 0;
        if (normal_equations(base, th, samples, n, w, JTJ, g) != 0) break;
        for (tr = 0; tr < TRIES; tr++) {
            double A[N][N], rhs[N], step[N], trial[N], ct;
            for (j = 0; j < N; j++) {
                for (l = 0; l < N; l++) A[j][l] = JTJ[j][l];
                A[j][j] += lambda * JTJ[j][j];
                rhs[j] = -g[j];
            }
            if (cholesky_solve(A, rhs, step) == 0) {
                for (j = 0; j < N; j++) trial[j] = th[j] + step[j];
                ct = cost_of(base, trial, samples, n, w);
                if (ct < cost) {
                    memcpy(th, trial, sizeof th);
                    cost = ct;
                    lambda = lambda / 10.0 > LAMBDA_MIN ? lambda / 10.0 : LAMBDA_MIN;
                    accepted = 1;
                    break;
                }
            }
            lambda *= 10.0;
        }
        if (!accepted) break;
    }
    memcpy(theta, th, sizeof th);
    *cost1 = cost;
    return 0;
}

double sway_id_data_cost(const CdprParams *base, const double theta[N], const double *samples, int n)
{
    return cost_of(base, theta, samples, n, 0.0);
}

int sway_id_identify(const CdprParams *base, double theta[N], const double *samples, int n, double *before,
                     double *after, double *variance)
{
    double th[N], c0, c1, w;
    int dof = 6 * n - N > 1 ? 6 * n - N : 1, ok;
    *before = *after = *variance = INFINITY;
    if (n <= 0) return 0;
    memcpy(th, theta, sizeof th);
    (void)sway_id_fit(base, th, samples, n, PRIOR_WEIGHT, &c0, &c1);
    *variance = sway_id_data_cost(base, th, samples, n) / dof;
    w = isfinite(*variance) ? sqrt(*variance) : INFINITY;
    if (PRIOR_WEIGHT < w && w < INFINITY) {
        memcpy(th, theta, sizeof th);
        (void)sway_id_fit(base, th, samples, n, w, &c0, &c1);
        *variance = sway_id_data_cost(base, th, samples, n) / dof;
    }
    *before = sway_id_data_cost(base, theta, samples, n);
    *after = sway_id_data_cost(base, th, samples, n);
    ok = *before - *after > SIGNIFICANCE * N * *variance && sway_id_admissible(base, th);
    if (ok) memcpy(theta, th, sizeof th);
    return ok;
}
