/*
 * sway_identify.h - on-line identification of the controller's model for the sway-damping law (controller
 * parameters identify_*; NumPy reference with the same algorithm and constants:
 * cdpr_cosim/model/sway_identify.py, whose docstring states the method).
 *
 * theta (22) corrects the model the controller was given: anchor offsets (12) [m], relative mass (1), CoM
 * shift in the body frame (3) [m], relative change of I_xx, I_yy, I_zz (3), change of I_xy, I_xz, I_yz in
 * units of trace(I0) / 3 (3). A sample row (23): the measured state at the start of a communication step (12),
 * the measured velocities at its end (6), the command over it (4), its length h [s]; its residual compares the
 * velocities with one RK4 step of the model (cdpr_rk4_step).
 *
 * Plain C99 on doubles and CdprParams: no FMI types, no global state, no allocation.
 */
#ifndef SWAY_IDENTIFY_H
#define SWAY_IDENTIFY_H

#include "cdpr_model.h"

#define SWAY_ID_NTHETA 22
#define SWAY_ID_ROW 23           /* doubles per sample */
#define SWAY_ID_MAX_SAMPLES 500  /* the first samples are kept */
#define SWAY_ID_PREVIOUS 16      /* the previous step: measured state (12) and command (4) */
/* doubles of the instance's private state: the samples, then the previous step */
#define SWAY_ID_PRIVATE (SWAY_ID_MAX_SAMPLES * SWAY_ID_ROW + SWAY_ID_PREVIOUS)

/* out = base corrected by theta (derived fields prepared). Returns 0, or -1 when the corrected inertia is
 * singular (then out is unusable). */
int sway_id_corrected(const CdprParams *base, const double theta[SWAY_ID_NTHETA], CdprParams *out);

/* 1 when theta is finite, within the bounds (0.1 m per anchor coordinate, 50 % of the mass, 0.2 m of CoM
 * shift) and the corrected inertia is positive definite. */
int sway_id_admissible(const CdprParams *base, const double theta[SWAY_ID_NTHETA]);

/* Levenberg-Marquardt from theta on the n samples (row-major n x SWAY_ID_ROW) with the prior's weight w;
 * theta is replaced by the result. *cost0 / *cost1: the cost before and after (inf when undefined). Returns 0,
 * or -1 when the model is undefined at a sample for the starting theta (theta unchanged). */
int sway_id_fit(const CdprParams *base, double theta[SWAY_ID_NTHETA], const double *samples, int n, double w,
                double *cost0, double *cost1);

/* The misfit: the sum of the squared scaled acceleration residuals alone (no prior); inf when undefined. */
double sway_id_data_cost(const CdprParams *base, const double theta[SWAY_ID_NTHETA], const double *samples, int n);

/* A fit in two passes (the NumPy reference's ModelIdentifier.identify): with the weak prior, then with the prior
 * weight sigma, the noise of a residual estimated from the first; used when the misfit fell by more than
 * 10 x 22 sigma^2 and the result is admissible. Returns 1 and replaces theta then, else 0 (theta unchanged).
 * *before, *after: the misfit at the old and new theta; *variance: sigma^2. */
int sway_id_identify(const CdprParams *base, double theta[SWAY_ID_NTHETA], const double *samples, int n,
                     double *before, double *after, double *variance);

#endif
