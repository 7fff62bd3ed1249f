/* held_rk4.c - see held_rk4.h */
#include "held_rk4.h"

#include <math.h>
#include <string.h>

static void rk4_substep(HeldRate rate, const void *p, double u, const double *s, int nx, double dt, double *out) {
    double k1[HELD_RK4_MAX], k2[HELD_RK4_MAX], k3[HELD_RK4_MAX], k4[HELD_RK4_MAX], y[HELD_RK4_MAX];
    int k;
    rate(p, u, s, k1);
    for (k = 0; k < nx; k++) y[k] = s[k] + 0.5 * dt * k1[k];
    rate(p, u, y, k2);
    for (k = 0; k < nx; k++) y[k] = s[k] + 0.5 * dt * k2[k];
    rate(p, u, y, k3);
    for (k = 0; k < nx; k++) y[k] = s[k] + dt * k3[k];
    rate(p, u, y, k4);
    for (k = 0; k < nx; k++) out[k] = s[k] + dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);
}

ModelStatus held_rk4_step(ModelInstance *inst, const unsigned int *state_of, int nx, HeldRate rate,
                          const void *params, double input, double h, unsigned int integrator_step_vr,
                          const char *what) {
    double *v = inst->d.r;
    double s[HELD_RK4_MAX], next[HELD_RK4_MAX], dt;
    long n, step;
    int k;
    if (nx < 1 || nx > HELD_RK4_MAX) return MODEL_ERROR;
    n = fmu_substeps(inst, h, v[integrator_step_vr]);
    if (n == 0) return MODEL_DISCARD;
    dt = h / (double)n;
    for (k = 0; k < nx; k++) s[k] = v[state_of[k]];
    for (step = 0; step < n; step++) {
        rk4_substep(rate, params, input, s, nx, dt, next);
        for (k = 0; k < nx; k++) {
            if (!isfinite(next[k])) {
                fmu_log(inst, MODEL_DISCARD, "logStatusWarning", "fmi2DoStep: the step from t = %.17g gives a "
                        "non-finite %s state (input %g); the state is unchanged", inst->d.time, what, input);
                return MODEL_DISCARD;
            }
        }
        memcpy(s, next, (size_t)nx * sizeof s[0]);
    }
    for (k = 0; k < nx; k++) v[state_of[k]] = s[k];
    return MODEL_OK;
}
