/*
 * cdpr_linalg.h - small dense linear algebra of the model core (n <= 6, row-major arrays), independent of
 * the CDPR model: cdpr_linalg.c (solves, symmetric eigen-decomposition, truncated solve) and
 * cdpr_condition.c (the condition number of a 4 x 4 matrix).
 * Every function is pure (no global state) and thread-safe; no input array is modified.
 */
#ifndef CDPR_LINALG_H
#define CDPR_LINALG_H

/* The largest n the functions below accept. */
#define CDPR_NMAX 6

/* Solve the n x n system A x = b (row-major A, n <= 6) by Gaussian elimination with partial pivoting.
 * A and b are not modified. Returns 0, or -1 when A is singular to working precision. */
int cdpr_solve(int n, const double *A, const double *b, double *x);

/* cdpr_solve for the m right-hand sides of B (n x m, row-major, m <= 6) at once into X (n x m): each column
 * goes through exactly the operations of cdpr_solve, and singular means what it means there. */
int cdpr_solve_multi(int n, const double *A, int m, const double *B, double *X);

/* Eigen-decomposition of a symmetric n x n matrix S (row-major, n <= 6) by cyclic Jacobi rotations:
 * eigenvalues in ascending order in w[n], the matching unit eigenvectors as the columns of V (row-major,
 * n x n). S is not modified. */
void cdpr_symmetric_eigen(int n, const double *S, double *w, double *V);

/* Reported by cdpr_condition_number4 instead of a condition number above it (a singular, zero or
 * non-finite matrix). */
#define CDPR_COND_CAP 1e16

/* 2-norm condition number sigma_max / sigma_min of the 4 x 4 matrix A (row-major), without eigenvectors or
 * A^T A: QR of A^T with column pivoting, then cyclic Jacobi on R R^T. Relative error O(eps cond(A)) like an
 * SVD (at most 2.0 eps cond(A) measured). Returns CDPR_COND_CAP when the ratio exceeds it or A is singular,
 * zero or not finite (inf, NaN). A is not modified. See cdpr_condition.c for the method, its accuracy and
 * cost. */
double cdpr_condition_number4(const double A[4][4]);

/* Least-squares solution x of A x = b (4 x 4) through a truncated pseudo-inverse, for an A too
 * ill-conditioned for cdpr_solve: x = V diag(1/w) V^T A^T b over the eigenpairs (w, V) of A^T A
 * (cdpr_symmetric_eigen) with w above w_max / cond_max^2, i.e. the directions of A whose singular values are
 * within a factor cond_max of the largest. */
void cdpr_truncated_solve4(const double A[4][4], const double b[4], double cond_max, double x[4]);

/* Cholesky factorization in place of the symmetric n x n matrix A (row-major; its lower triangle read): A's lower
 * triangle becomes L with A = L L^T (the upper triangle is left as it was). Returns 0, or -1 when A is not positive
 * definite to working precision (a pivot <= 0 or not finite). */
int cdpr_cholesky(int n, double *A);

/* Solves L L^T x = b in place of b (n) with the factor L of cdpr_cholesky. */
void cdpr_cholesky_solve(int n, const double *L, double *b);

#endif
