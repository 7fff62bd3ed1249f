/*
 * fmu_core.c - the FMI-version-independent part of the FMU wrappers (see fmu_core.h).
 *
 * A misuse is answered with MODEL_ERROR (each wrapper maps it to its fmi2Error / fmi3Error) and one log line
 * "<fn>: <problem>"; the instance is left unchanged. No global mutable state: everything lives in the
 * instance. Nothing here depends on the FMI version (no FMI header is included).
 */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_core.h"

/* A copy of an instance's data, as an FMU state keeps it and as serialization writes it (no pointers). */
typedef struct {
    unsigned int magic;
    unsigned int size;
    char guid[64];     /* MODEL_GUID (FMI 2.0 guid, FMI 3.0 instantiationToken) */
    int type;          /* ModelInterface of the instance it was taken from: 1 Co-Simulation, 0 Model Exchange */
    int machine_state;
    ModelData d;
} SavedState;

static const char *type_name(int type) { return type == (int)MODEL_CS ? "Co-Simulation" : "Model Exchange"; }

/* ---------------------------------------------------------------- logging */

void fmu_log(const ModelInstance *inst, ModelStatus status, const char *category, const char *fmt, ...) {
    char msg[1024];
    va_list args;
    if (!inst) return;
    if (status == MODEL_OK && !inst->logging_on) return;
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

long fmu_substeps(const ModelInstance *inst, double h, double integrator_step) {
    const double max_substeps = 100000000.0;
    double substeps = ceil(h / integrator_step * (1.0 - 1e-12));
    if (substeps < 1.0) substeps = 1.0;
    if (substeps > max_substeps) {
        fmu_log(inst, MODEL_DISCARD, "logStatusWarning",
                "fmi2DoStep: h = %g would take more than %g RK4 steps of integrator_step = %g", h, max_substeps,
                integrator_step);
        return 0;
    }
    return (long)substeps;
}

int fmu_check_parameter(const ModelInstance *inst, const char *name, double v, double lo, int strict) {
    if (isfinite(v) && (strict ? v > lo : v >= lo)) return 1;
    fmu_log(inst, MODEL_ERROR, "logStatusError", "parameter '%s' = %g must be finite and %s %g", name, v,
            strict ? ">" : ">=", lo);
    return 0;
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

int fmu_core_is_type(ModelInstance *inst, const char *fn, ModelInterface type) {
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

void fmu_core_init(ModelInstance *inst, const FmuMachine *m, const char *name, ModelInterface type, int logging_on) {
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

ModelStatus fmu_core_setup_experiment(ModelInstance *inst, const char *fn, double start_time, int stop_time_defined,
                                     double stop_time) {
    if (!isfinite(start_time) || (stop_time_defined && (!isfinite(stop_time) || stop_time < start_time))) {
        FMU_ERROR(inst, "%s: invalid start time %g or stop time %g", fn, start_time, stop_time);
        return MODEL_ERROR;
    }
    inst->d.time = start_time;
    inst->stop_time = stop_time;
    inst->stop_time_defined = stop_time_defined ? 1 : 0;
    return MODEL_OK;
}

ModelStatus fmu_core_exit_initialization(ModelInstance *inst, const FmuMachine *m) {
    ModelStatus status = model_initialize(inst);
    if (status > MODEL_WARNING) return status; /* stays in InitializationMode: parameters can be corrected */
    inst->d.outputs_stale = 1;
    inst->machine_state = inst->type == MODEL_CS ? m->step : m->event;
    return status;
}

/* ---------------------------------------------------------------- variables */

ModelStatus fmu_core_refresh(ModelInstance *inst, const FmuMachine *m) {
    ModelStatus status;
    if (!inst->d.outputs_stale) return MODEL_OK;
    if (inst->machine_state == m->init || inst->machine_state == m->instantiated) {
        status = model_initialize(inst);
        if (status > MODEL_WARNING) return status;
    }
    status = model_update(inst);
    inst->d.derivatives_fresh = 0;
    if (status <= MODEL_WARNING) inst->d.outputs_stale = 0;
    return status;
}

ModelStatus fmu_core_refresh_derivatives(ModelInstance *inst, const FmuMachine *m) {
    ModelStatus status = fmu_core_refresh(inst, m), derivatives;
#if MODEL_HAS_ME
    if (status > MODEL_WARNING || inst->d.derivatives_fresh) return status;
    derivatives = model_derivatives(inst);
    if (derivatives <= MODEL_WARNING) inst->d.derivatives_fresh = 1;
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
    /* the header zeroed (the guid's tail); the data is copied byte for byte below, its padding too, so that
     * zeroing it first (a controller's state is some 95 kB) would only double the work of every save */
    memset(s, 0, offsetof(SavedState, d));
    s->magic = m->state_magic;
    s->size = (unsigned int)sizeof *s;
    strncpy(s->guid, MODEL_GUID, sizeof s->guid - 1);
    s->type = (int)inst->type;
    s->machine_state = inst->machine_state;
    memcpy(&s->d, &inst->d, sizeof s->d);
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
    if (!(s->machine_state & (inst->type == MODEL_CS ? m->cs_states : m->me_states)) ||
        (s->machine_state & (s->machine_state - 1)) != 0 || !isfinite(s->d.time)) {
        FMU_ERROR(inst, "%s: the FMU state is corrupt (machine state %d, time %g)", fn, s->machine_state, s->d.time);
        return 0;
    }
    return 1;
}

ModelStatus fmu_core_get_state(ModelInstance *inst, const FmuMachine *m, const char *fn, void **state) {
    SavedState *s;
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg)) return MODEL_ERROR;
#if MODEL_HAS_STATE_HOOK
    if (model_state_hook(inst, 0) > MODEL_WARNING) return MODEL_ERROR;
#endif
    s = (SavedState *)*state;
    if (!s) {
        s = (SavedState *)malloc(sizeof *s);
        if (!s) {
            FMU_ERROR(inst, "%s: out of memory", fn);
            return MODEL_ERROR;
        }
    } else if (!valid_saved(inst, m, fn, s)) {
        return MODEL_ERROR;
    }
    save(inst, m, s);
    *state = s;
    return MODEL_OK;
}

ModelStatus fmu_core_set_state(ModelInstance *inst, const FmuMachine *m, const char *fn, const void *state) {
    const SavedState *s = (const SavedState *)state;
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg) || !valid_saved(inst, m, fn, s)) return MODEL_ERROR;
#if MODEL_HAS_STATE_HOOK
    if (model_state_hook(inst, 1) > MODEL_WARNING) return MODEL_ERROR;
#endif
    inst->d = s->d;
    inst->d.cache_valid = 0; /* rebuilt from the restored parameters, never trusted from outside */
    inst->d.derivatives_fresh = 0;
    inst->machine_state = s->machine_state;
    return MODEL_OK;
}

ModelStatus fmu_core_free_state(ModelInstance *inst, const FmuMachine *m, const char *fn, void **state) {
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg)) return MODEL_ERROR;
    free(*state);
    *state = NULL;
    return MODEL_OK;
}

ModelStatus fmu_core_state_size(ModelInstance *inst, const FmuMachine *m, const char *fn, const void *state,
                               size_t *size) {
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg) || !fmu_core_not_null(inst, fn, size, 1, "size"))
        return MODEL_ERROR;
    *size = sizeof(SavedState);
    return MODEL_OK;
}

ModelStatus fmu_core_serialize(ModelInstance *inst, const FmuMachine *m, const char *fn, const void *state,
                              void *buffer, size_t size) {
    if (!fmu_core_not_null(inst, fn, state, 1, m->state_arg) ||
        !fmu_core_not_null(inst, fn, buffer, 1, "serializedState"))
        return MODEL_ERROR;
    if (size < sizeof(SavedState)) {
        FMU_ERROR(inst, "%s: buffer of %lu bytes, %lu needed", fn, (unsigned long)size,
                  (unsigned long)sizeof(SavedState));
        return MODEL_ERROR;
    }
    if (!valid_saved(inst, m, fn, (const SavedState *)state)) return MODEL_ERROR;
    memcpy(buffer, state, sizeof(SavedState));
    return MODEL_OK;
}

ModelStatus fmu_core_deserialize(ModelInstance *inst, const FmuMachine *m, const char *fn, const void *buffer,
                                size_t size, void **state) {
    SavedState tmp;
    if (!fmu_core_not_null(inst, fn, buffer, 1, "serializedState") ||
        !fmu_core_not_null(inst, fn, state, 1, m->state_arg))
        return MODEL_ERROR;
    if (size != sizeof(SavedState)) {
        FMU_ERROR(inst, "%s: %lu bytes given, %lu expected", fn, (unsigned long)size,
                  (unsigned long)sizeof(SavedState));
        return MODEL_ERROR;
    }
    memcpy(&tmp, buffer, sizeof tmp);
    if (!valid_saved(inst, m, fn, &tmp)) return MODEL_ERROR;
    if (!*state) {
        *state = malloc(sizeof(SavedState));
        if (!*state) {
            FMU_ERROR(inst, "%s: out of memory", fn);
            return MODEL_ERROR;
        }
    }
    memcpy(*state, &tmp, sizeof tmp);
    return MODEL_OK;
}

/* ---------------------------------------------------------------- Co-Simulation */

ModelStatus fmu_core_do_step(ModelInstance *inst, const FmuMachine *m, const char *fn, double t, double h) {
    ModelStatus status = MODEL_ERROR;
    double tol = 1e-9 * (1.0 + fabs(inst->d.time));
    if (!isfinite(t) || fabs(t - inst->d.time) > tol) {
        FMU_ERROR(inst, "%s: currentCommunicationPoint %.17g is not the FMU's time %.17g", fn, t, inst->d.time);
        return MODEL_ERROR;
    }
    if (!isfinite(h) || !(h > 0.0)) {
        FMU_ERROR(inst, "%s: communicationStepSize %g must be > 0", fn, h);
        return MODEL_ERROR;
    }
    if (inst->stop_time_defined && t + h > inst->stop_time + tol) {
        FMU_ERROR(inst, "%s: a step to %.17g passes the stop time %.17g", fn, t + h, inst->stop_time);
        return MODEL_ERROR;
    }
#if MODEL_HAS_CS
    status = model_do_step(inst, h);
#endif
    if (status <= MODEL_WARNING) {
        inst->d.time = t + h;
        inst->d.outputs_stale = 1;
    } else if (status == MODEL_DISCARD) {
        if (m->step_discarded) inst->machine_state = m->step_discarded; /* else a shorter step may be tried */
    } else {
        inst->machine_state = m->error;
    }
    return status;
}

/* ---------------------------------------------------------------- Model Exchange */

ModelStatus fmu_core_set_time(ModelInstance *inst, const char *fn, double time) {
    if (!isfinite(time)) {
        FMU_ERROR(inst, "%s: time %g is not finite", fn, time);
        return MODEL_ERROR;
    }
    inst->d.time = time;
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus fmu_core_set_states(ModelInstance *inst, const char *fn, const double x[]) {
    int k;
    for (k = 0; k < N_STATES; k++) {
        if (!isfinite(x[k])) {
            FMU_ERROR(inst, "%s: x[%lu] = %g is not finite", fn, (unsigned long)k, x[k]);
            return MODEL_ERROR;
        }
    }
    for (k = 0; k < N_STATES; k++) inst->d.r[STATE_VRS[k]] = x[k];
    inst->d.outputs_stale = 1;
    return MODEL_OK;
}

ModelStatus fmu_core_get_states(ModelInstance *inst, const FmuMachine *m, double out[]) {
    int k;
    ModelStatus status = fmu_core_refresh(inst, m);
    if (status > MODEL_WARNING) return status;
    for (k = 0; k < N_STATES; k++) out[k] = inst->d.r[STATE_VRS[k]];
    return MODEL_OK;
}

ModelStatus fmu_core_get_derivatives(ModelInstance *inst, const FmuMachine *m, double out[]) {
    int k;
    ModelStatus status = MODEL_ERROR;
#if MODEL_HAS_ME
    status = fmu_core_refresh_derivatives(inst, m);
#else
    (void)m;
#endif
    if (status > MODEL_WARNING) return status;
    for (k = 0; k < N_STATES; k++) out[k] = inst->d.r[DERIVATIVE_VRS[k]];
    return status;
}

void fmu_core_get_nominals(double out[]) {
    int k;
    for (k = 0; k < N_STATES; k++) out[k] = 1.0;
}
