/* Logging through the importer's logger, by category (fmu_instance.h). */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmu_internal.h"

static const struct {
    const char *name;
    unsigned bit;
} CATEGORIES[] = {
    {"logEvents", LOG_EVENTS},     {"logStatusWarning", LOG_WARNING}, {"logStatusDiscard", LOG_DISCARD},
    {"logStatusError", LOG_ERROR}, {"logStatusFatal", LOG_FATAL},     {"logAll", LOG_ALL},
};
#define N_CATEGORIES (sizeof CATEGORIES / sizeof CATEGORIES[0])

/* Passes text to the importer if its category (bit) or logAll is enabled. */
static void emit(FmuInstance *in, FmuStatus status, unsigned bit, const char *text)
{
    const char *category = "logAll";
    size_t i;
    if (!in || !in->logger.fn || !(in->logMask & (bit | LOG_ALL))) return;
    for (i = 0; i < N_CATEGORIES; i++)
        if (CATEGORIES[i].bit == bit) category = CATEGORIES[i].name;
    in->logger.fn(&in->logger, status, category, text);
}

static unsigned category_of(FmuStatus status)
{
    switch (status) {
    case FMU_OK: return LOG_EVENTS;
    case FMU_WARNING: return LOG_WARNING;
    case FMU_DISCARD: return LOG_DISCARD;
    case FMU_ERROR: return LOG_ERROR;
    default: return LOG_FATAL;
    }
}

void fmu_log(FmuInstance *in, FmuStatus status, const char *fmt, ...)
{
    char buf[2048];
    va_list ap;
    unsigned bit = category_of(status);
    if (in && status == FMU_WARNING) in->warned = 1;
    if (!in || !in->logger.fn || !(in->logMask & (bit | LOG_ALL))) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    emit(in, status, bit, buf);
}

void fmu_log_debug(FmuInstance *in, const char *text) { emit(in, FMU_OK, LOG_ALL, text); }

FmuStatus fmu_call_status(FmuInstance *in)
{
    FmuStatus st = in->warned ? FMU_WARNING : FMU_OK;
    in->warned = 0;
    return st;
}

FmuStatus fmu_unsupported(FmuInstance *in, const char *fn)
{
    fmu_log(in, FMU_ERROR, "%s is not supported by this FMU", fn);
    return FMU_ERROR;
}

FmuStatus fmu_set_debug_logging(FmuInstance *in, int loggingOn, size_t nCategories, const char *const categories[])
{
    const char *fn = FN(in, "SetDebugLogging");
    size_t i, j;
    unsigned bits = 0;
    if (fmu_illegal_call(in, FMU_CALL_SET_DEBUG_LOGGING, fn)) return FMU_ERROR;
    if (nCategories == 0) {
        in->logMask = loggingOn ? LOG_EVERYTHING : 0;
        return FMU_OK;
    }
    if (!categories) {
        fmu_log(in, FMU_ERROR, "%s: categories is NULL but nCategories = %zu", fn, nCategories);
        return FMU_ERROR;
    }
    for (i = 0; i < nCategories; i++) { /* check all before changing anything */
        unsigned bit = 0;
        for (j = 0; categories[i] && j < N_CATEGORIES; j++)
            if (strcmp(categories[i], CATEGORIES[j].name) == 0) bit = CATEGORIES[j].bit;
        if (!bit) {
            fmu_log(in, FMU_ERROR,
                    "%s: unknown log category '%s' (known: logEvents, "
                    "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, logAll)",
                    fn, categories[i] ? categories[i] : "(null)");
            return FMU_ERROR;
        }
        bits |= bit;
    }
    if (loggingOn)
        in->logMask |= bits;
    else
        in->logMask &= ~bits;
    return FMU_OK;
}
