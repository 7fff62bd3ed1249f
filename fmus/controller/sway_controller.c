/*
 * sway_controller.c - the controller FMU's glue for the sway-damping law (parameter law = 1): reads the
 * inputs and parameters, keeps the schedule (set point, equilibrium, tilt gradient, gains) in the FMU's local
 * variables (so that it is part of the FMU state), writes the outputs and logs. The law itself is
 * sway_damping.c; cdpr_controller.c dispatches here when law = 1.
 *
 * Semantics: the outputs at a communication point are a function of the inputs and the current schedule;
 * the schedule is computed at initialization (for the reference inputs, its equilibrium searched from the
 * measured tilt) and updated in doStep for the inputs of the step (see sway_needs_update). Before
 * initialization (outputs read in initialization mode) a schedule is computed for the call and not kept.
 */
#include <math.h>

#include "cdpr_params.h"
#include "controller_common.h"
#include "fmu_instance.h"
#include "sway_controller.h"
#include "sway_damping.h"

static const unsigned int MEASURED_VRS[12] = {VR_X,  VR_Y,  VR_Z,  VR_ALPHA,  VR_BETA,  VR_GAMMA,
                                           VR_VX, VR_VY, VR_VZ, VR_DALPHA, VR_DBETA, VR_DGAMMA};
static const unsigned int POS_VRS[4] = {VR_X_DES, VR_Y_DES, VR_Z_DES, VR_GAMMA_DES};
static const unsigned int VEL_VRS[4] = {VR_VX_DES, VR_VY_DES, VR_VZ_DES, VR_DGAMMA_DES};
static const unsigned int ACC_VRS[4] = {VR_AX_DES, VR_AY_DES, VR_AZ_DES, VR_DDGAMMA_DES};
static const unsigned int POINT_VRS[4] = {VR_SCHEDULE_X, VR_SCHEDULE_Y, VR_SCHEDULE_Z, VR_SCHEDULE_GAMMA};
/* the scales (> 0), then the penalty and the decay (>= 0) */
#define N_SCALES 7
static const unsigned int WEIGHT_VRS[9] = {VR_LQR_POSITION_SCALE, VR_LQR_YAW_SCALE,   VR_LQR_TILT_SCALE,
                                           VR_LQR_VELOCITY_SCALE, VR_LQR_YAW_RATE_SCALE, VR_LQR_TILT_RATE_SCALE,
                                           VR_LQR_TENSION_SCALE,  VR_LQR_INTERNAL_PENALTY, VR_LQR_DECAY};

/* scratch_i[SCRATCH_FAILING]: 1 while the schedule could not be updated (logged once per streak) */
#define SCRATCH_FAILING 0

int sway_law_selected(const ModelInstance *inst) { return inst->d.r[VR_LAW] == 1.0; }

static void weights_of(const double *r, SwayWeights *w)
{
    w->position_scale = r[VR_LQR_POSITION_SCALE];
    w->yaw_scale = r[VR_LQR_YAW_SCALE];
    w->tilt_scale = r[VR_LQR_TILT_SCALE];
    w->velocity_scale = r[VR_LQR_VELOCITY_SCALE];
    w->yaw_rate_scale = r[VR_LQR_YAW_RATE_SCALE];
    w->tilt_rate_scale = r[VR_LQR_TILT_RATE_SCALE];
    w->tension_scale = r[VR_LQR_TENSION_SCALE];
    w->internal_penalty = r[VR_LQR_INTERNAL_PENALTY];
    w->decay = r[VR_LQR_DECAY];
}

static void store(ModelData *d, const SwaySchedule *sc)
{
    int i, k;
    for (k = 0; k < 4; k++) {
        d->r[POINT_VRS[k]] = sc->point[k];
        d->r[VRA_SCHEDULE_TENSION[k]] = sc->tension[k];
        for (i = 0; i < 2; i++) d->r[VRA_TILT_GRADIENT[i][k]] = sc->gradient[i][k];
        for (i = 0; i < SWAY_NX; i++) d->r[VRA_GAIN[k][i]] = sc->gain[k][i];
    }
    d->r[VR_SCHEDULE_ALPHA] = sc->tilt[0];
    d->r[VR_SCHEDULE_BETA] = sc->tilt[1];
    d->r[VR_SCHEDULE_COUNT] += 1.0;
}

static void load(const ModelData *d, SwaySchedule *sc)
{
    int i, k;
    for (k = 0; k < 4; k++) {
        sc->point[k] = d->r[POINT_VRS[k]];
        sc->tension[k] = d->r[VRA_SCHEDULE_TENSION[k]];
        for (i = 0; i < 2; i++) sc->gradient[i][k] = d->r[VRA_TILT_GRADIENT[i][k]];
        for (i = 0; i < SWAY_NX; i++) sc->gain[k][i] = d->r[VRA_GAIN[k][i]];
    }
    sc->tilt[0] = d->r[VR_SCHEDULE_ALPHA];
    sc->tilt[1] = d->r[VR_SCHEDULE_BETA];
}

static void inputs_of(const double *r, double s[12], double pos[4], double vel[4], double acc[4])
{
    int k;
    for (k = 0; k < 12; k++) s[k] = r[MEASURED_VRS[k]];
    for (k = 0; k < 4; k++) {
        pos[k] = r[POS_VRS[k]];
        vel[k] = r[VEL_VRS[k]];
        acc[k] = r[ACC_VRS[k]];
    }
}

static const char *failure_text(int code)
{
    switch (code) {
    case SWAY_NO_EQUILIBRIUM: return "no static equilibrium found near the tilt guess";
    case SWAY_MODEL_UNDEFINED: return "the model is undefined there (zero-length cable or Euler-angle singularity)";
    case SWAY_OTHER_BRANCH: return "the model's nearest equilibrium is on another branch (tilt off the extrapolation by more than 0.02 rad)";
    default: return "the LQR has no stabilizing solution (the linearization is not stabilizable)";
    }
}

int sway_law_initialize(ModelInstance *inst)
{
    CdprParams p;
    SwayWeights w;
    SwaySchedule sc;
    double *r = inst->d.r, s[12], pos[4], vel[4], acc[4];
    int k, code;
    if (r[VR_LAW] != 0.0 && r[VR_LAW] != 1.0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'law' = %g: 0 (paper) or 1 (sway-damping)", r[VR_LAW]);
        return -1;
    }
    if (!sway_law_selected(inst)) return 0;
    for (k = 0; k < 9; k++) {
        double v = r[WEIGHT_VRS[k]];
        if (!(k >= N_SCALES ? v >= 0.0 : v > 0.0) || !isfinite(v)) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter '%s' = %g must be finite and %s",
                    REAL_VARS[WEIGHT_VRS[k]].name, v, k >= N_SCALES ? ">= 0" : "> 0");
            return -1;
        }
    }
    if (!(r[VR_SCHEDULE_DISTANCE] > 0.0) || !(r[VR_SCHEDULE_ANGLE] > 0.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameters 'schedule_distance' = %g and 'schedule_angle' = %g must be > 0", r[VR_SCHEDULE_DISTANCE],
                r[VR_SCHEDULE_ANGLE]);
        return -1;
    }
    cdpr_params_cached(&inst->d, &p);
    weights_of(r, &w);
    inputs_of(r, s, pos, vel, acc);
    r[VR_SCHEDULE_COUNT] = 0.0;
    inst->d.scratch_i[SCRATCH_FAILING] = 0;
    code = sway_schedule(&p, pos, s + 3, &w, &sc);
    if (code != SWAY_OK) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "sway-damping law: no gains at the reference (%g, %g, %g, %g): %s",
                pos[0], pos[1], pos[2], pos[3], failure_text(code));
        return -1;
    }
    store(&inst->d, &sc);
    fmu_log(inst, MODEL_OK, "logEvents", "sway-damping law: gains at (%g, %g, %g, %g), equilibrium tilt (%g, %g) rad",
            pos[0], pos[1], pos[2], pos[3], sc.tilt[0], sc.tilt[1]);
    return 0;
}

int sway_law_update(ModelInstance *inst)
{
    CdprParams p;
    SwaySchedule sc;
    double *r = inst->d.r, s[12], pos[4], vel[4], acc[4], tau[4], cond, lo = r[VR_TENSION_MIN],
           hi = r[VR_TENSION_MAX];
    int singular, clipped, was_singular = inst->d.b[VR_SINGULAR], was_saturated = inst->d.b[VR_SATURATED];
    cdpr_params_cached(&inst->d, &p);
    inputs_of(r, s, pos, vel, acc);
    if (r[VR_SCHEDULE_COUNT] > 0.0) {
        load(&inst->d, &sc);
    } else { /* outputs read before initialization: a schedule for this call only */
        SwayWeights w;
        int code;
        weights_of(r, &w);
        code = sway_schedule(&p, pos, s + 3, &w, &sc);
        if (code != SWAY_OK) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "sway-damping law: no gains at the reference (%g, %g, %g, %g): %s",
                    pos[0], pos[1], pos[2], pos[3], failure_text(code));
            return -1;
        }
    }
    sway_tensions(&p, &sc, s, pos, vel, acc, tau, &cond, &singular);
    clipped = controller_clip_tensions(inst, tau, 4, lo, hi);
    r[VR_CONDITION_NUMBER] = cond;
    inst->d.b[VR_SINGULAR] = singular;
    inst->d.b[VR_SATURATED] = singular || clipped;
    if (singular && !was_singular)
        fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                "t = %g: the dynamics are undefined at the reference state: equilibrium tensions used as feedforward",
                inst->d.time);
    else if (!singular && was_singular)
        fmu_log(inst, MODEL_OK, "logEvents", "t = %g: feedforward from the reference state again", inst->d.time);
    controller_log_saturation(inst, was_saturated, lo, hi);
    return 0;
}

void sway_law_step(ModelInstance *inst)
{
    CdprParams p;
    SwayWeights w;
    SwaySchedule sc, next;
    double *r = inst->d.r, s[12], pos[4], vel[4], acc[4], guess[2];
    int code;
    if (!(r[VR_SCHEDULE_COUNT] > 0.0)) return;
    inputs_of(r, s, pos, vel, acc);
    load(&inst->d, &sc);
    if (!sway_needs_update(&sc, pos, vel, r[VR_SCHEDULE_DISTANCE], r[VR_SCHEDULE_ANGLE])) return;
    cdpr_params_cached(&inst->d, &p);
    weights_of(r, &w);
    sway_tilt_guess(&sc, pos, guess);
    code = sway_schedule(&p, pos, guess, &w, &next);
    /* a root far from the extrapolated tilt is another equilibrium branch (the model's branch folds or ends):
     * keep the gains of the branch the platform is on rather than jump */
    if (code == SWAY_OK && (fabs(next.tilt[0] - guess[0]) > SWAY_MAX_TILT_JUMP || fabs(next.tilt[1] - guess[1]) > SWAY_MAX_TILT_JUMP))
        code = SWAY_OTHER_BRANCH;
    if (code == SWAY_OK) {
        store(&inst->d, &next);
        inst->d.outputs_stale = 1;
        if (inst->d.scratch_i[SCRATCH_FAILING])
            fmu_log(inst, MODEL_OK, "logEvents", "t = %g: sway-damping gains updated again", inst->d.time);
        inst->d.scratch_i[SCRATCH_FAILING] = 0;
    } else if (!inst->d.scratch_i[SCRATCH_FAILING]) {
        fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                "t = %g: sway-damping gains not updated at the reference (%g, %g, %g, %g), the previous ones are kept: %s",
                inst->d.time, pos[0], pos[1], pos[2], pos[3], failure_text(code));
        inst->d.scratch_i[SCRATCH_FAILING] = 1;
    }
}
