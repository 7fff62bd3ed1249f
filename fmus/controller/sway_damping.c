/*
 * sway_damping.c - the sway-damping control law (see sway_damping.h; NumPy reference with the same algorithm
 * and steps: cdpr_cosim/model/sway_damping.py).
 *
 * A schedule (computed at initialization and whenever the reference has moved, see sway_needs_update):
 *   1. the static equilibrium at the set point: Newton on F(u) = J^T(X) tau - m g e_z = 0 for
 *      u = (alpha, beta, tau_1..4), from the guess tilt with the least-squares tensions there; the tension
 *      columns of dF/du are J^T itself, the tilt columns central differences (step 1e-6 rad);
 *   2. the tilt gradient G = -[dF/du]^-1 dF/dpoint (rows alpha, beta), dF/dpoint by central differences;
 *   3. the plant linearization at that rest state, A = d(ds/dt)/ds and B = d(ds/dt)/dtau, rows 6..11 by
 *      central differences of cdpr_forward_dynamics (steps 1e-5 (1 + |value|)), rows 0..5 exact;
 *   4. the LQR gain, continuous or sampled design (sway_gains.c).
 * Per exchange step: the feedforward tau_ff, the least-squares tensions for the reference state's accelerations
 * (five forward-dynamics evaluations give Xdd = Phi tau + phi there), then tau_ff - K (s - s_ref).
 * Cost: a schedule about 0.2 ms (mostly the sign iteration), an exchange step about 2 us.
 */
#include <math.h>
#include <string.h>

#include "cdpr_linalg.h"
#include "sway_damping.h"
#include "sway_gains.h"

#define NEWTON_ITERATIONS 50
#define NEWTON_TILT_STEP 0.1 /* largest Newton step of alpha, beta [rad] */
#define NEWTON_TOL 1e-11     /* converged: max |F| <= NEWTON_TOL m g */
#define ACCEPT_TOL 1e-9      /* accepted: final max |F| <= ACCEPT_TOL m g */
#define FD_TILT 1e-6
#define FD_POINT 1e-5
#define FD_STATE 1e-5
#define HALF_PI 1.5707963267948966


/* F = J^T(X) tau - m g e_z for u = (alpha, beta, tau) at point; 0, or -1 when J^T is undefined. */
static int residual(const CdprParams *p, const double point[4], const double u[6], double F[6])
{
    double X[6] = {point[0], point[1], point[2], u[0], u[1], point[3]}, JT[6][4];
    int i, j;
    if (cdpr_wrench_matrix(p, X, JT, NULL) != 0) return -1;
    for (i = 0; i < 6; i++) {
        F[i] = 0.0;
        for (j = 0; j < 4; j++) F[i] += JT[i][j] * u[2 + j];
    }
    F[2] -= p->mass * p->g;
    return 0;
}

/* dF/du (6 x 6, row-major) at u. */
static int newton_jacobian(const CdprParams *p, const double point[4], const double u[6], double J[6][6])
{
    double X[6] = {point[0], point[1], point[2], u[0], u[1], point[3]}, JT[6][4], up[6], um[6], Fp[6], Fm[6];
    int i, k;
    if (cdpr_wrench_matrix(p, X, JT, NULL) != 0) return -1;
    for (i = 0; i < 6; i++)
        for (k = 0; k < 4; k++) J[i][2 + k] = JT[i][k];
    for (k = 0; k < 2; k++) {
        memcpy(up, u, sizeof up);
        memcpy(um, u, sizeof um);
        up[k] += FD_TILT;
        um[k] -= FD_TILT;
        if (residual(p, point, up, Fp) != 0 || residual(p, point, um, Fm) != 0) return -1;
        for (i = 0; i < 6; i++) J[i][k] = (Fp[i] - Fm[i]) / (2.0 * FD_TILT);
    }
    return 0;
}

static double max_abs(int n, const double *v)
{
    double m = 0.0;
    int i;
    for (i = 0; i < n; i++) {
        double a = fabs(v[i]);
        if (!(a <= m)) m = a; /* NaN propagates */
    }
    return m;
}

int sway_equilibrium(const CdprParams *p, const double point[4], const double guess[2], double tilt[2],
                     double tension[4])
{
    double X[6] = {point[0], point[1], point[2], guess[0], guess[1], point[3]}, JT[6][4], WtW[4][4], Wtw[4];
    double u[6], F[6], J[6][6], du[6], mg = p->mass * p->g;
    int i, j, k, it;
    if (cdpr_wrench_matrix(p, X, JT, NULL) != 0) return SWAY_NO_EQUILIBRIUM;
    for (i = 0; i < 4; i++) {
        Wtw[i] = JT[2][i] * mg;
        for (j = 0; j < 4; j++) {
            WtW[i][j] = 0.0;
            for (k = 0; k < 6; k++) WtW[i][j] += JT[k][i] * JT[k][j];
        }
    }
    u[0] = guess[0];
    u[1] = guess[1];
    if (cdpr_solve(4, &WtW[0][0], Wtw, u + 2) != 0) return SWAY_NO_EQUILIBRIUM;
    for (it = 0; it < NEWTON_ITERATIONS; it++) {
        if (residual(p, point, u, F) != 0) return SWAY_NO_EQUILIBRIUM;
        if (!(max_abs(6, F) > NEWTON_TOL * mg)) break;
        if (newton_jacobian(p, point, u, J) != 0 || cdpr_solve(6, &J[0][0], F, du) != 0) return SWAY_NO_EQUILIBRIUM;
        for (k = 0; k < 2; k++) {
            if (du[k] > NEWTON_TILT_STEP) du[k] = NEWTON_TILT_STEP;
            else if (du[k] < -NEWTON_TILT_STEP) du[k] = -NEWTON_TILT_STEP;
        }
        for (k = 0; k < 6; k++) u[k] -= du[k];
    }
    if (residual(p, point, u, F) != 0) return SWAY_NO_EQUILIBRIUM;
    if (!(max_abs(6, F) <= ACCEPT_TOL * mg) || !(fabs(u[0]) < HALF_PI) || !(fabs(u[1]) < HALF_PI))
        return SWAY_NO_EQUILIBRIUM;
    for (k = 0; k < 6; k++)
        if (!isfinite(u[k])) return SWAY_NO_EQUILIBRIUM;
    tilt[0] = u[0];
    tilt[1] = u[1];
    for (k = 0; k < 4; k++) tension[k] = u[2 + k];
    return SWAY_OK;
}

/* G (2 x 4) = rows alpha, beta of -[dF/du]^-1 dF/dpoint at the root u. */
static int tilt_gradient(const CdprParams *p, const double point[4], const double u[6], double G[2][4])
{
    double J[6][6], pp[4], pm[4], Fp[6], Fm[6], col[6], x[6];
    int i, k;
    if (newton_jacobian(p, point, u, J) != 0) return -1;
    for (k = 0; k < 4; k++) {
        memcpy(pp, point, sizeof pp);
        memcpy(pm, point, sizeof pm);
        pp[k] += FD_POINT;
        pm[k] -= FD_POINT;
        if (residual(p, pp, u, Fp) != 0 || residual(p, pm, u, Fm) != 0) return -1;
        for (i = 0; i < 6; i++) col[i] = (Fp[i] - Fm[i]) / (2.0 * FD_POINT);
        if (cdpr_solve(6, &J[0][0], col, x) != 0) return -1;
        G[0][k] = -x[0];
        G[1][k] = -x[1];
    }
    return 0;
}

/* A (12 x 12), B (12 x 4) of the plant at the pose X at rest under tau. */
static int plant_linearization(const CdprParams *p, const double X[6], const double tau[4],
                               double A[SWAY_NX][SWAY_NX], double B[SWAY_NX][SWAY_NU])
{
    double s0[12], sp[12], sm[12], tp[4], tm[4], ap[6], am[6], h;
    int i, k;
    memset(A, 0, sizeof(double) * SWAY_NX * SWAY_NX);
    memset(B, 0, sizeof(double) * SWAY_NX * SWAY_NU);
    for (i = 0; i < 6; i++) {
        s0[i] = X[i];
        s0[6 + i] = 0.0;
        A[i][6 + i] = 1.0;
    }
    for (k = 0; k < 12; k++) {
        h = FD_STATE * (1.0 + fabs(s0[k]));
        memcpy(sp, s0, sizeof sp);
        memcpy(sm, s0, sizeof sm);
        sp[k] += h;
        sm[k] -= h;
        if (cdpr_forward_dynamics(p, sp, sp + 6, tau, ap) != 0 || cdpr_forward_dynamics(p, sm, sm + 6, tau, am) != 0)
            return -1;
        for (i = 0; i < 6; i++) A[6 + i][k] = (ap[i] - am[i]) / (2.0 * h);
    }
    for (k = 0; k < 4; k++) {
        h = FD_STATE * (1.0 + fabs(tau[k]));
        memcpy(tp, tau, sizeof tp);
        memcpy(tm, tau, sizeof tm);
        tp[k] += h;
        tm[k] -= h;
        if (cdpr_forward_dynamics(p, s0, s0 + 6, tp, ap) != 0 || cdpr_forward_dynamics(p, s0, s0 + 6, tm, am) != 0)
            return -1;
        for (i = 0; i < 6; i++) B[6 + i][k] = (ap[i] - am[i]) / (2.0 * h);
    }
    return 0;
}

int sway_schedule(const CdprParams *p, const double point[4], const double guess[2], const SwayWeights *w,
                  SwaySchedule *out)
{
    SwaySchedule sc;
    double u[6], X[6], A[SWAY_NX][SWAY_NX], B[SWAY_NX][SWAY_NU];
    int k;
    if (sway_equilibrium(p, point, guess, sc.tilt, sc.tension) != SWAY_OK) return SWAY_NO_EQUILIBRIUM;
    for (k = 0; k < 4; k++) sc.point[k] = point[k];
    u[0] = sc.tilt[0];
    u[1] = sc.tilt[1];
    for (k = 0; k < 4; k++) u[2 + k] = sc.tension[k];
    X[0] = point[0];
    X[1] = point[1];
    X[2] = point[2];
    X[3] = sc.tilt[0];
    X[4] = sc.tilt[1];
    X[5] = point[3];
    if (tilt_gradient(p, point, u, sc.gradient) != 0 || plant_linearization(p, X, sc.tension, A, B) != 0)
        return SWAY_MODEL_UNDEFINED;
    if (w->design_step > 0.0) {
        if (sway_lqr_gain_sampled(A, B, w, sc.gain, sc.held_gain) != 0) return SWAY_NO_LQR;
    } else {
        if (sway_lqr_gain(A, B, w, sc.gain) != 0) return SWAY_NO_LQR;
        memset(sc.held_gain, 0, sizeof sc.held_gain);
    }
    *out = sc;
    return SWAY_OK;
}

void sway_tilt_guess(const SwaySchedule *sc, const double pos[4], double guess[2])
{
    int i, k;
    for (i = 0; i < 2; i++) {
        guess[i] = sc->tilt[i];
        for (k = 0; k < 4; k++) guess[i] += sc->gradient[i][k] * (pos[k] - sc->point[k]);
    }
}

void sway_reference_state(const SwaySchedule *sc, const double pos[4], const double vel[4], double s_ref[12])
{
    double tilt[2], rate[2];
    int i, k;
    sway_tilt_guess(sc, pos, tilt);
    for (i = 0; i < 2; i++) {
        rate[i] = 0.0;
        for (k = 0; k < 4; k++) rate[i] += sc->gradient[i][k] * vel[k];
    }
    s_ref[0] = pos[0];
    s_ref[1] = pos[1];
    s_ref[2] = pos[2];
    s_ref[3] = tilt[0];
    s_ref[4] = tilt[1];
    s_ref[5] = pos[3];
    s_ref[6] = vel[0];
    s_ref[7] = vel[1];
    s_ref[8] = vel[2];
    s_ref[9] = rate[0];
    s_ref[10] = rate[1];
    s_ref[11] = vel[3];
}

int sway_tensions(const CdprParams *p, const SwaySchedule *sc, const double s[12], const double pos[4],
                  const double vel[4], const double acc[4], double tau[4], double *cond, int *singular)
{
    return sway_tensions_held(p, sc, s, pos, vel, acc, NULL, tau, cond, singular);
}

int sway_tensions_held(const CdprParams *p, const SwaySchedule *sc, const double s[12], const double pos[4],
                       const double vel[4], const double acc[4], const double *held, double tau[4], double *cond,
                       int *singular)
{
    double du[4];
    double s_ref[12], xdd_ref[6], phi[6], col[6], Phi[6][4], PtP[4][4], rhs[4], A[4][4], e[12], unit[4];
    static const int OUT[4] = {0, 1, 2, 5};
    int i, j, k;
    sway_reference_state(sc, pos, vel, s_ref);
    for (k = 0; k < 3; k++) xdd_ref[k] = acc[k];
    for (i = 0; i < 2; i++) {
        xdd_ref[3 + i] = 0.0;
        for (k = 0; k < 4; k++) xdd_ref[3 + i] += sc->gradient[i][k] * acc[k];
    }
    xdd_ref[5] = acc[3];
    /* Xdd(tau) = Phi tau + phi at the reference state (affine in tau): phi = Xdd(0), Phi e_k = Xdd(e_k) - phi */
    *singular = 1;
    *cond = CDPR_COND_CAP;
    for (k = 0; k < 4; k++) unit[k] = 0.0;
    if (cdpr_forward_dynamics(p, s_ref, s_ref + 6, unit, phi) == 0) {
        *singular = 0;
        for (k = 0; k < 4 && !*singular; k++) {
            unit[k] = 1.0;
            *singular = cdpr_forward_dynamics(p, s_ref, s_ref + 6, unit, col) != 0;
            unit[k] = 0.0;
            for (i = 0; i < 6; i++) Phi[i][k] = col[i] - phi[i];
        }
    }
    if (!*singular) {
        /* least squares: Phi^T Phi tau = Phi^T (xdd_ref - phi) */
        for (i = 0; i < 4; i++) {
            rhs[i] = 0.0;
            for (k = 0; k < 6; k++) rhs[i] += Phi[k][i] * (xdd_ref[k] - phi[k]);
            for (j = 0; j < 4; j++) {
                PtP[i][j] = 0.0;
                for (k = 0; k < 6; k++) PtP[i][j] += Phi[k][i] * Phi[k][j];
            }
        }
        *singular = cdpr_solve(4, &PtP[0][0], rhs, tau) != 0;
        for (i = 0; i < 4; i++)
            for (j = 0; j < 4; j++) A[i][j] = Phi[OUT[i]][j];
        *cond = cdpr_condition_number4(A);
    }
    if (*singular)
        for (k = 0; k < 4; k++) tau[k] = sc->tension[k];
    for (i = 0; i < 12; i++) e[i] = s[i] - s_ref[i];
    if (held != NULL)
        for (k = 0; k < 4; k++) du[k] = held[k] - tau[k];
    for (k = 0; k < 4; k++)
        for (i = 0; i < 12; i++) tau[k] -= sc->gain[k][i] * e[i];
    if (held != NULL)
        for (k = 0; k < 4; k++)
            for (i = 0; i < 4; i++) tau[k] -= sc->held_gain[k][i] * du[i];
    return 0;
}

int sway_needs_update(const SwaySchedule *sc, const double pos[4], const double vel[4], double distance,
                      double angle)
{
    double d = 0.0, dg = fabs(pos[3] - sc->point[3]);
    int k, at_rest = 1;
    for (k = 0; k < 3; k++)
        if (fabs(pos[k] - sc->point[k]) > d) d = fabs(pos[k] - sc->point[k]);
    for (k = 0; k < 4; k++)
        if (vel[k] != 0.0) at_rest = 0;
    return d > distance || dg > angle || (at_rest && (d > 0.0 || dg > 0.0));
}
