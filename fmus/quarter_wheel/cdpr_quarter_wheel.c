/*
 * cdpr_quarter_wheel.c - the wheel of a linear quarter-car (two-mass oscillator, docs/quarter_car.md): the
 * velocity side of the suspension's power bond.
 *
 * State (stored in the outputs of the same name): wheel position x and velocity v, and the energy bookkeeping
 * bond_work, dissipated [J]:
 *   m v' = F - k x - d v,   x' = v,
 *   bond_work' = F v       (the power received from the chassis: the F received, its own v)
 *   dissipated' = d v^2
 * with m wheel_mass, k tire_stiffness, d tire_damping, F the suspension_force input held over the
 * communication step. Energy: d/dt (m v^2 / 2 + k x^2 / 2) = bond_work' - dissipated'.
 * Co-Simulation integrates with fixed-step RK4 (the four states together), never longer than integrator_step,
 * ending exactly at t + h (held_rk4.c).
 */
#include <math.h>

#include "fmu_instance.h"
#include "held_rk4.h"

#define NX 4

static const unsigned int STATE_OF[NX] = {VR_WHEEL_POSITION, VR_WHEEL_VELOCITY, VR_BOND_WORK, VR_DISSIPATED};

typedef struct {
    double m, k, d;
} WheelParams;

static void load_params(const double *v, WheelParams *p) {
    p->m = v[VR_WHEEL_MASS];
    p->k = v[VR_TIRE_STIFFNESS];
    p->d = v[VR_TIRE_DAMPING];
}

/* ds = f(s) for s = [x, v, bond_work, dissipated] under the held suspension force f. */
static void rate(const void *params, double f, const double *s, double *ds) {
    const WheelParams *p = params;
    ds[0] = s[1];
    ds[1] = (f - p->k * s[0] - p->d * s[1]) / p->m;
    ds[2] = f * s[1];
    ds[3] = p->d * s[1] * s[1];
}

ModelStatus model_initialize(ModelInstance *inst) {
    double *v = inst->d.r;
    if (!fmu_check_parameter(inst, "wheel_mass", v[VR_WHEEL_MASS], 0.0, 1) ||
        !fmu_check_parameter(inst, "tire_stiffness", v[VR_TIRE_STIFFNESS], 0.0, 0) ||
        !fmu_check_parameter(inst, "tire_damping", v[VR_TIRE_DAMPING], 0.0, 0) ||
        !fmu_check_parameter(inst, "integrator_step", v[VR_INTEGRATOR_STEP], 0.0, 1))
        return MODEL_ERROR;
    if (!isfinite(v[VR_WHEEL_POSITION_START]) || !isfinite(v[VR_WHEEL_VELOCITY_START])) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameters 'wheel_position_start' = %g and "
                "'wheel_velocity_start' = %g must be finite", v[VR_WHEEL_POSITION_START],
                v[VR_WHEEL_VELOCITY_START]);
        return MODEL_ERROR;
    }
    v[VR_WHEEL_POSITION] = v[VR_WHEEL_POSITION_START];
    v[VR_WHEEL_VELOCITY] = v[VR_WHEEL_VELOCITY_START];
    v[VR_BOND_WORK] = 0.0;
    v[VR_DISSIPATED] = 0.0;
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst) {
    double *v = inst->d.r;
    double x = v[VR_WHEEL_POSITION], w = v[VR_WHEEL_VELOCITY];
    v[VR_ENERGY] = 0.5 * v[VR_WHEEL_MASS] * w * w + 0.5 * v[VR_TIRE_STIFFNESS] * x * x;
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    WheelParams p;
    load_params(inst->d.r, &p);
    return held_rk4_step(inst, STATE_OF, NX, rate, &p, inst->d.r[VR_SUSPENSION_FORCE], h, VR_INTEGRATOR_STEP,
                         "wheel");
}
