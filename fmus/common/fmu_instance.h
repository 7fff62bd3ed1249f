/*
 * fmu_instance.h - the contract between the shared FMI 2.0 wrapper (fmi2_wrapper.c) and one model file.
 *
 * The wrapper (with fmu_core.c, the part it shares with the FMI 3.0 wrapper fmi3_wrapper.c) owns the FMI
 * state machine, argument checks, logging, FMU state and serialization, and the generic get/set of every
 * variable; a model file implements the few model_* functions below and reads and writes its variables in
 * inst->d.r / .i / .b through the generated VR_* macros.
 * All persistent data of an instance lives in ModelData, a plain struct without pointers, so that
 * fmi2GetFMUstate is a copy and serialization is a byte copy.
 */
#ifndef FMU_INSTANCE_H
#define FMU_INSTANCE_H

#include "fmi2Functions.h"
#include "model_vars.h"

#define MODEL_SCRATCH 16
#define MODEL_CACHE_BYTES 512

typedef struct {
    double r[N_REAL_ALLOC];       /* Real variables, indexed by value reference */
    int i[N_INTEGER_ALLOC];       /* Integer variables */
    int b[N_BOOLEAN_ALLOC];       /* Boolean variables (0 / 1) */
    double time;                  /* current time [s] */
    int outputs_stale;            /* 1: model_update must run before outputs are read */
    int derivatives_fresh;        /* 1: the der(...) variables are up to date (model_derivatives ran after the
                                     last model_update); cleared by every model_update */
    int scratch_i[MODEL_SCRATCH]; /* model-private persistent integers (counters, flags) */
    double scratch_r[MODEL_SCRATCH];
    /* Model-private values derived from the parameters alone (e.g. an inverse inertia), so that a model need
     * not recompute them every step. The wrapper clears cache_valid whenever a parameter may have changed
     * (start values, reset, any set of a non-input, an FMU state restored); the model refills the cache
     * and sets cache_valid when it finds it clear. Bytes, not a typed member: models copy their own struct
     * in and out with memcpy. */
    int cache_valid;
    double cache[MODEL_CACHE_BYTES / sizeof(double)];
} ModelData;

typedef struct {
    ModelData d;
    int machine_state;            /* one of the MS_* bits of fmi2_wrapper.c (fmi3_wrapper.c) */
    fmi2Type type;
    char name[128];
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    int logging_on;
    double stop_time;
    int stop_time_defined;
} ModelInstance;

/* Log a message through the importer's logger (always for warnings and errors; info only if logging is on).
 * Defined in fmu_core.c. */
void fmu_log(const ModelInstance *inst, fmi2Status status, const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* ---- implemented by each model file ---- */

/* Called at fmi2ExitInitializationMode: check parameters, set the initial state and outputs.
 * Return fmi2OK, or fmi2Error after logging which parameter is wrong. */
fmi2Status model_initialize(ModelInstance *inst);

/* Recompute every output (and local, except the der(...) variables) from the current state, inputs and
 * time; called lazily by the wrapper before outputs are read after an input, the state or the time changed. */
fmi2Status model_update(ModelInstance *inst);

#if MODEL_HAS_CS
/* Advance the model from inst->d.time by h > 0 (the wrapper sets the new time afterwards). On fmi2Discard
 * or fmi2Error the model must leave its state as it was before the call. */
fmi2Status model_do_step(ModelInstance *inst, double h);
#endif

#if MODEL_HAS_ME
/* Fill inst->d.r[DERIVATIVE_VRS[k]] from the current state (STATE_VRS), inputs and time. Called by the
 * wrapper (after model_update) when the derivatives are read: fmi2GetDerivatives, or a get of a der(...)
 * variable in either interface type. */
fmi2Status model_derivatives(ModelInstance *inst);
#endif

/* Called when a Real input is set (after the finite-value check): a model may log a value it will treat
 * specially (the plant clamps negative tensions). vr is the value reference. */
void model_input_set(ModelInstance *inst, unsigned int vr, double value);

#endif
