/* The knee model (fmu_src/knee) behind the FMI layer: fmu_model.h for the
 * ACLKnee FMU.  Holds the parameters, the inputs and the model built from
 * them. */
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_model.h"
#include "knee_model.h"
#include "knee_variables.h"

const FmuModelInfo FMU_MODEL_INFO = {KNEE_INSTANTIATION_TOKEN, KNEE_VARIABLES, KNEE_N_VARIABLES, "ACLKNEE1", 0};

struct FmuModel {
    FmuInstance *in; /* for logging */
    KneeParams params;
    KneeInputs inputs;
    KneeModel *model;
    int dirty; /* parameters or inputs set since the model was built */
};

/* The field of element el in the parameters, inputs or outputs. */
static void *field(const FmuModel *m, FmuElement el)
{
    const FmuVariable *v = el.v;
    char *base;
    size_t size = v->type == FMU_TYPE_REAL ? sizeof(double) : sizeof(int);
    switch (v->location) {
    case KNEE_AT_PARAMS: base = (char *)&m->params; break;
    case KNEE_AT_INPUTS: base = (char *)&m->inputs; break;
    case KNEE_AT_OUTPUTS:
        if (!m->model) return NULL;
        base = (char *)knee_model_outputs(m->model);
        break;
    default: return NULL;
    }
    return base + v->offset + el.e * size;
}

static void set_defaults(FmuModel *m)
{
    size_t i;
    knee_model_free(m->model);
    m->model = NULL;
    memset(&m->params, 0, sizeof m->params);
    memset(&m->inputs, 0, sizeof m->inputs);
    for (i = 0; i < KNEE_N_VARIABLES; i++) {
        const FmuVariable *v = &KNEE_VARIABLES[i];
        size_t e;
        if (v->location != KNEE_AT_PARAMS && v->location != KNEE_AT_INPUTS) continue;
        for (e = 0; e < (size_t)v->n; e++) {
            void *p = field(m, (FmuElement){v, e});
            double x = KNEE_START[v->vr + e];
            if (v->type == FMU_TYPE_REAL)
                *(double *)p = x;
            else
                *(int *)p = (int)x;
        }
    }
    m->dirty = 1;
}

FmuModel *fmu_model_new(FmuInstance *in)
{
    FmuModel *m = (FmuModel *)calloc(1, sizeof *m);
    if (!m) return NULL;
    m->in = in;
    set_defaults(m);
    return m;
}

void fmu_model_free(FmuModel *m)
{
    if (!m) return;
    knee_model_free(m->model);
    free(m);
}

int fmu_model_reset(FmuModel *m)
{
    set_defaults(m);
    return 0;
}

/* A new model from the parameters and inputs, at rest in the reference pose. */
static KneeModel *create(FmuModel *m, const char *fn)
{
    char err[512];
    KneeModel *model;
    if (knee_params_check(&m->params, err, sizeof err)) {
        fmu_log(m->in, FMU_ERROR, "%s: invalid parameter: %s", fn, err);
        return NULL;
    }
    model = knee_model_create(&m->params, &m->inputs, err, sizeof err);
    if (!model) fmu_log(m->in, FMU_ERROR, "%s: building the knee model failed: %s", fn, err);
    return model;
}

FmuStatus fmu_model_update(FmuModel *m, const char *fn, int build)
{
    if (build && (!m->model || m->dirty)) {
        KneeModel *model = create(m, fn);
        if (!model) return FMU_ERROR;
        knee_model_free(m->model);
        m->model = model;
        m->dirty = 0;
        fmu_log(m->in, FMU_OK, "%s: knee model built at flexion %g rad", fn, m->inputs.flexion);
        return FMU_OK;
    }
    if (!m->model) {
        fmu_log(m->in, FMU_ERROR, "%s: no model outputs", fn);
        return FMU_ERROR;
    }
    return FMU_OK;
}

void fmu_model_invalidate(FmuModel *m) { m->dirty = 1; }

int fmu_model_step(FmuModel *m, double t, double h, char *err, size_t errLen)
{
    (void)t;
    if (!m->model) { /* cannot happen after the end of initialization */
        snprintf(err, errLen, "no model");
        return 1;
    }
    return knee_model_step(m->model, &m->inputs, h, err, errLen);
}

int fmu_model_get(const FmuModel *m, FmuElement el, FmuValue *out, char *err, size_t errLen)
{
    const void *p = field(m, el);
    if (!p) {
        snprintf(err, errLen, "no value (no model)");
        return 1;
    }
    if (el.v->type == FMU_TYPE_REAL)
        out->real = *(const double *)p;
    else
        out->integer = *(const int *)p;
    return 0;
}

FmuStatus fmu_model_set(FmuModel *m, FmuElement el, const FmuValue *value)
{
    void *p = field(m, el);
    if (el.v->type == FMU_TYPE_REAL)
        *(double *)p = value->real;
    else
        *(int *)p = (int)value->integer;
    return FMU_OK;
}

/* The range knee_params_check states for v: the defaults with v made
 * invalid (NaN, INT_MIN) fail on v alone. */
void fmu_model_range(const FmuVariable *v, char *buf, size_t len)
{
    static const char KEY[] = "accepted range ";
    KneeParams p;
    char err[512], name[128];
    const char *r;
    if (len) buf[0] = '\0';
    if (v->location != KNEE_AT_PARAMS) return;
    knee_params_default(&p);
    if (v->type == FMU_TYPE_REAL)
        *(double *)((char *)&p + v->offset) = NAN;
    else
        *(int *)((char *)&p + v->offset) = INT_MIN;
    snprintf(name, sizeof name, "parameter %s", v->name);
    if (knee_params_check(&p, err, sizeof err) == 0 || strncmp(err, name, strlen(name)) != 0) return;
    r = strstr(err, KEY);
    if (r) snprintf(buf, len, "%s", r + strlen(KEY));
}

/* ------------------------------------------------------------------------ */
/* The model's section of a serialized FMU state
 *
 *   u32      1 if a model state follows, else 0
 *   values   every parameter, then every input, as set: the elements of the
 *            variables of knee_variables.h in table order, f64 (Real) or i32
 *            (Integer)
 *   f64 x KNEE_STATE_DOUBLES  the model state (knee_model_get_state), only
 *            with a model
 *
 * A model state is saved when the model is up to date (always in step mode;
 * in initialization mode once outputs were read and nothing was set since).
 * Restoring builds a model from the saved parameters and inputs and sets its
 * state. */

/* Writes (w) or reads (r, into m, which may be a scratch copy) the values:
 * every parameter, then every input, in table order. */
static void code_values(FmuModel *m, AclStateWriter *w, AclStateReader *r)
{
    size_t i, e;
    for (int loc = KNEE_AT_PARAMS; loc <= KNEE_AT_INPUTS; loc++)
        for (i = 0; i < KNEE_N_VARIABLES; i++) {
            const FmuVariable *v = &KNEE_VARIABLES[i];
            if (v->location != loc) continue;
            for (e = 0; e < (size_t)v->n; e++) {
                void *p = field(m, (FmuElement){v, e});
                int32_t x = 0;
                if (w && v->type == FMU_TYPE_REAL)
                    acl_sw_f64(w, *(const double *)p);
                else if (w)
                    acl_sw_i32(w, (int32_t) * (const int *)p);
                else if (v->type == FMU_TYPE_REAL)
                    acl_sr_f64(r, (double *)p, v->name);
                else if (acl_sr_i32(r, &x, v->name) == 0)
                    *(int *)p = (int)x;
            }
        }
}

int fmu_model_state_write(FmuModel *m, AclStateWriter *w, char *err, size_t errLen)
{
    int saves = m->model && !m->dirty;
    (void)err;
    (void)errLen;
    acl_sw_u32(w, saves ? 1u : 0u);
    code_values(m, w, NULL);
    if (saves) {
        double s[KNEE_STATE_DOUBLES];
        knee_model_get_state(m->model, s);
        acl_sw_f64s(w, s, KNEE_STATE_DOUBLES);
    }
    return 0;
}

/* Nonzero, with the reason in err, if an input of m is outside its accepted
 * range: a set refuses such a value, so a state must not bring it in. */
static int inputs_out_of_range(const FmuModel *m, char *err, size_t errLen)
{
    size_t i, e;
    for (i = 0; i < KNEE_N_VARIABLES; i++) {
        const FmuVariable *v = &KNEE_VARIABLES[i];
        if (v->location != KNEE_AT_INPUTS) continue;
        for (e = 0; e < (size_t)v->n; e++)
            if (fmu_range_check(v, e, *(const double *)field(m, (FmuElement){v, e}), err, errLen)) return 1;
    }
    return 0;
}

/* Decodes a section into the scratch model d (no model built) and s. */
static int decode_section(const unsigned char *bytes, size_t size, FmuModel *d, double s[KNEE_STATE_DOUBLES],
                          int *hasModel, char *err, size_t errLen)
{
    AclStateReader r;
    uint32_t flag = 0;
    memset(d, 0, sizeof *d);
    acl_sr_init(&r, bytes, size, err, errLen);
    acl_sr_u32(&r, &flag, "the model flag");
    if (!r.failed && flag > 1) return acl_sr_fail(&r, "model flag %lu (0 or 1)", (unsigned long)flag);
    code_values(d, NULL, &r);
    if (r.failed) return 1;
    if (inputs_out_of_range(d, err, errLen)) return 1;
    if (flag) acl_sr_finite(&r, s, KNEE_STATE_DOUBLES, "the knee state");
    if (r.failed) return 1;
    if (r.pos != r.size) return acl_sr_fail(&r, "%zu unread bytes before the checksum", r.size - r.pos);
    *hasModel = (int)flag;
    return 0;
}

int fmu_model_state_check(const unsigned char *bytes, size_t size, int *hasModel, char *err, size_t errLen)
{
    FmuModel d;
    double s[KNEE_STATE_DOUBLES];
    if (decode_section(bytes, size, &d, s, hasModel, err, errLen)) return 1;
    if (*hasModel && knee_params_check(&d.params, err, errLen)) return 1;
    return 0;
}

FmuStatus fmu_model_state_apply(FmuModel *m, const char *fn, const unsigned char *bytes, size_t size)
{
    char err[512];
    FmuModel d;
    double s[KNEE_STATE_DOUBLES];
    int hasModel = 0;
    KneeModel *model = NULL;
    if (decode_section(bytes, size, &d, s, &hasModel, err, sizeof err)) {
        fmu_log(m->in, FMU_ERROR, "%s: state refused: %s", fn, err);
        return FMU_ERROR;
    }
    d.in = m->in;
    if (hasModel) {
        model = create(&d, fn);
        if (!model) return FMU_ERROR;
        if (knee_model_set_state(model, s, err, sizeof err)) {
            fmu_log(m->in, FMU_ERROR, "%s: state refused: %s", fn, err);
            knee_model_free(model);
            return FMU_ERROR;
        }
    }
    knee_model_free(m->model);
    m->params = d.params;
    m->inputs = d.inputs;
    m->model = model;
    m->dirty = !hasModel;
    return FMU_OK;
}

FmuStatus fmu_model_directional_derivative(FmuModel *m, const char *fn, int build, const FmuElement unknowns[],
                                           size_t nUnknowns, const FmuElement knowns[], size_t nKnowns,
                                           const double seed[], double sensitivity[])
{
    (void)build;
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)sensitivity;
    return fmu_unsupported(m->in, fn); /* FMU_MODEL_INFO.providesDerivatives is 0 */
}
