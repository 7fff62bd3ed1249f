/*
 * fmu_core.c - the FMI-version-independent part of the FMU wrappers (see fmu_core.h).
 *
 * A misuse is answered with fmi2Error (numerically fmi3Error) and one log line "<fn>: <problem>"; the
 * instance is left unchanged. No global mutable state: everything lives in the instance.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_core.h"

/* A copy of an instance's data, as an FMU state keeps it and as serialization writes it (no pointers). */
typedef struct {
    unsigned int magic;
    unsigned int size;
    char guid[64];     /* MODEL_GUID (FMI 2.0 guid, FMI 3.0 instantiationToken) */
    int type;          /* fmi2Type of the instance it was taken from: 1 Co-Simulation, 0 Model Exchange */
    int machine_state;
    ModelData d;
} SavedState;

static const char *type_name(int type) { return type == (int)fmi2CoSimulation ? "Co-Simulation" : "Model Exchange"; }

/* ---------------------------------------------------------------- logging */

void fmu_log(const ModelInstance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
    char msg[1024];
    va_list args;
    if (!inst) return;
    if (status == fmi2OK && !inst->logging_on) return;
    va_start(args, fmt);
    vsnprintf(msg, sizeof msg, fmt, args);
    va_end(args);
    fmu_wrapper_emit(inst, status, category, msg);
}

/* ---------------------------------------------------------------- state machine and argument checks */

const char *fmu_core_state_name(const FmuMachine *m, int state) {
    int k;
    for (k = 0; k < m->n_names; k++)
        if (state == 1 << k) return m->names[k];
    return "unknown";
}

int fmu_core_allowed(ModelInstance *inst, const FmuMachine *m, const char *fn, int mask) {
    if (!inst) return 0;
    if (!(inst->machine_state & mask)) {
        FMU_ERROR(inst, "%s: not allowed in state %s", fn, fmu_core_state_name(m, inst->machine_state));
        return 0;
    }
    return 1;
}

int fmu_core_not_null(ModelInstance *inst, const char *fn, const void *ptr, size_t n, const char *arg) {
    if (n > 0 && ptr == NULL) {
        FMU_ERROR(inst, "%s: argument '%s' is NULL", fn, arg);
        return 0;
    }
    return 1;
}

int fmu_core_is_type(ModelInstance *inst, const char *fn, fmi2Type type) {
    if (!inst) return 0;
    if (inst->type != type) {
        FMU_ERROR(inst, "%s: not available for a %s instance", fn, type_name((int)inst->type));
        return 0;
    }
    return 1;
}

int fmu_core_check_size(ModelInstance *inst, const char *fn, const void *ptr, size_t n, size_t expected) {
    if (!fmu_core_not_null(inst, fn, ptr, n, "array")) return 0;
    if (n != expected) {
        FMU_ERROR(inst, "%s: size %lu given, %lu expected", fn, (unsigned long)n, (unsigned long)expected);
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------- life cycle */

static void set_start_values(ModelData *d) {
    int k;
    memset(d, 0, sizeof *d);
    for (k = 0; k < N_REAL; k++) d->r[k] = REAL_VARS[k].start;
    for (k = 0; k < N_INTEGER; k++) d->i[k] = (int)INTEGER_VARS[k].start;
    for (k = 0; k < N_BOOLEAN; k++) d->b[k] = BOOLEAN_VARS[k].start != 0.0;
    d->outputs_stale = 1;
}

void fmu_core_init(ModelInstance *inst, const FmuMachine *m, const char *name, fmi2Type type, int logging_on) {
    strncpy(inst->name, name, sizeof inst->name - 1);
    inst->type = type;
    inst->logging_on = logging_on ? 1 : 0;
    inst->machine_state = m->instantiated;
    set_start_values(&inst->d);
}

void fmu_core_reset(ModelInstance *inst, const FmuMachine *m) {
    set_start_values(&inst->d);
    inst->stop_time_defined = 0;
    inst->machine_state = m->instantiated;
}

fmi2Status fmu_core_setup_experiment(ModelInstance *inst, const char *fn, double start_time, int stop_time_defined,
                                     double stop_time) {
    if (!isfinite(start_time) || (stop_time_defined && (!isfinite(stop_time) || stop_time < start_time))) {
        FMU_ERROR(inst, "%s: invalid start time %g or stop time %g", fn, start_time, stop_time);
        return fmi2Error;
    }
    inst->d.time = start_time;
    inst->stop_time = stop_time;
    inst->stop_time_defined = stop_time_defined ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmu_core_exit_initialization(ModelInstance *inst, const FmuMachine *m) {
    fmi2Status status = model_initialize(inst);
    if (status > fmi2Warning) return status; /* stays in InitializationMode: parameters can be corrected */
    inst->d.outputs_stale = 1;
    inst->machine_state = inst->type == fmi2CoSimulation ? m->step : m->event;
    return status;
}

/* ---------------------------------------------------------------- variables */

fmi2Status fmu_core_refresh(ModelInstance *inst, const FmuMachine *m) {
    fmi2Status status;
    if (!inst->d.outputs_stale) return fmi2OK;
    if (inst->machine_state == m->init || inst->machine_state == m->instantiated) {
        status = model_initialize(inst);
        if (status > fmi2Warning) return status;
    }
    status = model_update(inst);
    inst->d.derivatives_fresh = 0;
    if (status <= fmi2Warning) inst->d.outputs_stale = 0;
    return status;
}

fmi2Status fmu_core_refresh_derivatives(ModelInstance *inst, const FmuMachine *m) {
    fmi2Status status = fmu_core_refresh(inst, m), derivatives;
#if MODEL_HAS_ME
    if (status > fmi2Warning || inst->d.derivatives_fresh) return status;
    derivatives = model_derivatives(inst);
    if (derivatives <= fmi2Warning) inst->d.derivatives_fresh = 1;
    if (derivatives > status) status = derivatives;
#else
    (void)derivatives;
#endif
    return status;
}

int fmu_core_refuse_set(ModelInstance *inst, const FmuMachine *m, const char *fn, const VarInfo *var,
                        const double *value) {
    if (!fmu_core_settable(inst, m, var))
        FMU_ERROR(inst, "%s: variable '%s' cannot be set in state %s", fn, var->name,
                  fmu_core_state_name(m, inst->machine_state));
    else
        FMU_ERROR(inst, "%s: value %g for '%s' is not finite", fn, value ? *value : 0.0, var->name);
    return 0;
}

/* ---------------------------------------------------------------- FMU state */

static void save(const ModelInstance *inst, const FmuMachine *m, SavedState *s) {
    memset(s, 0, sizeof *s);
    s->magic = m->state_magic;
    s->size = (unsigned int)sizeof *s;
    strncpy(s->guid, MODEL_GUID, sizeof s->guid - 1);
    s->type = (int)inst->type;
    s->machine_state = inst->machine_state;
    s->d = inst->d;
}

/* Does this FMU state belong to this FMU and this interface type, and is it intact? */
static int valid_saved(ModelInstance *inst, const FmuMachine *m, const char *fn, const SavedState *s) {
    if (s->magic != m->state_magic || s->size != sizeof *s || strncmp(s->guid, MODEL_GUID, sizeof s->guid) != 0) {
        FMU_ERROR(inst, "%s: %s", fn, m->foreign_state);
        return 0;
    }
    if (s->type != (int)inst->type) {
        FMU_ERROR(inst, "%s: the FMU state was taken from a %s instance", fn, type_name(s->type));
        return 0;
    }
    /* A header can be intact over corrupt contents: a machine state that is not exactly one state of this
     * interface's state machine would leave the instance in none (every call refused, reset too) or in all. */
    if (!(s->machine_state & (inst->type == fmi2CoSimulation ? m->cs_states : m->me_states)) ||
        (s->machine_state & (s->machine_state - 1)) != 0 || !isfinite(s->d.time)) {
        FMU_ERROR(inst, "%s: the FMU state is corrupt (machine state %d, time %g)", fn, s->machine_state, s->d.time);
        return 0;
    }
    return 1;
}

fmi2Status fmu_core_get_state(ModelInstance *inst, const FmuMachine *m, const char *fn, void **state) {
    SavedState *s;
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg)) return fmi2Error;
    s = (SavedState *)*state;
    if (!s) {
        s = (SavedState *)malloc(sizeof *s);
        if (!s) {
            FMU_ERROR(inst, "%s: out of memory", fn);
            return fmi2Error;
        }
    } else if (!valid_saved(inst, m, fn, s)) {
        return fmi2Error;
    }
    save(inst, m, s);
    *state = s;
    return fmi2OK;
}

fmi2Status fmu_core_set_state(ModelInstance *inst, const FmuMachine *m, const char *fn, const void *state) {
    const SavedState *s = (const SavedState *)state;
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg) || !valid_saved(inst, m, fn, s)) return fmi2Error;
    inst->d = s->d;
    inst->d.cache_valid = 0; /* rebuilt from the restored parameters, never trusted from outside */
    inst->d.derivatives_fresh = 0;
    inst->machine_state = s->machine_state;
    return fmi2OK;
}

fmi2Status fmu_core_free_state(ModelInstance *inst, const FmuMachine *m, const char *fn, void **state) {
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg)) return fmi2Error;
    free(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmu_core_state_size(ModelInstance *inst, const FmuMachine *m, const char *fn, const void *state,
                               size_t *size) {
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg) || !fmu_core_not_null(inst, fn, size, 1, "size"))
        return fmi2Error;
    *size = sizeof(SavedState);
    return fmi2OK;
}

fmi2Status fmu_core_serialize(ModelInstance *inst, const FmuMachine *m, const char *fn, const void *state,
                              void *buffer, size_t size) {
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg) ||
        !fmu_core_not_null(inst, fn, buffer, 1, "serializedState"))
        return fmi2Error;
    if (size < sizeof(SavedState)) {
        FMU_ERROR(inst, "%s: buffer of %lu bytes, %lu needed", fn, (unsigned long)size,
                  (unsigned long)sizeof(SavedState));
        return fmi2Error;
    }
    if (!valid_saved(inst, m, fn, (const SavedState *)state)) return fmi2Error;
    memcpy(buffer, state, sizeof(SavedState));
    return fmi2OK;
}

fmi2Status fmu_core_deserialize(ModelInstance *inst, const FmuMachine *m, const char *fn, const void *buffer,
                                size_t size, void **state) {
    SavedState tmp;
    if (!fmu_core_not_null(inst, fn, buffer, 1, "serializedState") ||
        !fmu_core_not_null(inst, fn, state, 1, m->state_arg))
        return fmi2Error;
    if (size != sizeof(SavedState)) {
        FMU_ERROR(inst, "%s: %lu bytes given, %lu expected", fn, (unsigned long)size,
                  (unsigned long)sizeof(SavedState));
        return fmi2Error;
    }
    memcpy(&tmp, buffer, sizeof tmp);
    if (!valid_saved(inst, m, fn, &tmp)) return fmi2Error;
    if (!*state) {
        *state = malloc(sizeof(SavedState));
        if (!*state) {
            FMU_ERROR(inst, "%s: out of memory", fn);
            return fmi2Error;
        }
    }
    memcpy(*state, &tmp, sizeof tmp);
    return fmi2OK;
}

/* ---------------------------------------------------------------- Co-Simulation */

fmi2Status fmu_core_do_step(ModelInstance *inst, const FmuMachine *m, const char *fn, double t, double h) {
    fmi2Status status = fmi2Error;
    double tol = 1e-9 * (1.0 + fabs(inst->d.time));
    if (!isfinite(t) || fabs(t - inst->d.time) > tol) {
        FMU_ERROR(inst, "%s: currentCommunicationPoint %.17g is not the FMU's time %.17g", fn, t, inst->d.time);
        return fmi2Error;
    }
    if (!isfinite(h) || !(h > 0.0)) {
        FMU_ERROR(inst, "%s: communicationStepSize %g must be > 0", fn, h);
        return fmi2Error;
    }
    if (inst->stop_time_defined && t + h > inst->stop_time + tol) {
        FMU_ERROR(inst, "%s: a step to %.17g passes the stop time %.17g", fn, t + h, inst->stop_time);
        return fmi2Error;
    }
#if MODEL_HAS_CS
    status = model_do_step(inst, h);
#endif
    if (status <= fmi2Warning) {
        inst->d.time = t + h;
        inst->d.outputs_stale = 1;
    } else if (status == fmi2Discard) {
        if (m->step_discarded) inst->machine_state = m->step_discarded; /* else a shorter step may be tried */
    } else {
        inst->machine_state = m->error;
    }
    return status;
}

/* ---------------------------------------------------------------- Model Exchange */

fmi2Status fmu_core_set_time(ModelInstance *inst, const char *fn, double time) {
    if (!isfinite(time)) {
        FMU_ERROR(inst, "%s: time %g is not finite", fn, time);
        return fmi2Error;
    }
    inst->d.time = time;
    inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmu_core_set_states(ModelInstance *inst, const char *fn, const double x[]) {
    int k;
    for (k = 0; k < N_STATES; k++) {
        if (!isfinite(x[k])) {
            FMU_ERROR(inst, "%s: x[%lu] = %g is not finite", fn, (unsigned long)k, x[k]);
            return fmi2Error;
        }
    }
    for (k = 0; k < N_STATES; k++) inst->d.r[STATE_VRS[k]] = x[k];
    inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmu_core_get_states(ModelInstance *inst, const FmuMachine *m, double out[]) {
    int k;
    fmi2Status status = fmu_core_refresh(inst, m);
    if (status > fmi2Warning) return status;
    for (k = 0; k < N_STATES; k++) out[k] = inst->d.r[STATE_VRS[k]];
    return fmi2OK;
}

fmi2Status fmu_core_get_derivatives(ModelInstance *inst, const FmuMachine *m, double out[]) {
    int k;
    fmi2Status status = fmi2Error;
#if MODEL_HAS_ME
    status = fmu_core_refresh_derivatives(inst, m);
#else
    (void)m;
#endif
    if (status > fmi2Warning) return status;
    for (k = 0; k < N_STATES; k++) out[k] = inst->d.r[DERIVATIVE_VRS[k]];
    return status;
}

void fmu_core_get_nominals(double out[]) {
    int k;
    for (k = 0; k < N_STATES; k++) out[k] = 1.0;
}
