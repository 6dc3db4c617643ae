/* What the files of the FMI layer share; their interface is fmu_instance.h.
 *
 *   fmu_instance.c   the life cycle and the state machine
 *   fmu_log.c        logging and its categories
 *   fmu_resources.c  resource locations and paths
 *   fmu_variables.c  get and set by value reference, directional derivatives
 *   fmu_state.c      the FMU state objects and their serialization */
#ifndef FMU_INTERNAL_H
#define FMU_INTERNAL_H

#include <stddef.h>

#include "fmu_instance.h"
#include "fmu_model.h"

/* The states of the state machine, as bits: a call's allowed states are a
 * mask of them. */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,      /* initialization mode */
    ST_STEP = 1 << 2,      /* step mode (FMI 2: slaveInitialized / stepComplete) */
    ST_DISCARDED = 1 << 3, /* a step returned Discard (FMI 2: stepFailed) */
    ST_TERMINATED = 1 << 4
};
#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_DISCARDED | ST_TERMINATED)

/* s: the largest |time| the FMU runs at (start time, communication points,
 * a restored state's times), 32 years of simulated knee motion; doubles
 * still resolve 1.2e-7 s there, so that time advances with every step. */
#define FMU_MAX_TIME 1e9

/* Logging categories (the LogCategories of both model descriptions). */
enum {
    LOG_EVENTS = 1 << 0,
    LOG_WARNING = 1 << 1,
    LOG_DISCARD = 1 << 2,
    LOG_ERROR = 1 << 3,
    LOG_FATAL = 1 << 4,
    LOG_ALL = 1 << 5 /* enables every category, and the core's debug messages */
};
#define LOG_EVERYTHING (LOG_EVENTS | LOG_WARNING | LOG_DISCARD | LOG_ERROR | LOG_FATAL | LOG_ALL)

struct FmuInstance {
    FmuVersion version;
    char *name;
    char *resourceDir; /* native, no trailing separator; NULL if none given */
    FmuLogger logger;  /* logger.fn == NULL: no logger */
    unsigned logMask;
    int warned; /* a warning was logged since the call began (fmu_call_status) */
    unsigned state;
    double startTime;
    double time;
    FmuModel *model; /* the adapter's: parameters, inputs, the built model */
};

/* The FMI function name for messages, e.g. FN(in, fn) -> "fmi2DoStep". */
#define FN(in, name) ((in) && (in)->version == FMU_FMI3 ? "fmi3" name : "fmi2" name)

/* What a call that succeeded returns: Warning if it logged a warning
 * (logging on or off) since in->warned was last cleared, else OK. */
FmuStatus fmu_call_status(FmuInstance *in);

/* The name of state st (ST_*) for messages. */
const char *fmu_state_name(unsigned st);

/* A resource location (fmu_uri_to_path) as a native folder path without
 * trailing separators (malloc'ed), or NULL with the reason in err. */
char *fmu_resource_folder(const char *resource, char *err, size_t errLen);

#endif
