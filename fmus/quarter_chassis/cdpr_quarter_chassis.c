/*
 * cdpr_quarter_chassis.c - the chassis of a linear quarter-car (two-mass oscillator, docs/quarter_car.md): the
 * force side of the suspension's power bond.
 *
 * State (stored in the outputs of the same name): chassis position x and velocity v, the suspension's lower end
 * xw (the integral of the wheel velocity received), and the energy bookkeeping bond_work, dissipated [J]:
 *   F  = k (x - xw) + d (v - vw)        (suspension force on the wheel, upward; the chassis feels -F)
 *   m v' = -F,   x' = v,   xw' = vw,
 *   bond_work' = F vw                   (the power the chassis delivers to the wheel: its own F, the vw received)
 *   dissipated' = d (v - vw)^2
 * with m chassis_mass, k suspension_stiffness, d suspension_damping, vw the wheel_velocity input held over the
 * communication step. Energy: d/dt (m v^2 / 2 + k (x - xw)^2 / 2) = -bond_work' - dissipated'.
 * Co-Simulation integrates with fixed-step RK4 (the five states together), never longer than integrator_step,
 * ending exactly at t + h (held_rk4.c).
 */
#include <math.h>

#include "fmu_instance.h"
#include "held_rk4.h"

#define NX 5

static const unsigned int STATE_OF[NX] = {VR_CHASSIS_POSITION, VR_CHASSIS_VELOCITY, VR_WHEEL_POSITION_SEEN,
                                         VR_BOND_WORK, VR_DISSIPATED};

typedef struct {
    double m, k, d;
} ChassisParams;

static void load_params(const double *v, ChassisParams *p) {
    p->m = v[VR_CHASSIS_MASS];
    p->k = v[VR_SUSPENSION_STIFFNESS];
    p->d = v[VR_SUSPENSION_DAMPING];
}

static double force(const ChassisParams *p, double vw, const double s[NX]) {
    return p->k * (s[0] - s[2]) + p->d * (s[1] - vw);
}

/* ds = f(s) for s = [x, v, xw, bond_work, dissipated] under the held wheel velocity vw. */
static void rate(const void *params, double vw, const double *s, double *ds) {
    const ChassisParams *p = params;
    double f = force(p, vw, s), dv = s[1] - vw;
    ds[0] = s[1];
    ds[1] = -f / p->m;
    ds[2] = vw;
    ds[3] = f * vw;
    ds[4] = p->d * dv * dv;
}

ModelStatus model_initialize(ModelInstance *inst) {
    double *v = inst->d.r;
    if (!fmu_check_parameter(inst, "chassis_mass", v[VR_CHASSIS_MASS], 0.0, 1) ||
        !fmu_check_parameter(inst, "suspension_stiffness", v[VR_SUSPENSION_STIFFNESS], 0.0, 0) ||
        !fmu_check_parameter(inst, "suspension_damping", v[VR_SUSPENSION_DAMPING], 0.0, 0) ||
        !fmu_check_parameter(inst, "integrator_step", v[VR_INTEGRATOR_STEP], 0.0, 1))
        return MODEL_ERROR;
    if (!isfinite(v[VR_CHASSIS_POSITION_START]) || !isfinite(v[VR_CHASSIS_VELOCITY_START]) ||
        !isfinite(v[VR_WHEEL_POSITION_START])) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameters 'chassis_position_start' = %g, "
                "'chassis_velocity_start' = %g, 'wheel_position_start' = %g must be finite",
                v[VR_CHASSIS_POSITION_START], v[VR_CHASSIS_VELOCITY_START], v[VR_WHEEL_POSITION_START]);
        return MODEL_ERROR;
    }
    v[VR_CHASSIS_POSITION] = v[VR_CHASSIS_POSITION_START];
    v[VR_CHASSIS_VELOCITY] = v[VR_CHASSIS_VELOCITY_START];
    v[VR_WHEEL_POSITION_SEEN] = v[VR_WHEEL_POSITION_START];
    v[VR_BOND_WORK] = 0.0;
    v[VR_DISSIPATED] = 0.0;
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus model_update(ModelInstance *inst) {
    double *v = inst->d.r;
    ChassisParams p;
    double s[NX], stretch;
    int k;
    load_params(v, &p);
    for (k = 0; k < NX; k++) s[k] = v[STATE_OF[k]];
    stretch = s[0] - s[2];
    v[VR_SUSPENSION_FORCE] = force(&p, v[VR_WHEEL_VELOCITY], s);
    v[VR_ENERGY] = 0.5 * p.m * s[1] * s[1] + 0.5 * p.k * stretch * stretch;
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    ChassisParams p;
    load_params(inst->d.r, &p);
    return held_rk4_step(inst, STATE_OF, NX, rate, &p, inst->d.r[VR_WHEEL_VELOCITY], h, VR_INTEGRATOR_STEP,
                         "chassis");
}
