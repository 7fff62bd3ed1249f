/*
 * cdpr_plant.c - the CDPR plant: 12 continuous states [X, Xd] (X = x, y, z, alpha, beta, gamma), one
 * tension input per cable (CDPR_NCABLES: 4, or n for a plant generated for an n-cable robot file) applied as
 * max(tension, 0) (a cable cannot push), cable lengths as further outputs. A broken cable (parameter
 * cable_broken[i] = 1, tunable: it may be set while the plant runs) applies 0 N whatever it is commanded.
 * Co-Simulation integrates with fixed-step RK4, never longer than integrator_step, ending exactly at t + h.
 */
#include <math.h>
#include <string.h>

#include "cdpr_model.h"
#include "cdpr_params.h"
#include "fmu_instance.h"

#define NX 12

static void load_state(const ModelData *d, double s[NX]) {
    int k;
    for (k = 0; k < NX; k++) s[k] = d->r[STATE_VRS[k]];
}

static void applied_tensions(const ModelData *d, double tau[CDPR_NCABLES]) {
    int i;
    for (i = 0; i < CDPR_NCABLES; i++) {
        tau[i] = d->r[VRA_TENSION[i]] > 0.0 ? d->r[VRA_TENSION[i]] : 0.0;
        if (d->r[VRA_CABLE_BROKEN[i]] != 0.0) tau[i] = 0.0; /* a broken cable pulls nothing */
    }
}

/* The parameters that may change while the plant runs (mass, inertia.*, cable_broken[i]: variability tunable)
 * checked once after each change (the wrapper clears cache_valid when a parameter is set), before anything
 * refills the cache (model_update, model_derivatives, model_do_step all call this first): the model stays
 * defined, or the call fails with a message naming the parameter. */
static ModelStatus check_tunables(ModelInstance *inst) {
    CdprParams p;
    int i;
    if (inst->d.cache_valid) return MODEL_OK;
    if (cdpr_params_check(inst, &p) != MODEL_OK) return MODEL_ERROR;
    for (i = 0; i < CDPR_NCABLES; i++) {
        double v = inst->d.r[VRA_CABLE_BROKEN[i]];
        if (!(v == 0.0 || v == 1.0)) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'cable_broken[%d]' = %g must be 0 or 1", i + 1,
                    v);
            return MODEL_ERROR;
        }
    }
    return MODEL_OK;
}

ModelStatus model_initialize(ModelInstance *inst) {
    CdprParams p;
    ModelData *d = &inst->d;
    static const unsigned int pose0[6] = {VR_X0, VR_Y0, VR_Z0, VR_ALPHA0, VR_BETA0, VR_GAMMA0};
    int k;
    if (cdpr_params_check(inst, &p) != MODEL_OK) return MODEL_ERROR;
    d->cache_valid = 0;
    if (check_tunables(inst) != MODEL_OK) return MODEL_ERROR;
    if (!(d->r[VR_INTEGRATOR_STEP] > 0.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'integrator_step' = %g must be > 0",
                d->r[VR_INTEGRATOR_STEP]);
        return MODEL_ERROR;
    }
    if (fabs(cos(d->r[VR_BETA0])) < 1e-6) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameter 'beta0' = %g: cos(beta) = 0 is the Euler-angle singularity", d->r[VR_BETA0]);
        return MODEL_ERROR;
    }
    for (k = 0; k < 6; k++) {
        d->r[STATE_VRS[k]] = d->r[pose0[k]];
        d->r[STATE_VRS[6 + k]] = 0.0;
    }
    d->outputs_stale = 1;
    return MODEL_OK;
}

/* The outputs: the cable lengths (the der(...) variables are model_derivatives', evaluated only when read). */
ModelStatus model_update(ModelInstance *inst) {
    CdprParams p;
    double s[NX], lengths[CDPR_NCABLES];
    int k;
    if (check_tunables(inst) != MODEL_OK) return MODEL_ERROR;
    cdpr_params_cached(&inst->d, &p);
    load_state(&inst->d, s);
    cdpr_cable_lengths(&p, s, lengths);
    for (k = 0; k < CDPR_NCABLES; k++) inst->d.r[VRA_CABLE_LENGTH[k]] = lengths[k];
    return MODEL_OK;
}

ModelStatus model_derivatives(ModelInstance *inst) {
    CdprParams p;
    double s[NX], ds[NX], tau[CDPR_NCABLES];
    int k;
    if (check_tunables(inst) != MODEL_OK) return MODEL_ERROR;
    cdpr_params_cached(&inst->d, &p);
    load_state(&inst->d, s);
    applied_tensions(&inst->d, tau);
    if (cdpr_state_rate(&p, s, tau, ds) != 0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "t = %g: derivatives undefined (beta = %g at the Euler-angle singularity, or a zero-length cable)",
                inst->d.time, s[4]);
        return MODEL_ERROR;
    }
    for (k = 0; k < NX; k++) inst->d.r[DERIVATIVE_VRS[k]] = ds[k];
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    CdprParams p;
    double s[NX], next[NX], tau[CDPR_NCABLES];
    double dt;
    long n, step;
    int k;
    if (check_tunables(inst) != MODEL_OK) return MODEL_ERROR;
    n = fmu_substeps(inst, h, inst->d.r[VR_INTEGRATOR_STEP]);
    if (n == 0) return MODEL_DISCARD;
    dt = h / (double)n;
    cdpr_params_cached(&inst->d, &p);
    load_state(&inst->d, s);
    applied_tensions(&inst->d, tau);
    for (step = 0; step < n; step++) {
        if (cdpr_rk4_step(&p, s, tau, dt, next) != 0) {
            fmu_log(inst, MODEL_DISCARD, "logStatusWarning",
                    "fmi2DoStep: the step from t = %.12g cannot be taken (Euler-angle singularity, zero-length "
                    "cable or non-finite state); the state is unchanged", inst->d.time);
            return MODEL_DISCARD;
        }
        memcpy(s, next, sizeof s);
    }
    for (k = 0; k < NX; k++) inst->d.r[STATE_VRS[k]] = s[k];
    return MODEL_OK;
}

void model_input_set(ModelInstance *inst, unsigned int vr, double value) {
    int i;
    if (!(value < 0.0)) return;
    for (i = 0; i < CDPR_NCABLES; i++) {
        if (vr == VRA_TENSION[i] && value < 0.0) {
            if (!inst->d.scratch_i[i]) {
                inst->d.scratch_i[i] = 1;
                fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                        "t = %g: tension[%d] = %g N is negative; a cable cannot push, it acts as 0 N "
                        "(further negative values of this cable are not logged)", inst->d.time, i + 1, value);
            }
        }
    }
}
