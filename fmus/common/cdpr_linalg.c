/*
 * cdpr_linalg.c - small dense linear algebra of the model core (see cdpr_linalg.h): Gaussian elimination with
 * partial pivoting, the Cholesky factorization of a symmetric positive definite matrix, the cyclic Jacobi
 * eigen-decomposition of a symmetric matrix and the truncated
 * least-squares solve built on it. The condition number of a 4 x 4 matrix is in cdpr_condition.c.
 *
 * Strict C99, no global or static mutable state, no allocation, no I/O: every function is pure and
 * thread-safe. Only <math.h> is used.
 */
#include "cdpr_internal.h"

#include "cdpr_linalg.h"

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

int cdpr_solve_multi(int n, const double *A, int m, const double *B, double *X)
{
    return solve_multi(n, A, m, B, X);
}

/* V diag(1/w) V^T A^T b over the eigenvalues w of A^T A (cdpr_symmetric_eigen) kept above w_max / cond_max^2 */
void cdpr_truncated_solve4(const double A[4][4], const double b[4], double cond_max, double x[4])
{
    double AtA[4][4], Atb[4], w[4], V[4][4], coef;
    int i, j, k;
    for (i = 0; i < 4; i++) {
        Atb[i] = 0.0;
        for (k = 0; k < 4; k++) Atb[i] += A[k][i] * b[k];
        for (j = 0; j < 4; j++) {
            AtA[i][j] = 0.0;
            for (k = 0; k < 4; k++) AtA[i][j] += A[k][i] * A[k][j];
        }
    }
    cdpr_symmetric_eigen(4, &AtA[0][0], w, &V[0][0]);
    for (i = 0; i < 4; i++) x[i] = 0.0;
    for (j = 0; j < 4; j++) {
        if (!(w[j] > w[3] / (cond_max * cond_max))) continue;
        coef = 0.0;
        for (i = 0; i < 4; i++) coef += V[i][j] * Atb[i];
        coef /= w[j];
        for (i = 0; i < 4; i++) x[i] += coef * V[i][j];
    }
}

/* Cholesky factorization and solve (cdpr_linalg.h): the lower triangle, row by row, no pivoting. */
int cdpr_cholesky(int n, double *A)
{
    int i, j, k;
    for (j = 0; j < n; j++) {
        double dj = A[j * n + j];
        for (k = 0; k < j; k++) dj -= A[j * n + k] * A[j * n + k];
        if (!(dj > 0.0) || !isfinite(dj)) return -1;
        dj = sqrt(dj);
        A[j * n + j] = dj;
        for (i = j + 1; i < n; i++) {
            double t = A[i * n + j];
            for (k = 0; k < j; k++) t -= A[i * n + k] * A[j * n + k];
            A[i * n + j] = t / dj;
        }
    }
    return 0;
}

void cdpr_cholesky_solve(int n, const double *L, double *b)
{
    int i, k;
    for (i = 0; i < n; i++) {
        double t = b[i];
        for (k = 0; k < i; k++) t -= L[i * n + k] * b[k];
        b[i] = t / L[i * n + i];
    }
    for (i = n - 1; i >= 0; i--) {
        double t = b[i];
        for (k = i + 1; k < n; k++) t -= L[k * n + i] * b[k];
        b[i] = t / L[i * n + i];
    }
}
