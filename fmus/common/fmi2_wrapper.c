/*
 * fmi2_wrapper.c - the one FMI 2.0 wrapper shared by every FMU of cdpr-cosim.
 *
 * It implements the whole FMI 2.0 API (Co-Simulation and Model Exchange) on top of the few model_*
 * functions of fmu_instance.h and the variable tables of the generated model_vars.h: the state machine
 * (which function is allowed in which state), argument checks, logging, generic get/set with per-variable
 * causality and variability rules, FMU state copies and serialization (plain bytes, no pointers).
 * A misuse is answered with fmi2Error and a log line naming the problem; the instance is left unchanged.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_instance.h"

/* the states of the FMI 2.0 state machine, as bits so that a function's allowed states are a mask */
enum {
    MS_INSTANTIATED = 1 << 0,
    MS_INIT = 1 << 1,
    MS_STEP_COMPLETE = 1 << 2,
    MS_STEP_FAILED = 1 << 3,
    MS_EVENT = 1 << 4,
    MS_CONTINUOUS = 1 << 5,
    MS_TERMINATED = 1 << 6,
    MS_ERROR = 1 << 7
};

#define MS_ANY (MS_INSTANTIATED | MS_INIT | MS_STEP_COMPLETE | MS_STEP_FAILED | MS_EVENT | MS_CONTINUOUS | \
                MS_TERMINATED | MS_ERROR)
#define MS_READABLE (MS_INIT | MS_STEP_COMPLETE | MS_STEP_FAILED | MS_EVENT | MS_CONTINUOUS | MS_TERMINATED | \
                     MS_ERROR)
#define MS_WRITABLE (MS_INSTANTIATED | MS_INIT | MS_STEP_COMPLETE | MS_EVENT | MS_CONTINUOUS)
#define MS_RUNNING (MS_STEP_COMPLETE | MS_STEP_FAILED | MS_EVENT | MS_CONTINUOUS)

#define STATE_MAGIC 0x43445052u /* "CDPR" */

/* the states an FMU state may be taken in (never Error: fmi2GetFMUstate refuses there), per interface */
#define MS_CS_STATES (MS_INSTANTIATED | MS_INIT | MS_STEP_COMPLETE | MS_STEP_FAILED | MS_TERMINATED)
#define MS_ME_STATES (MS_INSTANTIATED | MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_TERMINATED)

/* A copy of an instance's data, as fmi2GetFMUstate keeps it and as serialization writes it. */
typedef struct {
    unsigned int magic;
    unsigned int size;
    char guid[64];
    int type;          /* fmi2Type of the instance it was taken from */
    int machine_state;
    ModelData d;
} SavedState;

static const char *state_name(int s) {
    switch (s) {
    case MS_INSTANTIATED: return "Instantiated";
    case MS_INIT: return "InitializationMode";
    case MS_STEP_COMPLETE: return "StepComplete";
    case MS_STEP_FAILED: return "StepFailed";
    case MS_EVENT: return "EventMode";
    case MS_CONTINUOUS: return "ContinuousTimeMode";
    case MS_TERMINATED: return "Terminated";
    case MS_ERROR: return "Error";
    default: return "unknown";
    }
}

void fmu_log(const ModelInstance *inst, fmi2Status status, const char *category, const char *fmt, ...) {
    char msg[1024], escaped[2048];
    size_t k = 0;
    const char *c;
    va_list args;
    if (!inst || !inst->logger) return;
    if (status == fmi2OK && !inst->logging_on) return;
    va_start(args, fmt);
    vsnprintf(msg, sizeof msg, fmt, args);
    va_end(args);
    /* the importer's logger takes the message as a printf format: escape every % */
    for (c = msg; *c && k + 2 < sizeof escaped; c++) {
        escaped[k++] = *c;
        if (*c == '%') escaped[k++] = '%';
    }
    escaped[k] = '\0';
    inst->logger(inst->env, inst->name, status, category, escaped);
}

/* Is this call allowed now? Logs and returns 0 when it is not (or the instance is NULL). */
static int allowed(ModelInstance *inst, const char *function, int mask) {
    if (!inst) return 0;
    if (!(inst->machine_state & mask)) {
        fmu_log(inst, fmi2Error, "logStatusError", "%s: not allowed in state %s", function,
                state_name(inst->machine_state));
        return 0;
    }
    return 1;
}

static int not_null(ModelInstance *inst, const char *function, const void *ptr, size_t n, const char *arg) {
    if (n > 0 && ptr == NULL) {
        fmu_log(inst, fmi2Error, "logStatusError", "%s: argument '%s' is NULL", function, arg);
        return 0;
    }
    return 1;
}

static void set_start_values(ModelData *d) {
    int k;
    memset(d, 0, sizeof *d);
    for (k = 0; k < N_REAL; k++) d->r[k] = REAL_VARS[k].start;
    for (k = 0; k < N_INTEGER; k++) d->i[k] = (int)INTEGER_VARS[k].start;
    for (k = 0; k < N_BOOLEAN; k++) d->b[k] = BOOLEAN_VARS[k].start != 0.0;
    d->outputs_stale = 1;
}

/* Bring outputs up to date before they are read. */
static fmi2Status refresh(ModelInstance *inst) {
    fmi2Status status;
    if (!inst->d.outputs_stale) return fmi2OK;
    if (inst->machine_state == MS_INIT || inst->machine_state == MS_INSTANTIATED) {
        status = model_initialize(inst);
        if (status > fmi2Warning) return status;
    }
    status = model_update(inst);
    if (status <= fmi2Warning) inst->d.outputs_stale = 0;
    return status;
}

/* May variable `info` be set in the current state? (FMI 2.0 section 2.2.7 / 3.2.3 / 4.2.4) */
static int settable(const ModelInstance *inst, const VarInfo *info) {
    int is_input = info->causality == CAUS_INPUT;
    int is_param = info->causality == CAUS_PARAMETER;
    switch (inst->machine_state) {
    case MS_INSTANTIATED:
    case MS_INIT: return is_input || is_param;
    case MS_STEP_COMPLETE:
    case MS_EVENT: return is_input || (is_param && info->variability == VAR_TUNABLE);
    case MS_CONTINUOUS: return is_input && info->variability == VAR_CONTINUOUS;
    default: return 0;
    }
}

/* ---------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ModelInstance *inst;
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    const char *name = (instanceName && instanceName[0]) ? instanceName : "?";
    (void)fmuResourceLocation;
    (void)visible;
    if (!instanceName || !instanceName[0]) {
        if (logger) logger(env, name, fmi2Error, "logStatusError", "fmi2Instantiate: empty instance name");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        if (logger)
            logger(env, name, fmi2Error, "logStatusError",
                   "fmi2Instantiate: GUID does not match this FMU (expected " MODEL_GUID ")");
        return NULL;
    }
    if ((fmuType == fmi2CoSimulation && !MODEL_HAS_CS) || (fmuType == fmi2ModelExchange && !MODEL_HAS_ME) ||
        (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange)) {
        if (logger) logger(env, name, fmi2Error, "logStatusError", "fmi2Instantiate: interface type not supported");
        return NULL;
    }
    inst = (ModelInstance *)calloc(1, sizeof *inst);
    if (!inst) {
        if (logger) logger(env, name, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    strncpy(inst->name, instanceName, sizeof inst->name - 1);
    inst->type = fmuType;
    inst->logger = logger;
    inst->env = env;
    inst->logging_on = loggingOn ? 1 : 0;
    inst->machine_state = MS_INSTANTIATED;
    set_start_values(&inst->d);
    fmu_log(inst, fmi2OK, "logEvents", "instantiated %s (%s)", MODEL_IDENTIFIER_STRING,
            fmuType == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
    return inst;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2SetDebugLogging", MS_ANY)) return fmi2Error;
    if (!not_null(inst, "fmi2SetDebugLogging", categories, nCategories, "categories")) return fmi2Error;
    inst->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    if (!allowed(inst, "fmi2SetupExperiment", MS_INSTANTIATED)) return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && (!isfinite(stopTime) || stopTime < startTime))) {
        fmu_log(inst, fmi2Error, "logStatusError", "fmi2SetupExperiment: invalid start time %g or stop time %g",
                startTime, stopTime);
        return fmi2Error;
    }
    inst->d.time = startTime;
    inst->stop_time = stopTime;
    inst->stop_time_defined = stopTimeDefined ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2EnterInitializationMode", MS_INSTANTIATED)) return fmi2Error;
    inst->machine_state = MS_INIT;
    inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelInstance *inst = (ModelInstance *)c;
    fmi2Status status;
    if (!allowed(inst, "fmi2ExitInitializationMode", MS_INIT)) return fmi2Error;
    status = model_initialize(inst);
    if (status > fmi2Warning) return status; /* stays in InitializationMode: parameters can be corrected */
    inst->d.outputs_stale = 1;
    inst->machine_state = inst->type == fmi2CoSimulation ? MS_STEP_COMPLETE : MS_EVENT;
    return status;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2Terminate", MS_RUNNING)) return fmi2Error;
    inst->machine_state = MS_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2Reset", MS_ANY)) return fmi2Error;
    set_start_values(&inst->d);
    inst->stop_time_defined = 0;
    inst->machine_state = MS_INSTANTIATED;
    return fmi2OK;
}

/* ---------------------------------------------------------------- get / set */

#define CHECK_ACCESS(fn, mask)                                                        \
    ModelInstance *inst = (ModelInstance *)c;                                         \
    size_t k;                                                                         \
    if (!allowed(inst, fn, mask)) return fmi2Error;                                   \
    if (!not_null(inst, fn, vr, nvr, "vr") || !not_null(inst, fn, value, nvr, "value")) \
        return fmi2Error

/* every value reference below count? */
static int valid_vrs(ModelInstance *inst, const char *fn, const fmi2ValueReference vr[], size_t nvr, size_t count,
                     const char *type_name) {
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= count) {
            fmu_log(inst, fmi2Error, "logStatusError", "%s: unknown %s value reference %u", fn, type_name,
                    (unsigned int)vr[k]);
            return 0;
        }
    }
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    fmi2Status status;
    CHECK_ACCESS("fmi2GetReal", MS_READABLE);
    if (!valid_vrs(inst, "fmi2GetReal", vr, nvr, N_REAL, "Real")) return fmi2Error;
    status = refresh(inst);
    if (status > fmi2Warning) return status;
    for (k = 0; k < nvr; k++) value[k] = inst->d.r[vr[k]];
    return status;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    fmi2Status status;
    CHECK_ACCESS("fmi2GetInteger", MS_READABLE);
    if (!valid_vrs(inst, "fmi2GetInteger", vr, nvr, N_INTEGER, "Integer")) return fmi2Error;
    status = refresh(inst);
    if (status > fmi2Warning) return status;
    for (k = 0; k < nvr; k++) value[k] = inst->d.i[vr[k]];
    return status;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    fmi2Status status;
    CHECK_ACCESS("fmi2GetBoolean", MS_READABLE);
    if (!valid_vrs(inst, "fmi2GetBoolean", vr, nvr, N_BOOLEAN, "Boolean")) return fmi2Error;
    status = refresh(inst);
    if (status > fmi2Warning) return status;
    for (k = 0; k < nvr; k++) value[k] = inst->d.b[vr[k]] ? fmi2True : fmi2False;
    return status;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    CHECK_ACCESS("fmi2GetString", MS_READABLE);
    for (k = 0; k < nvr; k++) value[k] = NULL;
    if (!valid_vrs(inst, "fmi2GetString", vr, nvr, 0, "String")) return fmi2Error;
    return fmi2OK;
}

/* check every value reference and every value before anything is set, so that a refused call changes nothing */
static int check_settable(ModelInstance *inst, const char *fn, const VarInfo *table, size_t count,
                          const fmi2ValueReference vr[], size_t nvr, const fmi2Real *reals) {
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= count) {
            fmu_log(inst, fmi2Error, "logStatusError", "%s: unknown value reference %u", fn, (unsigned int)vr[k]);
            return 0;
        }
        if (!settable(inst, &table[vr[k]])) {
            fmu_log(inst, fmi2Error, "logStatusError", "%s: variable '%s' cannot be set in state %s", fn,
                    table[vr[k]].name, state_name(inst->machine_state));
            return 0;
        }
        if (reals && !isfinite(reals[k])) {
            fmu_log(inst, fmi2Error, "logStatusError", "%s: value %g for '%s' is not finite", fn, reals[k],
                    table[vr[k]].name);
            return 0;
        }
    }
    return 1;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    CHECK_ACCESS("fmi2SetReal", MS_WRITABLE);
    if (!check_settable(inst, "fmi2SetReal", REAL_VARS, N_REAL, vr, nvr, value)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        inst->d.r[vr[k]] = value[k];
        if (REAL_VARS[vr[k]].causality == CAUS_INPUT) model_input_set(inst, vr[k], value[k]);
    }
    if (nvr > 0) inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    CHECK_ACCESS("fmi2SetInteger", MS_WRITABLE);
    if (!check_settable(inst, "fmi2SetInteger", INTEGER_VARS, N_INTEGER, vr, nvr, NULL)) return fmi2Error;
    for (k = 0; k < nvr; k++) inst->d.i[vr[k]] = value[k];
    if (nvr > 0) inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    CHECK_ACCESS("fmi2SetBoolean", MS_WRITABLE);
    if (!check_settable(inst, "fmi2SetBoolean", BOOLEAN_VARS, N_BOOLEAN, vr, nvr, NULL)) return fmi2Error;
    for (k = 0; k < nvr; k++) inst->d.b[vr[k]] = value[k] ? 1 : 0;
    if (nvr > 0) inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    CHECK_ACCESS("fmi2SetString", MS_WRITABLE);
    (void)k;
    if (!valid_vrs(inst, "fmi2SetString", vr, nvr, 0, "String")) return fmi2Error;
    return fmi2OK;
}

/* ---------------------------------------------------------------- FMU state */

static void save(const ModelInstance *inst, SavedState *s) {
    memset(s, 0, sizeof *s);
    s->magic = STATE_MAGIC;
    s->size = (unsigned int)sizeof *s;
    strncpy(s->guid, MODEL_GUID, sizeof s->guid - 1);
    s->type = (int)inst->type;
    s->machine_state = inst->machine_state;
    s->d = inst->d;
}

static int valid_saved(ModelInstance *inst, const char *fn, const SavedState *s) {
    if (s->magic != STATE_MAGIC || s->size != sizeof *s || strncmp(s->guid, MODEL_GUID, sizeof s->guid) != 0) {
        fmu_log(inst, fmi2Error, "logStatusError", "%s: the FMU state does not belong to this FMU", fn);
        return 0;
    }
    if (s->type != (int)inst->type) {
        fmu_log(inst, fmi2Error, "logStatusError", "%s: the FMU state was taken from a %s instance", fn,
                s->type == (int)fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
        return 0;
    }
    /* A header can be intact over corrupt contents: a machine state that is not exactly one state of this
     * interface's state machine would leave the instance in none (every call refused, reset too) or in all. */
    if (!(s->machine_state & (inst->type == fmi2CoSimulation ? MS_CS_STATES : MS_ME_STATES)) ||
        (s->machine_state & (s->machine_state - 1)) != 0 || !isfinite(s->d.time)) {
        fmu_log(inst, fmi2Error, "logStatusError", "%s: the FMU state is corrupt (machine state %d, time %g)", fn,
                s->machine_state, s->d.time);
        return 0;
    }
    return 1;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *inst = (ModelInstance *)c;
    SavedState *s;
    if (!allowed(inst, "fmi2GetFMUstate", MS_ANY & ~MS_ERROR)) return fmi2Error;
    if (!not_null(inst, "fmi2GetFMUstate", FMUstate, 1, "FMUstate")) return fmi2Error;
    s = (SavedState *)*FMUstate;
    if (!s) {
        s = (SavedState *)malloc(sizeof *s);
        if (!s) {
            fmu_log(inst, fmi2Error, "logStatusError", "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    } else if (!valid_saved(inst, "fmi2GetFMUstate", s)) {
        return fmi2Error;
    }
    save(inst, s);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ModelInstance *inst = (ModelInstance *)c;
    const SavedState *s = (const SavedState *)FMUstate;
    if (!allowed(inst, "fmi2SetFMUstate", MS_ANY)) return fmi2Error;
    if (!not_null(inst, "fmi2SetFMUstate", FMUstate, 1, "FMUstate")) return fmi2Error;
    if (!valid_saved(inst, "fmi2SetFMUstate", s)) return fmi2Error;
    inst->d = s->d;
    inst->machine_state = s->machine_state;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2FreeFMUstate", MS_ANY)) return fmi2Error;
    if (!not_null(inst, "fmi2FreeFMUstate", FMUstate, 1, "FMUstate")) return fmi2Error;
    free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2SerializedFMUstateSize", MS_ANY)) return fmi2Error;
    if (!not_null(inst, "fmi2SerializedFMUstateSize", FMUstate, 1, "FMUstate") ||
        !not_null(inst, "fmi2SerializedFMUstateSize", size, 1, "size"))
        return fmi2Error;
    *size = sizeof(SavedState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2SerializeFMUstate", MS_ANY)) return fmi2Error;
    if (!not_null(inst, "fmi2SerializeFMUstate", FMUstate, 1, "FMUstate") ||
        !not_null(inst, "fmi2SerializeFMUstate", serializedState, 1, "serializedState"))
        return fmi2Error;
    if (size < sizeof(SavedState)) {
        fmu_log(inst, fmi2Error, "logStatusError", "fmi2SerializeFMUstate: buffer of %lu bytes, %lu needed",
                (unsigned long)size, (unsigned long)sizeof(SavedState));
        return fmi2Error;
    }
    if (!valid_saved(inst, "fmi2SerializeFMUstate", (const SavedState *)FMUstate)) return fmi2Error;
    memcpy(serializedState, FMUstate, sizeof(SavedState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ModelInstance *inst = (ModelInstance *)c;
    SavedState tmp;
    if (!allowed(inst, "fmi2DeSerializeFMUstate", MS_ANY)) return fmi2Error;
    if (!not_null(inst, "fmi2DeSerializeFMUstate", serializedState, 1, "serializedState") ||
        !not_null(inst, "fmi2DeSerializeFMUstate", FMUstate, 1, "FMUstate"))
        return fmi2Error;
    if (size != sizeof(SavedState)) {
        fmu_log(inst, fmi2Error, "logStatusError", "fmi2DeSerializeFMUstate: %lu bytes given, %lu expected",
                (unsigned long)size, (unsigned long)sizeof(SavedState));
        return fmi2Error;
    }
    memcpy(&tmp, serializedState, sizeof tmp);
    if (!valid_saved(inst, "fmi2DeSerializeFMUstate", &tmp)) return fmi2Error;
    if (!*FMUstate) {
        *FMUstate = malloc(sizeof(SavedState));
        if (!*FMUstate) {
            fmu_log(inst, fmi2Error, "logStatusError", "fmi2DeSerializeFMUstate: out of memory");
            return fmi2Error;
        }
    }
    memcpy(*FMUstate, &tmp, sizeof tmp);
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    if (!allowed(inst, "fmi2GetDirectionalDerivative", MS_ANY)) return fmi2Error;
    fmu_log(inst, fmi2Error, "logStatusError", "fmi2GetDirectionalDerivative: not provided by this FMU");
    return fmi2Error;
}

/* ---------------------------------------------------------------- Co-Simulation */

static int is_type(ModelInstance *inst, const char *fn, fmi2Type type) {
    if (!inst) return 0;
    if (inst->type != type) {
        fmu_log(inst, fmi2Error, "logStatusError", "%s: not available for a %s instance", fn,
                inst->type == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
        return 0;
    }
    return 1;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!allowed(inst, "fmi2SetRealInputDerivatives", MS_ANY)) return fmi2Error;
    fmu_log(inst, fmi2Error, "logStatusError", "fmi2SetRealInputDerivatives: this FMU cannot interpolate inputs");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!allowed(inst, "fmi2GetRealOutputDerivatives", MS_ANY)) return fmi2Error;
    fmu_log(inst, fmi2Error, "logStatusError", "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *inst = (ModelInstance *)c;
    fmi2Status status = fmi2Error;
    double t = currentCommunicationPoint, h = communicationStepSize;
    double tol;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(inst, "fmi2DoStep", MS_STEP_COMPLETE) || !is_type(inst, "fmi2DoStep", fmi2CoSimulation))
        return fmi2Error;
    tol = 1e-9 * (1.0 + fabs(inst->d.time));
    if (!isfinite(t) || fabs(t - inst->d.time) > tol) {
        fmu_log(inst, fmi2Error, "logStatusError",
                "fmi2DoStep: currentCommunicationPoint %.17g is not the FMU's time %.17g", t, inst->d.time);
        return fmi2Error;
    }
    if (!isfinite(h) || !(h > 0.0)) {
        fmu_log(inst, fmi2Error, "logStatusError", "fmi2DoStep: communicationStepSize %g must be > 0", h);
        return fmi2Error;
    }
    if (inst->stop_time_defined && t + h > inst->stop_time + tol) {
        fmu_log(inst, fmi2Error, "logStatusError", "fmi2DoStep: a step to %.17g passes the stop time %.17g",
                t + h, inst->stop_time);
        return fmi2Error;
    }
#if MODEL_HAS_CS
    status = model_do_step(inst, h);
#endif
    if (status <= fmi2Warning) {
        inst->d.time = t + h;
        inst->d.outputs_stale = 1;
    } else if (status == fmi2Discard) {
        inst->machine_state = MS_STEP_FAILED;
    } else {
        inst->machine_state = MS_ERROR;
    }
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2CancelStep", MS_ANY)) return fmi2Error;
    fmu_log(inst, fmi2Error, "logStatusError", "fmi2CancelStep: steps are synchronous, nothing to cancel");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)s;
    if (!allowed(inst, "fmi2GetStatus", MS_ANY) || !not_null(inst, "fmi2GetStatus", value, 1, "value"))
        return fmi2Error;
    return fmi2Discard; /* only meaningful for asynchronous steps */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2GetRealStatus", MS_ANY) || !not_null(inst, "fmi2GetRealStatus", value, 1, "value"))
        return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = inst->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)s;
    if (!allowed(inst, "fmi2GetIntegerStatus", MS_ANY) || !not_null(inst, "fmi2GetIntegerStatus", value, 1, "value"))
        return fmi2Error;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2GetBooleanStatus", MS_ANY) || !not_null(inst, "fmi2GetBooleanStatus", value, 1, "value"))
        return fmi2Error;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)s;
    if (!allowed(inst, "fmi2GetStringStatus", MS_ANY) || !not_null(inst, "fmi2GetStringStatus", value, 1, "value"))
        return fmi2Error;
    return fmi2Discard;
}

/* ---------------------------------------------------------------- Model Exchange */

#define ME_ENTRY(fn, mask) \
    ModelInstance *inst = (ModelInstance *)c; \
    if (!allowed(inst, fn, mask) || !is_type(inst, fn, fmi2ModelExchange)) return fmi2Error

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ME_ENTRY("fmi2EnterEventMode", MS_EVENT | MS_CONTINUOUS);
    inst->machine_state = MS_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    ME_ENTRY("fmi2NewDiscreteStates", MS_EVENT);
    if (!not_null(inst, "fmi2NewDiscreteStates", info, 1, "fmi2eventInfo")) return fmi2Error;
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ME_ENTRY("fmi2EnterContinuousTimeMode", MS_EVENT);
    inst->machine_state = MS_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    ME_ENTRY("fmi2CompletedIntegratorStep", MS_CONTINUOUS);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!not_null(inst, "fmi2CompletedIntegratorStep", enterEventMode, 1, "enterEventMode") ||
        !not_null(inst, "fmi2CompletedIntegratorStep", terminateSimulation, 1, "terminateSimulation"))
        return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ME_ENTRY("fmi2SetTime", MS_INSTANTIATED | MS_EVENT | MS_CONTINUOUS);
    if (!isfinite(time)) {
        fmu_log(inst, fmi2Error, "logStatusError", "fmi2SetTime: time %g is not finite", time);
        return fmi2Error;
    }
    inst->d.time = time;
    inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    size_t k;
    ME_ENTRY("fmi2SetContinuousStates", MS_CONTINUOUS);
    if (!not_null(inst, "fmi2SetContinuousStates", x, nx, "x")) return fmi2Error;
    if (nx != N_STATES) {
        fmu_log(inst, fmi2Error, "logStatusError", "fmi2SetContinuousStates: nx = %lu, the FMU has %d states",
                (unsigned long)nx, N_STATES);
        return fmi2Error;
    }
    for (k = 0; k < nx; k++) {
        if (!isfinite(x[k])) {
            fmu_log(inst, fmi2Error, "logStatusError", "fmi2SetContinuousStates: x[%lu] = %g is not finite",
                    (unsigned long)k, x[k]);
            return fmi2Error;
        }
    }
    for (k = 0; k < nx; k++) inst->d.r[STATE_VRS[k]] = x[k];
    inst->d.outputs_stale = 1;
    return fmi2OK;
}

static fmi2Status check_nx(ModelInstance *inst, const char *fn, const void *ptr, size_t n, size_t expected) {
    if (!not_null(inst, fn, ptr, n, "array")) return fmi2Error;
    if (n != expected) {
        fmu_log(inst, fmi2Error, "logStatusError", "%s: size %lu given, %lu expected", fn, (unsigned long)n,
                (unsigned long)expected);
        return fmi2Error;
    }
    return fmi2OK;
}

#define ME_READ (MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_TERMINATED | MS_ERROR)

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    size_t k;
    fmi2Status status = fmi2Error;
    ME_ENTRY("fmi2GetDerivatives", ME_READ);
    if (check_nx(inst, "fmi2GetDerivatives", derivatives, nx, N_STATES) != fmi2OK) return fmi2Error;
#if MODEL_HAS_ME
    status = refresh(inst);
    if (status <= fmi2Warning) status = model_derivatives(inst);
#endif
    if (status > fmi2Warning) return status;
    for (k = 0; k < nx; k++) derivatives[k] = inst->d.r[DERIVATIVE_VRS[k]];
    return status;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    ME_ENTRY("fmi2GetEventIndicators", ME_READ);
    return check_nx(inst, "fmi2GetEventIndicators", eventIndicators, ni, 0);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    size_t k;
    fmi2Status status;
    ME_ENTRY("fmi2GetContinuousStates", ME_READ);
    if (check_nx(inst, "fmi2GetContinuousStates", x, nx, N_STATES) != fmi2OK) return fmi2Error;
    status = refresh(inst);
    if (status > fmi2Warning) return status;
    for (k = 0; k < nx; k++) x[k] = inst->d.r[STATE_VRS[k]];
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    size_t k;
    ME_ENTRY("fmi2GetNominalsOfContinuousStates", MS_INSTANTIATED | ME_READ);
    if (check_nx(inst, "fmi2GetNominalsOfContinuousStates", x_nominal, nx, N_STATES) != fmi2OK) return fmi2Error;
    for (k = 0; k < nx; k++) x_nominal[k] = 1.0;
    return fmi2OK;
}
