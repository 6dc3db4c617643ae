/* Fixtures shared by the C tests of the ligament core (tests/c/test_*.c),
 * one test program per translation unit, hence static inline throughout:
 *   - small vector and pose helpers, written independently of the core's
 *     vec3.h and pose.c;
 *   - specimens in memory (Spec): straight and curved fibers, models built
 *     and stepped with the failures counted as checks, and (for a file that
 *     includes model_internal.h first) constructed without a solve;
 *   - the curved test ligament (NF fibers of MK particles) and its trajectory;
 *   - the soft ligament of the dynamic solvers (SOFT_NF fibers of SOFT_MK
 *     particles), its motion and runs along it, and the linear oscillator whose
 *     period both adaptive solvers must reproduce. */
#ifndef ACLFIBER_TESTS_FIXTURES_H
#define ACLFIBER_TESTS_FIXTURES_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "acl_model.h"
#include "check.h"

#define PI  3.14159265358979323846
#define EPS 2.220446049250313e-16

/* ------------------------------------------------------------------ */
/* Small vector and pose helpers (independent of the core's pose.c) */

static inline double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static inline double norm3(const double a[3]) { return sqrt(dot3(a, a)); }
static inline void cross3(const double a[3], const double b[3], double c[3])
{
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    c[0] = x, c[1] = y, c[2] = z;
}
static inline double dist3(const double a[3], const double b[3])
{
    double d[3] = {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
    return norm3(d);
}
static inline void unit3(double a[3])
{
    double n = norm3(a);
    a[0] /= n, a[1] /= n, a[2] /= n;
}

static inline void pose_identity(double P[12])
{
    memset(P, 0, 12 * sizeof(double));
    P[3] = P[7] = P[11] = 1.0;
}

/* Rotation by angle about the (normalized) axis, Rodrigues. */
static inline void rotation(const double axis[3], double angle, double R[9])
{
    double n[3] = {axis[0], axis[1], axis[2]};
    unit3(n);
    double c = cos(angle), s = sin(angle), t = 1.0 - c;
    R[0] = c + t * n[0] * n[0], R[1] = t * n[0] * n[1] - s * n[2], R[2] = t * n[0] * n[2] + s * n[1];
    R[3] = t * n[1] * n[0] + s * n[2], R[4] = c + t * n[1] * n[1], R[5] = t * n[1] * n[2] - s * n[0];
    R[6] = t * n[2] * n[0] - s * n[1], R[7] = t * n[2] * n[1] + s * n[0], R[8] = c + t * n[2] * n[2];
}

static inline void mat_vec(const double R[9], const double p[3], double out[3])
{
    double q[3];
    for (int i = 0; i < 3; i++) q[i] = R[3 * i] * p[0] + R[3 * i + 1] * p[1] + R[3 * i + 2] * p[2];
    memcpy(out, q, sizeof q);
}

static inline void pose_apply(const double P[12], const double p[3], double out[3])
{
    mat_vec(P + 3, p, out);
    for (int i = 0; i < 3; i++) out[i] += P[i];
}

/* out = G X (apply X, then G) */
static inline void pose_compose(const double G[12], const double X[12], double out[12])
{
    double o[12];
    pose_apply(G, X, o); /* r = G.r + G.R X.r */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double s = 0.0;
            for (int k = 0; k < 3; k++) s += G[3 + 3 * i + k] * X[3 + 3 * k + j];
            o[3 + 3 * i + j] = s;
        }
    memcpy(out, o, sizeof o);
}

/* Tibia rotated by angle about axis through point c, then translated by t. */
static inline void pose_about(const double axis[3], double angle, const double c[3], const double t[3], double P[12])
{
    rotation(axis, angle, P + 3);
    double Rc[3];
    mat_vec(P + 3, c, Rc);
    for (int i = 0; i < 3; i++) P[i] = c[i] - Rc[i] + t[i];
}

/* ------------------------------------------------------------------ */
/* Specimens in memory */

#define MAXPTS 8
typedef struct {
    AclSpecimen s;
    AclFiberData f[ACL_MAX_FIBERS];
    double pts[ACL_MAX_FIBERS][3 * MAXPTS];
} Spec;

/* nFibers fibers without points, acquisition pose the identity. */
static inline Spec *spec_new(int nFibers)
{
    Spec *sp = calloc(1, sizeof *sp);
    if (!sp) abort();
    snprintf(sp->s.name, sizeof sp->s.name, "test");
    sp->s.nFibers = nFibers;
    sp->s.fibers = sp->f;
    pose_identity(sp->s.acquisitionPose);
    for (int i = 0; i < nFibers; i++) {
        snprintf(sp->f[i].name, sizeof sp->f[i].name, "f%d", i + 1);
        sp->f[i].points = sp->pts[i];
    }
    return sp;
}

static inline void spec_points(Spec *sp, int fiber, const double *pts, int n, double refStrain)
{
    memcpy(sp->pts[fiber], pts, 3 * (size_t)n * sizeof(double));
    sp->f[fiber].nPoints = n;
    sp->f[fiber].refStrain = refStrain;
}

/* Copy with every digitized point moved by G and acquisitionPose -> G A. */
static inline Spec *spec_transformed(const Spec *src, const double G[12])
{
    Spec *sp = spec_new(src->s.nFibers);
    for (int f = 0; f < src->s.nFibers; f++) {
        sp->f[f].nPoints = src->f[f].nPoints;
        sp->f[f].refStrain = src->f[f].refStrain;
        for (int j = 0; j < src->f[f].nPoints; j++) pose_apply(G, src->pts[f] + 3 * j, sp->pts[f] + 3 * j);
    }
    pose_compose(G, src->s.acquisitionPose, sp->s.acquisitionPose);
    return sp;
}

/* A straight fiber from a to a + L u, given by n collinear, unevenly spaced points. */
static inline void straight_points(const double a[3], const double u[3], double L, int n, double *pts)
{
    static const double at[MAXPTS][MAXPTS] = {
        {0}, {0}, {0.0, 1.0}, {0.0, 0.3, 1.0}, {0.0, 0.1, 0.75, 1.0}, {0.0, 0.2, 0.25, 0.6, 1.0}};
    for (int j = 0; j < n; j++)
        for (int k = 0; k < 3; k++) pts[3 * j + k] = a[k] + at[n][j] * L * u[k];
}

/* One straight fiber from a to a + L u, given by n points (straight_points). */
static inline Spec *straight_specimen(const double a[3], const double u[3], double L, int n, double refStrain)
{
    Spec *sp = spec_new(1);
    double pts[3 * MAXPTS];
    straight_points(a, u, L, n, pts);
    spec_points(sp, 0, pts, n, refStrain);
    return sp;
}

/* The default parameters with M particles per fiber. */
static inline AclParams params_with_particles(int M)
{
    AclParams p;
    acl_params_default(&p);
    p.particlesPerFiber = M;
    return p;
}
/* Whether a shortened segment of a fiber of `segments` segments carries
 * compression (connectors.h): only without the ground substance, with the
 * linear law or several segments. */
static inline int shortening_resisted(const AclParams *p, int segments)
{
    return p->matrixStiffness == 0.0 && (p->axialLaw == ACL_AXIAL_LINEAR || segments > 1);
}

/* The paper's model, without the ground substance: slack fibers buckle,
 * and a fiber's end loads are those of its own connectors (the tests of
 * that physics against independent formulas use it). */
static inline AclParams paper_params(int M)
{
    AclParams p = params_with_particles(M);
    p.matrixStiffness = 0.0;
    return p;
}

static inline AclModel *create(const Spec *sp, const AclParams *p, const double pose[12])
{
    char err[512] = "";
    AclModel *m = acl_model_create(&sp->s, p, pose, NULL, err, sizeof err);
    CHECK(m != NULL, "acl_model_create failed: %s", err);
    return m;
}

static inline int step(AclModel *m, const double pose[12], double h)
{
    char err[512] = "";
    int r = acl_model_step(m, pose, h, err, sizeof err);
    CHECK(r == 0, "acl_model_step failed: %s", err);
    return r;
}

/* The largest distance of fiber f's particles from its chord (m). */
static inline double max_chord_distance(const AclModel *m, int f)
{
    const int M = acl_model_particle_count(m);
    const double *x = acl_model_particles(m, f);
    double c[3] = {x[3 * (M - 1)] - x[0], x[3 * (M - 1) + 1] - x[1], x[3 * (M - 1) + 2] - x[2]}, worst = 0.0;
    double L = norm3(c);
    for (int j = 1; j < M - 1; j++) {
        double r[3] = {x[3 * j] - x[0], x[3 * j + 1] - x[1], x[3 * j + 2] - x[2]}, cr[3];
        cross3(r, c, cr);
        worst = fmax(worst, norm3(cr) / L);
    }
    return worst;
}

/* Every particle of the model, fiber after fiber (3 N M doubles). */
static inline void copy_particles(const AclModel *m, double *out)
{
    const int N = acl_model_fiber_count(m), M = acl_model_particle_count(m);
    for (int f = 0; f < N; f++)
        memcpy(out + 3 * (size_t)f * (size_t)M, acl_model_particles(m, f), 3 * (size_t)M * sizeof(double));
}

/* The model's state, written (NULL and a message on failure; free it). */
static inline unsigned char *state_of(const AclModel *m, size_t *size)
{
    char err[256];
    *size = acl_model_state_size(m);
    unsigned char *buf = malloc(*size);
    if (buf && acl_model_state_write(m, buf, *size, err, sizeof err) != 0) {
        fprintf(stderr, "acl_model_state_write: %s\n", err);
        free(buf);
        return NULL;
    }
    return buf;
}

#ifdef ACL_MODEL_INTERNAL_H
/* The model of specimen sp in its digitized shape at the acquisition pose,
 * nothing solved (acl_model_construct), for the tests of stages without a
 * public entry point (model_internal.h included before this header). */
static inline AclModel *construct(const Spec *sp, const AclParams *p)
{
    char err[512] = "";
    AclModel *m = acl_model_construct(&sp->s, p, NULL, err, sizeof err);
    CHECK(m != NULL, "acl_model_construct failed: %s", err);
    return m;
}
#endif

/* ------------------------------------------------------------------ */
/* The curved test ligament: NF curved fibers between an elliptic femoral
 * footprint and a tibial one, with different bulges and reference strains
 * (negative: slack at acquisition), MK particles per fiber. */

#define NF 5
#define MK 20

static const double MIXED[NF] = {0.03, -0.02, 0.0, 0.05, -0.04};
static const double TAUT[NF] = {0.06, 0.07, 0.05, 0.08, 0.06};

static inline Spec *curved_specimen(const double e0[NF])
{
    Spec *sp = spec_new(NF);
    /* the taut set is less curved, so that its chords exceed its rest lengths */
    const double curve = e0 == TAUT ? 0.3 : 1.0;
    for (int f = 0; f < NF; f++) {
        double t = 2.0 * PI * f / NF;
        double A[3] = {0.006 * cos(t), 0.003 * sin(t), 0.0};
        double B[3] = {0.005 * cos(t + 0.6) + 0.002, 0.004 * sin(t + 0.6), 0.03 + 0.002 * sin(t)};
        double bulge = curve * (0.0015 + 0.0007 * f), twist = curve * 0.0004 * (f - 2);
        double pts[3 * 6];
        for (int j = 0; j < 6; j++) {
            double s = j / 5.0;
            for (int k = 0; k < 3; k++) pts[3 * j + k] = A[k] + s * (B[k] - A[k]);
            pts[3 * j + 0] += bulge * sin(PI * s) * cos(t);
            pts[3 * j + 1] += bulge * sin(PI * s) * sin(t) + twist * sin(2 * PI * s);
        }
        spec_points(sp, f, pts, 6, e0[f]);
    }
    return sp;
}

/* Pose k of a flexion-like trajectory: rotation about an oblique axis
 * through a point proximal to the tibial insertions, plus a translation. */
static inline void trajectory_pose(int k, double P[12])
{
    const double axis[3] = {1.0, 0.15, 0.05}, c[3] = {0.0, 0.01, 0.036};
    double t[3] = {0.0002 * k, -0.0001 * k, 0.00025 * k};
    pose_about(axis, -0.04 * k, c, t, P);
}

/* The outputs of a model of the curved ligament. */
typedef struct {
    double force[NF], length[NF], chord[NF], strain[NF];
    double tibiaF[3], tibiaM[3], femurF[3], lig, area[3], volume, energy, residual;
} Snap;

static inline void snap(const AclModel *m, Snap *s)
{
    const AclOutputs *o = acl_model_outputs(m);
    memset(s, 0, sizeof *s);
    for (int f = 0; f < NF && f < o->nFibers; f++) {
        s->force[f] = o->fiberForce[f];
        s->length[f] = o->fiberLength[f];
        s->chord[f] = o->fiberChord[f];
        s->strain[f] = o->fiberStrain[f];
    }
    memcpy(s->tibiaF, o->tibiaF, sizeof s->tibiaF);
    memcpy(s->tibiaM, o->tibiaM, sizeof s->tibiaM);
    memcpy(s->femurF, o->femurF, sizeof s->femurF);
    memcpy(s->area, o->area, sizeof s->area);
    s->lig = o->ligamentForce;
    s->volume = o->volume;
    s->energy = o->energy;
    s->residual = o->residual;
}

/* ------------------------------------------------------------------ */
/* The soft ligament of the dynamic solvers: SOFT_NF curved fibers around
 * the z axis, 30 mm long, taut by reference strains of 2, 4 and 6 %. */

#define SOFT_NF 3 /* fibers */
#define SOFT_NP 5 /* digitized points per fiber */
#define SOFT_MK 6 /* particles per fiber */
#define SOFT_NX (3 * SOFT_NF * SOFT_MK)

static inline Spec *soft_ligament(void)
{
    Spec *sp = spec_new(SOFT_NF);
    for (int f = 0; f < SOFT_NF; f++) {
        double t = 2.0 * PI * f / SOFT_NF, pts[3 * SOFT_NP];
        double A[3] = {0.004 * cos(t), 0.003 * sin(t), 0.0};
        double B[3] = {0.004 * cos(t + 0.5), 0.003 * sin(t + 0.5), 0.03};
        for (int j = 0; j < SOFT_NP; j++) {
            double s = j / (SOFT_NP - 1.0), *p = pts + 3 * j;
            for (int k = 0; k < 3; k++) p[k] = A[k] + s * (B[k] - A[k]);
            p[0] += 0.002 * sin(PI * s) * cos(t);
            p[1] += 0.002 * sin(PI * s) * sin(t);
        }
        spec_points(sp, f, pts, SOFT_NP, 0.02 * (f + 1));
    }
    return sp;
}

/* Parameters of the soft ligament: a soft one (stiffness 500 N/m: its
 * fastest mode, ~1100 rad/s, is resolved by steps of 1e-4 s, so that the
 * convergence orders show), all damping terms on. */
static inline AclParams soft_params(int solver)
{
    AclParams p = params_with_particles(SOFT_MK);
    p.stiffness = 500.0;
    p.bendingStiffness = 1e-5;
    p.bendingDamping = 1e-7;
    p.solver = solver;
    p.tolerance = 1e-10; /* particles to ~1e-10 N / (m/h^2 ~ 1e5 N/m) = 1e-15 m */
    return p;
}

/* Pose at fraction w of the motion: rotation by -0.3 w rad about the axis
 * (1, 0.2, 0) through (0, 0, 35 mm), then a translation of (0.5, 0.5, 1) w mm. */
static inline void motion(double w, double P[12])
{
    const double axis[3] = {1.0, 0.2, 0.0}, C[3] = {0, 0, 0.035}, t[3] = {0.0005 * w, 0.0005 * w, 0.001 * w};
    pose_about(axis, -0.3 * w, C, t, P);
}

/* Smooth ramp 0 -> 1 over [0, T]. */
static inline double ramp(double t, double T) { return t >= T ? 1.0 : 0.5 * (1.0 - cos(PI * t / T)); }

/* The result of a run: the particles, the forces, the solver statistics summed. */
typedef struct {
    double x[SOFT_NX], fiberForce[SOFT_NF], tibiaF[3];
    int steps, rejected, iterations;
    double errorMax;
    int ok;
} Run;

static inline void record(const AclModel *m, Run *r)
{
    const AclOutputs *o = acl_model_outputs(m);
    for (int f = 0; f < SOFT_NF; f++) {
        memcpy(r->x + 3 * SOFT_MK * f, acl_model_particles(m, f), 3 * SOFT_MK * sizeof(double));
        r->fiberForce[f] = o->fiberForce[f];
    }
    memcpy(r->tibiaF, o->tibiaF, sizeof r->tibiaF);
}

/* The soft ligament from motion(0) along motion(w_k) at the ends of nComm
 * communication steps of h: w_k = 1 (a single geodesic path) for jump,
 * else ramp(k h, T). */
static inline Run run(const AclParams *p, int nComm, double h, double T, int jump)
{
    Spec *sp = soft_ligament();
    Run r;
    memset(&r, 0, sizeof r);
    char err[512] = "";
    double P[12];
    motion(0.0, P);
    AclModel *m = acl_model_create(&sp->s, p, P, NULL, err, sizeof err);
    free(sp);
    CHECK(m != NULL, "acl_model_create: %s", err);
    if (!m) return r;
    for (int k = 1; k <= nComm; k++) {
        motion(jump ? 1.0 : ramp(k * h, T), P);
        if (acl_model_step(m, P, h, err, sizeof err)) {
            CHECK(0, "step %d failed: %s", k, err);
            acl_model_free(m);
            return r;
        }
        const AclOutputs *o = acl_model_outputs(m);
        r.steps += o->steps;
        r.rejected += o->rejectedSteps;
        r.iterations += o->iterations;
        r.errorMax = fmax(r.errorMax, o->errorEstimate);
    }
    record(m, &r);
    r.ok = 1;
    acl_model_free(m);
    return r;
}

/* Largest particle position difference (m) and fiber force difference (N). */
static inline double particle_error(const Run *a, const Run *b)
{
    double e = 0.0;
    for (int i = 0; i < SOFT_NX; i++) e = fmax(e, fabs(a->x[i] - b->x[i]));
    return e;
}

static inline double force_error(const Run *a, const Run *b)
{
    double e = 0.0;
    for (int f = 0; f < SOFT_NF; f++) e = fmax(e, fabs(a->fiberForce[f] - b->fiberForce[f]));
    return e;
}

/* No error test: relTol and absTol at their largest (err <~ 1e-4 here),
 * so every internal step is maxStep. */
static inline AclParams fixed_steps(int solver, double H)
{
    AclParams p = soft_params(solver);
    p.relTol = 0.99;
    p.absTol = 1e-2;
    p.maxStep = H;
    return p;
}

/* One communication step of 20 ms along the geodesic from motion(0) to
 * motion(1) (the tibial insertions on circular arcs: accelerated), so that
 * the stages must see the insertions' motion at their own times. */
#define ORDER_T 0.02
#define ORDER_H 1e-3

/* The reference the adaptive solvers' accuracy is measured against: the
 * implicit solver at fixed steps of 1/divisions of ORDER_H, the coarsest
 * step of the order test (test_sdirk.c: 128 divisions, an error ~128^2
 * times below that step's).  Being the same method it would share a wrong
 * limit; backward Euler converging to it at order 1 (test_sdirk.c) rules
 * that out. */
static inline Run reference_run(int divisions)
{
    AclParams pr = fixed_steps(ACL_SOLVER_IMPLICIT, ORDER_H / divisions);
    snprintf(g_ctx, sizeof g_ctx, "reference run");
    return run(&pr, 1, ORDER_T, 0.0, 1);
}

/* One straight fiber along z of 30 mm, M = 3, no bending and no damping,
 * held at 1 mm stretch: its free particle moving along the fiber is a linear
 * oscillator of mass m = mass and stiffness 2 lambda (two segments of
 * lambda = stiffness (M - 1) / N = 2 stiffness): period 2 pi sqrt(m / (2
 * lambda)).  The tibia is moved by 0.2 mm within 4e-6 s (50 m/s, below
 * ACL_MAX_INSERTION_SPEED; 1/500 of the period) and held: the particle
 * oscillates by 0.1 mm about the new midpoint.  The period is measured from
 * the zero crossings over 6 periods sampled 64 times a period (linear
 * interpolation of a crossing: ~(2 pi / 64)^2 / 24 / 64 ~ 6e-6 of a period).
 * The implicit solver is L-stable, so it damps the oscillation, but at
 * relTol 1e-6 its period is good to ~(omega H)^2 ~ 1e-4; the explicit
 * solver's to ~(omega dt)^2 / 24. */
static inline void check_oscillator_period(int solver, const char *name)
{
    const double L0 = 0.03, stretch = 0.001, jump = 0.0002, a[3] = {0, 0, 0}, u[3] = {0, 0, 1};
    snprintf(g_ctx, sizeof g_ctx, "oscillator: %s", name);
    Spec *sp = straight_specimen(a, u, L0, 2, 0.0);
    AclParams p = params_with_particles(3);
    p.solver = solver;
    p.damping = p.bendingStiffness = p.bendingDamping = 0.0;
    p.relTol = 1e-6;
    p.absTol = 1e-12;
    p.tolerance = 1e-9;
    const double lambda = 2.0 * p.stiffness, period = 2.0 * PI * sqrt(p.mass / (2.0 * lambda));
    const double hc = period / 64, zEq = 0.5 * (L0 + stretch + jump);
    double P[12] = {0, 0, stretch, 1, 0, 0, 0, 1, 0, 0, 0, 1};
    char err[512] = "";
    AclModel *m = acl_model_create(&sp->s, &p, P, NULL, err, sizeof err);
    free(sp);
    CHECK(m != NULL, "acl_model_create: %s", err);
    if (!m) return;
    P[2] = stretch + jump;
    int ok = acl_model_step(m, P, 4e-6, err, sizeof err) == 0, crossings = 0, steps = 0;
    CHECK(ok, "the jump: %s", err);
    double t = 4e-6, y = acl_model_particles(m, 0)[5] - zEq, first = 0.0, last = 0.0, amp = 0.0, off = 0.0;
    for (int k = 0; ok && k < 6 * 64; k++) {
        ok = acl_model_step(m, P, hc, err, sizeof err) == 0;
        CHECK(ok, "step %d: %s", k, err);
        if (!ok) break;
        const double *x = acl_model_particles(m, 0);
        double yn = x[5] - zEq;
        off = fmax(off, fmax(fabs(x[3]), fabs(x[4])));
        amp = fmax(amp, fabs(yn));
        steps += acl_model_outputs(m)->steps;
        if ((y < 0.0) != (yn < 0.0)) {
            double tc = t + hc * y / (y - yn);
            if (crossings++ == 0) first = tc;
            last = tc;
        }
        y = yn;
        t += hc;
    }
    if (ok && crossings > 2) {
        double measured = 2.0 * (last - first) / (crossings - 1);
        printf("  oscillator, %s: %d internal steps, %d zero crossings, period %.7g s, analytic %.7g s "
               "(relative error %.2g); amplitude %.3g m\n",
               name, steps, crossings, measured, period, measured / period - 1.0, amp);
        CHECK(crossings >= 11, "%d zero crossings in 6 periods", crossings);
        CHECK_CLOSE(measured, period, 1e-3, 0.0);
        CHECK(amp > 0.9 * 0.5 * jump && amp < 1.01 * 0.5 * jump, "amplitude %.3g m, %.3g expected", amp, 0.5 * jump);
        CHECK(off == 0.0, "the particle left the axis by %.3g m", off);
    }
    acl_model_free(m);
}

#endif
