/* Everything derived from the parameter list (acl_parameters.h): defaults,
 * range checks, lookup by name, serialization and comparison. */
#include "params.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "number_text.h"
#define IS_REAL_Integer     0
#define IS_REAL_Boolean     0
#define IS_REAL_AclSolver   0
#define IS_REAL_AclAxialLaw 0
#define IS_REAL_Real        1
#define TUNABLE_FIXED       0
#define TUNABLE_TUNABLE     1

typedef enum { CLOSED, OPEN_MIN, OPEN } Bounds;

typedef struct {
    const char *name;
    size_t offset;
    int isReal, tunable;
    double min, max;
    Bounds bounds;
} ParamInfo;

static const ParamInfo PARAMS[] = {
#define ACL_PARAM_INFO(name, type, def, lo, hi, bounds, unit, variability, description)                                \
    {#name, offsetof(AclParams, name), IS_REAL_##type, TUNABLE_##variability, lo, hi, bounds},
    ACL_PARAMETERS(ACL_PARAM_INFO)
#undef ACL_PARAM_INFO
};
#define N_PARAMS ACL_N_PARAMS

static double get(const AclParams *p, const ParamInfo *q)
{
    const char *at = (const char *)p + q->offset;
    return q->isReal ? *(const double *)at : (double)*(const int *)at;
}

void acl_params_default(AclParams *p)
{
#define ACL_PARAM_DEFAULT(name, type, def, ...) p->name = def;
    ACL_PARAMETERS(ACL_PARAM_DEFAULT)
#undef ACL_PARAM_DEFAULT
}

static int in_range(const ParamInfo *q, double v)
{
    return isfinite(v) && (q->bounds == CLOSED ? v >= q->min : v > q->min) &&
           (q->bounds == OPEN ? v < q->max : v <= q->max);
}

int acl_params_check(const AclParams *p, char *err, size_t n)
{
    for (int i = 0; i < N_PARAMS; i++) {
        const ParamInfo *q = &PARAMS[i];
        double v = get(p, q);
        if (in_range(q, v)) continue;
        char range[80];
        AclNumberText t;
        acl_param_range(i, range, sizeof range);
        if (q->isReal)
            snprintf(err, n, "parameter %s = %s is outside the accepted range %s", q->name,
                     acl_number_text(v, v < q->min ? q->min : q->max, &t), range);
        else
            snprintf(err, n, "parameter %s = %d is outside the accepted range %s", q->name, (int)v, range);
        return 1;
    }
    return 0;
}

int acl_param_count(void) { return N_PARAMS; }

int acl_param_index(const char *name)
{
    for (int i = 0; i < N_PARAMS; i++)
        if (strcmp(PARAMS[i].name, name) == 0) return i;
    return -1;
}

const char *acl_param_name(int index) { return index >= 0 && index < N_PARAMS ? PARAMS[index].name : NULL; }

void acl_param_range(int index, char *buf, size_t len)
{
    if (len) buf[0] = '\0';
    if (index < 0 || index >= N_PARAMS) return;
    const ParamInfo *q = &PARAMS[index];
    if (q->isReal)
        snprintf(buf, len, "%s%g, %g%s", q->bounds == CLOSED ? "[" : "(", q->min, q->max,
                 q->bounds == OPEN ? ")" : "]");
    else
        snprintf(buf, len, "[%d, %d]", (int)q->min, (int)q->max);
}

int acl_param_set(AclParams *p, int index, double value, char *err, size_t errLen)
{
    if (index < 0 || index >= N_PARAMS) {
        snprintf(err, errLen, "no parameter %d", index);
        return 1;
    }
    const ParamInfo *q = &PARAMS[index];
    char *at = (char *)p + q->offset;
    if (q->isReal) {
        *(double *)at = value;
        return 0;
    }
    if (!(value == floor(value) && fabs(value) <= 2147483647.0)) {
        snprintf(err, errLen, "parameter %s must be an integer, got %g", q->name, value);
        return 1;
    }
    *(int *)at = (int)value;
    return 0;
}

void acl_state_write_params(AclStateWriter *w, const AclParams *p)
{
    for (int i = 0; i < N_PARAMS; i++) {
        const char *at = (const char *)p + PARAMS[i].offset;
        if (PARAMS[i].isReal)
            acl_sw_f64(w, *(const double *)at);
        else
            acl_sw_i32(w, *(const int *)at);
    }
}

int acl_state_read_params(AclStateReader *r, AclParams *p)
{
    for (int i = 0; i < N_PARAMS; i++) {
        char what[96];
        char *at = (char *)p + PARAMS[i].offset;
        snprintf(what, sizeof what, "parameter %s", PARAMS[i].name);
        if (PARAMS[i].isReal) {
            acl_sr_f64(r, (double *)at, what);
        } else {
            int32_t v = 0;
            acl_sr_i32(r, &v, what);
            *(int *)at = (int)v;
        }
    }
    return r->failed;
}

int acl_params_differ(const AclParams *a, const AclParams *b, int skipTunable, char *err, size_t errLen)
{
    for (int i = 0; i < N_PARAMS; i++) {
        const ParamInfo *q = &PARAMS[i];
        if (skipTunable && q->tunable) continue;
        const char *pa = (const char *)a + q->offset, *pb = (const char *)b + q->offset;
        if (memcmp(pa, pb, q->isReal ? sizeof(double) : sizeof(int)) == 0) continue;
        if (q->isReal)
            snprintf(err, errLen, "parameter %s is %.17g in the state, %.17g in this model", q->name,
                     *(const double *)pa, *(const double *)pb);
        else
            snprintf(err, errLen, "parameter %s is %d in the state, %d in this model", q->name, *(const int *)pa,
                     *(const int *)pb);
        return 1;
    }
    return 0;
}
