/*
 * fmu_instance.h - the model contract: what one model file and the shared code between it and an FMI API
 * (fmu_core.c, the FMI 2.0 wrapper fmi2_wrapper.c, the FMI 3.0 wrapper fmi3_wrapper.c) agree on.
 *
 * It is independent of the FMI version: its own status (ModelStatus) and interface type (ModelInterface),
 * plain double / int values, no FMI header. Each wrapper owns its API's state machine, argument checks and
 * logger and maps its own types to and from these; fmu_core.c holds what the two wrappers share (logging,
 * FMU state and serialization, the generic get/set rules of every variable). A model file implements the
 * few model_* functions below and reads and writes its variables in inst->d.r / .i / .b through the
 * generated VR_* macros (model_vars.h).
 * All persistent data of an instance lives in ModelData, a plain struct without pointers, so that an FMU
 * state is a copy and serialization is a byte copy.
 */
#ifndef FMU_INSTANCE_H
#define FMU_INSTANCE_H

#include <math.h>

#include "model_vars.h"

/* The outcome of a model function or of the shared core, in increasing severity (the order of fmi2Status and
 * fmi3Status, to which the wrappers map it): OK; Warning, the result is usable; Discard, a step was not
 * taken and the state is as before; Error, this call failed (the instance may be used again after a
 * correction, e.g. of a parameter); Fatal, the instance is unusable. */
typedef enum { MODEL_OK, MODEL_WARNING, MODEL_DISCARD, MODEL_ERROR, MODEL_FATAL } ModelStatus;

/* The interface an instance was created for. The values are stored in FMU states (and serializations). */
typedef enum { MODEL_ME = 0, MODEL_CS = 1 } ModelInterface; /* Model Exchange, Co-Simulation */

#define MODEL_SCRATCH 16
/* room for a model's parameter cache: an n-cable CDPR model (CDPR_NCABLES > 4, from the build) needs more */
#if defined(CDPR_NCABLES) && CDPR_NCABLES > 4
#define MODEL_CACHE_BYTES (512 + 48 * (CDPR_NCABLES - 4))
#else
#define MODEL_CACHE_BYTES 512
#endif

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
    /* model-private persistent doubles that are no variable (variables.toml's private_reals; e.g. the
     * controller's identification samples) */
    double private_r[N_PRIVATE_REAL_ALLOC];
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
    int machine_state;            /* one of the MS_* bits of the wrapper's state machine (fmi2_wrapper.c or
                                     fmi3_internal.h) */
    ModelInterface type;
    char name[128];
    int logging_on;
    double stop_time;
    int stop_time_defined;
} ModelInstance; /* the first member of each wrapper's own instance struct, which adds its logger */

/* Log a message through the importer's logger (always for warnings and errors; info only if logging is on).
 * Defined in fmu_core.c. */
void fmu_log(const ModelInstance *inst, ModelStatus status, const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* 1 when the parameter value v is finite and > lo (strict) or >= lo (not strict); otherwise logs an error naming
 * the parameter and returns 0. Defined in fmu_core.c. */
int fmu_check_parameter(const ModelInstance *inst, const char *name, double v, double lo, int strict);

/* The number n >= 1 of equal fixed-step substeps of a communication step h, none longer than integrator_step
 * (but for a relative 1e-12, so that h = k integrator_step takes k); 0, with a logged warning, when that would
 * be more than 1e8 (the step is then to be discarded). Defined in fmu_core.c. */
long fmu_substeps(const ModelInstance *inst, double h, double integrator_step);

/* 1 when v is a whole number in [lo, hi]: the check of a Real parameter that counts or selects (NaN: 0). */
static inline int fmu_whole_number(double v, double lo, double hi) { return v >= lo && v <= hi && v == floor(v); }

/* ---- implemented by each model file ---- */

/* Called when the instance leaves initialization mode (and before outputs are read in it): check parameters,
 * set the initial state and outputs. Return MODEL_OK, or MODEL_ERROR after logging which parameter is wrong. */
ModelStatus model_initialize(ModelInstance *inst);

/* Recompute every output (and local, except the der(...) variables) from the current state, inputs and
 * time; called lazily by the wrapper before outputs are read after an input, the state or the time changed. */
ModelStatus model_update(ModelInstance *inst);

#if MODEL_HAS_CS
/* Advance the model from inst->d.time by h > 0 (the wrapper sets the new time afterwards). On MODEL_DISCARD
 * or MODEL_ERROR the model must leave its state as it was before the call. */
ModelStatus model_do_step(ModelInstance *inst, double h);
#endif

#if MODEL_HAS_ME
/* Fill inst->d.r[DERIVATIVE_VRS[k]] from the current state (STATE_VRS), inputs and time. Called by the
 * wrapper (after model_update) when the derivatives are read: fmi2GetDerivatives /
 * fmi3GetContinuousStateDerivatives, or a get of a der(...) variable in either interface type. */
ModelStatus model_derivatives(ModelInstance *inst);
#endif

#if MODEL_HAS_INPUT_HOOK
/* Called when a Real input is set (after the finite-value check), only in a model whose variables.toml has
 * input_hook = true: it may log a value it will treat specially (the plant clamps negative tensions) or keep
 * an input continuous (the elastic plant's rest lengths). vr is the value reference. */
void model_input_set(ModelInstance *inst, unsigned int vr, double value);
#endif

#if MODEL_HAS_STATE_HOOK
/* Called before an FMU state is taken (restore = 0: fmi2GetFMUstate, fmi3GetFMUState) or restored (restore = 1:
 * fmi2SetFMUstate, fmi3SetFMUState), only in a model whose variables.toml has state_hook = true (the test
 * double tests/fmus/faulty): a status over MODEL_WARNING refuses the call (the hook logs why), the instance
 * left unchanged. */
ModelStatus model_state_hook(ModelInstance *inst, int restore);
#endif

#endif
