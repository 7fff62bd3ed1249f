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
 *
 * Catenary cables (linear_density[i] > 0, docs/elastic_cables.md "Catenary cables"): cable i is the quasi-static
 * elastic catenary (cdpr_catenary.h) from its attachment point (the lower end A) to its anchor (B) with the rest
 * length l0_i, EA_i and the weight linear_density[i] g per rest length; it pulls the platform with its end force
 * (H along the chord's horizontal projection, V_lower up), not along the chord, plus the damping force
 * D_i (dL_i/dt - dl0_i/dt) / l0_i along the chord while the chord is longer than l0_i (as the straight law; cut
 * so that the total never pushes along the chord). The
 * platform wrench is the sum of the forces and their moments R b_i x f_i (cdpr_forward_dynamics_wrench). Each
 * cable's Newton starts from its last accepted solution (H, V_lower), kept in private_r (part of the FMU state),
 * updated by Co-Simulation steps only. With every linear_density 0 the straight-cable code runs unchanged.
 *
 * The power bonds (docs/winch.md "Power bonds"): bond_work[i] [J] integrates tension_i (the force magnitude at
 * the platform, as the output reports it) times the rest_length_rate[i] received, over every RK4 substep with
 * the RK4 weights (1, 2, 2, 1) / 6 on the four stages' own tensions: RK4 on the added state W_i' = tau_i l0dot_i,
 * the quadrature of the integrator itself. Positive: energy the plant's cable hands to its winch (paying out
 * under tension). It feeds nothing back: the platform's states are computed exactly as without it. It is a
 * Co-Simulation output (a Model Exchange importer integrates tension * rest_length_rate itself): it stays 0 there.
 * A rest length set to a value other than its extrapolation (every exchange of a winch whose rest length is not
 * exactly linear over the step) is a jump of l0 at a fixed chord; the strain energy the cable gives up in it is
 * added to bond_work[i] (jump_work): the plant's own velocity, jumps included, times its own force.
 *
 * A broken cable (cable_broken[i] = 1, a tunable parameter as the rigid plant's: settable while the plant runs)
 * pulls nothing from then on, whatever its rest length: tension 0, no catenary solved, no bond work; any other
 * value than 0 or 1 fails the next call that evaluates the model.
 */
#include <math.h>
#include <string.h>

#include "cdpr_catenary.h"
#include "cdpr_model.h"
#include "cdpr_params.h"
#include "fmu_instance.h"

#define NX 12
#define NC CDPR_NCABLES
/* private_r layout: base rest length, rate, the time they refer to */
#define BASE(d, i) ((d)->private_r[(i)])
#define RATE(d, i) ((d)->private_r[NC + (i)])
#define SINCE(d, i) ((d)->private_r[2 * NC + (i)])
/* the catenary warm starts: H and V_lower of cable i at warm[i], warm[NC + i] (private_r + 3 NC) */
#define WARM(d) ((d)->private_r + 3 * NC)

/* the RK4 stages' weights (times dt / 6): the bond work's quadrature */
static const double RK4_WEIGHT[4] = {1.0, 2.0, 2.0, 1.0};

typedef char private_reals_fit[N_PRIVATE_REAL_ALLOC >= 5 * NC ? 1 : -1];

typedef struct {
    double EA[NC], D[NC], rho[NC];
    int catenary;   /* 1 when some linear_density > 0 */
    int broken[NC]; /* cable_broken[i] != 0: the cable pulls nothing */
} Cables;

/* A failed catenary: the cable and the solver's status. */
typedef struct {
    int cable, status;
} CatenaryFailure;

static void load_state(const ModelData *d, double s[NX]) {
    int k;
    for (k = 0; k < NX; k++) s[k] = d->r[STATE_VRS[k]];
}

static void load_cables(const ModelData *d, Cables *c) {
    int i;
    for (i = 0; i < NC; i++) {
        c->EA[i] = d->r[VRA_STIFFNESS[i]];
        c->D[i] = d->r[VRA_DAMPING[i]];
        c->rho[i] = d->r[VRA_LINEAR_DENSITY[i]];
        c->broken[i] = d->r[VRA_CABLE_BROKEN[i]] != 0.0;
    }
    c->catenary = 0;
    for (i = 0; i < NC; i++) c->catenary |= c->rho[i] > 0.0;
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
        tau[i] = (L[i] > l0[i] && T > 0.0 && !c->broken[i]) ? T : 0.0;
    }
}

/* 1 when every rest length is > 0 (and finite). */
static int rest_lengths_valid(const double l0[NC]) {
    int i;
    for (i = 0; i < NC; i++)
        if (!(l0[i] > 0.0 && isfinite(l0[i]))) return 0;
    return 1;
}

/* The cables' forces on the platform of the state s: the wrench (6, about the CoM, base frame), the force
 * magnitudes tau [N] and the sags [m] (0 for a straight cable; sag NULL: not wanted, the catenaries solved for
 * their end forces only, cdpr_catenary_forces); warm (2 NC) the catenaries' warm starts, updated.
 * Returns 0, -1 (a degenerate cable) or -3 (a catenary without solution, *fail says which). */
static int cable_wrench(const CdprParams *p, const Cables *c, const double s[NX], const double l0[NC],
                        const double l0d[NC], double warm[2 * NC], double wrench[6], double tau[NC],
                        double sag[NC], CatenaryFailure *fail) {
    double L[NC], Ld[NC], R[3][3], kv[NC];
    int i, k, bad;
    bad = cdpr_cable_length_rates(p, s, s + 6, L, Ld);
    elastic_tensions(c, L, Ld, l0, l0d, kv);
    cdpr_rotation(s + 3, R);
    for (k = 0; k < 6; k++) wrench[k] = 0.0;
    if (bad != 0) return -1;
    for (i = 0; i < NC; i++) {
        double r[3], dv[3], u[3], f[3];
        for (k = 0; k < 3; k++) r[k] = R[k][0] * p->attach[i][0] + R[k][1] * p->attach[i][1] + R[k][2] * p->attach[i][2];
        for (k = 0; k < 3; k++) dv[k] = p->anchor[i][k] - s[k] - r[k];
        for (k = 0; k < 3; k++) u[k] = dv[k] / L[i];
        if (sag != NULL) sag[i] = 0.0;
        if (c->rho[i] > 0.0 && !c->broken[i]) {
            cdpr_catenary_result cr;
            double span = sqrt(dv[0] * dv[0] + dv[1] * dv[1]), w0[2], damp, along;
            int status;
            w0[0] = warm[i];
            w0[1] = warm[NC + i];
            status = (sag != NULL ? cdpr_catenary_solve : cdpr_catenary_forces)(span, dv[2], l0[i], c->EA[i],
                                                                                c->rho[i], p->g, w0, &cr);
            if (status != CDPR_CATENARY_OK) {
                fail->cable = i;
                fail->status = status;
                return -3;
            }
            warm[i] = cr.H;
            warm[NC + i] = cr.V_lower;
            f[0] = span > 0.0 ? cr.H * dv[0] / span : 0.0;
            f[1] = span > 0.0 ? cr.H * dv[1] / span : 0.0;
            f[2] = cr.V_lower;
            damp = L[i] > l0[i] ? c->D[i] * (Ld[i] - l0d[i]) / l0[i] : 0.0; /* as the straight law: taut only */
            along = f[0] * u[0] + f[1] * u[1] + f[2] * u[2];
            if (damp < -along) damp = -along; /* the damping never makes the cable push along its chord */
            for (k = 0; k < 3; k++) f[k] += damp * u[k];
            tau[i] = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
            if (sag != NULL) sag[i] = cr.sag;
        } else {
            for (k = 0; k < 3; k++) f[k] = kv[i] * u[k];
            tau[i] = kv[i];
        }
        for (k = 0; k < 3; k++) wrench[k] += f[k];
        wrench[3] += r[1] * f[2] - r[2] * f[1];
        wrench[4] += r[2] * f[0] - r[0] * f[2];
        wrench[5] += r[0] * f[1] - r[1] * f[0];
    }
    return 0;
}

/* ds/dt of the state s with catenary cables (cable_wrench's arguments and return values); tau receives the
 * force magnitudes at the platform. */
static int catenary_rate(const CdprParams *p, const Cables *c, const double s[NX], const double l0[NC],
                         const double l0d[NC], double warm[2 * NC], double ds[NX], double tau[NC],
                         CatenaryFailure *fail) {
    double wrench[6];
    int k, status = cable_wrench(p, c, s, l0, l0d, warm, wrench, tau, NULL, fail); /* no sags: forces only */
    for (k = 0; k < 6; k++) ds[k] = s[6 + k];
    if (status != 0) {
        for (k = 6; k < NX; k++) ds[k] = 0.0;
        return status;
    }
    return cdpr_forward_dynamics_wrench(p, s, s + 6, wrench, ds + 6);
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

/* rk4_step with catenary cables: -3 when a stage's catenary has no solution (*fail says which); power as
 * rk4_step's. */
static int rk4_catenary(const ModelData *d, const CdprParams *p, const Cables *c, const double s[NX], double t0,
                        double dt, double warm[2 * NC], CatenaryFailure *fail, double power[NC], double out[NX]) {
    static const double at[4] = {0.0, 0.5, 0.5, 1.0};
    double k[4][NX], tmp[NX], l0[NC], l0d[NC], tau[NC];
    int stage, i, j, status, bad = 0;
    for (stage = 0; stage < 4; stage++) {
        for (j = 0; j < NX; j++) tmp[j] = stage == 0 ? s[j] : s[j] + at[stage] * dt * k[stage - 1][j];
        rest_lengths_at(d, t0 + at[stage] * dt, l0, l0d);
        if (!rest_lengths_valid(l0)) return -2;
        status = catenary_rate(p, c, tmp, l0, l0d, warm, k[stage], tau, fail);
        if (status == -3) return -3;
        bad |= status;
        if (status == 0)
            for (i = 0; i < NC; i++) power[i] += RK4_WEIGHT[stage] * tau[i] * l0d[i];
    }
    for (j = 0; j < NX; j++) out[j] = s[j] + dt / 6.0 * (k[0][j] + 2.0 * k[1][j] + 2.0 * k[2][j] + k[3][j]);
    for (j = 0; j < NX; j++) bad |= !isfinite(out[j]);
    return bad ? -1 : 0;
}

/* The straight cables' tensions of an RK4 stage (cdpr_rk4_step_cables's callback): the rest lengths at the
 * stage's time d->time + t0 + (0, dt/2, dt/2, dt), -2 when one is not > 0. */
typedef struct {
    const ModelData *d;
    const Cables *c;
    double t0, dt;
    double *power; /* (NC): the stages' tau_i l0dot_i summed with the RK4 weights 1, 2, 2, 1 */
} StageContext;

static int stage_tensions(void *ctx, int stage, const double L[NC], const double Ld[NC], double tau[NC]) {
    static const double at[4] = {0.0, 0.5, 0.5, 1.0};
    const StageContext *x = (const StageContext *)ctx;
    double l0[NC], l0d[NC];
    int i;
    rest_lengths_at(x->d, x->t0 + at[stage] * x->dt, l0, l0d);
    if (!rest_lengths_valid(l0)) return -2;
    elastic_tensions(x->c, L, Ld, l0, l0d, tau);
    for (i = 0; i < NC; i++) x->power[i] += RK4_WEIGHT[stage] * tau[i] * l0d[i];
    return 0;
}

/* One RK4 step of length dt from the state s at the time d->time + t0: the stages at t0, t0 + dt/2, t0 + dt/2,
 * t0 + dt see the rest lengths of those times (straight cables: cdpr_rk4_step_cables, one J^T per stage for the
 * chords, their rates and the dynamics, the stages' trig by angle addition). Returns 0, -1 (dynamics undefined,
 * a degenerate cable or a non-finite result), -2 (a rest length <= 0 at a stage) or -3 (a catenary without
 * solution, *fail says which). power (NC) receives the stages' tau_i l0dot_i summed with the RK4 weights
 * (1, 2, 2, 1): the bond work of the step is dt / 6 times it. */
static int rk4_step(const ModelData *d, const CdprParams *p, const Cables *c, const double s[NX], double t0,
                    double dt, double warm[2 * NC], CatenaryFailure *fail, double power[NC], double out[NX]) {
    StageContext ctx;
    int i;
    for (i = 0; i < NC; i++) power[i] = 0.0;
    if (c->catenary) return rk4_catenary(d, p, c, s, t0, dt, warm, fail, power, out);
    ctx.d = d;
    ctx.c = c;
    ctx.t0 = t0;
    ctx.dt = dt;
    ctx.power = power;
    return cdpr_rk4_step_cables(p, s, dt, stage_tensions, &ctx, out);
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

/* cable_broken[i] is 0 or 1 (else an error logged and MODEL_ERROR). */
static ModelStatus check_broken(ModelInstance *inst) {
    int i;
    for (i = 0; i < NC; i++) {
        double v = inst->d.r[VRA_CABLE_BROKEN[i]];
        if (!(v == 0.0 || v == 1.0)) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: parameter 'cable_broken[%d]' = %g must be 0 or 1",
                    inst->d.time, i + 1, v);
            return MODEL_ERROR;
        }
    }
    return MODEL_OK;
}

ModelStatus model_initialize(ModelInstance *inst) {
    CdprParams p;
    ModelData *d = &inst->d;
    static const unsigned int pose0[6] = {VR_X0, VR_Y0, VR_Z0, VR_ALPHA0, VR_BETA0, VR_GAMMA0};
    int i, k;
    if (cdpr_params_check(inst, &p) != MODEL_OK) return MODEL_ERROR;
    if (check_broken(inst) != MODEL_OK) return MODEL_ERROR;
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
        if (!(d->r[VRA_LINEAR_DENSITY[i]] >= 0.0 && isfinite(d->r[VRA_LINEAR_DENSITY[i]]))) {
            fmu_log(inst, MODEL_ERROR, "logStatusError",
                    "parameter 'linear_density[%d]' = %g kg/m must be >= 0 and finite (0: a straight cable)", i + 1,
                    d->r[VRA_LINEAR_DENSITY[i]]);
            return MODEL_ERROR;
        }
        WARM(d)[i] = WARM(d)[NC + i] = NAN; /* no warm start yet */
        d->r[VRA_BOND_WORK[i]] = 0.0;
        BASE(d, i) = l0;
        RATE(d, i) = d->r[VRA_REST_LENGTH_RATE[i]];
        SINCE(d, i) = d->time;
    }
    for (k = 0; k < 6; k++) {
        d->r[STATE_VRS[k]] = d->r[pose0[k]];
        d->r[STATE_VRS[6 + k]] = 0.0;
    }
    {   /* the catenaries at the start pose: the first warm starts (a failure is the first step's Discard) */
        Cables c;
        CatenaryFailure fail;
        double s[NX], l0[NC], l0d[NC], wrench[6], tau[NC], sag[NC];
        load_cables(d, &c);
        load_state(d, s);
        rest_lengths_at(d, 0.0, l0, l0d);
        if (c.catenary) (void)cable_wrench(&p, &c, s, l0, l0d, WARM(d), wrench, tau, sag, &fail);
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
    double s[NX], L[NC], Ld[NC], l0[NC], l0d[NC], tau[NC], sag[NC];
    int i, invalid[NC];
    ModelStatus status = MODEL_OK;
    if (check_broken(inst) != MODEL_OK) return MODEL_ERROR;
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
    for (i = 0; i < NC; i++) sag[i] = 0.0;
    if (c.catenary) { /* from the warm starts, which only Co-Simulation steps update */
        double warm[2 * NC], wrench[6];
        CatenaryFailure fail;
        memcpy(warm, WARM(&inst->d), sizeof warm);
        if (cable_wrench(&p, &c, s, l0, l0d, warm, wrench, tau, sag, &fail) != 0) {
            status = MODEL_WARNING;
            fmu_log(inst, MODEL_WARNING, "logStatusWarning",
                    "t = %g: the catenary of cable %d has no solution (%s): the tensions are reported as 0 N and "
                    "the next step will be discarded", inst->d.time, fail.cable + 1,
                    cdpr_catenary_status_message(fail.status));
            for (i = 0; i < NC; i++) tau[i] = sag[i] = 0.0;
        }
    }
    for (i = 0; i < NC; i++) {
        inst->d.r[VRA_CABLE_LENGTH[i]] = L[i];
        inst->d.r[VRA_CABLE_LENGTH_RATE[i]] = Ld[i];
        inst->d.r[VRA_TENSION[i]] = invalid[i] ? 0.0 : tau[i];
        inst->d.r[VRA_SAG[i]] = invalid[i] ? 0.0 : sag[i];
    }
    return status;
}

ModelStatus model_derivatives(ModelInstance *inst) {
    CdprParams p;
    Cables c;
    double s[NX], ds[NX], l0[NC], l0d[NC], tau[NC];
    int k;
    if (check_broken(inst) != MODEL_OK) return MODEL_ERROR;
    cdpr_params_cached(&inst->d, &p);
    load_cables(&inst->d, &c);
    load_state(&inst->d, s);
    rest_lengths_at(&inst->d, 0.0, l0, l0d);
    if (!rest_lengths_valid(l0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: derivatives undefined: a rest length is not > 0",
                inst->d.time);
        return MODEL_ERROR;
    }
    {
        double warm[2 * NC];
        CatenaryFailure fail = {0, 0};
        int status;
        memcpy(warm, WARM(&inst->d), sizeof warm); /* read only: Co-Simulation steps update the warm starts */
        status = c.catenary ? catenary_rate(&p, &c, s, l0, l0d, warm, ds, tau, &fail)
                            : elastic_rate(&p, &c, s, l0, l0d, ds, tau);
        if (status == -3) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: derivatives undefined: the catenary of cable %d "
                    "has no solution (%s)", inst->d.time, fail.cable + 1, cdpr_catenary_status_message(fail.status));
            return MODEL_ERROR;
        }
        if (status != 0) {
            fmu_log(inst, MODEL_ERROR, "logStatusError",
                    "t = %g: derivatives undefined (beta = %g at the Euler-angle singularity, or a zero-length cable)",
                    inst->d.time, s[4]);
            return MODEL_ERROR;
        }
    }
    for (k = 0; k < NX; k++) inst->d.r[DERIVATIVE_VRS[k]] = ds[k];
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    CdprParams p;
    Cables c;
    double s[NX], next[NX], warm[2 * NC], work[NC], power[NC];
    double dt, t0 = inst->d.time; /* for the log lines */
    CatenaryFailure fail = {0, 0};
    long n, step;
    int k, status;
    if (check_broken(inst) != MODEL_OK) return MODEL_ERROR;
    n = fmu_substeps(inst, h, inst->d.r[VR_INTEGRATOR_STEP]);
    if (n == 0) return MODEL_DISCARD;
    dt = h / (double)n;
    cdpr_params_cached(&inst->d, &p);
    load_cables(&inst->d, &c);
    load_state(&inst->d, s);
    memcpy(warm, WARM(&inst->d), sizeof warm);
    for (k = 0; k < NC; k++) work[k] = inst->d.r[VRA_BOND_WORK[k]];
    for (step = 0; step < n; step++) {
        status = rk4_step(&inst->d, &p, &c, s, (double)step * dt, dt, warm, &fail, power, next);
        if (status == -3) {
            fmu_log(inst, MODEL_DISCARD, "logStatusWarning",
                    "fmi2DoStep: the step from t = %.17g cannot be taken: the catenary of cable %d has no solution "
                    "(%s); the state is unchanged", t0, fail.cable + 1, cdpr_catenary_status_message(fail.status));
            return MODEL_DISCARD;
        }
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
        for (k = 0; k < NC; k++) work[k] += dt / 6.0 * power[k];
    }
    for (k = 0; k < NX; k++) inst->d.r[STATE_VRS[k]] = s[k];
    for (k = 0; k < NC; k++) inst->d.r[VRA_BOND_WORK[k]] = work[k];
    memcpy(WARM(&inst->d), warm, sizeof warm);
    return MODEL_OK;
}

/* The work [J] cable i hands to its winch when its rest length is set from l0_before to l0_after at the
 * current state (a jump: the importer's new value against the extrapolated one): the strain energy it gives up,
 * EA (L - l0)^2 / 2 l0 before minus after (0 when slack) for a straight cable; for a catenary, to first order,
 * the last reported tension times the jump. 0 when the chord cannot be computed. */
static double jump_work(ModelInstance *inst, int i, double l0_before, double l0_after) {
    CdprParams p;
    double s[NX], L[NC], EA = inst->d.r[VRA_STIFFNESS[i]], before, after;
    if (inst->d.r[VRA_CABLE_BROKEN[i]] != 0.0) return 0.0; /* a broken cable stores nothing */
    if (inst->d.r[VRA_LINEAR_DENSITY[i]] > 0.0) return inst->d.r[VRA_TENSION[i]] * (l0_after - l0_before);
    cdpr_params_cached(&inst->d, &p);
    load_state(&inst->d, s);
    cdpr_cable_lengths(&p, s, L); /* the chords only: no rates, no wrench matrix */
    if (!isfinite(L[i])) return 0.0;
    before = L[i] > l0_before ? EA * (L[i] - l0_before) * (L[i] - l0_before) / (2.0 * l0_before) : 0.0;
    after = L[i] > l0_after ? EA * (L[i] - l0_after) * (L[i] - l0_after) / (2.0 * l0_after) : 0.0;
    return before - after;
}

/* Keep each cable's rest length continuous in time (see the file comment); log a rest length <= 0. A rest length
 * set to another value than the extrapolated one is a jump: its work goes into bond_work[i] (Co-Simulation). */
void model_input_set(ModelInstance *inst, unsigned int vr, double value) {
    ModelData *d = &inst->d;
    int i;
    for (i = 0; i < NC; i++) {
        if (vr == VRA_REST_LENGTH[i]) {
            double before = BASE(d, i) + RATE(d, i) * (d->time - SINCE(d, i));
            if (inst->type == MODEL_CS && value != before && value > 0.0 && before > 0.0 && isfinite(before))
                d->r[VRA_BOND_WORK[i]] += jump_work(inst, i, before, value);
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
