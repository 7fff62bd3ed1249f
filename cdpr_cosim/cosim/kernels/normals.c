/* Standard normals of NumPy's Generator(PCG64), bit for bit, at a third of their cost (cdpr_cosim/cosim/normals.py).
 *
 * NumPy draws a standard normal with a 256-layer ziggurat (random_standard_normal, libnpyrandom): one 64-bit
 * draw r gives the layer idx = r & 0xff, a sign bit and a 52-bit magnitude rabs; when rabs < ki[idx] (99.3 % of
 * the draws) the sample is +-rabs * wi[idx], otherwise a rejection step follows that takes further draws. Here
 * that common case runs inline (the PCG64 step inlined, the sign applied without a branch); every other draw is
 * handed to NumPy's own random_standard_normal with the generator's state as it was before the draw, so that the
 * rare path is NumPy's code itself. The layer tables ki and wi are not copied from anywhere: they are read out
 * of that same function at start-up (cdpr_normals_init), by feeding it chosen 64-bit words: rabs = 1 returns
 * wi[idx] exactly, and ki[idx] is the smallest rabs for which the function asks for a second word (bisection;
 * NumPy's layer 1 has ki = 0: all its draws take the rejection step).
 *
 * Built with -ffp-contract=off: every product and sum is rounded as NumPy's separate operations round them.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

/* numpy/random/bitgen.h (NumPy's C API for bit generators), as NumPy's distributions call it */
typedef struct bitgen {
    void *state;
    uint64_t (*next_uint64)(void *st);
    uint32_t (*next_uint32)(void *st);
    double (*next_double)(void *st);
    uint64_t (*next_raw)(void *st);
} bitgen_t;

double random_standard_normal(bitgen_t *bitgen_state); /* libnpyrandom.a */

#define EXPORT __attribute__((visibility("default")))

typedef __uint128_t u128;

/* PCG64 (PCG XSL RR 128/64) as NumPy's _pcg64 steps it: state = state * M + inc, then the output of the new state */
static const u128 PCG_MULT = (((u128)0x2360ED051FC65DA4ULL) << 64) | 0x4385DF649FCCF645ULL;

typedef struct {
    u128 state;
    u128 inc;
} pcg64;

static inline uint64_t pcg_next64(pcg64 *g) {
    g->state = g->state * PCG_MULT + g->inc;
    uint64_t x = (uint64_t)(g->state >> 64) ^ (uint64_t)g->state;
    unsigned rot = (unsigned)(g->state >> 122);
    return (x >> rot) | (x << ((-rot) & 63u));
}

static uint64_t pcg_u64(void *st) { return pcg_next64((pcg64 *)st); }
static uint32_t pcg_u32(void *st) { return (uint32_t)(pcg_next64((pcg64 *)st) >> 32); } /* unused by the normals */
static double pcg_double(void *st) { return (double)(pcg_next64((pcg64 *)st) >> 11) * (1.0 / 9007199254740992.0); }

static double wi[256];
static uint64_t ki[256];
static int ready;

/* the probe's bit generator: the first word is the chosen one, later words (a rejection step's) arbitrary */
typedef struct {
    uint64_t first;
    int calls;
} probe;

static uint64_t probe_u64(void *st) {
    probe *p = (probe *)st;
    p->calls++;
    return p->calls == 1 ? p->first : 0x9E3779B97F4A7C15ULL * (uint64_t)p->calls;
}

static uint32_t probe_u32(void *st) { return (uint32_t)probe_u64(st); }

static double probe_double(void *st) { /* 0.5: the tail's loop accepts at once */
    ((probe *)st)->calls++;
    return 0.5;
}

static int draws(bitgen_t *bg, probe *p, int idx, uint64_t rabs, double *x) {
    p->first = (uint64_t)idx | (rabs << 9); /* sign bit 0 (bit 8), the magnitude in bits 9..60 */
    p->calls = 0;
    *x = random_standard_normal(bg);
    return p->calls;
}

/* Read the layer tables out of NumPy's function; 0 when they are as the fast path needs them (-1 otherwise). */
EXPORT int cdpr_normals_init(void) {
    probe p = {0, 0};
    bitgen_t bg = {&p, probe_u64, probe_u32, probe_double, probe_u64};
    double x;
    for (int idx = 0; idx < 256; idx++) {
        uint64_t lo = 0, hi = (uint64_t)1 << 52; /* the fast path for rabs < ki[idx]: find the first rejected */
        while (lo < hi) {
            uint64_t mid = lo + (hi - lo) / 2;
            if (draws(&bg, &p, idx, mid, &x) == 1)
                lo = mid + 1;
            else
                hi = mid;
        }
        ki[idx] = lo;
        wi[idx] = 1.0; /* ki <= 1 (a layer always rejected, as NumPy's layer 1): only rabs = 0 is fast, z = +-0 */
        if (lo >= 2) {
            if (draws(&bg, &p, idx, 1, &x) != 1 || !(x > 0.0))
                return -1;
            wi[idx] = x; /* 1 * wi[idx], exact */
        }
    }
    ready = 1;
    return 0;
}

/* out[i] = scale * z_i + 0.0 for i < n, z the standard normals of the PCG64 generator of state (s_hi, s_lo) and
 * increment (i_hi, i_lo) (Generator.standard_normal's draws); the state after them into after[2] (hi, lo).
 * Returns -1 (nothing written) before cdpr_normals_init succeeded. */
EXPORT int cdpr_normals_fill(uint64_t s_hi, uint64_t s_lo, uint64_t i_hi, uint64_t i_lo, double scale, double *out,
                             long n, uint64_t *after) {
    if (!ready || n < 0 || (n > 0 && out == NULL))
        return -1;
    pcg64 g = {((u128)s_hi << 64) | s_lo, ((u128)i_hi << 64) | i_lo};
    bitgen_t bg = {&g, pcg_u64, pcg_u32, pcg_double, pcg_u64};
    for (long i = 0; i < n; i++) {
        u128 before = g.state;
        uint64_t r = pcg_next64(&g);
        int idx = (int)(r & 0xff);
        r >>= 8;
        uint64_t rabs = (r >> 1) & 0x000fffffffffffffULL;
        double z;
        if (rabs < ki[idx]) {
            z = (double)rabs * wi[idx];
            uint64_t bits;
            memcpy(&bits, &z, sizeof bits);
            bits ^= (r & 1u) << 63; /* NumPy's x = -x for the sign bit */
            memcpy(&z, &bits, sizeof z);
        } else { /* the rejection step: NumPy's own, from the state before this draw */
            g.state = before;
            z = random_standard_normal(&bg);
        }
        out[i] = z * scale + 0.0;
    }
    if (after != NULL) {
        after[0] = (uint64_t)(g.state >> 64);
        after[1] = (uint64_t)g.state;
    }
    return 0;
}
