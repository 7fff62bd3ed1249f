/*
 * cable_descent.h - the paper's controller after a lost cable (on_cable_loss = 1, law paper): a controlled
 * descent on the remaining cables, called by cdpr_controller.c. Docs: docs/recovery.md.
 */
#ifndef CABLE_DESCENT_H
#define CABLE_DESCENT_H

#include "cdpr_model.h"
#include "fmu_instance.h"

/* At initialization, for on_cable_loss = 1: descent_speed > 0 and descent_z finite (else -1, an error logged). */
int cable_descent_check(ModelInstance *inst);

/* The outputs (tensions, condition number, saturated, singular) of the descent with the cables lost[] gone, at
 * the measured state s (12) of the model p. The reference is captured at the first call: x, y held (descent_hold
 * = 0) or alpha = beta = 0 (descent_hold = 1) where the loss is acted on, z going down at descent_speed to
 * descent_z (or held where it is, if lower); those three rows of Xdd = f + A tau over the remaining cables are
 * solved (3 cables: exactly; fewer: least squares), clipped to the limits; a lost cable is commanded 0 N.
 * Returns 0, or -1 where the dynamics are undefined (nothing logged: the caller says so). */
int cable_descent_update(ModelInstance *inst, const CdprParams *p, const double s[12], const int lost[4]);

#endif
