/* Tests of the fiber model through its public API (acl_model.h), on
 * specimens built in memory.  Each result is compared with something
 * independent of the solver: closed-form solutions (series and parallel
 * springs, the Blankevoort law, Euler buckling and the elastica, polygon
 * areas), invariance under rigid motions of the whole problem, the balance
 * of forces and moments, energies/forces recomputed here from the knots
 * the model exposes with the connector functions, and, for the dynamics,
 * the exact backward Euler recurrence of small linear oscillations (mass,
 * axial, bending and inter-fiber damping).
 *
 * Tolerances follow from the solver tolerance (the largest knot force
 * residual accepted, params.tolerance): a knot position is determined to
 * ~tolerance / (knot stiffness), so results are compared to a few solver
 * tolerances (scaled by the relevant stiffness), and where 1e-9 or 1e-8
 * relative agreement is demanded the solver tolerance is set tight enough
 * for that to be meaningful (it is the convergence criterion, not a test
 * tolerance). */
#include "acl_model.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "connectors.h"
#include "check.h"
#include "spline.h"

#define PI 3.14159265358979323846
#define EPS 2.220446049250313e-16

/* ------------------------------------------------------------------ */
/* Small vector and pose helpers (independent of the core's pose.c) */

static double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static double norm3(const double a[3]) { return sqrt(dot3(a, a)); }
static void cross3(const double a[3], const double b[3], double c[3])
{
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    c[0] = x, c[1] = y, c[2] = z;
}
static double dist3(const double a[3], const double b[3])
{
    double d[3] = {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
    return norm3(d);
}
static void unit3(double a[3])
{
    double n = norm3(a);
    a[0] /= n, a[1] /= n, a[2] /= n;
}

static void pose_identity(double P[12])
{
    memset(P, 0, 12 * sizeof(double));
    P[3] = P[7] = P[11] = 1.0;
}

/* Rotation by angle about the (normalized) axis, Rodrigues. */
static void rotation(const double axis[3], double angle, double R[9])
{
    double n[3] = {axis[0], axis[1], axis[2]};
    unit3(n);
    double c = cos(angle), s = sin(angle), t = 1.0 - c;
    R[0] = c + t * n[0] * n[0], R[1] = t * n[0] * n[1] - s * n[2], R[2] = t * n[0] * n[2] + s * n[1];
    R[3] = t * n[1] * n[0] + s * n[2], R[4] = c + t * n[1] * n[1], R[5] = t * n[1] * n[2] - s * n[0];
    R[6] = t * n[2] * n[0] - s * n[1], R[7] = t * n[2] * n[1] + s * n[0], R[8] = c + t * n[2] * n[2];
}

static void mat_vec(const double R[9], const double p[3], double out[3])
{
    double q[3];
    for (int i = 0; i < 3; i++) q[i] = R[3 * i] * p[0] + R[3 * i + 1] * p[1] + R[3 * i + 2] * p[2];
    memcpy(out, q, sizeof q);
}

static void pose_apply(const double P[12], const double p[3], double out[3])
{
    mat_vec(P + 3, p, out);
    for (int i = 0; i < 3; i++) out[i] += P[i];
}

/* out = G X (apply X, then G) */
static void pose_compose(const double G[12], const double X[12], double out[12])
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
static void pose_about(const double axis[3], double angle, const double c[3], const double t[3], double P[12])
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

static Spec *spec_new(int nFibers)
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

static void spec_points(Spec *sp, int fiber, const double *pts, int n, double refStrain)
{
    memcpy(sp->pts[fiber], pts, 3 * (size_t)n * sizeof(double));
    sp->f[fiber].nPoints = n;
    sp->f[fiber].refStrain = refStrain;
}

/* Copy with every digitized point moved by G and acquisitionPose -> G A. */
static Spec *spec_transformed(const Spec *src, const double G[12])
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
static void straight_points(const double a[3], const double u[3], double L, int n, double *pts)
{
    static const double at[MAXPTS][MAXPTS] = {
        {0}, {0}, {0.0, 1.0}, {0.0, 0.3, 1.0}, {0.0, 0.1, 0.75, 1.0}, {0.0, 0.2, 0.25, 0.6, 1.0}};
    for (int j = 0; j < n; j++)
        for (int k = 0; k < 3; k++) pts[3 * j + k] = a[k] + at[n][j] * L * u[k];
}

static AclModel *create(const Spec *sp, const AclParams *p, const double pose[12])
{
    char err[512] = "";
    AclModel *m = acl_model_create(&sp->s, p, pose, NULL, err, sizeof err);
    CHECK(m != NULL, "acl_model_create failed: %s", err);
    return m;
}

static int step(AclModel *m, const double pose[12], double h)
{
    char err[512] = "";
    int r = acl_model_step(m, pose, h, err, sizeof err);
    CHECK(r == 0, "acl_model_step failed: %s", err);
    return r;
}

static double max_chord_distance(const AclModel *m, int f)
{
    const int M = acl_model_knot_count(m);
    const double *x = acl_model_knots(m, f);
    double c[3] = {x[3 * (M - 1)] - x[0], x[3 * (M - 1) + 1] - x[1], x[3 * (M - 1) + 2] - x[2]}, worst = 0.0;
    double L = norm3(c);
    for (int j = 1; j < M - 1; j++) {
        double r[3] = {x[3 * j] - x[0], x[3 * j + 1] - x[1], x[3 * j + 2] - x[2]}, cr[3];
        cross3(r, c, cr);
        worst = fmax(worst, norm3(cr) / L);
    }
    return worst;
}

/* ------------------------------------------------------------------ */
/* 1. One straight fiber pulled along its axis: series springs */

static void test_series(void)
{
    const double a[3] = {0.004, -0.002, 0.001};
    double u[3] = {0.2, -0.3, 0.9};
    unit3(u);
    const double L0 = 0.03, delta = 0.001;
    const int Ms[] = {2, 3, 20, 100};
    for (int im = 0; im < 4; im++)
        for (int np = 2; np <= 5; np++) {
            snprintf(g_ctx, sizeof g_ctx, "series: M = %d, %d digitized points", Ms[im], np);
            Spec *sp = spec_new(1);
            double pts[3 * MAXPTS];
            straight_points(a, u, L0, np, pts);
            spec_points(sp, 0, pts, np, 0.0);
            AclParams p;
            acl_params_default(&p);
            p.particlesPerFiber = Ms[im];
            /* forces ~75 N: 1e-9 relative needs the knot residual below 7.5e-8 N */
            p.tolerance = 1e-9;
            double pose[12];
            pose_identity(pose);
            AclModel *m = create(sp, &p, pose);
            if (!m) {
                free(sp);
                continue;
            }
            const AclOutputs *o = acl_model_outputs(m);
            CHECK(fabs(o->fiberForce[0]) <= 1e-12 * p.stiffness * L0, "force %.3g at the acquisition pose", o->fiberForce[0]);
            for (int k = 0; k < 3; k++) pose[k] = delta * u[k];
            if (step(m, pose, 0.0) == 0) {
                double F = p.stiffness * delta;
                CHECK(o->residual <= p.tolerance, "residual %.3g > tolerance", o->residual);
                CHECK_CLOSE(o->fiberForce[0], F, 1e-9, 0.0);
                CHECK_CLOSE(o->ligamentForce, F, 1e-9, 0.0);
                for (int k = 0; k < 3; k++) {
                    CHECK_CLOSE(o->tibiaF[k], -F * u[k], 1e-9, 1e-9 * F);
                    CHECK_CLOSE(o->femurF[k], F * u[k], 1e-9, 1e-9 * F);
                }
                CHECK_CLOSE(o->fiberLength[0], L0 + delta, 1e-12, 0.0);
                CHECK_CLOSE(o->fiberChord[0], L0 + delta, 1e-12, 0.0);
                CHECK_CLOSE(o->fiberStrain[0], delta / L0, 1e-10, 0.0);
                CHECK_CLOSE(o->energy, 0.5 * p.stiffness * delta * delta, 1e-9, 0.0);
                CHECK(max_chord_distance(m, 0) <= 1e-12 * L0, "knots off the axis by %.3g m", max_chord_distance(m, 0));
                /* moment about the tibia origin: arm (a + (L0 + delta) u - r) x F */
                double arm[3], Fv[3] = {-F * u[0], -F * u[1], -F * u[2]}, Mo[3];
                for (int k = 0; k < 3; k++) arm[k] = a[k] + (L0 + delta) * u[k] - pose[k];
                cross3(arm, Fv, Mo);
                for (int k = 0; k < 3; k++) CHECK_CLOSE(o->tibiaM[k], Mo[k], 1e-9, 1e-9 * F * L0);
                /* knots equally spaced (equal springs in series) */
                const int M = acl_model_knot_count(m);
                const double *x = acl_model_knots(m, 0);
                for (int j = 0; j < M - 1; j++)
                    CHECK_CLOSE(dist3(x + 3 * j, x + 3 * (j + 1)), (L0 + delta) / (M - 1), 1e-9, 0.0);
            }
            acl_model_free(m);
            free(sp);
        }
}

/* ------------------------------------------------------------------ */
/* 2. N parallel straight fibers pulled together */

static void test_parallel(void)
{
    snprintf(g_ctx, sizeof g_ctx, "parallel: 9 fibers");
    const int N = 9;
    const double L0 = 0.03, delta = 0.0005, R = 0.003, c[2] = {0.001, -0.002};
    Spec *sp = spec_new(N);
    for (int f = 0; f < N; f++) {
        double t = 2.0 * PI * f / N;
        double pts[9] = {c[0] + R * cos(t), c[1] + R * sin(t), 0.0, c[0] + R * cos(t), c[1] + R * sin(t), 0.4 * L0,
                         c[0] + R * cos(t), c[1] + R * sin(t), L0};
        spec_points(sp, f, pts, 3, 0.0);
    }
    AclParams p;
    acl_params_default(&p);
    p.tolerance = 1e-9;
    double pose[12];
    pose_identity(pose);
    AclModel *m = create(sp, &p, pose);
    if (m) {
        const AclOutputs *o = acl_model_outputs(m);
        pose[2] = delta;
        if (step(m, pose, 0.0) == 0) {
            double F = p.stiffness * delta;
            CHECK(o->residual <= p.tolerance, "residual %.3g", o->residual);
            CHECK_CLOSE(o->ligamentForce, F, 1e-9, 0.0);
            CHECK_CLOSE(o->tibiaF[2], -F, 1e-9, 0.0);
            CHECK(fabs(o->tibiaF[0]) <= 1e-9 * F && fabs(o->tibiaF[1]) <= 1e-9 * F, "tibia.F off axis: %.3g %.3g",
                  o->tibiaF[0], o->tibiaF[1]);
            for (int k = 0; k < 3; k++) CHECK_CLOSE(o->femurF[k], -o->tibiaF[k], 1e-12, 1e-12 * F);
            double Mo[3] = {0, 0, 0};
            for (int f = 0; f < N; f++) {
                CHECK_CLOSE(o->fiberForce[f], F / N, 1e-9, 0.0);
                CHECK_CLOSE(o->fiberLength[f], L0 + delta, 1e-12, 0.0);
                double t = 2.0 * PI * f / N, arm[3] = {c[0] + R * cos(t), c[1] + R * sin(t), L0}; /* x_tib - r */
                double Fv[3] = {0, 0, -F / N}, mo[3];
                cross3(arm, Fv, mo);
                for (int k = 0; k < 3; k++) Mo[k] += mo[k];
            }
            for (int k = 0; k < 3; k++) CHECK_CLOSE(o->tibiaM[k], Mo[k], 1e-9, 1e-9 * F * R);
            CHECK_CLOSE(o->energy, 0.5 * p.stiffness * delta * delta, 1e-9, 0.0);
        }
        acl_model_free(m);
    }
    free(sp);
}

/* ------------------------------------------------------------------ */
/* 3. Blankevoort law on one straight fiber; 4. reference strain */

static void test_blankevoort_and_refstrain(void)
{
    const double a[3] = {0, 0, 0}, u[3] = {0, 0, 1}, L0 = 0.03;
    const double strains[] = {0.01, 0.03, 0.055, 0.065, 0.1, 0.2};
    const int Ms[] = {2, 20};
    for (int im = 0; im < 2; im++)
        for (size_t i = 0; i < sizeof strains / sizeof strains[0]; i++) {
            double e = strains[i];
            snprintf(g_ctx, sizeof g_ctx, "blankevoort: M = %d, strain %g", Ms[im], e);
            Spec *sp = spec_new(1);
            double pts[6];
            straight_points(a, u, L0, 2, pts);
            spec_points(sp, 0, pts, 2, 0.0);
            AclParams p;
            acl_params_default(&p);
            p.particlesPerFiber = Ms[im];
            p.axialLaw = ACL_AXIAL_BLANKEVOORT;
            p.transitionStrain = 0.06;
            p.tolerance = 1e-9;
            double pose[12];
            pose_identity(pose);
            pose[2] = e * L0;
            AclModel *m = create(sp, &p, pose);
            if (m) {
                const AclOutputs *o = acl_model_outputs(m);
                double k = p.stiffness * L0, et = p.transitionStrain;
                double F = e < et ? k * e * e / (2.0 * et) : k * (e - 0.5 * et);
                double E = e < et ? L0 * k * e * e * e / (6.0 * et)
                                  : L0 * k * (et * et / 24.0 + 0.5 * (e - 0.5 * et) * (e - 0.5 * et));
                CHECK(o->residual <= p.tolerance, "residual %.3g", o->residual);
                CHECK_CLOSE(o->fiberForce[0], F, 1e-9, 0.0);
                CHECK_CLOSE(o->ligamentForce, F, 1e-9, 0.0);
                CHECK_CLOSE(o->fiberStrain[0], e, 1e-9, 0.0);
                CHECK_CLOSE(o->energy, E, 1e-9, 0.0);
                acl_model_free(m);
            }
            free(sp);
        }

    /* compressed Blankevoort fiber with M = 2: no force at all */
    {
        snprintf(g_ctx, sizeof g_ctx, "blankevoort: compressed, M = 2");
        Spec *sp = spec_new(1);
        double pts[6];
        straight_points(a, u, L0, 2, pts);
        spec_points(sp, 0, pts, 2, 0.0);
        AclParams p;
        acl_params_default(&p);
        p.particlesPerFiber = 2;
        p.axialLaw = ACL_AXIAL_BLANKEVOORT;
        double pose[12];
        pose_identity(pose);
        pose[2] = -0.002;
        AclModel *m = create(sp, &p, pose);
        if (m) {
            const AclOutputs *o = acl_model_outputs(m);
            CHECK(o->fiberForce[0] == 0.0 && o->ligamentForce == 0.0 && o->energy == 0.0, "F %.3g, |F| %.3g, E %.3g",
                  o->fiberForce[0], o->ligamentForce, o->energy);
            acl_model_free(m);
        }
        free(sp);
    }

    /* reference strain: rest length L / (1 + e0), F = (stiffness / N) (L - L / (1 + e0)) */
    const double e0s[] = {0.0, 0.02, 0.05, 0.1};
    for (int N = 1; N <= 3; N += 2)
        for (int im = 0; im < 2; im++)
            for (size_t i = 0; i < sizeof e0s / sizeof e0s[0]; i++) {
                snprintf(g_ctx, sizeof g_ctx, "refStrain %g, N = %d, M = %d", e0s[i], N, Ms[im]);
                Spec *sp = spec_new(N);
                for (int f = 0; f < N; f++) {
                    double af[3] = {0.002 * f, 0.001 * f, 0.0}, pts[15];
                    straight_points(af, u, L0, 4, pts);
                    spec_points(sp, f, pts, 4, e0s[i] * (f + 1)); /* different e0 per fiber */
                }
                AclParams p;
                acl_params_default(&p);
                p.particlesPerFiber = Ms[im];
                p.tolerance = 1e-9;
                double pose[12];
                pose_identity(pose);
                AclModel *m = create(sp, &p, pose);
                if (m) {
                    const AclOutputs *o = acl_model_outputs(m);
                    double total = 0.0;
                    for (int f = 0; f < N; f++) {
                        double e0 = e0s[i] * (f + 1), F = p.stiffness / N * (L0 - L0 / (1.0 + e0));
                        CHECK_CLOSE(o->fiberForce[f], F, 1e-9, 1e-12 * p.stiffness * L0);
                        CHECK_CLOSE(o->fiberStrain[f], e0, 1e-9, 1e-14);
                        CHECK_CLOSE(o->fiberLength[f], L0, 1e-12, 0.0);
                        total += F;
                    }
                    CHECK_CLOSE(o->ligamentForce, total, 1e-9, 1e-12 * p.stiffness * L0);
                    acl_model_free(m);
                }
                free(sp);
            }
}

/* ------------------------------------------------------------------ */
/* 5. A compressed straight fiber buckles */

/* complete elliptic integrals K(k), E(k) by the arithmetic-geometric mean */
static void ellip(double k, double *K, double *E)
{
    double a = 1.0, b = sqrt(1.0 - k * k), c = k, sum = 0.5 * c * c, pw = 0.5;
    for (int i = 0; i < 40 && fabs(c) > 1e-17; i++) {
        double an = 0.5 * (a + b);
        c = 0.5 * (a - b);
        b = sqrt(a * b);
        a = an;
        pw *= 2.0;
        sum += pw * c * c;
    }
    *K = PI / (2.0 * a);
    *E = *K * (1.0 - sum);
}

static void test_buckling(void)
{
    const double L0 = 0.03, shorten = 0.002;
    double u[3] = {0.3, 0.1, 0.95};
    unit3(u);
    const int Ms[] = {20, 40};
    double elasticaErr[2] = {1.0, 1.0};
    for (int im = 0; im < 2; im++) {
        snprintf(g_ctx, sizeof g_ctx, "buckling: M = %d", Ms[im]);
        Spec *sp = spec_new(1);
        double a[3] = {0.001, 0.002, -0.001}, pts[9];
        straight_points(a, u, L0, 3, pts);
        spec_points(sp, 0, pts, 3, 0.0);
        AclParams p;
        acl_params_default(&p);
        p.particlesPerFiber = Ms[im];
        double pose[12];
        pose_identity(pose);
        AclModel *m = create(sp, &p, pose);
        if (!m) {
            free(sp);
            continue;
        }
        const AclOutputs *o = acl_model_outputs(m);
        for (int k = 0; k < 3; k++) pose[k] = -shorten * u[k];
        if (step(m, pose, 0.0) == 0) {
            double EI = p.bendingStiffness, PE = PI * PI * EI / (L0 * L0);
            CHECK(o->residual <= p.tolerance, "residual %.3g > tolerance %.3g", o->residual, p.tolerance);
            CHECK(o->fiberLength[0] >= o->fiberChord[0], "length %.17g < chord %.17g", o->fiberLength[0], o->fiberChord[0]);
            CHECK_CLOSE(o->fiberChord[0], L0 - shorten, 1e-12, 0.0);
            CHECK_CLOSE(o->fiberLength[0], L0, 1e-3, 0.0);
            double bow = max_chord_distance(m, 0);
            CHECK(bow > 0.001, "max distance from the chord %.3g m: not buckled", bow);
            CHECK(fabs(o->fiberForce[0]) < 2.0 * PE, "|force| %.4g N >= 2 x Euler load %.4g N", o->fiberForce[0], PE);
            CHECK(o->fiberForce[0] < 0.0, "force %.4g should be compressive", o->fiberForce[0]);
            CHECK(o->ligamentForce < 2.0 * PE, "|tibia.F| %.4g N >= 2 x Euler load %.4g N", o->ligamentForce, PE);
            /* The post-buckled pinned elastica (inextensible, length L0, end
             * shortening D): D / L0 = 2 (1 - E(k) / K(k)), P = 4 K(k)^2 EI / L0^2.
             * The discrete chain matches it to O(1/M^2) (~0.3 % at M = 20). */
            double lo = 0.0, hi = 0.99, K = 0.0, E = 0.0;
            for (int it = 0; it < 100; it++) {
                double mid = 0.5 * (lo + hi);
                ellip(mid, &K, &E);
                if (2.0 * (1.0 - E / K) < shorten / L0) lo = mid;
                else hi = mid;
            }
            ellip(lo, &K, &E);
            double P = 4.0 * K * K * EI / (L0 * L0);
            printf("  buckling, M = %d: |tibia.F| = %.6g N, elastica %.6g N, Euler %.6g N; fiber force %.6g N, "
                   "length/rest - 1 = %.3g, bow %.3g mm\n",
                   Ms[im], o->ligamentForce, P, PE, o->fiberForce[0], o->fiberLength[0] / L0 - 1.0, 1e3 * bow);
            CHECK_CLOSE(o->ligamentForce, P, 0.01, 0.0);
            elasticaErr[im] = fabs(o->ligamentForce / P - 1.0);
            /* the ligament pushes the tibia away from the femur, along the chord */
            CHECK(dot3(o->tibiaF, u) > 0.99 * o->ligamentForce, "tibia.F . u = %.4g, |tibia.F| = %.4g",
                  dot3(o->tibiaF, u), o->ligamentForce);
            /* and back to the straight, taut state when pulled again */
            pose_identity(pose);
            for (int k = 0; k < 3; k++) pose[k] = 0.001 * u[k];
            if (step(m, pose, 0.0) == 0) {
                CHECK_CLOSE(o->fiberForce[0], p.stiffness * 0.001, 1e-6, 0.0);
                CHECK(max_chord_distance(m, 0) <= 1e-9 * L0, "not straight again: %.3g m off the chord",
                      max_chord_distance(m, 0));
            }
        }
        acl_model_free(m);
        free(sp);
    }
    /* discretization error O(1/M^2): halving the segments divides it by ~4 */
    snprintf(g_ctx, sizeof g_ctx, "buckling: convergence to the elastica");
    CHECK(elasticaErr[1] < elasticaErr[0] / 3.0, "relative error %.3g (M = 20) -> %.3g (M = 40)", elasticaErr[0],
          elasticaErr[1]);
}

/* ------------------------------------------------------------------ */
/* Recomputation of the model's outputs from its knots */

#define NF 5
#define MK 20

typedef struct {
    int N, M;
    double d0[NF][MK], phi0[NF][MK], kb[NF][MK], lambda[NF], et[NF];
    AclParams p;
} RestState;

/* Rest lengths, stiffnesses and angles of the model's definition: a fiber's
 * rest length is its digitized curve's length (the spline through its points,
 * spline.h) over 1 + refStrain, at any resolution, shared equally by its M-1
 * segments; its EA is the specimen's stiffness or else the whole-ligament
 * stiffness L0 / N, and each segment has lambda = stiffnessScale EA / d0; the
 * rest angles are those of the knots the model starts from, the digitized
 * points resampled (spline.h).  The energy and insertion forces recomputed
 * from these (recompute_fiber) must equal the model's to rounding, which
 * checks each segment's rest length, not only their sum.
 *
 * Cross-checks through the API: the model's own rest lengths, fiberLength /
 * (1 + fiberStrain), equal these; and a model of the fibers' chords (straight
 * fibers, refStrain 0) created at the acquisition pose is exactly at rest
 * there, so it keeps its resampled knots (up to the rounding of its predictor,
 * ~1e-16 m).  A curved fiber is not at rest at the acquisition pose any more:
 * its resampled polygon is shorter than the spline. */
static int rest_state(const Spec *sp, const AclParams *p, RestState *rs)
{
    rs->N = sp->s.nFibers;
    rs->M = p->particlesPerFiber;
    rs->p = *p;
    snprintf(g_ctx, sizeof g_ctx, "rest state");
    Spec *chords = spec_new(sp->s.nFibers);
    memcpy(chords->s.acquisitionPose, sp->s.acquisitionPose, sizeof chords->s.acquisitionPose);
    for (int f = 0; f < rs->N; f++) {
        const double *q = sp->f[f].points;
        const int n = sp->f[f].nPoints;
        double ends[6] = {q[0], q[1], q[2], q[3 * (n - 1)], q[3 * (n - 1) + 1], q[3 * (n - 1) + 2]};
        spec_points(chords, f, ends, 2, 0.0);
    }
    AclModel *mc = create(chords, p, sp->s.acquisitionPose);
    AclModel *m = create(sp, p, sp->s.acquisitionPose);
    for (int f = 0; f < rs->N; f++) {
        const AclFiberData *fd = &sp->f[f];
        double x[3 * MK];
        if (acl_spline_resample(fd->points, fd->nPoints, rs->M, x)) {
            CHECK(0, "acl_spline_resample failed for fiber %d", f);
            acl_model_free(m);
            acl_model_free(mc);
            free(chords);
            return 1;
        }
        double rest = acl_spline_length(fd->points, fd->nPoints) / (1.0 + fd->refStrain);
        double ea = fd->given & ACL_FIBER_STIFFNESS ? fd->stiffness : p->stiffness * rest / rs->N;
        for (int j = 0; j < rs->M - 1; j++) rs->d0[f][j] = rest / (rs->M - 1);
        rs->lambda[f] = p->stiffnessScale * ea / rs->d0[f][0];
        rs->et[f] = fd->given & ACL_FIBER_TRANSITION_STRAIN ? fd->transitionStrain : p->transitionStrain;
        for (int j = 1; j < rs->M - 1; j++) {
            rs->phi0[f][j] = acl_bend_angle(x + 3 * (j - 1), x + 3 * j, x + 3 * (j + 1));
            rs->kb[f][j] = p->bendingStiffness / rs->d0[f][j];
        }
        if (m) {
            const AclOutputs *o = acl_model_outputs(m);
            CHECK_CLOSE(o->fiberLength[f] / (1.0 + o->fiberStrain[f]), rest, 1e-14, 0.0);
            CHECK_CLOSE(o->fiberStiffness[f], p->stiffnessScale * ea, 1e-15, 0.0);
        }
        if (mc) {
            double xc[3 * MK], w = 0.0;
            const double *y = acl_model_knots(mc, f);
            acl_spline_resample(chords->f[f].points, 2, rs->M, xc);
            for (int i = 0; i < 3 * rs->M; i++) w = fmax(w, fabs(xc[i] - y[i]));
            CHECK(w <= 1e-13 * 0.03, "fiber %d: straight model at rest moved its knots by %.3g m", f, w);
            CHECK(fabs(acl_model_outputs(mc)->fiberForce[f]) <= 1e-12 * p->stiffness * 0.03,
                  "fiber %d: straight model at rest carries %.3g N", f, acl_model_outputs(mc)->fiberForce[f]);
        }
    }
    acl_model_free(m);
    acl_model_free(mc);
    free(chords);
    return 0;
}

/* Elastic energy of fiber f, and the connector forces on its two insertion
 * knots (femoral Ff, tibial Ft), recomputed from the model's knots. */
static double recompute_fiber(const RestState *rs, const double *x, int f, double Ff[3], double Ft[3])
{
    const int M = rs->M;
    double E = 0.0, g[9], fb[3];
    AclAxial ax = {rs->p.axialLaw, rs->lambda[f], 0.0, rs->et[f], rs->M > 2};
    for (int k = 0; k < 3; k++) Ff[k] = Ft[k] = 0.0;
    for (int s = 0; s < M - 1; s++) {
        ax.d0 = rs->d0[f][s];
        E += acl_axial_connector(&ax, x + 3 * s, x + 3 * (s + 1), fb, NULL);
        if (s == 0)
            for (int k = 0; k < 3; k++) Ff[k] -= fb[k];
        if (s == M - 2)
            for (int k = 0; k < 3; k++) Ft[k] += fb[k];
    }
    for (int j = 1; j < M - 1; j++) {
        E += acl_bending_connector(rs->kb[f][j], rs->phi0[f][j], x + 3 * (j - 1), x + 3 * j, x + 3 * (j + 1), g, NULL);
        if (j == 1)
            for (int k = 0; k < 3; k++) Ff[k] -= g[k];
        if (j == M - 2)
            for (int k = 0; k < 3; k++) Ft[k] -= g[6 + k];
    }
    return E;
}

/* The test ligament: 5 curved fibers between an elliptic femoral footprint
 * and a tibial one, with different bulges and reference strains (negative:
 * slack at acquisition). */
static const double MIXED[NF] = {0.03, -0.02, 0.0, 0.05, -0.04};
static const double TAUT[NF] = {0.06, 0.07, 0.05, 0.08, 0.06};

static Spec *curved_specimen(const double e0[NF])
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
static void trajectory_pose(int k, double P[12])
{
    const double axis[3] = {1.0, 0.15, 0.05}, c[3] = {0.0, 0.01, 0.036};
    double t[3] = {0.0002 * k, -0.0001 * k, 0.00025 * k};
    pose_about(axis, -0.04 * k, c, t, P);
}

typedef struct {
    double force[NF], length[NF], chord[NF], strain[NF];
    double tibiaF[3], tibiaM[3], femurF[3], lig, area[3], volume, energy, residual;
} Snap;

static void snap(const AclModel *m, Snap *s)
{
    const AclOutputs *o = acl_model_outputs(m);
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
/* 6. Rigid-motion invariance; 7. balance; 8. energy, along a trajectory */

/* mixed: some fibers slack somewhere along the trajectory (must be seen);
 * otherwise all fibers must stay taut (> 0.1 N) */
static void test_trajectory_and_invariance(const char *label, const double e0[NF], int mixed)
{
    Spec *sp = curved_specimen(e0);
    double G[12];
    const double gaxis[3] = {-0.4, 0.8, 0.3}, gc[3] = {0, 0, 0}, gt[3] = {0.05, -0.12, 0.3};
    pose_about(gaxis, 2.1, gc, gt, G);
    Spec *sg = spec_transformed(sp, G);

    AclParams p;
    acl_params_default(&p);
    p.particlesPerFiber = MK;
    /* invariance to 1e-8 relative of forces down to ~1e-2 N: converge the
     * knot residuals to 1e-10 N (the slack fibers' knots have stiffnesses
     * ~ kb / l^2 ~ 300 N/m, so a 1e-10 N residual moves them ~3e-13 m) */
    p.tolerance = 1e-10;

    RestState rs;
    int haveRest = rest_state(sp, &p, &rs) == 0;

    double P[12], PG[12];
    trajectory_pose(0, P);
    pose_compose(G, P, PG);
    snprintf(g_ctx, sizeof g_ctx, "trajectory (%s): create", label);
    AclModel *m = create(sp, &p, P), *mg = create(sg, &p, PG);
    if (m && mg) {
        int sawSlack = 0, sawTaut = 0;
        double minForce = INFINITY, worstBalance = 0.0, worstMoment = 0.0, worstResidual = 0.0;
        for (int k = 0; k < 10; k++) {
            snprintf(g_ctx, sizeof g_ctx, "trajectory (%s), pose %d", label, k);
            if (k > 0) {
                trajectory_pose(k, P);
                pose_compose(G, P, PG);
                if (step(m, P, 0.0) || step(mg, PG, 0.0)) break;
            }
            const AclOutputs *o = acl_model_outputs(m);
            Snap a, b;
            snap(m, &a);
            snap(mg, &b);

            /* invariance: scalars equal, vectors rotated by G.R.  A force is
             * determined to the accumulated knot residuals, <= (M-2) tolerance
             * (1.8e-9 N here): that is the floor for fibers carrying ~0 N
             * (1e-12 N would need a tolerance below the accepted minimum). */
            double fs = fmax(a.lig, 1e-3); /* force scale */
            double f0 = (MK - 2) * p.tolerance;
            for (int f = 0; f < NF; f++) {
                CHECK_CLOSE(b.force[f], a.force[f], 1e-8, f0);
                CHECK_CLOSE(b.length[f], a.length[f], 1e-8, 0.0);
                CHECK_CLOSE(b.chord[f], a.chord[f], 1e-8, 0.0);
                CHECK_CLOSE(b.strain[f], a.strain[f], 1e-8, 1e-12);
                if (a.force[f] < 0.01 * fs) sawSlack = 1;
                minForce = fmin(minForce, a.force[f]);
                if (a.strain[f] > 0.005) sawTaut = 1;
            }
            CHECK_CLOSE(b.lig, a.lig, 1e-8, f0);
            CHECK_CLOSE(b.energy, a.energy, 1e-8, 0.0);
            /* Areas, volume and shapes depend on where the knots are, not
             * only on the forces.  A slack (bent) fiber can rotate about its
             * chord at no cost in energy (the bending law sees only angles),
             * so its position along that zero-energy mode is fixed only by
             * the minimizer's path: rounding differences are amplified by
             * the (singular) Newton matrix.  With a frame-independent path
             * the amplified rounding was measured at <= 1.05e-8 of the areas
             * and 2.1e-10 m on the knots of a fiber at the slack/taut
             * transition, hence 1e-7 (and 1e-7 L on the knots) with slack
             * fibers; taut fibers have no such mode: 1e-8 (1e-9 L).  These
             * checks fail, by ~1e-4, when the minimizer's path depends on the
             * frame (see the report: the LM shift is scaled by the largest
             * diagonal entry of the Newton matrix, which is not rotation
             * invariant, and the secant predictor extrapolates a rounding-size
             * previous insertion displacement with factor 2). */
            double gtol = mixed ? 1e-7 : 1e-8, ktol = (mixed ? 1e-7 : 1e-9) * 0.03;
            CHECK_CLOSE(b.volume, a.volume, gtol, 0.0);
            for (int i = 0; i < 3; i++) CHECK_CLOSE(b.area[i], a.area[i], gtol, 0.0);
            /* the knots and the shape output themselves: G x_a = x_b */
            for (int f = 0; f < NF; f++) {
                const double *xa = acl_model_knots(m, f), *xb = acl_model_knots(mg, f);
                double w = 0.0, ws = 0.0;
                for (int j = 0; j < MK; j++) {
                    double gx[3];
                    pose_apply(G, xa + 3 * j, gx);
                    w = fmax(w, dist3(gx, xb + 3 * j));
                }
                for (int j = 0; j < ACL_SHAPE_POINTS; j++) {
                    double gx[3];
                    const double *sa = o->fiberShape + 3 * ((size_t)f * ACL_SHAPE_POINTS + (size_t)j);
                    const double *sb = acl_model_outputs(mg)->fiberShape + 3 * ((size_t)f * ACL_SHAPE_POINTS + (size_t)j);
                    pose_apply(G, sa, gx);
                    ws = fmax(ws, dist3(gx, sb));
                }
                CHECK(w <= ktol, "fiber %d (force %.3g N): knots differ by up to %.3g m between the frames", f,
                      a.force[f], w);
                CHECK(ws <= ktol, "fiber %d (force %.3g N): fiberShape differs by up to %.3g m between the frames", f,
                      a.force[f], ws);
            }
            double RF[3], RM[3], RFf[3];
            mat_vec(G + 3, a.tibiaF, RF);
            mat_vec(G + 3, a.tibiaM, RM);
            mat_vec(G + 3, a.femurF, RFf);
            for (int i = 0; i < 3; i++) {
                CHECK_CLOSE(b.tibiaF[i], RF[i], 0.0, 1e-8 * a.lig + f0);
                CHECK_CLOSE(b.femurF[i], RFf[i], 0.0, 1e-8 * a.lig + f0);
                CHECK_CLOSE(b.tibiaM[i], RM[i], 0.0, 1e-8 * norm3(a.tibiaM) + 1e-14);
            }

            /* every quasistatic result meets its tolerance */
            CHECK(a.residual <= p.tolerance && b.residual <= p.tolerance, "residual %.3g / %.3g > tolerance %.3g",
                  a.residual, b.residual, p.tolerance);
            /* a polyline is never shorter than its chord; for a taut, straight
             * fiber they are equal and the sum of M-1 distances rounds */
            for (int f = 0; f < NF; f++)
                CHECK(a.length[f] >= a.chord[f] * (1.0 - MK * EPS), "fiber %d: length %.17g < chord %.17g", f,
                      a.length[f], a.chord[f]);

            /* force balance: the free knots' residual forces are all that
             * femur.F + tibia.F can differ from 0 by (components: <= N (M-2)
             * residual, each free knot contributing at most the residual) */
            double fb = NF * (MK - 2) * a.residual + 64 * EPS * a.lig;
            for (int i = 0; i < 3; i++) {
                CHECK(fabs(a.femurF[i] + a.tibiaF[i]) <= fb, "femur.F + tibia.F = %.3g (bound %.3g, N tol %.3g)",
                      a.femurF[i] + a.tibiaF[i], fb, NF * p.tolerance);
                worstBalance = fmax(worstBalance, fabs(a.femurF[i] + a.tibiaF[i]));
            }
            worstResidual = fmax(worstResidual, fmax(a.residual, b.residual));

            if (haveRest) {
                /* energy and insertion forces recomputed from the knots */
                double E = 0.0, Ft[3] = {0, 0, 0}, Mt[3] = {0, 0, 0}, Mf[3] = {0, 0, 0}, Ffs[3] = {0, 0, 0};
                double momScale = 0.0;
                for (int f = 0; f < NF; f++) {
                    const double *x = acl_model_knots(m, f);
                    double ff[3], ft[3], arm[3], mo[3];
                    E += recompute_fiber(&rs, x, f, ff, ft);
                    /* the last axial connector's tension */
                    AclAxial ax = {p.axialLaw, rs.lambda[f], rs.d0[f][MK - 2], rs.et[f], MK > 2};
                    double e, t, dfdd;
                    acl_axial_eval(&ax, dist3(x + 3 * (MK - 1), x + 3 * (MK - 2)), &e, &t, &dfdd);
                    CHECK_CLOSE(o->fiberForce[f], t, 1e-12, 1e-14 * fs);
                    /* moments about the tibia origin r = P[0..2] */
                    for (int i = 0; i < 3; i++) arm[i] = x[3 * (MK - 1) + i] - P[i];
                    cross3(arm, ft, mo);
                    for (int i = 0; i < 3; i++) Mt[i] += mo[i], Ft[i] += ft[i], Ffs[i] += ff[i];
                    momScale = fmax(momScale, norm3(arm) * norm3(ft));
                    for (int i = 0; i < 3; i++) arm[i] = x[i] - P[i];
                    cross3(arm, ff, mo);
                    for (int i = 0; i < 3; i++) Mf[i] += mo[i];
                    momScale = fmax(momScale, norm3(arm) * norm3(ff));
                    double len = 0.0;
                    for (int j = 0; j < MK - 1; j++) len += dist3(x + 3 * j, x + 3 * (j + 1));
                    CHECK_CLOSE(o->fiberLength[f], len, 1e-13, 0.0);
                    CHECK_CLOSE(o->fiberChord[f], dist3(x, x + 3 * (MK - 1)), 1e-13, 0.0);
                }
                CHECK_CLOSE(o->energy, E, 1e-12, 1e-18);
                for (int i = 0; i < 3; i++) {
                    CHECK_CLOSE(o->tibiaF[i], Ft[i], 1e-12, 1e-12 * fs);
                    CHECK_CLOSE(o->femurF[i], Ffs[i], 1e-12, 1e-12 * fs);
                    CHECK_CLOSE(o->tibiaM[i], Mt[i], 1e-12, 1e-12 * momScale);
                }
                /* moment balance about r: sum (x_fem - r) x F_fem + tibia.M = 0,
                 * up to the moment of the free knots' residuals */
                double armMax = 0.0;
                for (int f = 0; f < NF; f++)
                    for (int j = 0; j < MK; j++) armMax = fmax(armMax, dist3(acl_model_knots(m, f) + 3 * j, P));
                double mb = NF * (MK - 2) * sqrt(3.0) * a.residual * armMax + 64 * EPS * momScale;
                for (int i = 0; i < 3; i++) {
                    CHECK(fabs(Mf[i] + o->tibiaM[i]) <= mb, "moment balance: %.3g N m (bound %.3g)", Mf[i] + o->tibiaM[i], mb);
                    worstMoment = fmax(worstMoment, fabs(Mf[i] + o->tibiaM[i]));
                }
            }
        }
        printf("  trajectory (%s): largest residual %.3g N (tolerance %.3g N); |femur.F + tibia.F| <= %.3g N "
               "(N tolerance = %.3g N); moment balance <= %.3g N m\n",
               label, worstResidual, p.tolerance, worstBalance, NF * p.tolerance, worstMoment);
        snprintf(g_ctx, sizeof g_ctx, "trajectory (%s)", label);
        if (mixed) CHECK(sawSlack && sawTaut, "the trajectory should have slack (%d) and taut (%d) fibers", sawSlack, sawTaut);
        else CHECK(minForce > 0.1, "a fiber is not taut: %.3g N", minForce);
    }
    acl_model_free(m);
    acl_model_free(mg);
    free(sp);
    free(sg);
}

/* ------------------------------------------------------------------ */
/* 10. Rest lengths at any resolution; per-fiber stiffness; stiffnessScale */

/* Length of the natural cubic spline through n points with cumulative chord
 * parameter (spline.h's definition), computed here independently of
 * spline.c: second derivatives from the tridiagonal system, the speed
 * |x'(t)| integrated by composite Simpson (error ~1e-15 relative here). */
static double spline_length_here(const double *pts, int n)
{
    double t[MAXPTS], h[MAXPTS], Mk[3][MAXPTS], c[MAXPTS], d[3][MAXPTS];
    t[0] = 0.0;
    for (int i = 0; i + 1 < n; i++) h[i] = dist3(pts + 3 * i, pts + 3 * (i + 1)), t[i + 1] = t[i] + h[i];
    for (int k = 0; k < 3; k++) {
        /* Thomas algorithm on the interior unknowns 1..n-2, M_0 = M_{n-1} = 0 */
        Mk[k][0] = Mk[k][n - 1] = 0.0;
        for (int i = 1; i + 1 < n; i++) {
            double a = h[i - 1], b = 2.0 * (h[i - 1] + h[i]), cc = h[i];
            double r = 6.0 * ((pts[3 * (i + 1) + k] - pts[3 * i + k]) / h[i] - (pts[3 * i + k] - pts[3 * (i - 1) + k]) / h[i - 1]);
            if (i > 1) b -= a * c[i - 1], r -= a * d[k][i - 1];
            c[i] = cc / b;
            d[k][i] = r / b;
        }
        for (int i = n - 2; i >= 1; i--) Mk[k][i] = d[k][i] - (i + 1 < n - 1 ? c[i] * Mk[k][i + 1] : 0.0);
    }
    double L = 0.0;
    const int S = 2000; /* Simpson panels per spline piece */
    for (int i = 0; i + 1 < n; i++) {
        double sum = 0.0;
        for (int q = 0; q <= 2 * S; q++) {
            double u = h[i] * q / (2.0 * S), v = h[i] - u, dx[3];
            for (int k = 0; k < 3; k++)
                dx[k] = -Mk[k][i] * v * v / (2.0 * h[i]) + Mk[k][i + 1] * u * u / (2.0 * h[i]) +
                        (pts[3 * (i + 1) + k] - pts[3 * i + k]) / h[i] - (Mk[k][i + 1] - Mk[k][i]) * h[i] / 6.0;
            sum += (q == 0 || q == 2 * S ? 1.0 : (q % 2 ? 4.0 : 2.0)) * norm3(dx);
        }
        L += sum * h[i] / (6.0 * S);
    }
    return L;
}

/* A fiber's rest length is its digitized curve's length / (1 + refStrain)
 * whatever particlesPerFiber: the model's rest length, fiberLength / (1 +
 * fiberStrain), is the same at 2, 5 and 20 knots and equals the spline's
 * length (computed here) over 1 + refStrain.  The resampled polygon is
 * shorter than the spline, so a curved fiber with refStrain 0 is (slightly)
 * compressed at the acquisition pose; with 2 knots it is the straight strand
 * between the insertions, whose force is then EA (chord - L0) / L0 exactly
 * (linear law), EA = stiffness L0 / N. */
static void test_rest_length_resolution(void)
{
    Spec *sp = curved_specimen(MIXED);
    const int Ms[3] = {2, 5, 20};
    double rest[3][NF];
    for (int im = 0; im < 3; im++) {
        snprintf(g_ctx, sizeof g_ctx, "rest length, M = %d", Ms[im]);
        AclParams p;
        acl_params_default(&p);
        p.particlesPerFiber = Ms[im];
        p.tolerance = 1e-9;
        AclModel *m = create(sp, &p, sp->s.acquisitionPose);
        if (!m) {
            for (int f = 0; f < NF; f++) rest[im][f] = NAN;
            continue;
        }
        const AclOutputs *o = acl_model_outputs(m);
        for (int f = 0; f < NF; f++) {
            const AclFiberData *fd = &sp->f[f];
            double S = spline_length_here(fd->points, fd->nPoints), L0 = S / (1.0 + fd->refStrain);
            /* spline.c's length: quadrature to ~1e-13 relative */
            CHECK_CLOSE(acl_spline_length(fd->points, fd->nPoints), S, 1e-12, 0.0);
            rest[im][f] = o->fiberLength[f] / (1.0 + o->fiberStrain[f]);
            CHECK_CLOSE(rest[im][f], L0, 1e-12, 0.0);
            CHECK_CLOSE(o->fiberStiffness[f], p.stiffness * L0 / NF, 1e-12, 0.0);
            /* the resampled polygon is shorter than the spline */
            double x[3 * MK], poly = 0.0;
            if (acl_spline_resample(fd->points, fd->nPoints, Ms[im], x) == 0)
                for (int j = 0; j + 1 < Ms[im]; j++) poly += dist3(x + 3 * j, x + 3 * (j + 1));
            CHECK(poly < S * (1.0 - 1e-6), "fiber %d: polygon %.17g not shorter than the spline %.17g", f, poly, S);
            if (Ms[im] == 2) {
                const double *y = acl_model_knots(m, f);
                double chord = dist3(y, y + 3), ea = p.stiffness * L0 / NF;
                CHECK_CLOSE(chord, poly, 1e-15, 0.0); /* no free knot: the insertions */
                CHECK_CLOSE(o->fiberStrain[f], chord / L0 - 1.0, 1e-12, 1e-15);
                CHECK_CLOSE(o->fiberForce[f], ea * (chord - L0) / L0, 1e-12, 1e-12 * ea * 1e-3);
            }
        }
        acl_model_free(m);
    }
    snprintf(g_ctx, sizeof g_ctx, "rest length independent of particlesPerFiber");
    for (int f = 0; f < NF; f++) {
        CHECK_CLOSE(rest[1][f], rest[0][f], 1e-14, 0.0);
        CHECK_CLOSE(rest[2][f], rest[0][f], 1e-14, 0.0);
    }
    free(sp);
}

/* Per-fiber properties (AclFiberData.given): a fiber's EA is its specimen
 * stiffness, or else the whole-ligament stiffness L0 / N; every segment has
 * lambda d0 = EA, so a fiber's tension is EA times its strain whatever its
 * knot count: checked with 2 knots on curved fibers (the straight strand
 * between the insertions: F = EA e, e = chord / L0 - 1, placed here from the
 * pose) for the linear law and Blankevoort's closed form with each fiber's
 * transition strain, and with 2, 5 and 20 knots on a straight fiber pulled
 * along its axis (M - 1 equal springs of stiffness EA / d0 in series). */
static Spec *per_fiber_specimen(void)
{
    Spec *sp = curved_specimen(TAUT);
    sp->f[0].given = ACL_FIBER_STIFFNESS, sp->f[0].stiffness = 820.0;
    sp->f[1].given = ACL_FIBER_STIFFNESS | ACL_FIBER_TRANSITION_STRAIN, sp->f[1].stiffness = 1500.0;
    sp->f[1].transitionStrain = 0.03;
    sp->f[3].given = ACL_FIBER_TRANSITION_STRAIN, sp->f[3].transitionStrain = 0.1;
    sp->f[4].given = ACL_FIBER_STIFFNESS | ACL_FIBER_DAMPING, sp->f[4].stiffness = 2.5e4, sp->f[4].damping = 3.0;
    /* fiber 2 has none: the whole-ligament parameters */
    return sp;
}

/* The expected 2-knot tension and energy of fiber f at pose P (acquisition
 * pose identity): strain of the chord from the femoral insertion to the
 * posed tibial one. */
static void two_knot_expected(const Spec *sp, const AclParams *p, int f, const double P[12], double *F,
                              double *E, double *EA)
{
    const AclFiberData *fd = &sp->f[f];
    double L0 = spline_length_here(fd->points, fd->nPoints) / (1.0 + fd->refStrain), tib[3];
    double ea = p->stiffnessScale * (fd->given & ACL_FIBER_STIFFNESS ? fd->stiffness : p->stiffness * L0 / sp->s.nFibers);
    double et = fd->given & ACL_FIBER_TRANSITION_STRAIN ? fd->transitionStrain : p->transitionStrain;
    pose_apply(P, fd->points + 3 * (fd->nPoints - 1), tib);
    double e = dist3(fd->points, tib) / L0 - 1.0;
    if (p->axialLaw == ACL_AXIAL_LINEAR) {
        *F = ea * e;
        *E = 0.5 * ea * L0 * e * e;
    } else if (e <= 0.0) { /* a single segment cannot buckle: nothing in compression */
        *F = *E = 0.0;
    } else if (e < et) {
        *F = ea * e * e / (2.0 * et);
        *E = L0 * ea * e * e * e / (6.0 * et);
    } else {
        *F = ea * (e - 0.5 * et);
        *E = L0 * ea * (et * et / 24.0 + 0.5 * (e - 0.5 * et) * (e - 0.5 * et));
    }
    *EA = ea;
}

static void test_per_fiber_stiffness(void)
{
    Spec *sp = per_fiber_specimen();
    for (int law = ACL_AXIAL_LINEAR; law <= ACL_AXIAL_BLANKEVOORT; law++) {
        AclParams p;
        acl_params_default(&p);
        p.particlesPerFiber = 2;
        p.axialLaw = law;
        int regimes[3] = {0, 0, 0}; /* compressed, toe, linear (Blankevoort) */
        AclModel *m = NULL;
        for (int k = 0; k < 8; k++) {
            snprintf(g_ctx, sizeof g_ctx, "per-fiber stiffness, 2 knots, %s, pose %d",
                     law == ACL_AXIAL_LINEAR ? "linear" : "Blankevoort", k);
            /* from 1.5 mm closer to 3.5 mm farther along the fibers' mean direction */
            double P[12];
            trajectory_pose(k, P);
            P[2] += 0.0005 * (k - 3);
            if (k == 0) m = create(sp, &p, P);
            else if (m && step(m, P, 0.0)) break;
            if (!m) break;
            const AclOutputs *o = acl_model_outputs(m);
            double Etot = 0.0, fs = 0.0;
            for (int f = 0; f < NF; f++) {
                double F, E, EA;
                two_knot_expected(sp, &p, f, P, &F, &E, &EA);
                CHECK_CLOSE(o->fiberStiffness[f], EA, 1e-12, 0.0);
                CHECK_CLOSE(o->fiberForce[f], F, 1e-10, 1e-12 * EA);
                Etot += E;
                fs = fmax(fs, EA);
                double et = sp->f[f].given & ACL_FIBER_TRANSITION_STRAIN ? sp->f[f].transitionStrain : p.transitionStrain;
                double e = o->fiberStrain[f];
                regimes[e <= 0.0 ? 0 : e < et ? 1 : 2]++;
            }
            CHECK_CLOSE(o->energy, Etot, 1e-10, 1e-15 * fs);
        }
        snprintf(g_ctx, sizeof g_ctx, "per-fiber stiffness, 2 knots, %s", law == ACL_AXIAL_LINEAR ? "linear" : "Blankevoort");
        CHECK(regimes[0] > 0 && regimes[1] > 0 && regimes[2] > 0,
              "the poses should give compressed (%d), toe (%d) and linear (%d) strains", regimes[0], regimes[1],
              regimes[2]);
        if (m) {
            const AclOutputs *o = acl_model_outputs(m);
            CHECK(o->fiberStiffness[0] == 820.0 && o->fiberStiffness[1] == 1500.0 && o->fiberStiffness[4] == 2.5e4,
                  "given stiffnesses: %.17g %.17g %.17g", o->fiberStiffness[0], o->fiberStiffness[1], o->fiberStiffness[4]);
        }
        acl_model_free(m);
    }

    /* a straight fiber of given stiffness pulled by delta: F = EA delta / L0
     * at any number of knots (uneven digitized points, equal segments) */
    const double a[3] = {0.001, 0.002, -0.001}, L0 = 0.03, delta = 0.0007, EA = 820.0, e0 = 0.02;
    double u[3] = {0.3, -0.1, 1.0};
    unit3(u);
    const int Ms[3] = {2, 5, 20};
    for (int im = 0; im < 3; im++) {
        snprintf(g_ctx, sizeof g_ctx, "per-fiber stiffness, straight fiber, M = %d", Ms[im]);
        Spec *s1 = spec_new(1);
        double pts[3 * MAXPTS];
        straight_points(a, u, L0, 5, pts);
        spec_points(s1, 0, pts, 5, e0);
        s1->f[0].given = ACL_FIBER_STIFFNESS;
        s1->f[0].stiffness = EA;
        AclParams p;
        acl_params_default(&p);
        p.particlesPerFiber = Ms[im];
        p.stiffness = 1e6; /* not this fiber's */
        p.tolerance = 1e-10;
        double pose[12];
        pose_identity(pose);
        for (int k = 0; k < 3; k++) pose[k] = delta * u[k];
        AclModel *m = create(s1, &p, pose);
        if (m) {
            const AclOutputs *o = acl_model_outputs(m);
            double rest = L0 / (1.0 + e0), e = (L0 + delta) / rest - 1.0;
            CHECK_CLOSE(o->fiberStiffness[0], EA, 0.0, 0.0);
            CHECK_CLOSE(o->fiberStrain[0], e, 1e-12, 0.0);
            CHECK_CLOSE(o->fiberForce[0], EA * e, 1e-10, 0.0);
            CHECK_CLOSE(o->ligamentForce, EA * e, 1e-10, 0.0);
            CHECK_CLOSE(o->energy, 0.5 * EA * rest * e * e, 1e-10, 0.0);
            acl_model_free(m);
        }
        free(s1);
    }
    free(sp);
}

/* acl_model_set_stiffness_scale: every fiber's EA, the fiberStiffness output
 * and (2 knots, at a fixed pose) every tension scale with it linearly from
 * the next step on; a value outside (0, 1e3] is refused with a message and
 * changes nothing. */
static void test_stiffness_scale(void)
{
    Spec *sp = per_fiber_specimen();
    for (int law = ACL_AXIAL_LINEAR; law <= ACL_AXIAL_BLANKEVOORT; law++) {
        const char *ln = law == ACL_AXIAL_LINEAR ? "linear" : "Blankevoort";
        snprintf(g_ctx, sizeof g_ctx, "stiffnessScale, %s", ln);
        AclParams p;
        acl_params_default(&p);
        p.particlesPerFiber = 2;
        p.axialLaw = law;
        double P[12];
        trajectory_pose(5, P);
        P[2] += 0.001; /* every fiber taut */
        AclModel *m = create(sp, &p, P);
        if (!m) continue;
        const AclOutputs *o = acl_model_outputs(m);
        double F1[NF], K1[NF], E1 = o->energy, L1 = o->ligamentForce;
        for (int f = 0; f < NF; f++) {
            F1[f] = o->fiberForce[f], K1[f] = o->fiberStiffness[f];
            CHECK(F1[f] > 0.1, "fiber %d not taut: %.3g N", f, F1[f]);
        }
        char err[512];
        const double scales[] = {0.5, 2.5, 1e3, 1e-6, 1.0};
        for (size_t i = 0; i < sizeof scales / sizeof scales[0]; i++) {
            double sc = scales[i];
            snprintf(g_ctx, sizeof g_ctx, "stiffnessScale %g, %s", sc, ln);
            err[0] = '\0';
            CHECK(acl_model_set_stiffness_scale(m, sc, err, sizeof err) == 0, "refused: %s", err);
            CHECK(acl_model_params(m)->stiffnessScale == sc, "params say %g", acl_model_params(m)->stiffnessScale);
            if (step(m, P, 0.0)) continue;
            for (int f = 0; f < NF; f++) {
                CHECK_CLOSE(o->fiberStiffness[f], sc * K1[f], 1e-15, 0.0);
                CHECK_CLOSE(o->fiberForce[f], sc * F1[f], 1e-13, 0.0);
                double F, E, EA;
                AclParams ps = p;
                ps.stiffnessScale = sc;
                two_knot_expected(sp, &ps, f, P, &F, &E, &EA);
                CHECK_CLOSE(o->fiberForce[f], F, 1e-10, 0.0);
            }
            CHECK_CLOSE(o->energy, sc * E1, 1e-13, 0.0);
            CHECK_CLOSE(o->ligamentForce, sc * L1, 1e-13, 0.0);
        }
        /* refused: nothing changes, at once or at the next step */
        const double bad[] = {0.0, -1.0, nextafter(1e3, INFINITY), 1e4, NAN, INFINITY, -INFINITY};
        CHECK(acl_model_set_stiffness_scale(m, 2.0, err, sizeof err) == 0 && step(m, P, 0.0) == 0, "scale 2: %s", err);
        double F2[NF], K2[NF];
        for (int f = 0; f < NF; f++) F2[f] = o->fiberForce[f], K2[f] = o->fiberStiffness[f];
        for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
            snprintf(g_ctx, sizeof g_ctx, "stiffnessScale %.17g refused, %s", bad[i], ln);
            err[0] = '\0';
            CHECK(acl_model_set_stiffness_scale(m, bad[i], err, sizeof err) != 0, "accepted");
            CHECK(strstr(err, "stiffnessScale") != NULL, "message '%s'", err);
            CHECK(acl_model_params(m)->stiffnessScale == 2.0, "params say %g", acl_model_params(m)->stiffnessScale);
            for (int f = 0; f < NF; f++)
                CHECK(o->fiberStiffness[f] == K2[f], "fiber %d: fiberStiffness %.17g, was %.17g", f,
                      o->fiberStiffness[f], K2[f]);
            if (step(m, P, 0.0)) continue;
            for (int f = 0; f < NF; f++)
                CHECK(o->fiberForce[f] == F2[f] && o->fiberStiffness[f] == K2[f],
                      "fiber %d: force %.17g (was %.17g), stiffness %.17g (was %.17g)", f, o->fiberForce[f], F2[f],
                      o->fiberStiffness[f], K2[f]);
        }
        acl_model_free(m);
    }
    free(sp);
}

/* ------------------------------------------------------------------ */
/* 9. Backward Euler solver: dissipation, relaxation, slow motion */

static double kinetic(const AclModel *m, const double *prev, double h, double massKnot)
{
    const int N = acl_model_fiber_count(m), M = acl_model_knot_count(m);
    double K = 0.0;
    for (int f = 0; f < N; f++) {
        const double *x = acl_model_knots(m, f), *x0 = prev + 3 * (size_t)f * (size_t)M;
        for (int j = 1; j < M - 1; j++)
            for (int k = 0; k < 3; k++) {
                double v = (x[3 * j + k] - x0[3 * j + k]) / h;
                K += 0.5 * massKnot * v * v;
            }
    }
    return K;
}

static void copy_knots(const AclModel *m, double *out)
{
    const int N = acl_model_fiber_count(m), M = acl_model_knot_count(m);
    for (int f = 0; f < N; f++) memcpy(out + 3 * (size_t)f * (size_t)M, acl_model_knots(m, f), 3 * (size_t)M * sizeof(double));
}

static void test_backward_euler(void)
{
    Spec *sp = curved_specimen(MIXED);
    AclParams p;
    acl_params_default(&p);
    p.particlesPerFiber = MK;
    p.solver = ACL_SOLVER_BACKWARD_EULER;
    p.tolerance = 1e-9;
    const double h = p.maxStep; /* one internal step per call: the knot FD is the solver's velocity */
    double P0[12], P1[12];
    trajectory_pose(2, P0);
    trajectory_pose(6, P1); /* sudden change of ~1 mm and 0.16 rad */

    snprintf(g_ctx, sizeof g_ctx, "backward Euler: sudden pose change");
    AclModel *m = create(sp, &p, P0);
    AclParams pq = p;
    pq.solver = ACL_SOLVER_QUASISTATIC;
    AclModel *q = create(sp, &pq, P1);
    double *prev = malloc(sizeof(double) * 3 * NF * MK);
    if (!prev) abort();
    if (m && q) {
        const AclOutputs *o = acl_model_outputs(m);
        double massKnot = p.mass / (NF * (MK - 2));
        copy_knots(m, prev);
        int ok = step(m, P1, h) == 0;
        double Eprev = o->energy + kinetic(m, prev, h, massKnot), E0 = Eprev, worstRise = 0.0;
        int n = 0;
        for (; ok && n < 1000; n++) {
            copy_knots(m, prev);
            if (step(m, P1, h)) break;
            double K = kinetic(m, prev, h, massKnot), E = o->energy + K;
            /* rounding: the energies are sums of ~200 terms computed to ~eps
             * relative (~1e-14 E); each Newton solve stops at a residual
             * <= tol = 1e-9 N, i.e. knots within ~tol / 1e5 N/m of the exact
             * step, an energy error ~ tol^2 / k ~ 1e-23 J.  1e-12 E0 bounds both. */
            double allowed = 1e-12 * E0;
            worstRise = fmax(worstRise, (E - Eprev) / allowed);
            CHECK(E <= Eprev + allowed, "step %d: mechanical energy rose from %.17g to %.17g J (by %.3g, allowed %.3g)",
                  n + 1, Eprev, E, E - Eprev, allowed);
            Eprev = E;
        }
        printf("  backward Euler, pose held: mechanical energy %.6g J -> %.6g J over %d steps; largest rise %.3g of the "
               "allowed rounding\n", E0, Eprev, n, worstRise);
        CHECK(n == 1000, "stopped after %d steps", n);
        CHECK(Eprev < 0.999 * E0, "no dissipation: %.6g -> %.6g J", E0, Eprev);
        /* after 1 s held, the state is the quasistatic equilibrium */
        const AclOutputs *oq = acl_model_outputs(q);
        for (int f = 0; f < NF; f++) CHECK_CLOSE(o->fiberForce[f], oq->fiberForce[f], 1e-3, 1e-6 * oq->ligamentForce);
        CHECK_CLOSE(o->ligamentForce, oq->ligamentForce, 1e-3, 0.0);
        CHECK_CLOSE(o->energy, oq->energy, 1e-3, 0.0);
    }
    acl_model_free(m);
    acl_model_free(q);
    free(prev);

    /* A slow motion follows the quasistatic equilibria.  Poses 0 -> 3 of the
     * trajectory at T seconds per pose.  The lag behind equilibrium is
     * ~ velocity x relaxation time (bending damping / bending stiffness =
     * 0.01 s, and the inter-fiber viscosity dragging the slack fibers), so
     * the error must shrink ~ 1/T: check T = 10 s and T = 50 s (5x slower:
     * the error must drop by > 3x) and that at T = 50 s the forces are
     * within 1e-3 of the quasistatic ones.  Backward Euler reproduces the lag
     * of a ramp independently of its step, so internal steps of 0.1 s suffice. */
    double errLig[2] = {0, 0}, errFib[2] = {0, 0};
    for (int run = 0; run < 2; run++) {
        double T = run == 0 ? 10.0 : 50.0;
        AclParams ps = p;
        ps.maxStep = 0.1;
        double P[12];
        trajectory_pose(0, P);
        snprintf(g_ctx, sizeof g_ctx, "backward Euler: slow motion, %g s per pose", T);
        m = create(sp, &ps, P);
        q = create(sp, &pq, P);
        if (m && q) {
            const AclOutputs *o = acl_model_outputs(m), *oq = acl_model_outputs(q);
            for (int k = 1; k <= 3; k++) {
                int failed = 0;
                for (int i = 1; i <= 20 && !failed; i++) {
                    double Pi[12], w = i / 20.0, axis[3] = {1.0, 0.15, 0.05}, c[3] = {0.0, 0.01, 0.036};
                    double t[3] = {0.0002 * (k - 1 + w), -0.0001 * (k - 1 + w), 0.00025 * (k - 1 + w)};
                    pose_about(axis, -0.04 * (k - 1 + w), c, t, Pi); /* = trajectory_pose(k) at w = 1 */
                    failed = step(m, Pi, T / 20);
                }
                trajectory_pose(k, P);
                if (failed || step(q, P, 0.0)) break;
                errLig[run] = fmax(errLig[run], fabs(o->ligamentForce - oq->ligamentForce) / oq->ligamentForce);
                for (int f = 0; f < NF; f++)
                    errFib[run] = fmax(errFib[run], fabs(o->fiberForce[f] - oq->fiberForce[f]) / oq->ligamentForce);
                if (run == 1) {
                    snprintf(g_ctx, sizeof g_ctx, "backward Euler: slow motion, %g s per pose, pose %d", T, k);
                    CHECK_CLOSE(o->ligamentForce, oq->ligamentForce, 1e-3, 0.0);
                    for (int f = 0; f < NF; f++)
                        CHECK_CLOSE(o->fiberForce[f], oq->fiberForce[f], 1e-3, 1e-3 * oq->ligamentForce);
                }
            }
        }
        acl_model_free(m);
        acl_model_free(q);
        m = q = NULL;
    }
    snprintf(g_ctx, sizeof g_ctx, "backward Euler: slow motion, convergence");
    printf("  backward Euler slow motion: max |F - F_qs| / |F_qs|: ligament %.3g (10 s/pose) -> %.3g (50 s/pose), "
           "fibers %.3g -> %.3g of the ligament force\n", errLig[0], errLig[1], errFib[0], errFib[1]);
    CHECK(errLig[1] < errLig[0] / 3.0, "ligament force error %.3g -> %.3g: not ~1/T", errLig[0], errLig[1]);
    CHECK(errFib[1] < errFib[0] / 3.0, "fiber force error %.3g -> %.3g: not ~1/T", errFib[0], errFib[1]);
    acl_model_free(m);
    acl_model_free(q);
    free(sp);
}

/* One free knot (M = 3, N = 1) moving along a straight taut fiber is a
 * linear oscillator m x'' + c x' + k x = 0 with m = mass, k = 2 lambda =
 * 4 stiffness, c = 2 mu = 4 damping.  Backward Euler maps it exactly to
 * x_n = Re(A z^n), z = 1 / (1 - h s), s a root of m s^2 + c s + k = 0, so
 * the samples satisfy x_{n+1} = 2 Re(z) x_n - |z|^2 x_{n-1}.  The two
 * coefficients, fitted by least squares to the knot positions, pin the
 * knot mass, the stiffness, the damping and the integrator.  The output
 * tension includes the viscous part: f = lambda (d - d0) + mu d', with
 * d' the backward Euler velocity (d_n - d_{n-1}) / h. */
static void test_oscillator(void)
{
    const double L0 = 0.03, u[3] = {0, 0, 1}, a[3] = {0, 0, 0};
    const double dampings[] = {0.0, 5.0, 40.0};
    for (int id = 0; id < 3; id++) {
        snprintf(g_ctx, sizeof g_ctx, "oscillator, damping %g", dampings[id]);
        Spec *sp = spec_new(1);
        double pts[6];
        straight_points(a, u, L0, 2, pts);
        spec_points(sp, 0, pts, 2, 0.0);
        AclParams p;
        acl_params_default(&p);
        p.particlesPerFiber = 3;
        p.solver = ACL_SOLVER_BACKWARD_EULER;
        p.damping = dampings[id];
        /* the inertial term m/h^2 (x - x0 - h v0), m/h^2 = 3.5e8 N/m, gives
         * the residual a rounding floor ~ 3.5e8 N/m x ulp(0.015 m) ~ 1.2e-9 N;
         * 1e-8 N still fixes the knot to ~3e-17 m (amplitude 1e-4 m) */
        p.tolerance = 1e-8;
        const double h = 1e-5;
        p.maxStep = h;
        double pose[12];
        pose_identity(pose);
        pose[2] = 0.001;
        AclModel *m = create(sp, &p, pose);
        if (!m) {
            free(sp);
            continue;
        }
        const AclOutputs *o = acl_model_outputs(m);
        pose[2] = 0.0012; /* sudden 0.2 mm, then held */
        enum { NS = 400 };
        double x[NS], dprev = 0.0;
        int n = 0, ok = step(m, pose, h) == 0;
        const double lambda = 2.0 * p.stiffness, mu = 2.0 * p.damping, d0 = 0.5 * L0;
        for (; ok && n < NS; n++) {
            const double *k = acl_model_knots(m, 0);
            x[n] = k[5] - 0.5 * (L0 + 0.0012); /* from the new equilibrium */
            double d = k[8] - k[5];
            if (n > 0) {
                double f = lambda * (d - d0) + mu * (d - dprev) / h;
                CHECK_CLOSE(o->fiberForce[0], f, 1e-9, 1e-9 * lambda * 1e-4);
                CHECK_CLOSE(o->tibiaF[2], -o->fiberForce[0], 1e-12, 1e-12 * lambda * 1e-4);
            }
            dprev = d;
            if (step(m, pose, h)) break;
        }
        if (n == NS) {
            /* least squares for x_{n+1} = P x_n - Q x_{n-1} */
            double S11 = 0, S12 = 0, S22 = 0, B1 = 0, B2 = 0;
            for (int i = 1; i + 1 < NS; i++) {
                S11 += x[i] * x[i], S12 += -x[i] * x[i - 1], S22 += x[i - 1] * x[i - 1];
                B1 += x[i] * x[i + 1], B2 += -x[i - 1] * x[i + 1];
            }
            double det = S11 * S22 - S12 * S12, P = (B1 * S22 - B2 * S12) / det, Q = (S11 * B2 - S12 * B1) / det;
            double mk = p.mass, kk = 4.0 * p.stiffness, c = 4.0 * p.damping;
            double re = -c / (2.0 * mk), im = sqrt(4.0 * mk * kk - c * c) / (2.0 * mk); /* underdamped */
            /* z = 1 / (1 - h s) */
            double dr = 1.0 - h * re, di = -h * im, dd = dr * dr + di * di;
            double zr = dr / dd, zi = -di / dd;
            CHECK_CLOSE(P, 2.0 * zr, 1e-7, 0.0);
            CHECK_CLOSE(Q, zr * zr + zi * zi, 1e-7, 0.0);
            /* for scale: a 1 % error in the mass moves P by ~ (omega h)^2 1e-2 ~ 1e-5 */
            double amp = 0.0;
            for (int i = 0; i < NS; i++) amp = fmax(amp, fabs(x[i]));
            CHECK(amp > 0.05e-3, "no oscillation: amplitude %.3g m", amp);
        }
        acl_model_free(m);
        free(sp);
    }
}

/* ------------------------------------------------------------------ */
/* 9b. Bending damping and inter-fiber viscosity: small lateral oscillations */

/* Backward Euler applied to a damped linear oscillator m y'' + c y' + k y = 0,
 *   m (y_{n+1} - 2 y_n + y_{n-1}) / h^2 = -k y_{n+1} - c (y_{n+1} - y_n) / h,
 * is exactly the recurrence y_{n+1} = P y_n - Q y_{n-1} with
 *   Q = 1 / (1 + h c/m + h^2 k/m),  P = (2 + h c/m) Q
 * (the z = 1/(1 - h s) of test_oscillator: P = z1 + z2, Q = z1 z2).  P and Q
 * are fitted by least squares to the samples y_0..y_{n-1}, and the damping
 * and stiffness the model integrated are recovered from them:
 *   c = m/h (P/Q - 2),  k = m/h^2 (1/Q - P/Q + 1). */
static void fit_backward_euler(const double *y, int n, double mass, double h, double *c, double *k)
{
    double S11 = 0, S12 = 0, S22 = 0, B1 = 0, B2 = 0;
    for (int i = 1; i + 1 < n; i++) {
        S11 += y[i] * y[i], S12 += -y[i] * y[i - 1], S22 += y[i - 1] * y[i - 1];
        B1 += y[i] * y[i + 1], B2 += -y[i - 1] * y[i + 1];
    }
    double det = S11 * S22 - S12 * S12, P = (B1 * S22 - B2 * S12) / det, Q = (S11 * B2 - S12 * B1) / det;
    *c = mass / h * (P / Q - 2.0);
    *k = mass / (h * h) * (1.0 / Q - P / Q + 1.0);
}

/* w-rate of the bending connector over knots x0, x1, x2 moving at v0, v1,
 * v2, written out here: w = unit(b) - unit(a), a = x1 - x0, b = x2 - x1,
 * d unit(r) / dr = (I - r^ r^T) / |r|.  Returns in Pa, Pb the two
 * projections divided by the lengths, and the rate in wdot. */
static void bend_rate(const double *x, const double *v, double Pa[9], double Pb[9], double wdot[3])
{
    double a[3], b[3], va[3], vb[3];
    for (int k = 0; k < 3; k++) {
        a[k] = x[3 + k] - x[k], b[k] = x[6 + k] - x[3 + k];
        va[k] = v[3 + k] - v[k], vb[k] = v[6 + k] - v[3 + k];
    }
    double la = norm3(a), lb = norm3(b);
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) {
            Pa[3 * r + c] = ((r == c) - a[r] * a[c] / (la * la)) / la;
            Pb[3 * r + c] = ((r == c) - b[r] * b[c] / (lb * lb)) / lb;
        }
    for (int r = 0; r < 3; r++) {
        wdot[r] = 0.0;
        for (int c = 0; c < 3; c++) wdot[r] += Pb[3 * r + c] * vb[c] - Pa[3 * r + c] * va[c];
    }
}

/* N straight fibers of length L0 on a circle of radius R, parallel to z,
 * with reference strain e0 (so all taut, tension T = lambda (l - d0) in
 * every segment of length l), M knots each; no bending stiffness and no
 * axial damping, so that the only damping is the term under test.  The
 * tibia is moved at once by a rotation of A / R about z and a translation
 * of ~A in the xy plane, and held: the free knots oscillate laterally about
 * the new straight equilibrium.  To first order in the displacement (<= 2A
 * = 2 um on segments l >= 7.5 mm: the neglected terms are ~ (lambda l / T)
 * (2A / l)^2 ~ 1.5e-6 relative, lambda l / T = 1.05 / 0.05) the lateral
 * motion of the knots is linear:
 *   stiffness: (T/l) tridiag(-1, 2, -1) over the free knots (the geometric
 *              stiffness T/l of each segment), per fiber;
 *   bending damping: the dissipation sum_j mub |dw_j/dt|^2 with, at a
 *              straight knot, dw_j/dt = (v_{j+1} - 2 v_j + v_{j-1}) / l
 *              (insertions at rest), mub = bendingDamping / lbar (lbar =
 *              d0, all segments equal): damping (mub / l^2) B^2, B the same
 *              tridiagonal matrix;
 *   inter-fiber viscosity: eta = interFiberViscosity / (M - 2) per link
 *              between knots j of neighbouring fibers: damping eta L, L the
 *              graph Laplacian of the fibers (one link for N = 2, a ring
 *              for N >= 3);
 *   mass: mass / (N (M - 2)) per knot.
 * These matrices commute: the modes sin(p pi j / (M-1)) g_q(f), g_q = 1,
 * cos(2 pi q f / N), sin(2 pi q f / N), are independent oscillators with
 *   k = (T/l) mu_p,  c = (mub / l^2) mu_p^2 + eta lambda_q,
 *   mu_p = 2 - 2 cos(p pi / (M-1)),  lambda_q the Laplacian eigenvalue
 * (0 for the common mode; 2 for N = 2; 2 - 2 cos(2 pi q / N) on a ring).
 * A rigid tibia motion excites q = 0 and q = 1 only.  Each mode's samples
 * are fitted by fit_backward_euler and c, k compared with these.
 *
 * The outputs tibia.F and femur.F are recomputed from the knots: the axial
 * tension and the bending damping force -mub (dw/dx_end)^T dw/dt at the
 * insertion knots (the inter-fiber viscosity acts between free knots only),
 * velocities being the backward Euler ones (x_n - x_{n-1}) / h.
 *
 * Tolerances: c to C_RTOL relative plus C_RTOL of cRef, the case's damping
 * scale (16 mub / l^2 + 4 eta, above every modal value: the absolute part is
 * what bounds the undamped common modes), k to K_RTOL relative.  Measured:
 * c within 1.1e-7 of cRef, k within 1.4e-6 (a strongly overdamped mode, where
 * k is a small part of the fitted 1/Q - P/Q + 1); both errors grow as A^2
 * (x100 at A = 10 um), i.e. they are the neglected nonlinear terms, not the
 * solver (its tolerance fixes the knots to ~2e-15 m).  1e-5 leaves a margin
 * of >= 7, while 10 % of either damping term is > 1000 times the tolerance
 * on c. */
#define C_RTOL 1e-5
#define K_RTOL 1e-5
static void lateral_case(int N, int M, double bendingDamping, double viscosity)
{
    const double L0 = 0.03, R = 0.003, e0 = 0.05, A = 1e-6, phase = 0.3, h = 1e-4;
    enum { NS = 400, MAXN = 4, MAXM = 5 };
    if (N > MAXN || M > MAXM || M < 3) abort();
    snprintf(g_ctx, sizeof g_ctx, "lateral oscillation: N = %d, M = %d, bendingDamping %g, interFiberViscosity %g", N,
             M, bendingDamping, viscosity);
    Spec *sp = spec_new(N);
    for (int f = 0; f < N; f++) {
        double t = phase + 2.0 * PI * f / N;
        double pts[6] = {R * cos(t), R * sin(t), 0.0, R * cos(t), R * sin(t), L0};
        spec_points(sp, f, pts, 2, e0);
    }
    AclParams p;
    acl_params_default(&p);
    p.particlesPerFiber = M;
    p.solver = ACL_SOLVER_BACKWARD_EULER;
    p.damping = 0.0;
    p.bendingStiffness = 0.0;
    p.bendingDamping = bendingDamping;
    p.interFiberViscosity = viscosity;
    /* the inertial term m/h^2 = 4e5..3.5e6 N/m gives the residual a rounding
     * floor ~ 3.5e6 N/m x ulp(0.03 m) ~ 1e-11 N; 1e-9 N fixes the knots to
     * <~ 2e-15 m, 2e-9 of the amplitude (1e-10 N gives the same fits) */
    p.tolerance = 1e-9;
    p.maxStep = h; /* one internal step per call */
    double pose[12];
    pose_identity(pose);
    AclModel *m = create(sp, &p, pose);
    double *hist = malloc(sizeof(double) * NS * MAXN * MAXM * 2), *prev = malloc(sizeof(double) * 3 * MAXN * MAXM);
    if (!hist || !prev) abort();
    const double lambda = p.stiffness * (M - 1) / N, d0 = L0 / (M - 1) / (1.0 + e0);
    const double mub = bendingDamping / d0, eta = viscosity / (M - 2), massKnot = p.mass / (N * (M - 2));
    int n = 0;
    double worstF = 0.0, scaleF = 0.0; /* insertion forces: worst |error| / tolerance, damping force */
    if (m) {
        const AclOutputs *o = acl_model_outputs(m);
        const double axis[3] = {0, 0, 1}, c0[3] = {0, 0, 0}, t[3] = {0.8 * A, -0.6 * A, 0.0};
        pose_about(axis, A / R, c0, t, pose);
        for (; n < NS; n++) {
            copy_knots(m, prev);
            if (step(m, pose, h)) break;
            double Ft[3] = {0, 0, 0}, Ff[3] = {0, 0, 0}, Fd = 0.0;
            for (int f = 0; f < N; f++) {
                const double *x = acl_model_knots(m, f), *x0 = prev + 3 * (size_t)f * (size_t)M;
                for (int j = 1; j < M - 1; j++)
                    for (int c = 0; c < 2; c++) {
                        double s = (double)j / (M - 1);
                        double chordPoint = (1.0 - s) * x[c] + s * x[3 * (M - 1) + c];
                        hist[((n * MAXN + f) * MAXM + j) * 2 + c] = x[3 * j + c] - chordPoint;
                    }
                double v[3 * MAXM], Pa[9], Pb[9], wd[3];
                for (int i = 0; i < 3 * M; i++) v[i] = (x[i] - x0[i]) / h;
                /* axial tensions on the insertion knots */
                double df = dist3(x, x + 3), dt = dist3(x + 3 * (M - 2), x + 3 * (M - 1));
                for (int k = 0; k < 3; k++) {
                    Ff[k] += lambda * (df - d0) * (x[3 + k] - x[k]) / df;
                    Ft[k] -= lambda * (dt - d0) * (x[3 * (M - 1) + k] - x[3 * (M - 2) + k]) / dt;
                }
                /* bending damping at knot 1 (femur side) and M-2 (tibia side) */
                bend_rate(x, v, Pa, Pb, wd);
                for (int r = 0; r < 3; r++)
                    for (int c = 0; c < 3; c++) Ff[r] -= mub * Pa[3 * r + c] * wd[c];
                Fd = fmax(Fd, mub * norm3(wd) / dist3(x, x + 3));
                bend_rate(x + 3 * (M - 3), v + 3 * (M - 3), Pa, Pb, wd);
                for (int r = 0; r < 3; r++)
                    for (int c = 0; c < 3; c++) Ft[r] -= mub * Pb[3 * r + c] * wd[c];
                Fd = fmax(Fd, mub * norm3(wd) / dt);
            }
            /* rounding: the tensions (~50 N) to ~1e-14 relative; the damping
             * force (<~ 0.1 N) from the same velocities to ~1e-15 relative */
            double tol = 1e-12 * norm3(Ft) + 1e-9 * Fd;
            for (int k = 0; k < 3; k++) {
                CHECK_CLOSE(o->tibiaF[k], Ft[k], 0.0, tol);
                CHECK_CLOSE(o->femurF[k], Ff[k], 0.0, tol);
                worstF = fmax(worstF, fmax(fabs(o->tibiaF[k] - Ft[k]), fabs(o->femurF[k] - Ff[k])) / tol);
            }
            scaleF = fmax(scaleF, Fd);
        }
        CHECK(n == NS, "stopped after %d steps", n);
        if (bendingDamping > 0.0)
            CHECK(scaleF > 1e-3, "bending damping force at the insertions only %.3g N: not exercised", scaleF);
    }
    if (n == NS) {
        /* T / l and l at the new equilibrium, from the chords (the fibers'
         * differ by ~(A / L0)^2 ~ 1e-7 relative) */
        double Tl = 0.0, l = 0.0;
        for (int f = 0; f < N; f++) {
            const double *x = acl_model_knots(m, f);
            double lf = dist3(x, x + 3 * (M - 1)) / (M - 1);
            Tl += lambda * (lf - d0) / lf / N;
            l += lf / N;
        }
        double y[NS], worstC = 0.0, worstK = 0.0;
        int modes = 0;
        /* damping scale: the largest bending damping and inter-fiber modal values */
        const double cRef = 16.0 * mub / (l * l) + 4.0 * eta;
        for (int pm = 1; pm <= M - 2; pm++)
            for (int q = 0; q < (N == 1 ? 1 : 3); q++)
                for (int c = 0; c < 2; c++) {
                    double gn = 0.0, g[MAXN];
                    for (int f = 0; f < N; f++) {
                        double a = 2.0 * PI * f / N;
                        g[f] = q == 0 ? 1.0 : q == 1 ? cos(a) : sin(a);
                        gn += g[f] * g[f];
                    }
                    if (gn < 1e-12) continue; /* sin mode of N = 1, 2 */
                    double amp = 0.0;
                    for (int i = 0; i < NS; i++) {
                        y[i] = 0.0;
                        for (int f = 0; f < N; f++)
                            for (int j = 1; j < M - 1; j++)
                                y[i] += g[f] * sin(pm * PI * j / (M - 1)) * hist[((i * MAXN + f) * MAXM + j) * 2 + c];
                        amp = fmax(amp, fabs(y[i]));
                    }
                    double mu = 2.0 - 2.0 * cos(pm * PI / (M - 1));
                    double lq = q == 0 ? 0.0 : N == 2 ? 2.0 : 2.0 - 2.0 * cos(2.0 * PI / N);
                    double kExp = Tl * mu, cExp = mub / (l * l) * mu * mu + eta * lq, cFit, kFit;
                    fit_backward_euler(y, NS, massKnot, h, &cFit, &kFit);
                    worstC = fmax(worstC, fabs(cFit - cExp) / cRef);
                    worstK = fmax(worstK, fabs(kFit / kExp - 1.0));
                    CHECK(amp > 1e-3 * A, "mode p = %d, q = %d, component %d not excited: amplitude %.3g m", pm, q, c,
                          amp);
                    CHECK_CLOSE(cFit, cExp, C_RTOL, C_RTOL * cRef);
                    CHECK_CLOSE(kFit, kExp, K_RTOL, 0.0);
                    modes++;
                }
        printf("  lateral oscillation, N = %d, M = %d: %d modes, c within %.2g of %.4g N s/m, k within %.2g relative; "
               "insertion forces within %.2g of their tolerance (bending damping force up to %.3g N)\n",
               N, M, modes, worstC, cRef, worstK, worstF, scaleF);
    }
    acl_model_free(m);
    free(hist);
    free(prev);
    free(sp);
}

static void test_lateral_damping(void)
{
    /* bending damping alone: one fiber, one and two free knots */
    lateral_case(1, 3, 5e-6, 0.0);
    lateral_case(1, 4, 5e-6, 0.0);
    lateral_case(1, 5, 1e-6, 0.0);
    /* inter-fiber viscosity alone: a pair, rings of 3 and 4, and two free knots */
    lateral_case(2, 3, 0.0, 2.0);
    lateral_case(2, 4, 0.0, 2.0);
    lateral_case(3, 3, 0.0, 2.0);
    lateral_case(4, 4, 0.0, 2.0);
    /* both together */
    lateral_case(3, 4, 5e-6, 2.0);
}

/* ------------------------------------------------------------------ */
/* 10. Cross-section areas and volume of a prism of fibers */

static void test_geometry(void)
{
    const int N = 12;
    const double R = 0.004, L0 = 0.03, c[2] = {0.002, -0.001};
    Spec *sp = spec_new(N);
    for (int f = 0; f < N; f++) {
        double t = 2.0 * PI * f / N;
        double pts[6] = {c[0] + R * cos(t), c[1] + R * sin(t), 0.0, c[0] + R * cos(t), c[1] + R * sin(t), L0};
        spec_points(sp, f, pts, 2, 0.0);
    }
    AclParams p;
    acl_params_default(&p);
    double pose[12];
    pose_identity(pose);
    AclModel *m = create(sp, &p, pose);
    if (m) {
        const AclOutputs *o = acl_model_outputs(m);
        double area = 0.5 * N * R * R * sin(2.0 * PI / N);
        for (int rep = 0; rep < 2; rep++) {
            double L = L0 + (rep ? 0.001 : 0.0);
            snprintf(g_ctx, sizeof g_ctx, "geometry: 12 fibers on a circle, length %g", L);
            if (rep) {
                pose[2] = 0.001;
                if (step(m, pose, 0.0)) break;
            }
            for (int i = 0; i < 3; i++) CHECK_CLOSE(o->area[i], area, 1e-12, 0.0);
            CHECK_CLOSE(o->volume, area * L, 1e-12, 0.0);
        }
        acl_model_free(m);
    }
    /* geometryOutputs = 0: skipped */
    p.geometryOutputs = 0;
    snprintf(g_ctx, sizeof g_ctx, "geometry: geometryOutputs = 0");
    pose_identity(pose);
    m = create(sp, &p, pose);
    if (m) {
        const AclOutputs *o = acl_model_outputs(m);
        CHECK(o->area[0] == 0.0 && o->area[1] == 0.0 && o->area[2] == 0.0 && o->volume == 0.0, "areas/volume computed");
        acl_model_free(m);
    }
    free(sp);
}

/* ------------------------------------------------------------------ */
/* 11. Bad input */

static void test_bad_input(void)
{
    char err[512];
    AclParams d;
    acl_params_default(&d);
    snprintf(g_ctx, sizeof g_ctx, "acl_params_check defaults");
    err[0] = 0;
    CHECK(acl_params_check(&d, err, sizeof err) == 0, "defaults rejected: %s", err);

#define BAD_INT(field, value)                                                                          \
    do {                                                                                               \
        AclParams p_ = d;                                                                              \
        p_.field = (value);                                                                            \
        snprintf(g_ctx, sizeof g_ctx, "acl_params_check %s = %d", #field, (int)(value));               \
        err[0] = 0;                                                                                    \
        CHECK(acl_params_check(&p_, err, sizeof err) != 0, "accepted");                               \
        CHECK(strstr(err, #field) != NULL, "message does not name the parameter: '%s'", err);         \
    } while (0)
#define BAD_REAL(field, value)                                                                         \
    do {                                                                                               \
        AclParams p_ = d;                                                                              \
        p_.field = (value);                                                                            \
        snprintf(g_ctx, sizeof g_ctx, "acl_params_check %s = %g", #field, (double)(value));            \
        err[0] = 0;                                                                                    \
        CHECK(acl_params_check(&p_, err, sizeof err) != 0, "accepted");                               \
        CHECK(strstr(err, #field) != NULL, "message does not name the parameter: '%s'", err);         \
    } while (0)
#define GOOD(field, value)                                                                             \
    do {                                                                                               \
        AclParams p_ = d;                                                                              \
        p_.field = (value);                                                                            \
        snprintf(g_ctx, sizeof g_ctx, "acl_params_check %s = %g (valid)", #field, (double)(value));    \
        err[0] = 0;                                                                                    \
        CHECK(acl_params_check(&p_, err, sizeof err) == 0, "rejected: %s", err);                      \
    } while (0)

    BAD_INT(particlesPerFiber, 1);
    BAD_INT(particlesPerFiber, 0);
    BAD_INT(particlesPerFiber, -5);
    BAD_INT(particlesPerFiber, 2561);
    GOOD(particlesPerFiber, 2);
    GOOD(particlesPerFiber, 2560);
    BAD_REAL(stiffness, 0.0);
    BAD_REAL(stiffness, -1.0);
    BAD_REAL(stiffness, NAN);
    BAD_REAL(stiffness, INFINITY);
    BAD_REAL(damping, -1e-9);
    BAD_REAL(damping, NAN);
    GOOD(damping, 0.0);
    BAD_REAL(bendingStiffness, -1e-9);
    BAD_REAL(bendingStiffness, NAN);
    GOOD(bendingStiffness, 0.0);
    BAD_REAL(bendingDamping, -1.0);
    BAD_REAL(interFiberViscosity, -1.0);
    BAD_REAL(interFiberViscosity, NAN);
    BAD_REAL(mass, 0.0);
    BAD_REAL(mass, -0.035);
    BAD_REAL(mass, NAN);
    BAD_INT(solver, 0);
    BAD_INT(solver, 5);
    BAD_REAL(tolerance, 0.0);
    BAD_REAL(tolerance, -1e-6);
    BAD_REAL(tolerance, NAN);
    BAD_REAL(maxStep, 0.0);
    BAD_REAL(maxStep, -1e-3);
    BAD_REAL(maxStep, INFINITY);
    BAD_INT(geometryOutputs, 2);
    BAD_INT(geometryOutputs, -1);
    BAD_INT(axialLaw, 0);
    BAD_INT(axialLaw, 3);
    BAD_REAL(transitionStrain, 0.0);
    BAD_REAL(transitionStrain, -0.06);
    BAD_REAL(transitionStrain, 0.9);
    BAD_REAL(transitionStrain, NAN);
    BAD_INT(maxIterations, 0);
    BAD_INT(maxIterations, -1);

    /* acl_model_create with bad parameters: NULL and the message */
    snprintf(g_ctx, sizeof g_ctx, "acl_model_create with bad parameters");
    Spec *sp = curved_specimen(MIXED);
    {
        AclParams p = d;
        p.stiffness = -3.0;
        double pose[12];
        pose_identity(pose);
        err[0] = 0;
        AclModel *m = acl_model_create(&sp->s, &p, pose, NULL, err, sizeof err);
        CHECK(m == NULL, "created");
        CHECK(strstr(err, "stiffness") != NULL, "message '%s'", err);
        acl_model_free(m);
        pose[4] = NAN;
        err[0] = 0;
        m = acl_model_create(&sp->s, &d, pose, NULL, err, sizeof err);
        CHECK(m == NULL && err[0] != 0, "created with a NaN pose, message '%s'", err);
        acl_model_free(m);
    }

    /* acl_model_step with a NaN pose or a non-orthonormal R: refused,
     * message, outputs and knots as before */
    AclParams p = d;
    p.particlesPerFiber = MK;
    for (int solver = ACL_SOLVER_QUASISTATIC; solver <= ACL_SOLVER_BACKWARD_EULER; solver++) {
        p.solver = solver;
        double P[12];
        trajectory_pose(1, P);
        snprintf(g_ctx, sizeof g_ctx, "acl_model_step bad pose, solver %d", solver);
        AclModel *m = create(sp, &p, P);
        if (!m) continue;
        trajectory_pose(2, P);
        step(m, P, 0.01);
        const AclOutputs *o = acl_model_outputs(m);
        Snap before;
        snap(m, &before);
        int itBefore = o->iterations;
        double knotsBefore[3 * NF * MK], shapeBefore[3 * NF * ACL_SHAPE_POINTS];
        copy_knots(m, knotsBefore);
        memcpy(shapeBefore, o->fiberShape, sizeof shapeBefore);
        for (int bad = 0; bad < 7; bad++) {
            double B[12];
            trajectory_pose(3, B);
            const char *what = "";
            switch (bad) {
            case 0: B[1] = NAN, what = "NaN r"; break;
            case 1: B[7] = NAN, what = "NaN R"; break;
            case 2: B[0] = INFINITY, what = "infinite r"; break;
            case 3: B[3] *= 1.01, what = "R scaled"; break;
            case 4: /* a reflection */
                for (int k = 0; k < 3; k++) B[3 + k] = -B[3 + k];
                what = "det R = -1";
                break;
            case 5: B[4] += 2e-3, what = "R sheared beyond repair"; break;
            default: B[0] += 1.0, what = "pose 1 m away"; break;
            }
            snprintf(g_ctx, sizeof g_ctx, "acl_model_step bad pose (%s), solver %d", what, solver);
            err[0] = 0;
            int r = acl_model_step(m, B, 0.01, err, sizeof err);
            CHECK(r != 0, "accepted");
            CHECK(err[0] != 0, "no message");
            Snap after;
            snap(m, &after);
            CHECK(memcmp(&before, &after, sizeof before) == 0, "outputs changed");
            CHECK(o->iterations == itBefore, "iterations changed");
            double knotsAfter[3 * NF * MK];
            copy_knots(m, knotsAfter);
            CHECK(memcmp(knotsBefore, knotsAfter, sizeof knotsAfter) == 0, "knots changed");
            CHECK(memcmp(shapeBefore, o->fiberShape, sizeof shapeBefore) == 0, "fiberShape changed");
        }
        /* negative and non-finite communication steps */
        snprintf(g_ctx, sizeof g_ctx, "acl_model_step bad h, solver %d", solver);
        double hs[3] = {-0.01, NAN, solver != ACL_SOLVER_QUASISTATIC ? 0.0 : -INFINITY};
        for (int i = 0; i < 3; i++) {
            err[0] = 0;
            CHECK(acl_model_step(m, P, hs[i], err, sizeof err) != 0 && err[0] != 0, "h = %g accepted", hs[i]);
        }
        /* and a good step still works afterwards */
        trajectory_pose(3, P);
        step(m, P, 0.01);
        acl_model_free(m);
    }

    /* tibia.R off a rotation by 1e-4 is replaced by the nearest rotation: for
     * R0 (I + eps E), E symmetric, that is R0 (the polar factor), so the
     * outputs equal those at R0 to rounding. */
    p.solver = ACL_SOLVER_QUASISTATIC;
    snprintf(g_ctx, sizeof g_ctx, "acl_model_step R repaired to the nearest rotation");
    double P[12], B[12];
    trajectory_pose(1, P);
    AclModel *exact = create(sp, &p, P), *repaired = create(sp, &p, P);
    if (exact && repaired) {
        const double E[9] = {1.0, 0.5, -0.3, 0.5, -2.0, 0.7, -0.3, 0.7, 0.4}, eps = 1e-4;
        trajectory_pose(3, P);
        memcpy(B, P, sizeof B);
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                for (int k = 0; k < 3; k++) B[3 + 3 * i + j] += eps * P[3 + 3 * i + k] * E[3 * k + j];
        step(exact, P, 0.01);
        step(repaired, B, 0.01);
        const AclOutputs *a = acl_model_outputs(exact), *b = acl_model_outputs(repaired);
        for (int f = 0; f < a->nFibers; f++)
            CHECK(fabs(a->fiberForce[f] - b->fiberForce[f]) <= 1e-6 + 1e-9 * fabs(a->fiberForce[f]),
                  "fiber %d force %.17g vs %.17g", f + 1, a->fiberForce[f], b->fiberForce[f]);
        for (int k = 0; k < 3; k++)
            CHECK(fabs(a->tibiaF[k] - b->tibiaF[k]) <= 1e-5, "tibiaF[%d] %.17g vs %.17g", k, a->tibiaF[k],
                  b->tibiaF[k]);
    }
    acl_model_free(exact);
    acl_model_free(repaired);
    free(sp);
}

int main(void)
{
    test_series();
    test_parallel();
    test_blankevoort_and_refstrain();
    test_buckling();
    test_trajectory_and_invariance("taut", TAUT, 0);
    test_trajectory_and_invariance("slack and taut", MIXED, 1);
    test_rest_length_resolution();
    test_per_fiber_stiffness();
    test_stiffness_scale();
    test_backward_euler();
    test_oscillator();
    test_lateral_damping();
    test_geometry();
    test_bad_input();
    return check_finish();
}
