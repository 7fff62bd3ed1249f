/*
 * cdpr_winch.c - the winch drive of one cable: drum, gearbox and servo motor on one rigid shaft (docs/winch.md).
 *
 * State (stored in the outputs of the same name): drum angle theta [rad] and speed w [rad/s], both positive
 * paying cable out, 0 at initialization; the energy bookkeeping motor_work, friction_loss and bond_work [J], 0
 * there too.
 *   J w' = r T - n tau - c w - Cf tanh(w / w_eps),   J = n^2 J_motor + J_drum,
 *   motor_work'    = -n tau w                     (applied torque times the motor speed -n w, reeling in > 0)
 *   friction_loss' = (c w + Cf tanh(w / w_eps)) w  (>= 0)
 *   bond_work'     = T r w                         (the tension received times the own rest_length_rate: the
 *                                                   power the cable delivers into the winch; paying out under
 *                                                   tension > 0, reeling in against it < 0)
 * bond_work is a fifth state of the same RK4 (its stages' w, the held T): the winch's own side of the cable's
 * power bond (the plant integrates its side, docs/winch.md "Power bonds"). It feeds nothing back, so the other
 * four states are computed exactly as without it.
 * with r drum_radius, n gear_ratio, c viscous_friction, Cf coulomb_friction, w_eps coulomb_speed, T the
 * tension input and tau = clamp(motor_torque, -torque_max, torque_max) (saturated: |motor_torque| > torque_max).
 * Outputs: rest_length = rest_length_start + r theta, rest_length_rate = r w.
 * The Coulomb friction's sign is smoothed by tanh: a discontinuous sign(w) makes the right-hand side jump at
 * w = 0, where a fixed-step integrator then chatters (w flips sign every substep near rest, each flip
 * dissipating a spurious amount) and the RK4 stages straddle the jump, so the energy balance no longer closes
 * to the integrator's order.
 * Co-Simulation integrates with fixed-step RK4 (the four states together), never longer than integrator_step,
 * ending exactly at t + h, the inputs held over the communication step (zero-order hold), as the plant does.
 *
 * The brake (input brake in [0, 1], the fraction applied; parameter brake_torque B, at the drum): a dry friction
 * of at most Bb = brake * B N m, stick-slip (Karnopp). While the drum is at rest (w = 0) and the torque on it,
 * |r T - n tau|, is at most Bb, it stays at rest exactly (a substep changes nothing: the drum is held). Else it
 * slips with the brake's torque -Bb sgn added to the friction, sgn the sign of w (of the torque at breakaway)
 * held over the substep; a substep at whose end w has changed sign ends at rest (w = 0, the kinetic energy
 * 0.5 J w^2 it had added to friction_loss: the brake took it). A brake outside [0, 1] is not taken (discard). friction_loss includes the brake's dissipation
 * Bb |w|, so the energy balance is the one without the brake. brake = 0: every operation as without it.
 */
#include <math.h>
#include <string.h>

#include "fmu_instance.h"

#define NX 5

static const unsigned int STATE_OF[NX] = {VR_DRUM_ANGLE, VR_DRUM_SPEED, VR_MOTOR_WORK, VR_FRICTION_LOSS,
                                         VR_BOND_WORK};

typedef struct {
    double r, n, J, c, cf, w_eps, brake; /* brake: the applied brake's torque sign(w) * Bb over a slipping substep */
} WinchParams;

static void load_params(const double *v, WinchParams *p) {
    p->r = v[VR_DRUM_RADIUS];
    p->n = v[VR_GEAR_RATIO];
    p->J = p->n * p->n * v[VR_MOTOR_INERTIA] + v[VR_DRUM_INERTIA];
    p->c = v[VR_VISCOUS_FRICTION];
    p->cf = v[VR_COULOMB_FRICTION];
    p->w_eps = v[VR_COULOMB_SPEED];
    p->brake = 0.0;
}

/* motor_torque clipped to [-torque_max, torque_max] (NaN cannot reach here: the wrapper refuses it). */
static double applied_torque(const double *v, int *saturated) {
    double tau = v[VR_MOTOR_TORQUE], limit = v[VR_TORQUE_MAX];
    *saturated = fabs(tau) > limit;
    return tau > limit ? limit : tau < -limit ? -limit : tau;
}

/* ds = f(s) for the state s = [theta, w, motor_work, friction_loss, bond_work] under tension T and applied
 * torque tau. */
static void rate(const WinchParams *p, double T, double tau, const double s[NX], double ds[NX]) {
    double w = s[1];
    double friction = p->c * w + p->cf * tanh(w / p->w_eps);
    if (p->brake != 0.0) friction += p->brake;
    ds[0] = w;
    ds[1] = (p->r * T - p->n * tau - friction) / p->J;
    ds[2] = -p->n * tau * w;
    ds[3] = friction * w;
    ds[4] = T * p->r * w;
}

static void rk4_step(const WinchParams *p, double T, double tau, const double s[NX], double dt, double out[NX]) {
    double k1[NX], k2[NX], k3[NX], k4[NX], y[NX];
    int k;
    rate(p, T, tau, s, k1);
    for (k = 0; k < NX; k++) y[k] = s[k] + 0.5 * dt * k1[k];
    rate(p, T, tau, y, k2);
    for (k = 0; k < NX; k++) y[k] = s[k] + 0.5 * dt * k2[k];
    rate(p, T, tau, y, k3);
    for (k = 0; k < NX; k++) y[k] = s[k] + dt * k3[k];
    rate(p, T, tau, y, k4);
    for (k = 0; k < NX; k++) out[k] = s[k] + dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);
}

ModelStatus model_initialize(ModelInstance *inst) {
    double *v = inst->d.r;
    WinchParams p;
    double stiffness;
    int k;
    if (!fmu_check_parameter(inst, "drum_radius", v[VR_DRUM_RADIUS], 0.0, 1) ||
        !fmu_check_parameter(inst, "gear_ratio", v[VR_GEAR_RATIO], 0.0, 1) ||
        !fmu_check_parameter(inst, "motor_inertia", v[VR_MOTOR_INERTIA], 0.0, 0) ||
        !fmu_check_parameter(inst, "drum_inertia", v[VR_DRUM_INERTIA], 0.0, 0) ||
        !fmu_check_parameter(inst, "viscous_friction", v[VR_VISCOUS_FRICTION], 0.0, 0) ||
        !fmu_check_parameter(inst, "coulomb_friction", v[VR_COULOMB_FRICTION], 0.0, 0) ||
        !fmu_check_parameter(inst, "coulomb_speed", v[VR_COULOMB_SPEED], 0.0, 1) ||
        !fmu_check_parameter(inst, "torque_max", v[VR_TORQUE_MAX], 0.0, 1) ||
        !fmu_check_parameter(inst, "rest_length_start", v[VR_REST_LENGTH_START], 0.0, 1) ||
        !fmu_check_parameter(inst, "integrator_step", v[VR_INTEGRATOR_STEP], 0.0, 1) ||
        !fmu_check_parameter(inst, "brake_torque", v[VR_BRAKE_TORQUE], 0.0, 0))
        return MODEL_ERROR;
    load_params(v, &p);
    if (!(p.J > 0.0) || !isfinite(p.J)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameters 'motor_inertia' = %g and 'drum_inertia' = %g: the "
                "inertia gear_ratio^2 * motor_inertia + drum_inertia = %g must be finite and > 0",
                v[VR_MOTOR_INERTIA], v[VR_DRUM_INERTIA], p.J);
        return MODEL_ERROR;
    }
    /* the largest |eigenvalue| of the linearized speed dynamics (at w = 0, where tanh is steepest) times the
     * RK4 step: beyond about 2.78 RK4 is unstable there (docs/winch.md) */
    stiffness = (p.c + p.cf / p.w_eps) / p.J * v[VR_INTEGRATOR_STEP];
    if (stiffness > 2.5)
        fmu_log(inst, MODEL_WARNING, "logStatusWarning", "(viscous_friction + coulomb_friction / coulomb_speed) / J "
                "* integrator_step = %g > 2.5: RK4 may be unstable near drum_speed = 0; reduce integrator_step or "
                "raise coulomb_speed", stiffness);
    for (k = 0; k < NX; k++) v[STATE_OF[k]] = 0.0;
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst) {
    double *v = inst->d.r;
    int saturated;
    v[VR_APPLIED_TORQUE] = applied_torque(v, &saturated);
    inst->d.b[VR_SATURATED] = saturated;
    v[VR_REST_LENGTH] = v[VR_REST_LENGTH_START] + v[VR_DRUM_RADIUS] * v[VR_DRUM_ANGLE];
    v[VR_REST_LENGTH_RATE] = v[VR_DRUM_RADIUS] * v[VR_DRUM_SPEED];
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    double *v = inst->d.r;
    WinchParams p;
    double s[NX], next[NX], tau, T = v[VR_TENSION], brake;
    double dt;
    long n, step;
    int k, saturated;
    n = fmu_substeps(inst, h, v[VR_INTEGRATOR_STEP]);
    if (n == 0) return MODEL_DISCARD;
    dt = h / (double)n;
    load_params(v, &p);
    tau = applied_torque(v, &saturated);
    for (k = 0; k < NX; k++) s[k] = v[STATE_OF[k]];
    brake = v[VR_BRAKE] * v[VR_BRAKE_TORQUE];
    if (!(v[VR_BRAKE] >= 0.0 && v[VR_BRAKE] <= 1.0)) {
        fmu_log(inst, MODEL_DISCARD, "logStatusWarning", "fmi2DoStep: the step from t = %.17g: input 'brake' = %g "
                "must be in [0, 1]; the state is unchanged", inst->d.time, v[VR_BRAKE]);
        return MODEL_DISCARD;
    }
    for (step = 0; step < n; step++) {
        double sgn = 0.0;
        if (brake > 0.0) {
            double drive = p.r * T - p.n * tau;
            if (s[1] == 0.0 && fabs(drive) <= brake) continue; /* stuck: held, nothing changes */
            sgn = s[1] > 0.0 ? 1.0 : s[1] < 0.0 ? -1.0 : drive > 0.0 ? 1.0 : -1.0;
            p.brake = sgn * brake;
        }
        rk4_step(&p, T, tau, s, dt, next);
        if (sgn != 0.0 && next[1] * sgn <= 0.0) { /* it stopped within the substep: held from here */
            next[3] += 0.5 * p.J * next[1] * next[1];
            next[1] = 0.0;
        }
        for (k = 0; k < NX; k++) {
            if (!isfinite(next[k])) {
                fmu_log(inst, MODEL_DISCARD, "logStatusWarning",
                        "fmi2DoStep: the step from t = %.17g gives a non-finite drum state (tension = %g N, "
                        "motor_torque = %g N m); the state is unchanged", inst->d.time, T, v[VR_MOTOR_TORQUE]);
                return MODEL_DISCARD;
            }
        }
        memcpy(s, next, sizeof s);
    }
    if (!isfinite(v[VR_REST_LENGTH_START] + p.r * s[0]) || !isfinite(p.r * s[1])) {
        fmu_log(inst, MODEL_DISCARD, "logStatusWarning", "fmi2DoStep: the step from t = %.17g gives a non-finite "
                "rest length; the state is unchanged", inst->d.time);
        return MODEL_DISCARD;
    }
    for (k = 0; k < NX; k++) v[STATE_OF[k]] = s[k];
    return MODEL_OK;
}
