/*
 * cdpr_sensors.c - the sensors of the CDPR (docs/sensing.md): winch encoders, an IMU at the platform's centre of
 * mass, load cells, from the plant's true state.
 *
 * A sample is taken at the end of every communication step (model_do_step, from the inputs then set: with the
 * Gauss-Seidel order plant, sensors, ... the plant's state at t + h) and at initialization (noise-free):
 *   encoder_length[i] = q round(L_i / q),  q = 2 pi drum_radius / encoder_counts_per_turn (q = 0: L_i),
 *       L_i = |a_i - p - R b_i| of the input pose (length_source 0) or the input cable_length[i] (1);
 *   gyro  = R^T E(theta) theta_dot + b_g + n_g,   accel = R^T (p'' + g e_z) + b_a + n_a,
 *       p'' from the rigid-body model (cdpr_forward_dynamics, the plant's own, under the applied tensions
 *       max(tension, 0)); n ~ N(0, noise_psd / h) per sample; b(0) ~ N(0, bias_sigma^2) per axis, and
 *       b <- b + sqrt(bias_walk_psd h) N(0, 1) every sample;
 *   load_cell[i] = max(tension_i, 0) + o_i + N(0, load_cell_noise^2), o_i ~ N(0, load_cell_offset_sigma^2).
 * Each group is read through a ring buffer of its latency (0..20 samples): its outputs are the sample that many
 * steps old (before that many steps have been taken: the first sample). The random numbers come from one
 * splitmix64 stream seeded by `seed`, drawn in a fixed order per sample, so a run is reproducible bit for bit.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "cdpr_model.h"
#include "cdpr_params.h"
#include "fmu_instance.h"

#define N CDPR_NCABLES
#define MAX_LATENCY 20
#define NSLOT (MAX_LATENCY + 1)
#define NMEAS (2 * N + 6) /* lengths, gyro (3), accel (3), load cells */
#define PI_ 3.14159265358979323846

/* scratch_i: [0] ring head (slot of the newest sample), [1] samples taken (capped at NSLOT)
 * scratch_r: [0] the RNG state (a uint64 in a double's bytes), [1..3] gyro bias, [4..6] accel bias,
 *            [7..7+N) load-cell offsets (N <= 8 fits MODEL_SCRATCH = 16 for the 4-cable build) */
typedef char sensors_scratch_fits[7 + N <= MODEL_SCRATCH ? 1 : -1];
typedef char sensors_buffer_fits[NSLOT * NMEAS <= N_PRIVATE_REAL_ALLOC ? 1 : -1];

static uint64_t rng_get(const ModelData *d)
{
    uint64_t s;
    memcpy(&s, &d->scratch_r[0], sizeof s);
    return s;
}

static void rng_put(ModelData *d, uint64_t s) { memcpy(&d->scratch_r[0], &s, sizeof s); }

/* splitmix64 (Steele, Lea, Flood 2014) */
static uint64_t splitmix(uint64_t *s)
{
    uint64_t z = (*s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* a standard normal number by Box-Muller from two uniforms in (0, 1] and [0, 1) */
static double normal(uint64_t *s)
{
    double u1 = ((double)(splitmix(s) >> 11) + 1.0) * (1.0 / 9007199254740992.0);
    double u2 = (double)(splitmix(s) >> 11) * (1.0 / 9007199254740992.0);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * PI_ * u2);
}

static void load_state(const double *v, double X[6], double Xd[6])
{
    static const unsigned int pose[6] = {VR_X, VR_Y, VR_Z, VR_ALPHA, VR_BETA, VR_GAMMA};
    static const unsigned int rate[6] = {VR_VX, VR_VY, VR_VZ, VR_DALPHA, VR_DBETA, VR_DGAMMA};
    int k;
    for (k = 0; k < 6; k++) {
        X[k] = v[pose[k]];
        Xd[k] = v[rate[k]];
    }
}

/* The noise-free measurements m (NMEAS) of the current inputs; -1 when the dynamics are undefined there. */
static int measure(ModelInstance *inst, double m[NMEAS])
{
    double *v = inst->d.r;
    CdprParams p;
    double X[6], Xd[6], tau[N], Xdd[6], R[3][3], E[3][3], w[3], f[3], q;
    int i, k;
    cdpr_params_cached(&inst->d, &p);
    load_state(v, X, Xd);
    for (i = 0; i < N; i++) tau[i] = v[VRA_TENSION[i]] > 0.0 ? v[VRA_TENSION[i]] : 0.0;
    if (v[VR_LENGTH_SOURCE] == 0.0) cdpr_cable_lengths(&p, X, m);
    else
        for (i = 0; i < N; i++) m[i] = v[VRA_CABLE_LENGTH[i]];
    q = v[VR_ENCODER_COUNTS_PER_TURN] > 0.0 ? 2.0 * PI_ * v[VR_DRUM_RADIUS] / v[VR_ENCODER_COUNTS_PER_TURN] : 0.0;
    if (q > 0.0)
        for (i = 0; i < N; i++) m[i] = q * floor(m[i] / q + 0.5);
    if (cdpr_forward_dynamics(&p, X, Xd, tau, Xdd) != 0) return -1;
    cdpr_rotation(X + 3, R);
    cdpr_euler_rate_matrix(X + 3, E);
    for (k = 0; k < 3; k++) w[k] = E[k][0] * Xd[3] + E[k][1] * Xd[4] + E[k][2] * Xd[5];
    f[0] = Xdd[0];
    f[1] = Xdd[1];
    f[2] = Xdd[2] + p.g;
    for (k = 0; k < 3; k++) {
        m[N + k] = R[0][k] * w[0] + R[1][k] * w[1] + R[2][k] * w[2];     /* R^T omega */
        m[N + 3 + k] = R[0][k] * f[0] + R[1][k] * f[1] + R[2][k] * f[2]; /* R^T (p'' + g e_z) */
    }
    for (i = 0; i < N; i++) m[N + 6 + i] = tau[i];
    for (k = 0; k < NMEAS; k++)
        if (!isfinite(m[k])) return -1;
    return 0;
}

static double *slot(ModelData *d, int k) { return &d->private_r[((k % NSLOT + NSLOT) % NSLOT) * NMEAS]; }

/* the outputs from the ring buffer: each group its latency old (at most the samples taken so far) */
static void publish(ModelInstance *inst)
{
    ModelData *d = &inst->d;
    double *v = d->r;
    int head = d->scratch_i[0], taken = d->scratch_i[1], k;
    int le = (int)v[VR_ENCODER_LATENCY], li = (int)v[VR_IMU_LATENCY], ll = (int)v[VR_LOAD_CELL_LATENCY];
    const double *me, *mi, *ml;
    static const unsigned int gyro[3] = {VR_GYRO_X, VR_GYRO_Y, VR_GYRO_Z};
    static const unsigned int accel[3] = {VR_ACCEL_X, VR_ACCEL_Y, VR_ACCEL_Z};
    le = le < taken - 1 ? le : taken - 1;
    li = li < taken - 1 ? li : taken - 1;
    ll = ll < taken - 1 ? ll : taken - 1;
    me = slot(d, head - le);
    mi = slot(d, head - li);
    ml = slot(d, head - ll);
    for (k = 0; k < N; k++) {
        v[VRA_ENCODER_LENGTH[k]] = me[k];
        v[VRA_LOAD_CELL[k]] = ml[N + 6 + k];
    }
    for (k = 0; k < 3; k++) {
        v[gyro[k]] = mi[N + k];
        v[accel[k]] = mi[N + 3 + k];
    }
}

ModelStatus model_initialize(ModelInstance *inst)
{
    CdprParams p;
    ModelData *d = &inst->d;
    double *v = d->r;
    uint64_t s;
    int k;
    static const char *const whole[3] = {"encoder_latency", "imu_latency", "load_cell_latency"};
    const unsigned int whole_vr[3] = {VR_ENCODER_LATENCY, VR_IMU_LATENCY, VR_LOAD_CELL_LATENCY};
    if (cdpr_params_check(inst, &p) != MODEL_OK) return MODEL_ERROR;
    if (!fmu_whole_number(v[VR_SEED], 0.0, 9007199254740992.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'seed' = %g must be a whole number in [0, 2^53]",
                v[VR_SEED]);
        return MODEL_ERROR;
    }
    if (v[VR_LENGTH_SOURCE] != 0.0 && v[VR_LENGTH_SOURCE] != 1.0) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'length_source' = %g must be 0 (from the pose) or 1 "
                "(the cable_length inputs)", v[VR_LENGTH_SOURCE]);
        return MODEL_ERROR;
    }
    for (k = 0; k < 3; k++) {
        if (!fmu_whole_number(v[whole_vr[k]], 0.0, MAX_LATENCY)) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter '%s' = %g must be a whole number of samples in "
                    "0..%d", whole[k], v[whole_vr[k]], MAX_LATENCY);
            return MODEL_ERROR;
        }
    }
    if (!fmu_check_parameter(inst, "drum_radius", v[VR_DRUM_RADIUS], 0.0, 1) ||
        !fmu_check_parameter(inst, "encoder_counts_per_turn", v[VR_ENCODER_COUNTS_PER_TURN], 0.0, 0) ||
        !fmu_check_parameter(inst, "gyro_noise_psd", v[VR_GYRO_NOISE_PSD], 0.0, 0) ||
        !fmu_check_parameter(inst, "gyro_bias_sigma", v[VR_GYRO_BIAS_SIGMA], 0.0, 0) ||
        !fmu_check_parameter(inst, "gyro_bias_walk_psd", v[VR_GYRO_BIAS_WALK_PSD], 0.0, 0) ||
        !fmu_check_parameter(inst, "accel_noise_psd", v[VR_ACCEL_NOISE_PSD], 0.0, 0) ||
        !fmu_check_parameter(inst, "accel_bias_sigma", v[VR_ACCEL_BIAS_SIGMA], 0.0, 0) ||
        !fmu_check_parameter(inst, "accel_bias_walk_psd", v[VR_ACCEL_BIAS_WALK_PSD], 0.0, 0) ||
        !fmu_check_parameter(inst, "load_cell_noise", v[VR_LOAD_CELL_NOISE], 0.0, 0) ||
        !fmu_check_parameter(inst, "load_cell_offset_sigma", v[VR_LOAD_CELL_OFFSET_SIGMA], 0.0, 0))
        return MODEL_ERROR;
    if (v[VR_ENCODER_COUNTS_PER_TURN] > 0.0 && !(2.0 * PI_ * v[VR_DRUM_RADIUS] / v[VR_ENCODER_COUNTS_PER_TURN] > 0.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameters 'drum_radius' = %g and 'encoder_counts_per_turn' = "
                "%g: the length of one count underflows", v[VR_DRUM_RADIUS], v[VR_ENCODER_COUNTS_PER_TURN]);
        return MODEL_ERROR;
    }
    /* the stream: the seed scrambled once, then the turn-on biases and offsets in a fixed order */
    s = (uint64_t)v[VR_SEED];
    (void)splitmix(&s);
    for (k = 0; k < 3; k++) d->scratch_r[1 + k] = v[VR_GYRO_BIAS_SIGMA] * normal(&s);
    for (k = 0; k < 3; k++) d->scratch_r[4 + k] = v[VR_ACCEL_BIAS_SIGMA] * normal(&s);
    for (k = 0; k < N; k++) d->scratch_r[7 + k] = v[VR_LOAD_CELL_OFFSET_SIGMA] * normal(&s);
    rng_put(d, s);
    d->scratch_i[0] = 0;
    d->scratch_i[1] = 0; /* the first sample is taken by model_update from the inputs then set */
    d->scratch_i[2] = 0;
    d->outputs_stale = 1;
    return MODEL_OK;
}

/* the sample of the current inputs, biases and offsets added, noise only when `noisy` (every sample but the
 * initial one) */
static int sample(ModelInstance *inst, double h, int noisy)
{
    ModelData *d = &inst->d;
    double *v = d->r, m[NMEAS];
    uint64_t s = rng_get(d);
    int k;
    if (measure(inst, m) != 0) return -1;
    if (noisy) {
        double rh = sqrt(h);
        for (k = 0; k < 3; k++) {
            d->scratch_r[1 + k] += sqrt(v[VR_GYRO_BIAS_WALK_PSD]) * rh * normal(&s);
            d->scratch_r[4 + k] += sqrt(v[VR_ACCEL_BIAS_WALK_PSD]) * rh * normal(&s);
        }
        for (k = 0; k < 3; k++) {
            m[N + k] += sqrt(v[VR_GYRO_NOISE_PSD]) / rh * normal(&s);
            m[N + 3 + k] += sqrt(v[VR_ACCEL_NOISE_PSD]) / rh * normal(&s);
        }
        for (k = 0; k < N; k++) m[N + 6 + k] += v[VR_LOAD_CELL_NOISE] * normal(&s);
    }
    for (k = 0; k < 3; k++) {
        m[N + k] += d->scratch_r[1 + k];
        m[N + 3 + k] += d->scratch_r[4 + k];
    }
    for (k = 0; k < N; k++) m[N + 6 + k] += d->scratch_r[7 + k];
    rng_put(d, s);
    if (d->scratch_i[1] > 0) d->scratch_i[0] = (d->scratch_i[0] + 1) % NSLOT;
    memcpy(slot(d, d->scratch_i[0]), m, sizeof m);
    if (d->scratch_i[1] < NSLOT) d->scratch_i[1]++;
    return 0;
}

ModelStatus model_update(ModelInstance *inst)
{
    ModelData *d = &inst->d;
    if (d->scratch_i[1] == 0 || d->scratch_i[2] == 0) {
        /* before the first step the outputs follow the inputs: the initial sample, noise-free, redone whenever
         * the inputs change (the master's initial propagation) */
        d->scratch_i[1] = 0;
        d->scratch_i[0] = 0;
        if (sample(inst, 1.0, 0) != 0) {
            fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: the inputs give no measurement (the Euler-angle "
                    "singularity cos(beta) = 0, a zero-length cable, or a non-finite value)", d->time);
            return MODEL_ERROR;
        }
    }
    publish(inst);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h)
{
    ModelData d0;
    memcpy(&d0, &inst->d, sizeof d0);
    inst->d.scratch_i[2] = 1; /* stepped: model_update no longer resamples */
    if (sample(inst, h, 1) != 0) {
        memcpy(&inst->d, &d0, sizeof d0);
        fmu_log(inst, MODEL_DISCARD, "logStatusWarning", "fmi2DoStep: the inputs at t = %.17g give no measurement "
                "(the Euler-angle singularity, a zero-length cable or a non-finite value); the state is unchanged",
                inst->d.time);
        return MODEL_DISCARD;
    }
    publish(inst);
    return MODEL_OK;
}
