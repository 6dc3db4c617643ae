/* The ligament model (fmu_src/core) behind the FMI layer: fmu_model.h for
 * the ACLFiber FMU.  Holds the parameters, the pose inputs, the specimen in
 * use and the model built from them. */
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_model.h"
#include "acl_model.h"
#include "acl_specimen.h"
#include "acl_variables.h"
#include "params.h"

const FmuModelInfo FMU_MODEL_INFO = {ACL_INSTANTIATION_TOKEN, ACL_VARIABLES, ACL_N_VARIABLES, "ACLFIBER", 1};

struct FmuModel {
    FmuInstance *in; /* for logging and resources */

    /* Values settable through FMI. */
    AclParams params;
    unsigned char setByImporter[ACL_N_PARAMS]; /* the parameters the importer set (params.h order) */
    double pose[12];                           /* r[3], R[9] row-major (acl_model.h) */
    char *specimenParam;                       /* never NULL; "" = the embedded specimen */

    /* The specimen in use and the model built from it. */
    AclSpecimen spec;
    char *specPath; /* file spec was loaded from; NULL: nothing loaded */
    AclModel *model;
    int dirty; /* parameters or inputs set since the model was built */
    AclLogger coreLogger;
};

/* The core's messages (acl_model.h AclLogger); debug ones only under logAll. */
static void core_log(void *ctx, AclLogLevel level, const char *text)
{
    FmuInstance *in = (FmuInstance *)ctx;
    switch (level) {
    case ACL_LOG_ERROR: fmu_log(in, FMU_ERROR, "model: %s", text); break;
    case ACL_LOG_WARNING: fmu_log(in, FMU_WARNING, "model: %s", text); break;
    case ACL_LOG_INFO: fmu_log(in, FMU_OK, "model: %s", text); break;
    default: fmu_log_debug(in, text); break;
    }
}

static void free_model(FmuModel *m)
{
    acl_model_free(m->model);
    m->model = NULL;
}

static void free_specimen(FmuModel *m)
{
    free_model(m); /* the model may refer to the specimen */
    if (m->specPath) acl_specimen_free(&m->spec);
    free(m->specPath);
    m->specPath = NULL;
}

static int set_defaults(FmuModel *m)
{
    size_t i;
    int e;
    char *s = fmu_strdup(ACL_DEFAULT_specimen);
    if (!s) return -1;
    free_specimen(m);
    free(m->specimenParam);
    m->specimenParam = s;
    acl_params_default(&m->params); /* fields the table does not list */
    memset(m->setByImporter, 0, sizeof m->setByImporter);
    for (i = 0; i < ACL_N_VARIABLES; i++) {
        const FmuVariable *v = &ACL_VARIABLES[i];
        for (e = 0; e < v->n; e++) {
            double x = ACL_START[v->vr + (unsigned)e];
            if (v->location == ACL_AT_INPUTS) {
                m->pose[v->offset + (size_t)e] = x;
            } else if (v->location == ACL_AT_PARAMS) {
                char *p = (char *)&m->params + v->offset;
                if (v->type == FMU_TYPE_REAL)
                    *(double *)p = x;
                else
                    *(int *)p = (int)x;
            }
        }
    }
    m->dirty = 1;
    return 0;
}

FmuModel *fmu_model_new(FmuInstance *in)
{
    FmuModel *m = (FmuModel *)calloc(1, sizeof *m);
    if (!m) return NULL;
    m->in = in;
    m->coreLogger.message = core_log;
    m->coreLogger.ctx = in;
    if (set_defaults(m) != 0) {
        free(m);
        return NULL;
    }
    return m;
}

void fmu_model_free(FmuModel *m)
{
    if (!m) return;
    free_specimen(m);
    free(m->specimenParam);
    free(m);
}

int fmu_model_reset(FmuModel *m) { return set_defaults(m); }

/* ------------------------------------------------------------------------ */
/* The specimen and the model                                                */

/* The specimen file to use: the parameter (a folder holding specimen.txt, or
 * a file) or the embedded resources/specimen.txt. */
static char *specimen_path(FmuModel *m, const char *param, char *err, size_t errLen)
{
    char *path;
    if (param[0] == '\0') {
        const char *resources = fmu_resource_dir(m->in);
        if (!resources) {
            snprintf(err, errLen,
                     "no resource location was given, so the embedded "
                     "resources/specimen.txt cannot be found; set the parameter "
                     "'specimen'");
            return NULL;
        }
        path = fmu_join_path(resources, "specimen.txt");
    } else {
        path = fmu_join_path(param, "specimen.txt");
        if (path && acl_file_kind(path) == ACL_FILE_MISSING) { /* not a folder with one: a file */
            free(path);
            path = fmu_strdup(param);
        }
    }
    if (!path) snprintf(err, errLen, "out of memory");
    return path;
}

/* Loads the specimen file at path into *out and checks its fiber count;
 * logs why not and returns nonzero (with *out empty) on failure. */
static int load_specimen(FmuModel *m, const char *fn, const char *path, AclSpecimen *out)
{
    char err[1024];
    if (acl_specimen_load(path, out, err, sizeof err) != 0) {
        fmu_log(m->in, FMU_ERROR, "%s: cannot load the specimen '%s': %s", fn, path, err);
        return 1;
    }
    if (out->nFibers != ACL_N_FIBERS) {
        fmu_log(m->in, FMU_ERROR,
                "%s: the specimen '%s' has %d fibers, but this FMU was built for %d fibers "
                "(specimen '%s'); rebuild the FMU with this specimen",
                fn, path, out->nFibers, ACL_N_FIBERS, ACL_SPECIMEN_NAME);
        acl_specimen_free(out);
        return 1;
    }
    return 0;
}

/* The specimen's `parameter` lines are its own starts (data/README.md): each
 * sets its parameter unless the importer has set it.  The parameters the
 * importer has not set start from the FMU's starts (those of the embedded
 * specimen), so that switching the specimen does not keep the lines of the
 * one before. */
static int apply_specimen_parameters(FmuModel *m, const char *fn)
{
    char err[256];
    for (size_t i = 0; i < ACL_N_VARIABLES; i++) {
        const FmuVariable *v = &ACL_VARIABLES[i];
        if (v->location != ACL_AT_PARAMS || m->setByImporter[acl_param_index(v->name)]) continue;
        acl_param_set(&m->params, acl_param_index(v->name), ACL_START[v->vr], err, sizeof err);
    }
    for (int i = 0; i < m->spec.nParameters; i++) {
        const AclSpecimenParameter *sp = &m->spec.parameters[i];
        int k = acl_param_index(sp->name);
        if (k < 0) {
            fmu_log(m->in, FMU_ERROR, "%s: the specimen '%s' sets the unknown parameter '%s'", fn, m->spec.name,
                    sp->name);
            return 1;
        }
        if (m->setByImporter[k]) continue;
        if (acl_param_set(&m->params, k, sp->value, err, sizeof err) != 0) {
            fmu_log(m->in, FMU_ERROR, "%s: the specimen '%s': %s", fn, m->spec.name, err);
            return 1;
        }
    }
    return 0;
}

/* (Re)builds the model from the specimen, parameters and pose. */
static FmuStatus build_model(FmuModel *m, const char *fn)
{
    char err[1024];
    char *path = specimen_path(m, m->specimenParam, err, sizeof err);
    if (!path) {
        fmu_log(m->in, FMU_ERROR, "%s: %s", fn, err);
        return FMU_ERROR;
    }
    if (!m->specPath || strcmp(path, m->specPath) != 0) {
        free_specimen(m);
        if (load_specimen(m, fn, path, &m->spec) != 0) {
            free(path);
            return FMU_ERROR;
        }
        m->specPath = path;
        fmu_log(m->in, FMU_OK, "%s: loaded specimen '%s' from '%s'", fn, m->spec.name, path);
    } else {
        free(path);
    }
    free_model(m);
    if (apply_specimen_parameters(m, fn) != 0) return FMU_ERROR;
    if (acl_params_check(&m->params, err, sizeof err) != 0) {
        fmu_log(m->in, FMU_ERROR, "%s: invalid parameter: %s", fn, err);
        return FMU_ERROR;
    }
    m->model = acl_model_create(&m->spec, &m->params, m->pose, &m->coreLogger, err, sizeof err);
    if (!m->model) {
        fmu_log(m->in, FMU_ERROR, "%s: building the model failed: %s", fn, err);
        return FMU_ERROR;
    }
    m->dirty = 0;
    fmu_log(m->in, FMU_OK, "%s: model built (%d fibers, %d particles per fiber)", fn, acl_model_fiber_count(m->model),
            acl_model_particle_count(m->model));
    return FMU_OK;
}

FmuStatus fmu_model_update(FmuModel *m, const char *fn, int build)
{
    if (build && (!m->model || m->dirty)) return build_model(m, fn);
    if (!m->model || !acl_model_outputs(m->model)) {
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
    /* the tunable stiffnessScale takes effect with the step, like an input */
    double scale = acl_model_params(m->model)->stiffnessScale;
    if (acl_model_set_stiffness_scale(m->model, m->params.stiffnessScale, err, errLen)) return 1;
    if (acl_model_step(m->model, m->pose, h, err, errLen)) {
        char unused[8]; /* the scale the model had was valid */
        acl_model_set_stiffness_scale(m->model, scale, unused, sizeof unused);
        return 1;
    }
    return 0;
}

/* ------------------------------------------------------------------------ */
/* Values                                                                    */

int fmu_model_get(const FmuModel *m, FmuElement el, FmuValue *out, char *err, size_t errLen)
{
    const FmuVariable *v = el.v;
    const char *base;
    switch (v->location) {
    case ACL_AT_STRING: out->string = m->specimenParam; return 0;
    case ACL_AT_INPUTS: out->real = m->pose[v->offset + el.e]; return 0;
    case ACL_AT_PARAMS: base = (const char *)&m->params + v->offset; break;
    case ACL_AT_OUTPUTS: base = (const char *)acl_model_outputs(m->model) + v->offset; break;
    case ACL_AT_OUTPUTS_PTR:
        base = (const char *)*(double *const *)((const char *)acl_model_outputs(m->model) + v->offset);
        if (!base) {
            snprintf(err, errLen, "the model has no values for it");
            return 1;
        }
        break;
    default: snprintf(err, errLen, "internal error: unknown location %d", v->location); return 1;
    }
    if (v->type == FMU_TYPE_REAL)
        out->real = ((const double *)base)[el.e];
    else
        out->integer = ((const int *)base)[el.e];
    return 0;
}

FmuStatus fmu_model_set(FmuModel *m, FmuElement el, const FmuValue *value)
{
    const FmuVariable *v = el.v;
    if (v->location == ACL_AT_STRING) {
        char *copy = fmu_strdup(value->string);
        if (!copy) return FMU_FATAL;
        free(m->specimenParam);
        m->specimenParam = copy;
    } else if (v->location == ACL_AT_INPUTS) {
        m->pose[v->offset + el.e] = value->real;
    } else {
        m->setByImporter[acl_param_index(v->name)] = 1;
        if (v->type == FMU_TYPE_REAL)
            ((double *)((char *)&m->params + v->offset))[el.e] = value->real;
        else
            ((int *)((char *)&m->params + v->offset))[el.e] = (int)value->integer;
    }
    return FMU_OK;
}

/* The accepted range of parameter v (acl_parameters.h). */
void fmu_model_range(const FmuVariable *v, char *buf, size_t len)
{
    if (len) buf[0] = '\0';
    if (v->location == ACL_AT_PARAMS) acl_param_range(acl_param_index(v->name), buf, len);
}

/* ------------------------------------------------------------------------ */
/* The model's section of a serialized FMU state
 *
 *   u32      N, fibers of this FMU
 *   u32      M, particles per fiber of the saved model (0: no model)
 *   u32      1 if a model state follows, else 0
 *   f64 x 12 the inputs tibia.r[3], tibia.R[9] row-major (as set)
 *   params   the parameters as set (state.h: every AclParams field in
 *            order, i32 or f64)
 *   u32 S, then S bytes: the parameter `specimen` (no NUL)
 *   u64 K, then K bytes: the model state (acl_model_state_write; its format
 *            is in model.c), K = 0 without a model
 *
 * A model state is saved when the instance has a model that is up to date
 * (always in step mode; in initialization mode once outputs were read and
 * nothing was set since), and its parameters are then those set.  Restoring
 * a section without a model leaves the instance to build one, as after
 * setting values.  Inputs and parameters are restored as they were set, like
 * a set call would (they are checked when used).  A model state restores into
 * the instance's model if it fits, else the model is rebuilt from the
 * parameters and specimen saved in it (acl_model_create_from_state). */

/* Has the instance a model that describes its current state? */
static int saves_model(const FmuModel *m) { return m->model && !m->dirty; }

int fmu_model_state_write(FmuModel *m, AclStateWriter *w, char *err, size_t errLen)
{
    size_t specLen = strlen(m->specimenParam);
    size_t modelSize = saves_model(m) ? acl_model_state_size(m->model) : 0;
    if (specLen > UINT32_MAX) {
        snprintf(err, errLen, "the parameter 'specimen' is too long (%zu bytes)", specLen);
        return 1;
    }
    acl_sw_u32(w, (uint32_t)ACL_N_FIBERS);
    acl_sw_u32(w, modelSize ? (uint32_t)acl_model_particle_count(m->model) : 0u);
    acl_sw_u32(w, modelSize ? 1u : 0u);
    acl_sw_f64s(w, m->pose, 12);
    acl_state_write_params(w, &m->params);
    acl_sw_u32(w, (uint32_t)specLen);
    acl_sw_bytes(w, m->specimenParam, specLen);
    acl_sw_u64(w, (uint64_t)modelSize);
    if (modelSize) {
        unsigned char *p = acl_sw_reserve(w, modelSize);
        if (p && acl_model_state_write(m->model, p, modelSize, err, errLen)) return 1;
        acl_sw_commit(w, modelSize);
    }
    return 0;
}

/* A section as read back: plain values, and pointers into the bytes. */
typedef struct {
    double pose[12];
    AclParams params;
    const unsigned char *specimen; /* not NUL-terminated */
    size_t specimenLen;
    const unsigned char *model; /* NULL: no model */
    size_t modelSize;
} Section;

/* The parameters as set equal those of the model but for the tunable
 * ones (stiffnessScale), which may have been set since the last step. */
static int same_params(const AclParams *a, const AclParams *b)
{
    char why[256];
    return !acl_params_differ(a, b, 1, why, sizeof why);
}

static int decode_section(const unsigned char *bytes, size_t size, Section *d, char *err, size_t errLen)
{
    AclStateReader r;
    uint32_t nFibers = 0, nParticles = 0, hasModel = 0, specLen = 0;
    uint64_t modelSize = 0;
    char why[512];
    memset(d, 0, sizeof *d);
    acl_sr_init(&r, bytes, size, err, errLen);
    acl_sr_u32(&r, &nFibers, "the number of fibers");
    acl_sr_u32(&r, &nParticles, "the number of particles");
    if (!r.failed && nFibers != (uint32_t)ACL_N_FIBERS)
        return acl_sr_fail(&r, "the state has %lu fibers, this FMU %d", (unsigned long)nFibers, ACL_N_FIBERS);
    acl_sr_u32(&r, &hasModel, "the model flag");
    if (!r.failed && hasModel > 1) return acl_sr_fail(&r, "model flag %lu (0 or 1)", (unsigned long)hasModel);
    for (int i = 0; i < 12; i++) acl_sr_f64(&r, &d->pose[i], "the inputs");
    acl_state_read_params(&r, &d->params);
    acl_sr_u32(&r, &specLen, "the length of the specimen parameter");
    if (acl_sr_bytes(&r, &d->specimen, specLen, "the specimen parameter")) return 1;
    d->specimenLen = specLen;
    if (memchr(d->specimen, '\0', specLen)) return acl_sr_fail(&r, "the specimen parameter contains a NUL byte");
    acl_sr_u64(&r, &modelSize, "the model state size");
    if (r.failed) return 1;
    if ((modelSize != 0) != (hasModel != 0))
        return acl_sr_fail(&r, "model flag %lu but a model state of %llu bytes", (unsigned long)hasModel,
                           (unsigned long long)modelSize);
    if (modelSize > (uint64_t)(r.size - r.pos))
        return acl_sr_fail(&r, "truncated: the model state has %llu bytes, %zu left", (unsigned long long)modelSize,
                           r.size - r.pos);
    if (hasModel) {
        int N = 0, M = 0;
        AclParams mp;
        acl_sr_bytes(&r, &d->model, (size_t)modelSize, "the model state");
        d->modelSize = (size_t)modelSize;
        if (acl_model_state_peek(d->model, d->modelSize, &N, &M, &mp, why, sizeof why))
            return acl_sr_fail(&r, "%s", why);
        if (N != ACL_N_FIBERS || (uint32_t)M != nParticles)
            return acl_sr_fail(&r,
                               "the model state has %d fibers of %d particles, the header says %lu "
                               "of %lu",
                               N, M, (unsigned long)nFibers, (unsigned long)nParticles);
        if (!same_params(&mp, &d->params))
            return acl_sr_fail(&r, "the parameters of the model state differ from the FMU's");
    } else if (nParticles != 0) {
        return acl_sr_fail(&r, "no model state but %lu particles in the header", (unsigned long)nParticles);
    }
    if (r.pos != r.size) return acl_sr_fail(&r, "%zu unread bytes before the checksum", r.size - r.pos);
    return r.failed;
}

int fmu_model_state_check(const unsigned char *bytes, size_t size, int *hasModel, char *err, size_t errLen)
{
    Section d;
    if (decode_section(bytes, size, &d, err, errLen)) return 1;
    *hasModel = d.model != NULL;
    return 0;
}

FmuStatus fmu_model_state_apply(FmuModel *m, const char *fn, const unsigned char *bytes, size_t size)
{
    char err[1024];
    Section d;
    char *spec;
    if (decode_section(bytes, size, &d, err, sizeof err)) { /* checked before: cannot fail */
        fmu_log(m->in, FMU_ERROR, "%s: state refused: %s", fn, err);
        return FMU_ERROR;
    }
    spec = (char *)malloc(d.specimenLen + 1);
    if (!spec) {
        fmu_log(m->in, FMU_ERROR, "%s: out of memory", fn);
        return FMU_ERROR;
    }
    memcpy(spec, d.specimen, d.specimenLen);
    spec[d.specimenLen] = '\0';
    if (d.model) {
        int refused = 0;
        err[0] = '\0';
        if (m->model) refused = acl_model_state_read(m->model, d.model, d.modelSize, err, sizeof err);
        if (refused == ACL_STATE_CONTENT_REFUSED) { /* it fits this model: rebuilding would refuse it again */
            fmu_log(m->in, FMU_ERROR, "%s: state refused: %s", fn, err);
            free(spec);
            return FMU_ERROR;
        }
        if (!m->model || refused) {
            /* The instance's model does not fit (or there is none): build
             * the saved one from the saved specimen and parameters. */
            AclSpecimen loaded;
            AclModel *model;
            char why[1024];
            char *path = specimen_path(m, spec, why, sizeof why);
            if (!path) {
                fmu_log(m->in, FMU_ERROR, "%s: cannot restore the model: %s", fn, why);
                free(spec);
                return FMU_ERROR;
            }
            memset(&loaded, 0, sizeof loaded);
            if (load_specimen(m, fn, path, &loaded) != 0) {
                fmu_log(m->in, FMU_ERROR,
                        "%s: cannot restore the model: the state's specimen '%s' "
                        "cannot be loaded (see above)",
                        fn, spec[0] ? spec : "(embedded)");
                free(path);
                free(spec);
                return FMU_ERROR;
            }
            model = acl_model_create_from_state(&loaded, d.model, d.modelSize, &m->coreLogger, why, sizeof why);
            if (!model) {
                fmu_log(m->in, FMU_ERROR, "%s: cannot restore the model from the specimen '%s': %s", fn, path, why);
                acl_specimen_free(&loaded);
                free(path);
                free(spec);
                return FMU_ERROR;
            }
            free_specimen(m);
            m->spec = loaded;
            m->specPath = path;
            m->model = model;
            fmu_log(m->in, FMU_OK,
                    "%s: model rebuilt from the state's parameters and specimen '%s' "
                    "(%s)",
                    fn, path, err[0] ? err : "the instance had no model");
        }
        m->dirty = 0;
    } else {
        free_model(m);
        m->dirty = 1;
    }
    free(m->specimenParam);
    m->specimenParam = spec;
    m->params = d.params;
    memset(m->setByImporter, 1, sizeof m->setByImporter); /* the restored values count as set */
    memcpy(m->pose, d.pose, sizeof m->pose);
    return FMU_OK;
}

/* ------------------------------------------------------------------------ */
/* Directional derivatives: from the linearized quasistatic equilibrium
 * (acl_model_pose_jacobian), with respect to the pose inputs. */

/* Row of acl_model_pose_jacobian for an output element, or -1 for the
 * outputs whose derivatives are not provided. */
static int jacobian_row(FmuElement el)
{
    const FmuVariable *v = el.v;
    int e = (int)el.e;
    if (v->location == ACL_AT_OUTPUTS && v->offset == offsetof(AclOutputs, tibiaF)) return ACL_JAC_TIBIA_F + e;
    if (v->location == ACL_AT_OUTPUTS && v->offset == offsetof(AclOutputs, tibiaM)) return ACL_JAC_TIBIA_M + e;
    if (v->location == ACL_AT_OUTPUTS && v->offset == offsetof(AclOutputs, ligamentForce))
        return ACL_JAC_LIGAMENT_FORCE;
    if (v->location == ACL_AT_OUTPUTS_PTR && v->offset == offsetof(AclOutputs, fiberForce))
        return ACL_JAC_FIBER_FORCE + e;
    return -1;
}

FmuStatus fmu_model_directional_derivative(FmuModel *m, const char *fn, int build, const FmuElement unknowns[],
                                           size_t nUnknowns, const FmuElement knowns[], size_t nKnowns,
                                           const double seed[], double sensitivity[])
{
    double du[12] = {0}, *J;
    size_t i;
    char err[256];
    /* the seed as a direction in the 12 pose inputs */
    for (i = 0; i < nKnowns; i++) {
        if (knowns[i].v->location != ACL_AT_INPUTS) {
            fmu_log(m->in, FMU_ERROR, "%s: '%s' is not an input; the knowns must be tibia.r and tibia.R", fn,
                    knowns[i].v->name);
            return FMU_ERROR;
        }
        du[knowns[i].v->offset + knowns[i].e] += seed[i];
    }
    for (i = 0; i < nUnknowns; i++)
        if (jacobian_row(unknowns[i]) < 0) {
            fmu_log(m->in, FMU_ERROR,
                    "%s: the derivative of '%s' is not provided (only tibia.F, "
                    "tibia.M, ligament.force and fiber.force)",
                    fn, unknowns[i].v->name);
            return FMU_ERROR;
        }
    const int built = build && (!m->model || m->dirty);
    if (fmu_model_update(m, fn, build) != FMU_OK) return FMU_ERROR;
    if (!(J = malloc((size_t)ACL_JAC_ROWS(ACL_N_FIBERS) * 12 * sizeof(double)))) {
        fmu_log(m->in, FMU_ERROR, "%s: out of memory", fn);
        if (built) free_model(m);
        return FMU_ERROR;
    }
    if (acl_model_pose_jacobian(m->model, J, err, sizeof err)) {
        fmu_log(m->in, FMU_ERROR, "%s: %s", fn, err);
        free(J);
        if (built) free_model(m); /* built for this call only: as it was */
        return FMU_ERROR;
    }
    for (i = 0; i < nUnknowns; i++) {
        const double *row = J + 12 * (size_t)jacobian_row(unknowns[i]);
        double sum = 0.0;
        for (int c = 0; c < 12; c++) sum += row[c] * du[c];
        if (!isfinite(sum)) { /* finite seeds so large that the product overflows */
            fmu_log(m->in, FMU_ERROR,
                    "%s: the derivative of '%s' along the seed is %g, not a finite number (a seed too large?)", fn,
                    unknowns[i].v->name, sum);
            free(J);
            if (built) free_model(m);
            return FMU_ERROR;
        }
        sensitivity[i] = sum;
    }
    free(J);
    return FMU_OK;
}
