/*
 * cdpr_condition.c - the 2-norm condition number of a 4 x 4 matrix (cdpr_condition_number4 of
 * cdpr_linalg.h): pivoted Householder QR, then cyclic Jacobi on R R^T. The method, its accuracy and its cost
 * are described above the function.
 *
 * Strict C99, no global or static mutable state, no allocation, no I/O: pure and thread-safe. Only
 * <math.h> is used.
 */
#include "cdpr_internal.h"

#include "cdpr_linalg.h"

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
