/* One pass over a run's recorded rows for a census row's metrics (cdpr_cosim/studies/census_scan.py).
 *
 * The recorder holds a run's rows as a row-major table (rows x Real outputs) beside the noise injected into
 * the inputs (rows x inputs); a census row's metrics read 18 of its columns, which NumPy reads in several
 * passes (one to gather the columns, then one or more per metric), each from memory once the rows have left
 * the cache. Here every row is read once and every metric taken from it on the way: the tracking error (its
 * values, for NumPy's own mean), the rows at a tension limit (a mask, for NumPy's own sums), and the extremes
 * (min and max over the non-nan values; with nan kept for the last window's sway), which do not depend on the
 * order of their values, except a zero whose sign may: such a result is flagged, and the caller then takes
 * NumPy's path. Every value is computed by the same IEEE operations as NumPy's (built with -ffp-contract=off).
 *
 * A failed run's metrics stop at its first row with a non-finite value (any Real column or noise) or a tilt
 * of 90 deg or more (cdpr_cosim.runs.metrics.diverged_row): the pass stops there, and what it gathered up to
 * then is exactly the metrics of the rows before it.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define EXPORT __attribute__((visibility("default")))
/* GCC: this loop at -O3 (vectorized); clang knows no optimize attribute (and would warn: -Werror) */
#if defined(__GNUC__) && !defined(__clang__)
#define VECTORIZE __attribute__((optimize("O3")))
#else
#define VECTORIZE
#endif
/* rows read ahead of the one in hand */
#define AHEAD 8

/* the metric columns, in the order of the caller's index table (census_metrics.COLUMNS, then the condition) */
enum { X, Y, Z, XD, YD, ZD, GAMMA, ALPHA, BETA, APP1, APP4 = APP1 + 3, CMD1, CMD4 = CMD1 + 3, COND, N_COLS };

/* the scalar results (out[]): nan-free min/max of a family, the sway windows' extremes, counts */
enum {
    APP_MIN, APP_MAX, CMD_MIN, CMD_MAX, TILT_A, TILT_B, COND_MAX, /* over the non-nan values (nan if none) */
    SW_A_MAX, SW_A_MIN, SW_B_MAX, SW_B_MIN, SW_A_N, SW_B_N,      /* rows first_sway.. : non-nan values */
    WIN_A_MAX, WIN_A_MIN, WIN_B_MAX, WIN_B_MIN,                  /* rows first_window.. : nan kept */
    ROWS, ZERO, N_OUT                                            /* rows used; a zero extreme was found */
};

/* min and max over the non-nan values, without a branch: (v < lo ? v : lo) is one minsd, which keeps lo for a
 * nan v; n counts the values taken (none: the extremes are nan) */
typedef struct {
    double lo, hi;
    long n;
} range;

static inline void take(range *r, double v) {
    r->lo = v < r->lo ? v : r->lo;
    r->hi = v > r->hi ? v : r->hi;
    r->n += v == v;
}

static inline double lowest(const range *r) { return r->n ? r->lo : NAN; }
static inline double highest(const range *r) { return r->n ? r->hi : NAN; }

static const uint64_t EXPONENT = 0x7ff0000000000000ULL, EXPONENT_ONE = 0x0010000000000000ULL;

/* does any of values[0..n) have an all-ones exponent (inf or nan)? Adding one to a value's exponent field
 * carries into bit 63 exactly then: an or over the values, no compare, which the compiler vectorizes */
VECTORIZE static int any_nonfinite(const double *values, long n) {
    uint64_t carry = 0;
    for (long j = 0; j < n; j++) {
        uint64_t u;
        memcpy(&u, values + j, sizeof u);
        carry |= (u & EXPONENT) + EXPONENT_ONE;
    }
    return (carry >> 63) != 0;
}

/* real: (n, stride_r) rows; noise: (n, stride_n) rows or NULL; cols[2 * c]: the Real column of metric column c
 * and cols[2 * c + 1] its noise column (-1: none; an applied tension is its source plus its noise), COND's
 * Real column -1 when not recorded; n_real, n_noise: the columns the divergence check reads; par: tension_min,
 * tension_max, tolerance [N], tilt limit [rad]; first_sway, first_window: the rows where the sway windows start;
 * cut: stop at the first diverged row. Writes err[i] (tracking error [m]) and at_limit[i] for the rows used,
 * and out[N_OUT]. Returns 0, or -1 for arguments it refuses. */
EXPORT int cdpr_census_scan(const double *real, long n, long stride_r, long n_real, const double *noise,
                            long stride_n, long n_noise, const long *cols, const double *par, long first_sway,
                            long first_window, int cut, double *err, unsigned char *at_limit, double *out) {
    if (n < 0 || (n > 0 && (real == NULL || err == NULL || at_limit == NULL)) || cols == NULL || par == NULL ||
        out == NULL || n_real < 0 || n_real > stride_r || (noise != NULL && (n_noise < 0 || n_noise > stride_n)))
        return -1;
    long src[N_COLS], nz[N_COLS]; /* local copies: the compiler need not reload them after every store */
    for (int c = 0; c < N_COLS; c++) {
        src[c] = cols[2 * c], nz[c] = cols[2 * c + 1];
        if (src[c] >= stride_r || (src[c] < 0 && c != COND) || (nz[c] >= 0 && (noise == NULL || nz[c] >= stride_n)))
            return -1;
    }
    const long ia = src[ALPHA], ib = src[BETA];
    int app_noise = nz[APP1] >= 0; /* the applied tensions: all noised or none */
    for (int c = 0; c < N_COLS; c++)
        if (nz[c] >= 0 && !(c >= APP1 && c <= APP4 && app_noise))
            return -1;
        else if (c >= APP1 && c <= APP4 && (nz[c] >= 0) != app_noise)
            return -1;
    const int has_cond = src[COND] >= 0;
    const double t_min = par[0], t_max = par[1], tol = par[2], tilt = par[3];
    const range empty = {INFINITY, -INFINITY, 0};
    range app = empty, cmd = empty, sw_a = empty, sw_b = empty, tilt_a = empty, tilt_b = empty, cond = empty;
    range win_a = empty, win_b = empty;
    const long row_bytes = n_real * (long)sizeof(double), noise_bytes = n_noise * (long)sizeof(double);
    long i;
    for (i = 0; i < n; i++) {
        const double *row = real + i * stride_r;
        const double *nrow = noise != NULL ? noise + i * stride_n : NULL;
        if (i + AHEAD < n) { /* the rows a few ahead, every cache line of them: the prefetchers alone fall behind */
            const char *next = (const char *)(row + AHEAD * stride_r);
            for (long b = 0; b < row_bytes; b += 64)
                __builtin_prefetch(next + b);
            if (nrow != NULL)
                for (long b = 0; b < noise_bytes; b += 64)
                    __builtin_prefetch((const char *)(nrow + AHEAD * stride_n) + b);
        }
        double alpha = row[ia], beta = row[ib];
        if (cut && (any_nonfinite(row, n_real) || (nrow != NULL && any_nonfinite(nrow, n_noise)) ||
                    fabs(alpha) >= tilt || fabs(beta) >= tilt))
            break; /* diverged_row: a non-finite value anywhere in the row, or a tilt at the limit */
        double dx = row[src[X]] - row[src[XD]], dy = row[src[Y]] - row[src[YD]], dz = row[src[Z]] - row[src[ZD]];
        double total = dx * dx;
        total += dy * dy;
        total += dz * dz;
        err[i] = sqrt(total);
        for (int c = APP1; c <= APP4; c++)
            take(&app, app_noise ? row[src[c]] + nrow[nz[c]] : row[src[c]]);
        int limit = 0;
        for (int c = CMD1; c <= CMD4; c++) {
            double v = row[src[c]];
            take(&cmd, v);
            limit |= (fabs(v - t_min) <= tol) | (fabs(v - t_max) <= tol);
        }
        at_limit[i] = (unsigned char)limit;
        take(&tilt_a, fabs(alpha));
        take(&tilt_b, fabs(beta));
        if (has_cond)
            take(&cond, row[src[COND]]);
        if (i >= first_sway) {
            take(&sw_a, alpha);
            take(&sw_b, beta);
        }
        if (i >= first_window) { /* nan kept: counted below */
            take(&win_a, alpha);
            take(&win_b, beta);
        }
    }
    long in_window = i > first_window ? i - first_window : 0;
    out[APP_MIN] = lowest(&app), out[APP_MAX] = highest(&app), out[CMD_MIN] = lowest(&cmd);
    out[CMD_MAX] = highest(&cmd), out[TILT_A] = highest(&tilt_a), out[TILT_B] = highest(&tilt_b);
    out[COND_MAX] = highest(&cond);
    out[SW_A_MAX] = highest(&sw_a), out[SW_A_MIN] = lowest(&sw_a), out[SW_B_MAX] = highest(&sw_b);
    out[SW_B_MIN] = lowest(&sw_b), out[SW_A_N] = (double)sw_a.n, out[SW_B_N] = (double)sw_b.n;
    /* the last window keeps nan (NumPy's max and min propagate it) */
    out[WIN_A_MAX] = win_a.n < in_window ? NAN : win_a.hi, out[WIN_A_MIN] = win_a.n < in_window ? NAN : win_a.lo;
    out[WIN_B_MAX] = win_b.n < in_window ? NAN : win_b.hi, out[WIN_B_MIN] = win_b.n < in_window ? NAN : win_b.lo;
    out[ROWS] = (double)i;
    int zero = 0;
    for (int k = APP_MIN; k <= WIN_B_MIN; k++)
        zero |= out[k] == 0.0 && k != TILT_A && k != TILT_B && k != SW_A_N && k != SW_B_N;
    out[ZERO] = zero;
    return 0;
}
