/*
 * controller_common.h - what the paper's controller (fmus/controller) and the generalized robot controller
 * (fmus/robot_controller) share: the checks of their settings at initialization, and the clipping of the
 * commanded tensions to [tension_min, tension_max] with the saturation's log. Compiled with each controller's
 * own model_vars.h (the value references VR_TENSION_MIN, VR_TENSION_MAX, VR_MAX_CONDITION_NUMBER, VRA_TENSION,
 * VR_SATURATED are each FMU's).
 */
#ifndef CONTROLLER_COMMON_H
#define CONTROLLER_COMMON_H

#include "fmu_instance.h"

/* tension_min < tension_max and max_condition_number >= 1 (else an error is logged and -1 returned); a warning
 * for every pole of the n_outputs (pole1, pole2) pairs that is not in the left half-plane. 0 when accepted. */
int controller_check_settings(ModelInstance *inst, const unsigned int (*pole_vrs)[2], int n_outputs);

/* tau[0..n-1] clipped to [lo, hi] (NaN to lo); 1 when any was clipped. */
int controller_clip(double *tau, int n, double lo, double hi);

/* controller_clip, and tau written to the tension outputs. */
int controller_clip_tensions(ModelInstance *inst, double *tau, int n, double lo, double hi);

/* The log of a change of the saturated output: a warning when it is raised, an event when it clears. */
void controller_log_saturation(ModelInstance *inst, int was_saturated, double lo, double hi);

/* The check of the lost-cable settings at initialization: on_cable_loss in 0..max_mode (a whole number) and
 * cable_loss_delay >= 0 and finite (else an error is logged and -1 returned); the detection clocks of the n
 * cables (scratch_i, scratch_r [base, base + n)) reset. */
int controller_check_cable_loss(ModelInstance *inst, int max_mode, int n, int base);

/* Which of the n cables the controller treats as lost at the current time: lost[i] = 1 when on_cable_loss != 0
 * and the input cable_lost[i] has read 1 since a time t_i with t_i + cable_loss_delay <= now (t_i: the first
 * update that read it 1, kept in scratch_r[base + i], scratch_i[base + i] = 1, 2 once acted on; a 0 resets the
 * clock). Returns the number lost, or -1 (an error logged) when a cable_lost input is neither 0 nor 1. Logs an
 * event when a cable first counts as lost. Uses scratch_i and scratch_r [base, base + n) only (the sway law
 * has scratch_i[0..2]). */
int controller_lost_cables(ModelInstance *inst, int n, int base, int lost[]);

#endif
