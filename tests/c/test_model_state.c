/* The model state and its serialization (model_state.c; acl_model.h:
 * acl_model_state_*), on the default specimen
 * data/specimens/human_lenhart2015 with every solver:
 *   - the codec of state.h writes the documented little-endian bytes;
 *   - a state written after some steps and restored into a fresh model
 *     (acl_model_create_from_state) or into an existing model of the same
 *     specimen and parameters (acl_model_state_read) gives the same outputs
 *     and particles, bit for bit, and all three models then step identically,
 *     bit for bit, with the same state bytes at the end;
 *   - malformed states (truncated, wrong tag or version, a NaN, a parameter
 *     out of range) and states of another model (other parameters, other
 *     specimen data, other M, other N) are refused with a message, and the
 *     model they were offered to is unchanged;
 *   - states of this model whose content it could not have (test_content)
 *     are refused, the model unchanged.
 *
 * Usage: test_model_state [scratch-directory [repository]]  (defaults: ".", "."). */
#include "acl_model.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "acl_specimen.h"
#include "fixtures.h"
#include "params.h"

#define SPECIMEN_FILE "data/specimens/human_lenhart2015/specimen.txt"

/* Byte offsets in a model state (the layout documented in model_state.c). */
#define OFF_VERSION   4
#define OFF_PARTICLES 16
#define OFF_HISTORY   (16 + ACL_STATE_PARAMS_BYTES + 8 + 96)
#define OFF_HNEXT     (OFF_HISTORY + 4 + 4 + 8 + 4 + 4 + 8)
#define OFF_X         (OFF_HNEXT + 8 + 4)

/* Flexion: the tibia rotated by -deg about the femur z axis (as in README.md),
 * with a small anterior drawer. */
static void flexion_pose(double deg, double pose[12])
{
    double a = -deg * PI / 180.0, c = cos(a), s = sin(a);
    const double P[12] = {2e-5 * deg, 0, 0, c, -s, 0, s, c, 0, 0, 0, 1};
    memcpy(pose, P, sizeof P);
}

/* Every output as one vector (the counts as doubles). */
static size_t output_count(int N) { return (size_t)N * (4 + 3 * ACL_SHAPE_POINTS) + 3 * 3 + 1 + 3 + 1 + 1 + 5; }

static void output_vector(const AclModel *m, double *y)
{
    const AclOutputs *o = acl_model_outputs(m);
    size_t N = (size_t)o->nFibers, k = 0;
    memcpy(y + k, o->fiberShape, 3 * N * ACL_SHAPE_POINTS * sizeof(double)), k += 3 * N * ACL_SHAPE_POINTS;
    memcpy(y + k, o->fiberForce, N * sizeof(double)), k += N;
    memcpy(y + k, o->fiberLength, N * sizeof(double)), k += N;
    memcpy(y + k, o->fiberChord, N * sizeof(double)), k += N;
    memcpy(y + k, o->fiberStrain, N * sizeof(double)), k += N;
    for (int i = 0; i < 3; i++) y[k++] = o->tibiaF[i];
    for (int i = 0; i < 3; i++) y[k++] = o->tibiaM[i];
    for (int i = 0; i < 3; i++) y[k++] = o->femurF[i];
    y[k++] = o->ligamentForce;
    for (int i = 0; i < 3; i++) y[k++] = o->area[i];
    y[k++] = o->volume;
    y[k++] = o->energy;
    y[k++] = (double)o->iterations;
    y[k++] = o->residual;
    y[k++] = (double)o->steps;
    y[k++] = (double)o->rejectedSteps;
    y[k++] = o->errorEstimate;
}

/* Outputs and particles of a and b agree bit for bit. */
static int same_model_bits(const AclModel *a, const AclModel *b)
{
    int N = acl_model_fiber_count(a), M = acl_model_particle_count(a);
    if (N != acl_model_fiber_count(b) || M != acl_model_particle_count(b)) return 0;
    size_t n = output_count(N);
    double *ya = malloc(n * sizeof(double)), *yb = malloc(n * sizeof(double));
    int same = ya && yb;
    if (same) {
        output_vector(a, ya);
        output_vector(b, yb);
        same = memcmp(ya, yb, n * sizeof(double)) == 0;
    }
    for (int f = 0; f < N && same; f++)
        same = memcmp(acl_model_particles(a, f), acl_model_particles(b, f), 3 * (size_t)M * sizeof(double)) == 0;
    free(ya);
    free(yb);
    return same;
}

/* ------------------------------------------------------------------ */

static int test_codec(void)
{
    snprintf(g_ctx, sizeof g_ctx, "codec");
    unsigned char buf[64];
    AclStateWriter w;
    acl_sw_init(&w, buf, sizeof buf);
    acl_sw_u32(&w, UINT32_C(0x01020304));
    acl_sw_i32(&w, -2);
    acl_sw_f64(&w, 1.5);
    acl_sw_u64(&w, UINT64_C(0x0102030405060708));
    acl_sw_i32(&w, INT32_MIN);
    static const unsigned char expect[] = {0x04, 0x03, 0x02, 0x01, 0xFE, 0xFF, 0xFF, 0xFF, 0,    0,
                                           0,    0,    0,    0,    0xF8, 0x3F, 0x08, 0x07, 0x06, 0x05,
                                           0x04, 0x03, 0x02, 0x01, 0x00, 0x00, 0x00, 0x80};
    REQUIRE(w.pos == sizeof expect);
    CHECK(memcmp(buf, expect, sizeof expect) == 0, "the encoded bytes differ");
    CHECK(w.hash == acl_fnv1a(ACL_FNV1A_INIT, buf, w.pos), "the writer's hash is not FNV-1a of its bytes");
    CHECK(!acl_sw_overflow(&w), "no overflow");

    AclStateWriter c; /* counting */
    acl_sw_init(&c, NULL, 0);
    acl_sw_u32(&c, 7);
    acl_sw_f64(&c, 2.0);
    CHECK(c.pos == 12 && !acl_sw_overflow(&c), "counting writer: %zu bytes", c.pos);
    AclStateWriter small;
    acl_sw_init(&small, buf, 3);
    acl_sw_u32(&small, 7);
    CHECK(acl_sw_overflow(&small), "a 3-byte buffer overflows with a u32");

    /* FNV-1a 64 test vectors */
    CHECK(acl_fnv1a(ACL_FNV1A_INIT, (const unsigned char *)"", 0) == UINT64_C(0xcbf29ce484222325), "fnv1a('')");
    CHECK(acl_fnv1a(ACL_FNV1A_INIT, (const unsigned char *)"a", 1) == UINT64_C(0xaf63dc4c8601ec8c), "fnv1a('a')");

    char err[256];
    AclStateReader r;
    uint32_t u = 0;
    int32_t i = 0, j = 0;
    double d = 0.0;
    uint64_t q = 0;
    acl_sr_init(&r, buf, sizeof expect, err, sizeof err);
    acl_sr_u32(&r, &u, "u");
    acl_sr_i32(&r, &i, "i");
    acl_sr_f64(&r, &d, "d");
    acl_sr_u64(&r, &q, "q");
    acl_sr_i32(&r, &j, "j");
    CHECK(!r.failed && u == UINT32_C(0x01020304) && i == -2 && d == 1.5 && q == UINT64_C(0x0102030405060708) &&
              j == INT32_MIN,
          "decoded %lx %ld %g %llx %ld", (unsigned long)u, (long)i, d, (unsigned long long)q, (long)j);
    CHECK(acl_sr_u32(&r, &u, "one more") == 1 && r.failed && strstr(err, "truncated: one more"), "%s", err);
    CHECK(acl_sr_u32(&r, &u, "sticky") == 1 && !strstr(err, "sticky"), "the first message is kept: %s", err);

    unsigned char nan[8];
    AclStateWriter wn;
    acl_sw_init(&wn, nan, sizeof nan);
    acl_sw_f64(&wn, NAN);
    acl_sr_init(&r, nan, sizeof nan, err, sizeof err);
    CHECK(acl_sr_finite(&r, &d, 1, "the value") == 1 && strstr(err, "not finite"), "NaN refused: %s", err);
    g_ctx[0] = '\0';
    return 0;
}

/* Round trip with one solver: steps of h seconds, save, restore into a fresh
 * and into an existing model, step all three.  For the adaptive solvers the
 * state is saved mid-run: their internal step carries over. */
static int test_round_trip(const AclSpecimen *s, int solver, double h)
{
    char err[512];
    snprintf(g_ctx, sizeof g_ctx, "round trip, solver %d", solver);
    AclParams p;
    acl_params_default(&p);
    p.stiffness = 347079.306; /* the specimen's parameter line */
    p.solver = solver;
    p.maxStep = 2.5e-3;
    p.relTol = 1e-3; /* the adaptive solvers: bits matter here, not accuracy */
    double pose[12];
    flexion_pose(0.0, pose);
    AclModel *m = acl_model_create(s, &p, pose, NULL, err, sizeof err);
    AclModel *existing = acl_model_create(s, &p, pose, NULL, err, sizeof err);
    REQUIRE(m && existing);
    for (int k = 1; k <= 6; k++) { /* to 24 deg: the strands go slack and buckle */
        flexion_pose(4.0 * k, pose);
        REQUIRE(acl_model_step(m, pose, h, err, sizeof err) == 0);
    }
    size_t size = 0;
    unsigned char *buf = state_of(m, &size);
    REQUIRE(buf);
    CHECK(size == acl_model_state_size(m), "size");
    CHECK(acl_model_state_write(m, buf, size - 1, err, sizeof err) != 0 && strstr(err, "bytes"),
          "a buffer one byte short is refused: %s", err);

    int N = 0, M = 0;
    AclParams q;
    CHECK(acl_model_state_peek(buf, size, &N, &M, &q, err, sizeof err) == 0, "peek: %s", err);
    CHECK(N == s->nFibers && M == p.particlesPerFiber && q.solver == solver && q.stiffness == p.stiffness,
          "peek: N %d, M %d, solver %d", N, M, q.solver);

    AclModel *fresh = acl_model_create_from_state(s, buf, size, NULL, err, sizeof err);
    REQUIRE(fresh != NULL);
    CHECK(same_model_bits(m, fresh), "a fresh model restored from the state has other outputs or particles");
    size_t sf = 0;
    unsigned char *bf = state_of(fresh, &sf);
    CHECK(bf && sf == size && memcmp(bf, buf, size) == 0, "the restored model writes another state");
    free(bf);
    CHECK(acl_model_state_read(existing, buf, size, err, sizeof err) == 0, "read into an existing model: %s", err);
    CHECK(same_model_bits(m, existing), "an existing model restored from the state has other outputs or particles");

    for (int k = 7; k <= 12; k++) {
        flexion_pose(4.0 * k - (k % 2 ? 1.0 : 0.0), pose); /* an uneven path, to 48 deg */
        int a = acl_model_step(m, pose, h, err, sizeof err);
        int b = acl_model_step(fresh, pose, h, err, sizeof err);
        int c = acl_model_step(existing, pose, h, err, sizeof err);
        REQUIRE(a == 0 && b == 0 && c == 0);
        CHECK(same_model_bits(m, fresh), "step %d: the fresh restored model differs", k);
        CHECK(same_model_bits(m, existing), "step %d: the existing restored model differs", k);
    }
    size_t s1 = 0, s2 = 0;
    unsigned char *b1 = state_of(m, &s1), *b2 = state_of(fresh, &s2);
    REQUIRE(b1 && b2);
    CHECK(s1 == s2 && memcmp(b1, b2, s1) == 0, "the states after the continuation differ");
    free(b1);
    free(b2);

    /* The state can be restored again after the model moved on. */
    CHECK(acl_model_state_read(m, buf, size, err, sizeof err) == 0, "restoring an earlier state: %s", err);
    CHECK(acl_model_state_read(fresh, buf, size, err, sizeof err) == 0, "restoring an earlier state: %s", err);
    flexion_pose(30.0, pose);
    REQUIRE(acl_model_step(m, pose, h, err, sizeof err) == 0 && acl_model_step(fresh, pose, h, err, sizeof err) == 0);
    CHECK(same_model_bits(m, fresh), "after restoring the earlier state again");

    free(buf);
    acl_model_free(m);
    acl_model_free(fresh);
    acl_model_free(existing);
    g_ctx[0] = '\0';
    return 0;
}

/* A refused read: nonzero, a message containing `want`, the model unchanged. */
static void expect_refused(AclModel *m, const unsigned char *buf, size_t size, const char *want, const char *what)
{
    char err[512] = "";
    size_t before = 0, after = 0;
    unsigned char *b0 = state_of(m, &before);
    int rc = acl_model_state_read(m, buf, size, err, sizeof err);
    unsigned char *b1 = state_of(m, &after);
    CHECK(rc != 0, "%s: accepted", what);
    CHECK(strstr(err, want) != NULL, "%s: message '%s' lacks '%s'", what, err, want);
    CHECK(b0 && b1 && before == after && memcmp(b0, b1, before) == 0, "%s: the model changed", what);
    free(b0);
    free(b1);
}

static int test_refusals(const char *specimenPath, const AclSpecimen *s)
{
    char err[512];
    snprintf(g_ctx, sizeof g_ctx, "refusals");
    AclParams p;
    acl_params_default(&p);
    double pose[12];
    flexion_pose(0.0, pose);
    AclModel *m = acl_model_create(s, &p, pose, NULL, err, sizeof err);
    REQUIRE(m != NULL);
    flexion_pose(5.0, pose);
    REQUIRE(acl_model_step(m, pose, 0.01, err, sizeof err) == 0);
    size_t size = 0;
    unsigned char *buf = state_of(m, &size), *bad = malloc(size);
    REQUIRE(buf && bad);
    AclModel *target = acl_model_create(s, &p, pose, NULL, err, sizeof err); /* same model, other state */
    REQUIRE(target != NULL);

    expect_refused(target, buf, size - 1, "bytes", "one byte short");
    expect_refused(target, buf, 10, "truncated", "10 bytes");
    expect_refused(target, buf, 0, "truncated", "empty");
    memcpy(bad, buf, size);
    bad[0] ^= 1;
    expect_refused(target, bad, size, "not a model state", "wrong tag");
    memcpy(bad, buf, size);
    bad[OFF_VERSION] = 1;
    expect_refused(target, bad, size, "version", "version 1");
    memcpy(bad, buf, size);
    bad[OFF_PARTICLES] = 1;
    expect_refused(target, bad, size, "particlesPerFiber", "particlesPerFiber = 1");
    {
        AclStateWriter w;
        memcpy(bad, buf, size);
        acl_sw_init(&w, bad + OFF_X + 8 * 7, 8);
        acl_sw_f64(&w, NAN);
        expect_refused(target, bad, size, "particle positions", "a NaN particle");
        memcpy(bad, buf, size);
        acl_sw_init(&w, bad + OFF_HISTORY, 4);
        acl_sw_i32(&w, 7);
        expect_refused(target, bad, size, "history", "history = 7");
        memcpy(bad, buf, size);
        acl_sw_init(&w, bad + OFF_HNEXT, 8);
        acl_sw_f64(&w, 2.0 * p.maxStep);
        expect_refused(target, bad, size, "next internal step", "an internal step above maxStep");
    }
    CHECK(acl_model_state_read(target, buf, size, err, sizeof err) == 0, "the intact state is accepted: %s", err);
    CHECK(same_model_bits(m, target), "the intact state restores");

    /* Other parameters, other M, other specimen data, other N. */
    AclParams stiffer = p;
    stiffer.stiffness *= 2.0;
    AclModel *other = acl_model_create(s, &stiffer, pose, NULL, err, sizeof err);
    REQUIRE(other != NULL);
    expect_refused(other, buf, size, "parameter stiffness", "other stiffness");
    acl_model_free(other);
    AclParams coarse = p;
    coarse.particlesPerFiber = 10;
    other = acl_model_create(s, &coarse, pose, NULL, err, sizeof err);
    REQUIRE(other != NULL);
    expect_refused(other, buf, size, "particles", "other M");
    acl_model_free(other);

    AclSpecimen moved;
    REQUIRE(acl_specimen_load(specimenPath, &moved, err, sizeof err) == 0);
    moved.fibers[3].points[3 * 1 + 2] += 1e-7; /* a tenth of a micrometre */
    other = acl_model_create(&moved, &p, pose, NULL, err, sizeof err);
    REQUIRE(other != NULL);
    expect_refused(other, buf, size, "other specimen data", "a moved specimen point");
    acl_model_free(other);
    CHECK(acl_model_create_from_state(&moved, buf, size, NULL, err, sizeof err) == NULL &&
              strstr(err, "other specimen data"),
          "create_from_state with a moved specimen point: %s", err);
    int nAll = moved.nFibers;
    moved.nFibers = nAll - 1;
    CHECK(acl_model_create_from_state(&moved, buf, size, NULL, err, sizeof err) == NULL && strstr(err, "fibers"),
          "create_from_state with one fiber less: %s", err);
    moved.nFibers = nAll;
    acl_specimen_free(&moved);

    CHECK(acl_model_state_peek(buf, size - 8, NULL, NULL, NULL, err, sizeof err) != 0, "peek of a truncated state");
    free(buf);
    free(bad);
    acl_model_free(m);
    acl_model_free(target);
    g_ctx[0] = '\0';
    return 0;
}

/* Writes the f64 v at offset off of a copy of buf into bad. */
static void edit_f64(unsigned char *bad, const unsigned char *buf, size_t size, size_t off, double v)
{
    AclStateWriter w;
    memcpy(bad, buf, size);
    acl_sw_init(&w, bad + off, 8);
    acl_sw_f64(&w, v);
}

/* expect_refused, for a state of this model whose content it could not have. */
static void expect_content_refused(AclModel *m, const unsigned char *bad, size_t size, const char *want,
                                   const char *what)
{
    char err[512] = "";
    expect_refused(m, bad, size, want, what);
    CHECK(acl_model_state_read(m, bad, size, err, sizeof err) == ACL_STATE_CONTENT_REFUSED, "%s: %s", what, err);
}

/* A state's content is checked (model_state.c): particles off their
 * insertions or beyond the stretch bound, a pose that is no rotation, a
 * quasistatic residual above the tolerance, an error estimate above 1, and
 * velocities whose kinetic energy overflows are refused, the model unchanged;
 * a stored residual is not what a quasistatic restore reports. */
static int test_content(const AclSpecimen *s)
{
    char err[512];
    snprintf(g_ctx, sizeof g_ctx, "content");
    AclParams p;
    acl_params_default(&p);
    const int M = p.particlesPerFiber;
    double pose[12];
    flexion_pose(5.0, pose);
    AclModel *m = acl_model_create(s, &p, pose, NULL, err, sizeof err);
    REQUIRE(m != NULL);
    flexion_pose(10.0, pose);
    REQUIRE(acl_model_step(m, pose, 0.01, err, sizeof err) == 0);
    size_t size = 0;
    unsigned char *buf = state_of(m, &size), *bad = malloc(size);
    REQUIRE(buf && bad);
    const size_t tibial = OFF_X + 8 * 3 * (size_t)(M - 1), freeKnot = OFF_X + 8 * 3 * 5;
    const double *x = acl_model_particles(m, 0);

    edit_f64(bad, buf, size, tibial, x[3 * (M - 1)] + 0.5);
    expect_content_refused(m, bad, size, "fiber 1's tibial insertion is 0.5 m", "a tibial knot 0.5 m off");
    edit_f64(bad, buf, size, OFF_X, x[0] + 1e-3);
    expect_content_refused(m, bad, size, "fiber 1's femoral insertion is 0.001 m", "a femoral knot moved 1 mm");
    edit_f64(bad, buf, size, freeKnot, 1e300);
    expect_content_refused(m, bad, size, "segment 5 of fiber 1 is inf m long", "a knot at 1e300");
    edit_f64(bad, buf, size, freeKnot, x[15] + 0.5);
    expect_content_refused(m, bad, size, "times its rest length", "a free knot 0.5 m off");
    edit_f64(bad, buf, size, OFF_HISTORY + 8, 1e300);
    expect_content_refused(m, bad, size, "exceeds the tolerance", "a residual of 1e300");
    memcpy(bad, buf, size);
    for (int i = 0; i < 9; i++) {
        AclStateWriter w;
        acl_sw_init(&w, bad + OFF_HISTORY - 72 + 8 * i, 8);
        acl_sw_f64(&w, 0.0);
    }
    expect_refused(m, bad, size, "tibia.R is not a rotation", "a zero rotation");
    CHECK(acl_model_state_peek(bad, size, NULL, NULL, NULL, err, sizeof err) != 0, "peek of a zero rotation");
    edit_f64(bad, buf, size, OFF_HISTORY + 24, 2.0);
    expect_refused(m, bad, size, "the error estimate", "an error estimate of 2");

    /* the residual reported is the equilibrium residual, whatever was stored */
    double tol = p.tolerance, reported = acl_model_outputs(m)->residual;
    AclModel *target = acl_model_create(s, &p, pose, NULL, err, sizeof err);
    REQUIRE(target != NULL);
    edit_f64(bad, buf, size, OFF_HISTORY + 8, 0.5 * tol);
    CHECK(acl_model_state_read(target, bad, size, err, sizeof err) == 0, "a residual within the tolerance: %s", err);
    CHECK(acl_model_outputs(target)->residual == reported, "the residual reported after a restore is %.17g, not %.17g",
          acl_model_outputs(target)->residual, reported);
    acl_model_free(target);
    free(buf);
    acl_model_free(m);

    /* velocities: finite, but a kinetic energy that overflows */
    p.solver = ACL_SOLVER_BACKWARD_EULER;
    flexion_pose(5.0, pose);
    m = acl_model_create(s, &p, pose, NULL, err, sizeof err);
    REQUIRE(m != NULL);
    flexion_pose(6.0, pose);
    REQUIRE(acl_model_step(m, pose, 0.01, err, sizeof err) == 0);
    buf = state_of(m, &size);
    REQUIRE(buf);
    edit_f64(bad, buf, size, OFF_X + 8 * 3 * (size_t)s->nFibers * (size_t)M + 8 * 3 * 5, 1e200);
    expect_content_refused(m, bad, size, "kineticEnergy would not be finite", "a velocity of 1e200 m/s");
    CHECK(acl_model_state_read(m, buf, size, err, sizeof err) == 0, "the intact state is accepted: %s", err);
    free(buf);
    free(bad);
    acl_model_free(m);
    g_ctx[0] = '\0';
    return 0;
}

int main(int argc, char **argv)
{
    const char *repo = argc > 2 ? argv[2] : ".";
    char path[4096], err[512];
    snprintf(path, sizeof path, "%s/%s", repo, SPECIMEN_FILE);
    AclSpecimen s;
    if (acl_specimen_load(path, &s, err, sizeof err) != 0) {
        fprintf(stderr, "cannot load %s: %s\n", path, err);
        return 1;
    }
    test_codec();
    test_round_trip(&s, ACL_SOLVER_QUASISTATIC, 0.01);
    test_round_trip(&s, ACL_SOLVER_BACKWARD_EULER, 0.01);
    test_round_trip(&s, ACL_SOLVER_IMPLICIT, 0.01);
    test_round_trip(&s, ACL_SOLVER_EXPLICIT, 1e-4); /* internal steps of ~1e-7 s: keep it short */
    test_refusals(path, &s);
    test_content(&s);
    acl_specimen_free(&s);
    return check_finish();
}
