/*
 * cdpr_faulty.c - test double: the rest-to-rest quintic reference of cdpr_trajectory (path = 0, no input
 * shaping) with a fault injected from fault_time on (see fault_mode in variables.toml). It goes through the
 * project's one FMI wrapper, so every fault reaches the master exactly as a real FMU's would.
 */
#include <math.h>

#include "fmu_instance.h"

enum { F_NONE, F_DISCARD, F_ERROR, F_FATAL, F_NAN, F_INF, F_OFFSET, F_DISCARD_LARGE, F_GET_ERROR, F_GET_STATE_ERROR,
       F_SET_STATE_ERROR, F_LAST = F_SET_STATE_ERROR };

static const unsigned int START_VRS[4] = {VR_X_START, VR_Y_START, VR_Z_START, VR_GAMMA_START};
static const unsigned int END_VRS[4] = {VR_X_END, VR_Y_END, VR_Z_END, VR_GAMMA_END};
static const unsigned int POS_VRS[4] = {VR_X_DES, VR_Y_DES, VR_Z_DES, VR_GAMMA_DES};
static const unsigned int VEL_VRS[4] = {VR_VX_DES, VR_VY_DES, VR_VZ_DES, VR_DGAMMA_DES};
static const unsigned int ACC_VRS[4] = {VR_AX_DES, VR_AY_DES, VR_AZ_DES, VR_DDGAMMA_DES};

static int mode(const ModelInstance *inst) { return (int)inst->d.r[VR_FAULT_MODE]; }

static int faulty_now(const ModelInstance *inst) {
    return mode(inst) != F_NONE && inst->d.time >= inst->d.r[VR_FAULT_TIME] - 1e-12;
}

ModelStatus model_initialize(ModelInstance *inst) {
    const double *r = inst->d.r;
    double m = r[VR_FAULT_MODE];
    if (!(r[VR_DURATION] > 0.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'duration' = %g must be > 0", r[VR_DURATION]);
        return MODEL_ERROR;
    }
    if (!(m >= 0.0 && m <= F_LAST && m == floor(m))) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'fault_mode' = %g must be a whole number 0..%d", m,
                F_LAST);
        return MODEL_ERROR;
    }
    if (r[VR_PATH] != 0.0 || r[VR_SHAPER_FREQUENCY1] != 0.0 || r[VR_SHAPER_FREQUENCY2] != 0.0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "cdpr_faulty implements only path = 0 without input shaping");
        return MODEL_ERROR;
    }
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst) {
    double *r = inst->d.r;
    double u = (inst->d.time - r[VR_T_START]) / r[VR_DURATION], T = r[VR_DURATION], s, ds, dds;
    int k;
    if (faulty_now(inst) && mode(inst) == F_GET_ERROR) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: injected fault: outputs cannot be computed",
                inst->d.time);
        return MODEL_ERROR;
    }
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
        double delta = r[END_VRS[k]] - r[START_VRS[k]];
        r[POS_VRS[k]] = r[START_VRS[k]] + delta * s;
        r[VEL_VRS[k]] = delta * ds;
        r[ACC_VRS[k]] = delta * dds;
    }
    if (faulty_now(inst)) {
        if (mode(inst) == F_NAN) r[VR_X_DES] = NAN;
        if (mode(inst) == F_INF) r[VR_X_DES] = INFINITY;
        if (mode(inst) == F_OFFSET) r[VR_X_DES] += r[VR_FAULT_VALUE];
    }
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    int m = mode(inst);
    if (!faulty_now(inst)) return MODEL_OK;
    if (m == F_DISCARD || (m == F_DISCARD_LARGE && h > inst->d.r[VR_FAULT_MAX_STEP] * (1.0 + 1e-12))) {
        fmu_log(inst, MODEL_DISCARD, "logStatusWarning", "t = %.17g: injected fault: step of %g s discarded",
                inst->d.time, h);
        return MODEL_DISCARD;
    }
    if (m == F_ERROR || m == F_FATAL) {
        fmu_log(inst, m == F_ERROR ? MODEL_ERROR : MODEL_FATAL, "logStatusError", "t = %.17g: injected fault: %s",
                inst->d.time, m == F_ERROR ? "fmi2Error" : "fmi2Fatal");
        return m == F_ERROR ? MODEL_ERROR : MODEL_FATAL;
    }
    return MODEL_OK;
}

/* fault_mode 9 and 10: fmi2GetFMUstate, or fmi2SetFMUstate, refused from fault_time on (the instance's time:
 * for a restore, the time the step being retaken reached) */
ModelStatus model_state_hook(ModelInstance *inst, int restore) {
    int m = mode(inst);
    if (!faulty_now(inst) || m != (restore ? F_SET_STATE_ERROR : F_GET_STATE_ERROR)) return MODEL_OK;
    fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %.17g: injected fault: FMU state %s refused", inst->d.time,
            restore ? "restore" : "save");
    return MODEL_ERROR;
}
