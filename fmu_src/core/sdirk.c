/* The solver implicit: the adaptive 2-stage SDIRK of Alexander (L-stable,
 * order 2), each stage a backward Euler step (backward_euler.c) with the
 * damping directions frozen at its Newton guess, which is second-order
 * accurate, so that freezing the directions keeps order 2. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model_internal.h"
#include "number_text.h"
#include "pose.h"
#include "vec3.h"

#define SDIRK_GAMMA 0.29289321881345247560 /* 1 - sqrt(2)/2 */

/* Normalized local error of an SDIRK step, e_x = gamma H (v_2 - v_1) for
 * every free particle relative to absTol + relTol L_f (L_f the rest length of
 * the particle's fiber); the Euclidean norm per particle, which does not depend on
 * the frame. */
static double sdirk_error(const AclModel *m, double gH)
{
    const int M = m->lig.M;
    double worst = 0.0;
    for (int f = 0; f < m->lig.N; f++) {
        double e[3], scale = m->lig.p.absTol + m->lig.p.relTol * acl_rest_length(m, f);
        for (int j = 1; j < M - 1; j++) {
            size_t k = 3 * ((size_t)f * (size_t)M + (size_t)j);
            for (int q = 0; q < 3; q++) e[q] = gH * (m->state.v[k + q] - m->work.vStage[k + q]);
            worst = fmax(worst, v3_norm(e) / scale);
        }
    }
    return worst;
}

/* Sets the tibial insertions of (x, v) for an SDIRK stage of length gH
 * ending at `pose`, fraction s of the communication step of h seconds from
 * `from` to `target`: v to their velocity u along the pose path (a central
 * difference of it, O(1e-8) relative), x to their position minus gH u.  The
 * stage, a backward Euler step from there, then places them at the pose and
 * takes u as their velocity: the stage sees the insertions' motion at its
 * own time, as a Runge-Kutta method must for a driven system (the stage
 * difference quotient alone would be the mean velocity over the stage, an
 * error of order H that the damping would carry into the result). */
static void drive_insertions(AclModel *m, const double from[12], const double target[12], double h, double s,
                             const double pose[12], double gH)
{
    const double ds = 1e-4;
    double pa[12], pb[12];
    acl_pose_interpolate(from, target, s - ds, pa);
    acl_pose_interpolate(from, target, s + ds, pb);
    for (int f = 0; f < m->lig.N; f++) {
        double a[3], b[3], *x = acl_particle(m, m->state.x, f, m->lig.M - 1),
                           *v = acl_particle(m, m->state.v, f, m->lig.M - 1);
        const double *local = m->lig.tibiaLocal + 3 * f;
        acl_pose_apply(pa, local, a);
        acl_pose_apply(pb, local, b);
        acl_pose_apply(pose, local, x);
        for (int k = 0; k < 3; k++) {
            v[k] = (b[k] - a[k]) / (2.0 * ds * h);
            x[k] -= gH * v[k];
        }
    }
}

/* The two stages of an SDIRK step of length H, the stages ending at
 * fractions s1 and s2 of the communication step, from the state (x, v)
 * saved in (xn, vn); see sdirk_step. */
static int sdirk_stages(AclModel *m, const double from[12], const double target[12], double h, double s1, double s2,
                        double H, double pose[12], char *err, size_t errLen)
{
    const size_t n = acl_state_length(m);
    const double g = SDIRK_GAMMA, gH = g * H;
    acl_interpolate_to(from, target, s1, pose);
    drive_insertions(m, from, target, h, s1, pose, gH);
    if (acl_implicit_substep(m, pose, gH, 1, err, errLen)) return 1;
    memcpy(m->work.vStage, m->state.v, n * sizeof(double));
    for (size_t k = 0; k < n; k++) {
        m->state.x[k] = m->work.xn[k] + (1.0 - g) * H * m->work.vStage[k];
        m->state.v[k] = m->work.vn[k] + (1.0 - g) / g * (m->work.vStage[k] - m->work.vn[k]);
    }
    acl_interpolate_to(from, target, s2, pose);
    drive_insertions(m, from, target, h, s2, pose, gH);
    return acl_implicit_substep(m, pose, gH, 1, err, errLen);
}

/* One step of the 2-stage SDIRK of Alexander of length H from t (seconds
 * into the communication step of h from `from` to `target`), from the state
 * (x, v), which it saves in (xn, vn).  Stage i solves x_i = xhat + gamma H v_i,
 * m (v_i - vhat) = gamma H F(x_i, v_i): the backward Euler step of length
 * gamma H from (xhat, vhat).  Stage 1 from (x_n, v_n) to the pose at
 * t + gamma H; stage 2 from xhat = x_n + (1 - gamma) H v_1, vhat = v_n +
 * (1 - gamma) H F_1 / m with F_1 / m = (v_1 - v_n) / (gamma H), to the pose
 * at t + H; the result (stiffly accurate) is stage 2.  The femoral
 * insertions stay (v = 0); the tibial ones are driven (drive_insertions).
 * On success *e is the normalized error estimate and pose the pose at t + H. */
static int sdirk_step(AclModel *m, const double from[12], const double target[12], double h, double t, double H,
                      int last, double pose[12], double *e, char *err, size_t errLen)
{
    const size_t n = acl_state_length(m);
    const double gH = SDIRK_GAMMA * H;
    memcpy(m->work.xn, m->state.x, n * sizeof(double));
    memcpy(m->work.vn, m->state.v, n * sizeof(double));
    int fail = sdirk_stages(m, from, target, h, (t + gH) / h, last ? 1.0 : (t + H) / h, H, pose, err, errLen);
    if (!fail) *e = sdirk_error(m, gH);
    return fail;
}

/* Adaptive SDIRK from the current pose to `target` over h seconds.  An
 * internal step is accepted when its error estimate err <= 1; the next one
 * is H err^(-1/2) 0.9, within [0.2, 2] H (halved after a Newton failure),
 * at most maxStep.  A step shortened to fit the communication step proposes
 * no more than the step planned before, so that the next communication
 * step starts from that. */
int acl_sdirk_path(AclModel *m, const double target[12], double h, char *err, size_t errLen)
{
    const size_t n = acl_state_length(m);
    double from[12], pose[12], t = 0.0, H = m->state.hNext > 0.0 ? m->state.hNext : fmin(m->lig.p.maxStep, h);
    char why[256];
    int rejects = 0;
    memcpy(from, m->state.pose, sizeof from);
    for (;;) {
        int last;
        if (acl_too_many_steps(m, "implicit", t, h, err, errLen)) return 1;
        double dt = acl_step_to_take(t, h, H, &last), e = 0.0;
        int fail = sdirk_step(m, from, target, h, t, dt, last, pose, &e, why, sizeof why);
        if (!fail && e <= 1.0) {
            double grow = e > 0.0 ? 0.9 / sqrt(e) : INFINITY;
            H = dt < H ? fmin(H, dt * fmax(0.2, grow)) : dt * fmin(2.0, fmax(0.2, grow));
            H = fmin(H, m->lig.p.maxStep);
            memcpy(m->state.pose, pose, sizeof pose);
            m->state.st.steps++;
            m->state.st.error = fmax(m->state.st.error, e);
            rejects = 0;
            if (last) break;
            t += dt;
            continue;
        }
        memcpy(m->state.x, m->work.xn, n * sizeof(double));
        memcpy(m->state.v, m->work.vn, n * sizeof(double));
        m->state.st.rejected++;
        rejects++;
        if (m->budget.spent) {
            snprintf(err, errLen, "implicit solver: %s", why);
            return 1;
        }
        if (fail)
            H = 0.5 * dt;
        else {
            H = dt * fmax(0.2, 0.9 / sqrt(e));
            AclNumberText t;
            snprintf(why, sizeof why, "error estimate %s > 1", acl_number_text(e, 1.0, &t));
        }
        if (acl_give_up("implicit", t, h, H, rejects, why, err, errLen)) return 1;
        acl_log(m, ACL_LOG_DEBUG, "implicit: step of %g s at %g s rejected (%s), retrying with %g s", dt, t, why, H);
    }
    m->state.hNext = H;
    return 0;
}
