/*
 * sway_damping.h - the sway-damping control law (controller parameter law = 1): a full-state LQR on the
 * plant's linearization at the static equilibrium of the current set point, scheduled along the path.
 *
 *   tau = tau_ff - K (s - s_ref),   clipped to [tension_min, tension_max] by the caller
 *
 * s_ref: the reference position, yaw and their rates; the tilt (alpha, beta) = tilt_s + G (pos - point_s)
 * (the equilibrium tilt to first order about the set point), its rate G vel. tau_ff: the least-squares
 * tensions for the reference state's accelerations (see sway_tensions). K: LQR of the plant
 * linearized with the tensions as inputs, weights 1 / scale^2 per state and per tension (and an extra cost
 * on the cables' internal force, see lqr_gain in sway_damping.c), designed on A + decay I. With
 * design_step > 0 the sampled design instead (lqr_gain_sampled): the same scaled plant discretized with
 * zero-order hold over design_step, for the Jacobi coupling augmented by the held command u_h (the command the
 * plant applies over the current step, computed one step earlier), and the discrete LQR of the discrete
 * algebraic Riccati equation; then tau = tau_ff - K (s - s_ref) - K_u (u_h - tau_ff). NumPy reference:
 * cdpr_cosim/model/sway_damping.py (same algorithm and steps; SciPy's Riccati solver).
 *
 * Plain C99 on doubles and CdprParams: no FMI types, no global state, no allocation.
 */
#ifndef SWAY_DAMPING_H
#define SWAY_DAMPING_H

#include "cdpr_model.h"

#define SWAY_NX 12 /* state [x y z alpha beta gamma, their rates] */
#define SWAY_NU 4  /* tensions */

/* LQR weights: the tolerated size of each state error and of a tension correction, and the decay margin. */
typedef struct {
    double position_scale, yaw_scale, tilt_scale;            /* [m], [rad], [rad] */
    double velocity_scale, yaw_rate_scale, tilt_rate_scale;  /* [m/s], [rad/s], [rad/s] */
    double tension_scale;                                    /* [N] */
    double internal_penalty;                                 /* kappa >= 0: extra cost of the internal force */
    double decay;                                            /* sigma >= 0 [1/s] */
    double design_step; /* 0: the continuous design (today's); > 0: the sampled design for this exchange step [s] */
    int delayed;        /* sampled design only: 1 with the Jacobi coupling's one-step delay of the command as a
                         * state (the held command, see sway_tensions), 0 for Gauss-Seidel (zero-order hold) */
} SwayWeights;

/* The law's data for one set point. */
typedef struct {
    double point[4];           /* set point (x, y, z, gamma) [m, rad] */
    double tilt[2];            /* its static-equilibrium (alpha, beta) [rad] */
    double tension[4];         /* its equilibrium tensions [N] */
    double gradient[2][4];     /* d(alpha, beta) / d(x, y, z, gamma) along the equilibria */
    double gain[SWAY_NU][SWAY_NX]; /* K */
    double held_gain[SWAY_NU][SWAY_NU]; /* K_u on the held command (the delayed design; else zero) */
} SwaySchedule;

/* Results of sway_schedule. */
#define SWAY_OK 0
#define SWAY_NO_EQUILIBRIUM 1  /* Newton did not converge to a root with |alpha|, |beta| < pi / 2 */
#define SWAY_MODEL_UNDEFINED 2 /* the dynamics are undefined at the set point (zero-length cable, singular) */
#define SWAY_NO_LQR 3          /* the Riccati equation has no stabilizing solution (not stabilizable) */
#define SWAY_OTHER_BRANCH 4    /* (an update) the root's tilt is more than SWAY_MAX_TILT_JUMP from the guess */

/* Largest change of the equilibrium tilt from its extrapolated guess accepted by a schedule update [rad]. */
#define SWAY_MAX_TILT_JUMP 0.02

/* The static equilibrium at point = (x, y, z, gamma) nearest the tilt guess: Newton on J^T tau = m g e_z
 * for (alpha, beta, tau). Returns SWAY_OK or SWAY_NO_EQUILIBRIUM. */
int sway_equilibrium(const CdprParams *p, const double point[4], const double guess[2], double tilt[2],
                     double tension[4]);

/* The whole schedule at a set point, its equilibrium searched from the tilt guess. Returns SWAY_OK or one
 * of the errors above; out is then unchanged. */
int sway_schedule(const CdprParams *p, const double point[4], const double guess[2], const SwayWeights *w,
                  SwaySchedule *out);

/* The reference state s_ref (12) for the reference position and velocity (x, y, z, gamma each). */
void sway_reference_state(const SwaySchedule *sc, const double pos[4], const double vel[4], double s_ref[12]);

/* The extrapolated equilibrium tilt at pos: the Newton guess of the next schedule. */
void sway_tilt_guess(const SwaySchedule *sc, const double pos[4], double guess[2]);

/* tau = tau_ff - K (s - s_ref), unclipped. tau_ff: the least-squares tensions for the reference state's
 * accelerations (x, y, z, gamma from acc; the tilt's from the gradient), min |Xdd(tau) - Xdd_ref| over the
 * six generalized accelerations at s_ref (at rest on the set point: the equilibrium tensions); the schedule's
 * equilibrium tensions when that is undefined (then *singular = 1). *cond: 2-norm condition number of the
 * decoupling matrix at s_ref (a diagnostic; CDPR_COND_CAP when undefined). Returns 0. */
int sway_tensions(const CdprParams *p, const SwaySchedule *sc, const double s[12], const double pos[4],
                  const double vel[4], const double acc[4], double tau[4], double *cond, int *singular);

/* sway_tensions with the held command u_h (4) of the delayed design: minus K_u (u_h - tau_ff) added; held NULL
 * (no command held yet) adds nothing. */
int sway_tensions_held(const CdprParams *p, const SwaySchedule *sc, const double s[12], const double pos[4],
                       const double vel[4], const double acc[4], const double *held, double tau[4], double *cond,
                       int *singular);

/* 1 when the schedule must be recomputed for this reference: moved by more than distance [m] in x, y or z
 * or angle [rad] in gamma, or at rest (all velocities zero) anywhere but the schedule's point. */
int sway_needs_update(const SwaySchedule *sc, const double pos[4], const double vel[4], double distance,
                      double angle);

#endif
