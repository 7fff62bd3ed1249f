/*
 * sway_gains.h - the sway-damping law's LQR gains for the plant linearized at a set point (sway_gains.c):
 * the continuous design (today's) and the sampled design for an exchange step.
 */
#ifndef SWAY_GAINS_H
#define SWAY_GAINS_H

#include "sway_damping.h"

/* K (4 x 12) of the continuous design for the plant (A, B) and the weights. Returns 0, or -1 when the Riccati
 * equation has no stabilizing solution. */
int sway_lqr_gain(const double A[SWAY_NX][SWAY_NX], const double B[SWAY_NX][SWAY_NU], const SwayWeights *w,
                  double K[SWAY_NU][SWAY_NX]);

/* K (4 x 12) and, for the delayed (Jacobi) design, K_u (4 x 4; zero otherwise) of the sampled design for
 * H = w->design_step. Returns 0, or -1 when H is not > 0, the matrix exponential or the Riccati equation fails. */
int sway_lqr_gain_sampled(const double A[SWAY_NX][SWAY_NX], const double B[SWAY_NX][SWAY_NU],
                          const SwayWeights *w, double K[SWAY_NU][SWAY_NX], double Ku[SWAY_NU][SWAY_NU]);

/* exp(M) of the n x n matrix M (row-major, n <= 24) by scaling and squaring with the [6/6] Pade approximant
 * (|M|_1 / 2^s <= 1/2: relative truncation error below 1e-16). Returns 0, or -1 when M is not finite or the
 * Pade denominator is singular. */
int sway_expm(int n, const double *M, double *E);

/* The stabilizing solution X (n x n, n <= 24) of the discrete algebraic Riccati equation
 *   X = A^T X A - A^T X B (R + B^T X B)^-1 B^T X A + Q,   R = r I (r > 0), B n x m (m <= 4),
 * by the structured doubling algorithm; returns 0, or -1 when it does not converge within 60 doublings, a
 * matrix to invert is singular, or the residual check fails (|residual|_F > 1e-6 (1 + |X|_F)). */
int sway_dare(int n, int m, const double *A, const double *B, const double *Q, double r, double *X);

#endif
