/*
 * cdpr_model.h - rigid-body model of the n-cable CDPR, shared by every FMU that needs it: the kinematics
 * (cdpr_kinematics.c) and the dynamics, the RK4 step and the decoupling (cdpr_model.c). The linear algebra
 * they use is cdpr_linalg.h's.
 *
 * Conventions (see docs/model.md):
 *   pose X = [x, y, z, alpha, beta, gamma]   (m, m, m, rad, rad, rad), base frame, z up
 *   R = Rz(gamma) Ry(beta) Rx(alpha)           (paper eq. 2)
 *   omega = E(theta) theta_dot, base frame     (paper eq. 5)
 *   M(X) Xdd + N(X, Xd) = J^T tau              (paper eqs. 1, 6, 8)
 *   M = blockdiag(m I3, I_P E), I_P = R I_body R^T (inertia about the combined CoM, base frame)
 *   N = [ m g e_z ; I_P Edot theta_dot + omega x (I_P omega) ]
 *   J^T column i = [u_i ; (R b_i) x u_i], u_i the unit vector from attachment point i to anchor i.
 * The reference point P is the combined centre of mass; b_i are body-frame attachment points relative
 * to it. Tensions are used as given: clamping negative tensions to zero is the caller's job.
 * Every function is pure (no global state) and thread-safe.
 */
#ifndef CDPR_MODEL_H
#define CDPR_MODEL_H

/* The number of cables n: 4 (the paper's robot) unless the build defines it (-DCDPR_NCABLES=n, 3 <= n <= 12:
 * a plant generated for a robot file, whose variable tables then have n tensions, anchors, ...). */
#ifndef CDPR_NCABLES
#define CDPR_NCABLES 4
#endif
#if CDPR_NCABLES < 3 || CDPR_NCABLES > 12
#error "CDPR_NCABLES must be within 3..12"
#endif
#define CDPR_NDOF 6

typedef struct {
    double anchor[CDPR_NCABLES][3]; /* a_i, base frame [m] */
    double attach[CDPR_NCABLES][3]; /* b_i, body frame, relative to the combined CoM [m] */
    double mass;                    /* total mass, platform + payload [kg] */
    double inertia[3][3];           /* about the combined CoM, body frame, symmetric [kg m^2] */
    double g;                       /* gravity magnitude, acting along -z [m/s^2] */
    /* Derived from the fields above by cdpr_params_prepare (cdpr_params_load calls it); fill the fields
     * above, then call cdpr_params_prepare before any other function of this header. */
    double inertia_inv[3][3];       /* I_body^-1, body frame [1/(kg m^2)]; zero when inertia_singular */
    int inertia_singular;           /* 1 when I_body is singular to working precision (as cdpr_solve judges) */
} CdprParams;

/* Fill the derived fields of p (inertia_inv, inertia_singular) from its inertia. Returns 0, or -1 when the
 * inertia is singular to working precision (cdpr_solve's criterion, cdpr_linalg.h); then the dynamics
 * functions return -1. */
int cdpr_params_prepare(CdprParams *p);

/* R = Rz(gamma) Ry(beta) Rx(alpha); theta = [alpha, beta, gamma]. */
void cdpr_rotation(const double theta[3], double R[3][3]);

/* E(theta) of paper eq. 5: omega = E theta_dot. */
void cdpr_euler_rate_matrix(const double theta[3], double E[3][3]);

/* dE/dt for the given theta and theta_dot. */
void cdpr_euler_rate_matrix_dot(const double theta[3], const double theta_dot[3], double Edot[3][3]);

/* Cable lengths L_i = |a_i - p - R b_i| [m] for the pose X (length 6). */
void cdpr_cable_lengths(const CdprParams *p, const double X[6], double lengths[CDPR_NCABLES]);

/* Wrench matrix J^T (6 x n, row-major: JT[row][cable]) and the cable lengths (may be NULL).
 * Returns 0, or -1 when a cable has (numerically) zero length and u_i is undefined. */
int cdpr_wrench_matrix(const CdprParams *p, const double X[6], double JT[CDPR_NDOF][CDPR_NCABLES],
                       double lengths[CDPR_NCABLES]);

/* Cable lengths L_i [m] and their rates dL_i/dt [m/s] for the pose X (6) and its rate Xd (6, Euler-angle
 * rates): dL_i/dt = -(J^T column i) . [v ; omega] = -u_i . (v + omega x R b_i), omega = E(theta) theta_dot,
 * u_i from attachment point i towards anchor i (a cable lengthens when its attachment point moves away from
 * the anchor). Added for the elastic-cable plant (fmus/plant_elastic); it only calls the functions above,
 * whose arithmetic it leaves untouched. Returns 0, or -1 when a cable is degenerate (as cdpr_wrench_matrix
 * judges; its rate is 0 then). */
int cdpr_cable_length_rates(const CdprParams *p, const double X[6], const double Xd[6],
                            double lengths[CDPR_NCABLES], double rates[CDPR_NCABLES]);

/* Generalized mass matrix M(X), 6 x 6. */
void cdpr_mass_matrix(const CdprParams *p, const double X[6], double M[CDPR_NDOF][CDPR_NDOF]);

/* Bias vector N(X, Xd) (Coriolis, gyroscopic and gravity terms), length 6. */
void cdpr_bias_vector(const CdprParams *p, const double X[6], const double Xd[6], double N[CDPR_NDOF]);

/* Forward dynamics: Xdd = M^-1 (J^T tau - N). Returns 0, or -1 when M is singular
 * (cos(beta) = 0, the Euler-angle singularity) or the wrench matrix is undefined. */
int cdpr_forward_dynamics(const CdprParams *p, const double X[6], const double Xd[6],
                          const double tau[CDPR_NCABLES], double Xdd[CDPR_NDOF]);

/* Forward dynamics under a given platform wrench (6: force [N] and moment about the CoM [N m], base frame)
 * instead of tensions along the chords: Xdd = M^-1 (wrench - N). Added for the catenary cables of the
 * elastic-cable plant (their force is not along the chord); it leaves the other functions' arithmetic
 * untouched. Returns 0, or -1 when M is singular (cos(beta) = 0). */
int cdpr_forward_dynamics_wrench(const CdprParams *p, const double X[6], const double Xd[6],
                                 const double wrench[CDPR_NDOF], double Xdd[CDPR_NDOF]);

/* The state's rate ds/dt = [Xd; Xdd] of s = [X; Xd] (12) under the tensions tau: Xdd by
 * cdpr_forward_dynamics (and its return value); ds[6..11] are zero when it fails. */
int cdpr_state_rate(const CdprParams *p, const double s[12], const double tau[CDPR_NCABLES], double ds[12]);

/* One classical RK4 step of length dt [s] of the state s = [X; Xd] (12) under constant tensions tau (already
 * clamped at 0 by the caller): out = s + dt/6 (k1 + 2 k2 + 2 k3 + k4). The stages' Euler-angle sines and
 * cosines come from the first stage's by exact angle addition (within about 1 ulp of the library's; see
 * cdpr_model.c), which saves three quarters of the sincos calls. Returns 0, or -1 when a stage's dynamics
 * are undefined (as cdpr_forward_dynamics) or the result is not finite; out is then unusable. */
int cdpr_rk4_step(const CdprParams *p, const double s[12], const double tau[CDPR_NCABLES], double dt,
                  double out[12]);

/* The cables' tensions tau [N] of an RK4 stage of cdpr_rk4_step_cables from the stage's chord lengths L [m] and
 * their rates Ld [m/s] (as cdpr_cable_length_rates gives them); stage 0..3 (at 0, dt/2, dt/2, dt). Returns 0,
 * or a negative status that ends the step (cdpr_rk4_step_cables returns it). */
typedef int (*CdprStageTensions)(void *ctx, int stage, const double L[CDPR_NCABLES], const double Ld[CDPR_NCABLES],
                                 double tau[CDPR_NCABLES]);

/* One classical RK4 step of length dt [s] of s = [X; Xd] (12) under tensions that depend on the cables' chords
 * and rates at every stage (elastic cables): each stage's J^T serves the chords, their rates and the dynamics
 * (one evaluation, not two), the stages' trig as in cdpr_rk4_step. Returns 0, -1 (a degenerate cable, the
 * dynamics undefined or a non-finite result) or the callback's negative status; out is then unusable. */
int cdpr_rk4_step_cables(const CdprParams *p, const double s[12], double dt, CdprStageTensions tensions, void *ctx,
                         double out[12]);

#if CDPR_NCABLES == 4
/* Input-output decoupling for the outputs y = (x, y, z, gamma) (paper eqs. 13, 17):
 *   y_ddot = f + A tau,  A = S M^-1 J^T (4 x 4),  f = -S M^-1 N (4),
 * S selecting rows 0, 1, 2, 5 of X. Returns 0, or -1 as cdpr_forward_dynamics. The 4-cable robot only. */
int cdpr_decoupling(const CdprParams *p, const double X[6], const double Xd[6],
                    double A[CDPR_NCABLES][CDPR_NCABLES], double f[CDPR_NCABLES]);
#endif

#endif
