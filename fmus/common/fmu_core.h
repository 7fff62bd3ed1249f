/*
 * fmu_core.h - what the FMI 2.0 wrapper (fmi2_wrapper.c) and the FMI 3.0 wrapper (fmi3_wrapper.c with
 * fmi3_unsupported.c) share.
 *
 * Everything here is independent of the FMI version: logging, the allowed-state check, NULL and size checks,
 * start values, reset, the lazy refresh of outputs, which variable may be set in which state, FMU state
 * save / validate / serialize, the argument checks and bookkeeping of a Co-Simulation step, and the
 * Model Exchange state vector. The functions take the ModelInstance of fmu_instance.h and an FmuMachine:
 * the few things the two versions' state machines do differently (their state bits and names, the state a
 * discarded step leaves the instance in, the FMU state's magic number, two spellings). Each wrapper keeps
 * only its API: the exported fmi2* / fmi3* functions, their table of allowed states, and its logger.
 *
 * None of these functions is exported from an FMU (hidden visibility, also where an importer rebuilds the
 * sources without -fvisibility=hidden). Each takes `fn`, the API function's name, for its log lines, which
 * all read "<fn>: <problem>". A function that returns int answers 1 for "fine" and 0 after logging the error.
 */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include <math.h>
#include <stddef.h>

#include "fmu_instance.h"

#if defined(__GNUC__) && !defined(_WIN32)
#define FMU_CORE_HIDDEN __attribute__((visibility("hidden")))
#else
#define FMU_CORE_HIDDEN
#endif

/* Log an error in the category the tests and importers look for. */
#define FMU_ERROR(inst, ...) fmu_log((inst), MODEL_ERROR, "logStatusError", __VA_ARGS__)

/* One FMI version's state machine, as far as the shared code needs it. The states are single bits (so that
 * a function's allowed states are a mask); machine states are stored in FMU states with these values. */
typedef struct {
    int instantiated, init, step, event, continuous, error; /* the state bits (step: StepComplete / StepMode) */
    int step_discarded;           /* the state a step answered with Discard leaves the instance in (0: as it was) */
    int cs_states, me_states;     /* the states an FMU state of a CS / an ME instance may have been taken in */
    const char *const *names;     /* names[k]: the name of state 1 << k, for log lines */
    int n_names;
    unsigned int state_magic;     /* first word of every FMU state (and serialization) */
    const char *state_arg;        /* the API's name of the FMU state argument ("FMUstate" / "FMUState") */
    const char *foreign_state;    /* the log line's text after "<fn>: " for an FMU state of another FMU */
} FmuMachine;

/* ---- implemented by each wrapper: hand one formatted message to the importer's logger (if any) ---- */
FMU_CORE_HIDDEN void fmu_wrapper_emit(const ModelInstance *inst, ModelStatus status, const char *category,
                                      const char *message);

/* ---- state machine and argument checks ---- */
FMU_CORE_HIDDEN const char *fmu_core_state_name(const FmuMachine *m, int state);
/* Is the call allowed in the current state (a mask of state bits)? 0, silently, for a NULL instance. */
FMU_CORE_HIDDEN int fmu_core_allowed(ModelInstance *inst, const FmuMachine *m, const char *fn, int mask);
/* ptr must not be NULL when n > 0 elements are passed through it; arg is the parameter's name. */
FMU_CORE_HIDDEN int fmu_core_not_null(ModelInstance *inst, const char *fn, const void *ptr, size_t n,
                                      const char *arg);
/* Is the instance of interface type `type` (MODEL_CS / MODEL_ME)? */
FMU_CORE_HIDDEN int fmu_core_is_type(ModelInstance *inst, const char *fn, ModelInterface type);
/* An array argument: not NULL (when n > 0) and of exactly `expected` elements. */
FMU_CORE_HIDDEN int fmu_core_check_size(ModelInstance *inst, const char *fn, const void *ptr, size_t n,
                                        size_t expected);

/* ---- life cycle ---- */
/* A freshly allocated (zeroed) instance: its name, interface type, logging flag, state Instantiated and the
 * start values. The wrapper sets its logger afterwards. */
FMU_CORE_HIDDEN void fmu_core_init(ModelInstance *inst, const FmuMachine *m, const char *name,
                                   ModelInterface type, int logging_on);
/* Back to Instantiated with the start values (fmi2Reset / fmi3Reset). */
FMU_CORE_HIDDEN void fmu_core_reset(ModelInstance *inst, const FmuMachine *m);
/* Check and store the start time and the optional stop time. */
FMU_CORE_HIDDEN ModelStatus fmu_core_setup_experiment(ModelInstance *inst, const char *fn, double start_time,
                                                     int stop_time_defined, double stop_time);
/* model_initialize, then StepComplete / StepMode (CS) or EventMode (ME); on an error the instance stays in
 * InitializationMode, so that parameters can be corrected. */
FMU_CORE_HIDDEN ModelStatus fmu_core_exit_initialization(ModelInstance *inst, const FmuMachine *m);

/* ---- variables ---- */
/* Bring the outputs up to date before they are read (model_initialize first in Instantiated / Init). */
FMU_CORE_HIDDEN ModelStatus fmu_core_refresh(ModelInstance *inst, const FmuMachine *m);
/* fmu_core_refresh, then the der(...) variables (model_derivatives) unless they are up to date; for a model
 * without Model Exchange just fmu_core_refresh. */
FMU_CORE_HIDDEN ModelStatus fmu_core_refresh_derivatives(ModelInstance *inst, const FmuMachine *m);
/* Is Real storage index `index` (= FMI 2.0 value reference) one of the der(...) variables? */
static inline int fmu_core_is_derivative(unsigned int index) {
    return N_STATES > 0 && index >= DERIVATIVE_VR_FIRST && index < DERIVATIVE_VR_FIRST + N_STATES;
}

/* The set functions run these per value, so they are inline; only a refusal leaves the header. */

/* May this variable be set in the current state? (FMI 2.0 2.2.7 / FMI 3.0 2.2.5) */
static inline int fmu_core_settable(const ModelInstance *inst, const FmuMachine *m, const VarInfo *var) {
    int is_input = var->causality == CAUS_INPUT;
    int is_param = var->causality == CAUS_PARAMETER;
    int s = inst->machine_state;
    if (s == m->step || s == m->event) return is_input || (is_param && var->variability == VAR_TUNABLE);
    if (s == m->instantiated || s == m->init) return is_input || is_param;
    if (s == m->continuous) return is_input && var->variability == VAR_CONTINUOUS;
    return 0;
}
/* Log why `var` cannot be set now (to *value) and return 0. */
FMU_CORE_HIDDEN int fmu_core_refuse_set(ModelInstance *inst, const FmuMachine *m, const char *fn, const VarInfo *var,
                                        const double *value);
/* May `var` be set now to *value (value NULL for a non-Real variable: no finite check)? */
static inline int fmu_core_check_set(ModelInstance *inst, const FmuMachine *m, const char *fn, const VarInfo *var,
                                     const double *value) {
    if (fmu_core_settable(inst, m, var) && (!value || isfinite(*value))) return 1;
    return fmu_core_refuse_set(inst, m, fn, var, value);
}
/* After a variable was set: a parameter invalidates the model's cache of derived values (ModelData.cache). */
static inline void fmu_core_note_set(ModelInstance *inst, const VarInfo *var) {
    if (var->causality != CAUS_INPUT) inst->d.cache_valid = 0;
}
/* Store Real variable `index` (after fmu_core_check_set); an input is also reported to model_input_set
 * where the model has one (MODEL_HAS_INPUT_HOOK: variables.toml's input_hook). */
static inline void fmu_core_set_real(ModelInstance *inst, unsigned int index, double value) {
    inst->d.r[index] = value;
#if MODEL_HAS_INPUT_HOOK
    if (REAL_VARS[index].causality == CAUS_INPUT) model_input_set(inst, index, value);
#endif
    fmu_core_note_set(inst, &REAL_VARS[index]);
}

/* ---- FMU state: a plain copy of ModelData with a header, never a pointer; `fn` as above ---- */
FMU_CORE_HIDDEN ModelStatus fmu_core_get_state(ModelInstance *inst, const FmuMachine *m, const char *fn,
                                              void **state);
FMU_CORE_HIDDEN ModelStatus fmu_core_set_state(ModelInstance *inst, const FmuMachine *m, const char *fn,
                                              const void *state);
FMU_CORE_HIDDEN ModelStatus fmu_core_free_state(ModelInstance *inst, const FmuMachine *m, const char *fn,
                                               void **state);
FMU_CORE_HIDDEN ModelStatus fmu_core_state_size(ModelInstance *inst, const FmuMachine *m, const char *fn,
                                               const void *state, size_t *size);
FMU_CORE_HIDDEN ModelStatus fmu_core_serialize(ModelInstance *inst, const FmuMachine *m, const char *fn,
                                              const void *state, void *buffer, size_t size);
FMU_CORE_HIDDEN ModelStatus fmu_core_deserialize(ModelInstance *inst, const FmuMachine *m, const char *fn,
                                                const void *buffer, size_t size, void **state);

/* ---- Co-Simulation ---- */
/* Check t (the FMU's time, within 1e-9 relative), h > 0 and the stop time, then model_do_step: on success
 * the time advances to t + h; on Discard the state becomes m->step_discarded (if set), on Error m->error. */
FMU_CORE_HIDDEN ModelStatus fmu_core_do_step(ModelInstance *inst, const FmuMachine *m, const char *fn, double t,
                                            double h);

/* ---- Model Exchange ---- */
FMU_CORE_HIDDEN ModelStatus fmu_core_set_time(ModelInstance *inst, const char *fn, double time);
/* x[0 .. N_STATES-1] (the caller has checked the size): every value finite, then all stored. */
FMU_CORE_HIDDEN ModelStatus fmu_core_set_states(ModelInstance *inst, const char *fn, const double x[]);
/* The state vector / its derivatives / its nominals into out[0 .. N_STATES-1] (size checked by the caller). */
FMU_CORE_HIDDEN ModelStatus fmu_core_get_states(ModelInstance *inst, const FmuMachine *m, double out[]);
FMU_CORE_HIDDEN ModelStatus fmu_core_get_derivatives(ModelInstance *inst, const FmuMachine *m, double out[]);
FMU_CORE_HIDDEN void fmu_core_get_nominals(double out[]);

#endif
