/*
 * cdpr_fk.h - forward kinematics of the n-cable CDPR (the pose from measured cable lengths), in C for the state
 * estimator FMU (fmus/estimator); the NumPy reference is cdpr_cosim/model/forward_kinematics.py, and
 * tests/test_fk_c.py checks the two against each other.
 *
 *   n >= 6: Levenberg-Marquardt on the n equations L_i(X) = L_i,measured (least squares for n > 6).
 *   n < 6:  the static-equilibrium pose with those lengths: Levenberg-Marquardt on the n + 6 equations
 *           L_i(X) = L_i,measured, J^T(X) s = [0, 0, 1, 0, 0, 0] in the pose X, s(X) the least-squares tensions
 *           at X (scaled, tau = m g s).
 * The Jacobian is by central differences; the answer's Euler angles are canonical (|beta| <= pi/2, each angle
 * in (-pi, pi], as cdpr_cosim.model.forward_kinematics.canonical_angles). Pure, thread-safe, no allocation.
 */
#ifndef CDPR_FK_H
#define CDPR_FK_H

#include "cdpr_model.h"

/* the most unknowns (and equations) of the forward kinematics: 6 + n for n < 6, else max(6, n) */
#define CDPR_FK_MAX (CDPR_NCABLES + 6)
/* (the unknowns are the 6 pose coordinates; the residuals n + 6 for n < 6, else n) */

/* The outcome of cdpr_fk_solve. */
typedef struct {
    int converged;    /* 1: a root (n <= 6: every residual below tol) or a least-squares minimum (n > 6) */
    int iterations;   /* LM iterations taken */
    double residual;  /* max |residual| at X: lengths [m], statics rows (n < 6) in units of m g */
} CdprFkInfo;

/* Forward kinematics from the start pose X0 (6): the pose X (6) [m, rad], for n < 6 the tensions tau (n) [N]
 * (may be NULL; untouched for n >= 6), at most max_iter iterations, root tolerance tol (e.g. 1e-10). Returns 0
 * when converged, -1 otherwise (X then holds the last iterate, info says why; a non-finite input gives -1). */
int cdpr_fk_solve(const CdprParams *p, const double lengths[CDPR_NCABLES], const double X0[6], int max_iter,
                  double tol, double X[6], double tau[CDPR_NCABLES], CdprFkInfo *info);

/* Solve A x = b for the symmetric positive definite n x n matrix A (row-major, n <= CDPR_FK_MAX, or any n the
 * caller's arrays hold) by Cholesky, in place: A is overwritten by its factor, b by x. Returns 0, or -1 when A
 * is not positive definite to working precision. */
int cdpr_spd_solve(int n, double *A, double *b);

/* The Euler angles theta (3) of the same rotation with |beta| <= pi/2 and each angle in (-pi, pi], in place. */
void cdpr_canonical_angles(double theta[3]);

#endif
