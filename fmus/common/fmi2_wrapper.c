/*
 * fmi2_wrapper.c - the one FMI 2.0 wrapper shared by every FMU of cdpr-cosim.
 *
 * It implements the whole FMI 2.0 API (Co-Simulation and Model Exchange) on top of the few model_*
 * functions of fmu_instance.h and the variable tables of the generated model_vars.h. This file holds what
 * is FMI 2.0: the state machine (which function is allowed in which state), the logger, the value
 * references (one scalar each) and the generic get/set; the checks, the per-variable causality and
 * variability rules, FMU state copies and serialization (plain bytes, no pointers) and the step's
 * bookkeeping are shared with the FMI 3.0 wrapper in fmu_core.c.
 * The model files and fmu_core.c speak the version-free types of fmu_instance.h (ModelStatus,
 * ModelInterface); this file maps them to and from FMI 2.0's fmi2Status and fmi2Type. The instance is a
 * ModelInstance (first member) plus the FMI 2.0 logger and its environment.
 * A misuse is answered with fmi2Error and a log line naming the problem; the instance is left unchanged.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_core.h"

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

/* the states an FMU state may be taken in (never Error: fmi2GetFMUstate refuses there), per interface */
#define MS_CS_STATES (MS_INSTANTIATED | MS_INIT | MS_STEP_COMPLETE | MS_STEP_FAILED | MS_TERMINATED)
#define MS_ME_STATES (MS_INSTANTIATED | MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_TERMINATED)

static const char *const STATE_NAMES[] = {"Instantiated", "InitializationMode", "StepComplete", "StepFailed",
                                          "EventMode", "ContinuousTimeMode", "Terminated", "Error"};

/* what fmu_core.c needs to know of this state machine */
static const FmuMachine FMI2 = {
    .instantiated = MS_INSTANTIATED, .init = MS_INIT, .step = MS_STEP_COMPLETE, .event = MS_EVENT,
    .continuous = MS_CONTINUOUS, .error = MS_ERROR,
    .step_discarded = MS_STEP_FAILED,
    .cs_states = MS_CS_STATES, .me_states = MS_ME_STATES,
    .names = STATE_NAMES, .n_names = (int)(sizeof STATE_NAMES / sizeof STATE_NAMES[0]),
    .state_magic = 0x43445052u, /* "CDPR" */
    .state_arg = "FMUstate",
    .foreign_state = "the FMU state does not belong to this FMU",
};

typedef struct {
    ModelInstance m; /* must stay first */
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
} Instance;

/* the FMI 2.0 status of a ModelStatus */
static fmi2Status fmi2_status(ModelStatus status) {
    switch (status) {
    case MODEL_OK: return fmi2OK;
    case MODEL_WARNING: return fmi2Warning;
    case MODEL_DISCARD: return fmi2Discard;
    case MODEL_ERROR: return fmi2Error;
    case MODEL_FATAL: break;
    }
    return fmi2Fatal;
}

/* fmu_log's output: the FMI 2.0 logger takes the message as a printf format, so every % is escaped */
void fmu_wrapper_emit(const ModelInstance *mi, ModelStatus status, const char *category, const char *message) {
    const Instance *inst = (const Instance *)mi;
    char escaped[2048];
    size_t k = 0;
    const char *c;
    if (!inst->logger) return;
    for (c = message; *c && k + 2 < sizeof escaped; c++) {
        escaped[k++] = *c;
        if (*c == '%') escaped[k++] = '%';
    }
    escaped[k] = '\0';
    inst->logger(inst->env, mi->name, fmi2_status(status), category, escaped);
}

/* Is this call allowed now? Logs and returns 0 when it is not (or the instance is NULL). */
static int allowed(ModelInstance *inst, const char *function, int mask) {
    return fmu_core_allowed(inst, &FMI2, function, mask);
}

/* ---------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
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
    inst = (Instance *)calloc(1, sizeof *inst);
    if (!inst) {
        if (logger) logger(env, name, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    fmu_core_init(&inst->m, &FMI2, instanceName, fmuType == fmi2CoSimulation ? MODEL_CS : MODEL_ME, loggingOn);
    inst->logger = logger;
    inst->env = env;
    fmu_log(&inst->m, MODEL_OK, "logEvents", "instantiated %s (%s)", MODEL_IDENTIFIER_STRING,
            fmuType == fmi2CoSimulation ? "Co-Simulation" : "Model Exchange");
    return inst;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2SetDebugLogging", MS_ANY)) return fmi2Error;
    if (!fmu_core_not_null(inst, "fmi2SetDebugLogging", categories, nCategories, "categories")) return fmi2Error;
    inst->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    if (!allowed(inst, "fmi2SetupExperiment", MS_INSTANTIATED)) return fmi2Error;
    return fmi2_status(fmu_core_setup_experiment(inst, "fmi2SetupExperiment", startTime, stopTimeDefined, stopTime));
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
    if (!allowed(inst, "fmi2ExitInitializationMode", MS_INIT)) return fmi2Error;
    return fmi2_status(fmu_core_exit_initialization(inst, &FMI2));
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
    fmu_core_reset(inst, &FMI2);
    return fmi2OK;
}

/* ---------------------------------------------------------------- get / set */

#define CHECK_ACCESS(fn, mask)                                                        \
    ModelInstance *inst = (ModelInstance *)c;                                         \
    size_t k;                                                                         \
    if (!allowed(inst, fn, mask)) return fmi2Error;                                   \
    if (!fmu_core_not_null(inst, fn, vr, nvr, "vr") || !fmu_core_not_null(inst, fn, value, nvr, "value")) \
        return fmi2Error

/* every value reference below count? */
static int valid_vrs(ModelInstance *inst, const char *fn, const fmi2ValueReference vr[], size_t nvr, size_t count,
                     const char *type_name) {
    size_t k;
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= count) {
            FMU_ERROR(inst, "%s: unknown %s value reference %u", fn, type_name, (unsigned int)vr[k]);
            return 0;
        }
    }
    return 1;
}

/* before a get copies values: every value reference known, the outputs up to date */
static fmi2Status prepare_get(ModelInstance *inst, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                              size_t count, const char *type_name) {
    if (!valid_vrs(inst, fn, vr, nvr, count, type_name)) return fmi2Error;
    return fmi2_status(fmu_core_refresh(inst, &FMI2));
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    fmi2Status status;
    CHECK_ACCESS("fmi2GetReal", MS_READABLE);
    status = prepare_get(inst, "fmi2GetReal", vr, nvr, N_REAL, "Real");
    if (status > fmi2Warning) return status;
    for (k = 0; k < nvr; k++) {
        if (fmu_core_is_derivative(vr[k])) { /* der(...) are evaluated only when read */
            status = fmi2_status(fmu_core_refresh_derivatives(inst, &FMI2));
            if (status > fmi2Warning) return status;
            break;
        }
    }
    for (k = 0; k < nvr; k++) value[k] = inst->d.r[vr[k]];
    return status;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    fmi2Status status;
    CHECK_ACCESS("fmi2GetInteger", MS_READABLE);
    status = prepare_get(inst, "fmi2GetInteger", vr, nvr, N_INTEGER, "Integer");
    if (status > fmi2Warning) return status;
    for (k = 0; k < nvr; k++) value[k] = inst->d.i[vr[k]];
    return status;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    fmi2Status status;
    CHECK_ACCESS("fmi2GetBoolean", MS_READABLE);
    status = prepare_get(inst, "fmi2GetBoolean", vr, nvr, N_BOOLEAN, "Boolean");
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
            FMU_ERROR(inst, "%s: unknown value reference %u", fn, (unsigned int)vr[k]);
            return 0;
        }
        if (!fmu_core_check_set(inst, &FMI2, fn, &table[vr[k]], reals ? &reals[k] : NULL)) return 0;
    }
    return 1;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    CHECK_ACCESS("fmi2SetReal", MS_WRITABLE);
    if (!check_settable(inst, "fmi2SetReal", REAL_VARS, N_REAL, vr, nvr, value)) return fmi2Error;
    for (k = 0; k < nvr; k++) fmu_core_set_real(inst, vr[k], value[k]);
    if (nvr > 0) inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    CHECK_ACCESS("fmi2SetInteger", MS_WRITABLE);
    if (!check_settable(inst, "fmi2SetInteger", INTEGER_VARS, N_INTEGER, vr, nvr, NULL)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        inst->d.i[vr[k]] = value[k];
        fmu_core_note_set(inst, &INTEGER_VARS[vr[k]]);
    }
    if (nvr > 0) inst->d.outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    CHECK_ACCESS("fmi2SetBoolean", MS_WRITABLE);
    if (!check_settable(inst, "fmi2SetBoolean", BOOLEAN_VARS, N_BOOLEAN, vr, nvr, NULL)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        inst->d.b[vr[k]] = value[k] ? 1 : 0;
        fmu_core_note_set(inst, &BOOLEAN_VARS[vr[k]]);
    }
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

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2GetFMUstate", MS_ANY & ~MS_ERROR)) return fmi2Error;
    return fmi2_status(fmu_core_get_state(inst, &FMI2, "fmi2GetFMUstate", FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2SetFMUstate", MS_ANY)) return fmi2Error;
    return fmi2_status(fmu_core_set_state(inst, &FMI2, "fmi2SetFMUstate", FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2FreeFMUstate", MS_ANY)) return fmi2Error;
    return fmi2_status(fmu_core_free_state(inst, &FMI2, "fmi2FreeFMUstate", FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2SerializedFMUstateSize", MS_ANY)) return fmi2Error;
    return fmi2_status(fmu_core_state_size(inst, &FMI2, "fmi2SerializedFMUstateSize", FMUstate, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2SerializeFMUstate", MS_ANY)) return fmi2Error;
    return fmi2_status(
        fmu_core_serialize(inst, &FMI2, "fmi2SerializeFMUstate", FMUstate, serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2DeSerializeFMUstate", MS_ANY)) return fmi2Error;
    return fmi2_status(
        fmu_core_deserialize(inst, &FMI2, "fmi2DeSerializeFMUstate", serializedState, size, FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    if (!allowed(inst, "fmi2GetDirectionalDerivative", MS_ANY)) return fmi2Error;
    FMU_ERROR(inst, "fmi2GetDirectionalDerivative: not provided by this FMU");
    return fmi2Error;
}

/* ---------------------------------------------------------------- Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!allowed(inst, "fmi2SetRealInputDerivatives", MS_ANY)) return fmi2Error;
    FMU_ERROR(inst, "fmi2SetRealInputDerivatives: this FMU cannot interpolate inputs");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!allowed(inst, "fmi2GetRealOutputDerivatives", MS_ANY)) return fmi2Error;
    FMU_ERROR(inst, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(inst, "fmi2DoStep", MS_STEP_COMPLETE) || !fmu_core_is_type(inst, "fmi2DoStep", MODEL_CS))
        return fmi2Error;
    /* a Discard leaves the instance in StepFailed, an Error in Error */
    return fmi2_status(
        fmu_core_do_step(inst, &FMI2, "fmi2DoStep", currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!allowed(inst, "fmi2CancelStep", MS_ANY)) return fmi2Error;
    FMU_ERROR(inst, "fmi2CancelStep: steps are synchronous, nothing to cancel");
    return fmi2Error;
}

/* the fmi2Get*Status functions: allowed in every state, value must not be NULL */
static int status_query(ModelInstance *inst, const char *fn, const void *value) {
    return allowed(inst, fn, MS_ANY) && fmu_core_not_null(inst, fn, value, 1, "value");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)s;
    if (!status_query(inst, "fmi2GetStatus", value)) return fmi2Error;
    return fmi2Discard; /* only meaningful for asynchronous steps */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!status_query(inst, "fmi2GetRealStatus", value)) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = inst->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)s;
    if (!status_query(inst, "fmi2GetIntegerStatus", value)) return fmi2Error;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ModelInstance *inst = (ModelInstance *)c;
    if (!status_query(inst, "fmi2GetBooleanStatus", value)) return fmi2Error;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    ModelInstance *inst = (ModelInstance *)c;
    (void)s;
    if (!status_query(inst, "fmi2GetStringStatus", value)) return fmi2Error;
    return fmi2Discard;
}

/* ---------------------------------------------------------------- Model Exchange */

#define ME_ENTRY(fn, mask) \
    ModelInstance *inst = (ModelInstance *)c; \
    if (!allowed(inst, fn, mask) || !fmu_core_is_type(inst, fn, MODEL_ME)) return fmi2Error

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ME_ENTRY("fmi2EnterEventMode", MS_EVENT | MS_CONTINUOUS);
    inst->machine_state = MS_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    ME_ENTRY("fmi2NewDiscreteStates", MS_EVENT);
    if (!fmu_core_not_null(inst, "fmi2NewDiscreteStates", info, 1, "fmi2eventInfo")) return fmi2Error;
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
    if (!fmu_core_not_null(inst, "fmi2CompletedIntegratorStep", enterEventMode, 1, "enterEventMode") ||
        !fmu_core_not_null(inst, "fmi2CompletedIntegratorStep", terminateSimulation, 1, "terminateSimulation"))
        return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ME_ENTRY("fmi2SetTime", MS_INSTANTIATED | MS_EVENT | MS_CONTINUOUS);
    return fmi2_status(fmu_core_set_time(inst, "fmi2SetTime", time));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ME_ENTRY("fmi2SetContinuousStates", MS_CONTINUOUS);
    if (!fmu_core_not_null(inst, "fmi2SetContinuousStates", x, nx, "x")) return fmi2Error;
    if (nx != N_STATES) {
        FMU_ERROR(inst, "fmi2SetContinuousStates: nx = %lu, the FMU has %d states", (unsigned long)nx, N_STATES);
        return fmi2Error;
    }
    return fmi2_status(fmu_core_set_states(inst, "fmi2SetContinuousStates", x));
}

static fmi2Status check_nx(ModelInstance *inst, const char *fn, const void *ptr, size_t n, size_t expected) {
    return fmu_core_check_size(inst, fn, ptr, n, expected) ? fmi2OK : fmi2Error;
}

#define ME_READ (MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_TERMINATED | MS_ERROR)

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    ME_ENTRY("fmi2GetDerivatives", ME_READ);
    if (check_nx(inst, "fmi2GetDerivatives", derivatives, nx, N_STATES) != fmi2OK) return fmi2Error;
    return fmi2_status(fmu_core_get_derivatives(inst, &FMI2, derivatives));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    ME_ENTRY("fmi2GetEventIndicators", ME_READ);
    return check_nx(inst, "fmi2GetEventIndicators", eventIndicators, ni, 0);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ME_ENTRY("fmi2GetContinuousStates", ME_READ);
    if (check_nx(inst, "fmi2GetContinuousStates", x, nx, N_STATES) != fmi2OK) return fmi2Error;
    return fmi2_status(fmu_core_get_states(inst, &FMI2, x));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    ME_ENTRY("fmi2GetNominalsOfContinuousStates", MS_INSTANTIATED | ME_READ);
    if (check_nx(inst, "fmi2GetNominalsOfContinuousStates", x_nominal, nx, N_STATES) != fmi2OK) return fmi2Error;
    fmu_core_get_nominals(x_nominal);
    return fmi2OK;
}
