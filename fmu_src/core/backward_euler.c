/* Backward Euler, written as the minimization of the incremental potential
 * (energy.c): the solver backwardEuler at a fixed internal step, and the
 * step each SDIRK stage takes (sdirk.c). */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model_internal.h"

#define MAX_BISECTIONS 12 /* internal-step halvings: at least 1/4096 of maxStep */

/* One backward Euler step of length h to `pose` from the state (x, v), the
 * damping directions frozen at the start (dirAtGuess = 0) or at the Newton
 * guess x + h v (1: the SDIRK stages, where the start is no state). */
int acl_implicit_substep(AclModel *m, const double pose[12], double h, int dirAtGuess, char *err, size_t errLen)
{
    size_t n = acl_state_length(m);
    memcpy(m->work.x0, m->state.x, n * sizeof(double));
    memcpy(m->work.v0, m->state.v, n * sizeof(double));
    for (size_t k = 0; k < n; k++) m->state.x[k] += h * m->state.v[k];
    acl_place_pose(m, m->state.x, pose);
    memcpy(m->work.xDir, dirAtGuess ? m->state.x : m->work.x0, n * sizeof(double));
    AclImplicitStep step = {h, m->work.x0, m->work.v0, m->work.xDir};
    int fail = 0;
    if (acl_coupled(m))
        fail = acl_minimize(m, &step, 0, m->lig.N, err, errLen);
    else
        for (int f = 0; f < m->lig.N && !fail; f++) fail = acl_minimize(m, &step, f, f + 1, err, errLen);
    if (fail) {
        memcpy(m->state.x, m->work.x0, n * sizeof(double));
        memcpy(m->state.v, m->work.v0, n * sizeof(double));
        return 1;
    }
    for (size_t k = 0; k < n; k++) m->state.v[k] = (m->state.x[k] - m->work.x0[k]) / h;
    return 0;
}

/* Backward Euler from the current pose to `target` over h seconds, pose
 * interpolated across the step, internal steps <= maxStep, halved on failure. */
int acl_backward_euler_path(AclModel *m, const double target[12], double h, char *err, size_t errLen)
{
    double from[12], pose[12];
    memcpy(from, m->state.pose, sizeof from);
    double n = ceil(h / m->lig.p.maxStep * (1.0 - 1e-12));
    if (n > acl_max_internal_steps(m)) {
        snprintf(err, errLen,
                 "backwardEuler: the communication step of %g s needs %.3g internal steps of maxStep "
                 "= %g s, more than %.0f (for %d x %d particles): take a shorter communication step or a larger "
                 "maxStep",
                 h, n, m->lig.p.maxStep, acl_max_internal_steps(m), m->lig.N, m->lig.M);
        return 1;
    }
    double dsMax = 1.0 / (n < 1.0 ? 1.0 : n), ds = dsMax, done = 0.0;
    while (done < 1.0) {
        double s = fmin(1.0, done + ds);
        if (1.0 - s < 1e-12) s = 1.0;
        acl_interpolate_to(from, target, s, pose);
        if (acl_implicit_substep(m, pose, (s - done) * h, 0, err, errLen) == 0) {
            done = s;
            memcpy(m->state.pose, pose, sizeof pose);
            ds = fmin(2.0 * ds, dsMax);
            m->state.st.steps++;
            continue;
        }
        m->state.st.rejected++;
        ds *= 0.5;
        if (m->budget.spent || ds < dsMax / (1 << MAX_BISECTIONS)) return 1;
        acl_log(m, ACL_LOG_DEBUG, "backward Euler: halving the internal step to %g s (%s)", ds * h, err);
    }
    return 0;
}
