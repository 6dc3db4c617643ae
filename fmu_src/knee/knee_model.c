/* The knee model: inputs, outputs, state and the backward Euler step
 * (knee_model.h). */
#include "knee_internal.h"

#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pose.h"

int knee_check_inputs(const KneeInputs *in, char *err, size_t n)
{
    if (!in) return knee_fail(err, n, KNEE_EINVAL, "knee inputs: NULL");
    if (!(in->flexion >= KNEE_FLEXION_MIN && in->flexion <= KNEE_FLEXION_MAX))
        return knee_fail(err, n, KNEE_EINVAL, "input flexion = %.17g rad is outside the accepted range [%g, %g]",
                         in->flexion, KNEE_FLEXION_MIN, KNEE_FLEXION_MAX);
    const struct {
        const char *name;
        const double *v;
        int n, cols;
        double bound;
    } vec[5] = {{"load.F", in->loadF, 3, 0, KNEE_LOAD_F_MAX},
                {"load.M", in->loadM, 3, 0, KNEE_LOAD_M_MAX},
                {"acl.F", in->aclF, 3, 0, KNEE_ACL_F_MAX},
                {"acl.M", in->aclM, 3, 0, KNEE_ACL_M_MAX},
                {"acl.K", in->aclK, 36, 6, KNEE_ACL_K_MAX}};
    for (int a = 0; a < 5; a++)
        for (int i = 0; i < vec[a].n; i++) {
            double x = vec[a].v[i];
            if (x >= -vec[a].bound && x <= vec[a].bound) continue; /* NaN fails too */
            char index[32];
            if (vec[a].cols)
                snprintf(index, sizeof index, "%d,%d", i / vec[a].cols + 1, i % vec[a].cols + 1);
            else
                snprintf(index, sizeof index, "%d", i + 1);
            return knee_fail(err, n, KNEE_EINVAL, "input %s[%s] = %.17g is %s [%g, %g]", vec[a].name, index, x,
                             isfinite(x) ? "outside the accepted range" : "not finite; accepted range", -vec[a].bound,
                             vec[a].bound);
        }
    return KNEE_OK;
}

void knee_compute_outputs(KneeModel *m, int iterations)
{
    KneeOutputs *o = &m->out;
    KneeKinematics k;
    knee_kinematics(&m->p, m->flexion, m->q, &k);
    memcpy(o->r, k.r, sizeof o->r);
    memcpy(o->R, k.R, sizeof o->R);
    memcpy(o->q, m->q, sizeof o->q);
    memcpy(o->qdot, m->v, sizeof o->qdot);
    double E = 0.0;
    for (int i = 0; i < 5; i++) {
        o->restraintQ[i] = -knee_damping(&m->p, i) * m->v[i];
        for (int j = 0; j < 5; j++) E += 0.5 * m->v[i] * m->M[5 * i + j] * m->v[j];
    }
    for (int i = 0; i < KNEE_N_RESTRAINTS; i++) {
        int c = KNEE_RESTRAINT_INFO[i].coordinate;
        double sigma = KNEE_RESTRAINT_INFO[i].direction, e;
        double f = knee_restraint_law(&m->p.restraint[i], sigma * m->q[c] - m->p.restraint[i].slack, NULL, &e);
        o->restraintQ[c] -= sigma * f;
        E += e;
        if (i == KNEE_CONTACT) o->contactForce = f;
    }
    memset(o->ligamentsF, 0, sizeof o->ligamentsF);
    memset(o->ligamentsM, 0, sizeof o->ligamentsM);
    for (int i = 0; i < KNEE_N_LIGAMENTS; i++) {
        double F[3], M[3], e = 0.0;
        if (!m->p.ligaments) {
            o->ligamentForce[i] = o->ligamentStrain[i] = 0.0;
            continue;
        }
        o->ligamentForce[i] = knee_strand(&KNEE_LIGAMENTS[i], &k, o->restraintQ, NULL, &o->ligamentStrain[i], F, M, &e);
        E += e;
        for (int j = 0; j < 3; j++) o->ligamentsF[j] += F[j], o->ligamentsM[j] += M[j];
    }
    acl_mat3_vec(k.RF, o->restraintQ, o->restraintF);
    for (int i = 0; i < 3; i++) o->restraintM[i] = o->restraintQ[KNEE_AX] * k.ax[i] + o->restraintQ[KNEE_AY] * k.ay[i];
    o->energy = E;
    o->iterations = iterations;
}

/* ------------------------------------------------------------------ */
/* Model */

KneeModel *knee_model_create(const KneeParams *p, const KneeInputs *in, char *err, size_t errLen)
{
    if (knee_params_check(p, err, errLen) || knee_check_inputs(in, err, errLen)) return NULL;
    KneeModel *m = calloc(1, sizeof *m);
    if (!m) {
        knee_fail(err, errLen, KNEE_EINVAL, "out of memory");
        return NULL;
    }
    m->p = *p;
    knee_mass_matrix(p, m->M);
    m->flexion = in->flexion;
    knee_compute_outputs(m, 0);
    return m;
}

void knee_model_free(KneeModel *m) { free(m); }

const KneeOutputs *knee_model_outputs(const KneeModel *m) { return &m->out; }

void knee_model_get_state(const KneeModel *m, double s[KNEE_STATE_DOUBLES])
{
    memcpy(s, m->q, sizeof m->q);
    memcpy(s + 5, m->v, sizeof m->v);
    s[10] = m->flexion;
    s[11] = m->out.iterations;
}

int knee_model_set_state(KneeModel *m, const double s[KNEE_STATE_DOUBLES], char *err, size_t errLen)
{
    if (!m || !s) return knee_fail(err, errLen, KNEE_EINVAL, "knee_model_set_state: NULL argument");
    for (int i = 0; i < KNEE_STATE_DOUBLES; i++)
        if (!isfinite(s[i]))
            return knee_fail(err, errLen, KNEE_EINVAL, "knee state[%d] = %g is not finite", i + 1, s[i]);
    if (s[10] < KNEE_FLEXION_MIN || s[10] > KNEE_FLEXION_MAX)
        return knee_fail(err, errLen, KNEE_EINVAL, "knee state flexion = %g rad is outside the accepted range [%g, %g]",
                         s[10], KNEE_FLEXION_MIN, KNEE_FLEXION_MAX);
    if (!(s[11] >= 0.0 && s[11] <= INT_MAX && s[11] == floor(s[11])))
        return knee_fail(err, errLen, KNEE_EINVAL, "knee state iterations = %g is not a whole number >= 0", s[11]);
    memcpy(m->q, s, sizeof m->q);
    memcpy(m->v, s + 5, sizeof m->v);
    m->flexion = s[10];
    knee_compute_outputs(m, (int)s[11]);
    return KNEE_OK;
}

/* Solves A x = b (5x5) by LU with partial pivoting; A and b are destroyed.
 * Returns nonzero if A is singular. */
static int solve5(double A[25], double b[5], double x[5])
{
    for (int c = 0; c < 5; c++) {
        int piv = c;
        for (int i = c + 1; i < 5; i++)
            if (fabs(A[5 * i + c]) > fabs(A[5 * piv + c])) piv = i;
        if (!(fabs(A[5 * piv + c]) > 0.0)) return 1;
        if (piv != c) {
            for (int j = 0; j < 5; j++) {
                double t = A[5 * c + j];
                A[5 * c + j] = A[5 * piv + j];
                A[5 * piv + j] = t;
            }
            double t = b[c];
            b[c] = b[piv];
            b[piv] = t;
        }
        for (int i = c + 1; i < 5; i++) {
            double l = A[5 * i + c] / A[5 * c + c];
            for (int j = c; j < 5; j++) A[5 * i + j] -= l * A[5 * c + j];
            b[i] -= l * b[c];
        }
    }
    for (int i = 4; i >= 0; i--) {
        double s = b[i];
        for (int j = i + 1; j < 5; j++) s -= A[5 * i + j] * x[j];
        x[i] = s / A[5 * i + i];
    }
    return 0;
}

typedef struct {
    const KneeModel *m;
    const KneeInputs *in;
    const double *r0, *R0;
    double flexion, h;
    const double *q0, *v0;
} Substep;

/* G(dv) = M dv / h - Q(q0 + h (v0 + dv), v0 + dv), the Jacobian of Q and the
 * scale S; returns |G|_2 (NaN/inf if anything is not finite). */
static double residual(const Substep *s, const double dv[5], double G[5], double dQdq[25], double *S)
{
    double q[5], v[5], Q[5];
    for (int i = 0; i < 5; i++) {
        v[i] = s->v0[i] + dv[i];
        q[i] = s->q0[i] + s->h * v[i];
    }
    knee_total_force(&s->m->p, s->in, s->r0, s->R0, s->flexion, q, v, Q, dQdq, S);
    double n2 = 0.0;
    for (int i = 0; i < 5; i++) {
        double a = 0.0;
        for (int j = 0; j < 5; j++) a += s->m->M[5 * i + j] * dv[j];
        a /= s->h;
        *S = fmax(*S, fabs(a));
        G[i] = a - Q[i];
        n2 += G[i] * G[i];
    }
    for (int i = 0; i < 25; i++)
        if (!isfinite(dQdq[i])) return NAN;
    return sqrt(n2);
}

static double max5(const double a[5]) { return knee_absmax(a, 5, 0.0); }

/* Newton's method for one substep: on success q, v hold the new state and
 * *iters is incremented. */
static int substep(const Substep *s, double q[5], double v[5], int *iters, int k, int n, char *err, size_t errLen)
{
    const KneeParams *p = &s->m->p;
    double dv[5] = {0}, G[5], dQdq[25], S;
    double norm = residual(s, dv, G, dQdq, &S);
    for (int it = 0;; it++) {
        if (!isfinite(norm))
            return knee_fail(err, errLen, KNEE_ESOLVER,
                             "non-finite generalized force or Jacobian in substep %d of %d (flexion %.6g rad)", k, n,
                             s->flexion);
        if (max5(G) <= p->tolerance * S) break;
        if (it == p->maxIterations)
            return knee_fail(err, errLen, KNEE_ESOLVER,
                             "Newton did not converge in substep %d of %d (flexion %.6g rad): residual %.3g > "
                             "tolerance %.3g x force scale %.3g after %d iterations",
                             k, n, s->flexion, max5(G), p->tolerance, S, it);
        double A[25], b[5], step[5];
        for (int i = 0; i < 5; i++) {
            b[i] = -G[i];
            for (int j = 0; j < 5; j++) A[5 * i + j] = s->m->M[5 * i + j] / s->h - s->h * dQdq[5 * i + j];
            A[6 * i] += knee_damping(p, i);
        }
        if (solve5(A, b, step))
            return knee_fail(err, errLen, KNEE_ESOLVER, "singular Newton matrix in substep %d of %d (flexion %.6g rad)",
                             k, n, s->flexion);
        /* Backtracking on |G|: the exact Jacobian makes the Newton direction
         * one of descent wherever G is differentiable (G is C1). */
        double alpha = 1.0, trial[5], Gt[5], dQt[25], St, nt;
        for (;;) {
            for (int i = 0; i < 5; i++) trial[i] = dv[i] + alpha * step[i];
            nt = residual(s, trial, Gt, dQt, &St);
            if (isfinite(nt) && (nt <= (1.0 - 1e-4 * alpha) * norm || max5(Gt) <= p->tolerance * St)) break;
            alpha *= 0.5;
            if (alpha < 1e-6)
                return knee_fail(err, errLen, KNEE_ESOLVER,
                                 "Newton line search found no decrease of the residual %.3g in substep %d of %d "
                                 "(flexion %.6g rad, iteration %d)",
                                 norm, k, n, s->flexion, it + 1);
        }
        memcpy(dv, trial, sizeof dv);
        memcpy(G, Gt, sizeof G);
        memcpy(dQdq, dQt, sizeof dQdq);
        S = St;
        norm = nt;
        ++*iters;
    }
    for (int i = 0; i < 5; i++) {
        v[i] = s->v0[i] + dv[i];
        q[i] = s->q0[i] + s->h * v[i];
    }
    return KNEE_OK;
}

int knee_model_step(KneeModel *m, const KneeInputs *in, double h, char *err, size_t errLen)
{
    if (!m) return knee_fail(err, errLen, KNEE_EINVAL, "knee_model_step: NULL model");
    if (knee_check_inputs(in, err, errLen)) return KNEE_EINVAL;
    if (!(isfinite(h) && h > 0.0))
        return knee_fail(err, errLen, KNEE_EINVAL, "communication step size h = %g s must be finite and > 0", h);
    double ratio = h / m->p.maxStep;
    if (!(ratio <= KNEE_MAX_SUBSTEPS))
        return knee_fail(err, errLen, KNEE_EINVAL, "h / maxStep = %g / %g exceeds %d substeps", h, m->p.maxStep,
                         KNEE_MAX_SUBSTEPS);
    int n = (int)ceil(ratio * (1.0 - 1e-9));
    if (n < 1) n = 1;

    KneeKinematics k0;
    knee_kinematics(&m->p, m->flexion, m->q, &k0);
    double q[5], v[5], q0[5], v0[5];
    memcpy(q, m->q, sizeof q);
    memcpy(v, m->v, sizeof v);
    int iters = 0;
    Substep s = {m, in, k0.r, k0.R, 0.0, h / n, q0, v0};
    for (int i = 1; i <= n; i++) {
        memcpy(q0, q, sizeof q);
        memcpy(v0, v, sizeof v);
        s.flexion = i == n ? in->flexion : m->flexion + (in->flexion - m->flexion) * ((double)i / n);
        int rc = substep(&s, q, v, &iters, i, n, err, errLen);
        if (rc) return rc;
    }
    for (int i = 0; i < 5; i++)
        if (!isfinite(q[i]) || !isfinite(v[i]))
            return knee_fail(err, errLen, KNEE_ESOLVER, "non-finite state after the step");
    memcpy(m->q, q, sizeof q);
    memcpy(m->v, v, sizeof v);
    m->flexion = in->flexion;
    knee_compute_outputs(m, iters);
    return KNEE_OK;
}
