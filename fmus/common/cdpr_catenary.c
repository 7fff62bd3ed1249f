/*
 * cdpr_catenary.c - the quasi-static elastic catenary of one cable (cdpr_catenary.h). Each function performs the
 * operations of its namesake in cdpr_cosim/model/catenary.py, in the same order.
 */
#include "cdpr_catenary.h"

#include <math.h>
#include <stddef.h>

#define MAX_HALVINGS 60 /* step halvings of the line search */
#define SMALL_D 1e-4    /* below it asinh(d) / d by its series */

/* sqrt(a^2 + b^2) (not hypot: the Python twin's operations, bit for bit). */
static double hyp(double a, double b) { return sqrt(a * a + b * b); }

/* The catenary parts of x(s), z(s) (without the elastic terms) and their derivatives, for H > 0:
 * p[0] Xc, p[1] Zc, p[2] dXc/dH, p[3] dXc/dV (= dZc/dH), p[4] dZc/dV, p[5] int_0^s T ds. */
static void pieces(double H, double Va, double w, double s, double p[6])
{
    const double Vb = Va + w * s;
    const double Ta = hyp(H, Va), Tb = hyp(H, Vb);
    const double ws = w * s;
    double Xc, G, Zc, integral, dXV;
    if (ws == 0.0) { /* the straight limit: constant V */
        Xc = s * H / Ta;
        G = s * H * H / (Ta * Ta * Ta);
        Zc = s * Va / Ta;
        integral = s * Ta;
    } else if (Va * Vb > 0.0) { /* same sign: differences rewritten without cancellation */
        const double P = Vb * Ta + Va * Tb;
        const double d = ws * (Va + Vb) / P;
        const double ratio = fabs(d) < SMALL_D ? 1.0 - d * d / 6.0 + 0.075 * (d * d * d * d) : asinh(d) / d;
        Xc = s * H * (Va + Vb) / P * ratio;
        G = H * H * s * (Va + Vb) / (Ta * Tb * P);
        Zc = s * (Va + Vb) / (Ta + Tb);
        integral = 0.5 * (s * (Va + Vb) * (H * H + Va * Va + Vb * Vb) / (Vb * Tb + Va * Ta) + H * Xc);
    } else { /* opposite signs (or one zero): the direct differences add terms of one sign */
        Xc = H / w * (asinh(Vb / H) - asinh(Va / H));
        G = (Vb / Tb - Va / Ta) / w;
        Zc = s * (Va + Vb) / (Ta + Tb);
        integral = 0.5 * ((Vb * Tb - Va * Ta) / w + H * Xc);
    }
    dXV = ws != 0.0 ? -H * s * (Va + Vb) / ((Ta + Tb) * Ta * Tb) : -s * H * Va / (Ta * Ta * Ta);
    p[0] = Xc;
    p[1] = Zc;
    p[2] = Xc / H - G;
    p[3] = dXV;
    p[4] = G;
    p[5] = integral;
}

void cdpr_catenary_point(double H, double V_lower, double c, double w, double s, double *x, double *z)
{
    double p[6];
    pieces(H, V_lower, w, s, p);
    if (x != NULL) *x = H * s * c + p[0];
    if (z != NULL) *z = (V_lower * s + 0.5 * w * s * s) * c + p[1];
}

/* f[0], f[1] the closure residuals, f[2] dFx/dH, f[3] dFx/dV = dFz/dH, f[4] dFz/dV. */
static void residual(double H, double Va, double DX, double DZ, double L0, double c, double w, double f[5])
{
    double p[6];
    pieces(H, Va, w, L0, p);
    f[0] = H * L0 * c + p[0] - DX;
    f[1] = (Va * L0 + 0.5 * w * L0 * L0) * c + p[1] - DZ;
    f[2] = p[2] + L0 * c;
    f[3] = p[3];
    f[4] = p[4] + L0 * c;
}

static double norm2(const double f[5]) { return hyp(f[0], f[1]); }

static int finite2(double a, double b) { return isfinite(a) && isfinite(b); }

/* Kozak et al. (2006)'s initial guess, plus the straight elastic cable's forces when taut. */
static void guess(double DX, double DZ, double L0, double c, double w, double *H, double *Va)
{
    const double C = hyp(DX, DZ);
    const double q = 3.0 * ((L0 * L0 - DZ * DZ) / (DX * DX) - 1.0); /* lambda0^2 of a slack cable */
    const double lam = L0 > C && q > 0.04 ? sqrt(q) : 0.2;          /* at least the taut cable's 0.2 */
    *H = w * DX / (2.0 * lam);
    *Va = 0.5 * w * (DZ / tanh(lam) + L0) - w * L0;
    if (C > L0 && c > 0.0) {
        const double T = (C - L0) / L0 / c;
        *H = *H + T * DX / C;
        *Va = *Va + T * DZ / C;
    }
}

/* DX > 0, w > 0: H, V_lower and the iterations; returns a status. */
static int newton(double DX, double DZ, double L0, double c, double w, const double *warm, double *Hout,
                  double *Vout, int *itout)
{
    double H, Va, f[5], fn[5];
    int it = 0;
    guess(DX, DZ, L0, c, w, &H, &Va);
    residual(H, Va, DX, DZ, L0, c, w, f);
    if (warm != NULL && finite2(warm[0], warm[1]) && warm[0] > 0.0) {
        double fw[5];
        residual(warm[0], warm[1], DX, DZ, L0, c, w, fw);
        if (norm2(fw) < norm2(f)) {
            int k;
            H = warm[0];
            Va = warm[1];
            for (k = 0; k < 5; k++) f[k] = fw[k];
        }
    }
    if (!(finite2(H, Va) && finite2(f[0], f[1]) && finite2(f[2], f[3]) && isfinite(f[4]) && H > 0.0))
        return CDPR_CATENARY_OVERFLOW;
    for (;;) {
        const double tol = CDPR_CATENARY_TOLERANCE * (L0 + DX + fabs(DZ) + L0 * c * (H + fabs(Va) + w * L0));
        const int small = fabs(f[0]) <= tol && fabs(f[1]) <= tol;
        const double det = f[2] * f[4] - f[3] * f[3];
        double dH, dV, alpha, norm;
        int k, h, decreased = 0;
        *Hout = H;
        *Vout = Va;
        *itout = it;
        if (it == CDPR_CATENARY_MAX_ITERATIONS) return small ? CDPR_CATENARY_OK : CDPR_CATENARY_NO_CONVERGENCE;
        dH = det > 0.0 ? -(f[4] * f[0] - f[3] * f[1]) / det : NAN;
        dV = det > 0.0 ? -(f[2] * f[1] - f[3] * f[0]) / det : NAN;
        if (!finite2(dH, dV)) return small ? CDPR_CATENARY_OK : CDPR_CATENARY_NO_CONVERGENCE;
        alpha = H + dH < 0.1 * H ? 0.9 * H / -dH : 1.0; /* H keeps at least a tenth of its value */
        norm = norm2(f);
        for (h = 0; h < MAX_HALVINGS; h++) {
            residual(H + alpha * dH, Va + alpha * dV, DX, DZ, L0, c, w, fn);
            if (norm2(fn) <= (1.0 - 1e-4 * alpha) * norm) {
                decreased = 1;
                break;
            }
            alpha *= 0.5;
        }
        if (!decreased) return small ? CDPR_CATENARY_OK : CDPR_CATENARY_NO_CONVERGENCE;
        H = H + alpha * dH;
        Va = Va + alpha * dV;
        for (k = 0; k < 5; k++) f[k] = fn[k];
        it++;
        if (small) { /* the one polishing step after convergence */
            *Hout = H;
            *Vout = Va;
            *itout = it;
            return CDPR_CATENARY_OK;
        }
    }
}

/* DX = 0, w > 0: V_lower, the sag and int T ds (the three branches of the piecewise linear z(L0)). */
static void vertical(double DZ, double L0, double c, double w, double *Va, double *sag, double *integral)
{
    const double g0 = L0 + 0.5 * c * w * L0 * L0;
    if (DZ >= g0) { /* taut upwards */
        *Va = c > 0.0 ? (DZ - L0) / L0 / c - 0.5 * w * L0 : INFINITY;
        *sag = 0.0;
        *integral = L0 * (*Va + 0.5 * w * L0);
    } else if (DZ <= -g0) { /* taut downwards: B hangs below A */
        *Va = c > 0.0 ? (DZ + L0) / L0 / c - 0.5 * w * L0 : -INFINITY;
        *sag = 0.0;
        *integral = -L0 * (*Va + 0.5 * w * L0);
    } else { /* a loop: the lowest point at s* = -V_lower / w */
        const double v = DZ / (2.0 / w + c * L0) - 0.5 * w * L0;
        const double s_low = -v / w;
        const double z_low = -s_low - 0.5 * c * w * s_low * s_low;
        const double Vb = v + w * L0;
        *Va = v;
        *sag = (DZ < 0.0 ? DZ : 0.0) - z_low;
        *integral = (v * v + Vb * Vb) / (2.0 * w);
    }
}

static void sag_of(double H, double Va, double DX, double DZ, double L0, double c, double w, double *sag,
                   double *sag_x)
{
    double s = (H * DZ / DX - Va) / w; /* where the tangent is parallel to the chord */
    double x, z, d;
    s = s > L0 ? L0 : (s > 0.0 ? s : 0.0); /* (NaN: 0) */
    cdpr_catenary_point(H, Va, c, w, s, &x, &z);
    d = (DZ * x - DX * z) / DX;
    *sag = d > 0.0 ? d : 0.0;
    *sag_x = x;
}

static int fail(int status, cdpr_catenary_result *out)
{
    out->H = out->V_lower = out->V_upper = out->T_lower = out->T_upper = NAN;
    out->stretched_length = out->sag = out->sag_x = NAN;
    out->iterations = -1;
    return status;
}

static void set(cdpr_catenary_result *out, double H, double Va, double Vb, double Ta, double Tb, double stretched,
                double sag, double sag_x, int iterations)
{
    out->H = H;
    out->V_lower = Va;
    out->V_upper = Vb;
    out->T_lower = Ta;
    out->T_upper = Tb;
    out->stretched_length = stretched;
    out->sag = sag;
    out->sag_x = sag_x;
    out->iterations = iterations;
}

/* cdpr_catenary_solve (shape 1) or cdpr_catenary_forces (shape 0: the sag and the stretched length of a cable
 * with weight and span are not computed, NaN; the forces are the same, bit for bit). */
static int solve(double span, double height, double rest_length, double stiffness, double linear_density,
                 double gravity, const double *warm, int shape, cdpr_catenary_result *out)
{
    const double DX = span, DZ = height, L0 = rest_length, EA = stiffness;
    double w, c, C, H, Va, Vb, sag, sag_x, integral;
    int iterations = 0, status;
    if (out == NULL) return CDPR_CATENARY_NULL;
    if (!(isfinite(DX) && DX >= 0.0)) return fail(CDPR_CATENARY_BAD_SPAN, out);
    if (!isfinite(DZ)) return fail(CDPR_CATENARY_BAD_HEIGHT, out);
    if (!(isfinite(L0) && L0 > 0.0)) return fail(CDPR_CATENARY_BAD_REST_LENGTH, out);
    if (!(isfinite(EA) && EA > 0.0)) return fail(CDPR_CATENARY_BAD_STIFFNESS, out);
    if (!(isfinite(linear_density) && linear_density >= 0.0)) return fail(CDPR_CATENARY_BAD_DENSITY, out);
    if (!(isfinite(gravity) && gravity >= 0.0)) return fail(CDPR_CATENARY_BAD_GRAVITY, out);
    w = linear_density * gravity;
    c = 1.0 / EA;
    if (!(isfinite(w) && isfinite(w * L0) && c > 0.0)) return fail(CDPR_CATENARY_BAD_DENSITY, out);
    C = hyp(DX, DZ);
    if (w == 0.0) {
        if (C >= L0) { /* the straight elastic cable */
            const double T = (C - L0) / L0 / c;
            if (!isfinite(T)) return fail(CDPR_CATENARY_BAD_STIFFNESS, out);
            set(out, T * DX / C, T * DZ / C, T * DZ / C, fabs(T), fabs(T), C, 0.0, 0.0, 0);
            return CDPR_CATENARY_OK;
        }
        if (DX == 0.0) { /* weightless slack: zero forces, the shape of the limit w -> 0+ */
            vertical(DZ, L0, 0.0, 1.0, &Va, &sag, &integral);
            set(out, 0.0, 0.0, 0.0, 0.0, 0.0, L0, sag, 0.0, 0);
            return CDPR_CATENARY_OK;
        }
        status = newton(DX, DZ, L0, 0.0, 1.0, NULL, &H, &Va, &iterations);
        if (status != CDPR_CATENARY_OK) return fail(status, out);
        sag_of(H, Va, DX, DZ, L0, 0.0, 1.0, &sag, &sag_x);
        set(out, 0.0, 0.0, 0.0, 0.0, 0.0, L0, sag, sag_x, iterations);
        return CDPR_CATENARY_OK;
    }
    if (DX == 0.0) {
        H = 0.0;
        sag_x = 0.0;
        vertical(DZ, L0, c, w, &Va, &sag, &integral);
    } else {
        double p[6];
        status = newton(DX, DZ, L0, c, w, warm, &H, &Va, &iterations);
        if (status != CDPR_CATENARY_OK) return fail(status, out);
        if (shape) {
            pieces(H, Va, w, L0, p);
            integral = p[5];
            sag_of(H, Va, DX, DZ, L0, c, w, &sag, &sag_x);
        } else {
            integral = sag = sag_x = NAN;
        }
    }
    Vb = Va + w * L0;
    set(out, H, Va, Vb, hyp(H, Va), hyp(H, Vb), L0 + c * integral, sag, sag_x, iterations);
    if (!(finite2(H, Va) && finite2(Vb, out->T_lower) && isfinite(out->T_upper) &&
          (!(shape || DX == 0.0) || (isfinite(out->stretched_length) && isfinite(sag)))))
        return fail(CDPR_CATENARY_OVERFLOW, out);
    return CDPR_CATENARY_OK;
}

int cdpr_catenary_solve(double span, double height, double rest_length, double stiffness, double linear_density,
                        double gravity, const double *warm, cdpr_catenary_result *out)
{
    return solve(span, height, rest_length, stiffness, linear_density, gravity, warm, 1, out);
}

int cdpr_catenary_forces(double span, double height, double rest_length, double stiffness, double linear_density,
                         double gravity, const double *warm, cdpr_catenary_result *out)
{
    return solve(span, height, rest_length, stiffness, linear_density, gravity, warm, 0, out);
}

const char *cdpr_catenary_status_message(int status)
{
    switch (status) {
    case CDPR_CATENARY_OK: return "ok";
    case CDPR_CATENARY_BAD_SPAN: return "the span DX must be a finite number >= 0";
    case CDPR_CATENARY_BAD_HEIGHT: return "the height DZ must be a finite number";
    case CDPR_CATENARY_BAD_REST_LENGTH: return "the rest length L0 must be a finite number > 0";
    case CDPR_CATENARY_BAD_STIFFNESS: return "the stiffness EA must be a finite number > 0 (or the tension overflows)";
    case CDPR_CATENARY_BAD_DENSITY: return "the linear density must be a finite number >= 0 (or the weight overflows)";
    case CDPR_CATENARY_BAD_GRAVITY: return "the gravity g must be a finite number >= 0";
    case CDPR_CATENARY_NO_CONVERGENCE: return "no convergence within the Newton iteration limit";
    case CDPR_CATENARY_OVERFLOW: return "a force or length overflows (inputs out of range)";
    case CDPR_CATENARY_NULL: return "the result pointer is NULL";
    default: return "unknown status";
    }
}
