/* The FMI-version-agnostic FMU instance; see fmu_instance.h.  The model
 * behind it is reached through the adapter functions of fmu_model.h. */
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_instance.h"
#include "fmu_model.h"
#include "state.h"

/* ------------------------------------------------------------------------ */
/* States and which call is allowed in which                                 */

enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,        /* initialization mode */
    ST_STEP = 1 << 2,        /* step mode (FMI 2: slaveInitialized / stepComplete) */
    ST_DISCARDED = 1 << 3,   /* a step returned Discard (FMI 2: stepFailed) */
    ST_TERMINATED = 1 << 4
};
#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_DISCARDED | ST_TERMINATED)

static const unsigned ALLOWED[FMU_CALL_COUNT] = {
    [FMU_CALL_SET_DEBUG_LOGGING] = ST_ANY,
    [FMU_CALL_SETUP_EXPERIMENT] = ST_INSTANTIATED,
    [FMU_CALL_ENTER_INIT] = ST_INSTANTIATED,
    [FMU_CALL_EXIT_INIT] = ST_INIT,
    [FMU_CALL_DO_STEP] = ST_STEP,
    [FMU_CALL_TERMINATE] = ST_STEP | ST_DISCARDED,
    [FMU_CALL_RESET] = ST_ANY,
    [FMU_CALL_GET] = ST_INIT | ST_STEP | ST_DISCARDED | ST_TERMINATED,
    [FMU_CALL_SET] = ST_INSTANTIATED | ST_INIT | ST_STEP,
    [FMU_CALL_GET_STATUS] = ST_STEP | ST_DISCARDED | ST_TERMINATED,
    [FMU_CALL_STATE] = ST_ANY,
};
/* Parameters are fixed: settable only until the end of initialization. */
#define ST_SET_PARAMETER (ST_INSTANTIATED | ST_INIT)

/* The FMI function name for messages, e.g. FN(in, fn) -> "fmi2DoStep". */
#define FN(in, name) ((in) && (in)->version == FMU_FMI3 ? "fmi3" name : "fmi2" name)

static const char *state_name(unsigned st) {
    switch (st) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initialization mode";
    case ST_STEP: return "step mode";
    case ST_DISCARDED: return "step discarded";
    case ST_TERMINATED: return "terminated";
    default: return "?";
    }
}

/* ------------------------------------------------------------------------ */
/* Logging categories (the LogCategories of both model descriptions)         */

enum {
    LOG_EVENTS = 1 << 0,
    LOG_WARNING = 1 << 1,
    LOG_DISCARD = 1 << 2,
    LOG_ERROR = 1 << 3,
    LOG_FATAL = 1 << 4,
    LOG_ALL = 1 << 5   /* enables every category, and the core's debug messages */
};
#define LOG_EVERYTHING (LOG_EVENTS | LOG_WARNING | LOG_DISCARD | LOG_ERROR | LOG_FATAL | LOG_ALL)

static const struct {
    const char *name;
    unsigned bit;
} CATEGORIES[] = {
    {"logEvents", LOG_EVENTS},         {"logStatusWarning", LOG_WARNING},
    {"logStatusDiscard", LOG_DISCARD}, {"logStatusError", LOG_ERROR},
    {"logStatusFatal", LOG_FATAL},     {"logAll", LOG_ALL},
};
#define N_CATEGORIES (sizeof CATEGORIES / sizeof CATEGORIES[0])

/* ------------------------------------------------------------------------ */

struct FmuInstance {
    FmuVersion version;
    char *name;
    char *resourceDir;   /* native, no trailing separator; NULL if none given */
    FmuLogger logger;    /* logger.fn == NULL: no logger */
    unsigned logMask;
    unsigned state;
    double startTime;
    double time;
    FmuModel *model;     /* the adapter's: parameters, inputs, the built model */
};

char *fmu_strdup(const char *s) {
    size_t n = strlen(s) + 1;
    char *d = (char *)malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

char *fmu_join_path(const char *a, const char *b) {
    size_t na = strlen(a), nb = strlen(b);
    int sep = na > 0 && a[na - 1] != '/' && a[na - 1] != '\\';
    char *p = (char *)malloc(na + (size_t)sep + nb + 1);
    if (!p) return NULL;
    memcpy(p, a, na);
    if (sep) p[na] = '/';
    memcpy(p + na + sep, b, nb + 1);
    return p;
}

/* Passes text to the importer if its category (bit) or logAll is enabled. */
static void emit(FmuInstance *in, FmuStatus status, unsigned bit, const char *text) {
    const char *category = "logAll";
    size_t i;
    if (!in || !in->logger.fn || !(in->logMask & (bit | LOG_ALL))) return;
    for (i = 0; i < N_CATEGORIES; i++)
        if (CATEGORIES[i].bit == bit) category = CATEGORIES[i].name;
    in->logger.fn(&in->logger, status, category, text);
}

static unsigned category_of(FmuStatus status) {
    switch (status) {
    case FMU_OK: return LOG_EVENTS;
    case FMU_WARNING: return LOG_WARNING;
    case FMU_DISCARD: return LOG_DISCARD;
    case FMU_ERROR: return LOG_ERROR;
    default: return LOG_FATAL;
    }
}

void fmu_log(FmuInstance *in, FmuStatus status, const char *fmt, ...) {
    char buf[2048];
    va_list ap;
    unsigned bit = category_of(status);
    if (!in || !in->logger.fn || !(in->logMask & (bit | LOG_ALL))) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    emit(in, status, bit, buf);
}

void fmu_log_debug(FmuInstance *in, const char *text) { emit(in, FMU_OK, LOG_ALL, text); }

const char *fmu_resource_dir(const FmuInstance *in) { return in->resourceDir; }

int fmu_illegal_call(FmuInstance *in, FmuCall call, const char *fn) {
    if (!in) return 1;
    if (ALLOWED[call] & in->state) return 0;
    fmu_log(in, FMU_ERROR, "%s: illegal call sequence: not allowed in state '%s'", fn,
            state_name(in->state));
    return 1;
}

FmuStatus fmu_unsupported(FmuInstance *in, const char *fn) {
    fmu_log(in, FMU_ERROR, "%s is not supported by this FMU", fn);
    return FMU_ERROR;
}

/* ------------------------------------------------------------------------ */
/* Resources                                                                  */

static int hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int is_alpha(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); }

static int same_ci(const char *a, const char *b, size_t n) {
    size_t i;
    for (i = 0; i < n; i++) {
        char x = a[i], y = b[i];
        if (x >= 'A' && x <= 'Z') x = (char)(x - 'A' + 'a');
        if (y >= 'A' && y <= 'Z') y = (char)(y - 'A' + 'a');
        if (x != y || !x) return 0;
    }
    return 1;
}

/* An absolute native path: starts with / (POSIX); on Windows also with a drive letter, colon and
 * separator, or with a backslash (UNC). */
static int is_absolute_path(const char *p) {
#ifdef _WIN32
    if (p[0] == '\\' || (is_alpha(p[0]) && p[1] == ':' && (p[2] == '/' || p[2] == '\\'))) return 1;
#endif
    return p[0] == '/';
}

char *fmu_uri_to_path(const char *uri, char *err, size_t errLen) {
    size_t i = 0, n;
    const char *p;
    char *out, *o;
    if (!uri || !*uri) {
        snprintf(err, errLen, "empty resource location");
        return NULL;
    }
    /* RFC 3986 scheme: ALPHA *(ALPHA / DIGIT / + - .) ":" ; a single letter
     * followed by ':' is a Windows drive, not a scheme. */
    while (is_alpha(uri[i]) || (i > 0 && ((uri[i] >= '0' && uri[i] <= '9') || uri[i] == '+' ||
                                          uri[i] == '-' || uri[i] == '.')))
        i++;
    if (uri[i] != ':' || i < 2) { /* no scheme: a native path, which must be absolute */
        if (!is_absolute_path(uri)) {
            snprintf(err, errLen,
                     "unsupported resource location '%s': neither a file URI (file:///path) nor "
                     "an absolute path",
                     uri);
            return NULL;
        }
        return fmu_strdup(uri);
    }
    if (i != 4 || !same_ci(uri, "file", 4)) {
        snprintf(err, errLen,
                 "unsupported resource location '%s': only file URIs (file:///path) are supported",
                 uri);
        return NULL;
    }
    p = uri + 5;
    if (p[0] == '/' && p[1] == '/') { /* authority: empty or localhost */
        const char *host = p + 2, *end = strchr(host, '/');
        size_t hl = end ? (size_t)(end - host) : strlen(host);
        if (!(hl == 0 || (hl == 9 && same_ci(host, "localhost", 9))) || !end) {
            snprintf(err, errLen,
                     "unsupported resource location '%s': the file URI must have no host or "
                     "'localhost' and an absolute path",
                     uri);
            return NULL;
        }
        p = end;
    }
    if (p[0] != '/') {
        snprintf(err, errLen, "unsupported resource location '%s': not an absolute file URI", uri);
        return NULL;
    }
    n = strcspn(p, "?#"); /* a query or fragment is not part of the path */
    out = o = (char *)malloc(n + 1);
    if (!out) {
        snprintf(err, errLen, "out of memory");
        return NULL;
    }
    for (i = 0; i < n; i++) {
        if (p[i] == '%') {
            int hi = i + 2 < n ? hex_value(p[i + 1]) : -1;
            int lo = i + 2 < n ? hex_value(p[i + 2]) : -1;
            if (hi < 0 || lo < 0 || (hi == 0 && lo == 0)) {
                snprintf(err, errLen, "malformed percent-encoding in resource location '%s'", uri);
                free(out);
                return NULL;
            }
            *o++ = (char)(hi * 16 + lo);
            i += 2;
        } else {
            *o++ = p[i];
        }
    }
    *o = '\0';
#ifdef _WIN32
    /* file:///C:/dir -> C:/dir */
    if (out[0] == '/' && is_alpha(out[1]) && out[2] == ':') memmove(out, out + 1, strlen(out));
#endif
    return out;
}

/* Strips trailing separators (keeping a lone root "/"). */
static void strip_separators(char *path) {
    size_t n = strlen(path);
    while (n > 1 && (path[n - 1] == '/' || path[n - 1] == '\\')) path[--n] = '\0';
}

/* ------------------------------------------------------------------------ */
/* The variable table                                                        */

static const FmuVariable *find_variable(unsigned int vr, size_t *element) {
    const FmuVariable *t = FMU_MODEL_INFO.variables;
    size_t lo = 0, hi = FMU_MODEL_INFO.nVariables; /* sorted by vr */
    *element = 0;
    while (hi - lo > 1) {
        size_t mid = (lo + hi) / 2;
        if (t[mid].vr <= vr) lo = mid; else hi = mid;
    }
    if (vr < t[lo].vr || vr >= t[lo].vr + (unsigned)t[lo].n) return NULL;
    *element = vr - t[lo].vr;
    return &t[lo];
}

/* Elements of variable v addressed by one value reference: FMI 2 one (its
 * element), FMI 3 all. */
static size_t first_element(const FmuInstance *in, size_t e) { return in->version == FMU_FMI2 ? e : 0; }
static size_t end_element(const FmuInstance *in, const FmuVariable *v, size_t e) {
    return in->version == FMU_FMI2 ? e + 1 : (size_t)v->n;
}

/* ------------------------------------------------------------------------ */
/* Life cycle                                                                */

FmuInstance *fmu_create(FmuVersion version, const char *instanceName, const char *token,
                        const char *resource, int loggingOn, const FmuLogger *logger) {
    char err[1024];
    const char *fn = version == FMU_FMI2 ? "fmi2Instantiate" : "fmi3InstantiateCoSimulation";
    FmuInstance *in = (FmuInstance *)calloc(1, sizeof *in);
    if (!in) {
        if (logger && logger->fn) logger->fn(logger, FMU_FATAL, "logStatusFatal", "out of memory");
        return NULL;
    }
    in->version = version;
    in->logMask = loggingOn ? LOG_EVERYTHING : (LOG_ERROR | LOG_FATAL);
    in->name = fmu_strdup(instanceName && *instanceName ? instanceName : "?");
    if (logger) in->logger = *logger;
    in->logger.instanceName = in->name ? in->name : "?";
    in->state = ST_INSTANTIATED;
    if (!in->name) {
        fmu_log(in, FMU_FATAL, "%s: out of memory", fn);
        goto fail;
    }
    if (!instanceName || !*instanceName) {
        fmu_log(in, FMU_ERROR, "%s: the instance name must not be empty", fn);
        goto fail;
    }
    if (!token || strcmp(token, FMU_MODEL_INFO.token) != 0) {
        fmu_log(in, FMU_ERROR,
                "%s: wrong %s '%s', expected '%s': the model description does not belong "
                "to this binary",
                fn, version == FMU_FMI2 ? "GUID" : "instantiation token", token ? token : "(null)",
                FMU_MODEL_INFO.token);
        goto fail;
    }
    if (resource && *resource) {
        /* FMI 2: a file URI; FMI 3: an absolute native path.  Each version
         * also takes the other's form (importers mix them up): an absolute
         * path has no scheme, and no absolute path is a file URI. */
        in->resourceDir = fmu_uri_to_path(resource, err, sizeof err);
        if (!in->resourceDir) {
            fmu_log(in, FMU_ERROR, "%s: %s", fn, err);
            goto fail;
        }
        strip_separators(in->resourceDir);
    }
    in->model = fmu_model_new(in);
    if (!in->model) {
        fmu_log(in, FMU_FATAL, "%s: out of memory", fn);
        goto fail;
    }
    fmu_log(in, FMU_OK, "%s: instantiated (resources: %s)", fn,
            in->resourceDir ? in->resourceDir : "none");
    return in;
fail:
    fmu_free(in);
    return NULL;
}

void fmu_free(FmuInstance *in) {
    if (!in) return;
    fmu_model_free(in->model);
    free(in->resourceDir);
    free(in->name);
    free(in);
}

FmuStatus fmu_set_debug_logging(FmuInstance *in, int loggingOn, size_t nCategories,
                                const char *const categories[]) {
    const char *fn = FN(in, "SetDebugLogging");
    size_t i, j;
    unsigned bits = 0;
    if (fmu_illegal_call(in, FMU_CALL_SET_DEBUG_LOGGING, fn)) return FMU_ERROR;
    if (nCategories == 0) {
        in->logMask = loggingOn ? LOG_EVERYTHING : 0;
        return FMU_OK;
    }
    if (!categories) {
        fmu_log(in, FMU_ERROR, "%s: categories is NULL but nCategories = %zu", fn,
                nCategories);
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
    if (loggingOn) in->logMask |= bits;
    else in->logMask &= ~bits;
    return FMU_OK;
}

FmuStatus fmu_setup_experiment(FmuInstance *in, double startTime) {
    if (fmu_illegal_call(in, FMU_CALL_SETUP_EXPERIMENT, "fmi2SetupExperiment")) return FMU_ERROR;
    in->startTime = startTime;
    return FMU_OK;
}

FmuStatus fmu_enter_initialization(FmuInstance *in, int startTimeGiven, double startTime) {
    const char *fn = FN(in, "EnterInitializationMode");
    if (fmu_illegal_call(in, FMU_CALL_ENTER_INIT, fn)) return FMU_ERROR;
    if (startTimeGiven) in->startTime = startTime;
    if (!isfinite(in->startTime)) {
        fmu_log(in, FMU_ERROR, "%s: the start time is not finite", fn);
        return FMU_ERROR;
    }
    in->time = in->startTime;
    in->state = ST_INIT;
    return FMU_OK;
}

FmuStatus fmu_exit_initialization(FmuInstance *in) {
    const char *fn = FN(in, "ExitInitializationMode");
    if (fmu_illegal_call(in, FMU_CALL_EXIT_INIT, fn)) return FMU_ERROR;
    if (fmu_model_update(in->model, fn, 1) != FMU_OK) return FMU_ERROR;
    in->state = ST_STEP;
    return FMU_OK;
}

FmuStatus fmu_do_step(FmuInstance *in, double t, double h) {
    const char *fn = FN(in, "DoStep");
    char err[1024];
    if (fmu_illegal_call(in, FMU_CALL_DO_STEP, fn)) return FMU_ERROR;
    if (!(h > 0.0) || !isfinite(h)) {
        fmu_log(in, FMU_ERROR, "%s: the communication step size must be > 0, got %g", fn, h);
        return FMU_ERROR;
    }
    /* The FMU's time is the end of the last step; a master may differ by
     * round-off but must not skip or repeat an interval. */
    if (!isfinite(t) || fabs(t - in->time) > 1e-9 * fmax(1.0, fabs(in->time))) {
        fmu_log(in, FMU_ERROR,
                "%s: the current communication point %.17g is not the FMU's time %.17g", fn, t,
                in->time);
        return FMU_ERROR;
    }
    err[0] = '\0';
    if (fmu_model_step(in->model, t, h, err, sizeof err) != 0) {
        /* The model's state is as before the call.  FMI 2 enters stepFailed
         * (a master rolls back with fmi2SetFMUstate); FMI 3 has no such
         * state: its Discard leaves the FMU as it was, in step mode, and the
         * importer may retry from lastSuccessfulTime with a shorter step. */
        if (in->version == FMU_FMI2) in->state = ST_DISCARDED;
        fmu_log(in, FMU_DISCARD, "%s: the step from t = %g to %g failed (the state at t = %g "
                "is kept): %s", fn, t, t + h, in->time, err);
        return FMU_DISCARD;
    }
    in->time = t + h;
    return FMU_OK;
}

FmuStatus fmu_terminate(FmuInstance *in) {
    const char *fn = FN(in, "Terminate");
    if (fmu_illegal_call(in, FMU_CALL_TERMINATE, fn)) return FMU_ERROR;
    in->state = ST_TERMINATED;
    return FMU_OK;
}

FmuStatus fmu_reset(FmuInstance *in) {
    const char *fn = FN(in, "Reset");
    if (fmu_illegal_call(in, FMU_CALL_RESET, fn)) return FMU_ERROR;
    if (fmu_model_reset(in->model) != 0) {
        fmu_log(in, FMU_FATAL, "%s: out of memory", fn);
        return FMU_FATAL;
    }
    in->startTime = in->time = 0.0;
    in->state = ST_INSTANTIATED;
    return FMU_OK;
}

double fmu_time(const FmuInstance *in) { return in ? in->time : 0.0; }

int fmu_step_discarded(const FmuInstance *in) { return in && in->state == ST_DISCARDED; }

/* ------------------------------------------------------------------------ */
/* Get and set                                                                */

static int accepts(FmuBuffer b, FmuVarType t) {
    switch (b) {
    case FMU_BUF_REAL: return t == FMU_TYPE_REAL;
    case FMU_BUF_INT: return t == FMU_TYPE_INTEGER || t == FMU_TYPE_ENUMERATION;
    case FMU_BUF_INT32: return t == FMU_TYPE_INTEGER;
    case FMU_BUF_INT64: return t == FMU_TYPE_ENUMERATION;
    case FMU_BUF_BOOL_INT:
    case FMU_BUF_BOOL: return t == FMU_TYPE_BOOLEAN;
    case FMU_BUF_STRING: return t == FMU_TYPE_STRING;
    default: return 0;
    }
}

static const char *type_name(const FmuInstance *in, FmuVarType t) {
    static const char *const names2[] = {"Real", "Integer", "Boolean", "String", "Enumeration"};
    static const char *const names3[] = {"Float64", "Int32", "Boolean", "String", "Enumeration"};
    return (in->version == FMU_FMI2 ? names2 : names3)[t];
}

/* Checks the value references and their types, counts the elements. */
static FmuStatus check_refs(FmuInstance *in, const char *fn, const unsigned int vr[], size_t nvr,
                            FmuBuffer type, size_t nValues, const void *values, int *needOutputs) {
    size_t i, e, count = 0;
    if (nvr > 0 && !vr) {
        fmu_log(in, FMU_ERROR, "%s: vr is NULL but nvr = %zu", fn, nvr);
        return FMU_ERROR;
    }
    if (nValues > 0 && !values) {
        fmu_log(in, FMU_ERROR, "%s: values is NULL but nValues = %zu", fn, nValues);
        return FMU_ERROR;
    }
    for (i = 0; i < nvr; i++) {
        const FmuVariable *v = find_variable(vr[i], &e);
        if (!v || (in->version == FMU_FMI3 && e != 0)) {
            fmu_log(in, FMU_ERROR, "%s: unknown value reference %u", fn, vr[i]);
            return FMU_ERROR;
        }
        if (!accepts(type, v->type)) {
            fmu_log(in, FMU_ERROR, "%s: variable '%s' (value reference %u) is of type %s", fn,
                    v->name, vr[i], type_name(in, v->type));
            return FMU_ERROR;
        }
        if (v->causality == FMU_CAUSALITY_OUTPUT) *needOutputs = 1;
        count += end_element(in, v, e) - first_element(in, e);
    }
    if (count != nValues) {
        fmu_log(in, FMU_ERROR, "%s: nValues = %zu, but the value references have %zu elements",
                fn, nValues, count);
        return FMU_ERROR;
    }
    return FMU_OK;
}

/* The outputs a get reads.  In initialization mode: the equilibrium at the
 * initial values, built on first demand and rebuilt after a set. */
static FmuStatus ensure_outputs(FmuInstance *in, const char *fn) {
    return fmu_model_update(in->model, fn, in->state == ST_INIT);
}

FmuStatus fmu_get(FmuInstance *in, const char *fn, const unsigned int vr[], size_t nvr,
                  FmuBuffer type, void *values, size_t nValues) {
    size_t i, e, k = 0;
    int needOutputs = 0;
    char err[256];
    if (fmu_illegal_call(in, FMU_CALL_GET, fn)) return FMU_ERROR;
    if (check_refs(in, fn, vr, nvr, type, nValues, values, &needOutputs) != FMU_OK) return FMU_ERROR;
    if (needOutputs && ensure_outputs(in, fn) != FMU_OK) return FMU_ERROR;
    for (i = 0; i < nvr; i++) {
        size_t first = 0;
        const FmuVariable *v = find_variable(vr[i], &first);
        if (!v) return FMU_ERROR; /* checked by check_refs already */
        for (e = first_element(in, first); e < end_element(in, v, first); e++, k++) {
            FmuValue x = {0.0, 0, NULL};
            if (v->causality == FMU_CAUSALITY_INDEPENDENT) {
                x.real = in->time;
            } else if (fmu_model_get(in->model, (FmuElement){v, e}, &x, err, sizeof err) != 0) {
                fmu_log(in, FMU_ERROR, "%s: '%s': %s", fn, v->name, err);
                return FMU_ERROR;
            }
            switch (type) {
            case FMU_BUF_REAL: ((double *)values)[k] = x.real; break;
            case FMU_BUF_INT: ((int *)values)[k] = (int)x.integer; break;
            case FMU_BUF_INT32: ((int32_t *)values)[k] = (int32_t)x.integer; break;
            case FMU_BUF_INT64: ((int64_t *)values)[k] = (int64_t)x.integer; break;
            case FMU_BUF_BOOL_INT: ((int *)values)[k] = x.integer != 0; break;
            case FMU_BUF_BOOL: ((bool *)values)[k] = x.integer != 0; break;
            case FMU_BUF_STRING: ((const char **)values)[k] = x.string; break;
            default: break;
            }
        }
    }
    return FMU_OK;
}

/* Element k of a set call's buffer as an FmuValue; nonzero (logged) if an
 * integer is out of the range of int or a string is NULL. */
static int buffer_value(FmuInstance *in, const char *fn, const FmuVariable *v, FmuBuffer type,
                        const void *values, size_t k, FmuValue *x) {
    long long n = 0;
    switch (type) {
    case FMU_BUF_REAL: x->real = ((const double *)values)[k]; return 0;
    case FMU_BUF_STRING:
        x->string = ((const char *const *)values)[k];
        if (!x->string) {
            fmu_log(in, FMU_ERROR, "%s: NULL string for '%s'", fn, v->name);
            return 1;
        }
        return 0;
    case FMU_BUF_INT: n = ((const int *)values)[k]; break;
    case FMU_BUF_INT32: n = ((const int32_t *)values)[k]; break;
    case FMU_BUF_INT64: n = ((const int64_t *)values)[k]; break;
    case FMU_BUF_BOOL_INT: n = ((const int *)values)[k] != 0; break;
    case FMU_BUF_BOOL: {
        /* Its bytes: an importer's bool holding neither 0 nor 1 is true, not
         * undefined behaviour here. */
        unsigned char b[sizeof(bool)];
        size_t j;
        memcpy(b, (const bool *)values + k, sizeof b);
        for (j = 0; j < sizeof b; j++) n |= b[j];
        n = n != 0;
        break;
    }
    default: break;
    }
    if (n < INT_MIN || n > INT_MAX) {
        char range[256];
        fmu_model_range(v, range, sizeof range);
        if (!range[0]) snprintf(range, sizeof range, "[%d, %d]", INT_MIN, INT_MAX);
        fmu_log(in, FMU_ERROR, "%s: value %lld for '%s' is outside the accepted range %s", fn, n,
                v->name, range);
        return 1;
    }
    x->integer = n;
    return 0;
}

/* One pass over a set call: with write == 0 only checks, so that a refused
 * call changes nothing. */
static FmuStatus set_pass(FmuInstance *in, const char *fn, const unsigned int vr[], size_t nvr,
                          FmuBuffer type, const void *values, int write) {
    size_t i, e, k = 0;
    for (i = 0; i < nvr; i++) {
        size_t first = 0;
        const FmuVariable *v = find_variable(vr[i], &first);
        if (!v) return FMU_ERROR; /* checked by check_refs already */
        if (v->causality == FMU_CAUSALITY_OUTPUT || v->causality == FMU_CAUSALITY_INDEPENDENT) {
            fmu_log(in, FMU_ERROR, "%s: '%s' is an %s and cannot be set", fn, v->name,
                    v->causality == FMU_CAUSALITY_OUTPUT ? "output" : "independent variable");
            return FMU_ERROR;
        }
        if (v->causality == FMU_CAUSALITY_PARAMETER && !(in->state & ST_SET_PARAMETER) &&
            !(v->tunable && in->state == ST_STEP)) {
            fmu_log(in, FMU_ERROR,
                    "%s: '%s' is a %s parameter: it can only be set before the end of "
                    "initialization%s, not in state '%s'",
                    fn, v->name, v->tunable ? "tunable" : "fixed", v->tunable ? " or in step mode" : "",
                    state_name(in->state));
            return FMU_ERROR;
        }
        for (e = first_element(in, first); e < end_element(in, v, first); e++, k++) {
            FmuValue x = {0.0, 0, NULL};
            FmuStatus st;
            if (buffer_value(in, fn, v, type, values, k, &x)) return FMU_ERROR;
            if (!write) continue;
            st = fmu_model_set(in->model, (FmuElement){v, e}, &x);
            if (st != FMU_OK) {
                fmu_log(in, st, "%s: out of memory", fn);
                return st;
            }
        }
    }
    return FMU_OK;
}

FmuStatus fmu_set(FmuInstance *in, const char *fn, const unsigned int vr[], size_t nvr,
                  FmuBuffer type, const void *values, size_t nValues) {
    int needOutputs = 0;
    FmuStatus st;
    if (fmu_illegal_call(in, FMU_CALL_SET, fn)) return FMU_ERROR;
    if (check_refs(in, fn, vr, nvr, type, nValues, values, &needOutputs) != FMU_OK) return FMU_ERROR;
    st = set_pass(in, fn, vr, nvr, type, values, 0);
    if (st == FMU_OK) st = set_pass(in, fn, vr, nvr, type, values, 1);
    /* Before the end of initialization any change invalidates the model built
     * at the initial values; in step mode an input is the next step's. */
    if (st == FMU_OK && nvr > 0 && in->state != ST_STEP) fmu_model_invalidate(in->model);
    return st;
}

/* ------------------------------------------------------------------------ */
/* FMU states                                                                */

/* Serialized FMU state, format version 2 (FMU_STATE_VERSION).  Little-endian,
 * written field by field with the codec of state.h (u32, u64 as 4 or 8 bytes
 * least significant first, f64 as the u64 of its IEEE 754 binary64 bits), no
 * padding, no pointers:
 *
 *   header
 *     8 bytes  magic (FMU_MODEL_INFO.stateMagic: "ACLFIBER", "ACLKNEE1")
 *     u32      byte-order mark 0x01020304 (the bytes 04 03 02 01)
 *     u32      format version (2)
 *     f64      1.5, checks the binary64 layout of doubles
 *     u64      total size in bytes, checksum included
 *     u32      FMI version of the instance that wrote it (2 or 3; a state
 *              restores into either, the model and variables are the same)
 *     u32 L, then L bytes: the instantiation token (no terminating NUL)
 *   FMU level
 *     u32      FMI state: 1 instantiated, 2 initialization mode, 3 step mode,
 *              4 step discarded, 5 terminated
 *     f64      start time, f64 time (the current communication point)
 *   model
 *     u64 K, then K bytes: the adapter's section (its format is in the
 *              adapter: the parameters and inputs as set, and the state of
 *              the model if one is built and up to date)
 *   u64        FNV-1a 64 checksum of every byte before it
 *
 * Deserializing checks everything: sizes, magic, byte order, version, the
 * double layout, the checksum, the token (a state of another FMU is refused
 * by name), the FMI state and its consistency with the presence of a built
 * model, finite times, and the adapter's section (fmu_model_state_check).
 * Setting a state then restores the section into the instance's model
 * (fmu_model_state_apply), which may rebuild it. */

#define FMU_STATE_VERSION 2u
#define FMU_STATE_BOM UINT32_C(0x01020304)
#define FMU_STATE_OBJECT_TAG UINT32_C(0x41434C53)
#define FMU_STATE_MAX_TOKEN 1024u

/* The object behind an fmi2FMUstate / fmi3FMUState: the serialized bytes. */
typedef struct {
    uint32_t tag; /* FMU_STATE_OBJECT_TAG while alive */
    size_t size;
    unsigned char *bytes;
} FmuStateObject;

static const unsigned STATE_CODES[] = {ST_INSTANTIATED, ST_INIT, ST_STEP, ST_DISCARDED, ST_TERMINATED};
#define N_STATE_CODES (sizeof STATE_CODES / sizeof STATE_CODES[0])

static uint32_t state_code(unsigned st) {
    uint32_t i;
    for (i = 0; i < N_STATE_CODES; i++)
        if (STATE_CODES[i] == st) return i + 1;
    return 0;
}

/* Writes the serialized state of in (counting only when w->buf is NULL). */
static int write_fmu_state(FmuInstance *in, AclStateWriter *w, size_t total, char *err, size_t errLen) {
    const char *token = FMU_MODEL_INFO.token;
    size_t tokenLen = strlen(token), sectionStart;
    AclStateWriter count;
    acl_sw_bytes(w, FMU_MODEL_INFO.stateMagic, 8);
    acl_sw_u32(w, FMU_STATE_BOM);
    acl_sw_u32(w, FMU_STATE_VERSION);
    acl_sw_f64(w, 1.5);
    acl_sw_u64(w, (uint64_t)total);
    acl_sw_u32(w, in->version == FMU_FMI3 ? 3u : 2u);
    acl_sw_u32(w, (uint32_t)tokenLen);
    acl_sw_bytes(w, token, tokenLen);
    acl_sw_u32(w, state_code(in->state));
    acl_sw_f64(w, in->startTime);
    acl_sw_f64(w, in->time);
    acl_sw_init(&count, NULL, 0);
    if (fmu_model_state_write(in->model, &count, err, errLen)) return 1;
    acl_sw_u64(w, (uint64_t)count.pos);
    sectionStart = w->pos;
    if (fmu_model_state_write(in->model, w, err, errLen)) return 1;
    if (w->pos - sectionStart != count.pos) {
        snprintf(err, errLen, "internal error: the model's state section changed size");
        return 1;
    }
    acl_sw_u64(w, w->hash);
    return 0;
}

/* A state as read back. */
typedef struct {
    unsigned fmiState;   /* ST_* */
    double startTime, time;
    const unsigned char *section; /* the adapter's, within the bytes */
    size_t sectionSize;
} DecodedState;

/* Checks a serialized state completely; returns nonzero with the reason. */
static int decode_state(const unsigned char *bytes, size_t size, DecodedState *d, char *err,
                        size_t errLen) {
    AclStateReader r;
    const unsigned char *p = NULL;
    const char *token = FMU_MODEL_INFO.token, *magic = FMU_MODEL_INFO.stateMagic;
    uint32_t bom = 0, version = 0, fmiVersion = 0, tokenLen = 0, code = 0;
    uint64_t total = 0, sectionSize = 0, checksum = 0;
    double check = 0.0;
    int hasModel = 0;
    char why[512];
    const size_t headerLen = 8 + 4 + 4 + 8 + 8;

    memset(d, 0, sizeof *d);
    if (!bytes) {
        snprintf(err, errLen, "no serialized state (NULL)");
        return 1;
    }
    acl_sr_init(&r, bytes, size, err, errLen);
    if (size < headerLen)
        return acl_sr_fail(&r, "%zu bytes are too short for a state of this FMU (header: %zu bytes)",
                           size, headerLen);
    acl_sr_bytes(&r, &p, 8, "the magic");
    if (memcmp(p, magic, 8) != 0)
        return acl_sr_fail(&r, "not a state of this FMU (its first 8 bytes are not \"%.8s\")", magic);
    acl_sr_u32(&r, &bom, "the byte-order mark");
    if (bom != FMU_STATE_BOM)
        return acl_sr_fail(&r, "byte-order mark 0x%08lx, expected 0x%08lx: the state is corrupt",
                           (unsigned long)bom, (unsigned long)FMU_STATE_BOM);
    acl_sr_u32(&r, &version, "the format version");
    if (version != FMU_STATE_VERSION)
        return acl_sr_fail(&r, "state format version %lu, this FMU reads version %u",
                           (unsigned long)version, FMU_STATE_VERSION);
    acl_sr_f64(&r, &check, "the double check value");
    if (check != 1.5)
        return acl_sr_fail(&r, "the double check value reads %g, not 1.5: doubles are laid out "
                           "differently on this platform, or the state is corrupt", check);
    acl_sr_u64(&r, &total, "the total size");
    if (total != (uint64_t)size)
        return acl_sr_fail(&r, total > (uint64_t)size
                                   ? "truncated: %zu bytes given, the state has %llu"
                                   : "%zu bytes given, the state has %llu (trailing bytes)",
                           size, (unsigned long long)total);
    if (size < headerLen + 8)
        return acl_sr_fail(&r, "%zu bytes are too short for a state of this FMU", size);
    {
        size_t i;
        for (i = 0; i < 8; i++) checksum |= (uint64_t)bytes[size - 8 + i] << (8 * i);
        if (checksum != acl_fnv1a(ACL_FNV1A_INIT, bytes, size - 8))
            return acl_sr_fail(&r, "checksum mismatch: the state is corrupt");
        r.size = size - 8; /* the checksum is not part of what follows */
    }
    acl_sr_u32(&r, &fmiVersion, "the FMI version");
    if (!r.failed && fmiVersion != 2 && fmiVersion != 3)
        return acl_sr_fail(&r, "FMI version %lu (2 or 3)", (unsigned long)fmiVersion);
    acl_sr_u32(&r, &tokenLen, "the token length");
    if (!r.failed && tokenLen > FMU_STATE_MAX_TOKEN)
        return acl_sr_fail(&r, "token of %lu bytes (at most %u)", (unsigned long)tokenLen,
                           FMU_STATE_MAX_TOKEN);
    if (acl_sr_bytes(&r, &p, tokenLen, "the instantiation token")) return 1;
    if (tokenLen != strlen(token) || memcmp(p, token, tokenLen) != 0) {
        char other[FMU_STATE_MAX_TOKEN + 1];
        size_t i;
        for (i = 0; i < tokenLen; i++) other[i] = p[i] >= 32 && p[i] < 127 ? (char)p[i] : '?';
        other[tokenLen] = '\0';
        return acl_sr_fail(&r, "the state belongs to another FMU: instantiation token '%s', this "
                           "FMU has '%s'", other, token);
    }
    acl_sr_u32(&r, &code, "the FMI state");
    if (!r.failed && (code < 1 || code > N_STATE_CODES))
        return acl_sr_fail(&r, "FMI state code %lu (1..%u)", (unsigned long)code,
                           (unsigned)N_STATE_CODES);
    if (!r.failed) d->fmiState = STATE_CODES[code - 1];
    acl_sr_finite(&r, &d->startTime, 1, "the start time");
    acl_sr_finite(&r, &d->time, 1, "the time");
    acl_sr_u64(&r, &sectionSize, "the size of the model's section");
    if (r.failed) return 1;
    if (sectionSize != (uint64_t)(r.size - r.pos))
        return acl_sr_fail(&r, "the model's section has %llu bytes, %zu are left before the checksum",
                           (unsigned long long)sectionSize, r.size - r.pos);
    d->section = bytes + r.pos;
    d->sectionSize = (size_t)sectionSize;
    if (fmu_model_state_check(d->section, d->sectionSize, &hasModel, why, sizeof why))
        return acl_sr_fail(&r, "%s", why);
    if (!hasModel && d->fmiState != ST_INSTANTIATED && d->fmiState != ST_INIT)
        return acl_sr_fail(&r, "a state in '%s' without a model state", state_name(d->fmiState));
    if (hasModel && d->fmiState == ST_INSTANTIATED)
        return acl_sr_fail(&r, "a state in 'instantiated' with a model state");
    return 0;
}

/* The state object behind a state handle, or NULL (logged) if it is none. */
static FmuStateObject *state_object(FmuInstance *in, const char *fn, void *state) {
    FmuStateObject *s = (FmuStateObject *)state;
    if (!s) {
        fmu_log(in, FMU_ERROR, "%s: the FMU state is NULL", fn);
        return NULL;
    }
    if (s->tag != FMU_STATE_OBJECT_TAG) {
        fmu_log(in, FMU_ERROR, "%s: not an FMU state of this FMU (or one already freed)", fn);
        return NULL;
    }
    return s;
}

/* *state (reused if it is an existing state object, else a new one) gets
 * the bytes; takes ownership of bytes. */
static FmuStatus store_state(FmuInstance *in, const char *fn, void **state, unsigned char *bytes,
                             size_t size) {
    FmuStateObject *s;
    if (*state) {
        s = state_object(in, fn, *state);
        if (!s) {
            free(bytes);
            return FMU_ERROR;
        }
        free(s->bytes);
    } else {
        s = (FmuStateObject *)calloc(1, sizeof *s);
        if (!s) {
            free(bytes);
            fmu_log(in, FMU_ERROR, "%s: out of memory", fn);
            return FMU_ERROR;
        }
        s->tag = FMU_STATE_OBJECT_TAG;
    }
    s->bytes = bytes;
    s->size = size;
    *state = s;
    return FMU_OK;
}

FmuStatus fmu_get_state(FmuInstance *in, const char *fn, void **state) {
    char err[1024];
    AclStateWriter w;
    unsigned char *bytes;
    size_t size;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    if (!state) {
        fmu_log(in, FMU_ERROR, "%s: the FMUstate argument is NULL", fn);
        return FMU_ERROR;
    }
    if (*state && !state_object(in, fn, *state)) return FMU_ERROR;
    acl_sw_init(&w, NULL, 0);
    if (write_fmu_state(in, &w, 0, err, sizeof err)) {
        fmu_log(in, FMU_ERROR, "%s: %s", fn, err);
        return FMU_ERROR;
    }
    size = w.pos;
    bytes = (unsigned char *)malloc(size);
    if (!bytes) {
        fmu_log(in, FMU_ERROR, "%s: out of memory for a state of %zu bytes", fn, size);
        return FMU_ERROR;
    }
    acl_sw_init(&w, bytes, size);
    if (write_fmu_state(in, &w, size, err, sizeof err) || acl_sw_overflow(&w) || w.pos != size) {
        fmu_log(in, FMU_ERROR, "%s: %s", fn, err[0] ? err : "internal error: the state size changed");
        free(bytes);
        return FMU_ERROR;
    }
    return store_state(in, fn, state, bytes, size);
}

FmuStatus fmu_set_state(FmuInstance *in, const char *fn, void *state) {
    char err[1024];
    DecodedState d;
    FmuStateObject *s;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    s = state_object(in, fn, state);
    if (!s) return FMU_ERROR;
    if (decode_state(s->bytes, s->size, &d, err, sizeof err)) {
        fmu_log(in, FMU_ERROR, "%s: state refused: %s", fn, err);
        return FMU_ERROR;
    }
    if (fmu_model_state_apply(in->model, fn, d.section, d.sectionSize) != FMU_OK) return FMU_ERROR;
    in->startTime = d.startTime;
    in->time = d.time;
    in->state = d.fmiState;
    return FMU_OK;
}

FmuStatus fmu_free_state(FmuInstance *in, const char *fn, void **state) {
    FmuStateObject *s;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    if (!state) {
        fmu_log(in, FMU_ERROR, "%s: the FMUstate argument is NULL", fn);
        return FMU_ERROR;
    }
    if (!*state) return FMU_OK; /* nothing to free */
    s = state_object(in, fn, *state);
    if (!s) return FMU_ERROR;
    s->tag = 0;
    free(s->bytes);
    free(s);
    *state = NULL;
    return FMU_OK;
}

FmuStatus fmu_serialized_state_size(FmuInstance *in, const char *fn, void *state, size_t *size) {
    FmuStateObject *s;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    s = state_object(in, fn, state);
    if (!s) return FMU_ERROR;
    if (!size) {
        fmu_log(in, FMU_ERROR, "%s: size is NULL", fn);
        return FMU_ERROR;
    }
    *size = s->size;
    return FMU_OK;
}

FmuStatus fmu_serialize_state(FmuInstance *in, const char *fn, void *state, unsigned char *bytes,
                              size_t size) {
    FmuStateObject *s;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    s = state_object(in, fn, state);
    if (!s) return FMU_ERROR;
    if (!bytes || size < s->size) {
        fmu_log(in, FMU_ERROR, "%s: the buffer has %zu bytes, the state needs %zu", fn,
                bytes ? size : 0, s->size);
        return FMU_ERROR;
    }
    memcpy(bytes, s->bytes, s->size);
    return FMU_OK;
}

FmuStatus fmu_deserialize_state(FmuInstance *in, const char *fn, const unsigned char *bytes,
                                size_t size, void **state) {
    char err[1024];
    DecodedState d;
    unsigned char *copy;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    if (!state) {
        fmu_log(in, FMU_ERROR, "%s: the FMUstate argument is NULL", fn);
        return FMU_ERROR;
    }
    if (*state && !state_object(in, fn, *state)) return FMU_ERROR;
    if (decode_state(bytes, size, &d, err, sizeof err)) {
        fmu_log(in, FMU_ERROR, "%s: state refused: %s", fn, err);
        return FMU_ERROR;
    }
    copy = (unsigned char *)malloc(size);
    if (!copy) {
        fmu_log(in, FMU_ERROR, "%s: out of memory for a state of %zu bytes", fn, size);
        return FMU_ERROR;
    }
    memcpy(copy, bytes, size);
    return store_state(in, fn, state, copy, size);
}

/* ------------------------------------------------------------------------ */
/* Directional derivatives                                                   */

/* The elements of value references (FMI 2: one each; FMI 3: whole
 * variables), malloc'ed into *out; returns their count, or (size_t)-1 after
 * logging an unknown reference or no memory. */
static size_t expand(FmuInstance *in, const char *fn, const unsigned int refs[], size_t nrefs,
                     FmuElement **out) {
    size_t i, n = 0, first;
    *out = NULL;
    for (i = 0; i < nrefs; i++) {
        const FmuVariable *v = find_variable(refs[i], &first);
        if (!v || (in->version == FMU_FMI3 && first != 0)) {
            fmu_log(in, FMU_ERROR, "%s: unknown value reference %u", fn, refs[i]);
            return (size_t)-1;
        }
        n += end_element(in, v, first) - first_element(in, first);
    }
    if (n && !(*out = malloc(n * sizeof **out))) {
        fmu_log(in, FMU_ERROR, "%s: out of memory", fn);
        return (size_t)-1;
    }
    for (i = 0, n = 0; i < nrefs; i++) {
        const FmuVariable *v = find_variable(refs[i], &first);
        size_t e;
        for (e = first_element(in, first); e < end_element(in, v, first); e++)
            (*out)[n++] = (FmuElement){v, e};
    }
    return n;
}

FmuStatus fmu_directional_derivative(FmuInstance *in, const char *fn, const unsigned int unknowns[],
                                     size_t nUnknowns, const unsigned int knowns[], size_t nKnowns,
                                     const double seed[], size_t nSeed, double sensitivity[],
                                     size_t nSensitivity) {
    FmuElement *ek = NULL, *eu = NULL;
    size_t nk, nu;
    FmuStatus status = FMU_ERROR;
    if (fmu_illegal_call(in, FMU_CALL_GET, fn)) return FMU_ERROR;
    if (!FMU_MODEL_INFO.providesDerivatives) return fmu_unsupported(in, fn);
    if ((nUnknowns && (!unknowns || !sensitivity)) || (nKnowns && (!knowns || !seed))) {
        fmu_log(in, FMU_ERROR, "%s: NULL argument", fn);
        return FMU_ERROR;
    }
    nk = expand(in, fn, knowns, nKnowns, &ek);
    nu = nk == (size_t)-1 ? (size_t)-1 : expand(in, fn, unknowns, nUnknowns, &eu);
    if (nu == (size_t)-1) goto done;
    if (nk != nSeed || nu != nSensitivity) {
        fmu_log(in, FMU_ERROR, "%s: %zu seed and %zu sensitivity values given, the value references have "
                "%zu and %zu elements", fn, nSeed, nSensitivity, nk, nu);
        goto done;
    }
    if (ensure_outputs(in, fn) != FMU_OK) goto done;
    status = fmu_model_directional_derivative(in->model, fn, eu, nu, ek, nk, seed, sensitivity);
done:
    free(ek);
    free(eu);
    return status;
}
