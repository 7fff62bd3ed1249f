/*
 * held_rk4.h - one communication step of a small ODE whose single input is held over the step: fixed-step RK4
 * in equal substeps of at most integrator_step (the quarter-car FMUs, fmus/quarter_chassis, fmus/quarter_wheel).
 */
#ifndef HELD_RK4_H
#define HELD_RK4_H

#include "fmu_instance.h"

/* the most states held_rk4_step integrates */
#define HELD_RK4_MAX 8

/* ds = f(s) for the model's parameters and the held input */
typedef void (*HeldRate)(const void *params, double input, const double *s, double *ds);

/* Advance the nx states stored at Real value references state_of[0 .. nx-1] by h: RK4 substeps no longer than
 * the value at integrator_step_vr, the input held. MODEL_DISCARD (logged, naming `what` and the input, the state
 * unchanged) when a substep gives a non-finite state or the step needs too many substeps; else MODEL_OK. */
ModelStatus held_rk4_step(ModelInstance *inst, const unsigned int *state_of, int nx, HeldRate rate,
                          const void *params, double input, double h, unsigned int integrator_step_vr,
                          const char *what);

#endif
