/*
 * cdpr_estimator.c - an extended Kalman filter of the CDPR platform's state (docs/sensing.md); the NumPy
 * reference is cdpr_cosim/model/estimator.py, which tests/test_estimator.py checks this against to rounding.
 *
 * State s (15 + 3 n): the pose X and its rate Xd (the plant's 12 states), the rate gyro's bias b_g (body frame),
 * each encoder's quantization error e_q (a Markov state) and the error's fundamental, a phasor c (2 per encoder;
 * quantization_harmonics = 1, the default; with 0 it stays 0 and e_q carries the whole error).
 * Prediction over a communication step h: the plant's rigid-body model (RK4, substeps no longer than
 * integrator_step) under the tension inputs max(tension, 0) held over the step, the bias constant,
 * e_q <- phi (e_q - r (dL(s) - dL)) with phi = exp(-6 |dL| / q) for the predicted cable length change dL over the
 * step (q = encoder_quantum; dL(s) that of the state s: a reading stays within its count while its cable moves),
 * r = 1 - 6 / pi^2 e_q's share of the error's variance (1 without the phasor); the phasor turned by the change of
 * the length read, c <- rho R(2 pi dr / q) c - phi (6 / pi^2) (dL(s) - dL) e_1 (quantization_turns);
 *   F = ds(h)/ds(0) by forward differences (step 1e-7 (1 + |s_j|)) in the 15 dynamic columns, phi and rho R exactly,
 *   Q: the tension errors (tension_sigma per cable, held over the step) as accelerations G = M^-1 J^T
 *      (Qt = tension_sigma^2 G G^T: Qt h^4/4, Qt h^3/2, Qt h^2) plus a white acceleration accel_process_sigma on
 *      every coordinate (Qa h^3/3, Qa h^2/2, Qa h; default 0); the bias a random walk (gyro_bias_walk_psd h); e_q
 *      (1 - phi^2) r q^2/12; each phasor component (1 - rho^2) q^2 / (2 pi^2);
 *   P <- F P F^T + Q.
 * Update with the measurements z = [encoder lengths (n), gyro (3), accelerometer (3, use_accel = 1)]:
 *   h(s) = [kappa L(X) + e_q + c_1, R^T E(theta) theta_dot + b_g, R^T (p''(X, Xd, tension) + g e_z)],
 *   kappa_i = EA_i / (EA_i + T_i) for an elastic cable on a drum encoder (stiffness[i] > 0: the encoder reads the
 *   rest length, the chord is stretched by the load cell's tension T_i = stretch_tension[i]; Rm_i gets the load
 *   cell's error stretch_tension_sigma through d(kappa L)/dT), 1 otherwise;
 *   a reading d = `latency` samples old (fewer at the start: the sensors' first sample) is one of the state d steps
 *   back, which the model gives from the current one: h_d(s) = h(f^-d(s)), f^-d the rigid-body model run backward
 *   over the d steps since (RK4 substeps of -h_k under each step's tension tau_k, both kept in a ring buffer; the
 *   accelerometer's p'' under the tension of the step that ended there), the quantization errors those of the
 *   readings now arriving; its Jacobian H = dh_d/ds (= H_old F^-d: a length read a sample late also depends on the
 *   rates, by -h dL/dX per sample) by forward differences at the prediction; C = (P - d Q) H^T,
 *   S = H (P - max(d_i, d_j) Q) H^T + Rm, K = C S^-1 (Cholesky), s <- s + K (z - h_d(s)),
 *   P <- P - K C^T - C K^T + K S K^T (the Joseph form when d = 0), nis = nu^T S^-1 nu; a phasor's mean is kept
 *   within its circle, of radius q / pi.
 * Outlier gating: an update whose nis exceeds nis_gate is not applied (the readings of that step rejected as an
 * outlier: a glitch of a sensor, or readings inconsistent with the model): the estimate and its covariance are the
 * prediction's, innovation_ok is false for that step, rejected_updates counts it; after nis_gate_steps rejected
 * updates in a row the updates are applied whatever their nis until one is within the gate again (a lasting
 * disagreement is the estimate's error, not a glitch).
 * Initialization (before the first step, from the inputs then set): forward kinematics of the encoder lengths
 * (divided by kappa: the chords) from x0 .. gamma0 (cdpr_fk.c: for 4 cables the static-equilibrium pose with
 * those lengths), at rest, bias 0,
 * P = diag(sigma0_*^2); when it does not converge the estimate starts at x0 .. gamma0 and fk_converged is false.
 */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cdpr_fk.h"
#include "cdpr_linalg.h"
#include "cdpr_model.h"
#include "cdpr_params.h"
#include "estimator_quantization.h"
#include "fmu_instance.h"

#define NZ_MAX (N + 6)
#define MAX_LATENCY 20
#define NSLOT (MAX_LATENCY + 1)
#define SLOT (N + 1)
#define S_AT 0
#define P_AT NS
#define HIST_AT (NS + NS * NS)

typedef char estimator_buffer_fits[HIST_AT + NSLOT * SLOT <= N_PRIVATE_REAL_ALLOC ? 1 : -1];

/* private_r: the estimate s (NS), its covariance P (NS x NS), the history: per step its tensions (N) and length h
 * (the initialization's record: the initial tensions, h = 0); scratch_i: [0] stepped, [1] ring head (the newest
 * record), [2] records kept, [3] fk_converged, [4] innovation_ok, [5] initialized, [6] the updates rejected by
 * nis_gate, [7] those of them in a row up to the last step; scratch_r[0]: nis */
enum { I_STEPPED, I_HEAD, I_FILLED, I_FK_OK, I_INNOV_OK, I_INIT, I_REJECTED, I_IN_A_ROW };

static const unsigned int OUT_STATE[12] = {VR_X, VR_Y, VR_Z, VR_ALPHA, VR_BETA, VR_GAMMA,
                                           VR_VX, VR_VY, VR_VZ, VR_DALPHA, VR_DBETA, VR_DGAMMA};
static const unsigned int OUT_VAR[12] = {VR_VAR_X, VR_VAR_Y, VR_VAR_Z, VR_VAR_ALPHA, VR_VAR_BETA, VR_VAR_GAMMA,
                                         VR_VAR_VX, VR_VAR_VY, VR_VAR_VZ, VR_VAR_DALPHA, VR_VAR_DBETA,
                                         VR_VAR_DGAMMA};
static const unsigned int OUT_BIAS[3] = {VR_GYRO_BIAS_X, VR_GYRO_BIAS_Y, VR_GYRO_BIAS_Z};
static const unsigned int IN_GYRO[3] = {VR_GYRO_X, VR_GYRO_Y, VR_GYRO_Z};
static const unsigned int IN_ACCEL[3] = {VR_ACCEL_X, VR_ACCEL_Y, VR_ACCEL_Z};

static double *est(ModelData *d) { return &d->private_r[S_AT]; }
static double *cov(ModelData *d) { return &d->private_r[P_AT]; }
static double *slot(ModelData *d, int k) { return &d->private_r[HIST_AT + ((k % NSLOT + NSLOT) % NSLOT) * SLOT]; }

static int nz_of(const double *v) { return N + 3 + (v[VR_USE_ACCEL] == 1.0 ? 3 : 0); }

/* K, the harmonics carried: quantization_harmonics, none without quantization (q = 0) */
static int harmonics_of(const double *v)
{
    return v[VR_ENCODER_QUANTUM] > 0.0 ? (int)v[VR_QUANTIZATION_HARMONICS] : 0;
}

/* ---- the model ---- */

/* one prediction step of the pose and rates (s[0..11]) over h in nsub RK4 substeps; the bias is kept */
static int predict_state(const CdprParams *p, const double s[NS], const double tau[N], double h, long nsub,
                         double out[NS])
{
    double a[12], b[12];
    long k;
    int j;
    memcpy(a, s, sizeof a);
    for (k = 0; k < nsub; k++) {
        if (cdpr_rk4_step(p, a, tau, h / (double)nsub, b) != 0) return -1;
        memcpy(a, b, sizeof a);
    }
    for (j = 0; j < 12; j++) out[j] = a[j];
    for (j = 12; j < NS; j++) out[j] = s[j];
    return 0;
}

/* The elastic cables' stretch (stiffness[i] = EA_i > 0; docs/sensing.md "Encoders on the winch drums"): the
 * encoder reads the rest length l0_i, the chord is l0_i (1 + T_i / EA_i) (the elastic plant's straight cable, its
 * damping term D (dL/dt - dl0/dt) / EA left out), T_i = max(stretch_tension[i], 0) the load cells' tension; so
 * l0_i = kappa_i L_i, kappa_i = EA_i / (EA_i + T_i). kappa_i = 1 exactly for an inextensible cable (EA_i = 0). */
static void stretch_factors(const double *v, double kappa[N])
{
    int i;
    for (i = 0; i < N; i++) {
        double ea = v[VRA_STIFFNESS[i]], t = v[VRA_STRETCH_TENSION[i]] > 0.0 ? v[VRA_STRETCH_TENSION[i]] : 0.0;
        kappa[i] = ea > 0.0 ? ea / (ea + t) : 1.0;
    }
}

/* h(s): encoder lengths (the chords times the stretch factors kappa: the rest lengths) plus their quantization
 * errors eq (N), gyro, accelerometer (when nz = n + 6) */
static int measure(const CdprParams *p, const double s[NS], const double eq[N], const double kappa[N],
                   const double tau[N], int nz, double z[NZ_MAX])
{
    double R[3][3], E[3][3], w[3], Xdd[6], f[3];
    int i, k;
    cdpr_cable_lengths(p, s, z);
    for (i = 0; i < N; i++) z[i] = kappa[i] * z[i] + eq[i];
    cdpr_rotation(s + 3, R);
    cdpr_euler_rate_matrix(s + 3, E);
    for (k = 0; k < 3; k++) w[k] = E[k][0] * s[9] + E[k][1] * s[10] + E[k][2] * s[11];
    for (k = 0; k < 3; k++) z[N + k] = R[0][k] * w[0] + R[1][k] * w[1] + R[2][k] * w[2] + s[12 + k];
    if (nz > N + 3) {
        if (cdpr_forward_dynamics(p, s, s + 6, tau, Xdd) != 0) return -1;
        f[0] = Xdd[0];
        f[1] = Xdd[1];
        f[2] = Xdd[2] + p->g;
        for (k = 0; k < 3; k++) z[N + 3 + k] = R[0][k] * f[0] + R[1][k] * f[1] + R[2][k] * f[2];
    }
    for (i = 0; i < nz; i++)
        if (!isfinite(z[i])) return -1;
    return 0;
}

/* The record of the step j steps before the newest (j = 0: the step being taken), its tensions and length h. */
static const double *record(ModelData *d, int j) { return slot(d, d->scratch_i[I_HEAD] - j); }

/* The age of a reading `latency` samples old: at most the steps taken (before that the sensors give their first
 * sample, that of the initialization). */
static int age_of(ModelData *d, int latency)
{
    int taken = d->scratch_i[I_FILLED] - 1;
    return latency < taken ? latency : taken;
}

/* The states de and di steps back from s (NS each: s's but for the pose and rates), the model run backward from s
 * over the steps since (RK4 substeps of -h_k / nsub_k under the tensions tau_k of each step, the newest first);
 * -1 when the model is undefined on the way. */
static int back_states(ModelInstance *inst, const CdprParams *p, const double s[NS], int de, int di,
                       double back_e[NS], double back_i[NS])
{
    ModelData *d = &inst->d;
    double a[12], b[12];
    int j, deepest = de > di ? de : di;
    memcpy(a, s, sizeof a);
    for (j = 0; j <= deepest; j++) {
        if (j == de) {
            memcpy(back_e, s, NS * sizeof *back_e);
            memcpy(back_e, a, sizeof a);
        }
        if (j == di) {
            memcpy(back_i, s, NS * sizeof *back_i);
            memcpy(back_i, a, sizeof a);
        }
        if (j < deepest) {
            const double *r = record(d, j);
            long sub, nsub = fmu_substeps(inst, r[N], d->r[VR_INTEGRATOR_STEP]);
            if (nsub == 0) return -1;
            for (sub = 0; sub < nsub; sub++) {
                if (cdpr_rk4_step(p, a, r, -r[N] / (double)nsub, b) != 0) return -1;
                memcpy(a, b, sizeof a);
            }
        }
    }
    return 0;
}

/* What the state s (now, after the step being taken) says the readings arriving now are (nz): the encoders' those
 * of the state de steps back, the IMU's those of the state di steps back, the model run backward from s over the
 * steps since (back_states), the
 * quantization errors eq those of the readings now arriving. back_e, back_i: those two states (NS). -1 when the
 * model is undefined on the way. */
static int readings_of(ModelInstance *inst, const CdprParams *p, const double s[NS], const double eq[N],
                       const double kappa[N], int de, int di, int nz, double z[NZ_MAX], double back_e[NS],
                       double back_i[NS])
{
    ModelData *d = &inst->d;
    double zi[NZ_MAX];
    int k;
    if (back_states(inst, p, s, de, di, back_e, back_i) != 0) return -1;
    if (measure(p, back_e, eq, kappa, record(d, de), nz, z) != 0 ||
        measure(p, back_i, eq, kappa, record(d, di), nz, zi) != 0)
        return -1;
    for (k = N; k < nz; k++) z[k] = zi[k];
    return 0;
}

/* ---- the filter ---- */

static void tensions_in(const double *v, double tau[N])
{
    int i;
    for (i = 0; i < N; i++) tau[i] = v[VRA_TENSION[i]] > 0.0 ? v[VRA_TENSION[i]] : 0.0;
}

/* e^T P^-1 e over the 12 pose and rate states, e = estimate - true_* (diagnostics); -1 when P's pose and rate
 * block is not positive definite to working precision (an output must stay finite) */
static double nees_of(ModelData *d)
{
    static const unsigned int truth[12] = {VR_TRUE_X, VR_TRUE_Y, VR_TRUE_Z, VR_TRUE_ALPHA, VR_TRUE_BETA,
                                           VR_TRUE_GAMMA, VR_TRUE_VX, VR_TRUE_VY, VR_TRUE_VZ, VR_TRUE_DALPHA,
                                           VR_TRUE_DBETA, VR_TRUE_DGAMMA};
    double L[12 * 12], e[12], w[12], out = 0.0;
    const double *P = cov(d);
    int i, j;
    for (i = 0; i < 12; i++) {
        for (j = 0; j < 12; j++) L[i * 12 + j] = P[i * NS + j];
        e[i] = w[i] = est(d)[i] - d->r[truth[i]];
    }
    if (cdpr_cholesky(12, L) != 0) return -1.0;
    cdpr_cholesky_solve(12, L, w);
    for (i = 0; i < 12; i++) out += e[i] * w[i];
    return out;
}

static void publish(ModelInstance *inst)
{
    ModelData *d = &inst->d;
    double *v = d->r, *P = cov(d);
    int k;
    for (k = 0; k < 12; k++) {
        v[OUT_STATE[k]] = est(d)[k];
        v[OUT_VAR[k]] = P[k * NS + k];
    }
    for (k = 0; k < 3; k++) v[OUT_BIAS[k]] = est(d)[12 + k];
    v[VR_NIS] = d->scratch_r[0];
    v[VR_REJECTED_UPDATES] = (double)d->scratch_i[I_REJECTED];
    v[VR_NEES] = nees_of(d);
    d->b[VR_FK_CONVERGED] = d->scratch_i[I_FK_OK];
    d->b[VR_INNOVATION_OK] = d->scratch_i[I_INNOV_OK];
    d->b[VR_HEALTHY] = d->scratch_i[I_FK_OK] && d->scratch_i[I_INNOV_OK];
}

/* the initial estimate from the current inputs: forward kinematics, at rest, P0 */
static void initialize_estimate(ModelInstance *inst)
{
    ModelData *d = &inst->d;
    double *v = d->r, *P = cov(d), *s = est(d), L[N], X0[6], X[6], tau[N], kappa[N], *h0;
    static const unsigned int start[6] = {VR_X0, VR_Y0, VR_Z0, VR_ALPHA0, VR_BETA0, VR_GAMMA0};
    CdprParams p;
    CdprFkInfo info;
    int i, k;
    double sig[NS];
    cdpr_params_cached(d, &p);
    stretch_factors(v, kappa);
    for (i = 0; i < N; i++) L[i] = v[VRA_ENCODER_LENGTH[i]] / kappa[i]; /* the chords: the rest lengths stretched */
    for (k = 0; k < 6; k++) X0[k] = v[start[k]];
    if (cdpr_fk_solve(&p, L, X0, 100, 1e-10, X, NULL, &info) == 0) {
        d->scratch_i[I_FK_OK] = 1;
    } else {
        d->scratch_i[I_FK_OK] = 0;
        memcpy(X, X0, sizeof X);
    }
    v[VR_FK_RESIDUAL] = info.residual;
    for (k = 0; k < 6; k++) {
        s[k] = X[k];
        s[6 + k] = 0.0;
    }
    for (k = 12; k < NS; k++) s[k] = 0.0;
    d->scratch_r[0] = 0.0;
    d->scratch_i[I_INNOV_OK] = 1;
    for (k = 0; k < 3; k++) {
        sig[k] = v[VR_SIGMA0_POSITION];
        sig[3 + k] = v[VR_SIGMA0_ANGLE];
        sig[6 + k] = v[VR_SIGMA0_VELOCITY];
        sig[9 + k] = v[VR_SIGMA0_ANGLE_RATE];
        sig[12 + k] = v[VR_SIGMA0_GYRO_BIAS];
    }
    for (k = 0; k < N; k++) /* uniform over one count: e_q its share, each carried harmonic's phasor its own */
        sig[NQ + k] = v[VR_ENCODER_QUANTUM] / sqrt(12.0) * sqrt(estimator_rest_share(harmonics_of(v)));
    for (k = NP; k < NS; k++) {
        int harmonic = (k - NP) / 2 % NH + 1;
        sig[k] = harmonic <= harmonics_of(v) ? sqrt(estimator_phasor_variance(v[VR_ENCODER_QUANTUM], harmonic)) : 0.0;
    }
    memset(P, 0, NS * NS * sizeof *P);
    for (k = 0; k < NS; k++) P[k * NS + k] = sig[k] * sig[k];
    tensions_in(v, tau);
    d->scratch_i[I_HEAD] = 0;
    d->scratch_i[I_FILLED] = 1;
    h0 = slot(d, 0);
    memcpy(h0, tau, N * sizeof *h0);
    h0[N] = 0.0;
    d->scratch_i[I_INIT] = 1;
}

ModelStatus model_initialize(ModelInstance *inst)
{
    CdprParams p;
    double *v = inst->d.r;
    int k;
    static const char *const positive[] = {"encoder_sigma", "gyro_sigma", "accel_sigma", "sigma0_position",
                                           "sigma0_angle", "sigma0_velocity", "sigma0_angle_rate", "sigma0_gyro_bias", "nis_max",
                                           "integrator_step", "nis_gate"};
    const unsigned int positive_vr[] = {VR_ENCODER_SIGMA, VR_GYRO_SIGMA, VR_ACCEL_SIGMA, VR_SIGMA0_POSITION,
                                        VR_SIGMA0_ANGLE, VR_SIGMA0_VELOCITY, VR_SIGMA0_ANGLE_RATE, VR_SIGMA0_GYRO_BIAS, VR_NIS_MAX,
                                        VR_INTEGRATOR_STEP, VR_NIS_GATE};
    if (cdpr_params_check(inst, &p) != MODEL_OK) return MODEL_ERROR;
    for (k = 0; k < (int)(sizeof positive_vr / sizeof positive_vr[0]); k++)
        if (!fmu_check_parameter(inst, positive[k], v[positive_vr[k]], 0.0, 1)) return MODEL_ERROR;
    if (!fmu_check_parameter(inst, "tension_sigma", v[VR_TENSION_SIGMA], 0.0, 0) ||
        !fmu_check_parameter(inst, "encoder_quantum", v[VR_ENCODER_QUANTUM], 0.0, 0) ||
        !fmu_check_parameter(inst, "accel_process_sigma", v[VR_ACCEL_PROCESS_SIGMA], 0.0, 0) ||
        !fmu_check_parameter(inst, "gyro_bias_walk_psd", v[VR_GYRO_BIAS_WALK_PSD], 0.0, 0) ||
        !fmu_check_parameter(inst, "stretch_tension_sigma", v[VR_STRETCH_TENSION_SIGMA], 0.0, 0))
        return MODEL_ERROR;
    for (k = 0; k < N; k++) {
        char name[24];
        snprintf(name, sizeof name, "stiffness[%d]", k + 1);
        if (!fmu_check_parameter(inst, name, v[VRA_STIFFNESS[k]], 0.0, 0)) return MODEL_ERROR;
    }
    if (!(v[VR_NIS_GATE_STEPS] >= 0.0 && v[VR_NIS_GATE_STEPS] <= 1e6 && v[VR_NIS_GATE_STEPS] == floor(v[VR_NIS_GATE_STEPS]))) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'nis_gate_steps' = %g must be a whole number in "
                "0..1e6", v[VR_NIS_GATE_STEPS]);
        return MODEL_ERROR;
    }
    if (!fmu_check_parameter(inst, "phase_diffusion", v[VR_PHASE_DIFFUSION], 0.0, 0)) return MODEL_ERROR;
    if (!fmu_whole_number(v[VR_QUANTIZATION_HARMONICS], 0.0, NH)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'quantization_harmonics' = %g must be a whole number "
                "in 0..%d", v[VR_QUANTIZATION_HARMONICS], NH);
        return MODEL_ERROR;
    }
    if (v[VR_USE_ACCEL] != 0.0 && v[VR_USE_ACCEL] != 1.0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'use_accel' = %g must be 0 or 1", v[VR_USE_ACCEL]);
        return MODEL_ERROR;
    }
    if (!fmu_whole_number(v[VR_ENCODER_LATENCY], 0.0, MAX_LATENCY) ||
        !fmu_whole_number(v[VR_IMU_LATENCY], 0.0, MAX_LATENCY)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameters 'encoder_latency' = %g and 'imu_latency' = %g must "
                "be whole numbers of samples in 0..%d", v[VR_ENCODER_LATENCY], v[VR_IMU_LATENCY], MAX_LATENCY);
        return MODEL_ERROR;
    }
    if (fabs(cos(v[VR_BETA0])) < 1e-6) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameter 'beta0' = %g: cos(beta) = 0 is the Euler-angle singularity", v[VR_BETA0]);
        return MODEL_ERROR;
    }
    memset(inst->d.scratch_i, 0, sizeof inst->d.scratch_i);
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst)
{
    if (!inst->d.scratch_i[I_STEPPED]) initialize_estimate(inst); /* follows the inputs until the first step */
    publish(inst);
    return MODEL_OK;
}

/* The phasors' turn over the step (K > 0; estimator_turn_phasors): dr_i the change of the length read from the
 * readings of the last step to those arriving now (the states encoder_latency and one more steps back from the
 * prediction sp; 0 while the sensors still give their first sample), the turn's variance from s and P. -1 when the
 * model is undefined. */
static int quantization_turns(ModelInstance *inst, const CdprParams *p, const double s[NS], const double *P,
                              const double kappa[N], double h, int K, double sp[NS], double F[NS][NS],
                              double rho[N][NH])
{
    ModelData *d = &inst->d;
    double dr[N], var[N], L0[N], L1[N], b1[NS], b2[NS];
    int i, lat = (int)d->r[VR_ENCODER_LATENCY], now = age_of(d, lat), before = age_of(d, lat + 1);
    if (now == before) {
        for (i = 0; i < N; i++) dr[i] = 0.0;
    } else {
        if (back_states(inst, p, sp, now, before, b1, b2) != 0) return -1;
        cdpr_cable_lengths(p, b1, L0);
        cdpr_cable_lengths(p, b2, L1);
        for (i = 0; i < N; i++) dr[i] = kappa[i] * (L0[i] - L1[i]);
    }
    estimator_turn_variance(p, s, P, kappa, h, var);
    estimator_turn_phasors(d->r[VR_ENCODER_QUANTUM], K, d->r[VR_PHASE_DIFFUSION], dr, var, sp, F, rho);
    return 0;
}

/* The filter's step; returns -1 (the instance unchanged by the caller) when the model is undefined. */
static int filter_step(ModelInstance *inst, double h)
{
    ModelData *d = &inst->d;
    double *v = d->r, *P = cov(d);
    CdprParams p;
    double s[NS], sp[NS], st[NS], ft[NS], tau[N], F[NS][NS], FP[NS][NS], Q[NS][NS];
    double G[6][N], base[6], acc[6], zero[N], z[NZ_MAX], hz[NZ_MAX], ht[NZ_MAX], be[NS], bi[NS], bt[NS], bu[NS];
    double H[NZ_MAX][NS], PHt[NS][NZ_MAX], S[NZ_MAX * NZ_MAX], K[NS][NZ_MAX], nu[NZ_MAX], w[NZ_MAX];
    double Rm[NZ_MAX], L0[N], L1[N], phi[N], lat[NZ_MAX], QHt[NS][NZ_MAX], C[NS][NZ_MAX], KS[NS][NZ_MAX];
    double S0[NZ_MAX * NZ_MAX], kappa[N], eq[N], row[NS], rho[N][NH], *rec;
    double qa, qt, q2, qb, qq, nis, rest;
    long nsub;
    int i, j, k, nz = nz_of(v), le, li, attempt, nh = harmonics_of(v);
    nsub = fmu_substeps(inst, h, v[VR_INTEGRATOR_STEP]);
    if (nsub == 0) return -1;
    cdpr_params_cached(d, &p);
    memcpy(s, est(d), sizeof s);
    tensions_in(v, tau);
    stretch_factors(v, kappa);
    /* the history: this step's tensions and length, the newest record (the caller restores the instance when the
     * step fails) */
    d->scratch_i[I_HEAD] = (d->scratch_i[I_HEAD] + 1) % NSLOT;
    if (d->scratch_i[I_FILLED] < NSLOT) d->scratch_i[I_FILLED]++;
    rec = slot(d, d->scratch_i[I_HEAD]);
    memcpy(rec, tau, N * sizeof *rec);
    rec[N] = h;
    /* prediction and F (the dynamics' columns by forward differences; the bias constant) */
    if (predict_state(&p, s, tau, h, nsub, sp) != 0) return -1;
    memset(F, 0, sizeof F);
    /* the encoders' quantization errors: a first-order Markov process of variance q^2/12 whose correlation
     * over the step, phi = exp(-6 |dL| / q), has the initial slope of the autocorrelation of the quantization
     * error of a length moving by dL (the sawtooth's 1 - 6 d/q + 6 d^2/q^2): white while a cable moves more
     * than a count per step (the measured spectrum of the error during the move is white), constant while it
     * rests; e_q <- phi (e_q - (dL(s) - dL)): a reading stays within its count while its cable moves, its error
     * takes up the length change's deviation from the predicted one dL (the sawtooth's slope -1; times phi, the
     * flips' average when the phase within the count is unknown) */
    cdpr_cable_lengths(&p, s, L0);
    cdpr_cable_lengths(&p, sp, L1);
    qq = v[VR_ENCODER_QUANTUM] * v[VR_ENCODER_QUANTUM] / 12.0;
    rest = estimator_rest_share(nh);
    for (i = 0; i < N; i++) {
        /* the reading moves by kappa dL (a drum encoder reads the rest length; kappa = 1 exactly when rigid) */
        phi[i] = v[VR_ENCODER_QUANTUM] > 0.0 ? exp(-6.0 * fabs(kappa[i] * (L1[i] - L0[i])) / v[VR_ENCODER_QUANTUM])
                                             : 0.0;
        sp[NQ + i] = phi[i] * s[NQ + i];
        F[NQ + i][NQ + i] = phi[i];
    }
    for (j = 0; j < NQ; j++) {
        double dj = 1e-7 * (1.0 + fabs(s[j])), Ls[N], Lf[N];
        memcpy(st, s, sizeof st);
        st[j] += dj;
        if (predict_state(&p, st, tau, h, nsub, ft) != 0) return -1;
        for (i = 0; i < NQ; i++) F[i][j] = (ft[i] - sp[i]) / dj;
        cdpr_cable_lengths(&p, st, Ls);
        cdpr_cable_lengths(&p, ft, Lf);
        for (i = 0; i < N; i++) {
            /* the whole error takes up the deviation, e_q and the phasors each their share of the variance */
            double dev = kappa[i] * ((Lf[i] - Ls[i]) - (L1[i] - L0[i]));
            F[NQ + i][j] = -phi[i] * rest * dev / dj;
            for (k = 0; k < nh; k++)
                F[NP + 2 * (i * NH + k)][j] = -phi[i] * (6.0 / (PI * PI) / (double)((k + 1) * (k + 1))) * dev / dj;
        }
    }
    if (nh > 0 && quantization_turns(inst, &p, s, P, kappa, h, nh, sp, F, rho) != 0) return -1;
    /* Q: G = M^-1 J^T as the change of Xdd per unit tension; a tension error of tension_sigma held over the
     * step (h^4/4, h^3/2, h^2: the force noise's own sampling) and a white acceleration (h^3/3, h^2/2, h) */
    memset(zero, 0, sizeof zero);
    if (cdpr_forward_dynamics(&p, s, s + 6, zero, base) != 0) return -1;
    for (i = 0; i < N; i++) {
        double e[N];
        memset(e, 0, sizeof e);
        e[i] = 1.0;
        if (cdpr_forward_dynamics(&p, s, s + 6, e, acc) != 0) return -1;
        for (k = 0; k < 6; k++) G[k][i] = acc[k] - base[k];
    }
    memset(Q, 0, sizeof Q);
    q2 = v[VR_ACCEL_PROCESS_SIGMA] * v[VR_ACCEL_PROCESS_SIGMA];
    for (j = 0; j < 6; j++) {
        for (k = 0; k < 6; k++) {
            double g2 = 0.0;
            for (i = 0; i < N; i++) g2 += G[j][i] * G[k][i];
            qt = v[VR_TENSION_SIGMA] * v[VR_TENSION_SIGMA] * g2;
            qa = j == k ? q2 : 0.0;
            Q[j][k] = qt * h * h * h * h / 4.0 + qa * h * h * h / 3.0;
            Q[j][6 + k] = Q[6 + k][j] = qt * h * h * h / 2.0 + qa * h * h / 2.0;
            Q[6 + j][6 + k] = qt * h * h + qa * h;
        }
    }
    qb = v[VR_GYRO_BIAS_WALK_PSD] * h;
    for (k = 12; k < NQ; k++) Q[k][k] = qb;
    for (i = 0; i < N; i++) Q[NQ + i][NQ + i] = (1.0 - phi[i] * phi[i]) * qq * rest;
    for (i = 0; i < N; i++)
        for (k = 0; k < nh; k++) {
            int a = NP + 2 * (i * NH + k);
            Q[a][a] = Q[a + 1][a + 1] = (1.0 - rho[i][k] * rho[i][k]) * estimator_phasor_variance(v[VR_ENCODER_QUANTUM], k + 1);
        }
    /* P <- F P F^T + Q */
    for (i = 0; i < NS; i++)
        for (j = 0; j < NS; j++) {
            double t = 0.0;
            for (k = 0; k < NS; k++) t += F[i][k] * P[k * NS + j];
            FP[i][j] = t;
        }
    for (i = 0; i < NS; i++) { /* FP <- F P F^T + Q, row by row */
        for (j = 0; j < NS; j++) {
            double t = 0.0;
            for (k = 0; k < NS; k++) t += FP[i][k] * F[j][k];
            row[j] = t + Q[i][j];
        }
        memcpy(FP[i], row, sizeof row);
    }
    for (i = 0; i < NS; i++)
        for (j = 0; j < NS; j++) P[i * NS + j] = 0.5 * (FP[i][j] + FP[j][i]);
    /* the readings, what the prediction says they are (the states they were taken of: the model run backward over
     * the steps since) and H = dh_d/ds at the prediction (the bias and quantization columns do not reach the
     * dynamics: only the readings of the states back move) */
    for (i = 0; i < N; i++) z[i] = v[VRA_ENCODER_LENGTH[i]];
    for (k = 0; k < 3; k++) {
        z[N + k] = v[IN_GYRO[k]];
        z[N + 3 + k] = v[IN_ACCEL[k]];
    }
    le = age_of(d, (int)v[VR_ENCODER_LATENCY]);
    li = age_of(d, (int)v[VR_IMU_LATENCY]);
    estimator_reading_errors(sp, nh, eq);
    if (readings_of(inst, &p, sp, eq, kappa, le, li, nz, hz, be, bi) != 0) return -1;
    for (k = 0; k < nz; k++) nu[k] = z[k] - hz[k];
    for (j = 0; j < NP; j++) {
        double dj = 1e-7 * (1.0 + fabs(sp[j]));
        memcpy(st, sp, sizeof st);
        st[j] += dj;
        if (j < 12) {
            if (readings_of(inst, &p, st, eq, kappa, le, li, nz, ht, bt, bu) != 0) return -1;
        } else {
            double zi[NZ_MAX];
            memcpy(bt, be, sizeof bt);
            memcpy(bu, bi, sizeof bu);
            bt[j] += dj;
            bu[j] += dj;
            double et[N];
            estimator_reading_errors(st, nh, et);
            if (measure(&p, bt, et, kappa, record(d, le), nz, ht) != 0 ||
                measure(&p, bu, et, kappa, record(d, li), nz, zi) != 0)
                return -1;
            for (k = N; k < nz; k++) ht[k] = zi[k];
        }
        for (i = 0; i < nz; i++) H[i][j] = (ht[i] - hz[i]) / dj;
    }
    for (j = NP; j < NS; j++) /* the phasors' first components add to their encoder's reading */
        for (i = 0; i < nz; i++) H[i][j] = 0.0;
    for (i = 0; i < N; i++)
        for (k = 0; k < nh; k++) H[i][NP + 2 * (i * NH + k)] = 1.0;
    for (i = 0; i < N; i++) Rm[i] = v[VR_ENCODER_SIGMA] * v[VR_ENCODER_SIGMA];
    /* an elastic cable's reading through the load cell's tension: d(kappa L)/dT = -kappa L / (EA + T), its error
     * stretch_tension_sigma propagated (a white error: the load cell's offset is taken as noise) */
    for (i = 0; i < N; i++)
        if (v[VRA_STIFFNESS[i]] > 0.0) {
            double t = v[VRA_STRETCH_TENSION[i]] > 0.0 ? v[VRA_STRETCH_TENSION[i]] : 0.0;
            double g = kappa[i] * L1[i] / (v[VRA_STIFFNESS[i]] + t) * v[VR_STRETCH_TENSION_SIGMA];
            Rm[i] += g * g;
        }
    for (k = 0; k < 3; k++) {
        Rm[N + k] = v[VR_GYRO_SIGMA] * v[VR_GYRO_SIGMA];
        Rm[N + 3 + k] = v[VR_ACCEL_SIGMA] * v[VR_ACCEL_SIGMA];
    }
    /* a reading d samples old measures the state of d steps ago, whose error is the current one less the process
     * noise of the d steps since (estimated as d times this step's Q of the dynamic states; the quantization
     * errors are those of the readings now arriving): its covariance with the current error is (P - d Q) H^T,
     * and that of two readings d_i and d_j old is H_i (P - max(d_i, d_j) Q) H_j^T.
     * C = P H^T - d Q H^T, S = H P H^T - max(d_i, d_j) H Q H^T + Rm, K = C S^-1 (Cholesky); should S not be
     * positive definite (d Q, an estimate, larger than P allows), the readings are taken as current (d = 0) */
    for (i = 0; i < nz; i++) lat[i] = (double)(i < N ? le : li);
    for (attempt = 0; attempt < 2; attempt++) {
        if (attempt == 1)
            for (i = 0; i < nz; i++) lat[i] = 0.0;
        for (i = 0; i < NS; i++)
            for (j = 0; j < nz; j++) {
                double t = 0.0, u = 0.0;
                for (k = 0; k < NS; k++) t += P[i * NS + k] * H[j][k];
                if (i < NQ)
                    for (k = 0; k < NQ; k++) u += Q[i][k] * H[j][k];
                PHt[i][j] = t;
                QHt[i][j] = u;
                C[i][j] = t - lat[j] * u;
            }
        for (i = 0; i < nz; i++)
            for (j = 0; j < nz; j++) {
                double t = 0.0, u = 0.0;
                for (k = 0; k < NS; k++) {
                    t += H[i][k] * PHt[k][j];
                    u += H[i][k] * QHt[k][j];
                }
                S[i * nz + j] = t - (lat[i] > lat[j] ? lat[i] : lat[j]) * u + (i == j ? Rm[i] : 0.0);
            }
        for (i = 0; i < nz; i++)
            for (j = 0; j < i; j++) S[i * nz + j] = S[j * nz + i] = 0.5 * (S[i * nz + j] + S[j * nz + i]);
        memcpy(S0, S, sizeof S0);
        if (cdpr_cholesky(nz, S) == 0) break;
        if (attempt == 1) return -1;
    }
    for (i = 0; i < NS; i++) {
        for (k = 0; k < nz; k++) w[k] = C[i][k];
        cdpr_cholesky_solve(nz, S, w);
        for (k = 0; k < nz; k++) K[i][k] = w[k];
    }
    memcpy(w, nu, sizeof w);
    cdpr_cholesky_solve(nz, S, w);
    nis = 0.0;
    for (k = 0; k < nz; k++) nis += nu[k] * w[k];
    if (nis > v[VR_NIS_GATE] && d->scratch_i[I_IN_A_ROW] < (int)v[VR_NIS_GATE_STEPS]) {
        /* an outlier: the update is not applied, the estimate is the prediction (P is) */
        for (i = 0; i < NS; i++)
            if (!isfinite(sp[i])) return -1;
        for (i = 0; i < NS * NS; i++)
            if (!isfinite(P[i])) return -1;
        if (fabs(cos(sp[4])) < 1e-6) return -1;
        memcpy(est(d), sp, sizeof sp);
        d->scratch_r[0] = nis;
        d->scratch_i[I_INNOV_OK] = 0;
        if (d->scratch_i[I_REJECTED] < INT_MAX) d->scratch_i[I_REJECTED]++;
        d->scratch_i[I_IN_A_ROW]++;
        return 0;
    }
    if (nis <= v[VR_NIS_GATE]) d->scratch_i[I_IN_A_ROW] = 0; /* admitted over the gate: until one is within it */
    /* s <- s + K nu; P <- P - K C^T - C K^T + K S K^T (the Joseph form, (I - K H) P (I - K H)^T + K Rm K^T when
     * no reading is late: symmetric and positive semi-definite for any gain) */
    for (i = 0; i < NS; i++) {
        double t = 0.0;
        for (k = 0; k < nz; k++) t += K[i][k] * nu[k];
        st[i] = sp[i] + t;
    }
    for (i = 0; i < NS; i++)
        for (j = 0; j < nz; j++) {
            double t = 0.0;
            for (k = 0; k < nz; k++) t += K[i][k] * S0[k * nz + j];
            KS[i][j] = t;
        }
    for (i = 0; i < NS; i++)
        for (j = 0; j < NS; j++) {
            double t = P[i * NS + j];
            for (k = 0; k < nz; k++) t += -K[i][k] * C[j][k] - C[i][k] * K[j][k] + KS[i][k] * K[j][k];
            FP[i][j] = t;
        }
    for (i = 0; i < NS; i++)
        if (!isfinite(st[i])) return -1;
    estimator_keep_in_circle(v[VR_ENCODER_QUANTUM], nh, st);
    for (i = 0; i < NS; i++)
        for (j = 0; j < NS; j++) {
            double t = 0.5 * (FP[i][j] + FP[j][i]);
            if (!isfinite(t)) return -1;
            P[i * NS + j] = t;
        }
    if (fabs(cos(st[4])) < 1e-6) return -1;
    memcpy(est(d), st, sizeof st);
    d->scratch_r[0] = nis;
    d->scratch_i[I_INNOV_OK] = nis <= v[VR_NIS_MAX];
    return 0;
}

ModelStatus model_do_step(ModelInstance *inst, double h)
{
    {
        ModelData d0;
        memcpy(&d0, &inst->d, sizeof d0);
        if (!inst->d.scratch_i[I_INIT]) initialize_estimate(inst);
        inst->d.scratch_i[I_STEPPED] = 1;
        if (filter_step(inst, h) != 0) {
            memcpy(&inst->d, &d0, sizeof d0);
            fmu_log(inst, MODEL_DISCARD, "logStatusWarning", "fmi2DoStep: the filter's step from t = %.17g cannot be "
                    "taken (the Euler-angle singularity, a zero-length cable, a covariance that is no longer positive "
                    "definite, or a non-finite value); the state is unchanged", inst->d.time);
            return MODEL_DISCARD;
        }
    }
    publish(inst);
    return MODEL_OK;
}
