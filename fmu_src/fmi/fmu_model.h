/* What the FMI layer (fmu_instance.h) needs from the model behind an FMU.
 *
 * Each FMU binary links the FMI layer, fmi2Functions.c or fmi3Functions.c,
 * and one adapter that implements the functions below for its model core:
 * acl_adapter.c (the ligament, fmu_src/core) or knee_adapter.c (the knee,
 * fmu_src/knee).  The FMI layer owns the FMI state machine, logging, value
 * references and type checks, the FMU state objects and their envelope; the
 * adapter owns the parameter and input storage, the model, its outputs and
 * its section of a serialized state.  No FMI types here either. */
#ifndef FMU_MODEL_H
#define FMU_MODEL_H

#include <stddef.h>

#include "fmu_instance.h"
#include "state.h"

typedef enum {
    FMU_CAUSALITY_INDEPENDENT,
    FMU_CAUSALITY_PARAMETER,
    FMU_CAUSALITY_INPUT,
    FMU_CAUSALITY_OUTPUT
} FmuCausality;

typedef enum { FMU_TYPE_REAL, FMU_TYPE_INTEGER, FMU_TYPE_BOOLEAN, FMU_TYPE_STRING, FMU_TYPE_ENUMERATION } FmuVarType;

/* One variable of the generated table (<model>_variables.h, sorted by vr). */
typedef struct {
    const char *name; /* FMI 3 name */
    unsigned int vr;  /* FMI 3 value reference = FMI 2 one of element 1 */
    int n;            /* elements (FMI 2: consecutive value references) */
    FmuCausality causality;
    FmuVarType type; /* Real: double; Integer, Boolean, Enumeration: int */
    int location;    /* adapter-defined: where the value lives */
    size_t offset;   /* adapter-defined: byte offset or index there */
    int tunable;     /* a parameter settable in step mode, taking effect at the next step */
    int ranged;      /* an input accepted only in [min, max] (the model description's): a set
                        outside it (or NaN) is refused, nothing set */
    double min, max;
    int cols; /* columns of a matrix variable (rank 2), else 0: for element names in messages */
} FmuVariable;

/* Element e (0-based) of variable v. */
typedef struct {
    const FmuVariable *v;
    size_t e;
} FmuElement;

/* One element's value: Real in real, Integer, Boolean and Enumeration in
 * integer, String in string. */
typedef struct {
    double real;
    long long integer;
    const char *string;
} FmuValue;

typedef struct {
    const char *token;            /* instantiation token (FMI 2 GUID) */
    const FmuVariable *variables; /* sorted by vr */
    size_t nVariables;
    const char *stateMagic;  /* 8 characters opening a serialized state */
    int providesDerivatives; /* fmu_model_directional_derivative works */
} FmuModelInfo;

/* The adapter's constant description of its FMU. */
extern const FmuModelInfo FMU_MODEL_INFO;

typedef struct FmuModel FmuModel;

/* A model with the default parameters and inputs and nothing built; in
 * gives the logger (fmu_log) and the resources (fmu_resource_dir).  NULL
 * when out of memory. */
FmuModel *fmu_model_new(FmuInstance *in);
void fmu_model_free(FmuModel *m);
/* Back to the defaults, dropping what was built (fmi2Reset, fmi3Reset);
 * nonzero when out of memory. */
int fmu_model_reset(FmuModel *m);

/* Reads element e of v (a parameter, input or output); nonzero, with the
 * reason in err, if the model has no such value now. */
int fmu_model_get(const FmuModel *m, FmuElement el, FmuValue *out, char *err, size_t errLen);
/* Stores element e of v (a parameter or input; the FMI layer checked the
 * causality, the type, the range of integers and that strings are not
 * NULL).  Returns FMU_OK, or FMU_FATAL when out of memory. */
FmuStatus fmu_model_set(FmuModel *m, FmuElement el, const FmuValue *value);
/* The accepted range of parameter v as text for messages, e.g. "[1, 4]" or
 * "(0, 1e+12]" (the model checks it when the model is built); "" when the
 * adapter cannot tell.  For values the FMI layer refuses itself (integers
 * beyond int). */
void fmu_model_range(const FmuVariable *v, char *buf, size_t len);
/* Nonzero, with a message naming element e of v, its value x and the range in
 * msg, if v is ranged and x is outside [min, max] or NaN. */
int fmu_range_check(const FmuVariable *v, size_t e, double x, char *msg, size_t len);
/* Values were set before the end of initialization: what was built at the
 * initial values is stale. */
void fmu_model_invalidate(FmuModel *m);
/* Makes the outputs current.  build: (re)build the model if it is stale
 * (initialization mode and its end); else only check that outputs exist. */
FmuStatus fmu_model_update(FmuModel *m, const char *fn, int build);
/* One communication step from t to t + h with the inputs as set.  Nonzero,
 * with the reason in err, if it failed; the model then keeps its state at t. */
int fmu_model_step(FmuModel *m, double t, double h, char *err, size_t errLen);

/* The model's section of a serialized FMU state (the envelope is in
 * fmu_state.c).  write: counts only when w->buf is NULL.  check: a full
 * check of a section, *hasModel set to whether it holds a built model.
 * apply: restores a checked section, or logs why not and leaves m as it was. */
int fmu_model_state_write(FmuModel *m, AclStateWriter *w, char *err, size_t errLen);
int fmu_model_state_check(const unsigned char *bytes, size_t size, int *hasModel, char *err, size_t errLen);
FmuStatus fmu_model_state_apply(FmuModel *m, const char *fn, const unsigned char *bytes, size_t size);

/* sensitivity[i] = sum_j d unknowns[i] / d knowns[j] seed[j] (the FMI layer
 * checked the references, the counts and that the seeds are finite), with
 * the outputs brought up to date first as by fmu_model_update(m, fn, build).
 * A refused call leaves m as it was (no model built for it).  Only if
 * providesDerivatives. */
FmuStatus fmu_model_directional_derivative(FmuModel *m, const char *fn, int build, const FmuElement unknowns[],
                                           size_t nUnknowns, const FmuElement knowns[], size_t nKnowns,
                                           const double seed[], double sensitivity[]);

#endif
