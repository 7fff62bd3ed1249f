/*
 * controller_common.c - the settings checks and the tension clipping shared by the controllers
 * (controller_common.h).
 */
#include "controller_common.h"

#include <math.h>

int controller_check_settings(ModelInstance *inst, const unsigned int (*pole_vrs)[2], int n_outputs)
{
    const double *r = inst->d.r;
    int k, j;
    if (!(r[VR_TENSION_MIN] < r[VR_TENSION_MAX])) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameters 'tension_min' = %g and 'tension_max' = %g: need min < max", r[VR_TENSION_MIN],
                r[VR_TENSION_MAX]);
        return -1;
    }
    if (!(r[VR_MAX_CONDITION_NUMBER] >= 1.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'max_condition_number' = %g must be >= 1",
                r[VR_MAX_CONDITION_NUMBER]);
        return -1;
    }
    for (k = 0; k < n_outputs; k++)
        for (j = 0; j < 2; j++)
            if (r[pole_vrs[k][j]] >= 0.0)
                fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                        "parameter '%s' = %g is not in the left half-plane: that output is not stable",
                        REAL_VARS[pole_vrs[k][j]].name, r[pole_vrs[k][j]]);
    return 0;
}

int controller_clip(double *tau, int n, double lo, double hi)
{
    int k, clipped = 0;
    for (k = 0; k < n; k++) {
        if (!(tau[k] >= lo)) { /* also catches NaN */
            tau[k] = lo;
            clipped = 1;
        } else if (tau[k] > hi) {
            tau[k] = hi;
            clipped = 1;
        }
    }
    return clipped;
}

int controller_clip_tensions(ModelInstance *inst, double *tau, int n, double lo, double hi)
{
    int k, clipped = controller_clip(tau, n, lo, hi);
    for (k = 0; k < n; k++) inst->d.r[VRA_TENSION[k]] = tau[k];
    return clipped;
}

void controller_log_saturation(ModelInstance *inst, int was_saturated, double lo, double hi)
{
    if (inst->d.b[VR_SATURATED] && !was_saturated)
        fmu_log(inst, MODEL_WARNING, "logStatusWarning", "t = %g: commanded tensions saturated at [%g, %g] N",
                inst->d.time, lo, hi);
    else if (!inst->d.b[VR_SATURATED] && was_saturated)
        fmu_log(inst, MODEL_OK, "logEvents", "t = %g: tensions within limits again", inst->d.time);
}

int controller_check_cable_loss(ModelInstance *inst, int max_mode, int n, int base)
{
    const double *r = inst->d.r;
    int i;
    if (!fmu_whole_number(r[VR_ON_CABLE_LOSS], 0.0, (double)max_mode)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'on_cable_loss' = %g must be a whole number in 0..%d",
                r[VR_ON_CABLE_LOSS], max_mode);
        return -1;
    }
    if (!(r[VR_CABLE_LOSS_DELAY] >= 0.0) || !isfinite(r[VR_CABLE_LOSS_DELAY])) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'cable_loss_delay' = %g s must be finite and >= 0",
                r[VR_CABLE_LOSS_DELAY]);
        return -1;
    }
    for (i = base; i < base + n && i < MODEL_SCRATCH; i++) {
        inst->d.scratch_i[i] = 0;
        inst->d.scratch_r[i] = 0.0;
    }
    return 0;
}

int controller_lost_cables(ModelInstance *inst, int n, int base, int lost[])
{
    ModelData *d = &inst->d;
    double now = d->time, tol = 1e-9 * (fabs(now) > 1.0 ? fabs(now) : 1.0);
    int i, count = 0;
    for (i = 0; i < n; i++) {
        double v = d->r[VRA_CABLE_LOST[i]];
        lost[i] = 0;
        if (v != 0.0 && v != 1.0) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: input 'cable_lost[%d]' = %g must be 0 or 1", now,
                    i + 1, v);
            return -1;
        }
        if (v == 0.0) {
            d->scratch_i[base + i] = 0;
            continue;
        }
        if (!d->scratch_i[base + i]) {
            d->scratch_i[base + i] = 1;
            d->scratch_r[base + i] = now;
        }
        if (d->r[VR_ON_CABLE_LOSS] != 0.0 && now >= d->scratch_r[base + i] + d->r[VR_CABLE_LOSS_DELAY] - tol) {
            lost[i] = 1;
            count++;
            if (d->scratch_i[base + i] == 1) {
                d->scratch_i[base + i] = 2;
                fmu_log(inst, MODEL_OK, "logEvents", "t = %g: cable %d lost (read at t = %g): no longer commanded",
                        now, i + 1, d->scratch_r[base + i]);
            }
        }
    }
    return count;
}
