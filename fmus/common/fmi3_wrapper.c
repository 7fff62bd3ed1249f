/*
 * fmi3_wrapper.c - the FMI 3.0 wrapper shared by every FMU of cdpr-cosim (Co-Simulation and Model Exchange).
 *
 * It implements the FMI 3.0 API these FMUs provide over the same model_* functions of fmu_instance.h and the
 * same ModelData as fmi2_wrapper.c, so each model file and the model core compile unchanged for both versions:
 * the model files speak the version-free ModelStatus of fmu_instance.h (mapped to fmi3Status here) and the
 * storage indices VR_* of the generated model_vars.h; no FMI 2.0 header is involved. The FMI 3.0 value
 * references are translated by the generated table FMI3_VARS: vr -> (storage offset, element count); an
 * array variable (tension, 4 values) is `count` consecutive entries of ModelData.r, in row-major order.
 *
 * The instance is a ModelInstance (first member, so the model files' ModelInstance* is this Instance*)
 * plus the FMI 3.0 callback and environment. This file holds what is FMI 3.0: its state machine (which
 * function is allowed in which state), its logger, the value references and array variables; the checks,
 * the settable rules, FMU states and the step's bookkeeping are shared with fmi2_wrapper.c in fmu_core.c, so
 * that the answer to a misuse (fmi3Error, a log line naming the problem, the instance unchanged) is the same.
 * The FMI 3.0 functions these FMUs do not provide (Scheduled Execution, event mode for Co-Simulation, the
 * variable types they have none of, clocks, directional and adjoint derivatives, configuration mode, ...)
 * are in fmi3_unsupported.c; the state bits and the allowed-state check both files use are in
 * fmi3_internal.h.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3_internal.h"

#define ME_READ (MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_TERMINATED | MS_ERROR)

/* the states an FMU state may have been taken in (fmi3GetFMUState is refused in Error) */
#define MS_CS_STATES (MS_INSTANTIATED | MS_INIT | MS_STEP | MS_TERMINATED)
#define MS_ME_STATES (MS_INSTANTIATED | MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_TERMINATED)

static const char *const STATE_NAMES[] = {"Instantiated", "InitializationMode", "EventMode", "ContinuousTimeMode",
                                          "StepMode", "Terminated", "Error"};

/* what fmu_core.c needs to know of this state machine */
static const FmuMachine FMI3 = {
    .instantiated = MS_INSTANTIATED, .init = MS_INIT, .step = MS_STEP, .event = MS_EVENT,
    .continuous = MS_CONTINUOUS, .error = MS_ERROR,
    .step_discarded = 0, /* on Discard the state is unchanged: a shorter step may be tried */
    .cs_states = MS_CS_STATES, .me_states = MS_ME_STATES,
    .names = STATE_NAMES, .n_names = (int)(sizeof STATE_NAMES / sizeof STATE_NAMES[0]),
    .state_magic = 0x43445033u, /* "CDP3" */
    .state_arg = "FMUState",
    .foreign_state = "not an FMU state of this FMU",
};

typedef struct {
    ModelInstance m; /* must stay first */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log_message;
} Instance;

/* the FMI 3.0 status of a ModelStatus */
static fmi3Status fmi3_status(ModelStatus status) {
    switch (status) {
    case MODEL_OK: return fmi3OK;
    case MODEL_WARNING: return fmi3Warning;
    case MODEL_DISCARD: return fmi3Discard;
    case MODEL_ERROR: return fmi3Error;
    case MODEL_FATAL: break;
    }
    return fmi3Fatal;
}

/* fmu_log's output */
void fmu_wrapper_emit(const ModelInstance *mi, ModelStatus status, const char *category, const char *message) {
    const Instance *inst = (const Instance *)mi;
    if (inst->log_message) inst->log_message(inst->env, fmi3_status(status), category, message);
}

/* fmi3_internal.h: fmu_core_allowed with this state machine */
int fmi3_allowed(ModelInstance *inst, const char *fn, int mask) { return fmu_core_allowed(inst, &FMI3, fn, mask); }

static int is_me(ModelInstance *inst, const char *fn) { return fmu_core_is_type(inst, fn, MODEL_ME); }

/* ---------------------------------------------------------------- common functions */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3SetDebugLogging", MS_ANY)) return fmi3Error;
    if (!fmu_core_not_null(inst, "fmi3SetDebugLogging", categories, nCategories, "categories")) return fmi3Error;
    inst->logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

static Instance *instantiate(fmi3String name, fmi3String token, int is_cs, fmi3Boolean loggingOn,
                             fmi3InstanceEnvironment env, fmi3LogMessageCallback logger) {
    Instance *instance;
    if (!name || !name[0]) {
        if (logger) logger(env, fmi3Error, "logStatusError", "fmi3Instantiate: empty instance name");
        return NULL;
    }
    if (!token || strcmp(token, MODEL_GUID) != 0) {
        if (logger)
            logger(env, fmi3Error, "logStatusError",
                   "fmi3Instantiate: instantiationToken does not match this FMU (expected " MODEL_GUID ")");
        return NULL;
    }
    if ((is_cs && !MODEL_HAS_CS) || (!is_cs && !MODEL_HAS_ME)) {
        if (logger) logger(env, fmi3Error, "logStatusError", "fmi3Instantiate: interface type not supported");
        return NULL;
    }
    instance = (Instance *)calloc(1, sizeof *instance);
    if (!instance) {
        if (logger) logger(env, fmi3Error, "logStatusError", "fmi3Instantiate: out of memory");
        return NULL;
    }
    fmu_core_init(&instance->m, &FMI3, name, is_cs ? MODEL_CS : MODEL_ME, loggingOn);
    instance->env = env;
    instance->log_message = logger;
    fmu_log(&instance->m, MODEL_OK, "logEvents", "instantiated %s (FMI 3.0 %s)", MODEL_IDENTIFIER_STRING,
            is_cs ? "Co-Simulation" : "Model Exchange");
    return instance;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
    return instantiate(instanceName, instantiationToken, 0, loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: eventModeUsed requested, but this FMU has no event mode");
        return NULL;
    }
    return instantiate(instanceName, instantiationToken, 1, loggingOn, instanceEnvironment, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ModelInstance *inst = (ModelInstance *)instance;
    (void)toleranceDefined;
    (void)tolerance;
    if (!fmi3_allowed(inst, "fmi3EnterInitializationMode", MS_INSTANTIATED)) return fmi3Error;
    if (fmu_core_setup_experiment(inst, "fmi3EnterInitializationMode", startTime, stopTimeDefined, stopTime) !=
        MODEL_OK)
        return fmi3Error;
    inst->machine_state = MS_INIT;
    inst->d.outputs_stale = 1;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3ExitInitializationMode", MS_INIT)) return fmi3Error;
    return fmi3_status(fmu_core_exit_initialization(inst, &FMI3));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3EnterEventMode", MS_EVENT | MS_CONTINUOUS) || !is_me(inst, "fmi3EnterEventMode"))
        return fmi3Error;
    inst->machine_state = MS_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3Terminate", MS_EVENT | MS_CONTINUOUS | MS_STEP)) return fmi3Error;
    inst->machine_state = MS_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3Reset", MS_ANY)) return fmi3Error;
    fmu_core_reset(inst, &FMI3);
    return fmi3OK;
}

/* ---------------------------------------------------------------- get / set */

/* fmi3_internal.h: a variable type's FMI 3.0 name, for log lines */
const char *fmi3_type_name(Fmi3TypeTag t) {
    switch (t) {
    case FMI3_T_TIME:
    case FMI3_T_FLOAT64: return "Float64";
    case FMI3_T_INT32: return "Int32";
    case FMI3_T_BOOLEAN: return "Boolean";
    default: return "?";
    }
}

/* every value reference known and of type `want`, and nValues the sum of their element counts? */
static int check_vrs(ModelInstance *inst, const char *fn, const fmi3ValueReference vr[], size_t nvr, Fmi3TypeTag want,
                     size_t nValues) {
    size_t k, total = 0;
    for (k = 0; k < nvr; k++) {
        Fmi3TypeTag t;
        if (vr[k] >= FMI3_N_VARS) {
            FMU_ERROR(inst, "%s: unknown value reference %u", fn, (unsigned int)vr[k]);
            return 0;
        }
        t = FMI3_VARS[vr[k]].type == FMI3_T_TIME ? FMI3_T_FLOAT64 : FMI3_VARS[vr[k]].type;
        if (t != want) {
            FMU_ERROR(inst, "%s: value reference %u is '%s', a %s variable", fn, (unsigned int)vr[k],
                      FMI3_VARS[vr[k]].name, fmi3_type_name(t));
            return 0;
        }
        total += FMI3_VARS[vr[k]].count;
    }
    if (total != nValues) {
        FMU_ERROR(inst, "%s: nValues = %lu, but the value references have %lu values", fn, (unsigned long)nValues,
                  (unsigned long)total);
        return 0;
    }
    return 1;
}

/* every element settable now (and every Float64 value finite)? checked before anything is set */
static int check_set(ModelInstance *inst, const char *fn, const VarInfo *table, const fmi3ValueReference vr[],
                     size_t nvr, const fmi3Float64 *reals) {
    size_t k, n = 0;
    unsigned int e;
    for (k = 0; k < nvr; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[vr[k]];
        if (info->type == FMI3_T_TIME) {
            FMU_ERROR(inst, "%s: 'time' is the independent variable and cannot be set", fn);
            return 0;
        }
        for (e = 0; e < info->count; e++, n++)
            if (!fmu_core_check_set(inst, &FMI3, fn, &table[info->offset + (int)e], reals ? &reals[n] : NULL))
                return 0;
    }
    return 1;
}

#define ACCESS(fn, mask)                                                                      \
    ModelInstance *inst = (ModelInstance *)instance;                                          \
    size_t k, n = 0;                                                                          \
    unsigned int e;                                                                           \
    if (!fmi3_allowed(inst, fn, mask)) return fmi3Error;                                      \
    if (!fmu_core_not_null(inst, fn, valueReferences, nValueReferences, "valueReferences") || \
        !fmu_core_not_null(inst, fn, values, nValues, "values"))                              \
        return fmi3Error

/* In Instantiated a get reads start values: only parameters, inputs and time have one (an output or a local is
   calculated, so it has no value before initialization); nothing is computed. */
static int start_values_only(ModelInstance *inst, const char *fn, const VarInfo *table, const fmi3ValueReference vr[],
                             size_t nvr) {
    size_t k;
    unsigned int e;
    for (k = 0; k < nvr; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[vr[k]];
        if (info->type == FMI3_T_TIME) continue;
        for (e = 0; e < info->count; e++) {
            const VarInfo *var = &table[info->offset + (int)e];
            if (var->causality != CAUS_PARAMETER && var->causality != CAUS_INPUT) {
                FMU_ERROR(inst, "%s: '%s' is calculated and has no value in state Instantiated (only start values "
                          "of parameters and inputs can be read before fmi3EnterInitializationMode)", fn, var->name);
                return 0;
            }
        }
    }
    return 1;
}

/* before a get copies values: every value reference known and of the type, the outputs up to date (in
   Instantiated: only start values asked for) */
static fmi3Status prepare_get(ModelInstance *inst, const char *fn, const VarInfo *table, const fmi3ValueReference vr[],
                              size_t nvr, Fmi3TypeTag want, size_t nValues) {
    if (!check_vrs(inst, fn, vr, nvr, want, nValues)) return fmi3Error;
    if (inst->machine_state == MS_INSTANTIATED) return start_values_only(inst, fn, table, vr, nvr) ? fmi3OK : fmi3Error;
    return fmi3_status(fmu_core_refresh(inst, &FMI3));
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    fmi3Status status;
    ACCESS("fmi3GetFloat64", MS_READABLE);
    status = prepare_get(inst, "fmi3GetFloat64", REAL_VARS, valueReferences, nValueReferences, FMI3_T_FLOAT64,
                         nValues);
    if (status > fmi3Warning) return status;
    for (k = 0; k < nValueReferences && inst->machine_state != MS_INSTANTIATED; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[valueReferences[k]];
        if (info->type != FMI3_T_TIME && fmu_core_is_derivative((unsigned int)info->offset)) {
            status = fmi3_status(fmu_core_refresh_derivatives(inst, &FMI3)); /* der(...) only when read */
            if (status > fmi3Warning) return status;
            break;
        }
    }
    for (k = 0; k < nValueReferences; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[valueReferences[k]];
        if (info->type == FMI3_T_TIME) {
            values[n++] = inst->d.time;
            continue;
        }
        for (e = 0; e < info->count; e++) values[n++] = inst->d.r[info->offset + (int)e];
    }
    return status;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues) {
    fmi3Status status;
    ACCESS("fmi3GetInt32", MS_READABLE);
    status = prepare_get(inst, "fmi3GetInt32", INTEGER_VARS, valueReferences, nValueReferences, FMI3_T_INT32, nValues);
    if (status > fmi3Warning) return status;
    for (k = 0; k < nValueReferences; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[valueReferences[k]];
        for (e = 0; e < info->count; e++) values[n++] = inst->d.i[info->offset + (int)e];
    }
    return status;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Boolean values[], size_t nValues) {
    fmi3Status status;
    ACCESS("fmi3GetBoolean", MS_READABLE);
    status = prepare_get(inst, "fmi3GetBoolean", BOOLEAN_VARS, valueReferences, nValueReferences, FMI3_T_BOOLEAN,
                         nValues);
    if (status > fmi3Warning) return status;
    for (k = 0; k < nValueReferences; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[valueReferences[k]];
        for (e = 0; e < info->count; e++) values[n++] = inst->d.b[info->offset + (int)e] ? fmi3True : fmi3False;
    }
    return status;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    ACCESS("fmi3SetFloat64", MS_WRITABLE);
    if (!check_vrs(inst, "fmi3SetFloat64", valueReferences, nValueReferences, FMI3_T_FLOAT64, nValues) ||
        !check_set(inst, "fmi3SetFloat64", REAL_VARS, valueReferences, nValueReferences, values))
        return fmi3Error;
    for (k = 0; k < nValueReferences; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[valueReferences[k]];
        for (e = 0; e < info->count; e++, n++) fmu_core_set_real(inst, (unsigned int)info->offset + e, values[n]);
    }
    if (nValueReferences > 0) inst->d.outputs_stale = 1;
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues) {
    ACCESS("fmi3SetInt32", MS_WRITABLE);
    if (!check_vrs(inst, "fmi3SetInt32", valueReferences, nValueReferences, FMI3_T_INT32, nValues) ||
        !check_set(inst, "fmi3SetInt32", INTEGER_VARS, valueReferences, nValueReferences, NULL))
        return fmi3Error;
    for (k = 0; k < nValueReferences; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[valueReferences[k]];
        for (e = 0; e < info->count; e++) {
            inst->d.i[info->offset + (int)e] = values[n++];
            fmu_core_note_set(inst, &INTEGER_VARS[info->offset + (int)e]);
        }
    }
    if (nValueReferences > 0) inst->d.outputs_stale = 1;
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Boolean values[], size_t nValues) {
    ACCESS("fmi3SetBoolean", MS_WRITABLE);
    if (!check_vrs(inst, "fmi3SetBoolean", valueReferences, nValueReferences, FMI3_T_BOOLEAN, nValues) ||
        !check_set(inst, "fmi3SetBoolean", BOOLEAN_VARS, valueReferences, nValueReferences, NULL))
        return fmi3Error;
    for (k = 0; k < nValueReferences; k++) {
        const Fmi3VarInfo *info = &FMI3_VARS[valueReferences[k]];
        for (e = 0; e < info->count; e++) {
            inst->d.b[info->offset + (int)e] = values[n++] ? 1 : 0;
            fmu_core_note_set(inst, &BOOLEAN_VARS[info->offset + (int)e]);
        }
    }
    if (nValueReferences > 0) inst->d.outputs_stale = 1;
    return fmi3OK;
}

/* ---------------------------------------------------------------- FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3GetFMUState", MS_ANY & ~MS_ERROR)) return fmi3Error;
    return fmi3_status(fmu_core_get_state(inst, &FMI3, "fmi3GetFMUState", FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3SetFMUState", MS_ANY)) return fmi3Error;
    return fmi3_status(fmu_core_set_state(inst, &FMI3, "fmi3SetFMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3FreeFMUState", MS_ANY)) return fmi3Error;
    return fmi3_status(fmu_core_free_state(inst, &FMI3, "fmi3FreeFMUState", FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3SerializedFMUStateSize", MS_ANY)) return fmi3Error;
    return fmi3_status(fmu_core_state_size(inst, &FMI3, "fmi3SerializedFMUStateSize", FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3SerializeFMUState", MS_ANY)) return fmi3Error;
    return fmi3_status(fmu_core_serialize(inst, &FMI3, "fmi3SerializeFMUState", FMUState, serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3DeserializeFMUState", MS_ANY)) return fmi3Error;
    return fmi3_status(
        fmu_core_deserialize(inst, &FMI3, "fmi3DeserializeFMUState", serializedState, size, FMUState));
}

/* ---------------------------------------------------------------- discrete states (no events in these models) */

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    ModelInstance *inst = (ModelInstance *)instance;
    if (!fmi3_allowed(inst, "fmi3UpdateDiscreteStates", MS_EVENT)) return fmi3Error;
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

/* ---------------------------------------------------------------- Co-Simulation */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ModelInstance *inst = (ModelInstance *)instance;
    ModelStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!fmi3_allowed(inst, "fmi3DoStep", MS_STEP)) return fmi3Error;
    if (!fmu_core_not_null(inst, "fmi3DoStep", eventHandlingNeeded, 1, "eventHandlingNeeded") ||
        !fmu_core_not_null(inst, "fmi3DoStep", terminateSimulation, 1, "terminateSimulation") ||
        !fmu_core_not_null(inst, "fmi3DoStep", earlyReturn, 1, "earlyReturn") ||
        !fmu_core_not_null(inst, "fmi3DoStep", lastSuccessfulTime, 1, "lastSuccessfulTime"))
        return fmi3Error;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    /* a Discard leaves the instance in StepMode at the old time, an Error in Error */
    status = fmu_core_do_step(inst, &FMI3, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    *lastSuccessfulTime = inst->d.time;
    return fmi3_status(status);
}

/* ---------------------------------------------------------------- Model Exchange */

#define ME_ENTRY(fn, mask)                           \
    ModelInstance *inst = (ModelInstance *)instance; \
    if (!fmi3_allowed(inst, fn, mask) || !is_me(inst, fn)) return fmi3Error

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ME_ENTRY("fmi3EnterContinuousTimeMode", MS_EVENT);
    inst->machine_state = MS_CONTINUOUS;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    ME_ENTRY("fmi3CompletedIntegratorStep", MS_CONTINUOUS);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!fmu_core_not_null(inst, "fmi3CompletedIntegratorStep", enterEventMode, 1, "enterEventMode") ||
        !fmu_core_not_null(inst, "fmi3CompletedIntegratorStep", terminateSimulation, 1, "terminateSimulation"))
        return fmi3Error;
    *enterEventMode = fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ME_ENTRY("fmi3SetTime", MS_EVENT | MS_CONTINUOUS);
    return fmi3_status(fmu_core_set_time(inst, "fmi3SetTime", time));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    ME_ENTRY("fmi3SetContinuousStates", MS_CONTINUOUS | MS_EVENT);
    if (!fmu_core_check_size(inst, "fmi3SetContinuousStates", continuousStates, nContinuousStates, N_STATES))
        return fmi3Error;
    return fmi3_status(fmu_core_set_states(inst, "fmi3SetContinuousStates", continuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    ME_ENTRY("fmi3GetContinuousStateDerivatives", ME_READ);
    if (!fmu_core_check_size(inst, "fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates, N_STATES))
        return fmi3Error;
    return fmi3_status(fmu_core_get_derivatives(inst, &FMI3, derivatives));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    ME_ENTRY("fmi3GetEventIndicators", ME_READ);
    if (!fmu_core_check_size(inst, "fmi3GetEventIndicators", eventIndicators, nEventIndicators, 0)) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    ME_ENTRY("fmi3GetContinuousStates", ME_READ);
    if (!fmu_core_check_size(inst, "fmi3GetContinuousStates", continuousStates, nContinuousStates, N_STATES))
        return fmi3Error;
    return fmi3_status(fmu_core_get_states(inst, &FMI3, continuousStates));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    ME_ENTRY("fmi3GetNominalsOfContinuousStates", MS_INSTANTIATED | ME_READ);
    if (!fmu_core_check_size(inst, "fmi3GetNominalsOfContinuousStates", nominals, nContinuousStates, N_STATES))
        return fmi3Error;
    fmu_core_get_nominals(nominals);
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    ME_ENTRY("fmi3GetNumberOfEventIndicators", MS_ANY);
    if (!fmu_core_not_null(inst, "fmi3GetNumberOfEventIndicators", nEventIndicators, 1, "nEventIndicators"))
        return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    ME_ENTRY("fmi3GetNumberOfContinuousStates", MS_ANY);
    if (!fmu_core_not_null(inst, "fmi3GetNumberOfContinuousStates", nContinuousStates, 1, "nContinuousStates"))
        return fmi3Error;
    *nContinuousStates = N_STATES;
    return fmi3OK;
}
