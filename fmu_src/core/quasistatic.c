/* The quasistatic solver: the equilibrium at each pose, followed along the
 * path of poses with a secant predictor and bisection of the pose increment. */
#include <math.h>
#include <string.h>

#include "model_internal.h"
#include "pose.h"
#include "vec3.h"

#define MAX_BISECTIONS 12 /* pose-increment halvings: at least 1/4096 of a step */

/* Equilibrium at the pose of m->state.x's tibial insertions: fibers are
 * independent, so each fiber is minimized on its own. */
static int solve_static(AclModel *m, char *err, size_t errLen)
{
    for (int f = 0; f < m->lig.N; f++)
        if (acl_minimize(m, NULL, f, f + 1, err, errLen)) return 1;
    return 0;
}

/* Polyline length of fiber f with its particles' deviations from the chord
 * (a + t c) scaled by sigma. */
static double scaled_length(const AclModel *m, int f, const double a[3], const double c[3], double sigma)
{
    const int M = m->lig.M;
    double len = 0.0, prev[3], cur[3];
    memcpy(prev, a, sizeof prev);
    for (int j = 1; j < M; j++) {
        const double *xj = m->state.x + 3 * ((size_t)f * (size_t)M + (size_t)j);
        double t = (double)j / (M - 1);
        for (int k = 0; k < 3; k++) cur[k] = a[k] + t * c[k] + sigma * (xj[k] - a[k] - t * c[k]);
        len += v3_dist(cur, prev);
        memcpy(prev, cur, sizeof prev);
    }
    return len;
}

/* With the ground substance, a fiber whose anchors are no farther apart than
 * its segments' rest lengths is slack: it lies at its anchors, where every
 * term of its energy is zero and stationary. */
static int anchors_slack(const AclModel *m, int f)
{
    const int M = m->lig.M;
    if (!acl_has_matrix(m)) return 0;
    const double *p = acl_particle(m, m->work.anchor, f, 0);
    for (int s = 0; s < M - 1; s++)
        if (v3_dist(p + 3 * s, p + 3 * (s + 1)) > m->lig.axial[f * (M - 1) + s].d0) return 0;
    return 1;
}

/* The equilibria the predictor extrapolates: k = 0 the current, 1..ACL_HISTORY earlier ones. */
static double *equilibrium(const AclModel *m, int k, int f)
{
    double *const at[ACL_HISTORY + 1] = {m->state.x, m->state.xPrev, m->state.xPrev2};
    return acl_particle(m, at[k], f, 0);
}

/* The weights w (ACL_HISTORY + 1) of the extrapolation of fiber f's
 * equilibria to the pose where its tibial insertion moves by d: the
 * Lagrange polynomial through the last ones in the insertion's path length,
 * of the highest degree whose earlier moves go the same way at comparable
 * lengths (a secant at least).  The new point is the projection of d on the
 * last move, s times it (0 < s <= 2).  0 (w = the current equilibrium)
 * where there is no history or no move along it. */
static int extrapolation_weights(const AclModel *m, int f, const double d[3], double floor, double *w)
{
    const int M = m->lig.M;
    double tau[ACL_HISTORY + 1] = {0.0}, last[3], prev[3];
    for (int k = 0; k <= ACL_HISTORY; k++) w[k] = k == 0;
    if (m->state.history < 1) return 0;
    v3_sub(equilibrium(m, 0, f) + 3 * (M - 1), equilibrium(m, 1, f) + 3 * (M - 1), last);
    double l1 = v3_norm(last);
    if (!(l1 > floor)) return 0;
    double s = fmin(v3_dot(d, last) / (l1 * l1), 2.0);
    if (!(s > 0.0)) return 0;
    int nodes = 2;
    tau[1] = -l1;
    memcpy(prev, last, sizeof prev);
    for (; nodes <= m->state.history; nodes++) {
        double move[3];
        v3_sub(equilibrium(m, nodes - 1, f) + 3 * (M - 1), equilibrium(m, nodes, f) + 3 * (M - 1), move);
        double l = v3_norm(move), lp = v3_norm(prev);
        if (!(l > 0.25 * lp && l < 4.0 * lp && v3_dot(move, prev) > 0.0)) break;
        tau[nodes] = tau[nodes - 1] - l;
        memcpy(prev, move, sizeof prev);
    }
    const double t = s * l1;
    for (int k = 0; k < nodes; k++) {
        w[k] = 1.0;
        for (int q = 0; q < nodes; q++)
            if (q != k) w[k] *= (t - tau[q]) / (tau[k] - tau[q]);
    }
    return 1;
}

/* With the ground substance: fiber f from its anchors instead of the
 * extrapolation where their energy is lower (a fiber going slack, where
 * the extrapolation of its taut equilibria overshoots; without this, one
 * step of anterior_laxity_acld at 80 particles with the linear law needs
 * more than 100 iterations: buildscripts/solver_iterations.py). */
static void start_nearer(AclModel *m, int f)
{
    const int M = m->lig.M;
    double *xf = acl_particle(m, m->state.x, f, 0), *trial = acl_particle(m, m->work.xTrial, f, 0);
    memcpy(trial, xf, 3 * (size_t)M * sizeof(double));
    memcpy(trial + 3, acl_particle(m, m->work.anchor, f, 1), 3 * (size_t)(M - 2) * sizeof(double));
    double extrapolated = acl_objective(m, NULL, m->state.x, f, f + 1, NULL, 0, NULL);
    if (acl_objective(m, NULL, m->work.xTrial, f, f + 1, NULL, 0, NULL) < extrapolated)
        memcpy(xf, trial, 3 * (size_t)M * sizeof(double));
}

/* Predictor for a new pose.  With the ground substance, a slack fiber is
 * put at its anchors (anchors_slack).  Along a path of poses the
 * extrapolation of the last equilibria (extrapolation_weights) predicts the
 * next one; the part of the tibial insertion's move it does not cover is
 * spread affinely (particle j by j/(M-1)).  Without a usable history, in the
 * paper's model a fiber whose chord is shorter than its rest length is slack
 * and bends at nearly constant length, so its deviation from the chord is
 * scaled until its length is the rest length (a straight one is bowed
 * first). */
static void predict(AclModel *m, const double pose[12])
{
    const int M = m->lig.M;
    acl_place_matrix(m, pose);
    for (int f = 0; f < m->lig.N; f++) {
        double *a = acl_particle(m, m->state.x, f, 0), *tib = acl_particle(m, m->state.x, f, M - 1), d[3], c[3],
               target[3];
        acl_pose_apply(pose, m->lig.tibiaLocal + 3 * f, target);
        if (anchors_slack(m, f)) { /* the equilibrium itself */
            memcpy(a + 3, acl_particle(m, m->work.anchor, f, 1), 3 * (size_t)(M - 2) * sizeof(double));
            memcpy(tib, target, sizeof target);
            continue;
        }
        v3_sub(target, tib, d);
        /* a displacement below 1e-9 of a segment is rounding (of a pose
         * composed in another frame, say): no motion, no direction */
        double floor = 1e-9 * m->lig.axial[f * (M - 1)].d0;
        if (v3_norm(d) <= floor) { /* unmoved: start from the equilibrium itself */
            memcpy(tib, target, sizeof target);
            continue;
        }
        double w[ACL_HISTORY + 1], e[3]; /* e: what the extrapolation leaves of the insertion's move */
        int extrapolated = extrapolation_weights(m, f, d, floor, w);
        memcpy(e, target, sizeof e);
        for (int q = 0; q <= ACL_HISTORY; q++)
            for (int k = 0; k < 3; k++) e[k] -= w[q] * equilibrium(m, q, f)[3 * (M - 1) + k];
        for (int j = 1; j < M; j++) {
            double xj[3] = {0, 0, 0};
            for (int q = 0; q <= ACL_HISTORY; q++)
                if (w[q] != 0.0)
                    for (int k = 0; k < 3; k++) xj[k] += w[q] * equilibrium(m, q, f)[3 * j + k];
            for (int k = 0; k < 3; k++) a[3 * j + k] = xj[k] + e[k] * j / (M - 1);
        }
        memcpy(tib, target, sizeof target);
        if (acl_has_matrix(m)) start_nearer(m, f);
        if (extrapolated) continue;
        double rest = acl_rest_length(m, f);
        v3_sub(tib, a, c);
        if (M <= 2 || v3_norm(c) >= rest) continue;
        if (scaled_length(m, f, a, c, 1.0) < v3_norm(c) * (1.0 + 1e-9) && !acl_buckle_kick(m, f)) continue;
        double lo = 0.0, hi = 1.0;
        while (scaled_length(m, f, a, c, hi) < rest && hi < 1e6) hi *= 2.0;
        for (int it = 0; it < 60; it++) {
            double mid = 0.5 * (lo + hi);
            if (scaled_length(m, f, a, c, mid) < rest)
                lo = mid;
            else
                hi = mid;
        }
        for (int j = 1; j < M - 1; j++) {
            double *xj = acl_particle(m, m->state.x, f, j), t = (double)j / (M - 1);
            for (int k = 0; k < 3; k++) xj[k] = a[k] + t * c[k] + hi * (xj[k] - a[k] - t * c[k]);
        }
    }
}

/* Quasistatic path following from the current pose to `target`: solve at
 * the target; where Newton fails, halve the pose increment (and grow it back
 * after successes). */
int acl_static_path(AclModel *m, const double target[12], char *err, size_t errLen)
{
    size_t n = acl_state_length(m);
    double from[12], pose[12];
    memcpy(from, m->state.pose, sizeof from);
    double done = 0.0, ds = 1.0;
    while (done < 1.0) {
        double s = fmin(1.0, done + ds);
        acl_interpolate_to(from, target, s, pose);
        memcpy(m->work.x0, m->state.x, n * sizeof(double));
        predict(m, pose);
        if (solve_static(m, err, errLen) == 0) {
            memcpy(m->state.xPrev2, m->state.xPrev, n * sizeof(double));
            memcpy(m->state.xPrev, m->work.x0, n * sizeof(double));
            m->state.history = m->state.history < ACL_HISTORY ? m->state.history + 1 : ACL_HISTORY;
            done = s;
            memcpy(m->state.pose, pose, sizeof pose);
            ds *= 2.0;
            m->state.st.steps++;
            continue;
        }
        memcpy(m->state.x, m->work.x0, n * sizeof(double));
        m->state.st.rejected++;
        ds *= 0.5;
        if (m->budget.spent || ds < 1.0 / (1 << MAX_BISECTIONS)) return 1;
        acl_log(m, ACL_LOG_DEBUG, "quasistatic: halving the pose increment to %g (%s)", ds, err);
    }
    return 0;
}
