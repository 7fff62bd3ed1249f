/*
 * sway_gains.c - the sway-damping law's LQR gains (see sway_gains.h; NumPy reference with the same algorithm and
 * steps: cdpr_cosim/model/sway_design.py).
 *
 * The continuous design: with x = T x~ (T the state scales) and tau = tension_scale u~ the cost has unit
 * weights; the Riccati equation of (A~ + decay I, B~) is solved by the matrix sign function of its Hamiltonian
 * (Newton iteration with determinant scaling, 24 x 24), X~ from the stable invariant subspace by Householder
 * least squares; K = tension_scale B~^T X~ T^-1. The sampled design: the same scaled plant discretized with
 * zero-order hold over design_step (sway_expm), the discrete Riccati equation by structured doubling (sway_dare).
 */
#include <math.h>
#include <string.h>

#include "cdpr_linalg.h"
#include "sway_gains.h"

#define N2 (2 * SWAY_NX) /* Hamiltonian size */
#define SIGN_ITERATIONS 100
#define SIGN_TOL 1e-12      /* stop when |Z_k+1 - Z_k|_1 <= SIGN_TOL |Z_k+1|_1 */
#define SIGN_SCALE_UNTIL 1e-2 /* determinant scaling while the relative change is above this */
#define RICCATI_TOL 1e-6    /* accepted when the scaled residual |A'X + XA - XGX + I|_F <= this (1 + |X|_F) */

/* Ainv = A^-1 (n x n, row-major, n <= N2) by Gauss-Jordan elimination with partial pivoting; *logdet =
 * log |det A|. Returns 0, or -1 when A is singular or not finite. */
static int invert(int n, const double *A, double *Ainv, double *logdet)
{
    double M[N2][2 * N2], t;
    int i, j, k, piv;
    *logdet = 0.0;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            M[i][j] = A[i * n + j];
            M[i][n + j] = (i == j) ? 1.0 : 0.0;
        }
    for (k = 0; k < n; k++) {
        piv = k;
        for (i = k + 1; i < n; i++)
            if (fabs(M[i][k]) > fabs(M[piv][k])) piv = i;
        if (!(fabs(M[piv][k]) > 0.0) || !isfinite(M[piv][k])) return -1;
        if (piv != k)
            for (j = 0; j < 2 * n; j++) {
                t = M[k][j];
                M[k][j] = M[piv][j];
                M[piv][j] = t;
            }
        *logdet += log(fabs(M[k][k]));
        t = 1.0 / M[k][k];
        for (j = 0; j < 2 * n; j++) M[k][j] *= t;
        for (i = 0; i < n; i++) {
            if (i == k || M[i][k] == 0.0) continue;
            t = M[i][k];
            for (j = 0; j < 2 * n; j++) M[i][j] -= t * M[k][j];
        }
    }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) Ainv[i * n + j] = M[i][n + j];
    return 0;
}

static double norm1(int n, const double *A)
{
    double best = 0.0, s;
    int i, j;
    for (j = 0; j < n; j++) {
        s = 0.0;
        for (i = 0; i < n; i++) s += fabs(A[i * n + j]);
        if (!(s <= best)) best = s;
    }
    return best;
}

/* Least squares min |M X - R| for M (m x n, m >= n, full column rank) and R (m x n): Householder QR of M,
 * then back substitution. M and R are overwritten. Returns 0, or -1 when M is rank-deficient. */
static int least_squares(int m, int n, double M[N2][SWAY_NX], double R[N2][SWAY_NX], double X[SWAY_NX][SWAY_NX])
{
    double v[N2], vv, alpha, beta, dot;
    int i, j, k;
    for (k = 0; k < n; k++) {
        vv = 0.0;
        for (i = k; i < m; i++) vv += M[i][k] * M[i][k];
        if (!(vv > 0.0)) return -1;
        alpha = (M[k][k] > 0.0) ? -sqrt(vv) : sqrt(vv);
        for (i = k; i < m; i++) v[i] = M[i][k];
        v[k] -= alpha;
        beta = 1.0 / (vv - alpha * M[k][k]);
        for (j = k; j < n; j++) {
            dot = 0.0;
            for (i = k; i < m; i++) dot += v[i] * M[i][j];
            dot *= beta;
            for (i = k; i < m; i++) M[i][j] -= dot * v[i];
        }
        for (j = 0; j < n; j++) {
            dot = 0.0;
            for (i = k; i < m; i++) dot += v[i] * R[i][j];
            dot *= beta;
            for (i = k; i < m; i++) R[i][j] -= dot * v[i];
        }
    }
    for (j = 0; j < n; j++)
        for (k = n - 1; k >= 0; k--) {
            dot = R[k][j];
            for (i = k + 1; i < n; i++) dot -= M[k][i] * X[i][j];
            if (!(fabs(M[k][k]) > 0.0)) return -1;
            X[k][j] = dot / M[k][k];
        }
    return 0;
}

/* The stabilizing solution X (n x n) of A^T X + X A - X B B^T X + I = 0 (unit weights). Returns 0, or -1. */
static int riccati_unit(const double A[SWAY_NX][SWAY_NX], const double B[SWAY_NX][SWAY_NU], double X[SWAY_NX][SWAY_NX])
{
    static const int n = SWAY_NX;
    double Z[N2][N2], Zi[N2][N2], G[SWAY_NX][SWAY_NX], M[N2][SWAY_NX], R[N2][SWAY_NX];
    double logdet, c, diff, size, change = 1.0, res, xn, t;
    int i, j, k, it, converged = 0;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            G[i][j] = 0.0;
            for (k = 0; k < SWAY_NU; k++) G[i][j] += B[i][k] * B[j][k];
        }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            Z[i][j] = A[i][j];
            Z[i][n + j] = -G[i][j];
            Z[n + i][j] = (i == j) ? -1.0 : 0.0;
            Z[n + i][n + j] = -A[j][i];
        }
    for (it = 0; it < SIGN_ITERATIONS && !converged; it++) {
        if (invert(N2, &Z[0][0], &Zi[0][0], &logdet) != 0) return -1;
        c = (change > SIGN_SCALE_UNTIL) ? exp(-logdet / N2) : 1.0;
        for (i = 0; i < N2; i++)
            for (j = 0; j < N2; j++) {
                t = 0.5 * (c * Z[i][j] + Zi[i][j] / c);
                Zi[i][j] = t - Z[i][j]; /* the change, reused as scratch */
                Z[i][j] = t;
            }
        diff = norm1(N2, &Zi[0][0]);
        size = norm1(N2, &Z[0][0]);
        if (!isfinite(diff) || !isfinite(size)) return -1;
        change = diff / size;
        converged = change <= SIGN_TOL;
    }
    if (!converged) return -1;
    /* sign(H) [I; X] = -[I; X]:  [W12; W22 + I] X = -[W11 + I; W21] */
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            M[i][j] = Z[i][n + j];
            M[n + i][j] = Z[n + i][n + j] + (i == j ? 1.0 : 0.0);
            R[i][j] = -(Z[i][j] + (i == j ? 1.0 : 0.0));
            R[n + i][j] = -Z[n + i][j];
        }
    if (least_squares(N2, n, M, R, X) != 0) return -1;
    for (i = 0; i < n; i++)
        for (j = 0; j < i; j++) X[i][j] = X[j][i] = 0.5 * (X[i][j] + X[j][i]);
    /* residual check, and a positive diagonal (the stabilizing solution with Q = I is positive definite) */
    for (i = 0; i < n; i++) {
        if (!(X[i][i] > 0.0)) return -1;
        for (j = 0; j < n; j++) {
            M[i][j] = 0.0; /* G X, reusing M */
            for (k = 0; k < n; k++) M[i][j] += G[i][k] * X[k][j];
        }
    }
    res = xn = 0.0;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            t = (i == j) ? 1.0 : 0.0;
            for (k = 0; k < n; k++) t += A[k][i] * X[k][j] + X[i][k] * A[k][j] - X[i][k] * M[k][j];
            res += t * t;
            xn += X[i][j] * X[i][j];
        }
    if (!(sqrt(res) <= RICCATI_TOL * (1.0 + sqrt(xn)))) return -1;
    return 0;
}

/* The scales of the design's unit-weight problem (see lqr_gain): T (12) of the states, and L = V D^-1/2 of the
 * inputs with, where Li is not NULL, L^-1 = D^1/2 V^T. */
static void design_scales(const double B[SWAY_NX][SWAY_NU], const SwayWeights *w, double T[SWAY_NX],
                          double L[SWAY_NU][SWAY_NU], double Li[SWAY_NU][SWAY_NU])
{
    double BtB[SWAY_NU][SWAY_NU], ev[SWAY_NU], V[SWAY_NU][SWAY_NU];
    int i, j, k;
    T[0] = T[1] = T[2] = w->position_scale;
    T[3] = T[4] = w->tilt_scale;
    T[5] = w->yaw_scale;
    T[6] = T[7] = T[8] = w->velocity_scale;
    T[9] = T[10] = w->tilt_rate_scale;
    T[11] = w->yaw_rate_scale;
    for (i = 0; i < SWAY_NU; i++)
        for (j = 0; j < SWAY_NU; j++) {
            BtB[i][j] = 0.0;
            for (k = 6; k < SWAY_NX; k++) BtB[i][j] += B[k][i] * B[k][j];
        }
    cdpr_symmetric_eigen(SWAY_NU, &BtB[0][0], ev, &V[0][0]); /* ascending: column 0 is the weakest direction */
    for (i = 0; i < SWAY_NU; i++)
        for (j = 0; j < SWAY_NU; j++) {
            L[i][j] = V[i][j] / sqrt(j == 0 ? 1.0 + w->internal_penalty : 1.0);
            if (Li) Li[i][j] = V[j][i] * sqrt(i == 0 ? 1.0 + w->internal_penalty : 1.0);
        }
}

/* K (4 x 12) for the plant (A, B) and the weights. The tension cost is |dtau|^2 / tension_scale^2 plus
 * internal_penalty times the square of dtau's component along the weakest input direction v (the eigenvector of
 * the smallest eigenvalue of B_r^T B_r, B_r rows 6..11 of B: the cables' internal force, which barely moves
 * the platform): R = (I + kappa v v^T) / tension_scale^2 = L^-T L^-1 with L = V D^-1/2 (V the eigenvectors,
 * D = diag(1 + kappa, 1, 1, 1)). With x = T x~ and dtau = tension_scale L u~ the cost has unit weights. */
int sway_lqr_gain(const double A[SWAY_NX][SWAY_NX], const double B[SWAY_NX][SWAY_NU], const SwayWeights *w,
                  double K[SWAY_NU][SWAY_NX])
{
    double T[SWAY_NX], As[SWAY_NX][SWAY_NX], Bs[SWAY_NX][SWAY_NU], X[SWAY_NX][SWAY_NX], ts = w->tension_scale;
    double L[SWAY_NU][SWAY_NU], Kt[SWAY_NU][SWAY_NX];
    int i, j, k;
    design_scales(B, w, T, L, NULL);
    for (i = 0; i < SWAY_NX; i++) {
        for (j = 0; j < SWAY_NX; j++) As[i][j] = (A[i][j] + (i == j ? w->decay : 0.0)) * T[j] / T[i];
        for (k = 0; k < SWAY_NU; k++) {
            double s = 0.0;
            for (j = 0; j < SWAY_NU; j++) s += B[i][j] * L[j][k];
            Bs[i][k] = s * ts / T[i];
        }
    }
    if (riccati_unit(As, Bs, X) != 0) return -1;
    for (k = 0; k < SWAY_NU; k++)
        for (j = 0; j < SWAY_NX; j++) {
            double s = 0.0;
            for (i = 0; i < SWAY_NX; i++) s += Bs[i][k] * X[i][j];
            Kt[k][j] = s;
        }
    for (k = 0; k < SWAY_NU; k++)
        for (j = 0; j < SWAY_NX; j++) {
            double s = 0.0;
            for (i = 0; i < SWAY_NU; i++) s += L[k][i] * Kt[i][j];
            K[k][j] = ts * s / T[j];
        }
    return 0;
}

/* ------------------------------------------------------------------------------------ the sampled design */

#define NA (SWAY_NX + SWAY_NU) /* the augmented size: ZOH block matrix, and the delayed design's state */
#define DARE_ITERATIONS 60
#define DARE_TOL 1e-13 /* SDA stops when |H_k+1 - H_k|_1 <= DARE_TOL |H_k+1|_1 */

/* C = A B for A (n x k), B (k x m), all row-major flat; C may not alias A or B. */
static void matmul(int n, int k, int m, const double *A, const double *B, double *C)
{
    int i, j, l;
    for (i = 0; i < n; i++)
        for (j = 0; j < m; j++) {
            double t = 0.0;
            for (l = 0; l < k; l++) t += A[i * k + l] * B[l * m + j];
            C[i * m + j] = t;
        }
}

int sway_expm(int n, const double *M, double *E)
{
    /* [6/6] Pade coefficients c_k = (12 - k)! 6! / (12! k! (6 - k)!) */
    static const double c[7] = {1.0, 0.5, 5.0 / 44.0, 1.0 / 66.0, 1.0 / 792.0, 1.0 / 15840.0, 1.0 / 665280.0};
    double X[N2 * N2], P[N2 * N2], Nm[N2 * N2], D[N2 * N2], Di[N2 * N2], T[N2 * N2], nrm, scale, logdet;
    int i, k, s = 0, nn = n * n;
    if (n < 1 || n > N2) return -1;
    for (i = 0; i < nn; i++)
        if (!isfinite(M[i])) return -1;
    nrm = norm1(n, M);
    while (nrm > 0.5 && s < 1000) {
        nrm *= 0.5;
        s++;
    }
    scale = ldexp(1.0, -s);
    for (i = 0; i < nn; i++) {
        X[i] = M[i] * scale;
        P[i] = (i % (n + 1) == 0) ? 1.0 : 0.0; /* X^0 */
        Nm[i] = D[i] = P[i];
    }
    for (k = 1; k <= 6; k++) {
        matmul(n, n, n, P, X, T);
        for (i = 0; i < nn; i++) {
            P[i] = T[i];
            Nm[i] += c[k] * P[i];
            D[i] += ((k % 2) ? -c[k] : c[k]) * P[i];
        }
    }
    if (invert(n, D, Di, &logdet) != 0) return -1;
    matmul(n, n, n, Di, Nm, E);
    for (k = 0; k < s; k++) {
        matmul(n, n, n, E, E, T);
        for (i = 0; i < nn; i++) E[i] = T[i];
    }
    for (i = 0; i < nn; i++)
        if (!isfinite(E[i])) return -1;
    return 0;
}

int sway_dare(int n, int m, const double *A, const double *B, const double *Q, double r, double *X)
{
    double Ak[N2 * N2], Gk[N2 * N2], Hk[N2 * N2], W[N2 * N2], Wi[N2 * N2], T1[N2 * N2], T2[N2 * N2], T3[N2 * N2];
    double BtXB[SWAY_NU * SWAY_NU], BtXA[SWAY_NU * N2], S[SWAY_NU * SWAY_NU], Si[SWAY_NU * SWAY_NU];
    double logdet, diff, size, res, xn, t;
    int i, j, k, it, nn = n * n, converged = 0;
    if (n < 1 || n > N2 || m < 1 || m > SWAY_NU || !(r > 0.0) || !isfinite(r)) return -1;
    /* A_0 = A, G_0 = B B^T / r, H_0 = Q */
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            t = 0.0;
            for (k = 0; k < m; k++) t += B[i * m + k] * B[j * m + k];
            Gk[i * n + j] = t / r;
            Ak[i * n + j] = A[i * n + j];
            Hk[i * n + j] = Q[i * n + j];
        }
    for (it = 0; it < DARE_ITERATIONS && !converged; it++) {
        /* W = (I + G_k H_k)^-1 */
        matmul(n, n, n, Gk, Hk, T1);
        for (i = 0; i < nn; i++) T1[i] += (i % (n + 1) == 0) ? 1.0 : 0.0;
        if (invert(n, T1, Wi, &logdet) != 0) return -1;
        /* T1 = W A_k, T2 = W G_k */
        matmul(n, n, n, Wi, Ak, T1);
        matmul(n, n, n, Wi, Gk, T2);
        /* H_k+1 = H_k + A_k^T H_k W A_k: T3 = H_k T1, then A_k^T T3 */
        matmul(n, n, n, Hk, T1, T3);
        diff = 0.0;
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                t = 0.0;
                for (k = 0; k < n; k++) t += Ak[k * n + i] * T3[k * n + j];
                W[i * n + j] = t; /* the change of H */
            }
        for (i = 0; i < nn; i++) Hk[i] += W[i];
        diff = norm1(n, W);
        size = norm1(n, Hk);
        /* G_k+1 = G_k + A_k W G_k A_k^T: T3 = A_k T2, then T3 A_k^T */
        matmul(n, n, n, Ak, T2, T3);
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                t = 0.0;
                for (k = 0; k < n; k++) t += T3[i * n + k] * Ak[j * n + k];
                W[i * n + j] = t;
            }
        for (i = 0; i < nn; i++) Gk[i] += W[i];
        /* A_k+1 = A_k W A_k */
        matmul(n, n, n, Ak, T1, T3);
        for (i = 0; i < nn; i++) Ak[i] = T3[i];
        if (!isfinite(diff) || !isfinite(size)) return -1;
        converged = diff <= DARE_TOL * size;
    }
    if (!converged) return -1;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) X[i * n + j] = 0.5 * (Hk[i * n + j] + Hk[j * n + i]);
    /* residual check: A^T X A - A^T X B (r I + B^T X B)^-1 B^T X A + Q - X */
    matmul(n, n, n, X, A, T1);         /* X A */
    matmul(n, n, m, X, B, T2);         /* X B (n x m) */
    for (i = 0; i < m; i++)
        for (j = 0; j < m; j++) {
            t = (i == j) ? r : 0.0;
            for (k = 0; k < n; k++) t += B[k * m + i] * T2[k * m + j];
            BtXB[i * m + j] = t;
        }
    for (i = 0; i < m; i++)
        for (j = 0; j < n; j++) {
            t = 0.0;
            for (k = 0; k < n; k++) t += B[k * m + i] * T1[k * n + j];
            BtXA[i * n + j] = t;
        }
    for (i = 0; i < m * m; i++) S[i] = BtXB[i];
    if (invert(m, S, Si, &logdet) != 0) return -1;
    res = xn = 0.0;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            int a, b;
            t = Q[i * n + j] - X[i * n + j];
            for (k = 0; k < n; k++) t += A[k * n + i] * T1[k * n + j];
            for (a = 0; a < m; a++)
                for (b = 0; b < m; b++) t -= BtXA[a * n + i] * Si[a * m + b] * BtXA[b * n + j];
            res += t * t;
            xn += X[i * n + j] * X[i * n + j];
        }
    for (i = 0; i < n; i++)
        if (!(X[i * n + i] >= 0.0)) return -1;
    if (!(sqrt(res) <= RICCATI_TOL * (1.0 + sqrt(xn)))) return -1;
    return 0;
}

/* The sampled design: K (4 x 12) and, delayed, K_u (4 x 4) for the plant (A, B) and the weights, with the
 * scales, tension cost and L of lqr_gain. On the scaled plant (A~, B~) (x = T x~, dtau = tension_scale L u~):
 *   [Phi Gam] = the first 12 rows of exp([[A~ B~], [0 0]] H)      (zero-order hold over H = design_step)
 *   Gauss-Seidel: x_k+1 = Phi x_k + Gam u_k;
 *   Jacobi: z = [x; u_h], z_k+1 = [[Phi Gam], [0 0]] z_k + [0; I] u_k (u_h: the command held over the step,
 *           computed one step before).
 * Cost: sum_k H (|x_k|^2 + |u_k|^2) in the scaled variables (the continuous cost's integrand times H, its
 * rectangle rule; the held command is not weighted again), decay sigma by designing on e^(sigma H) (Phi_a,
 * Gam_a), so every closed-loop eigenvalue mu of the design has |mu| < e^(-sigma H). As H -> 0 the discrete
 * Riccati equation tends to the continuous one and the gain K to lqr_gain's. */
int sway_lqr_gain_sampled(const double A[SWAY_NX][SWAY_NX], const double B[SWAY_NX][SWAY_NU],
                          const SwayWeights *w, double K[SWAY_NU][SWAY_NX], double Ku[SWAY_NU][SWAY_NU])
{
    double T[SWAY_NX], ts = w->tension_scale, H = w->design_step, alpha;
    double L[SWAY_NU][SWAY_NU], Li[SWAY_NU][SWAY_NU];
    double M[NA * NA], E[NA * NA], Ad[NA * NA], Bd[NA * SWAY_NU], Q[NA * NA], X[NA * NA];
    double XA[NA * NA], XB[NA * SWAY_NU], S[SWAY_NU * SWAY_NU], Si[SWAY_NU * SWAY_NU], Kt[SWAY_NU * NA], logdet;
    int i, j, k, n = w->delayed ? NA : SWAY_NX;
    if (!(H > 0.0) || !isfinite(H)) return -1;
    design_scales(B, w, T, L, Li);
    /* M = [[A~ B~], [0 0]] H */
    for (i = 0; i < NA * NA; i++) M[i] = 0.0;
    for (i = 0; i < SWAY_NX; i++) {
        for (j = 0; j < SWAY_NX; j++) M[i * NA + j] = A[i][j] * T[j] / T[i] * H;
        for (k = 0; k < SWAY_NU; k++) {
            double s = 0.0;
            for (j = 0; j < SWAY_NU; j++) s += B[i][j] * L[j][k];
            M[i * NA + SWAY_NX + k] = s * ts / T[i] * H;
        }
    }
    if (sway_expm(NA, M, E) != 0) return -1;
    alpha = exp(w->decay * H);
    for (i = 0; i < n * n; i++) Ad[i] = Q[i] = 0.0;
    for (i = 0; i < n * SWAY_NU; i++) Bd[i] = 0.0;
    for (i = 0; i < SWAY_NX; i++) {
        Q[i * n + i] = H;
        for (j = 0; j < SWAY_NX; j++) Ad[i * n + j] = alpha * E[i * NA + j];
        for (k = 0; k < SWAY_NU; k++) {
            if (w->delayed) Ad[i * n + SWAY_NX + k] = alpha * E[i * NA + SWAY_NX + k];
            else Bd[i * SWAY_NU + k] = alpha * E[i * NA + SWAY_NX + k];
        }
    }
    if (w->delayed)
        for (k = 0; k < SWAY_NU; k++) Bd[(SWAY_NX + k) * SWAY_NU + k] = alpha;
    if (sway_dare(n, SWAY_NU, Ad, Bd, Q, H, X) != 0) return -1;
    /* K~ = (H I + Bd^T X Bd)^-1 Bd^T X Ad */
    matmul(n, n, n, X, Ad, XA);
    matmul(n, n, SWAY_NU, X, Bd, XB);
    for (i = 0; i < SWAY_NU; i++)
        for (j = 0; j < SWAY_NU; j++) {
            double s = (i == j) ? H : 0.0;
            for (k = 0; k < n; k++) s += Bd[k * SWAY_NU + i] * XB[k * SWAY_NU + j];
            S[i * SWAY_NU + j] = s;
        }
    if (invert(SWAY_NU, S, Si, &logdet) != 0) return -1;
    for (i = 0; i < SWAY_NU; i++)
        for (j = 0; j < n; j++) {
            double s = 0.0;
            for (k = 0; k < n; k++) s += Bd[k * SWAY_NU + i] * XA[k * n + j];
            M[i * n + j] = s; /* Bd^T X Ad, reusing M */
        }
    matmul(SWAY_NU, SWAY_NU, n, Si, M, Kt);
    for (i = 0; i < SWAY_NU * n; i++)
        if (!isfinite(Kt[i])) return -1;
    /* back to physical units: K = ts L K~_x T^-1, K_u = L K~_u L^-1 */
    for (k = 0; k < SWAY_NU; k++) {
        for (j = 0; j < SWAY_NX; j++) {
            double s = 0.0;
            for (i = 0; i < SWAY_NU; i++) s += L[k][i] * Kt[i * n + j];
            K[k][j] = ts * s / T[j];
        }
        for (j = 0; j < SWAY_NU; j++) {
            double s = 0.0;
            if (w->delayed)
                for (i = 0; i < SWAY_NU; i++) {
                    int l;
                    for (l = 0; l < SWAY_NU; l++) s += L[k][i] * Kt[i * n + SWAY_NX + l] * Li[l][j];
                }
            Ku[k][j] = s;
        }
    }
    return 0;
}
