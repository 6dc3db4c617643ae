/* Get and set by value reference through the model's generated variable
 * table, and directional derivatives (fmu_instance.h). */
#include <limits.h>
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_internal.h"
#include "number_text.h"

/* Parameters are fixed: settable only until the end of initialization. */
#define ST_SET_PARAMETER (ST_INSTANTIATED | ST_INIT)

/* ------------------------------------------------------------------------ */
/* The variable table                                                        */

static const FmuVariable *find_variable(unsigned int vr, size_t *element)
{
    const FmuVariable *t = FMU_MODEL_INFO.variables;
    size_t lo = 0, hi = FMU_MODEL_INFO.nVariables; /* sorted by vr */
    *element = 0;
    while (hi - lo > 1) {
        size_t mid = (lo + hi) / 2;
        if (t[mid].vr <= vr)
            lo = mid;
        else
            hi = mid;
    }
    if (vr < t[lo].vr || vr >= t[lo].vr + (unsigned)t[lo].n) return NULL;
    *element = vr - t[lo].vr;
    return &t[lo];
}

/* Elements of variable v addressed by one value reference: FMI 2 one (its
 * element), FMI 3 all. */
static size_t first_element(const FmuInstance *in, size_t e) { return in->version == FMU_FMI2 ? e : 0; }
static size_t end_element(const FmuInstance *in, const FmuVariable *v, size_t e)
{
    return in->version == FMU_FMI2 ? e + 1 : (size_t)v->n;
}

/* ------------------------------------------------------------------------ */
/* Get and set                                                                */

static int accepts(FmuBuffer b, FmuVarType t)
{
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

static const char *type_name(const FmuInstance *in, FmuVarType t)
{
    static const char *const names2[] = {"Real", "Integer", "Boolean", "String", "Enumeration"};
    static const char *const names3[] = {"Float64", "Int32", "Boolean", "String", "Enumeration"};
    return (in->version == FMU_FMI2 ? names2 : names3)[t];
}

/* Checks the value references and their types, counts the elements. */
static FmuStatus check_refs(FmuInstance *in, const char *fn, const unsigned int vr[], size_t nvr, FmuBuffer type,
                            size_t nValues, const void *values, int *needOutputs)
{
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
            fmu_log(in, FMU_ERROR, "%s: variable '%s' (value reference %u) is of type %s", fn, v->name, vr[i],
                    type_name(in, v->type));
            return FMU_ERROR;
        }
        if (v->causality == FMU_CAUSALITY_OUTPUT) *needOutputs = 1;
        count += end_element(in, v, e) - first_element(in, e);
    }
    if (count != nValues) {
        fmu_log(in, FMU_ERROR, "%s: nValues = %zu, but the value references have %zu elements", fn, nValues, count);
        return FMU_ERROR;
    }
    return FMU_OK;
}

/* The outputs a get reads.  In initialization mode: the equilibrium at the
 * initial values, built on first demand and rebuilt after a set. */
static FmuStatus ensure_outputs(FmuInstance *in, const char *fn)
{
    return fmu_model_update(in->model, fn, in->state == ST_INIT);
}

FmuStatus fmu_get(FmuInstance *in, const char *fn, const unsigned int vr[], size_t nvr, FmuBuffer type, void *values,
                  size_t nValues)
{
    size_t i, e, k = 0;
    int needOutputs = 0;
    char err[256];
    if (fmu_illegal_call(in, FMU_CALL_GET, fn)) return FMU_ERROR;
    in->warned = 0; /* building the model in initialization mode may warn */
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
    return fmu_call_status(in);
}

/* Element k of a set call's buffer as an FmuValue; nonzero (logged) if an
 * integer is out of the range of int or a string is NULL. */
static int buffer_value(FmuInstance *in, const char *fn, const FmuVariable *v, FmuBuffer type, const void *values,
                        size_t k, FmuValue *x)
{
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
        fmu_log(in, FMU_ERROR, "%s: value %lld for '%s' is outside the accepted range %s", fn, n, v->name, range);
        return 1;
    }
    x->integer = n;
    return 0;
}

int fmu_range_check(const FmuVariable *v, size_t e, double x, char *msg, size_t len)
{
    char index[32] = "";
    AclNumberText value;
    if (!v->ranged || (x >= v->min && x <= v->max)) return 0; /* NaN fails the comparisons */
    if (v->cols > 0)
        snprintf(index, sizeof index, "[%zu,%zu]", e / (size_t)v->cols + 1, e % (size_t)v->cols + 1);
    else if (v->n > 1)
        snprintf(index, sizeof index, "[%zu]", e + 1);
    snprintf(msg, len, "value %s for '%s%s' is outside its accepted range [%g, %g]",
             acl_number_text(x, x < v->min ? v->min : v->max, &value), v->name, index, v->min, v->max);
    return 1;
}

/* One pass over a set call: with write == 0 only checks, so that a refused
 * call changes nothing. */
static FmuStatus set_pass(FmuInstance *in, const char *fn, const unsigned int vr[], size_t nvr, FmuBuffer type,
                          const void *values, int write)
{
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
                    fmu_state_name(in->state));
            return FMU_ERROR;
        }
        for (e = first_element(in, first); e < end_element(in, v, first); e++, k++) {
            FmuValue x = {0.0, 0, NULL};
            FmuStatus st;
            char msg[256];
            if (buffer_value(in, fn, v, type, values, k, &x)) return FMU_ERROR;
            if (type == FMU_BUF_REAL && fmu_range_check(v, e, x.real, msg, sizeof msg)) {
                fmu_log(in, FMU_ERROR, "%s: %s; nothing was set", fn, msg);
                return FMU_ERROR;
            }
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

FmuStatus fmu_set(FmuInstance *in, const char *fn, const unsigned int vr[], size_t nvr, FmuBuffer type,
                  const void *values, size_t nValues)
{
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
/* Directional derivatives                                                   */

/* The elements of value references (FMI 2: one each; FMI 3: whole
 * variables), malloc'ed into *out (NULL when there are none), their count in
 * *n.  Nonzero after logging an unknown reference or no memory. */
static int expand(FmuInstance *in, const char *fn, const unsigned int refs[], size_t nrefs, FmuElement **out, size_t *n)
{
    size_t i, first;
    *out = NULL;
    *n = 0;
    for (i = 0; i < nrefs; i++) {
        const FmuVariable *v = find_variable(refs[i], &first);
        if (!v || (in->version == FMU_FMI3 && first != 0)) {
            fmu_log(in, FMU_ERROR, "%s: unknown value reference %u", fn, refs[i]);
            return 1;
        }
        *n += end_element(in, v, first) - first_element(in, first);
    }
    if (*n && !(*out = malloc(*n * sizeof **out))) {
        fmu_log(in, FMU_ERROR, "%s: out of memory", fn);
        return 1;
    }
    for (i = 0, *n = 0; i < nrefs; i++) {
        const FmuVariable *v = find_variable(refs[i], &first);
        size_t e;
        for (e = first_element(in, first); e < end_element(in, v, first); e++) (*out)[(*n)++] = (FmuElement){v, e};
    }
    return 0;
}

FmuStatus fmu_directional_derivative(FmuInstance *in, const char *fn, const unsigned int unknowns[], size_t nUnknowns,
                                     const unsigned int knowns[], size_t nKnowns, const double seed[], size_t nSeed,
                                     double sensitivity[], size_t nSensitivity)
{
    FmuElement *ek = NULL, *eu = NULL;
    size_t nk, nu;
    FmuStatus status = FMU_ERROR;
    if (fmu_illegal_call(in, FMU_CALL_GET, fn)) return FMU_ERROR;
    in->warned = 0; /* building the model in initialization mode may warn */
    if (!FMU_MODEL_INFO.providesDerivatives) return fmu_unsupported(in, fn);
    if ((nUnknowns && (!unknowns || !sensitivity)) || (nKnowns && (!knowns || !seed))) {
        fmu_log(in, FMU_ERROR, "%s: NULL argument", fn);
        return FMU_ERROR;
    }
    if (expand(in, fn, knowns, nKnowns, &ek, &nk) || expand(in, fn, unknowns, nUnknowns, &eu, &nu)) goto done;
    if (nk != nSeed || nu != nSensitivity) {
        fmu_log(in, FMU_ERROR,
                "%s: %zu seed and %zu sensitivity values given, the value references have "
                "%zu and %zu elements",
                fn, nSeed, nSensitivity, nk, nu);
        goto done;
    }
    for (size_t i = 0; i < nk; i++)
        if (!isfinite(seed[i])) {
            fmu_log(in, FMU_ERROR, "%s: seed[%zu] (of '%s') is %g, not a finite number", fn, i + 1, ek[i].v->name,
                    seed[i]);
            goto done;
        }
    status = fmu_model_directional_derivative(in->model, fn, in->state == ST_INIT, eu, nu, ek, nk, seed, sensitivity);
    if (status == FMU_OK) status = fmu_call_status(in);
done:
    free(ek);
    free(eu);
    return status;
}
