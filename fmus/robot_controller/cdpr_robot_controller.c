/*
 * cdpr_robot_controller.c - input-output feedback linearization of an n-cable CDPR (n = CDPR_NCABLES, 3, 5..12;
 * the paper's n = 4 is cdpr_controller.c), generated per robot file.
 *
 * Outputs: as many pose coordinates as there are cables, at most six: 3 cables x, y, z; 5 cables x, y, z,
 * beta, gamma; 6 and more the full pose x, y, z, alpha, beta, gamma. Each has relative degree 2:
 * y'' = f(X, Xd) + A(X) tau with A = S M^-1 J^T (m x n) and f = -S M^-1 N. The outer loop of every output is
 * the paper's: v_k = y''_des + kd_k (y'_des - y') + kp_k (y_des - y), kp = p1 p2, kd = -(p1 + p2); x, y, z,
 * gamma follow the trajectory inputs, alpha and beta the fixed set point alpha_des, beta_des.
 * The tensions solve A tau = v - f:
 *   m = n (3, 5, 6 cables): the square system, tau = A^-1 (v - f), clipped to [tension_min, tension_max];
 *   n > 6: the redundancy is resolved by the improved closed-form tension distribution (Pott 2009): from the
 *     middle tau_m of the tension range, tau = tau_m + A^T (A A^T)^-1 (v - f - A tau_m); a cable outside its
 *     limits is fixed at the limit it violates most and the rest recomputed, until all are inside (feasible) or
 *     fewer than 6 free cables remain (`infeasible` is raised and the last distribution clipped).
 * A lost cable (on_cable_loss = 1 and the input cable_lost[i] = 1, after cable_loss_delay: controller_common.c)
 * is commanded 0 N and its column removed: the same distribution runs over the remaining cables (fixed at 0 from
 * the start, so A tau = b is solved by the others), the condition number is that of the remaining columns, and
 * `infeasible` is raised where no distribution within the limits exists (fewer free cables than outputs
 * included). Without a lost cable every operation is the one it always was.
 * A and f come from the model's forward dynamics (Xdd under tensions 0 and T e_i, T = m g): no matrix is
 * inverted but the m x m ones. When cond(A) > max_condition_number, a truncated pseudo-inverse is used and
 * `singular` and `saturated` are raised. Stateless: outputs follow inputs at once (direct feedthrough).
 */
#include <math.h>
#include <string.h>

#include "cdpr_linalg.h"
#include "cdpr_model.h"
#include "cdpr_params.h"
#include "controller_common.h"
#include "fmu_instance.h"

#if CDPR_NCABLES == 4
#error "the 4-cable robot's controller is cdpr_controller.c"
#endif

#if CDPR_NCABLES == 3
#define NOUT 3
static const int SEL[NOUT] = {0, 1, 2};
#elif CDPR_NCABLES == 5
#define NOUT 5
static const int SEL[NOUT] = {0, 1, 2, 4, 5};
#else
#define NOUT 6
static const int SEL[NOUT] = {0, 1, 2, 3, 4, 5};
#endif
#define NC CDPR_NCABLES
/* the lost-cable clocks fit the scratch slots (controller_common.h; C99: a negative array size is an error) */
typedef char lost_cable_clocks_fit[NC <= MODEL_SCRATCH ? 1 : -1];

static const unsigned int STATE_INPUT_VRS[12] = {VR_X,  VR_Y,  VR_Z,  VR_ALPHA,  VR_BETA,  VR_GAMMA,
                                                 VR_VX, VR_VY, VR_VZ, VR_DALPHA, VR_DBETA, VR_DGAMMA};
static const unsigned int POLE_VRS[6][2] = {{VR_POLE1_X, VR_POLE2_X},         {VR_POLE1_Y, VR_POLE2_Y},
                                            {VR_POLE1_Z, VR_POLE2_Z},         {VR_POLE1_ALPHA, VR_POLE2_ALPHA},
                                            {VR_POLE1_BETA, VR_POLE2_BETA}, {VR_POLE1_GAMMA, VR_POLE2_GAMMA}};

/* The reference of pose coordinate k: value, rate, acceleration (alpha, beta: the fixed set point, at rest). */
static void reference(const double *r, int k, double ref[3]) {
    static const unsigned int DES[6] = {VR_X_DES, VR_Y_DES, VR_Z_DES, VR_ALPHA_DES, VR_BETA_DES, VR_GAMMA_DES};
    static const unsigned int RATE[6] = {VR_VX_DES, VR_VY_DES, VR_VZ_DES, 0, 0, VR_DGAMMA_DES};
    static const unsigned int ACC[6] = {VR_AX_DES, VR_AY_DES, VR_AZ_DES, 0, 0, VR_DDGAMMA_DES};
    ref[0] = r[DES[k]];
    ref[1] = (k == 3 || k == 4) ? 0.0 : r[RATE[k]];
    ref[2] = (k == 3 || k == 4) ? 0.0 : r[ACC[k]];
}

/* A (NOUT x NC, row-major) and f (NOUT) at the state s. Returns 0, or -1 where the dynamics are undefined. */
static int decoupling(const CdprParams *p, const double s[12], double A[NOUT][NC], double f[NOUT]) {
    double tau[NC], x0[6], x1[6], T = p->mass * (p->g > 0.0 ? p->g : 1.0);
    int i, k;
    memset(tau, 0, sizeof tau);
    if (cdpr_forward_dynamics(p, s, s + 6, tau, x0) != 0) return -1;
    for (k = 0; k < NOUT; k++) f[k] = x0[SEL[k]];
    for (i = 0; i < NC; i++) {
        tau[i] = T;
        if (cdpr_forward_dynamics(p, s, s + 6, tau, x1) != 0) return -1;
        tau[i] = 0.0;
        for (k = 0; k < NOUT; k++) A[k][i] = (x1[SEL[k]] - x0[SEL[k]]) / T;
    }
    return 0;
}

/* G = A_F A_F^T (NOUT x NOUT) over the columns in free[]. */
static void gram(const double A[NOUT][NC], const int free_[NC], double G[NOUT][NOUT]) {
    int a, b, i;
    for (a = 0; a < NOUT; a++)
        for (b = 0; b < NOUT; b++) {
            double sum = 0.0;
            for (i = 0; i < NC; i++)
                if (free_[i]) sum += A[a][i] * A[b][i];
            G[a][b] = sum;
        }
}

/* 2-norm condition number of A over the cables not lost (NOUT x NC, full row rank expected): sqrt of the
 * eigenvalue ratio of A A^T. */
static double condition(const double A[NOUT][NC], const int lost[NC]) {
    double G[NOUT][NOUT], w[NOUT], V[NOUT * NOUT];
    int free_[NC], i;
    for (i = 0; i < NC; i++) free_[i] = !lost[i];
    gram(A, free_, G);
    cdpr_symmetric_eigen(NOUT, &G[0][0], w, V);
    if (!(w[0] > 0.0) || !isfinite(w[NOUT - 1])) return CDPR_COND_CAP;
    return sqrt(w[NOUT - 1] / w[0]) < CDPR_COND_CAP ? sqrt(w[NOUT - 1] / w[0]) : CDPR_COND_CAP;
}

/* x = A^T (A A^T)^+ b over the free columns (a truncated pseudo-inverse: eigenvalues of A A^T below
 * w_max / cond_max^2 dropped), the fixed columns' entries left as they are. Minimum-norm least squares. */
static void min_norm(const double A[NOUT][NC], const int free_[NC], const double b[NOUT], double cond_max,
                     double x[NC]) {
    double G[NOUT][NOUT], w[NOUT], V[NOUT * NOUT], y[NOUT];
    int a, j, i;
    gram(A, free_, G);
    cdpr_symmetric_eigen(NOUT, &G[0][0], w, V);
    for (a = 0; a < NOUT; a++) y[a] = 0.0;
    for (j = 0; j < NOUT; j++) {
        double coef = 0.0;
        if (!(w[j] > w[NOUT - 1] / (cond_max * cond_max)) || !(w[j] > 0.0)) continue;
        for (a = 0; a < NOUT; a++) coef += V[a * NOUT + j] * b[a];
        coef /= w[j];
        for (a = 0; a < NOUT; a++) y[a] += coef * V[a * NOUT + j];
    }
    for (i = 0; i < NC; i++) {
        if (!free_[i]) continue;
        x[i] = 0.0;
        for (a = 0; a < NOUT; a++) x[i] += A[a][i] * y[a];
    }
}

/* The tensions for A tau = b within [lo, hi] over the cables not lost (see the file comment; a lost cable is
 * fixed at 0 N). Returns 1 when they are inside the limits (feasible), 0 otherwise (then tau is the last
 * distribution, not yet clipped). */
static int distribute(const double A[NOUT][NC], const double b[NOUT], double lo, double hi, double cond_max,
                      int singular, const int lost[NC], int nlost, double tau[NC]) {
    int free_[NC], nfree = NC - nlost, i, a;
    double mid = 0.5 * (lo + hi);
    for (i = 0; i < NC; i++) {
        free_[i] = !lost[i];
        tau[i] = lost[i] ? 0.0 : mid;
    }
    for (;;) {
        double rhs[NOUT], dx[NC], worst = 0.0;
        int bad = -1;
        for (a = 0; a < NOUT; a++) { /* b - A tau, tau = fixed values and the middle for the free cables */
            rhs[a] = b[a];
            for (i = 0; i < NC; i++) rhs[a] -= A[a][i] * (free_[i] ? mid : tau[i]);
        }
        if (NOUT == NC && !singular && nlost == 0) {
            double sq[NOUT][NOUT];
            int k;
            for (a = 0; a < NOUT; a++)
                for (k = 0; k < NOUT; k++) sq[a][k] = A[a][k];
            if (cdpr_solve(NOUT, &sq[0][0], rhs, dx) != 0) min_norm(A, free_, rhs, cond_max, dx);
        } else {
            min_norm(A, free_, rhs, cond_max, dx);
        }
        for (i = 0; i < NC; i++) {
            double v, excess;
            if (!free_[i]) continue;
            v = tau[i] = mid + dx[i];
            excess = !(v >= lo) ? lo - v : v > hi ? v - hi : 0.0;
            if (!isfinite(v)) excess = INFINITY;
            if (excess > worst) {
                worst = excess;
                bad = i;
            }
        }
        if (bad < 0) return nfree >= NOUT; /* fewer cables than outputs: the wrench is not realized */
        if ((NOUT == NC && nlost == 0) || nfree <= NOUT) return 0;
        tau[bad] = tau[bad] < lo || !isfinite(tau[bad]) ? lo : hi;
        free_[bad] = 0;
        nfree--;
    }
}

ModelStatus model_initialize(ModelInstance *inst) {
    CdprParams p;
    if (cdpr_params_check(inst, &p) != MODEL_OK) return MODEL_ERROR;
    if (controller_check_settings(inst, POLE_VRS, 6) != 0) return MODEL_ERROR;
    if (controller_check_cable_loss(inst, 1, NC, 0) != 0) return MODEL_ERROR;
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst) {
    CdprParams p;
    double *r = inst->d.r;
    double s[12], A[NOUT][NC], f[NOUT], b[NOUT], tau[NC], cond;
    double lo = r[VR_TENSION_MIN], hi = r[VR_TENSION_MAX];
    int k, singular, feasible, clipped = 0, lost[NC], nlost;
    int was_singular = inst->d.b[VR_SINGULAR], was_saturated = inst->d.b[VR_SATURATED];
    int was_infeasible = inst->d.b[VR_INFEASIBLE];
    cdpr_params_cached(&inst->d, &p);
    nlost = controller_lost_cables(inst, NC, 0, lost);
    if (nlost < 0) return MODEL_ERROR;
    for (k = 0; k < 12; k++) s[k] = r[STATE_INPUT_VRS[k]];
    if (decoupling(&p, s, A, f) != 0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "t = %g: the model is undefined at this pose (beta = %g at the Euler-angle singularity, or a "
                "zero-length cable)", inst->d.time, s[4]);
        return MODEL_ERROR;
    }
    for (k = 0; k < NOUT; k++) {
        double ref[3], p1 = r[POLE_VRS[SEL[k]][0]], p2 = r[POLE_VRS[SEL[k]][1]];
        reference(r, SEL[k], ref);
        b[k] = ref[2] - (p1 + p2) * (ref[1] - s[6 + SEL[k]]) + p1 * p2 * (ref[0] - s[SEL[k]]) - f[k];
    }
    cond = condition(A, lost);
    singular = !(cond <= r[VR_MAX_CONDITION_NUMBER]);
    feasible = distribute(A, b, lo, hi, r[VR_MAX_CONDITION_NUMBER], singular, lost, nlost, tau);
    for (k = 0; k < NC; k++)
        if (lost[k]) tau[k] = lo; /* not clipped: it is not commanded */
    clipped = controller_clip_tensions(inst, tau, NC, lo, hi);
    for (k = 0; k < NC; k++)
        if (lost[k]) r[VRA_TENSION[k]] = 0.0;
    r[VR_CONDITION_NUMBER] = cond;
    inst->d.b[VR_SINGULAR] = singular;
    inst->d.b[VR_SATURATED] = singular || clipped;
    inst->d.b[VR_INFEASIBLE] = (NC > NOUT || nlost > 0) && !feasible;
    if (singular && !was_singular)
        fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                "t = %g: decoupling matrix near-singular (condition number %.3g > %g): truncated pseudo-inverse used",
                inst->d.time, cond, r[VR_MAX_CONDITION_NUMBER]);
    if (inst->d.b[VR_INFEASIBLE] && !was_infeasible)
        fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                "t = %g: no tension distribution within [%g, %g] N realizes the commanded wrench: tensions clipped",
                inst->d.time, lo, hi);
    else if (!inst->d.b[VR_INFEASIBLE] && was_infeasible)
        fmu_log(inst, MODEL_OK, "logEvents", "t = %g: a feasible tension distribution exists again", inst->d.time);
    controller_log_saturation(inst, was_saturated, lo, hi);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    (void)inst;
    (void)h;
    return MODEL_OK;
}
