/*
 * cdpr_internal.h - what the C files of the model core (cdpr_kinematics.c, cdpr_model.c, cdpr_linalg.c,
 * cdpr_condition.c) share and nobody else needs: not an API, never included by a model file.
 *
 * Small 3-vector / 3x3 helpers, the Euler angles' sines and cosines (Trig) and the matrices R, E and dE/dt
 * built from them, all static inline so that every file gets them inlined exactly as when they lived in
 * one file; and the one function the kinematics file gives the dynamics file (cdpr_wrench_at).
 * Include it first: it asks glibc for sincos before <math.h> is read.
 */
#ifndef CDPR_INTERNAL_H
#define CDPR_INTERNAL_H

#if defined(__linux__) && !defined(_GNU_SOURCE)
#define _GNU_SOURCE /* sincos (glibc), see sincos_of */
#endif
#include <math.h>

#include "cdpr_model.h"

/* Machine epsilon of IEEE double (DBL_EPSILON; <float.h> is deliberately not used). */
#define CDPR_EPS 2.220446049250313e-16

/* The helpers below are called a dozen times per right-hand side; GCC's -O2 size heuristics would keep them
 * out of line, and the calls cost more than the arithmetic. Forcing them inline does not change a result. */
#if defined(__GNUC__)
#define CDPR_INLINE inline __attribute__((always_inline))
#else
#define CDPR_INLINE inline
#endif

/* Functions of the core called from another of its files: not exported from an FMU, also where an importer
 * rebuilds the sources without -fvisibility=hidden. */
#if defined(__GNUC__) && !defined(_WIN32)
#define CDPR_HIDDEN __attribute__((visibility("hidden")))
#else
#define CDPR_HIDDEN
#endif

/* ---------------------------------------------------------------------------------------------- */
/* small 3-vector / 3x3 helpers                                                                   */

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


/* ---------------------------------------------------------------------------------------------- */
/* the Euler angles' trigonometry                                                                 */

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

static inline void trig_of(const double theta[3], Trig *t)
{
    sincos_of(theta[0], &t->sa, &t->ca);
    sincos_of(theta[1], &t->sb, &t->cb);
    sincos_of(theta[2], &t->sg, &t->cg);
}

static inline void rotation_of(const Trig *t, double R[3][3])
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

static inline void euler_rate_of(const Trig *t, double E[3][3])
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

static inline void euler_rate_dot_of(const Trig *t, const double theta_dot[3], double Edot[3][3])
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

/* ---------------------------------------------------------------------------------------------- */
/* from cdpr_kinematics.c                                                                         */

/* J^T at pose X with R = R(X) (row-major 3x3) given, and the cable lengths (may be NULL): see
 * cdpr_wrench_matrix. */
CDPR_HIDDEN int cdpr_wrench_at(const CdprParams *p, const double X[6], const double *R,
                               double JT[CDPR_NDOF][CDPR_NCABLES], double lengths[CDPR_NCABLES]);

#endif
