/* The model state: save and restore (acl_model.h; the byte codec is state.h)
 *
 * Model state, format version ACL_MODEL_STATE_VERSION.  Little-endian, written field by field
 * (never a struct), no padding, no pointers:
 *
 *   u32  tag 0x4D4C4341 (the bytes "ACLM")
 *   u32  format version (ACL_MODEL_STATE_VERSION)
 *   u32  N, fibers (1..ACL_MAX_FIBERS)
 *   u32  M, particles per fiber (2..2560, = particlesPerFiber)
 *   the parameters in effect, in the order of acl_parameters.h (i32 for
 *        the int fields, f64 for the double ones; params.h)
 *   u64  fingerprint of the constants built from the specimen and the
 *        parameters (FNV-1a 64 of N, M, every axial connector's law, d0,
 *        et, the rest angles, bending stiffness and damping per particle, each
 *        fiber's EA before stiffnessScale and axial damping, the tibial
 *        insertions in the tibia frame, eta, particle mass, encoded as here): a
 *        state fits only a model built from the same specimen data with the
 *        same parameters but the tunable stiffnessScale, which it sets
 *   the state, AclState's fields in the order of the lists in
 *        model_internal.h: f64 pose[12]; the scalars (i32 history, the last
 *        step's statistics, the next internal step, the explicit solver's
 *        accepted steps in a row), each within its range there; then
 *        f64 x[3NM], v[3NM], xPrev[3NM], xPrev2[3NM] (fiber by fiber, particle by particle, x y z)
 *
 * Every f64 must be finite.  This is all a step depends on (the rest of the
 * model is scratch overwritten before use, or constants covered by the
 * fingerprint), so a restored model continues bit for bit as the saved one
 * would have.
 *
 * A checksum only tells a state was not damaged by accident, so a state is
 * also checked for content (check_content): the pose's tibia.R a rotation
 * (within ACL_ROTATION_EXACT, as a step uses one given); each fiber's femoral
 * insertion where it is fixed and its tibial one where the pose puts it
 * (within INSERTION_TOLERANCE); no segment of the particles, or of the
 * predictor's earlier equilibria in use, longer than RESTORE_STRETCH times its
 * rest length; the error estimate within its tolerance (<= 1), with the
 * quasistatic solver the residual too (each solve converged).  The outputs
 * are not stored but recomputed from the restored particles, with the
 * quasistatic solver the residual too: the equilibrium residual there (the
 * largest elastic force on a free particle, what its Newton tests; the same
 * bits as the saved one when the step's last pose increment had the largest).
 * A dynamic solver's residual is that of its last backward Euler solve,
 * whose start the state does not hold, so it is restored as saved (the
 * equilibrium residual at its particles is another quantity, the force that
 * inertia and damping balance: 3e-3..9e-2 N where the solve's was below
 * 1e-6 N along the default trajectory).  A state whose outputs would not all
 * be finite is refused. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "model_internal.h"
#include "number_text.h"
#include "params.h"
#include "pose.h"
#include "state.h"
#include "vec3.h"

#define ACL_MODEL_STATE_TAG     UINT32_C(0x4D4C4341)
#define ACL_MODEL_STATE_VERSION 5u

/* The content of a restored state (see above).  A valid solve never comes
 * near RESTORE_STRETCH: a pose is refused beyond 2 times a fiber's rest length
 * between its insertions (model.c), the ligament ruptures at 1.15-1.3, and
 * the largest segment stretch measured along the default specimen's
 * trajectories and the stability envelope is given in docs/fmi-interface.md.
 * Each segment bounded, so is each fiber's chain (its rest length is the sum
 * of its segments'). */
#define RESTORE_STRETCH     3.0
#define INSERTION_TOLERANCE 1e-9 /* m: the insertions are placed, not solved for */

/* The scalar codecs of the state lists. */
#define BYTES_I32 4
#define BYTES_F64 8
static void write_I32(AclStateWriter *w, int v) { acl_sw_i32(w, v); }
static void write_F64(AclStateWriter *w, double v) { acl_sw_f64(w, v); }
static void read_I32(AclStateReader *r, int *v, double *value, const char *what)
{
    int32_t i = 0;
    acl_sr_i32(r, &i, what);
    *v = (int)i;
    *value = (double)i;
}
static void read_F64(AclStateReader *r, double *v, double *value, const char *what)
{
    acl_sr_f64(r, v, what);
    *value = *v;
}

/* FNV-1a 64 of the constants a state must fit (see above). */
static uint64_t fingerprint(const AclModel *m)
{
    const AclLigament *L = &m->lig;
    const size_t N = (size_t)L->N, M = (size_t)L->M;
    AclStateWriter w;
    acl_sw_init(&w, NULL, 0);
    acl_sw_u32(&w, (uint32_t)L->N);
    acl_sw_u32(&w, (uint32_t)L->M);
    for (size_t k = 0; k < N * (M - 1); k++) { /* not the stiffness: it follows the tunable stiffnessScale */
        acl_sw_i32(&w, L->axial[k].law);
        acl_sw_f64(&w, L->axial[k].d0);
        acl_sw_f64(&w, L->axial[k].et);
    }
    acl_sw_f64s(&w, L->restAngle, N * M);
    acl_sw_f64s(&w, L->bendStiffness, N * M);
    acl_sw_f64s(&w, L->bendDamping, N * M);
    acl_sw_f64s(&w, L->fiberEA, N);
    acl_sw_f64s(&w, L->axialDamping, N);
    acl_sw_f64s(&w, L->tibiaLocal, 3 * N);
    acl_sw_f64(&w, L->linkViscosity);
    acl_sw_f64(&w, L->particleMass);
    return w.hash;
}

static void write_state(const AclModel *m, AclStateWriter *w)
{
    const AclState *s = &m->state;
    const size_t n = acl_state_length(m);
    acl_sw_u32(w, ACL_MODEL_STATE_TAG);
    acl_sw_u32(w, ACL_MODEL_STATE_VERSION);
    acl_sw_u32(w, (uint32_t)m->lig.N);
    acl_sw_u32(w, (uint32_t)m->lig.M);
    acl_state_write_params(w, &m->lig.p);
    acl_sw_u64(w, fingerprint(m));
#define WRITE_POSE(field, what)                  acl_sw_f64s(w, s->field, 12);
#define WRITE_SCALAR(codec, field, lo, hi, what) write_##codec(w, s->field);
#define WRITE_ARRAY(field, what)                 acl_sw_f64s(w, s->field, n);
    ACL_STATE_POSE(WRITE_POSE)
    ACL_STATE_SCALARS(WRITE_SCALAR)
    ACL_STATE_ARRAYS(WRITE_ARRAY)
#undef WRITE_POSE
#undef WRITE_SCALAR
#undef WRITE_ARRAY
}

/* Bytes of a model state of N fibers of M particles (the layout above). */
static size_t state_size_for(int N, int M)
{
    const size_t n = 3 * (size_t)N * (size_t)M;
#define POSE_BYTES(field, what)                  +12 * 8
#define SCALAR_BYTES(codec, field, lo, hi, what) +BYTES_##codec
#define ARRAY_BYTES(field, what)                 +n * 8
    return 4 * 4 + ACL_STATE_PARAMS_BYTES +
           8 ACL_STATE_POSE(POSE_BYTES) ACL_STATE_SCALARS(SCALAR_BYTES) ACL_STATE_ARRAYS(ARRAY_BYTES);
#undef POSE_BYTES
#undef SCALAR_BYTES
#undef ARRAY_BYTES
}

size_t acl_model_state_size(const AclModel *m) { return state_size_for(m->lig.N, m->lig.M); }

int acl_model_state_write(const AclModel *m, unsigned char *buf, size_t size, char *err, size_t errLen)
{
    AclStateWriter w;
    size_t need = acl_model_state_size(m);
    if (!buf || size < need) {
        snprintf(err, errLen, "the model state needs %zu bytes, the buffer has %zu", need, buf ? size : 0);
        return 1;
    }
    acl_sw_init(&w, buf, size);
    write_state(m, &w);
    if (acl_sw_overflow(&w) || w.pos != need) { /* the layout and state_size_for disagree */
        snprintf(err, errLen, "internal error: wrote %zu bytes of model state, %zu expected", w.pos, need);
        return 1;
    }
    return 0;
}

void acl_state_copy(const AclModel *m, AclState *dst, const AclState *src)
{
    const size_t n = acl_state_length(m);
#define COPY_POSE(field, what)                  memcpy(dst->field, src->field, sizeof dst->field);
#define COPY_SCALAR(codec, field, lo, hi, what) dst->field = src->field;
#define COPY_ARRAY(field, what)                 memcpy(dst->field, src->field, n * sizeof(double));
    ACL_STATE_POSE(COPY_POSE)
    ACL_STATE_SCALARS(COPY_SCALAR)
    ACL_STATE_ARRAYS(COPY_ARRAY)
#undef COPY_POSE
#undef COPY_SCALAR
#undef COPY_ARRAY
}

/* Reads the state's fields after the header into s (its arrays may be
 * NULL: checked only), with the ranges of the lists (p: the state's
 * parameters). */
static int read_fields(AclStateReader *r, const AclParams *p, size_t n, AclState *s)
{
    double value;
#define READ_POSE(field, what) acl_sr_finite(r, s->field, 12, what);
#define READ_SCALAR(codec, field, lo, hi, what)                                                                        \
    read_##codec(r, &s->field, &value, what);                                                                          \
    if (!r->failed && !(isfinite(value) && value >= (lo) && value <= (hi)))                                            \
        return acl_sr_fail(r, "%s (" #field ") = %.17g is outside [%.17g, %.17g]", what, value, (double)(lo),          \
                           (double)(hi));
#define READ_ARRAY(field, what) acl_sr_finite(r, s->field, n, what);
    ACL_STATE_POSE(READ_POSE)
    ACL_STATE_SCALARS(READ_SCALAR)
    ACL_STATE_ARRAYS(READ_ARRAY)
#undef READ_POSE
#undef READ_SCALAR
#undef READ_ARRAY
    return r->failed;
}

/* The header of a model state, checked as far as it can be without a model. */
typedef struct {
    int N, M;
    AclParams p;
    uint64_t fingerprint;
    size_t dataPos; /* offset of the state's fields */
} StateHeader;

/* Reads and checks the whole state (header, sizes, ranges, finite values)
 * without storing the arrays; h gets the header. */
static int check_state(const unsigned char *buf, size_t size, StateHeader *h, char *err, size_t errLen)
{
    AclStateReader r;
    uint32_t tag = 0, version = 0, N = 0, M = 0;
    AclState scratch = {0};
    char why[256];
    acl_sr_init(&r, buf, size, err, errLen);
    acl_sr_u32(&r, &tag, "the model state tag");
    if (!r.failed && tag != ACL_MODEL_STATE_TAG)
        return acl_sr_fail(&r, "not a model state (tag 0x%08lx, expected 0x%08lx)", (unsigned long)tag,
                           (unsigned long)ACL_MODEL_STATE_TAG);
    acl_sr_u32(&r, &version, "the model state version");
    if (!r.failed && version != ACL_MODEL_STATE_VERSION)
        return acl_sr_fail(&r, "model state format version %lu, this model reads version %u", (unsigned long)version,
                           ACL_MODEL_STATE_VERSION);
    acl_sr_u32(&r, &N, "the number of fibers");
    acl_sr_u32(&r, &M, "the number of particles per fiber");
    if (r.failed) return 1;
    if (N < 1 || N > ACL_MAX_FIBERS)
        return acl_sr_fail(&r, "model state with %lu fibers (1..%d)", (unsigned long)N, ACL_MAX_FIBERS);
    if (M < 2 || M > 2560)
        return acl_sr_fail(&r, "model state with %lu particles per fiber (2..2560)", (unsigned long)M);
    h->N = (int)N;
    h->M = (int)M;
    if (acl_state_read_params(&r, &h->p)) return 1;
    if (acl_params_check(&h->p, why, sizeof why)) return acl_sr_fail(&r, "model state: %s", why);
    if (h->p.particlesPerFiber != h->M)
        return acl_sr_fail(&r, "model state with %d particles per fiber but particlesPerFiber = %d", h->M,
                           h->p.particlesPerFiber);
    acl_sr_u64(&r, &h->fingerprint, "the model fingerprint");
    if (r.failed) return 1;
    size_t expected = state_size_for(h->N, h->M);
    if (size != expected)
        return acl_sr_fail(&r, "model state of %zu bytes, %zu expected for %d fibers of %d particles", size, expected,
                           h->N, h->M);
    h->dataPos = r.pos;
    if (read_fields(&r, &h->p, 3 * (size_t)h->N * (size_t)h->M, &scratch)) return 1;
    double e = acl_pose_orthonormality_error(scratch.pose);
    if (!(e <= ACL_ROTATION_EXACT)) {
        AclNumberText t;
        return acl_sr_fail(&r, "the pose's tibia.R is not a rotation: |R^T R - I|, |det R - 1| up to %s (at most %g)",
                           acl_number_text(e, ACL_ROTATION_EXACT, &t), ACL_ROTATION_EXACT);
    }
    return 0;
}

/* Fibers' particles x (3NM) of a state of m: the femoral insertions where
 * they are fixed, no segment beyond RESTORE_STRETCH times its rest length.
 * Nonzero, with the reason, if not. */
static int check_shape(const AclModel *m, const double *x, const char *what, char *err, size_t errLen)
{
    const int M = m->lig.M;
    for (int f = 0; f < m->lig.N; f++) {
        const double *xf = acl_particle(m, (double *)x, f, 0);
        double off = v3_dist(xf, acl_particle(m, m->lig.matrixFemur, f, 0)); /* u_0: the femoral insertion */
        if (!(off <= INSERTION_TOLERANCE)) {
            snprintf(err, errLen, "%s: fiber %d's femoral insertion is %.3g m from where it is fixed", what, f + 1,
                     off);
            return 1;
        }
        for (int s = 0; s < M - 1; s++) {
            double d = v3_dist(xf + 3 * s, xf + 3 * (s + 1)), d0 = m->lig.axial[f * (M - 1) + s].d0;
            if (!(d <= RESTORE_STRETCH * d0)) {
                snprintf(err, errLen,
                         "%s: segment %d of fiber %d is %.4g m long, %.4g times its rest length %.4g m (at most %g)",
                         what, s + 1, f + 1, d, d / d0, d0, RESTORE_STRETCH);
                return 1;
            }
        }
    }
    return 0;
}

/* The content of state s of m (see the top of this file, check_state has
 * checked its pose's rotation); nonzero, with the reason, if refused. */
static int check_content(const AclModel *m, const AclState *s, char *err, size_t errLen)
{
    const int M = m->lig.M;
    for (int f = 0; f < m->lig.N; f++) {
        double at[3];
        acl_pose_apply(s->pose, m->lig.tibiaLocal + 3 * f, at);
        double off = v3_dist(acl_particle(m, s->x, f, M - 1), at);
        if (!(off <= INSERTION_TOLERANCE)) {
            snprintf(err, errLen, "fiber %d's tibial insertion is %.3g m from where the state's pose puts it", f + 1,
                     off);
            return 1;
        }
    }
    /* every quasistatic solve converged within the tolerance (a dynamic one
     * may have accepted its rounding floor, which the state cannot tell) */
    if (m->lig.p.solver == ACL_SOLVER_QUASISTATIC && !(s->st.residual <= m->lig.p.tolerance)) {
        AclNumberText r;
        snprintf(err, errLen, "the residual of the last step %s N exceeds the tolerance %g N",
                 acl_number_text(s->st.residual, m->lig.p.tolerance, &r), m->lig.p.tolerance);
        return 1;
    }
    if (check_shape(m, s->x, "the particle positions", err, errLen)) return 1;
    if (s->history >= 1 && check_shape(m, s->xPrev, "the previous equilibrium", err, errLen)) return 1;
    if (s->history >= 2 && check_shape(m, s->xPrev2, "the equilibrium before the previous", err, errLen)) return 1;
    return 0;
}

/* The name of the first non-finite output of m, or NULL. */
static const char *non_finite_output(const AclModel *m)
{
    const AclOutputs *o = &m->out;
    const size_t N = (size_t)m->lig.N;
    const struct {
        const char *name;
        const double *x;
        size_t n;
    } arrays[] = {
        {"fiber.shape", o->fiberShape, 3 * N * ACL_SHAPE_POINTS},
        {"fiber.force", o->fiberForce, N},
        {"fiber.length", o->fiberLength, N},
        {"fiber.chord", o->fiberChord, N},
        {"fiber.strain", o->fiberStrain, N},
        {"tibia.F", o->tibiaF, 3},
        {"tibia.M", o->tibiaM, 3},
        {"femur.F", o->femurF, 3},
        {"ligament.force", &o->ligamentForce, 1},
        {"area", o->area, 3},
        {"volume", &o->volume, 1},
        {"energy", &o->energy, 1},
        {"kineticEnergy", &o->kineticEnergy, 1},
        {"residual", &o->residual, 1},
    };
    for (size_t a = 0; a < sizeof arrays / sizeof arrays[0]; a++)
        for (size_t i = 0; i < arrays[a].n; i++)
            if (!isfinite(arrays[a].x[i])) return arrays[a].name;
    return NULL;
}

static void swap_states(AclModel *m)
{
    AclState t = m->state;
    m->state = m->saved;
    m->saved = t;
}

/* The equilibrium residual at m's particles (the stored one is not used). */
static double equilibrium_residual(AclModel *m)
{
    acl_place_matrix(m, m->state.pose);
    acl_objective(m, NULL, m->state.x, 0, m->lig.N, m->work.grad, 0, NULL);
    return acl_residual(m, m->work.grad, 0, m->lig.N);
}

int acl_model_state_peek(const unsigned char *buf, size_t size, int *nFibers, int *nParticles, AclParams *p, char *err,
                         size_t errLen)
{
    StateHeader h;
    if (!buf) {
        snprintf(err, errLen, "no model state (NULL)");
        return 1;
    }
    if (check_state(buf, size, &h, err, errLen)) return 1;
    if (nFibers) *nFibers = h.N;
    if (nParticles) *nParticles = h.M;
    if (p) *p = h.p;
    return 0;
}

int acl_model_state_read(AclModel *m, const unsigned char *buf, size_t size, char *err, size_t errLen)
{
    StateHeader h;
    AclStateReader r;
    char why[256];
    if (!m || !buf) {
        snprintf(err, errLen, "acl_model_state_read: NULL argument");
        return 1;
    }
    if (check_state(buf, size, &h, err, errLen)) return 1; /* m is not touched before this passed */
    if (h.N != m->lig.N || h.M != m->lig.M) {
        snprintf(err, errLen, "the state is of a model with %d fibers of %d particles, this one has %d of %d", h.N, h.M,
                 m->lig.N, m->lig.M);
        return 1;
    }
    /* not the tunable stiffnessScale: the state's is adopted */
    if (acl_params_differ(&h.p, &m->lig.p, 1, why, sizeof why)) {
        snprintf(err, errLen, "the state is of a model with other parameters: %s", why);
        return 1;
    }
    uint64_t mine = fingerprint(m);
    if (h.fingerprint != mine) {
        snprintf(err, errLen,
                 "the state is of a model built from other specimen data (fingerprint %016llx, this model %016llx)",
                 (unsigned long long)h.fingerprint, (unsigned long long)mine);
        return 1;
    }
    /* read into m->saved (acl_model_step's backup, free between steps), so
     * that m is unchanged if the content is refused */
    acl_sr_init(&r, buf, size, err, errLen);
    acl_sr_bytes(&r, NULL, h.dataPos, "the header");
    if (read_fields(&r, &h.p, acl_state_length(m), &m->saved)) return 1; /* cannot fail: check_state read the same */
    if (check_content(m, &m->saved, why, sizeof why)) {
        snprintf(err, errLen, "the state's content is refused: %s", why);
        return ACL_STATE_CONTENT_REFUSED;
    }
    double scale = m->lig.p.stiffnessScale;
    swap_states(m); /* m->state is the restored one, m->saved the one before */
    if (scale != h.p.stiffnessScale) {
        m->lig.p.stiffnessScale = h.p.stiffnessScale;
        acl_apply_stiffness_scale(m);
    }
    if (m->lig.p.solver == ACL_SOLVER_QUASISTATIC) m->state.st.residual = equilibrium_residual(m);
    acl_compute_outputs(m);
    const char *bad = non_finite_output(m);
    if (bad) {
        snprintf(err, errLen, "the state's content is refused: its output %s would not be finite", bad);
        swap_states(m);
        if (scale != m->lig.p.stiffnessScale) {
            m->lig.p.stiffnessScale = scale;
            acl_apply_stiffness_scale(m);
        }
        acl_compute_outputs(m); /* a function of the state: the outputs as they were */
        return ACL_STATE_CONTENT_REFUSED;
    }
    m->jacobianValid = 0;
    return 0;
}

AclModel *acl_model_create_from_state(const AclSpecimen *s, const unsigned char *buf, size_t size, const AclLogger *log,
                                      char *err, size_t errLen)
{
    StateHeader h;
    if (!s || !buf) {
        snprintf(err, errLen, "acl_model_create_from_state: NULL argument");
        return NULL;
    }
    if (check_state(buf, size, &h, err, errLen)) return NULL;
    if (s->nFibers != h.N) {
        snprintf(err, errLen, "the state is of a model with %d fibers, the specimen '%s' has %d", h.N, s->name,
                 s->nFibers);
        return NULL;
    }
    AclModel *m = acl_model_construct(s, &h.p, log, err, errLen);
    if (!m) return NULL;
    if (acl_model_state_read(m, buf, size, err, errLen)) {
        acl_model_free(m);
        return NULL;
    }
    return m;
}
