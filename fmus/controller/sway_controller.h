/*
 * sway_controller.h - the controller FMU's sway-damping law (parameter law = 1), called by cdpr_controller.c.
 * Each function returns 0, or -1 after logging an error.
 */
#ifndef SWAY_CONTROLLER_H
#define SWAY_CONTROLLER_H

#include "fmu_instance.h"

/* 1 when the parameter law selects the sway-damping law. */
int sway_law_selected(const ModelInstance *inst);
/* At the end of initialization: check 'law' (0 or 1) and, for law = 1, its parameters; compute the first gains. */
int sway_law_initialize(ModelInstance *inst);
/* The outputs (tensions, condition number, saturated, singular) from the inputs and the current gains. */
int sway_law_update(ModelInstance *inst);
/* doStep of length h: with identify_count > 0 keep a sample and, when one is due, fit the model and redesign
 * the gains on it (sway_identify.h); recompute the gains when the reference has moved (see sway_needs_update
 * in sway_damping.h). */
void sway_law_step(ModelInstance *inst, double h);

#endif
