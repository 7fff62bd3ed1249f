/*
 * cdpr_trajectory.c - rest-to-rest quintic path of (x, y, z, gamma):
 *   s(u) = 10 u^3 - 15 u^4 + 6 u^5,  u = clamp((t - t_start) / duration, 0, 1),
 *   q(t) = q_start + (q_end - q_start) s(u), with q' and q'' from s'(u) / duration and s''(u) / duration^2.
 * The outputs are a function of time only; a step just advances the time.
 */
#include <math.h>

#include "fmu_instance.h"

fmi2Status model_initialize(ModelInstance *inst) {
    if (!(inst->d.r[VR_DURATION] > 0.0)) {
        fmu_log(inst, fmi2Error, "logStatusError", "parameter 'duration' = %g must be > 0", inst->d.r[VR_DURATION]);
        return fmi2Error;
    }
    inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status model_update(ModelInstance *inst) {
    static const unsigned int start[4] = {VR_X_START, VR_Y_START, VR_Z_START, VR_GAMMA_START};
    static const unsigned int end[4] = {VR_X_END, VR_Y_END, VR_Z_END, VR_GAMMA_END};
    static const unsigned int pos[4] = {VR_X_DES, VR_Y_DES, VR_Z_DES, VR_GAMMA_DES};
    static const unsigned int vel[4] = {VR_VX_DES, VR_VY_DES, VR_VZ_DES, VR_DGAMMA_DES};
    static const unsigned int acc[4] = {VR_AX_DES, VR_AY_DES, VR_AZ_DES, VR_DDGAMMA_DES};
    double *r = inst->d.r;
    double T = r[VR_DURATION];
    double u = (inst->d.time - r[VR_T_START]) / T;
    double s, ds, dds;
    int k;
    if (u <= 0.0) {
        s = ds = dds = 0.0;
    } else if (u >= 1.0) {
        s = 1.0;
        ds = dds = 0.0;
    } else {
        s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
        ds = u * u * (30.0 + u * (-60.0 + 30.0 * u)) / T;
        dds = u * (60.0 + u * (-180.0 + 120.0 * u)) / (T * T);
    }
    for (k = 0; k < 4; k++) {
        double delta = r[end[k]] - r[start[k]];
        r[pos[k]] = r[start[k]] + delta * s;
        r[vel[k]] = delta * ds;
        r[acc[k]] = delta * dds;
    }
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *inst, double h) {
    (void)inst;
    (void)h;
    return fmi2OK;
}

void model_input_set(ModelInstance *inst, unsigned int vr, double value) {
    (void)inst;
    (void)vr;
    (void)value;
}
