/*
 * cdpr_drive.c - the tension loop of one cable's winch drive (docs/drive.md): a sampled-data controller that
 * turns the commanded cable tension into the motor torque of the winch (fmus/winch/), at the communication
 * step. With r drum_radius, n gear_ratio, T_c the commanded and T the measured tension, w the drum speed
 * (positive paying out), Ldot the chord's length rate and I the tension error's integral:
 *   n tau = (1 + Kp) r T_c - Kp r T + Ki r I + Kd (r w - Ldot) - J Lddot / r - c w - Cf tanh(w / w_eps)
 * The first term holds the commanded tension (the drum torque that balances it), Kp and Ki feed the measured
 * error back, Kd damps the cable's stretch rate (r w - Ldot: rest length paid out faster than the chord grows),
 * J Lddot / r accelerates the drum (inertia J, drum side) with the chord, so that following the platform costs
 * no tension (Lddot: the backward difference of Ldot over the previous communication step, 0 before the first),
 * and the last two cancel the winch's modelled friction. At rest it is the winch's static balance
 * n tau = r T_c. I is integrated over each communication step by the rectangle rule from the inputs at the
 * step's start (a discrete-time integrator, as a drive's firmware sums it). The output is direct feedthrough
 * of all four inputs; the winch clips the torque to its limit.
 */
#include <math.h>

#include "fmu_instance.h"

/* The backward difference of the chord's rate over the previous communication step (0 before the first). */
static double chord_acceleration(const double *v) {
    return v[VR_PREVIOUS_STEP] > 0.0 ? (v[VR_CABLE_LENGTH_RATE] - v[VR_PREVIOUS_CABLE_LENGTH_RATE]) / v[VR_PREVIOUS_STEP]
                                     : 0.0;
}

static double drum_torque(const double *v) {
    double r = v[VR_DRUM_RADIUS], w = v[VR_DRUM_SPEED], kp = v[VR_TENSION_GAIN];
    return (1.0 + kp) * r * v[VR_TENSION_COMMAND] - kp * r * v[VR_TENSION]
           + v[VR_INTEGRAL_GAIN] * r * v[VR_TENSION_ERROR_INTEGRAL]
           + v[VR_STRETCH_DAMPING] * (r * w - v[VR_CABLE_LENGTH_RATE])
           - v[VR_INERTIA] * chord_acceleration(v) / r
           - v[VR_VISCOUS_FRICTION] * w - v[VR_COULOMB_FRICTION] * tanh(w / v[VR_COULOMB_SPEED]);
}

ModelStatus model_initialize(ModelInstance *inst) {
    double *v = inst->d.r;
    if (!fmu_check_parameter(inst, "drum_radius", v[VR_DRUM_RADIUS], 0.0, 1) ||
        !fmu_check_parameter(inst, "gear_ratio", v[VR_GEAR_RATIO], 0.0, 1) ||
        !fmu_check_parameter(inst, "viscous_friction", v[VR_VISCOUS_FRICTION], 0.0, 0) ||
        !fmu_check_parameter(inst, "coulomb_friction", v[VR_COULOMB_FRICTION], 0.0, 0) ||
        !fmu_check_parameter(inst, "coulomb_speed", v[VR_COULOMB_SPEED], 0.0, 1) ||
        !fmu_check_parameter(inst, "tension_gain", v[VR_TENSION_GAIN], 0.0, 0) ||
        !fmu_check_parameter(inst, "integral_gain", v[VR_INTEGRAL_GAIN], 0.0, 0) ||
        !fmu_check_parameter(inst, "stretch_damping", v[VR_STRETCH_DAMPING], 0.0, 0) ||
        !fmu_check_parameter(inst, "inertia", v[VR_INERTIA], 0.0, 0))
        return MODEL_ERROR;
    v[VR_TENSION_ERROR_INTEGRAL] = 0.0;
    v[VR_PREVIOUS_CABLE_LENGTH_RATE] = v[VR_CABLE_LENGTH_RATE];
    v[VR_PREVIOUS_STEP] = 0.0;
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst) {
    double *v = inst->d.r;
    double torque = drum_torque(v) / v[VR_GEAR_RATIO];
    if (!isfinite(torque)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "t = %g: the motor torque is not finite (tension_command = %g "
                "N, tension = %g N, drum_speed = %g rad/s, cable_length_rate = %g m/s)", inst->d.time,
                v[VR_TENSION_COMMAND], v[VR_TENSION], v[VR_DRUM_SPEED], v[VR_CABLE_LENGTH_RATE]);
        return MODEL_ERROR;
    }
    v[VR_MOTOR_TORQUE] = torque;
    v[VR_CHORD_ACCELERATION] = chord_acceleration(v);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    double *v = inst->d.r;
    double next = v[VR_TENSION_ERROR_INTEGRAL] + h * (v[VR_TENSION_COMMAND] - v[VR_TENSION]);
    if (!isfinite(next)) {
        fmu_log(inst, MODEL_DISCARD, "logStatusWarning", "fmi2DoStep: the tension error's integral from t = %.17g "
                "is not finite; the state is unchanged", inst->d.time);
        return MODEL_DISCARD;
    }
    v[VR_TENSION_ERROR_INTEGRAL] = next;
    v[VR_PREVIOUS_CABLE_LENGTH_RATE] = v[VR_CABLE_LENGTH_RATE];
    v[VR_PREVIOUS_STEP] = h;
    return MODEL_OK;
}
