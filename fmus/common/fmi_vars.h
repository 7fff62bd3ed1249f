/* fmi_vars.h - the metadata of one scalar variable, as the generated model_vars.h tables give it. */
#ifndef FMI_VARS_H
#define FMI_VARS_H

typedef enum { CAUS_PARAMETER, CAUS_INPUT, CAUS_OUTPUT, CAUS_LOCAL } Causality;
typedef enum { VAR_FIXED, VAR_TUNABLE, VAR_CONTINUOUS, VAR_DISCRETE } Variability;

typedef struct {
    const char *name;
    Causality causality;
    Variability variability;
    double start;
} VarInfo;

#endif
