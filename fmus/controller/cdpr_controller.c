/*
 * cdpr_controller.c - input-output feedback linearization of the CDPR (paper eqs. 13-19).
 *
 * Outputs y = (x, y, z, gamma) have relative degree 2: y'' = f(X, Xd) + A(X) tau with A = S M^-1 J^T.
 * The outer loop v_k = y''_des + kd_k (y'_des - y') + kp_k (y_des - y), kp = p1 p2, kd = -(p1 + p2),
 * gives tau = A^-1 (v - f), clipped to [tension_min, tension_max]. When cond(A) > max_condition_number the
 * solve uses a truncated pseudo-inverse instead, and `singular` and `saturated` are raised.
 * The controller is stateless: its outputs follow its inputs at once (direct feedthrough).
 * Parameter law = 1 selects the sway-damping law instead (sway_controller.c, sway_damping.c).
 * A lost cable (on_cable_loss = 1, law paper, the input cable_lost[i] = 1 after cable_loss_delay:
 * controller_common.c) switches to the controlled descent on the remaining cables (cable_descent.c).
 */
#include <math.h>

#include "cdpr_linalg.h"
#include "cdpr_model.h"
#include "cdpr_params.h"
#include "controller_common.h"
#include "fmu_instance.h"
#include "cable_descent.h"
#include "sway_controller.h"

static const unsigned int OUT_VRS[4] = {VR_X, VR_Y, VR_Z, VR_GAMMA};
static const unsigned int RATE_VRS[4] = {VR_VX, VR_VY, VR_VZ, VR_DGAMMA};
static const unsigned int DES_VRS[4] = {VR_X_DES, VR_Y_DES, VR_Z_DES, VR_GAMMA_DES};
static const unsigned int DES_RATE_VRS[4] = {VR_VX_DES, VR_VY_DES, VR_VZ_DES, VR_DGAMMA_DES};
static const unsigned int DES_ACC_VRS[4] = {VR_AX_DES, VR_AY_DES, VR_AZ_DES, VR_DDGAMMA_DES};
static const unsigned int POLE_VRS[4][2] = {{VR_POLE1_X, VR_POLE2_X}, {VR_POLE1_Y, VR_POLE2_Y},
                                            {VR_POLE1_Z, VR_POLE2_Z}, {VR_POLE1_GAMMA, VR_POLE2_GAMMA}};
static const unsigned int STATE_INPUT_VRS[12] = {VR_X,  VR_Y,  VR_Z,  VR_ALPHA,  VR_BETA,  VR_GAMMA,
                                                 VR_VX, VR_VY, VR_VZ, VR_DALPHA, VR_DBETA, VR_DGAMMA};

/* the lost-cable clocks' scratch slots (controller_common.h): 4..7, after the sway law's 0..2, before the
 * descent's 12..15 (cable_descent.c) */
#define LOSS_SCRATCH 4

static int r_on_cable_loss(const ModelInstance *inst) { return inst->d.r[VR_ON_CABLE_LOSS] != 0.0; }

ModelStatus model_initialize(ModelInstance *inst) {
    CdprParams p;
    if (cdpr_params_check(inst, &p) != MODEL_OK) return MODEL_ERROR;
    if (controller_check_settings(inst, POLE_VRS, 4) != 0) return MODEL_ERROR;
    if (sway_law_initialize(inst) != 0) return MODEL_ERROR;
    if (controller_check_cable_loss(inst, 1, 4, LOSS_SCRATCH) != 0) return MODEL_ERROR;
    if (r_on_cable_loss(inst) && sway_law_selected(inst)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameter 'on_cable_loss' = 1 (controlled descent) is a setting of law = 0 (the paper's), not of law = 1");
        return MODEL_ERROR;
    }
    if (r_on_cable_loss(inst) && cable_descent_check(inst) != 0) return MODEL_ERROR;
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst) {
    CdprParams p;
    double *r = inst->d.r;
    double s[12], A[4][4], f[4], b[4], tau[4], cond;
    double lo = r[VR_TENSION_MIN], hi = r[VR_TENSION_MAX];
    int k, singular, clipped, lost[4], nlost;
    int was_singular = inst->d.b[VR_SINGULAR], was_saturated = inst->d.b[VR_SATURATED];
    nlost = controller_lost_cables(inst, 4, LOSS_SCRATCH, lost); /* validates the inputs; never > 0 under the sway law */
    if (nlost < 0) return MODEL_ERROR;
    if (sway_law_selected(inst)) return sway_law_update(inst) == 0 ? MODEL_OK : MODEL_ERROR;
    cdpr_params_cached(&inst->d, &p);
    for (k = 0; k < 12; k++) s[k] = r[STATE_INPUT_VRS[k]];
    if (cdpr_decoupling(&p, s, s + 6, A, f) != 0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "t = %g: the model is undefined at this pose (beta = %g at the Euler-angle singularity, or a "
                "zero-length cable)", inst->d.time, s[4]);
        return MODEL_ERROR;
    }
    if (nlost > 0 && cable_descent_update(inst, &p, s, lost) != 0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: the controlled descent: the model is undefined at this "
                "pose (beta = %g)", inst->d.time, s[4]);
        return MODEL_ERROR;
    }
    if (nlost > 0) return MODEL_OK;
    for (k = 0; k < 4; k++) {
        double p1 = r[POLE_VRS[k][0]], p2 = r[POLE_VRS[k][1]];
        double v = r[DES_ACC_VRS[k]] - (p1 + p2) * (r[DES_RATE_VRS[k]] - r[RATE_VRS[k]]) +
                   p1 * p2 * (r[DES_VRS[k]] - r[OUT_VRS[k]]);
        b[k] = v - f[k];
    }
    cond = cdpr_condition_number4(A); /* CDPR_COND_CAP when singular */
    singular = !(cond <= r[VR_MAX_CONDITION_NUMBER]) || cdpr_solve(4, &A[0][0], b, tau) != 0;
    if (singular) cdpr_truncated_solve4(A, b, r[VR_MAX_CONDITION_NUMBER], tau);
    clipped = controller_clip_tensions(inst, tau, 4, lo, hi);
    r[VR_CONDITION_NUMBER] = cond;
    inst->d.b[VR_SINGULAR] = singular;
    inst->d.b[VR_SATURATED] = singular || clipped;
    if (singular && !was_singular)
        fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                "t = %g: decoupling matrix near-singular (condition number %.3g > %g): truncated pseudo-inverse used, "
                "tensions saturated", inst->d.time, cond, r[VR_MAX_CONDITION_NUMBER]);
    else if (!singular && was_singular)
        fmu_log(inst, MODEL_OK, "logEvents", "t = %g: decoupling matrix regular again (condition number %.3g)",
                inst->d.time, cond);
    controller_log_saturation(inst, was_saturated, lo, hi);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    if (sway_law_selected(inst)) sway_law_step(inst, h);
    return MODEL_OK;
}
