/*
 * plan.c - executes the master's exchange plan in native code.
 *
 * The Python master (cdpr_cosim.cosim.algorithm) decides everything: which components, in which order,
 * which variables are read and written, where noise is added and what is recorded. It compiles that into
 * a plan: a short list of operations that is the same for every exchange step. This file only runs the
 * list, step after step (an operation of a component with its own, longer step only in the steps its
 * period and phase name), calling the FMUs' own fmi2 (or fmi3) functions through the pointers it is given, so
 * that an exchange step costs what its FMU calls cost. An FMI 3.0 component has its own operation variants
 * (SET3, GET3, DOSTEP3): its getters and setters take the number of values, its Booleans are C bool, its
 * doStep has out-arguments; the native engine picks the variant by the component's version. cdpr_cosim.cosim.algorithm runs the very same plan in
 * Python too (engine "python"), operation for operation; both give bit-identical results.
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <string.h>

#if defined(_WIN32)
#define PLAN_EXPORT __declspec(dllexport)
#else
#define PLAN_EXPORT __attribute__((visibility("default")))
#endif

/* run_ops is inlined into each loop, so that the fixed-step loop compiles as it did before it was shared */
#if defined(__GNUC__)
#define PLAN_INLINE static inline __attribute__((always_inline))
#else
#define PLAN_INLINE static inline
#endif

typedef int (*GetRealFn)(void *, const unsigned int *, size_t, double *);
typedef int (*SetRealFn)(void *, const unsigned int *, size_t, const double *);
typedef int (*GetBooleanFn)(void *, const unsigned int *, size_t, int *);
typedef int (*DoStepFn)(void *, double, double, int);
/* FMI 3.0: fmi3GetFloat64, fmi3SetFloat64, fmi3GetBoolean, fmi3DoStep */
typedef int (*Get3Fn)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*Set3Fn)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*GetBoolean3Fn)(void *, const unsigned int *, size_t, bool *, size_t);
typedef int (*DoStep3Fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

enum { OP_GATHER = 1, OP_SET = 2, OP_GET = 3, OP_DOSTEP = 4, OP_SET3 = 5, OP_GET3 = 6, OP_DOSTEP3 = 7, OP_EXTRAP = 8 };

typedef struct {
    void *handle;
    GetRealFn get_real;
    SetRealFn set_real;
    GetBooleanFn get_boolean;
    DoStepFn do_step;
    /* FMI 3.0 (NULL for an FMI 2.0 component) */
    Get3Fn get_float64;
    Set3Fn set_float64;
    GetBoolean3Fn get_boolean3;
    DoStep3Fn do_step3;
} PlanComponent;

typedef struct {
    int component;
    int is_boolean;
    const unsigned int *vr;
    size_t n;             /* values */
    void *values;         /* n doubles, or n ints for Booleans */
    /* FMI 3.0 */
    size_t n_vr;          /* value references (an array counts once) */
    void *raw;            /* NULL: the call uses values; else all values of the n_vr references (n_raw) */
    size_t n_raw;
    const long *index;    /* with raw: values[i] is raw[index[i]] */
} PlanBlock;

typedef struct {
    double *dst;          /* n values to fill */
    const long *src;      /* n indices into the output vector y */
    size_t n;
    const double *noise;  /* (n_steps + 1) x n, or NULL */
} PlanGather;

/* a gather through the polynomial of the last exchanged values (cdpr_cosim.cosim.plan.Extrapolator) */
typedef struct {
    double *dst;           /* n values to fill */
    const long *src;       /* n indices into y */
    size_t n;
    const double *noise;   /* (n_steps + 1) x n, or NULL */
    double *history;       /* 3 x n: the last three gathered values, row 0 the latest */
    const double *weights; /* 3 x n x 3: with c values known, row c - 1 */
    long *count;           /* values known (0..3) */
} PlanExtrap;

/* a scenario event's condition "y[index] OP value" (cdpr_cosim.cosim.events.Condition) */
enum { COND_LT = 1, COND_LE = 2, COND_GT = 3, COND_GE = 4 };
typedef struct {
    long index;
    int op;
    double value;
} PlanCondition;

typedef struct {
    int op;
    int arg;    /* gather, block or component index */
    int every;  /* run in exchange step k only when k % every == phase (1: every step) */
    int phase;
} PlanOp;

typedef struct {
    const PlanComponent *components;
    const PlanBlock *blocks;
    const PlanGather *gathers;
    const PlanOp *ops;
    int n_ops;
    double t0;
    double h;
    const double *y; /* Real outputs, n_y */
    size_t n_y;
    const int *yb;   /* Boolean outputs, n_yb */
    size_t n_yb;
    double *rec_y;   /* recorded rows of y (n_rows x n_y) */
    int *rec_yb;     /* recorded rows of yb (n_rows x n_yb) */
    long every;
    const PlanExtrap *extraps;
    /* scenario events (cdpr_cosim.cosim.events): conditions on outputs, checked after row k is recorded */
    const PlanCondition *conds;
    int n_conds;
} Plan;

/* Does one of the conditions hold on the outputs now? */
static int condition_holds(const Plan *p) {
    int j;
    for (j = 0; j < p->n_conds; j++) {
        const PlanCondition *c = &p->conds[j];
        double x = p->y[c->index];
        if ((c->op == COND_LT && x < c->value) || (c->op == COND_LE && x <= c->value) ||
            (c->op == COND_GT && x > c->value) || (c->op == COND_GE && x >= c->value))
            return 1;
    }
    return 0;
}

/* Record row k / every when k is a multiple of every; returns -1 if an output is not finite. */
static int record(const Plan *p, long k) {
    size_t i;
    long row;
    if (k % p->every != 0) return 0;
    row = k / p->every;
    memcpy(p->rec_y + (size_t)row * p->n_y, p->y, p->n_y * sizeof(double));
    if (p->n_yb) memcpy(p->rec_yb + (size_t)row * p->n_yb, p->yb, p->n_yb * sizeof(int));
    for (i = 0; i < p->n_y; i++)
        if (!isfinite(p->y[i])) return -1;
    return 0;
}

/*
 * The plan's operations once: exchange step k from t over h [s] (a component with its own step of every base
 * steps only in the steps its period and phase name, over every base steps of the plan's h). Returns 0, or 1
 * with *op_failed the operation index and *status the FMI status of the failed call.
 */
PLAN_INLINE int run_ops(const Plan *p, long k, double t, double h, int *op_failed, int *status) {
    int j;
    size_t i;
    for (j = 0; j < p->n_ops; j++) {
        const PlanOp *op = &p->ops[j];
        int st = 0;
        /* a component with its own step of every base steps: DOSTEP from t_(k+1-every) over every h */
        double tc = t, hc = h;
        if (op->every > 1) {
            if (k % op->every != op->phase) continue;
            tc = p->t0 + (double)(k + 1 - op->every) * p->h;
            hc = p->h * (double)op->every;
        }
        switch (op->op) {
        case OP_GATHER: {
            const PlanGather *g = &p->gathers[op->arg];
            if (g->noise) {
                const double *row = g->noise + (size_t)k * g->n;
                for (i = 0; i < g->n; i++) g->dst[i] = p->y[g->src[i]] + row[i];
            } else {
                for (i = 0; i < g->n; i++) g->dst[i] = p->y[g->src[i]];
            }
            break;
        }
        case OP_EXTRAP: {
            const PlanExtrap *e = &p->extraps[op->arg];
            size_t n = e->n;
            double *h0 = e->history, *h1 = e->history + n, *h2 = e->history + 2 * n;
            const double *w;
            if (*e->count == 0) {
                for (i = 0; i < n; i++) h0[i] = h1[i] = h2[i] = p->y[e->src[i]];
            } else {
                for (i = 0; i < n; i++) {
                    h2[i] = h1[i];
                    h1[i] = h0[i];
                    h0[i] = p->y[e->src[i]];
                }
            }
            if (*e->count < 3) (*e->count)++;
            w = e->weights + (size_t)(*e->count - 1) * n * 3;
            for (i = 0; i < n; i++) {
                double v = w[3 * i] * h0[i] + w[3 * i + 1] * h1[i] + w[3 * i + 2] * h2[i];
                if (e->noise) v += e->noise[(size_t)k * n + i];
                e->dst[i] = v;
            }
            break;
        }
        case OP_SET: {
            const PlanBlock *b = &p->blocks[op->arg];
            st = p->components[b->component].set_real(p->components[b->component].handle, b->vr, b->n,
                                                      (const double *)b->values);
            break;
        }
        case OP_GET: {
            const PlanBlock *b = &p->blocks[op->arg];
            const PlanComponent *c = &p->components[b->component];
            st = b->is_boolean ? c->get_boolean(c->handle, b->vr, b->n, (int *)b->values)
                               : c->get_real(c->handle, b->vr, b->n, (double *)b->values);
            break;
        }
        case OP_DOSTEP: {
            const PlanComponent *c = &p->components[op->arg];
            st = c->do_step(c->handle, tc, hc, 1);
            break;
        }
        case OP_SET3: {
            const PlanBlock *b = &p->blocks[op->arg];
            const PlanComponent *c = &p->components[b->component];
            if (b->raw) {
                for (i = 0; i < b->n; i++) ((double *)b->raw)[b->index[i]] = ((const double *)b->values)[i];
                st = c->set_float64(c->handle, b->vr, b->n_vr, (const double *)b->raw, b->n_raw);
            } else {
                st = c->set_float64(c->handle, b->vr, b->n_vr, (const double *)b->values, b->n);
            }
            break;
        }
        case OP_GET3: {
            const PlanBlock *b = &p->blocks[op->arg];
            const PlanComponent *c = &p->components[b->component];
            if (b->is_boolean) {
                st = c->get_boolean3(c->handle, b->vr, b->n_vr, (bool *)b->raw, b->n_raw);
                for (i = 0; i < b->n; i++) ((int *)b->values)[i] = ((const bool *)b->raw)[b->index[i]];
            } else if (b->raw) {
                st = c->get_float64(c->handle, b->vr, b->n_vr, (double *)b->raw, b->n_raw);
                for (i = 0; i < b->n; i++) ((double *)b->values)[i] = ((const double *)b->raw)[b->index[i]];
            } else {
                st = c->get_float64(c->handle, b->vr, b->n_vr, (double *)b->values, b->n);
            }
            break;
        }
        case OP_DOSTEP3: {
            const PlanComponent *c = &p->components[op->arg];
            bool event = false, terminate = false, early = false;
            double last = 0.0;
            st = c->do_step3(c->handle, tc, hc, true, &event, &terminate, &early, &last);
            if (terminate && st < 3) st = 3; /* the FMU asked to end the simulation */
            break;
        }
        default:
            st = 4;
        }
        if (st > 1) {
            *op_failed = j;
            *status = st;
            return 1;
        }
    }
    return 0;
}

/*
 * Run exchange steps k0 .. k1 - 1: record row k (outputs at t_k), then the plan's operations.
 * Returns 0 when all steps completed; otherwise *k_failed is the step, *op_failed the operation index
 * (-1: a non-finite output when recording) and *status the FMI status of the failed call. Returns 2 when
 * one of the conditions holds at a step k > k0 (its row recorded, none of its operations run): *k_failed = k,
 * the caller applies the event and continues from k (at k0 the caller has checked them itself).
 */
PLAN_EXPORT int cdpr_plan_run(const Plan *p, long k0, long k1, long *k_failed, int *op_failed, int *status) {
    long k;
    for (k = k0; k < k1; k++) {
        double t = p->t0 + (double)k * p->h;
        if (record(p, k) != 0) {
            *k_failed = k;
            *op_failed = -1;
            *status = 3;
            return 1;
        }
        if (p->n_conds > 0 && k > k0 && condition_holds(p)) {
            *k_failed = k;
            *op_failed = -2;
            *status = 0;
            return 2;
        }
        if (run_ops(p, k, t, p->h, op_failed, status) != 0) {
            *k_failed = k;
            return 1;
        }
    }
    return 0;
}

/*
 * One macro step of an adaptive run (cdpr_cosim.cosim.native_adaptive): the plan's operations once from t
 * over h [s], nothing recorded, no condition checked (step control refuses multi-rate plans, extrapolation,
 * noise and events, so every operation runs and no injected row is read). Returns 0, or 1 with *op_failed
 * the operation index and *status the FMI status of the failed call.
 */
PLAN_EXPORT int cdpr_plan_step(const Plan *p, double t, double h, int *op_failed, int *status) {
    return run_ops(p, 0, t, h, op_failed, status);
}

/*
 * The adaptive loops (cdpr_cosim.cosim.adaptive.AdaptiveRun) in C: ECCO's (no rollback, cdpr_plan_ecco) and
 * error control's (a rejected step retaken from the saved FMU states, cdpr_plan_error), the same arithmetic in
 * the same order as the Python loop (cdpr_cosim.cosim.step_control.error_estimate, InputErrorEstimate,
 * pi_step and rejected_step, AdaptiveRun._next_h; Python's max(a, b) and min(a, b) as PY_MAX and PY_MIN,
 * NumPy's maximum as NP_MAX), so that the steps and the rows are bit-identical. The caller
 * (cdpr_cosim.cosim.native_adaptive) runs them in chunks and checks the monitors between them.
 */

/* FMI 2.0 fmi2GetFMUstate / fmi3GetFMUState and fmi2SetFMUstate / fmi3SetFMUState: the same signatures */
typedef int (*GetStateFn)(void *, void **);
typedef int (*SetStateFn)(void *, void *);

typedef struct {
    double stop_time, min_step, max_step, atol, rtol, safety, p_gain, i_gain, min_rate, max_rate;
    const long *bonds;  /* ecco: n_bonds x 2 indices into y of each bond's force side and velocity side bond work */
    long n_bonds;
    double *y0;         /* ecco: 2 x n_bonds scratch, the bond works at the step's start */
    double t, h, eps_prev;  /* in/out: the time reached, the next step to try, the last estimate */
    long accepted, taken, max_taken;  /* in/out */
    double *rows_y;     /* capacity x n_y */
    int *rows_yb;       /* capacity x yb_width */
    long yb_width;
    double *rows_t, *rows_h;
    long n_rows;        /* in/out: the rows filled */
    /* error control only */
    const long *sources;  /* n_sources indices into y of the outputs that feed Real inputs */
    long n_sources;
    double *y_start;      /* n_y: y at the step's start */
    int *yb_start;        /* n_yb: yb at the step's start */
    double *y;            /* the plan's y and yb (written back after a rejection) */
    int *yb;
    void **states;        /* n_components FMU states, one buffer each reused over the run (NULL before) */
    const GetStateFn *get_state;
    const SetStateFn *set_state;
    long n_components;
    long rejected, at_min_step;  /* in/out */
    long fail_at_min;     /* 1: a step at min_step over the tolerance ends the run (code 5) */
    double eps;           /* out: with code 5, the estimate over the tolerance */
} AdaptiveState;

#define PY_MAX(a, b) ((b) > (a) ? (b) : (a))
#define PY_MIN(a, b) ((b) < (a) ? (b) : (a))
#define NP_MAX(a, b) (isnan(a) || (a) >= (b) ? (a) : (b))

static double pi_step(const AdaptiveState *s, double h, double eps, double eps_prev) {
    double gain;
    if (eps == 0.0 || eps_prev == 0.0) return h;
    gain = s->safety * pow(eps, -s->i_gain - s->p_gain) * pow(eps_prev, s->p_gain);
    gain = PY_MIN(PY_MAX(gain, s->min_rate), s->max_rate);
    return PY_MIN(PY_MAX(gain * h, s->min_step), s->max_step);
}

/* The step to try from s->t with the proposed s->h (*h_try); returns whether it ends the run. */
static int next_step(const AdaptiveState *s, double *h_try) {
    double remaining = s->stop_time - s->t;
    if (s->h < remaining && remaining - s->h >= s->min_step) {
        *h_try = s->h;
        return 0;
    }
    if (remaining <= s->max_step) {
        *h_try = remaining;
        return 1;
    }
    *h_try = remaining / 2;
    return 0;
}

/* An accepted step of h_try: t advanced, its row recorded; returns -1 if an output is not finite. */
static int accept_step(const Plan *p, AdaptiveState *s, double h_try, int last) {
    size_t i;
    s->t = last ? s->stop_time : s->t + h_try;
    s->accepted++;
    memcpy(s->rows_y + (size_t)s->n_rows * p->n_y, p->y, p->n_y * sizeof(double));
    if (p->n_yb) memcpy(s->rows_yb + (size_t)s->n_rows * (size_t)s->yb_width, p->yb, p->n_yb * sizeof(int));
    s->rows_t[s->n_rows] = s->t;
    s->rows_h[s->n_rows] = h_try;
    s->n_rows++;
    for (i = 0; i < p->n_y; i++)
        if (!isfinite(p->y[i])) return -1;
    return 0;
}

/*
 * At most max_accept accepted steps while t < stop_time (the caller leaves room for that many rows). Returns 0
 * (t reached stop_time or the steps were taken), 1 a failed FMU call (*op_failed, *status), 3 a non-finite
 * output (its row recorded), 4 more than max_taken macro steps.
 */
PLAN_EXPORT int cdpr_plan_ecco(const Plan *p, AdaptiveState *s, long max_accept, int *op_failed, int *status) {
    long n, b;
    for (n = 0; n < max_accept && s->t < s->stop_time; n++) {
        double h_try, eps, total = 0.0;
        int last = next_step(s, &h_try);
        for (b = 0; b < s->n_bonds; b++) {
            s->y0[2 * b] = p->y[s->bonds[2 * b]];
            s->y0[2 * b + 1] = p->y[s->bonds[2 * b + 1]];
        }
        s->taken++;
        if (s->taken > s->max_taken) return 4;
        if (run_ops(p, 0, s->t, h_try, op_failed, status) != 0) return 1;
        for (b = 0; b < s->n_bonds; b++) {
            double d_force = p->y[s->bonds[2 * b]] - s->y0[2 * b];
            double d_velocity = p->y[s->bonds[2 * b + 1]] - s->y0[2 * b + 1];
            double level = PY_MAX(fabs(d_force), fabs(d_velocity));
            double e = fabs(d_velocity - d_force) / (s->atol + s->rtol * level);
            total += e * e;
        }
        eps = s->n_bonds ? sqrt(total / (double)s->n_bonds) : 0.0;
        if (accept_step(p, s, h_try, last) != 0) return 3;
        s->h = isfinite(eps) ? pi_step(s, h_try, eps, s->eps_prev) : s->min_step;
        s->eps_prev = eps;
    }
    return 0;
}

/*
 * Error control's eps of a step that took the outputs from s->y_start to p->y, as InputErrorEstimate forms it:
 * scale = max(|held|, |received|) * rtol + atol, e = (received - held) / scale, the e**2 summed left to right.
 */
static double input_error(const Plan *p, const AdaptiveState *s) {
    long i;
    double total = 0.0;
    if (!s->n_sources) return 0.0;
    for (i = 0; i < s->n_sources; i++) {
        double held = s->y_start[s->sources[i]], received = p->y[s->sources[i]];
        double magnitude_held = fabs(held), magnitude_received = fabs(received);
        double scale = NP_MAX(magnitude_held, magnitude_received) * s->rtol + s->atol;
        double e = (received - held) / scale;
        total += e * e;
    }
    return sqrt(total / (double)s->n_sources);
}

/*
 * Error control's loop: at most max_accept accepted steps while t < stop_time (the caller leaves room for that
 * many rows). Before every step y and yb are kept and every component's FMU state is saved into its buffer
 * (states[i], allocated by the FMU on the first save and passed back after, as FMI allows); a step over the
 * tolerance is rejected: every component set back to its saved state, y and yb restored, and the step retaken
 * shorter (rejected_step). Returns 0 (t reached stop_time or the steps were taken), 1 a failed FMU call in the
 * step (*op_failed, *status), 3 a non-finite output (its row recorded), 4 more than max_taken macro steps, 5 a
 * step at min_step over the tolerance with fail_at_min (s->eps), 6 a refused get-state and 7 a refused set-state
 * (*op_failed the component, *status its FMI status).
 */
PLAN_EXPORT int cdpr_plan_error(const Plan *p, AdaptiveState *s, long max_accept, int *op_failed, int *status) {
    long n, c;
    for (n = 0; n < max_accept && s->t < s->stop_time; n++) {
        double h_try, eps;
        int last = next_step(s, &h_try);
        memcpy(s->y_start, p->y, p->n_y * sizeof(double));
        if (p->n_yb) memcpy(s->yb_start, p->yb, p->n_yb * sizeof(int));
        for (c = 0; c < s->n_components; c++) {
            int st = s->get_state[c](p->components[c].handle, &s->states[c]);
            if (st > 1) {
                *op_failed = (int)c;
                *status = st;
                return 6;
            }
        }
        for (;;) {
            s->taken++;
            if (s->taken > s->max_taken) return 4;
            if (run_ops(p, 0, s->t, h_try, op_failed, status) != 0) return 1;
            eps = input_error(p, s);
            if (eps <= 1.0 || !isfinite(eps)) break;
            if (h_try <= s->min_step * (1 + 1e-12)) {
                if (s->fail_at_min) {
                    s->eps = eps;
                    return 5;
                }
                s->at_min_step++;
                break;
            }
            s->rejected++;
            for (c = 0; c < s->n_components; c++) {
                int st = s->set_state[c](p->components[c].handle, s->states[c]);
                if (st > 1) {
                    *op_failed = (int)c;
                    *status = st;
                    return 7;
                }
            }
            memcpy(s->y, s->y_start, p->n_y * sizeof(double));
            if (p->n_yb) memcpy(s->yb, s->yb_start, p->n_yb * sizeof(int));
            h_try = PY_MAX(h_try * PY_MAX(s->min_rate, s->safety / eps), s->min_step);
            last = 0;
        }
        if (accept_step(p, s, h_try, last) != 0) return 3;
        s->h = isfinite(eps) ? pi_step(s, h_try, eps, s->eps_prev) : s->min_step;
        s->eps_prev = eps;
    }
    return 0;
}
