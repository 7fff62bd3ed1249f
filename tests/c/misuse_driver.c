/*
 * misuse_driver.c - FMI 2.0 API misuse of one FMU, linked directly with the FMU's C sources (no shared
 * library, no Python), so that .ci/sanitize.sh can build it with -fsanitize=address,undefined and see every
 * memory or undefined-behaviour error the misuse could provoke.
 *
 * It is generic over the project's FMUs: the generated model_vars.h of the FMU it is compiled with tells it
 * the variables (inputs, parameters, outputs) and interfaces. Sequences: fmi2Instantiate with bad arguments;
 * every function with a NULL component; bad arguments on a running instance (NULL arrays, unknown value
 * references, outputs and fixed parameters set, NaN, inf and 1e300 inputs, doStep with h <= 0 or a wrong
 * time); n = 0 calls; FMU state misuse (NULL, garbage and truncated serializations); wrong call order;
 * reset and reuse; free without terminate in every state; 200 instances; 4 threads against a serial run;
 * and a long random sequence of calls with random (often invalid) arguments.
 *
 * Exit status 0 when every expected status was returned, 1 otherwise (the sanitizers abort on their own).
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model_vars.h"

#define H 1e-3
#define N_INSTANCES 200
#define N_THREADS 4
#define N_THREAD_STEPS 500
#define N_RANDOM_CALLS 30000

typedef struct {
    long lines;
    long errors;
} LogCount;

static int failures = 0;
static long checks = 0;
static int verbose = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    char text[4096];
    va_list args;
    LogCount *count = (LogCount *)env;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "(null)", args); /* the FMU escapes every '%' */
    va_end(args);
    if (count) {
        count->lines++;
        if (status >= fmi2Error) count->errors++;
    }
    if (verbose) fprintf(stderr, "  [%s %d %s] %s\n", name ? name : "?", (int)status, category ? category : "?", text);
}

static void *alloc_memory(size_t n, size_t size) { return calloc(n, size); }
static void free_memory(void *p) { free(p); }

static pthread_mutex_t check_lock = PTHREAD_MUTEX_INITIALIZER;

static void check_status(int got, int want, const char *what, int line) {
    pthread_mutex_lock(&check_lock);
    checks++;
    if (got != want) {
        failures++;
        fprintf(stderr, "misuse_driver.c:%d: %s returned %d, expected %d\n", line, what, got, want);
    }
    pthread_mutex_unlock(&check_lock);
}

#define EXPECT(expr, want) check_status((int)(expr), (int)(want), #expr, __LINE__)

/* a refusal: fmi2Error and exactly one more error line in the log */
#define REFUSED(count, expr)                                                                   \
    do {                                                                                       \
        long before_ = (count)->errors;                                                        \
        check_status((int)(expr), fmi2Error, #expr, __LINE__);                                 \
        check_status((int)((count)->errors - before_), 1, "error lines of " #expr, __LINE__); \
    } while (0)

static int first_real(int causality, int variability) {
    int k;
    for (k = 0; k < N_REAL; k++)
        if ((int)REAL_VARS[k].causality == causality && (variability < 0 || (int)REAL_VARS[k].variability == variability))
            return k;
    return -1;
}

static fmi2Component make(const char *name, LogCount *count, fmi2CallbackFunctions *cb, fmi2Type type) {
    cb->logger = logger;
    cb->allocateMemory = alloc_memory;
    cb->freeMemory = free_memory;
    cb->stepFinished = NULL;
    cb->componentEnvironment = count;
    return fmi2Instantiate(name, type, MODEL_GUID, "file:///nonexistent", cb, fmi2False, fmi2False);
}

static void init(fmi2Component c) {
    EXPECT(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT(fmi2EnterInitializationMode(c), fmi2OK);
    EXPECT(fmi2ExitInitializationMode(c), fmi2OK);
}

/* The inputs at step k: each input's start value times 1 + 1 % sin(...). */
static void set_inputs(fmi2Component c, int k) {
    fmi2ValueReference vr[N_REAL_ALLOC];
    fmi2Real v[N_REAL_ALLOC];
    size_t n = 0;
    int j;
    for (j = 0; j < N_REAL; j++) {
        if (REAL_VARS[j].causality != CAUS_INPUT) continue;
        vr[n] = (fmi2ValueReference)j;
        v[n] = REAL_VARS[j].start * (1.0 + 0.01 * sin(0.3 * k + (double)n));
        n++;
    }
    EXPECT(fmi2SetReal(c, vr, n, v), fmi2OK);
}

/* Step n times from t with varying inputs; the Real outputs after each step go to rows (n x N_REAL). */
static double run_steps(fmi2Component c, double t, int n, double *rows) {
    fmi2ValueReference all[N_REAL_ALLOC];
    int k, j;
    for (j = 0; j < N_REAL; j++) all[j] = (fmi2ValueReference)j;
    for (k = 0; k < n; k++) {
        set_inputs(c, k);
        EXPECT(fmi2DoStep(c, t, H, fmi2True), fmi2OK);
        t += H;
        if (rows) EXPECT(fmi2GetReal(c, all, N_REAL, rows + (size_t)k * N_REAL), fmi2OK);
    }
    return t;
}

/* ---------------------------------------------------------------- sequences */

static void instantiate_refusals(void) {
    fmi2CallbackFunctions cb;
    LogCount count = {0, 0};
    cb.logger = logger;
    cb.allocateMemory = alloc_memory;
    cb.freeMemory = free_memory;
    cb.stepFinished = NULL;
    cb.componentEnvironment = &count;
    EXPECT(fmi2Instantiate(NULL, fmi2CoSimulation, MODEL_GUID, "", &cb, 0, 0) == NULL, 1);
    EXPECT(fmi2Instantiate("", fmi2CoSimulation, MODEL_GUID, "", &cb, 0, 0) == NULL, 1);
    EXPECT(fmi2Instantiate("x", fmi2CoSimulation, NULL, "", &cb, 0, 0) == NULL, 1);
    EXPECT(fmi2Instantiate("x", fmi2CoSimulation, "{not-the-guid}", "", &cb, 0, 0) == NULL, 1);
    EXPECT(fmi2Instantiate("x", (fmi2Type)7, MODEL_GUID, "", &cb, 0, 0) == NULL, 1);
    EXPECT(fmi2Instantiate("x", fmi2CoSimulation, "{not-the-guid}", NULL, NULL, 0, 0) == NULL, 1);
#if !MODEL_HAS_ME
    EXPECT(fmi2Instantiate("x", fmi2ModelExchange, MODEL_GUID, "", &cb, 0, 0) == NULL, 1);
#endif
    EXPECT(count.errors >= 5, 1);
    fmi2FreeInstance(NULL);
}

static void null_component(void) {
    fmi2ValueReference vr[2] = {0, 1};
    fmi2Real r[2];
    fmi2Integer i[2];
    fmi2Boolean b[2];
    fmi2String s[2];
    fmi2FMUstate state = NULL;
    size_t size = 0;
    fmi2Byte bytes[16];
    fmi2Status st;
    fmi2EventInfo info;
    fmi2Boolean flag;
    EXPECT(fmi2SetDebugLogging(NULL, fmi2True, 0, NULL), fmi2Error);
    EXPECT(fmi2SetupExperiment(NULL, 0, 0.0, 0.0, 0, 0.0), fmi2Error);
    EXPECT(fmi2EnterInitializationMode(NULL), fmi2Error);
    EXPECT(fmi2ExitInitializationMode(NULL), fmi2Error);
    EXPECT(fmi2Terminate(NULL), fmi2Error);
    EXPECT(fmi2Reset(NULL), fmi2Error);
    EXPECT(fmi2GetReal(NULL, vr, 2, r), fmi2Error);
    EXPECT(fmi2GetInteger(NULL, vr, 2, i), fmi2Error);
    EXPECT(fmi2GetBoolean(NULL, vr, 2, b), fmi2Error);
    EXPECT(fmi2GetString(NULL, vr, 2, s), fmi2Error);
    EXPECT(fmi2SetReal(NULL, vr, 2, r), fmi2Error);
    EXPECT(fmi2SetInteger(NULL, vr, 2, i), fmi2Error);
    EXPECT(fmi2SetBoolean(NULL, vr, 2, b), fmi2Error);
    EXPECT(fmi2SetString(NULL, vr, 2, s), fmi2Error);
    EXPECT(fmi2GetFMUstate(NULL, &state), fmi2Error);
    EXPECT(fmi2SetFMUstate(NULL, state), fmi2Error);
    EXPECT(fmi2FreeFMUstate(NULL, &state), fmi2Error);
    EXPECT(fmi2SerializedFMUstateSize(NULL, state, &size), fmi2Error);
    EXPECT(fmi2SerializeFMUstate(NULL, state, bytes, sizeof bytes), fmi2Error);
    EXPECT(fmi2DeSerializeFMUstate(NULL, bytes, sizeof bytes, &state), fmi2Error);
    EXPECT(fmi2GetDirectionalDerivative(NULL, vr, 1, vr, 1, r, r), fmi2Error);
    EXPECT(fmi2SetRealInputDerivatives(NULL, vr, 1, i, r), fmi2Error);
    EXPECT(fmi2GetRealOutputDerivatives(NULL, vr, 1, i, r), fmi2Error);
    EXPECT(fmi2DoStep(NULL, 0.0, H, fmi2True), fmi2Error);
    EXPECT(fmi2CancelStep(NULL), fmi2Error);
    EXPECT(fmi2GetStatus(NULL, fmi2DoStepStatus, &st), fmi2Error);
    EXPECT(fmi2GetRealStatus(NULL, fmi2LastSuccessfulTime, r), fmi2Error);
    EXPECT(fmi2GetIntegerStatus(NULL, fmi2DoStepStatus, i), fmi2Error);
    EXPECT(fmi2GetBooleanStatus(NULL, fmi2Terminated, b), fmi2Error);
    EXPECT(fmi2GetStringStatus(NULL, fmi2PendingStatus, s), fmi2Error);
    EXPECT(fmi2EnterEventMode(NULL), fmi2Error);
    EXPECT(fmi2NewDiscreteStates(NULL, &info), fmi2Error);
    EXPECT(fmi2EnterContinuousTimeMode(NULL), fmi2Error);
    EXPECT(fmi2CompletedIntegratorStep(NULL, fmi2True, &flag, &flag), fmi2Error);
    EXPECT(fmi2SetTime(NULL, 0.0), fmi2Error);
    EXPECT(fmi2SetContinuousStates(NULL, r, 2), fmi2Error);
    EXPECT(fmi2GetDerivatives(NULL, r, 2), fmi2Error);
    EXPECT(fmi2GetEventIndicators(NULL, r, 0), fmi2Error);
    EXPECT(fmi2GetContinuousStates(NULL, r, 2), fmi2Error);
    EXPECT(fmi2GetNominalsOfContinuousStates(NULL, r, 2), fmi2Error);
}

static void bad_arguments(void) {
    fmi2CallbackFunctions cb;
    LogCount count = {0, 0};
    fmi2Component c = make("bad-arguments", &count, &cb, fmi2CoSimulation);
    int out = first_real(CAUS_OUTPUT, -1), par = first_real(CAUS_PARAMETER, VAR_FIXED), in = first_real(CAUS_INPUT, -1);
    fmi2ValueReference vr[3], unknown[2] = {0, (fmi2ValueReference)N_REAL}, huge_vr[1] = {0xFFFFFFFFu};
    fmi2Real r[3] = {1.0, 2.0, 3.0}, bad[1];
    fmi2Integer iv[1];
    fmi2Boolean bv[1] = {fmi2True};
    fmi2FMUstate state = NULL;
    fmi2Byte garbage[64];
    double t;
    EXPECT(c != NULL, 1);
    if (!c) return;
    init(c);
    t = run_steps(c, 0.0, 5, NULL);
    vr[0] = (fmi2ValueReference)out;
    vr[1] = (fmi2ValueReference)par;
    vr[2] = (fmi2ValueReference)out;
    REFUSED(&count, fmi2GetReal(c, NULL, 2, r));
    REFUSED(&count, fmi2GetReal(c, vr, 2, NULL));
    REFUSED(&count, fmi2SetReal(c, NULL, 1, r));
    REFUSED(&count, fmi2SetReal(c, vr, 1, NULL));
    REFUSED(&count, fmi2GetReal(c, unknown, 2, r));
    REFUSED(&count, fmi2GetReal(c, huge_vr, 1, r));
    REFUSED(&count, fmi2SetReal(c, unknown, 2, r));
    REFUSED(&count, fmi2GetInteger(c, unknown, 1, iv));
    REFUSED(&count, fmi2SetInteger(c, huge_vr, 1, iv));
    REFUSED(&count, fmi2GetBoolean(c, huge_vr, 1, bv));
    REFUSED(&count, fmi2SetBoolean(c, huge_vr, 1, bv));
    REFUSED(&count, fmi2GetString(c, unknown, 1, NULL));
    REFUSED(&count, fmi2SetReal(c, vr, 1, r));     /* an output */
    REFUSED(&count, fmi2SetReal(c, vr + 1, 1, r)); /* a fixed parameter after initialization */
    if (in >= 0) {
        fmi2ValueReference ivr[1] = {(fmi2ValueReference)in};
        bad[0] = NAN;
        REFUSED(&count, fmi2SetReal(c, ivr, 1, bad));
        bad[0] = -INFINITY;
        REFUSED(&count, fmi2SetReal(c, ivr, 1, bad));
    }
    REFUSED(&count, fmi2DoStep(c, t, 0.0, fmi2True));
    REFUSED(&count, fmi2DoStep(c, t, -H, fmi2True));
    REFUSED(&count, fmi2DoStep(c, t, NAN, fmi2True));
    REFUSED(&count, fmi2DoStep(c, t, INFINITY, fmi2True));
    REFUSED(&count, fmi2DoStep(c, t + 1.0, H, fmi2True));
    REFUSED(&count, fmi2DoStep(c, 0.0, H, fmi2True));
    REFUSED(&count, fmi2DoStep(c, NAN, H, fmi2True));
    REFUSED(&count, fmi2GetRealStatus(c, fmi2LastSuccessfulTime, NULL));
    REFUSED(&count, fmi2GetFMUstate(c, NULL));
    REFUSED(&count, fmi2SetFMUstate(c, NULL));
    memset(garbage, 0xAB, sizeof garbage);
    REFUSED(&count, fmi2DeSerializeFMUstate(c, garbage, sizeof garbage, &state));
    EXPECT(state == NULL, 1);
    REFUSED(&count, fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0));
    REFUSED(&count, fmi2EnterInitializationMode(c));
    REFUSED(&count, fmi2ExitInitializationMode(c));
    REFUSED(&count, fmi2SetDebugLogging(c, fmi2True, 3, NULL));
    REFUSED(&count, fmi2SetRealInputDerivatives(c, vr, 1, iv, r));
    REFUSED(&count, fmi2CancelStep(c));
    /* n = 0 with NULL arrays is valid */
    EXPECT(fmi2GetReal(c, NULL, 0, NULL), fmi2OK);
    EXPECT(fmi2SetReal(c, NULL, 0, NULL), fmi2OK);
    EXPECT(fmi2GetBoolean(c, NULL, 0, NULL), fmi2OK);
    EXPECT(fmi2SetInteger(c, NULL, 0, NULL), fmi2OK);
    /* still working */
    run_steps(c, t, 5, NULL);
    fmi2FreeInstance(c);
}

static void huge_inputs(void) {
    fmi2CallbackFunctions cb;
    LogCount count = {0, 0};
    fmi2Component c = make("huge", &count, &cb, fmi2CoSimulation);
    fmi2ValueReference vr[N_REAL_ALLOC];
    fmi2Real v[N_REAL_ALLOC], out[N_REAL_ALLOC];
    static const double values[4] = {1e300, -1e300, 1e-300, 1.7976931348623157e308};
    size_t n = 0;
    int j, k;
    double t = 0.0;
    for (j = 0; j < N_REAL; j++)
        if (REAL_VARS[j].causality == CAUS_INPUT) vr[n++] = (fmi2ValueReference)j;
    init(c);
    for (k = 0; k < 4 && n > 0; k++) {
        fmi2Status st;
        for (j = 0; j < (int)n; j++) v[j] = values[k];
        EXPECT(fmi2SetReal(c, vr, n, v) <= fmi2Warning, 1);
        st = fmi2DoStep(c, t, H, fmi2True);
        EXPECT(st == fmi2OK || st == fmi2Warning || st == fmi2Discard, 1);
        if (st == fmi2Discard) break;
        t += H;
        st = fmi2GetReal(c, vr, n, out); /* the inputs read back as given */
        EXPECT(st <= fmi2Warning || st == fmi2Error, 1);
    }
    fmi2FreeInstance(c);
}

static void state_misuse(void) {
    fmi2CallbackFunctions cb;
    LogCount count = {0, 0};
    fmi2Component c = make("states", &count, &cb, fmi2CoSimulation);
    fmi2FMUstate state = NULL, copy = NULL;
    size_t size = 0;
    fmi2Byte *bytes;
    double rows_a[10 * N_REAL_ALLOC], rows_b[10 * N_REAL_ALLOC], t;
    init(c);
    t = run_steps(c, 0.0, 3, NULL);
    EXPECT(fmi2GetFMUstate(c, &state), fmi2OK);
    EXPECT(fmi2GetFMUstate(c, &state), fmi2OK); /* reuses the buffer */
    EXPECT(fmi2SerializedFMUstateSize(c, state, &size), fmi2OK);
    bytes = (fmi2Byte *)malloc(size + 8);
    REFUSED(&count, fmi2SerializedFMUstateSize(c, state, NULL));
    REFUSED(&count, fmi2SerializeFMUstate(c, state, bytes, size - 1));
    EXPECT(fmi2SerializeFMUstate(c, state, bytes, size), fmi2OK);
    REFUSED(&count, fmi2DeSerializeFMUstate(c, bytes, size - 8, &copy));
    REFUSED(&count, fmi2DeSerializeFMUstate(c, bytes, size + 8, &copy));
    bytes[0] ^= 0x5A;
    REFUSED(&count, fmi2DeSerializeFMUstate(c, bytes, size, &copy));
    bytes[0] ^= 0x5A;
    { /* an intact header over an impossible machine state (SavedState: magic, size, guid[64], type, state) */
        static const int impossible[3] = {0, 0xFF, 1 << 7};
        int saved_ms, j;
        memcpy(&saved_ms, bytes + 76, sizeof saved_ms);
        for (j = 0; j < 3; j++) {
            memcpy(bytes + 76, &impossible[j], sizeof(int));
            REFUSED(&count, fmi2DeSerializeFMUstate(c, bytes, size, &copy));
            EXPECT(copy == NULL, 1);
        }
        memcpy(bytes + 76, &saved_ms, sizeof saved_ms);
    }
    EXPECT(fmi2DeSerializeFMUstate(c, bytes, size, &copy), fmi2OK);
    run_steps(c, t, 10, rows_a);
    EXPECT(fmi2SetFMUstate(c, copy), fmi2OK);
    run_steps(c, t, 10, rows_b);
    EXPECT(memcmp(rows_a, rows_b, sizeof(double) * 10 * N_REAL) == 0, 1);
    EXPECT(fmi2FreeFMUstate(c, &state), fmi2OK);
    EXPECT(state == NULL, 1);
    EXPECT(fmi2FreeFMUstate(c, &state), fmi2OK); /* freeing NULL is harmless */
    EXPECT(fmi2FreeFMUstate(c, &copy), fmi2OK);
    REFUSED(&count, fmi2FreeFMUstate(c, NULL));
    free(bytes);
    fmi2FreeInstance(c);
}

static void lifecycle(void) {
    fmi2CallbackFunctions cb;
    LogCount count = {0, 0};
    double a[20 * N_REAL_ALLOC], b[20 * N_REAL_ALLOC];
    fmi2Component c, fresh;
    int stage;
    /* terminate, then step: refused; reset, then reuse: like a fresh instance */
    c = make("reused", &count, &cb, fmi2CoSimulation);
    EXPECT(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, 0.01), fmi2OK);
    EXPECT(fmi2EnterInitializationMode(c), fmi2OK);
    EXPECT(fmi2ExitInitializationMode(c), fmi2OK);
    run_steps(c, 0.0, 10, NULL);
    REFUSED(&count, fmi2DoStep(c, 0.01, H, fmi2True)); /* past the stop time */
    EXPECT(fmi2Terminate(c), fmi2OK);
    REFUSED(&count, fmi2DoStep(c, 0.01, H, fmi2True));
    REFUSED(&count, fmi2Terminate(c));
    EXPECT(fmi2Reset(c), fmi2OK);
    init(c);
    fresh = make("fresh", &count, &cb, fmi2CoSimulation);
    init(fresh);
    run_steps(c, 0.0, 20, a);
    run_steps(fresh, 0.0, 20, b);
    EXPECT(memcmp(a, b, sizeof(double) * 20 * N_REAL) == 0, 1);
    fmi2FreeInstance(c);
    fmi2FreeInstance(fresh);
    /* free without terminate, in every state */
    for (stage = 0; stage < 5; stage++) {
        c = make("free", &count, &cb, fmi2CoSimulation);
        if (stage >= 1) EXPECT(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
        if (stage >= 2) EXPECT(fmi2EnterInitializationMode(c), fmi2OK);
        if (stage >= 3) {
            EXPECT(fmi2ExitInitializationMode(c), fmi2OK);
            run_steps(c, 0.0, 3, NULL);
        }
        if (stage >= 4) REFUSED(&count, fmi2DoStep(c, 5.0, H, fmi2True));
        fmi2FreeInstance(c);
    }
#if MODEL_HAS_ME
    {
        fmi2Real x[N_STATES_ALLOC], dx[N_STATES_ALLOC + 1];
        int k;
        c = make("me", &count, &cb, fmi2ModelExchange);
        init(c);
        REFUSED(&count, fmi2DoStep(c, 0.0, H, fmi2True));
        EXPECT(fmi2EnterContinuousTimeMode(c), fmi2OK);
        EXPECT(fmi2GetContinuousStates(c, x, N_STATES), fmi2OK);
        REFUSED(&count, fmi2GetContinuousStates(c, x, N_STATES + 1));
        REFUSED(&count, fmi2GetDerivatives(c, NULL, N_STATES));
        REFUSED(&count, fmi2GetDerivatives(c, dx, N_STATES + 1));
        x[0] = NAN;
        REFUSED(&count, fmi2SetContinuousStates(c, x, N_STATES));
        for (k = 0; k < N_STATES; k++) x[k] = 1e300;
        EXPECT(fmi2SetContinuousStates(c, x, N_STATES), fmi2OK);
        {
            fmi2Status st = fmi2GetDerivatives(c, dx, N_STATES);
            EXPECT(st == fmi2OK || st == fmi2Error, 1);
        }
        REFUSED(&count, fmi2SetTime(c, NAN));
        fmi2FreeInstance(c);
    }
#endif
}

static void many_instances(void) {
    static fmi2Component c[N_INSTANCES];
    static fmi2CallbackFunctions cb[N_INSTANCES];
    static LogCount count[N_INSTANCES];
    static double first[2 * N_REAL_ALLOC], rows[2 * N_REAL_ALLOC];
    int k;
    for (k = 0; k < N_INSTANCES; k++) {
        char name[32];
        snprintf(name, sizeof name, "instance%d", k);
        c[k] = make(name, &count[k], &cb[k], fmi2CoSimulation);
        EXPECT(c[k] != NULL, 1);
        if (c[k]) init(c[k]);
    }
    for (k = 0; k < N_INSTANCES; k++) {
        if (!c[k]) continue;
        run_steps(c[k], 0.0, 2, k == 0 ? first : rows);
        if (k > 0) EXPECT(memcmp(first, rows, sizeof(double) * 2 * N_REAL) == 0, 1);
    }
    for (k = 0; k < N_INSTANCES; k++) {
        EXPECT(count[k].errors, 0);
        fmi2FreeInstance(c[k]);
    }
}

typedef struct {
    double rows[N_THREAD_STEPS * N_REAL_ALLOC];
    int ok;
} ThreadRun;

static void *thread_main(void *arg) {
    ThreadRun *run = (ThreadRun *)arg;
    fmi2CallbackFunctions cb;
    LogCount count = {0, 0};
    fmi2Component c = make("thread", &count, &cb, fmi2CoSimulation);
    run->ok = c != NULL;
    if (!c) return NULL;
    init(c);
    run_steps(c, 0.0, N_THREAD_STEPS, run->rows);
    fmi2FreeInstance(c);
    return NULL;
}

static void threads(void) {
    static ThreadRun serial, runs[N_THREADS];
    pthread_t th[N_THREADS];
    int k;
    thread_main(&serial);
    for (k = 0; k < N_THREADS; k++) EXPECT(pthread_create(&th[k], NULL, thread_main, &runs[k]), 0);
    for (k = 0; k < N_THREADS; k++) {
        EXPECT(pthread_join(th[k], NULL), 0);
        EXPECT(runs[k].ok, 1);
        EXPECT(memcmp(runs[k].rows, serial.rows, sizeof(double) * N_THREAD_STEPS * N_REAL) == 0, 1);
    }
}

/* ---------------------------------------------------------------- random sequences */

static uint64_t rng_state = 0x9E3779B97F4A7C15ull;

static uint64_t rnd(void) {
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return rng_state;
}

static double rnd_value(void) {
    static const double special[8] = {0.0, -0.0, 1e300, -1e300, 1e-320, 1.0, -5.0, 2.5};
    switch (rnd() % 6) {
    case 0: return NAN;
    case 1: return (rnd() & 1) ? INFINITY : -INFINITY;
    case 2: return special[rnd() % 8];
    default: return ((double)(rnd() % 2000001) - 1000000.0) * 1e-3;
    }
}

static void random_calls(void) {
    fmi2CallbackFunctions cb;
    LogCount count = {0, 0};
    fmi2Type type = fmi2CoSimulation;
    fmi2Component c = make("random", &count, &cb, type);
    fmi2FMUstate state = NULL;
    fmi2Byte *bytes = NULL;
    size_t bytes_size = 0;
    double t = 0.0;
    long k, bad = 0;
    for (k = 0; k < N_RANDOM_CALLS; k++) {
        fmi2ValueReference vr[4];
        fmi2Real r[4];
        fmi2Integer iv[4];
        fmi2Boolean bv[4];
        fmi2Real x[N_STATES_ALLOC + 1];
        size_t n = rnd() % 5, j;
        int st = 0, which = (int)(rnd() % 20);
        for (j = 0; j < N_STATES_ALLOC + 1; j++) x[j] = rnd_value();
        for (j = 0; j < n; j++) {
            vr[j] = (rnd() % 8 == 0) ? (fmi2ValueReference)(rnd() % 0xFFFFFFFFu) : (fmi2ValueReference)(rnd() % (N_REAL + 1));
            r[j] = rnd_value();
            iv[j] = (fmi2Integer)(rnd() % 3);
            bv[j] = (fmi2Boolean)(rnd() % 2);
        }
        switch (which) {
        case 0: st = fmi2SetupExperiment(c, 0, 0.0, rnd() % 4 ? 0.0 : rnd_value(), (fmi2Boolean)(rnd() % 2), rnd_value()); break;
        case 1: st = fmi2EnterInitializationMode(c); break;
        case 2: st = fmi2ExitInitializationMode(c); break;
        case 3:
        case 4: {
            /* mostly H; else invalid steps, or one so long that it is discarded (never minutes of RK4) */
            static const double steps[8] = {H / 3, 0.0, -H, NAN, INFINITY, 1e12, 1e-300, 2 * H};
            double h = rnd() % 4 ? H : steps[rnd() % 8];
            double at = rnd() % 4 ? t : rnd_value();
            fmi2Real last = 0.0;
            st = fmi2DoStep(c, at, h, fmi2True);
            if (fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &last) == fmi2OK) t = last;
            break;
        }
        case 5: st = fmi2GetReal(c, rnd() % 10 ? vr : NULL, n, rnd() % 10 ? r : NULL); break;
        case 6: st = fmi2SetReal(c, rnd() % 10 ? vr : NULL, n, rnd() % 10 ? r : NULL); break;
        case 7: st = fmi2GetBoolean(c, vr, n, bv); break;
        case 8: st = fmi2SetInteger(c, vr, n, iv); break;
        case 9: st = fmi2GetFMUstate(c, &state); break;
        case 10: st = fmi2SetFMUstate(c, state); break;
        case 11: st = fmi2FreeFMUstate(c, &state); break;
        case 12:
            if (state && fmi2SerializedFMUstateSize(c, state, &bytes_size) == fmi2OK) {
                free(bytes);
                bytes = (fmi2Byte *)malloc(bytes_size);
                st = fmi2SerializeFMUstate(c, state, bytes, bytes_size);
                if (bytes_size > 8 && rnd() % 2) bytes[rnd() % bytes_size] ^= (fmi2Byte)(1 + rnd() % 255);
            }
            break;
        case 13:
            if (bytes) {
                fmi2FMUstate tmp = NULL;
                st = fmi2DeSerializeFMUstate(c, bytes, rnd() % 3 ? bytes_size : bytes_size / 2, &tmp);
                if (tmp) fmi2FreeFMUstate(c, &tmp);
            }
            break;
        case 14: st = fmi2Terminate(c); break;
        case 15: st = fmi2Reset(c); t = 0.0; break;
        case 16: st = fmi2SetTime(c, rnd_value()); break;
        case 17: st = fmi2SetContinuousStates(c, x, N_STATES); break;
        case 18: st = (rnd() % 2) ? fmi2EnterContinuousTimeMode(c) : fmi2EnterEventMode(c); break;
        case 19:
            if (rnd() % 50 == 0) { /* free (maybe holding a state) and start again, maybe the other interface */
                if (state) fmi2FreeFMUstate(c, &state);
                fmi2FreeInstance(c);
#if MODEL_HAS_ME
                type = (rnd() % 2) ? fmi2ModelExchange : fmi2CoSimulation;
#endif
                c = make("random", &count, &cb, type);
                t = 0.0;
            } else {
                st = fmi2GetDerivatives(c, x, rnd() % 2 ? N_STATES : N_STATES + 1);
            }
            break;
        default: break;
        }
        if (st < fmi2OK || st > fmi2Fatal) bad++;
    }
    if (state) fmi2FreeFMUstate(c, &state);
    fmi2FreeInstance(c);
    free(bytes);
    EXPECT(bad, 0);
    EXPECT(count.lines > 0, 1);
}

int main(int argc, char **argv) {
    (void)argv;
    verbose = argc > 1;
    instantiate_refusals();
    null_component();
    bad_arguments();
    huge_inputs();
    state_misuse();
    lifecycle();
    many_instances();
    threads();
    random_calls();
    printf("%s: %ld checks, %d failed\n", MODEL_IDENTIFIER_STRING, checks, failures);
    return failures ? 1 : 0;
}
