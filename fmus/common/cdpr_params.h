/*
 * cdpr_params.h - read the shared model parameters (fmus/common/model_parameters.toml) of an FMU into a
 * CdprParams, and check them. Header-only because it uses the including FMU's generated value references.
 */
#ifndef CDPR_PARAMS_H
#define CDPR_PARAMS_H

#include <math.h>
#include <string.h>

#include "cdpr_linalg.h"
#include "cdpr_model.h"
#include "fmu_instance.h"

static inline void cdpr_params_load(const double *r, CdprParams *p) {
    /* the generated variable table and the compiled model agree on n (a plant generated for an n-cable robot
     * is compiled with -DCDPR_NCABLES=n; C99: a negative array size is a compile error) */
    typedef char cdpr_cables_match_the_table[sizeof VRA_ANCHOR / sizeof VRA_ANCHOR[0] == CDPR_NCABLES ? 1 : -1];
    int i, k;
    (void)sizeof(cdpr_cables_match_the_table);
    for (i = 0; i < CDPR_NCABLES; i++) {
        for (k = 0; k < 3; k++) {
            p->anchor[i][k] = r[VRA_ANCHOR[i][k]];
            p->attach[i][k] = r[VRA_ATTACH[i][k]];
        }
    }
    p->mass = r[VR_MASS];
    p->inertia[0][0] = r[VR_INERTIA_XX];
    p->inertia[1][1] = r[VR_INERTIA_YY];
    p->inertia[2][2] = r[VR_INERTIA_ZZ];
    p->inertia[0][1] = p->inertia[1][0] = r[VR_INERTIA_XY];
    p->inertia[0][2] = p->inertia[2][0] = r[VR_INERTIA_XZ];
    p->inertia[1][2] = p->inertia[2][1] = r[VR_INERTIA_YZ];
    p->g = r[VR_G];
    (void)cdpr_params_prepare(p); /* a singular inertia makes the dynamics fail (-1); checked below */
}

/* The instance's parameters as a CdprParams, derived fields included: from the instance's parameter cache
 * (ModelData.cache), which is refilled from d->r first when the wrapper marked it invalid. */
static inline void cdpr_params_cached(ModelData *d, CdprParams *p) {
    /* a CdprParams must fit the cache (C99: a negative array size is a compile error) */
    typedef char cdpr_params_fit_the_cache[sizeof(CdprParams) <= sizeof d->cache ? 1 : -1];
    (void)sizeof(cdpr_params_fit_the_cache);
    if (!d->cache_valid) {
        cdpr_params_load(d->r, p);
        memcpy(d->cache, p, sizeof *p);
        d->cache_valid = 1;
        return;
    }
    memcpy(p, d->cache, sizeof *p);
}

/* Load and check: mass > 0, inertia symmetric positive definite, g >= 0. Logs and returns MODEL_ERROR
 * naming the parameter when one is wrong. */
static inline ModelStatus cdpr_params_check(const ModelInstance *inst, CdprParams *p) {
    double w[3], V[9];
    cdpr_params_load(inst->d.r, p);
    if (!(p->mass > 0.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'mass' = %g must be > 0", p->mass);
        return MODEL_ERROR;
    }
    cdpr_symmetric_eigen(3, &p->inertia[0][0], w, V);
    if (!(w[0] > 0.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError",
                "parameters 'inertia.*': the inertia tensor must be positive definite (smallest eigenvalue %g)", w[0]);
        return MODEL_ERROR;
    }
    if (!(p->g >= 0.0)) {
        fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter 'g' = %g must be >= 0", p->g);
        return MODEL_ERROR;
    }
    return MODEL_OK;
}

#endif
