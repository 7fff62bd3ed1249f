/*
 * cable_descent.c - the controlled descent of the 4-cable robot on its remaining cables (cable_descent.h).
 *
 * The paper's outer loop on three coordinates: v_k = a_ref + kd_k (v_ref - v_k) + kp_k (p_ref - p_k), with the
 * paper's poles of each output (alpha and beta: gamma's), and the tensions of the remaining cables from those
 * three rows of Xdd = f + A tau (A, f from the forward dynamics, as the generalized controller's). descent_hold
 * = 0 tracks x, y, z ("position"), 1 tracks z, alpha, beta ("level": the platform kept level, x and y left to
 * swing as a pendulum). The reference starts where the platform is when the loss is acted on (t_e, x_e, y_e, z_e,
 * kept in scratch_r[12..15], scratch_i[12] = 1 once captured): x_e, y_e held (position), alpha = beta = 0
 * (level), z_ref = max(z_stop, z_e - s (t - t_e)) with z_stop = min(descent_z, z_e), vz_ref = -s while it
 * descends. Three cables cannot hold six coordinates: the other three are the zero dynamics of the tracked ones
 * (docs/recovery.md says what they do).
 */
#include "cable_descent.h"

#include <math.h>

#include "cdpr_linalg.h"
#include "cdpr_model.h"
#include "controller_common.h"

enum { S_X = 12, S_Y = 13, S_Z = 14, S_T = 15, S_ENGAGED = 12 };

int cable_descent_check(ModelInstance *inst) {
    const double *r = inst->d.r;
    int k;
    inst->d.scratch_i[S_ENGAGED] = 0;
    for (k = S_X; k <= S_T; k++) inst->d.scratch_r[k] = 0.0;
    if (!(r[VR_DESCENT_SPEED] > 0.0) || !isfinite(r[VR_DESCENT_SPEED])) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'descent_speed' = %g m/s must be finite and > 0",
                r[VR_DESCENT_SPEED]);
        return -1;
    }
    if (!fmu_whole_number(r[VR_DESCENT_HOLD], 0.0, 1.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'descent_hold' = %g must be 0 or 1",
                r[VR_DESCENT_HOLD]);
        return -1;
    }
    if (!isfinite(r[VR_DESCENT_Z])) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'descent_z' = %g m must be finite", r[VR_DESCENT_Z]);
        return -1;
    }
    return 0;
}

/* ref[k][0..2]: value, rate, acceleration of the tracked coordinates (x, y, z, or z, alpha, beta when level) */
static void descent_reference(ModelData *d, int level, double ref[3][3]) {
    double speed = d->r[VR_DESCENT_SPEED], z_e, z_stop, z;
    int k, iz = level ? 0 : 2;
    if (!d->scratch_i[S_ENGAGED]) {
        d->scratch_i[S_ENGAGED] = 1;
        d->scratch_r[S_X] = d->r[VR_X];
        d->scratch_r[S_Y] = d->r[VR_Y];
        d->scratch_r[S_Z] = d->r[VR_Z];
        d->scratch_r[S_T] = d->time;
    }
    z_e = d->scratch_r[S_Z];
    z_stop = d->r[VR_DESCENT_Z] < z_e ? d->r[VR_DESCENT_Z] : z_e;
    z = z_e - speed * (d->time - d->scratch_r[S_T]);
    for (k = 0; k < 3; k++) ref[k][0] = ref[k][1] = ref[k][2] = 0.0; /* level: alpha = beta = 0, at rest */
    if (!level) {
        ref[0][0] = d->scratch_r[S_X];
        ref[1][0] = d->scratch_r[S_Y];
    }
    ref[iz][0] = z > z_stop ? z : z_stop;
    ref[iz][1] = z > z_stop ? -speed : 0.0;
}

/* A (6 x 4) and f (6): Xdd = f + A tau, from the forward dynamics under tensions 0 and T e_i (T = m g) */
static int full_decoupling(const CdprParams *p, const double s[12], double A[6][4], double f[6]) {
    double tau[4] = {0.0, 0.0, 0.0, 0.0}, x1[6], T = p->mass * (p->g > 0.0 ? p->g : 1.0);
    int i, k;
    if (cdpr_forward_dynamics(p, s, s + 6, tau, f) != 0) return -1;
    for (i = 0; i < 4; i++) {
        tau[i] = T;
        if (cdpr_forward_dynamics(p, s, s + 6, tau, x1) != 0) return -1;
        tau[i] = 0.0;
        for (k = 0; k < 6; k++) A[k][i] = (x1[k] - f[k]) / T;
    }
    return 0;
}

int cable_descent_update(ModelInstance *inst, const CdprParams *p, const double s[12], const int lost[4]) {
    static const unsigned int POLES[6][2] = {{VR_POLE1_X, VR_POLE2_X}, {VR_POLE1_Y, VR_POLE2_Y},
                                             {VR_POLE1_Z, VR_POLE2_Z}, {VR_POLE1_GAMMA, VR_POLE2_GAMMA},
                                             {VR_POLE1_GAMMA, VR_POLE2_GAMMA}, {VR_POLE1_GAMMA, VR_POLE2_GAMMA}};
    static const int ROWS[2][3] = {{0, 1, 2}, {2, 3, 4}};
    double *r = inst->d.r, ref[3][3], A[6][4], f[6], b[3], N[9], g[3], x[3], w[3], V[9], tau[4];
    double lo = r[VR_TENSION_MIN], hi = r[VR_TENSION_MAX], cond;
    int level = r[VR_DESCENT_HOLD] == 1.0, col[4], m = 0, i, j, k, singular, clipped;
    int was_saturated = inst->d.b[VR_SATURATED];
    if (full_decoupling(p, s, A, f) != 0) return -1;
    descent_reference(&inst->d, level, ref);
    for (k = 0; k < 3; k++) {
        int q = ROWS[level][k];
        double p1 = r[POLES[q][0]], p2 = r[POLES[q][1]];
        b[k] = ref[k][2] - (p1 + p2) * (ref[k][1] - s[6 + q]) + p1 * p2 * (ref[k][0] - s[q]) - f[q];
    }
    for (i = 0; i < 4; i++)
        if (!lost[i]) col[m++] = i;
    /* least squares over the remaining columns: (Ar^T Ar) x = Ar^T b (3 cables: Ar square, the exact solution) */
    for (i = 0; i < m; i++) {
        g[i] = 0.0;
        for (k = 0; k < 3; k++) g[i] += A[ROWS[level][k]][col[i]] * b[k];
        for (j = 0; j < m; j++) {
            N[i * m + j] = 0.0;
            for (k = 0; k < 3; k++) N[i * m + j] += A[ROWS[level][k]][col[i]] * A[ROWS[level][k]][col[j]];
        }
    }
    cond = CDPR_COND_CAP;
    if (m > 0) {
        cdpr_symmetric_eigen(m, N, w, V);
        if (w[0] > 0.0 && isfinite(w[m - 1]) && sqrt(w[m - 1] / w[0]) < CDPR_COND_CAP) cond = sqrt(w[m - 1] / w[0]);
    }
    singular = m == 0 || !(cond <= r[VR_MAX_CONDITION_NUMBER]) || cdpr_solve(m, N, g, x) != 0;
    for (i = 0; i < 4; i++) tau[i] = lo;
    for (i = 0; i < m; i++) tau[col[i]] = singular ? lo : x[i];
    clipped = controller_clip_tensions(inst, tau, 4, lo, hi);
    for (i = 0; i < 4; i++)
        if (lost[i]) r[VRA_TENSION[i]] = 0.0;
    r[VR_CONDITION_NUMBER] = cond;
    inst->d.b[VR_SINGULAR] = singular;
    inst->d.b[VR_SATURATED] = singular || clipped;
    controller_log_saturation(inst, was_saturated, lo, hi);
    return 0;
}
