/*
 * cdpr_plant_elastic.c - the CDPR platform on elastic cables (docs/elastic_cables.md): 12 continuous states
 * [X, Xd] as the rigid plant (massless cables add none), the rigid model's dynamics M Xdd + N = J^T tau
 * (cdpr_model.h) with tau the tensions of straight, massless, unilateral Kelvin-Voigt cables
 *     tau_i = max(0, (EA_i (L_i - l0_i) + D_i (dL_i/dt - dl0_i/dt)) / l0_i),  0 when L_i <= l0_i (slack),
 * L_i the chord, l0_i the rest length (input, from a winch). Co-Simulation integrates with fixed-step RK4
 * substeps no longer than integrator_step, the tensions re-evaluated at every stage.
 *
 * The rest length's time course: rest_length[i] is the rest length at the instant it is set, rest_length_rate[i]
 * its rate from the instant it is set; in between l0_i(t) = base_i + rate_i (t - t_i) (private_r: base, rate,
 * t_i per cable; setting the rate alone first moves the base to the current extrapolated value, so l0 stays
 * continuous). An importer that sets both at every communication point t_k gets l0 + l0dot (t - t_k) inside
 * the step: exact for a winch at constant speed, and the tensions' outputs agree with the next step's start.
 */
#include <math.h>
#include <string.h>

#include "cdpr_model.h"
#include "cdpr_params.h"
#include "fmu_instance.h"

#define NX 12
#define NC CDPR_NCABLES
/* private_r layout: base rest length, rate, the time they refer to */
#define BASE(d, i) ((d)->private_r[(i)])
#define RATE(d, i) ((d)->private_r[NC + (i)])
#define SINCE(d, i) ((d)->private_r[2 * NC + (i)])

typedef char private_reals_fit[N_PRIVATE_REAL_ALLOC >= 3 * NC ? 1 : -1];

typedef struct {
    double EA[NC], D[NC];
} Cables;

static void load_state(const ModelData *d, double s[NX]) {
    int k;
    for (k = 0; k < NX; k++) s[k] = d->r[STATE_VRS[k]];
}

static void load_cables(const ModelData *d, Cables *c) {
    int i;
    for (i = 0; i < NC; i++) {
        c->EA[i] = d->r[VRA_STIFFNESS[i]];
        c->D[i] = d->r[VRA_DAMPING[i]];
    }
}

/* The rest lengths and their rates at the time d->time + offset (see the file comment). */
static void rest_lengths_at(const ModelData *d, double offset, double l0[NC], double l0d[NC]) {
    int i;
    for (i = 0; i < NC; i++) {
        l0[i] = BASE(d, i) + RATE(d, i) * ((d->time - SINCE(d, i)) + offset);
        l0d[i] = RATE(d, i);
    }
}

/* The elastic tensions [N] from the chord lengths L and rates Ld and the rest lengths l0 (> 0) and rates l0d. */
static void elastic_tensions(const Cables *c, const double L[NC], const double Ld[NC], const double l0[NC],
                             const double l0d[NC], double tau[NC]) {
    int i;
    for (i = 0; i < NC; i++) {
        double T = (c->EA[i] * (L[i] - l0[i]) + c->D[i] * (Ld[i] - l0d[i])) / l0[i];
        tau[i] = (L[i] > l0[i] && T > 0.0) ? T : 0.0;
    }
}

/* 1 when every rest length is > 0 (and finite). */
static int rest_lengths_valid(const double l0[NC]) {
    int i;
    for (i = 0; i < NC; i++)
        if (!(l0[i] > 0.0 && isfinite(l0[i]))) return 0;
    return 1;
}

/* ds/dt of the state s under the rest lengths l0, l0d; tau receives the tensions. -1: a degenerate cable or the
 * Euler-angle singularity (as cdpr_state_rate). */
static int elastic_rate(const CdprParams *p, const Cables *c, const double s[NX], const double l0[NC],
                        const double l0d[NC], double ds[NX], double tau[NC]) {
    double L[NC], Ld[NC];
    if (cdpr_cable_length_rates(p, s, s + 6, L, Ld) != 0) return -1;
    elastic_tensions(c, L, Ld, l0, l0d, tau);
    return cdpr_state_rate(p, s, tau, ds);
}

/* One RK4 step of length dt from the state s at the time d->time + t0: the stages at t0, t0 + dt/2, t0 + dt/2,
 * t0 + dt see the rest lengths of those times. Returns 0, -1 (dynamics undefined or a non-finite result) or -2 (a rest length
 * <= 0 at a stage). */
static int rk4_step(const ModelData *d, const CdprParams *p, const Cables *c, const double s[NX], double t0,
                    double dt, double out[NX]) {
    double k1[NX], k2[NX], k3[NX], k4[NX], tmp[NX], l0[NC], l0d[NC], tau[NC];
    int k, bad;
    rest_lengths_at(d, t0, l0, l0d);
    if (!rest_lengths_valid(l0)) return -2;
    bad = elastic_rate(p, c, s, l0, l0d, k1, tau);
    for (k = 0; k < NX; k++) tmp[k] = s[k] + 0.5 * dt * k1[k];
    rest_lengths_at(d, t0 + 0.5 * dt, l0, l0d);
    if (!rest_lengths_valid(l0)) return -2;
    bad |= elastic_rate(p, c, tmp, l0, l0d, k2, tau);
    for (k = 0; k < NX; k++) tmp[k] = s[k] + 0.5 * dt * k2[k];
    bad |= elastic_rate(p, c, tmp, l0, l0d, k3, tau);
    for (k = 0; k < NX; k++) tmp[k] = s[k] + dt * k3[k];
    rest_lengths_at(d, t0 + dt, l0, l0d);
    if (!rest_lengths_valid(l0)) return -2;
    bad |= elastic_rate(p, c, tmp, l0, l0d, k4, tau);
    for (k = 0; k < NX; k++) out[k] = s[k] + dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);
    for (k = 0; k < NX; k++) bad |= !isfinite(out[k]);
    return bad ? -1 : 0;
}

/* An upper bound of the largest |eigenvalue| of the cables' linearized dynamics at the pose X: omega^2 <= trace(M^-1 K)
 * = sum_i EA_i / l0_i (1 / m + (R^T m_i) . I_body^-1 (R^T m_i)), m_i = (R b_i) x u_i (the geometric stiffness T / L
 * is neglected), and an overdamped mode's fast root <= 2 zeta omega = omega^2 D / EA. 0 when a cable is degenerate. */
static double stiffest_rate(const CdprParams *p, const ModelData *d, const double X[6]) {
    double JT[CDPR_NDOF][NC], L[NC], R[3][3], trace = 0.0, ratio = 0.0, w;
    int i, j, k;
    if (cdpr_wrench_matrix(p, X, JT, L) != 0) return 0.0;
    cdpr_rotation(X + 3, R);
    for (i = 0; i < NC; i++) {
        double mb[3], q = 0.0, EA = d->r[VRA_STIFFNESS[i]];
        for (j = 0; j < 3; j++) mb[j] = R[0][j] * JT[3][i] + R[1][j] * JT[4][i] + R[2][j] * JT[5][i];
        for (j = 0; j < 3; j++)
            for (k = 0; k < 3; k++) q += mb[j] * p->inertia_inv[j][k] * mb[k];
        trace += EA / d->r[VRA_REST_LENGTH[i]] * (1.0 / p->mass + q);
        if (d->r[VRA_DAMPING[i]] / EA > ratio) ratio = d->r[VRA_DAMPING[i]] / EA;
    }
    w = sqrt(trace);
    return w * (w * ratio > 1.0 ? w * ratio : 1.0);
}

ModelStatus model_initialize(ModelInstance *inst) {
    CdprParams p;
    ModelData *d = &inst->d;
    static const unsigned int pose0[6] = {VR_X0, VR_Y0, VR_Z0, VR_ALPHA0, VR_BETA0, VR_GAMMA0};
    int i, k;
    if (cdpr_params_check(inst, &p) != MODEL_OK) return MODEL_ERROR;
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
    for (i = 0; i < NC; i++) {
        double EA = d->r[VRA_STIFFNESS[i]], D = d->r[VRA_DAMPING[i]], l0 = d->r[VRA_REST_LENGTH[i]];
        if (!(EA > 0.0 && isfinite(EA))) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'stiffness[%d]' = %g N must be > 0 and finite",
                    i + 1, EA);
            return MODEL_ERROR;
        }
        if (!(D >= 0.0 && isfinite(D))) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'damping[%d]' = %g N s must be >= 0 and finite",
                    i + 1, D);
            return MODEL_ERROR;
        }
        if (!(l0 > 0.0 && isfinite(l0))) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "input 'rest_length[%d]' = %g m must be > 0", i + 1, l0);
            return MODEL_ERROR;
        }
        BASE(d, i) = l0;
        RATE(d, i) = d->r[VRA_REST_LENGTH_RATE[i]];
        SINCE(d, i) = d->time;
    }
    for (k = 0; k < 6; k++) {
        d->r[STATE_VRS[k]] = d->r[pose0[k]];
        d->r[STATE_VRS[6 + k]] = 0.0;
    }
    {   /* beyond |lambda dt| of about 2.78 RK4 is unstable (docs/elastic_cables.md, "Step size") */
        double X[6], lambda;
        for (k = 0; k < 6; k++) X[k] = d->r[pose0[k]];
        lambda = stiffest_rate(&p, d, X);
        if (lambda * d->r[VR_INTEGRATOR_STEP] > 2.5)
            fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                    "the cables' fastest mode at the start pose is up to %g rad/s: integrator_step = %g s gives "
                    "|lambda dt| up to %g > 2.5, RK4 may be unstable; reduce integrator_step (below %g s)", lambda,
                    d->r[VR_INTEGRATOR_STEP], lambda * d->r[VR_INTEGRATOR_STEP], 2.5 / lambda);
    }
    d->outputs_stale = 1;
    return MODEL_OK;
}

/* The outputs: the chord lengths and the tensions of the current state and rest lengths (a cable whose rest
 * length is not > 0 reports 0 N, with a warning: the next step is discarded). */
ModelStatus model_update(ModelInstance *inst) {
    CdprParams p;
    Cables c;
    double s[NX], L[NC], Ld[NC], l0[NC], l0d[NC], tau[NC];
    int i, invalid[NC];
    ModelStatus status = MODEL_OK;
    cdpr_params_cached(&inst->d, &p);
    load_cables(&inst->d, &c);
    load_state(&inst->d, s);
    (void)cdpr_cable_length_rates(&p, s, s + 6, L, Ld); /* a degenerate cable's length is still its length */
    rest_lengths_at(&inst->d, 0.0, l0, l0d);
    for (i = 0; i < NC; i++) {
        invalid[i] = !(l0[i] > 0.0 && isfinite(l0[i]));
        if (invalid[i]) {
            status = MODEL_WARNING;
            fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                    "t = %g: the rest length of cable %d is %g m (not > 0): its tension is reported as 0 N and the "
                    "next step will be discarded", inst->d.time, i + 1, l0[i]);
            l0[i] = 1.0; /* any positive value: the tension is replaced by 0 below */
        }
    }
    elastic_tensions(&c, L, Ld, l0, l0d, tau);
    for (i = 0; i < NC; i++) {
        inst->d.r[VRA_CABLE_LENGTH[i]] = L[i];
        inst->d.r[VRA_CABLE_LENGTH_RATE[i]] = Ld[i];
        inst->d.r[VRA_TENSION[i]] = invalid[i] ? 0.0 : tau[i];
    }
    return status;
}

ModelStatus model_derivatives(ModelInstance *inst) {
    CdprParams p;
    Cables c;
    double s[NX], ds[NX], l0[NC], l0d[NC], tau[NC];
    int k;
    cdpr_params_cached(&inst->d, &p);
    load_cables(&inst->d, &c);
    load_state(&inst->d, s);
    rest_lengths_at(&inst->d, 0.0, l0, l0d);
    if (!rest_lengths_valid(l0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: derivatives undefined: a rest length is not > 0",
                inst->d.time);
        return MODEL_ERROR;
    }
    if (elastic_rate(&p, &c, s, l0, l0d, ds, tau) != 0) {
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
    Cables c;
    double s[NX], next[NX];
    double dt, t0 = inst->d.time; /* for the log lines */
    long n, step;
    int k, status;
    n = fmu_substeps(inst, h, inst->d.r[VR_INTEGRATOR_STEP]);
    if (n == 0) return MODEL_DISCARD;
    dt = h / (double)n;
    cdpr_params_cached(&inst->d, &p);
    load_cables(&inst->d, &c);
    load_state(&inst->d, s);
    for (step = 0; step < n; step++) {
        status = rk4_step(&inst->d, &p, &c, s, (double)step * dt, dt, next);
        if (status == -2) {
            fmu_log(inst, MODEL_DISCARD, "logStatusWarning",
                    "fmi2DoStep: the step from t = %.17g cannot be taken: a rest length is not > 0 within it "
                    "(rest_length and rest_length_rate must keep every cable's rest length positive); the state is "
                    "unchanged", t0);
            return MODEL_DISCARD;
        }
        if (status != 0) {
            fmu_log(inst, MODEL_DISCARD, "logStatusWarning",
                    "fmi2DoStep: the step from t = %.17g cannot be taken (Euler-angle singularity, zero-length "
                    "cable or non-finite state); the state is unchanged", t0);
            return MODEL_DISCARD;
        }
        memcpy(s, next, sizeof s);
    }
    for (k = 0; k < NX; k++) inst->d.r[STATE_VRS[k]] = s[k];
    return MODEL_OK;
}

/* Keep each cable's rest length continuous in time (see the file comment); log a rest length <= 0. */
void model_input_set(ModelInstance *inst, unsigned int vr, double value) {
    ModelData *d = &inst->d;
    int i;
    for (i = 0; i < NC; i++) {
        if (vr == VRA_REST_LENGTH[i]) {
            BASE(d, i) = value;
            SINCE(d, i) = d->time;
            if (!(value > 0.0))
                fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                        "t = %g: rest_length[%d] = %g m is not > 0; a step with it is discarded", d->time, i + 1, value);
            return;
        }
        if (vr == VRA_REST_LENGTH_RATE[i]) {
            BASE(d, i) += RATE(d, i) * (d->time - SINCE(d, i));
            RATE(d, i) = value;
            SINCE(d, i) = d->time;
            return;
        }
    }
}
