/* The model (model.c) through its public API (acl_model.h), on specimens
 * built in memory (fixtures.h): its construction from a specimen (rest
 * lengths at any resolution, per-fiber properties, stiffnessScale), the
 * parameters and inputs it refuses, the step that fails and leaves the
 * state as it was, and the accessors.  Each result is compared with
 * something independent of the model: closed forms (the spline's length
 * computed here, two-particle fibers' tensions from the pose), the state
 * written before and after. */
#include "acl_model.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fixtures.h"
#include "spline.h"

/* ------------------------------------------------------------------ */
/* Construction: rest lengths at any resolution; per-fiber stiffness; stiffnessScale */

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
            double r = 6.0 * ((pts[3 * (i + 1) + k] - pts[3 * i + k]) / h[i] -
                              (pts[3 * i + k] - pts[3 * (i - 1) + k]) / h[i - 1]);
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
 * fiberStrain), is the same at 2, 5 and 20 particles and equals the spline's
 * length (computed here) over 1 + refStrain.  The resampled polygon is
 * shorter than the spline, so a curved fiber with refStrain 0 is (slightly)
 * compressed at the acquisition pose; with 2 particles it is the straight strand
 * between the insertions, whose force is then EA (chord - L0) / L0 exactly
 * (linear law), EA = stiffness L0 / N. */
static void test_rest_length_resolution(void)
{
    Spec *sp = curved_specimen(MIXED);
    const int Ms[3] = {2, 5, 20};
    double rest[3][NF];
    for (int im = 0; im < 3; im++) {
        snprintf(g_ctx, sizeof g_ctx, "rest length, M = %d", Ms[im]);
        AclParams p = params_with_particles(Ms[im]);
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
                const double *y = acl_model_particles(m, f);
                double chord = dist3(y, y + 3), ea = p.stiffness * L0 / NF;
                CHECK_CLOSE(chord, poly, 1e-15, 0.0); /* no free particle: the insertions */
                CHECK_CLOSE(o->fiberStrain[f], chord / L0 - 1.0, 1e-12, 1e-15);
                double stretch = shortening_resisted(&p, 1) ? chord - L0 : fmax(chord - L0, 0.0);
                CHECK_CLOSE(o->fiberForce[f], ea * stretch / L0, 1e-12, 1e-12 * ea * 1e-3);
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
 * particle count: checked with 2 particles on curved fibers (the straight strand
 * between the insertions: F = EA e, e = chord / L0 - 1, placed here from the
 * pose) for the linear law and Blankevoort's closed form with each fiber's
 * transition strain, and with 2, 5 and 20 particles on a straight fiber pulled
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

/* The expected 2-particle tension and energy of fiber f at pose P (acquisition
 * pose identity): strain of the chord from the femoral insertion to the
 * posed tibial one. */
static void two_particle_expected(const Spec *sp, const AclParams *p, int f, const double P[12], double *F, double *E,
                                  double *EA)
{
    const AclFiberData *fd = &sp->f[f];
    double L0 = spline_length_here(fd->points, fd->nPoints) / (1.0 + fd->refStrain), tib[3];
    double ea =
        p->stiffnessScale * (fd->given & ACL_FIBER_STIFFNESS ? fd->stiffness : p->stiffness * L0 / sp->s.nFibers);
    double et = fd->given & ACL_FIBER_TRANSITION_STRAIN ? fd->transitionStrain : p->transitionStrain;
    pose_apply(P, fd->points + 3 * (fd->nPoints - 1), tib);
    double e = dist3(fd->points, tib) / L0 - 1.0;
    if (e <= 0.0 && !shortening_resisted(p, 1)) {
        *F = *E = 0.0;
    } else if (p->axialLaw == ACL_AXIAL_LINEAR) {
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
        AclParams p = params_with_particles(2);
        p.axialLaw = law;
        int regimes[3] = {0, 0, 0}; /* compressed, toe, linear (Blankevoort) */
        AclModel *m = NULL;
        for (int k = 0; k < 8; k++) {
            snprintf(g_ctx, sizeof g_ctx, "per-fiber stiffness, 2 particles, %s, pose %d",
                     law == ACL_AXIAL_LINEAR ? "linear" : "Blankevoort", k);
            /* from 1.5 mm closer to 3.5 mm farther along the fibers' mean direction */
            double P[12];
            trajectory_pose(k, P);
            P[2] += 0.0005 * (k - 3);
            if (k == 0)
                m = create(sp, &p, P);
            else if (m && step(m, P, 0.0))
                break;
            if (!m) break;
            const AclOutputs *o = acl_model_outputs(m);
            double Etot = 0.0, fs = 0.0;
            for (int f = 0; f < NF; f++) {
                double F, E, EA;
                two_particle_expected(sp, &p, f, P, &F, &E, &EA);
                CHECK_CLOSE(o->fiberStiffness[f], EA, 1e-12, 0.0);
                CHECK_CLOSE(o->fiberForce[f], F, 1e-10, 1e-12 * EA);
                Etot += E;
                fs = fmax(fs, EA);
                double et =
                    sp->f[f].given & ACL_FIBER_TRANSITION_STRAIN ? sp->f[f].transitionStrain : p.transitionStrain;
                double e = o->fiberStrain[f];
                regimes[e <= 0.0 ? 0 : e < et ? 1 : 2]++;
            }
            CHECK_CLOSE(o->energy, Etot, 1e-10, 1e-15 * fs);
        }
        snprintf(g_ctx, sizeof g_ctx, "per-fiber stiffness, 2 particles, %s",
                 law == ACL_AXIAL_LINEAR ? "linear" : "Blankevoort");
        CHECK(regimes[0] > 0 && regimes[1] > 0 && regimes[2] > 0,
              "the poses should give compressed (%d), toe (%d) and linear (%d) strains", regimes[0], regimes[1],
              regimes[2]);
        if (m) {
            const AclOutputs *o = acl_model_outputs(m);
            CHECK(o->fiberStiffness[0] == 820.0 && o->fiberStiffness[1] == 1500.0 && o->fiberStiffness[4] == 2.5e4,
                  "given stiffnesses: %.17g %.17g %.17g", o->fiberStiffness[0], o->fiberStiffness[1],
                  o->fiberStiffness[4]);
        }
        acl_model_free(m);
    }

    /* a straight fiber of given stiffness pulled by delta: F = EA delta / L0
     * at any number of particles (uneven digitized points, equal segments) */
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
        AclParams p = params_with_particles(Ms[im]);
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
 * and (2 particles, at a fixed pose) every tension scale with it linearly from
 * the next step on, and a step whose tensions would so exceed ACL_MAX_FORCE
 * is refused; a value outside (0, 1e3] is refused with a message and
 * changes nothing. */
static void test_stiffness_scale(void)
{
    Spec *sp = per_fiber_specimen();
    for (int law = ACL_AXIAL_LINEAR; law <= ACL_AXIAL_BLANKEVOORT; law++) {
        const char *ln = law == ACL_AXIAL_LINEAR ? "linear" : "Blankevoort";
        snprintf(g_ctx, sizeof g_ctx, "stiffnessScale, %s", ln);
        AclParams p = params_with_particles(2);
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
            double Fmax = 0.0;
            for (int f = 0; f < NF; f++) Fmax = fmax(Fmax, sc * F1[f]);
            if (Fmax > ACL_MAX_FORCE) { /* the tensions would be implausible: refused, state kept */
                double before = o->fiberForce[0];
                CHECK(acl_model_step(m, P, 0.0, err, sizeof err) != 0, "a step to %.6g N accepted", Fmax);
                CHECK(strstr(err, "plausibility bound") != NULL, "message '%s'", err);
                CHECK(o->fiberForce[0] == before, "fiber.force[1] %.17g, was %.17g", o->fiberForce[0], before);
                continue;
            }
            if (step(m, P, 0.0)) continue;
            for (int f = 0; f < NF; f++) {
                CHECK_CLOSE(o->fiberStiffness[f], sc * K1[f], 1e-15, 0.0);
                CHECK_CLOSE(o->fiberForce[f], sc * F1[f], 1e-13, 0.0);
                double F, E, EA;
                AclParams ps = p;
                ps.stiffnessScale = sc;
                two_particle_expected(sp, &ps, f, P, &F, &E, &EA);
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
/* Bad input: parameters, poses and communication steps refused */

static void test_bad_input(void)
{
    char err[512];
    AclParams d;
    acl_params_default(&d);
    snprintf(g_ctx, sizeof g_ctx, "acl_params_check defaults");
    err[0] = 0;
    CHECK(acl_params_check(&d, err, sizeof err) == 0, "defaults rejected: %s", err);

#define BAD_INT(field, value)                                                                                          \
    do {                                                                                                               \
        AclParams p_ = d;                                                                                              \
        p_.field = (value);                                                                                            \
        snprintf(g_ctx, sizeof g_ctx, "acl_params_check %s = %d", #field, (int)(value));                               \
        err[0] = 0;                                                                                                    \
        CHECK(acl_params_check(&p_, err, sizeof err) != 0, "accepted");                                                \
        CHECK(strstr(err, #field) != NULL, "message does not name the parameter: '%s'", err);                          \
    } while (0)
#define BAD_REAL(field, value)                                                                                         \
    do {                                                                                                               \
        AclParams p_ = d;                                                                                              \
        p_.field = (value);                                                                                            \
        snprintf(g_ctx, sizeof g_ctx, "acl_params_check %s = %g", #field, (double)(value));                            \
        err[0] = 0;                                                                                                    \
        CHECK(acl_params_check(&p_, err, sizeof err) != 0, "accepted");                                                \
        CHECK(strstr(err, #field) != NULL, "message does not name the parameter: '%s'", err);                          \
    } while (0)
#define GOOD(field, value)                                                                                             \
    do {                                                                                                               \
        AclParams p_ = d;                                                                                              \
        p_.field = (value);                                                                                            \
        snprintf(g_ctx, sizeof g_ctx, "acl_params_check %s = %g (valid)", #field, (double)(value));                    \
        err[0] = 0;                                                                                                    \
        CHECK(acl_params_check(&p_, err, sizeof err) == 0, "rejected: %s", err);                                       \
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
     * message, outputs and particles as before */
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
        double particlesBefore[3 * NF * MK], shapeBefore[3 * NF * ACL_SHAPE_POINTS];
        copy_particles(m, particlesBefore);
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
            double particlesAfter[3 * NF * MK];
            copy_particles(m, particlesAfter);
            CHECK(memcmp(particlesBefore, particlesAfter, sizeof particlesAfter) == 0, "particles changed");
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

/* The dynamic solvers' parameters refused (relTol, absTol, solver) */

static void test_solver_params(void)
{
    AclParams d;
    acl_params_default(&d);
    char err[512];
    snprintf(g_ctx, sizeof g_ctx, "defaults");
    CHECK(d.relTol == 1e-4 && d.absTol == 1e-7, "relTol %g, absTol %g", d.relTol, d.absTol);
    CHECK(acl_params_check(&d, err, sizeof err) == 0, "defaults refused: %s", err);
    const struct {
        const char *name;
        double relTol, absTol;
        int solver, good;
    } cases[] = {
        {"relTol", 0.0, 1e-7, 2, 0},    {"relTol", 1.0, 1e-7, 2, 0},      {"relTol", -1e-4, 1e-7, 2, 0},
        {"relTol", NAN, 1e-7, 2, 0},    {"relTol", INFINITY, 1e-7, 2, 0}, {"relTol", 0.999, 1e-7, 2, 1},
        {"relTol", 1e-300, 1e-7, 2, 1}, {"absTol", 1e-4, 0.0, 2, 0},      {"absTol", 1e-4, -1e-7, 2, 0},
        {"absTol", 1e-4, 0.0101, 2, 0}, {"absTol", 1e-4, NAN, 2, 0},      {"absTol", 1e-4, 1e-2, 2, 1},
        {"solver", 1e-4, 1e-7, 0, 0},   {"solver", 1e-4, 1e-7, 5, 0},     {"solver", 1e-4, 1e-7, 3, 1},
        {"solver", 1e-4, 1e-7, 4, 1},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        AclParams p = d;
        p.relTol = cases[i].relTol;
        p.absTol = cases[i].absTol;
        p.solver = cases[i].solver;
        snprintf(g_ctx, sizeof g_ctx, "acl_params_check relTol %g, absTol %g, solver %d", p.relTol, p.absTol, p.solver);
        err[0] = '\0';
        int rc = acl_params_check(&p, err, sizeof err);
        if (cases[i].good)
            CHECK(rc == 0, "refused: %s", err);
        else
            CHECK(rc != 0 && strstr(err, cases[i].name), "rc %d, message '%s' (should name %s)", rc, err,
                  cases[i].name);
    }
}

/* ------------------------------------------------------------------ */
/* A failed step; the accessors */

typedef struct {
    int warnings;
    char last[512];
} Log;

static void log_message(void *ctx, AclLogLevel level, const char *text)
{
    Log *l = ctx;
    if (level == ACL_LOG_WARNING) l->warnings++;
    snprintf(l->last, sizeof l->last, "%s", text);
}

/* A step the solver cannot take (one Newton iteration allowed, which no
 * first guess passes: a straight fiber shortened by 2 mm, far from the
 * equilibrium of its bow) is refused with its reason and a warning,
 * and leaves the state and the outputs as they were before it; the next
 * step works.  (The implicit solver would not fail here but crawl on at
 * steps too short for its error estimate until its bound on internal steps,
 * 1.2e6 of them; test_step_control.c has the explicit solver giving up.) */
static void test_failed_step(void)
{
    const double a[3] = {0.001, 0.002, -0.001}, L0 = 0.03;
    double u[3] = {0.3, 0.1, 0.95};
    unit3(u);
    const int solvers[2] = {ACL_SOLVER_QUASISTATIC, ACL_SOLVER_BACKWARD_EULER};
    for (int is = 0; is < 2; is++) {
        snprintf(g_ctx, sizeof g_ctx, "failed step, solver %d", solvers[is]);
        Spec *sp = straight_specimen(a, u, L0, 2, 0.0);
        AclParams p = paper_params(20);
        p.solver = solvers[is];
        p.maxIterations = 1; /* too few for the paper's buckling */
        p.tolerance = 1e-9;
        Log log = {0, ""};
        AclLogger logger = {log_message, &log};
        char err[512] = "";
        double pose[12];
        pose_identity(pose);
        AclModel *m = acl_model_create(&sp->s, &p, pose, &logger, err, sizeof err); /* at rest: no iteration */
        free(sp);
        CHECK(m != NULL, "acl_model_create: %s", err);
        if (!m) continue;
        size_t n0, n1;
        unsigned char *before = state_of(m, &n0), *after;
        AclOutputs o0 = *acl_model_outputs(m);
        double F0 = o0.fiberForce[0], shape0[3 * ACL_SHAPE_POINTS];
        memcpy(shape0, o0.fiberShape, sizeof shape0);
        for (int k = 0; k < 3; k++) pose[k] = -0.002 * u[k];
        err[0] = '\0';
        CHECK(acl_model_step(m, pose, 0.01, err, sizeof err) != 0 && err[0] != '\0', "accepted");
        CHECK(log.warnings == 1 && strstr(log.last, "step refused, state kept") && strstr(log.last, err),
              "%d warnings, the last '%s' (the step: '%s')", log.warnings, log.last, err);
        after = state_of(m, &n1);
        CHECK(before && after && n0 == n1 && memcmp(before, after, n0) == 0, "the state changed");
        const AclOutputs *o = acl_model_outputs(m);
        CHECK(o->fiberForce[0] == F0 && o->iterations == o0.iterations && o->steps == o0.steps &&
                  o->rejectedSteps == o0.rejectedSteps && memcmp(o->tibiaF, o0.tibiaF, sizeof o0.tibiaF) == 0 &&
                  memcmp(o->fiberShape, shape0, sizeof shape0) == 0,
              "the outputs changed");
        pose_identity(pose);
        CHECK(acl_model_step(m, pose, 0.01, err, sizeof err) == 0, "the next step: %s", err);
        free(before);
        free(after);
        acl_model_free(m);
    }
}

/* The counts, the particles of each fiber (the femoral insertion where the
 * specimen has it, the tibial one where the pose takes it), the parameters;
 * acl_model_fiber_energy leaves the state as it was; NULL arguments. */
static void test_accessors(void)
{
    snprintf(g_ctx, sizeof g_ctx, "accessors");
    Spec *sp = curved_specimen(TAUT);
    AclParams p = params_with_particles(7);
    double P[12];
    trajectory_pose(2, P);
    AclModel *m = create(sp, &p, P);
    if (!m) {
        free(sp);
        return;
    }
    char err[512] = "";
    CHECK(acl_model_fiber_count(m) == NF && acl_model_particle_count(m) == 7, "%d fibers of %d particles",
          acl_model_fiber_count(m), acl_model_particle_count(m));
    CHECK(acl_model_particles(m, -1) == NULL && acl_model_particles(m, NF) == NULL, "particles of fibers -1 and N");
    CHECK(acl_params_differ(acl_model_params(m), &p, 0, err, sizeof err) == 0, "params: %s", err);
    double E = 0.0;
    size_t n0, n1;
    unsigned char *before = state_of(m, &n0), *after;
    Snap s0, s1;
    snap(m, &s0);
    for (int f = 0; f < NF; f++) {
        const double *x = acl_model_particles(m, f), *pts = sp->pts[f];
        double tib[3];
        pose_apply(P, pts + 3 * (sp->f[f].nPoints - 1), tib);
        for (int k = 0; k < 3; k++) {
            CHECK(x[k] == pts[k], "fiber %d: femoral insertion %.17g, specimen %.17g", f, x[k], pts[k]);
            CHECK_CLOSE(x[3 * 6 + k], tib[k], 0.0, 1e-15);
        }
        double g[3 * 5], H[15 * 15];
        E += acl_model_fiber_energy(m, f, x, g, H);
    }
    CHECK_CLOSE(E, acl_model_outputs(m)->energy, 1e-14, 0.0);
    after = state_of(m, &n1);
    snap(m, &s1);
    CHECK(before && after && n0 == n1 && memcmp(before, after, n0) == 0, "acl_model_fiber_energy changed the state");
    CHECK(memcmp(&s0, &s1, sizeof s0) == 0, "acl_model_fiber_energy changed the outputs");
    free(before);
    free(after);

    snprintf(g_ctx, sizeof g_ctx, "NULL arguments");
    err[0] = '\0';
    CHECK(acl_model_create(NULL, &p, P, NULL, err, sizeof err) == NULL && strstr(err, "NULL"), "specimen: '%s'", err);
    err[0] = '\0';
    CHECK(acl_model_create(&sp->s, NULL, P, NULL, err, sizeof err) == NULL && strstr(err, "NULL"), "params: '%s'", err);
    err[0] = '\0';
    CHECK(acl_model_create(&sp->s, &p, NULL, NULL, err, sizeof err) == NULL && strstr(err, "NULL"), "pose: '%s'", err);
    err[0] = '\0';
    CHECK(acl_model_step(NULL, P, 0.0, err, sizeof err) != 0 && strstr(err, "NULL"), "model: '%s'", err);
    err[0] = '\0';
    CHECK(acl_model_step(m, NULL, 0.0, err, sizeof err) != 0 && strstr(err, "NULL"), "pose: '%s'", err);
    acl_model_free(NULL);
    acl_model_free(m);
    free(sp);
}

int main(void)
{
    test_rest_length_resolution();
    test_per_fiber_stiffness();
    test_stiffness_scale();
    test_bad_input();
    test_solver_params();
    test_failed_step();
    test_accessors();
    return check_finish();
}
