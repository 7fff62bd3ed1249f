/*
 * fmi3_internal.h - what the FMI 3.0 wrapper (fmi3_wrapper.c) shares with the FMI 3.0 functions these FMUs
 * do not provide (fmi3_unsupported.c): the state bits of the FMI 3.0 state machine and the masks both use,
 * the allowed-state check, a variable type's name for log lines.
 *
 * The state bits are the values of ModelInstance.machine_state (and are stored in FMU states). The two
 * functions are defined in fmi3_wrapper.c, which owns the state machine (its FmuMachine for fmu_core.c);
 * like fmu_core.h's, they are not exported from an FMU (hidden visibility).
 */
#ifndef FMI3_INTERNAL_H
#define FMI3_INTERNAL_H

#include "fmi3Functions.h"
#include "fmu_core.h"

enum {
    MS_INSTANTIATED = 1 << 0,
    MS_INIT = 1 << 1,
    MS_EVENT = 1 << 2,
    MS_CONTINUOUS = 1 << 3,
    MS_STEP = 1 << 4,
    MS_TERMINATED = 1 << 5,
    MS_ERROR = 1 << 6
};

#define MS_ANY (MS_INSTANTIATED | MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_STEP | MS_TERMINATED | MS_ERROR)
/* getting values: in Instantiated only the start values (parameters, inputs, time: FMI 3.0 state table) */
#define MS_READABLE (MS_INSTANTIATED | MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_STEP | MS_TERMINATED | MS_ERROR)
#define MS_WRITABLE (MS_INSTANTIATED | MS_INIT | MS_EVENT | MS_CONTINUOUS | MS_STEP)

/* Is the call `fn` allowed in the instance's current state (`mask`: a set of MS_* bits)? 0 after logging why
 * not, 0 silently for a NULL instance (fmu_core_allowed with the FMI 3.0 state machine). */
FMU_CORE_HIDDEN int fmi3_allowed(ModelInstance *inst, const char *fn, int mask);
/* The FMI 3.0 name of a variable type ("Float64" for time too), for log lines. */
FMU_CORE_HIDDEN const char *fmi3_type_name(Fmi3TypeTag t);

#endif
