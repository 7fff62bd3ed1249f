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
#include <limits.h>
#include <math.h>

#include "cdpr_params.h"
#include "controller_common.h"
#include "fmu_instance.h"
#include "sway_controller.h"
#include "sway_damping.h"
#include "sway_identify.h"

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

/* scratch_i[SCRATCH_FAILING]: 1 while the schedule could not be updated (logged once per streak);
 * scratch_i[SCRATCH_STEPS]: the communication points whose command the identification has seen */
#define SCRATCH_FAILING 0
#define SCRATCH_STEPS 1
#define SCRATCH_STEP_WARNED 2 /* 1 once a doStep of a length other than design_step has been logged */

/* the identified correction theta, in the order of sway_identify.h */
static const unsigned int THETA_VRS[SWAY_ID_NTHETA] = {
    VR_IDENTIFIED_ANCHOR_OFFSET_1_X, VR_IDENTIFIED_ANCHOR_OFFSET_1_Y, VR_IDENTIFIED_ANCHOR_OFFSET_1_Z,
    VR_IDENTIFIED_ANCHOR_OFFSET_2_X, VR_IDENTIFIED_ANCHOR_OFFSET_2_Y, VR_IDENTIFIED_ANCHOR_OFFSET_2_Z,
    VR_IDENTIFIED_ANCHOR_OFFSET_3_X, VR_IDENTIFIED_ANCHOR_OFFSET_3_Y, VR_IDENTIFIED_ANCHOR_OFFSET_3_Z,
    VR_IDENTIFIED_ANCHOR_OFFSET_4_X, VR_IDENTIFIED_ANCHOR_OFFSET_4_Y, VR_IDENTIFIED_ANCHOR_OFFSET_4_Z,
    VR_IDENTIFIED_MASS_CHANGE,        VR_IDENTIFIED_COM_SHIFT_X,        VR_IDENTIFIED_COM_SHIFT_Y,
    VR_IDENTIFIED_COM_SHIFT_Z,        VR_IDENTIFIED_INERTIA_CHANGE_XX,  VR_IDENTIFIED_INERTIA_CHANGE_YY,
    VR_IDENTIFIED_INERTIA_CHANGE_ZZ,  VR_IDENTIFIED_INERTIA_CHANGE_XY,  VR_IDENTIFIED_INERTIA_CHANGE_XZ,
    VR_IDENTIFIED_INERTIA_CHANGE_YZ};

int sway_law_selected(const ModelInstance *inst) { return inst->d.r[VR_LAW] == 1.0; }

/* the samples fit the instance's private state (variables.toml's private_reals; C99: a negative array size is a
 * compile error) */
typedef char sway_id_samples_fit_the_private_state[N_PRIVATE_REAL_ALLOC >= SWAY_ID_PRIVATE ? 1 : -1];

static int identifying(const ModelInstance *inst)
{
    (void)sizeof(sway_id_samples_fit_the_private_state);
    return inst->d.r[VR_IDENTIFY_COUNT] > 0.0;
}

/* The controller's model: the parameters, corrected by the identified theta once a fit has been used. */
static void model_of(ModelInstance *inst, CdprParams *p)
{
    CdprParams base;
    double theta[SWAY_ID_NTHETA];
    int j;
    cdpr_params_cached(&inst->d, &base);
    if (!(inst->d.r[VR_IDENTIFY_ACCEPTED] > 0.0)) {
        *p = base;
        return;
    }
    for (j = 0; j < SWAY_ID_NTHETA; j++) theta[j] = inst->d.r[THETA_VRS[j]];
    if (sway_id_corrected(&base, theta, p) != 0) *p = base; /* cannot happen: admissible when used */
}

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
    w->design_step = r[VR_DESIGN] == 1.0 ? r[VR_DESIGN_STEP] : 0.0;
    w->delayed = r[VR_DESIGN] == 1.0 && r[VR_DESIGN_COUPLING] == 1.0;
}

/* 1 for the sampled design of the Jacobi coupling: the outputs at t_k are the command computed in the doStep
 * from t_k-1 (from the inputs of that step and the command held over it), kept in the delayed_* locals. */
static int delayed_design(const double *r) { return r[VR_DESIGN] == 1.0 && r[VR_DESIGN_COUPLING] == 1.0; }

static void store(ModelData *d, const SwaySchedule *sc)
{
    int i, k;
    for (k = 0; k < 4; k++) {
        d->r[POINT_VRS[k]] = sc->point[k];
        d->r[VRA_SCHEDULE_TENSION[k]] = sc->tension[k];
        for (i = 0; i < 2; i++) d->r[VRA_TILT_GRADIENT[i][k]] = sc->gradient[i][k];
        for (i = 0; i < SWAY_NX; i++) d->r[VRA_GAIN[k][i]] = sc->gain[k][i];
        for (i = 0; i < SWAY_NU; i++) d->r[VRA_HELD_GAIN[k][i]] = sc->held_gain[k][i];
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
        for (i = 0; i < SWAY_NU; i++) sc->held_gain[k][i] = d->r[VRA_HELD_GAIN[k][i]];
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

/* The identification's previous step (measured state, command) in the private state: the command the
 * outputs give at this communication point for the current inputs and gains. */
static void remember_command(ModelInstance *inst, const CdprParams *p, const SwaySchedule *sc, const double s[12],
                             const double pos[4], const double vel[4], const double acc[4])
{
    double *prev = inst->d.private_r + SWAY_ID_MAX_SAMPLES * SWAY_ID_ROW, tau[4], cond;
    int singular, k;
    sway_tensions(p, sc, s, pos, vel, acc, tau, &cond, &singular);
    (void)controller_clip(tau, 4, inst->d.r[VR_TENSION_MIN], inst->d.r[VR_TENSION_MAX]); /* as the outputs are */
    for (k = 0; k < 12; k++) prev[k] = s[k];
    for (k = 0; k < 4; k++) prev[12 + k] = tau[k];
    if (inst->d.scratch_i[SCRATCH_STEPS] < INT_MAX) /* no overflow on a run of 2^31 steps */
        inst->d.scratch_i[SCRATCH_STEPS] += 1;
}

/* The sample of the step of length h that ended at t with the measured state s, when one is due (and the step
 * started at or after identify_sample_from). */
static void record_sample(ModelInstance *inst, const double s[12], double h, double t)
{
    double *r = inst->d.r, *prev = inst->d.private_r + SWAY_ID_MAX_SAMPLES * SWAY_ID_ROW, *row;
    int n = (int)r[VR_IDENTIFY_SAMPLES], every = (int)r[VR_IDENTIFY_EVERY], k;
    if (inst->d.scratch_i[SCRATCH_STEPS] < 1 || (inst->d.scratch_i[SCRATCH_STEPS] - 1) % every != 0 ||
        n >= SWAY_ID_MAX_SAMPLES)
        return;
    if (r[VR_IDENTIFY_SAMPLE_FROM] > 0.0 && t - h < r[VR_IDENTIFY_SAMPLE_FROM] - 1e-9) return;
    row = inst->d.private_r + (long)n * SWAY_ID_ROW;
    for (k = 0; k < 12; k++) row[k] = prev[k];
    for (k = 0; k < 6; k++) row[12 + k] = s[6 + k];
    for (k = 0; k < 4; k++) row[18 + k] = prev[12 + k];
    row[22] = h;
    r[VR_IDENTIFY_SAMPLES] = n + 1;
}

/* A fit due at t: fit, and use the corrected model and its gains at pos when the fit is admissible and the law
 * has gains there (guess: the current schedule's tilt); otherwise keep both. */
static void refit(ModelInstance *inst, double t, const double pos[4], SwaySchedule *sc)
{
    CdprParams base, corrected;
    SwayWeights w;
    SwaySchedule next;
    double *r = inst->d.r, theta[SWAY_ID_NTHETA], before, after, variance;
    int j, n = (int)r[VR_IDENTIFY_SAMPLES], ok;
    cdpr_params_cached(&inst->d, &base);
    for (j = 0; j < SWAY_ID_NTHETA; j++) theta[j] = r[THETA_VRS[j]];
    r[VR_IDENTIFY_FITS] += 1.0;
    ok = sway_id_identify(&base, theta, inst->d.private_r, n, &before, &after, &variance) &&
         sway_id_corrected(&base, theta, &corrected) == 0;
    if (ok) {
        weights_of(r, &w);
        ok = sway_schedule(&corrected, pos, sc->tilt, &w, &next) == SWAY_OK;
    }
    if (!ok) {
        fmu_log(inst, MODEL_OK, "logEvents",
                "t = %g: sway-damping law: the fit of the model to %d samples is not used (misfit %g -> %g with a "
                "noise variance of %g: not significant, or outside the bounds, or no gains on the corrected model); "
                "model and gains kept", t, n, before, after, variance);
        return;
    }
    for (j = 0; j < SWAY_ID_NTHETA; j++) r[THETA_VRS[j]] = theta[j];
    r[VR_IDENTIFY_ACCEPTED] += 1.0;
    store(&inst->d, &next);
    *sc = next;
    inst->d.outputs_stale = 1;
    fmu_log(inst, MODEL_OK, "logEvents",
            "t = %g: sway-damping law: model fitted to %d samples (misfit %g -> %g), gains redesigned on it", t, n,
            before, after);
}

/* The delayed design's next output: the command for the inputs (s, reference) and the held command (NULL: none
 * held yet), clipped, kept in the delayed_* locals with its condition number and flags. */
static void delayed_command(ModelInstance *inst, const CdprParams *p, const SwaySchedule *sc, const double s[12],
                            const double pos[4], const double vel[4], const double acc[4], const double *held)
{
    double *r = inst->d.r, tau[4], cond;
    int singular, clipped, k;
    sway_tensions_held(p, sc, s, pos, vel, acc, held, tau, &cond, &singular);
    clipped = controller_clip(tau, 4, r[VR_TENSION_MIN], r[VR_TENSION_MAX]);
    for (k = 0; k < 4; k++) r[VRA_DELAYED_TENSION[k]] = tau[k];
    r[VR_DELAYED_CONDITION_NUMBER] = cond;
    r[VR_DELAYED_FLAGS] = (double)((singular ? 1 : 0) + (clipped ? 2 : 0));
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
    if ((r[VR_DESIGN] != 0.0 && r[VR_DESIGN] != 1.0) || (r[VR_DESIGN_COUPLING] != 0.0 && r[VR_DESIGN_COUPLING] != 1.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameters 'design' = %g (0 continuous, 1 sampled) and 'design_coupling' = %g (0 Gauss-Seidel, 1 "
                "Jacobi) must be 0 or 1", r[VR_DESIGN], r[VR_DESIGN_COUPLING]);
        return -1;
    }
    if (r[VR_DESIGN] == 1.0 && !(r[VR_DESIGN_STEP] > 0.0 && r[VR_DESIGN_STEP] <= 10.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameter 'design_step' = %g s: the sampled design (design = 1) needs the exchange step it is designed "
                "for, in (0, 10] s (the FMU learns its communication step only at the first doStep, after the outputs "
                "at the start time are due)", r[VR_DESIGN_STEP]);
        return -1;
    }
    if (delayed_design(r) && r[VR_IDENTIFY_COUNT] != 0.0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameters 'identify_count' = %g and 'design_coupling' = 1: the identification takes the command "
                "computed for a state to act over the step from it, which the Jacobi design's delay breaks",
                r[VR_IDENTIFY_COUNT]);
        return -1;
    }
    if (!fmu_whole_number(r[VR_IDENTIFY_COUNT], 0.0, 100.0) || !fmu_whole_number(r[VR_IDENTIFY_EVERY], 1.0, 1e9) ||
        !(r[VR_IDENTIFY_START] > 0.0 && isfinite(r[VR_IDENTIFY_START])) ||
        !(r[VR_IDENTIFY_INTERVAL] > 0.0 && isfinite(r[VR_IDENTIFY_INTERVAL]))) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameters 'identify_count' = %g (an integer 0..100), 'identify_every' = %g (an integer >= 1), "
                "'identify_start' = %g and 'identify_interval' = %g (> 0 s)", r[VR_IDENTIFY_COUNT],
                r[VR_IDENTIFY_EVERY], r[VR_IDENTIFY_START], r[VR_IDENTIFY_INTERVAL]);
        return -1;
    }
    if (!(r[VR_IDENTIFY_SAMPLE_FROM] >= 0.0 && isfinite(r[VR_IDENTIFY_SAMPLE_FROM]))) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'identify_sample_from' = %g s must be >= 0 and finite",
                r[VR_IDENTIFY_SAMPLE_FROM]);
        return -1;
    }
    cdpr_params_cached(&inst->d, &p);
    weights_of(r, &w);
    inputs_of(r, s, pos, vel, acc);
    r[VR_SCHEDULE_COUNT] = 0.0;
    inst->d.scratch_i[SCRATCH_FAILING] = 0;
    inst->d.scratch_i[SCRATCH_STEPS] = 0;
    inst->d.scratch_i[SCRATCH_STEP_WARNED] = 0;
    r[VR_HELD_VALID] = 0.0;
    r[VR_DELAYED_FLAGS] = -1.0;
    for (k = 0; k < SWAY_ID_NTHETA; k++) r[THETA_VRS[k]] = 0.0;
    r[VR_IDENTIFY_FITS] = r[VR_IDENTIFY_ACCEPTED] = r[VR_IDENTIFY_SAMPLES] = 0.0;
    code = sway_schedule(&p, pos, s + 3, &w, &sc);
    if (code != SWAY_OK) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "sway-damping law: no gains at the reference (%g, %g, %g, %g): %s",
                pos[0], pos[1], pos[2], pos[3], failure_text(code));
        return -1;
    }
    store(&inst->d, &sc);
    if (identifying(inst)) remember_command(inst, &p, &sc, s, pos, vel, acc);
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
    int k, singular, clipped, was_singular = inst->d.b[VR_SINGULAR], was_saturated = inst->d.b[VR_SATURATED];
    model_of(inst, &p);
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
    if (delayed_design(r) && r[VR_SCHEDULE_COUNT] > 0.0) {
        if (r[VR_DELAYED_FLAGS] < 0.0) delayed_command(inst, &p, &sc, s, pos, vel, acc, NULL);
        for (k = 0; k < 4; k++) tau[k] = r[VRA_DELAYED_TENSION[k]];
        cond = r[VR_DELAYED_CONDITION_NUMBER];
        singular = ((int)r[VR_DELAYED_FLAGS]) & 1;
        clipped = controller_clip_tensions(inst, tau, 4, lo, hi) || (((int)r[VR_DELAYED_FLAGS]) & 2) != 0;
    } else {
        sway_tensions(&p, &sc, s, pos, vel, acc, tau, &cond, &singular);
        clipped = controller_clip_tensions(inst, tau, 4, lo, hi);
    }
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

void sway_law_step(ModelInstance *inst, double h)
{
    CdprParams p;
    SwayWeights w;
    SwaySchedule sc, next;
    double *r = inst->d.r, s[12], pos[4], vel[4], acc[4], guess[2], t = inst->d.time + h;
    int code, ident = identifying(inst);
    if (!(r[VR_SCHEDULE_COUNT] > 0.0)) return;
    if (r[VR_DESIGN] == 1.0 && !inst->d.scratch_i[SCRATCH_STEP_WARNED] &&
        fabs(h - r[VR_DESIGN_STEP]) > 1e-9 * r[VR_DESIGN_STEP]) {
        fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                "t = %g: a communication step of %g s, but the sway-damping gains are designed for design_step = %g s "
                "(logged once)", inst->d.time, h, r[VR_DESIGN_STEP]);
        inst->d.scratch_i[SCRATCH_STEP_WARNED] = 1;
    }
    inputs_of(r, s, pos, vel, acc);
    load(&inst->d, &sc);
    if (ident) {
        record_sample(inst, s, h, t);
        if (r[VR_IDENTIFY_FITS] < r[VR_IDENTIFY_COUNT] &&
            t >= r[VR_IDENTIFY_START] + r[VR_IDENTIFY_FITS] * r[VR_IDENTIFY_INTERVAL] - 1e-9)
            refit(inst, t, pos, &sc);
    }
    if (sway_needs_update(&sc, pos, vel, r[VR_SCHEDULE_DISTANCE], r[VR_SCHEDULE_ANGLE])) {
        model_of(inst, &p);
        weights_of(r, &w);
        sway_tilt_guess(&sc, pos, guess);
        code = sway_schedule(&p, pos, guess, &w, &next);
        /* a root far from the extrapolated tilt is another equilibrium branch (the model's branch folds or
         * ends): keep the gains of the branch the platform is on rather than jump */
        if (code == SWAY_OK && (fabs(next.tilt[0] - guess[0]) > SWAY_MAX_TILT_JUMP ||
                                fabs(next.tilt[1] - guess[1]) > SWAY_MAX_TILT_JUMP))
            code = SWAY_OTHER_BRANCH;
        if (code == SWAY_OK) {
            store(&inst->d, &next);
            sc = next;
            inst->d.outputs_stale = 1;
            if (inst->d.scratch_i[SCRATCH_FAILING])
                fmu_log(inst, MODEL_OK, "logEvents", "t = %g: sway-damping gains updated again", inst->d.time);
            inst->d.scratch_i[SCRATCH_FAILING] = 0;
        } else if (!inst->d.scratch_i[SCRATCH_FAILING]) {
            fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                    "t = %g: sway-damping gains not updated at the reference (%g, %g, %g, %g), the previous ones are "
                    "kept: %s", inst->d.time, pos[0], pos[1], pos[2], pos[3], failure_text(code));
            inst->d.scratch_i[SCRATCH_FAILING] = 1;
        }
    }
    if (ident) {
        model_of(inst, &p);
        remember_command(inst, &p, &sc, s, pos, vel, acc);
    }
    if (delayed_design(r)) { /* the output until the next doStep, and the command held over the next step */
        double held[4];
        int k;
        for (k = 0; k < 4; k++) held[k] = r[VRA_HELD_COMMAND[k]];
        model_of(inst, &p);
        delayed_command(inst, &p, &sc, s, pos, vel, acc, r[VR_HELD_VALID] > 0.0 ? held : NULL);
        for (k = 0; k < 4; k++) r[VRA_HELD_COMMAND[k]] = r[VRA_DELAYED_TENSION[k]];
        r[VR_HELD_VALID] = 1.0;
        inst->d.outputs_stale = 1;
    }
}
