/* The bounds of a call (step_control.c): the work budget of a step and an
 * initialization; the internal step
 * an adaptive solver takes of its proposal, when it gives up, how many
 * internal steps a communication step may cost; and through the public API
 * (acl_model.h) on the soft ligament of fixtures.h, a fast motion that forces
 * rejected steps and still succeeds, and a tolerance below rounding that
 * makes the explicit solver give up with a message, the state kept. */
#include "acl_model.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model_internal.h"
#include "fixtures.h"

/* ------------------------------------------------------------------ */
/* The internal step to take */

/* The rest of the communication step when the proposal H reaches its end
 * (to 1e-12 of the rest), half the rest when H would leave less than H,
 * else H. */
static void test_step_to_take(void)
{
    const double h = 1e-3;
    const struct {
        double t, H, want;
        int last;
    } cases[] = {
        {0.0, 2e-3, h, 1},
        {0.0, h, h, 1},
        {0.0, h * (1.0 - 1e-13), h, 1},
        {0.0, h * (1.0 - 1e-11), 0.5 * h, 0},
        {0.0, 0.6e-3, 0.5e-3, 0},
        {0.0, 0.5e-3, 0.5e-3, 0},
        {0.0, 0.3e-3, 0.3e-3, 0},
        {0.7e-3, 0.3e-3, h - 0.7e-3, 1},
        {0.7e-3, 0.2e-3, 0.5 * (h - 0.7e-3), 0},
        {0.7e-3, 0.1e-3, 0.1e-3, 0},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        snprintf(g_ctx, sizeof g_ctx, "acl_step_to_take: t %g, H %.17g of h %g", cases[i].t, cases[i].H, h);
        int last = -1;
        double dt = acl_step_to_take(cases[i].t, h, cases[i].H, &last);
        CHECK(dt == cases[i].want && last == cases[i].last, "step %.17g (last %d), expected %.17g (last %d)", dt, last,
              cases[i].want, cases[i].last);
    }
    /* Proposing H all along: every step but the last two is H, those two
     * share what is left, so that none is shorter than H / 2; the steps add
     * up to h, the last flagged. */
    const double ratios[] = {0.3, 0.37, 0.49, 0.5, 0.51, 0.99, 1.0, 1.5};
    for (size_t i = 0; i < sizeof ratios / sizeof ratios[0]; i++) {
        const double H = ratios[i] * h;
        snprintf(g_ctx, sizeof g_ctx, "acl_step_to_take: proposing %g h", ratios[i]);
        double t = 0.0, steps[100];
        int last = 0, n = 0, notH = 0;
        while (!last && n < 100) {
            steps[n] = acl_step_to_take(t, h, H, &last);
            t += steps[n++];
        }
        CHECK(last, "no last step after %d steps", n);
        CHECK_CLOSE(t, h, 1e-15, 0.0);
        for (int k = 0; k < n; k++) {
            CHECK(steps[k] <= fmin(H, h) * (1.0 + 1e-12) && steps[k] > 0.5 * fmin(H, h), "step %d of %d: %.17g s", k, n,
                  steps[k]);
            notH += k < n - 2 && steps[k] != H;
        }
        CHECK(notH == 0, "%d of the %d steps before the last two are not H", notH, n - 2);
    }
}

/* ------------------------------------------------------------------ */
/* Giving up; the internal steps of a communication step */

/* An adaptive solver gives up below 1e-12 of the communication step or
 * after 60 rejections in a row (step_control.c), with a message. */
static void test_give_up(void)
{
    const double h = 1e-3;
    char err[512];
    snprintf(g_ctx, sizeof g_ctx, "acl_give_up");
    err[0] = '\0';
    CHECK(acl_give_up("implicit", 0.5e-3, h, 1e-12 * h, 59, "why", err, sizeof err) == 0 && err[0] == '\0',
          "gave up at 1e-12 of the step and 59 rejections: %s", err);
    CHECK(acl_give_up("implicit", 0.5e-3, h, 0.99e-12 * h, 0, "the reason", err, sizeof err) != 0 &&
              strstr(err, "implicit solver gave up") && strstr(err, "step too small") && strstr(err, "the reason"),
          "below 1e-12 of the step: '%s'", err);
    CHECK(acl_give_up("explicit", 0.5e-3, h, 0.1 * h, 60, "the reason", err, sizeof err) != 0 &&
              strstr(err, "explicit solver gave up") && strstr(err, "too many rejections in a row"),
          "60 rejections: '%s'", err);
}

/* At most ~3 s of CPU per communication step: 2.4e7 particle steps, 100000
 * internal steps of the default 12 x 20 particles (step_control.c), never fewer
 * than 1000; a model refuses or stops a communication step that needs more. */
static void test_internal_steps(void)
{
    snprintf(g_ctx, sizeof g_ctx, "acl_max_internal_steps");
    Spec *sp = spec_new(12);
    for (int f = 0; f < 12; f++) {
        double t = 2.0 * PI * f / 12, c = 0.004 * cos(t), s = 0.004 * sin(t), pts[6] = {c, s, 0.0, c, s, 0.03};
        spec_points(sp, f, pts, 2, 0.0);
    }
    AclParams p;
    acl_params_default(&p);
    AclModel *m = construct(sp, &p);
    if (m) CHECK(acl_max_internal_steps(m) == 100000, "%.17g for 12 x 20 particles", acl_max_internal_steps(m));
    acl_model_free(m);
    p.particlesPerFiber = 2560;
    m = construct(sp, &p);
    if (m) CHECK(acl_max_internal_steps(m) == 1000, "%.17g for 12 x 2560 particles", acl_max_internal_steps(m));
    acl_model_free(m);
    free(sp);

    sp = soft_ligament();
    p = soft_params(ACL_SOLVER_IMPLICIT);
    m = construct(sp, &p);
    free(sp);
    if (!m) return;
    const double most = acl_max_internal_steps(m);
    char err[512] = "";
    snprintf(g_ctx, sizeof g_ctx, "acl_too_many_steps");
    CHECK(most == floor(2.4e7 / (SOFT_NF * SOFT_MK)), "%.17g for %d x %d particles", most, SOFT_NF, SOFT_MK);
    m->state.st.steps = (int)most - 2;
    m->state.st.rejected = 1;
    CHECK(acl_too_many_steps(m, "implicit", 0.5e-3, 1e-3, err, sizeof err) == 0, "refused one step short: %s", err);
    m->state.st.rejected = 2;
    CHECK(acl_too_many_steps(m, "implicit", 0.5e-3, 1e-3, err, sizeof err) != 0 && strstr(err, "implicit solver") &&
              strstr(err, "take a shorter communication step"),
          "at the most: '%s'", err);
    acl_model_free(m);

    /* backwardEuler and explicit know beforehand: refused, the state kept */
    const int solvers[2] = {ACL_SOLVER_BACKWARD_EULER, ACL_SOLVER_EXPLICIT};
    const char *want[2] = {"or a larger maxStep", "explicit solver: the communication step"};
    for (int is = 0; is < 2; is++) {
        snprintf(g_ctx, sizeof g_ctx, "a communication step of too many internal steps, solver %d", solvers[is]);
        sp = soft_ligament();
        p = soft_params(solvers[is]);
        p.maxStep = 1e-9; /* 1e7 steps of 0.01 s */
        double P[12];
        motion(0.0, P);
        m = create(sp, &p, P);
        free(sp);
        if (!m) continue;
        size_t n0, n1;
        unsigned char *before = state_of(m, &n0), *after;
        motion(0.1, P);
        err[0] = '\0';
        CHECK(acl_model_step(m, P, 0.01, err, sizeof err) != 0 && strstr(err, want[is]) &&
                  strstr(err, "shorter communication step"),
              "accepted, or the message '%s'", err);
        after = state_of(m, &n1);
        CHECK(before && after && n0 == n1 && memcmp(before, after, n0) == 0, "the state changed");
        free(before);
        free(after);
        acl_model_free(m);
    }
}

/* ------------------------------------------------------------------ */
/* Rejected steps; giving up */

static void test_rejections(void)
{
    static const int solvers[2] = {ACL_SOLVER_IMPLICIT, ACL_SOLVER_EXPLICIT};
    static const char *names[2] = {"implicit", "explicit"};
    for (int is = 0; is < 2; is++) {
        /* The whole motion within 5 ms, internal steps up to the
         * communication step: the first steps are too long. */
        snprintf(g_ctx, sizeof g_ctx, "rejections: %s", names[is]);
        AclParams p = soft_params(solvers[is]);
        p.maxStep = 5e-3;
        Run r = run(&p, 2, 5e-3, 0.0, 1);
        printf("  fast motion, %s: %d steps, %d rejected, largest error estimate %.3g\n", names[is], r.steps,
               r.rejected, r.errorMax);
        CHECK(r.ok && r.rejected > 0 && r.errorMax <= 1.0, "ok %d, %d rejected, error estimate %.3g", r.ok, r.rejected,
              r.errorMax);

        /* An energy tolerance below rounding: every explicit step is
         * rejected until it is below 1e-12 of the communication step, and
         * the step fails with the state kept.  (The implicit solver gives up
         * alike, but not here: at steps that short the particles move by less
         * than their rounding, its error estimate is then exactly 0 and the
         * steps are accepted, so it crawls on instead.) */
        if (solvers[is] != ACL_SOLVER_EXPLICIT) continue;
        snprintf(g_ctx, sizeof g_ctx, "giving up: %s", names[is]);
        Spec *sp = soft_ligament();
        p.relTol = p.absTol = 1e-300;
        char err[512] = "";
        double P[12];
        motion(0.0, P);
        AclModel *m = acl_model_create(&sp->s, &p, P, NULL, err, sizeof err);
        free(sp);
        CHECK(m != NULL, "acl_model_create: %s", err);
        if (!m) continue;
        size_t size = acl_model_state_size(m);
        unsigned char *before = malloc(size), *after = malloc(size);
        if (!before || !after) abort();
        AclOutputs o0 = *acl_model_outputs(m);
        CHECK(acl_model_state_write(m, before, size, err, sizeof err) == 0, "state: %s", err);
        motion(1.0, P);
        err[0] = '\0';
        CHECK(acl_model_step(m, P, 5e-3, err, sizeof err) != 0, "accepted");
        CHECK(strstr(err, names[is]) && strstr(err, "gave up") && strstr(err, "into the communication step") &&
                  strstr(err, "step too small"),
              "message '%s'", err);
        CHECK(acl_model_state_write(m, after, size, err, sizeof err) == 0 && memcmp(before, after, size) == 0,
              "the state changed");
        const AclOutputs *o = acl_model_outputs(m);
        CHECK(o->steps == o0.steps && o->rejectedSteps == o0.rejectedSteps && o->iterations == o0.iterations &&
                  o->tibiaF[0] == o0.tibiaF[0],
              "the outputs changed");
        free(before);
        free(after);
        acl_model_free(m);
    }
}

/* ------------------------------------------------------------------ */
/* The work budget */

/* For every solver, a step that takes W > 1e4 particle evaluations at the
 * default workBudget is refused at workBudget 1e4 (the least accepted) with a
 * message naming it, at once (the work within one Newton iteration's of the
 * budget: no retries), the state and the outputs bit for bit as before; the
 * same step then succeeds at the default budget, as on a model that never
 * saw the refusal.  An initialization over its budget fails alike. */
static void test_work_budget(void)
{
    static const int solvers[4] = {ACL_SOLVER_QUASISTATIC, ACL_SOLVER_IMPLICIT, ACL_SOLVER_EXPLICIT,
                                   ACL_SOLVER_BACKWARD_EULER};
    for (int is = 0; is < 4; is++) {
        snprintf(g_ctx, sizeof g_ctx, "work budget, solver %d", solvers[is]);
        AclParams p = soft_params(solvers[is]);
        /* enough work for the step at a budget of 1e4, little enough at the default */
        const int M = p.particlesPerFiber = solvers[is] == ACL_SOLVER_QUASISTATIC ? 300 : 20;
        double P0[12], P1[12];
        motion(0.0, P0);
        motion(1.0, P1);
        Spec *sp = soft_ligament();
        AclModel *ref = create(sp, &p, P0), *m = create(sp, &p, P0);
        free(sp);
        if (!ref || !m) {
            acl_model_free(ref);
            acl_model_free(m);
            continue;
        }
        char err[512] = "";
        CHECK(acl_model_step(ref, P1, 0.05, err, sizeof err) == 0, "reference step: %s", err);
        const double W = ref->budget.work;
        CHECK(W > 1e4, "the step takes only %.0f particle evaluations", W);
        size_t n0, n1;
        unsigned char *before = state_of(m, &n0);
        AclOutputs o0 = *acl_model_outputs(m);
        double force0 = o0.fiberForce[0], shape0 = o0.fiberShape[5];
        m->lig.p.workBudget = 1e4;
        err[0] = '\0';
        CHECK(acl_model_step(m, P1, 0.05, err, sizeof err) != 0, "accepted at workBudget 1e4");
        CHECK(strstr(err, "work budget") && strstr(err, "workBudget = 10000"), "message '%s'", err);
        CHECK(m->budget.work <= 1e4 + 200.0 * SOFT_NF * M, "%.0f particle evaluations before the refusal",
              m->budget.work);
        m->lig.p.workBudget = ref->lig.p.workBudget; /* the state holds the parameters */
        unsigned char *after = state_of(m, &n1);
        CHECK(before && after && n0 == n1 && memcmp(before, after, n0) == 0, "the state changed");
        const AclOutputs *o = acl_model_outputs(m);
        CHECK(o->fiberForce[0] == force0 && o->fiberShape[5] == shape0 && o->energy == o0.energy &&
                  o->iterations == o0.iterations,
              "the outputs changed");
        CHECK(acl_model_step(m, P1, 0.05, err, sizeof err) == 0, "after the refusal: %s", err);
        CHECK(memcmp(acl_model_particles(m, 0), acl_model_particles(ref, 0), 3 * M * sizeof(double)) == 0,
              "the step after the refusal differs from the reference");
        free(before);
        free(after);
        acl_model_free(ref);
        acl_model_free(m);
    }
    snprintf(g_ctx, sizeof g_ctx, "work budget of an initialization");
    AclParams p = soft_params(ACL_SOLVER_QUASISTATIC);
    p.workBudget = 1e4;
    p.particlesPerFiber = 200; /* relaxing 3 x 200 particles from the digitized shape takes more */
    double P[12];
    motion(1.0, P);
    Spec *sp = soft_ligament();
    char err[512] = "";
    AclModel *m = acl_model_create(&sp->s, &p, P, NULL, err, sizeof err);
    free(sp);
    CHECK(m == NULL && strstr(err, "no equilibrium at the initial pose: work budget"), "created, or '%s'", err);
    acl_model_free(m);
}

int main(void)
{
    test_work_budget();
    test_step_to_take();
    test_give_up();
    test_internal_steps();
    test_rejections();
    return check_finish();
}
