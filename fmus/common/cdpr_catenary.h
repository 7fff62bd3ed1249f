/*
 * cdpr_catenary.h - the quasi-static elastic catenary of one cable (Irvine, Cable Structures, 1981): the C twin
 * of cdpr_cosim/model/catenary.py, which documents the conventions, the equations and the solver (docs/catenary.md).
 *
 * The cable hangs in a vertical plane from its lower end A (the origin) to its upper end B at horizontal span
 * DX >= 0 [m] and height DZ [m] above A (any sign). Unstretched length L0 > 0 [m], axial stiffness EA > 0 [N],
 * linear density rho >= 0 [kg/m], gravity g >= 0 [m/s^2], weight w = rho g [N/m]. The tension at the unstretched
 * arc length s from A is (H, V_lower + w s), pointing towards B; V_upper = V_lower + w L0.
 *
 * Pure functions: no allocation, no global state, thread-safe; every input (NaN, infinities, NULL) gives a status.
 * Compiled into the elastic-cable plant (fmus/plant_elastic) for its catenary cables.
 */
#ifndef CDPR_CATENARY_H
#define CDPR_CATENARY_H

/* Status codes of cdpr_catenary_solve. */
#define CDPR_CATENARY_OK 0
#define CDPR_CATENARY_BAD_SPAN 1           /* DX < 0 or not finite */
#define CDPR_CATENARY_BAD_HEIGHT 2         /* DZ not finite */
#define CDPR_CATENARY_BAD_REST_LENGTH 3    /* L0 <= 0 or not finite */
#define CDPR_CATENARY_BAD_STIFFNESS 4      /* EA <= 0 or not finite, or the straight cable's tension overflows */
#define CDPR_CATENARY_BAD_DENSITY 5        /* rho < 0 or not finite, or the weight rho g L0 overflows */
#define CDPR_CATENARY_BAD_GRAVITY 6        /* g < 0 or not finite */
#define CDPR_CATENARY_NO_CONVERGENCE 7     /* Newton did not reach the tolerance within the iteration limit */
#define CDPR_CATENARY_OVERFLOW 8           /* a force or length is not finite (inputs out of range) */
#define CDPR_CATENARY_NULL 9               /* out is NULL */

/* The most Newton iterations, and the relative tolerance of the closure residuals (catenary.py's). */
#define CDPR_CATENARY_MAX_ITERATIONS 100
#define CDPR_CATENARY_TOLERANCE 1e-13

typedef struct {
    double H;                /* horizontal tension component [N], >= 0 */
    double V_lower;          /* vertical tension component at A [N] (> 0: the cable pulls A up) */
    double V_upper;          /* vertical tension component at B [N], V_lower + w L0 (> 0: pulls B down) */
    double T_lower;          /* tension magnitude at A [N] */
    double T_upper;          /* tension magnitude at B [N] */
    double stretched_length; /* length of the loaded cable [m] */
    double sag;              /* largest vertical distance below the chord [m] (DX = 0: depth below the lower end) */
    double sag_x;            /* horizontal distance from A where the sag is reached [m] */
    int iterations;          /* Newton iterations (0: a closed-form case) */
} cdpr_catenary_result;

/* Solve the catenary. warm: NULL, or {H, V_lower} of a previous solution (used when its residual is smaller than
 * the initial guess's; ignored when not finite or H <= 0). On a status other than CDPR_CATENARY_OK the fields of
 * *out are NaN (iterations -1). */
int cdpr_catenary_solve(double span, double height, double rest_length, double stiffness, double linear_density,
                        double gravity, const double *warm, cdpr_catenary_result *out);

/* cdpr_catenary_solve without the shape: H, V_lower, V_upper, T_lower, T_upper and iterations as it gives them
 * (bit for bit), stretched_length, sag and sag_x NaN where they would need the catenary's shape (a cable with
 * weight and DX > 0). What a dynamics' stage needs: the end forces, at two thirds of the cost. */
int cdpr_catenary_forces(double span, double height, double rest_length, double stiffness, double linear_density,
                         double gravity, const double *warm, cdpr_catenary_result *out);

/* Irvine's closure: the point (x(s), z(s)) [m] at the unstretched arc length s from A of the catenary with forces
 * H > 0, V_lower, rest length L0, compliance c = 1/EA [1/N] (0: inextensible) and weight w [N/m]. */
void cdpr_catenary_point(double H, double V_lower, double c, double w, double s, double *x, double *z);

/* A one-line English description of a status code. */
const char *cdpr_catenary_status_message(int status);

#endif
