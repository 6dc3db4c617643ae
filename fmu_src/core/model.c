/* The fiber ACL model: construction, the objective (energy, or the backward
 * Euler incremental potential), the Newton minimizer and the solvers.
 *
 * The quasistatic and implicit solvers minimize a potential over the free
 * knots:
 *   quasistatic:   E(x), the elastic energy.  Its minimizer is the equilibrium
 *                  (the paper's "succession of equilibrium positions", exactly).
 *   backwardEuler: backward Euler written as a minimization,
 *                  Phi(x) = sum m/(2h^2) |x - x0 - h v0|^2 + E(x) + D(x)/h,
 *                  where D is the viscous dissipation potential with damping
 *                  directions frozen at a point xDir (linearly implicit in
 *                  those directions, which keeps Phi a potential); xDir = x0,
 *                  the start of the step.
 *   implicit:      the 2-stage SDIRK of Alexander; each stage is the problem
 *                  above with (x0, v0, h) = (stage start, its velocity,
 *                  gamma H), and xDir its Newton guess, which is second-order
 *                  accurate, so that freezing the directions keeps order 2.
 * The explicit solver evaluates the connector forces instead (forces()).
 * The Hessian of one fiber is block pentadiagonal in its knots and factorized
 * by a banded Cholesky in O(M); inter-fiber viscosity couples fibers, and its
 * off-diagonal blocks are left out of the Newton matrix (the gradient is
 * exact, so the minimizer still converges to the exact backward Euler step). */
#include "acl_model.h"

#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "band.h"
#include "connectors.h"
#include "geometry.h"
#include "pose.h"
#include "spline.h"
#include "params_state.h"
#include "vec3.h"

#define BAND_KD 8            /* block pentadiagonal, 3D knots */
#define MAX_LM_TRIES 16      /* Levenberg-Marquardt shift escalations per iteration */
#define MAX_BACKTRACK 8      /* energy line search halvings of a Newton step */
#define MAX_BISECTIONS 12    /* pose-increment halvings: at least 1/4096 of a step */
#define MAX_BUCKLE_KICKS 2   /* perturbations off a saddle (straight compressed fiber) */
#define ACL_PI 3.14159265358979323846
#define ACL_STRAIGHT_ANGLE 1e-6 /* rad: rest angles below are rounding of a straight fiber */
#define SDIRK_GAMMA 0.29289321881345247560 /* 1 - sqrt(2)/2 */
#define MAX_REJECTS 60       /* adaptive solvers: rejections in a row before giving up */
/* Dynamic solvers: internal steps (accepted or rejected) times knots per
 * communication step.  A communication step that needs more is refused with
 * Discard, so that a doStep is bounded in time (~3 s of CPU: 100000 steps of
 * the default 12 x 20 knots) and the master learns to take shorter ones. */
#define MAX_KNOT_STEPS 2.4e7
/* Input poses: orthonormality errors of tibia.R used as given, and repaired
 * (replaced by the nearest rotation) up to; refused beyond. */
#define ROTATION_EXACT 1e-6
#define ROTATION_REPAIR 1e-3
/* A pose that stretches a fiber beyond this multiple of its rest length is
 * refused: several times the ligament's failure strain (~15-30 %), far
 * outside any motion of the knee, where the linear connectors mean nothing. */
#define MAX_STRETCH 2.0
#define MIN_STEP_RATIO 1e-12 /* adaptive solvers: smallest internal step / communication step */
#define GROW_AFTER 4         /* explicit: accepted steps in a row before dt grows */
#define GROW_FACTOR 1.25

/* Statistics of a step, as AclOutputs gives them. */
typedef struct {
    int iterations, steps, rejected;
    double residual, error;
} StepStats;

struct AclModel {
    AclParams p;
    AclLogger log;
    int N, M;
    AclAxial *axial;      /* N*(M-1) */
    double *phi0, *kb, *mub; /* N*M, interior knots used */
    double *fiberEA;      /* N, N per unit strain, before stiffnessScale */
    double *mu;           /* N, N s/m, axial damping of each segment of a fiber */
    double etaLink, massKnot;
    double *tibiaLocal;   /* 3N, tibial insertions in the tibia frame */
    double pose[12];      /* pose of the current state */

    double *x, *v;        /* 3NM positions and velocities (femur frame) */
    double *x0, *v0;      /* start of the current internal step (implicit: of the stage) */
    double *xDir;         /* where the objective's damping directions are taken */
    double *xn, *vn;      /* implicit and explicit: start of the internal step */
    double *vStage;       /* implicit: the stage-1 velocities */
    double *fStart, *fEnd; /* explicit: knot forces at the start and end of the internal step */
    double *xTrial, *grad, *dir, *backupX, *backupV;
    double *xPrev;        /* quasistatic: the equilibrium before the last one (secant predictor) */
    double *backupPrev;
    int hasPrev;
    double h;             /* internal step of the objective; 0 = static */
    double resFloor;      /* N, residual accepted whatever the tolerance (0 but in implicit substeps) */

    /* Per fiber: the exact Newton matrix (the Hessian of the objective), the
     * magnitude of its compressive geometric stiffness (which makes slack
     * fibers' Hessians indefinite; see minimize) and the factorized matrix. */
    AclBand *bandRaw, *bandSlack, *bandWork;
    int slack;            /* the last assembly put a nonzero term in bandSlack */
    double *bandStore;

    double hNext;         /* implicit and explicit: the next internal step (s); 0 = none yet */
    int grown;            /* explicit: steps accepted in a row since dt last changed */

    StepStats st;         /* of the last step */
    AclOutputs out;
    double *outStore;

    double *jacobian;     /* acl_model_pose_jacobian at the current state, when jacobianValid */
    int jacobianValid;    /* a master asks for it once per output and input direction */
};

/* ------------------------------------------------------------------ */
/* Parameters */

void acl_params_default(AclParams *p)
{
    p->particlesPerFiber = 20;
    p->stiffness = 75000.0; /* paper: 75 N/mm for the whole ligament */
    p->stiffnessScale = 1.0;
    p->damping = 5.0;
    p->bendingStiffness = 1e-6;
    p->bendingDamping = 1e-8;
    p->interFiberViscosity = 2.0; /* paper: "= 2.0" */
    p->mass = 0.035;             /* paper: 35 g */
    p->solver = ACL_SOLVER_QUASISTATIC;
    p->tolerance = 1e-6;
    p->maxStep = 1e-3;
    p->geometryOutputs = 1;
    p->axialLaw = ACL_AXIAL_LINEAR;
    p->transitionStrain = 0.06; /* Blankevoort & Huiskes 1991 */
    p->maxIterations = 100;
    p->relTol = 1e-4;
    p->absTol = 1e-7;
}

/* lo excluded when loOpen, hi excluded when hiOpen */
static int check_range(const char *name, double v, double lo, double hi, int loOpen, int hiOpen, char *err,
                       size_t n)
{
    if (isfinite(v) && (loOpen ? v > lo : v >= lo) && (hiOpen ? v < hi : v <= hi)) return 0;
    snprintf(err, n, "parameter %s = %g is outside the accepted range %s%g, %g%s", name, v,
             loOpen ? "(" : "[", lo, hi, hiOpen ? ")" : "]");
    return 1;
}

static int check_real(const char *name, double v, double lo, double hi, int loOpen, char *err, size_t n)
{
    return check_range(name, v, lo, hi, loOpen, 0, err, n);
}

static int check_int(const char *name, int v, int lo, int hi, char *err, size_t n)
{
    if (v >= lo && v <= hi) return 0;
    snprintf(err, n, "parameter %s = %d is outside the accepted range [%d, %d]", name, v, lo, hi);
    return 1;
}

int acl_params_check(const AclParams *p, char *err, size_t n)
{
    return check_int("particlesPerFiber", p->particlesPerFiber, 2, 2560, err, n) ||
           check_real("stiffness", p->stiffness, 0.0, 1e12, 1, err, n) ||
           check_real("stiffnessScale", p->stiffnessScale, 0.0, 1e3, 1, err, n) ||
           check_real("damping", p->damping, 0.0, 1e9, 0, err, n) ||
           check_real("bendingStiffness", p->bendingStiffness, 0.0, 1e3, 0, err, n) ||
           check_real("bendingDamping", p->bendingDamping, 0.0, 1e3, 0, err, n) ||
           check_real("interFiberViscosity", p->interFiberViscosity, 0.0, 1e9, 0, err, n) ||
           check_real("mass", p->mass, 0.0, 1e3, 1, err, n) ||
           check_int("solver", p->solver, ACL_SOLVER_QUASISTATIC, ACL_SOLVER_BACKWARD_EULER, err, n) ||
           check_real("tolerance", p->tolerance, 1e-12, 1e3, 0, err, n) ||
           check_real("maxStep", p->maxStep, 0.0, 10.0, 1, err, n) ||
           check_int("geometryOutputs", p->geometryOutputs, 0, 1, err, n) ||
           check_int("axialLaw", p->axialLaw, ACL_AXIAL_LINEAR, ACL_AXIAL_BLANKEVOORT, err, n) ||
           check_real("transitionStrain", p->transitionStrain, 0.0, 0.5, 1, err, n) ||
           check_int("maxIterations", p->maxIterations, 1, 100000, err, n) ||
           check_range("relTol", p->relTol, 0.0, 1.0, 1, 1, err, n) ||
           check_real("absTol", p->absTol, 0.0, 1e-2, 1, err, n);
}

/* ------------------------------------------------------------------ */
/* Helpers */

static void logf_(const AclModel *m, AclLogLevel level, const char *fmt, ...)
{
    if (!m->log.message) return;
    char buf[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->log.message(m->log.ctx, level, buf);
}

static inline double *knot(const AclModel *m, double *x, int f, int j)
{
    return x + 3 * ((size_t)f * (size_t)m->M + (size_t)j);
}

/* Rest length of fiber f: the sum of its segments' rest lengths. */
static double rest_length(const AclModel *m, int f)
{
    double rest = 0.0;
    for (int s = 0; s < m->M - 1; s++) rest += m->axial[f * (m->M - 1) + s].d0;
    return rest;
}

static size_t nState(const AclModel *m) { return 3 * (size_t)m->N * (size_t)m->M; }

/* N/m: the ligament's axial stiffness with every fiber straight and taut
 * (the fibers in parallel, each EA / L0). */
static double ligament_stiffness(const AclModel *m)
{
    double k = 0.0;
    for (int f = 0; f < m->N; f++) k += m->p.stiffnessScale * m->fiberEA[f] / rest_length(m, f);
    return k;
}

/* Places the tibial insertions of state x at the given pose. */
static void place_tibia(const AclModel *m, double *x, const double pose[12])
{
    for (int f = 0; f < m->N; f++) acl_pose_apply(pose, m->tibiaLocal + 3 * f, knot(m, x, f, m->M - 1));
}

/* Adds scale * blk (3x3) to band matrix a of one fiber at knots (ja, jb),
 * ja >= jb (the lower triangle is stored); the insertion knots (0 and M-1)
 * are not unknowns and are skipped. */
static void band_block(const AclModel *m, AclBand *a, int ja, int jb, const double blk[9], double scale)
{
    if (jb <= 0 || ja >= m->M - 1) return;
    double b[9];
    for (int k = 0; k < 9; k++) b[k] = scale * blk[k];
    acl_band_add_block(a, ja - 1, jb - 1, b);
}

/* ... to the Newton matrix of fiber f. */
static void add_block(AclModel *m, int f, int ja, int jb, const double blk[9], double scale)
{
    band_block(m, &m->bandRaw[f], ja, jb, blk, scale);
}

/* Symmetric pair term between knots a and b with matrix S (3x3) in band a:
 * blocks [[S, -S], [-S, S]]; jb > ja. */
static void add_pair(const AclModel *m, AclBand *a, int ja, int jb, const double S[9])
{
    band_block(m, a, ja, ja, S, 1.0);
    band_block(m, a, jb, jb, S, 1.0);
    band_block(m, a, jb, ja, S, -1.0);
}

static void outer3(const double a[3], const double b[3], double s, double out[9])
{
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) out[3 * r + c] = s * a[r] * b[c];
}

/* ------------------------------------------------------------------ */
/* The objective over fibers [f0, f1): value, gradient (grad != NULL) and
 * the per-fiber Newton matrices (hess): the exact Hessian in bandRaw and
 * the compressive part of the axial connectors' geometric stiffness,
 * |f|/d (I - n n^T) for f < 0, in bandSlack (m->slack says if any). */

static double objective(AclModel *m, const double *x, int f0, int f1, double *grad, int hess)
{
    const int M = m->M;
    const double h = m->h;
    double total = 0.0;
    if (hess) m->slack = 0;
    for (int f = f0; f < f1; f++) {
        double *g = grad ? knot(m, grad, f, 0) : NULL;
        if (g) memset(g, 0, 3 * (size_t)M * sizeof(double));
        if (hess) {
            acl_band_zero(&m->bandRaw[f]);
            acl_band_zero(&m->bandSlack[f]);
        }
        const double *xf = x + 3 * (size_t)f * (size_t)M;
        const double *x0f = m->x0 + 3 * (size_t)f * (size_t)M;
        const double *xdf = m->xDir + 3 * (size_t)f * (size_t)M;

        for (int s = 0; s < M - 1; s++) {
            const AclAxial *ax = &m->axial[f * (M - 1) + s];
            double fb[3], K[9];
            total += acl_axial_connector(ax, xf + 3 * s, xf + 3 * (s + 1), g || hess ? fb : NULL, hess ? K : NULL);
            if (g)
                for (int k = 0; k < 3; k++) {
                    g[3 * s + k] += fb[k];
                    g[3 * (s + 1) + k] -= fb[k];
                }
            if (hess) {
                for (int k = 0; k < 9; k++) K[k] = -K[k];
                add_pair(m, &m->bandRaw[f], s, s + 1, K);
                double n[3];
                v3_sub(xf + 3 * (s + 1), xf + 3 * s, n);
                double d = v3_norm(n), tension = d > 0.0 ? -v3_dot(fb, n) / d : 0.0;
                if (tension < 0.0) { /* fb = -f n */
                    double S[9];
                    outer3(n, n, tension / (d * d * d), S);
                    for (int k = 0; k < 9; k += 4) S[k] -= tension / d;
                    add_pair(m, &m->bandSlack[f], s, s + 1, S);
                    m->slack = 1;
                }
            }
            if (h > 0.0 && m->mu[f] > 0.0) {
                double n0[3], dx[3], dx0[3];
                v3_sub(xdf + 3 * (s + 1), xdf + 3 * s, n0);
                double l0 = v3_norm(n0);
                if (l0 > 0.0) {
                    v3_scale(n0, 1.0 / l0, n0);
                    v3_sub(xf + 3 * (s + 1), xf + 3 * s, dx);
                    v3_sub(dx, x0f + 3 * (s + 1), dx);
                    v3_add(dx, x0f + 3 * s, dx0);
                    double q = v3_dot(n0, dx0);
                    total += 0.5 * m->mu[f] / h * q * q;
                    if (g)
                        for (int k = 0; k < 3; k++) {
                            g[3 * (s + 1) + k] += m->mu[f] / h * q * n0[k];
                            g[3 * s + k] -= m->mu[f] / h * q * n0[k];
                        }
                    if (hess) {
                        double S[9];
                        outer3(n0, n0, m->mu[f] / h, S);
                        add_pair(m, &m->bandRaw[f], s, s + 1, S);
                    }
                }
            }
        }

        for (int j = 1; j < M - 1; j++) {
            double kb = m->kb[f * M + j];
            if (kb > 0.0) {
                double gb[9], Hb[81];
                total += acl_bending_connector(kb, m->phi0[f * M + j], xf + 3 * (j - 1), xf + 3 * j,
                                               xf + 3 * (j + 1), g ? gb : NULL, hess ? Hb : NULL);
                if (g)
                    for (int k = 0; k < 9; k++) g[3 * (j - 1) + k] += gb[k];
                if (hess)
                    for (int P = 0; P < 3; P++)
                        for (int Q = 0; Q <= P; Q++) {
                            double blk[9];
                            for (int r = 0; r < 3; r++)
                                for (int c = 0; c < 3; c++) blk[3 * r + c] = Hb[(3 * P + r) * 9 + 3 * Q + c];
                            add_block(m, f, j - 1 + P, j - 1 + Q, blk, 1.0);
                        }
            }
            double mub = m->mub[f * M + j];
            if (h > 0.0 && mub > 0.0) {
                double W[27], dX[9], w[3] = {0, 0, 0};
                acl_bend_rate_jacobian(xdf + 3 * (j - 1), xdf + 3 * j, xdf + 3 * (j + 1), W);
                for (int k = 0; k < 9; k++) dX[k] = xf[3 * (j - 1) + k] - x0f[3 * (j - 1) + k];
                for (int r = 0; r < 3; r++)
                    for (int k = 0; k < 9; k++) w[r] += W[9 * r + k] * dX[k];
                total += 0.5 * mub / h * v3_dot(w, w);
                if (g)
                    for (int k = 0; k < 9; k++)
                        g[3 * (j - 1) + k] += mub / h * (W[k] * w[0] + W[9 + k] * w[1] + W[18 + k] * w[2]);
                if (hess)
                    for (int P = 0; P < 3; P++)
                        for (int Q = 0; Q <= P; Q++) {
                            double blk[9];
                            for (int r = 0; r < 3; r++)
                                for (int c = 0; c < 3; c++) {
                                    int a = 3 * P + r, b = 3 * Q + c;
                                    blk[3 * r + c] = mub / h * (W[a] * W[b] + W[9 + a] * W[9 + b] + W[18 + a] * W[18 + b]);
                                }
                            add_block(m, f, j - 1 + P, j - 1 + Q, blk, 1.0);
                        }
            }
            if (h > 0.0) {
                const double *v0 = m->v0 + 3 * ((size_t)f * (size_t)M + (size_t)j);
                double c = m->massKnot / (h * h), e[3];
                for (int k = 0; k < 3; k++) e[k] = xf[3 * j + k] - x0f[3 * j + k] - h * v0[k];
                total += 0.5 * c * v3_dot(e, e);
                if (g)
                    for (int k = 0; k < 3; k++) g[3 * j + k] += c * e[k];
                if (hess) {
                    double I[9] = {c, 0, 0, 0, c, 0, 0, 0, c};
                    add_block(m, f, j, j, I, 1.0);
                }
            }
        }
    }

    /* Inter-fiber viscosity: links between knot j of neighbouring fibers
     * (cyclic: the fibers are ordered around the ligament).  Only when the
     * objective covers all fibers, which the caller ensures when it is on. */
    if (h > 0.0 && m->etaLink > 0.0 && f0 == 0 && f1 == m->N && m->N >= 2) {
        int pairs = m->N == 2 ? 1 : m->N;
        double c = m->etaLink / h;
        for (int pi = 0; pi < pairs; pi++) {
            int fa = pi, fb = (pi + 1) % m->N;
            for (int j = 1; j < M - 1; j++) {
                const double *xa = knot(m, (double *)x, fa, j), *xb = knot(m, (double *)x, fb, j);
                const double *ya = knot(m, m->x0, fa, j), *yb = knot(m, m->x0, fb, j);
                double e[3];
                for (int k = 0; k < 3; k++) e[k] = (xa[k] - ya[k]) - (xb[k] - yb[k]);
                total += 0.5 * c * v3_dot(e, e);
                if (grad) {
                    double *ga = knot(m, grad, fa, j), *gb = knot(m, grad, fb, j);
                    for (int k = 0; k < 3; k++) {
                        ga[k] += c * e[k];
                        gb[k] -= c * e[k];
                    }
                }
                if (hess) { /* diagonal blocks only; see the file comment */
                    double I[9] = {c, 0, 0, 0, c, 0, 0, 0, c};
                    add_block(m, fa, j, j, I, 1.0);
                    add_block(m, fb, j, j, I, 1.0);
                }
            }
        }
    }
    return total;
}

/* Largest force residual |dPhi/dx_j| over the free knots (N; NaN if any is). */
static double residual(const AclModel *m, const double *grad, int f0, int f1)
{
    double r = 0.0;
    for (int f = f0; f < f1; f++)
        for (int j = 1; j < m->M - 1; j++) {
            double g = v3_norm(grad + 3 * ((size_t)f * (size_t)m->M + (size_t)j));
            r = g > r || isnan(g) ? g : r;
        }
    return r;
}

/* Factorizes fiber f's Newton matrix, with its compressive geometric
 * stiffness's sign turned if convex, shifted by lambda times its largest
 * diagonal entry.  Returns 1 on success; on failure 0, with *negative set
 * when the failing pivot was clearly negative (indefinite, not just singular). */
static int factorize(AclModel *m, int f, double lambda, int convex, int *negative)
{
    AclBand *raw = &m->bandRaw[f], *work = &m->bandWork[f];
    size_t len = (size_t)raw->n * (size_t)(raw->kd + 1);
    double scale = acl_band_max_block_trace(raw), pivot = 0.0;
    if (!(scale > 0.0) || !isfinite(scale)) scale = 1.0;
    memcpy(work->ab, raw->ab, len * sizeof(double));
    if (convex)
        for (size_t k = 0; k < len; k++) work->ab[k] += 2.0 * m->bandSlack[f].ab[k];
    if (lambda > 0.0) acl_band_add_diagonal(work, lambda * scale);
    if (acl_band_cholesky(work, &pivot) < 0) return 1;
    if (negative) *negative = pivot < -1e-10 * scale;
    return 0;
}

/* Moves a straight compressed fiber off its saddle onto the buckled branch:
 * replaces it by a half-sine bow perpendicular to its chord whose length is
 * the fiber's rest length (the inextensible buckled shape), or by a small bow
 * if the fiber is not shorter than its chord. */
static int buckle_kick(AclModel *m, int f)
{
    const int M = m->M;
    double *a = knot(m, m->x, f, 0), *b = knot(m, m->x, f, M - 1), c[3], e[3], axis[3] = {0, 0, 0};
    v3_sub(b, a, c);
    double chord = v3_norm(c);
    if (!(chord > 0.0)) return 0;
    for (int j = 1; j < M - 1; j++) { /* only a straight fiber sits on this saddle */
        double r[3], cr[3];
        v3_sub(knot(m, m->x, f, j), a, r);
        v3_cross(r, c, cr);
        if (v3_norm(cr) > 1e-6 * chord * chord) return 0;
    }
    double rest = rest_length(m, f);
    /* half-sine of amplitude A over chord C: length ~ C (1 + (pi A / 2C)^2) */
    double amp = rest > chord ? 2.0 * chord / ACL_PI * sqrt(rest / chord - 1.0) : 1e-3 * chord;
    int k = fabs(c[0]) <= fabs(c[1]) ? (fabs(c[0]) <= fabs(c[2]) ? 0 : 2) : (fabs(c[1]) <= fabs(c[2]) ? 1 : 2);
    axis[k] = 1.0;
    v3_cross(c, axis, e);
    v3_scale(e, amp / v3_norm(e), e);
    for (int j = 1; j < M - 1; j++) {
        double t = (double)j / (M - 1), s = sin(ACL_PI * t);
        double *xj = knot(m, m->x, f, j);
        for (int q = 0; q < 3; q++) xj[q] = a[q] + t * c[q] + s * e[q];
    }
    return 1;
}

/* Newton minimization of the objective over fibers [f0, f1), from m->x:
 * Newton steps with the exact matrix when it is positive definite, accepted
 * by the ratio of actual to predicted decrease of the energy as in a
 * trust-region method, else shortened by an energy line search; where the
 * matrix is indefinite, first with the compressive geometric stiffness's
 * sign turned, then Levenberg-Marquardt shifted steps.  Each
 * knot moves at most one segment rest length per iteration.  Converged when
 * every free knot's force residual is within the tolerance and the matrix is
 * positive definite (a minimum, not a saddle such as a straight fiber under
 * compression). */
static int minimize(AclModel *m, int f0, int f1, char *err, size_t errLen)
{
    const int M = m->M, nb = 3 * (M - 2);
    if (M <= 2) return 0; /* no free knots */
    size_t off = 3 * (size_t)f0 * (size_t)M, len = 3 * (size_t)(f1 - f0) * (size_t)M;
    double lambda = 0.0; /* remembered Levenberg-Marquardt shift, relative to the largest diagonal */
    double res = INFINITY;
    int kicks = 0;
    for (int it = 0; it < m->p.maxIterations; it++) {
        double phi = objective(m, m->x, f0, f1, m->grad, 1);
        res = residual(m, m->grad, f0, f1);
        m->st.iterations++;
        if (!isfinite(phi) || isnan(res)) {
            snprintf(err, errLen, "non-finite energy or force (fibers %d-%d)", f0 + 1, f1);
            return 1;
        }
        if (res <= fmax(m->p.tolerance, m->resFloor)) {
            int kicked = 0;
            for (int f = f0; f < f1; f++) {
                int negative = 0;
                if (kicks < MAX_BUCKLE_KICKS && !factorize(m, f, 0.0, 0, &negative) && negative)
                    kicked |= buckle_kick(m, f);
            }
            if (!kicked) {
                m->st.residual = fmax(m->st.residual, res);
                return 0;
            }
            kicks++;
            continue;
        }

        /* Pure Newton first.  If a matrix is indefinite and a fiber is
         * slack, the compressive geometric stiffness f/d (I - n n^T), f < 0,
         * is taken with |f| instead: a shift by a multiple of the axial
         * stiffness would shorten every step of the bending modes that set a
         * slack fiber's shape (at 320 knots, 5.5 instead of 23 iterations
         * per fiber and pose over the default PROM; clamping f to 0: 9).
         * The remembered shift only if that fails too. */
        int accepted = 0, convex = 0;
        double shift = 0.0;
        for (int t = 0; t < MAX_LM_TRIES * 4 && !accepted; t++) {
            int ok = 1, negative = 0;
            for (int f = f0; f < f1 && ok; f++) ok = factorize(m, f, shift, convex, &negative);
            if (!ok) {
                if (!convex && m->slack && negative) convex = 1;
                else shift = shift == 0.0 ? fmax(lambda, 1e-8) : 4.0 * shift;
                continue;
            }
            double scale = 1.0;
            for (int f = f0; f < f1; f++) {
                double *d = knot(m, m->dir, f, 1);
                const double *g = knot(m, m->grad, f, 1);
                for (int k = 0; k < nb; k++) d[k] = -g[k];
                acl_band_solve(&m->bandWork[f], d);
                double cap = m->axial[f * (M - 1)].d0, big = 0.0;
                for (int j = 0; j < M - 2; j++) big = fmax(big, v3_norm(d + 3 * j));
                if (big > cap) scale = fmin(scale, cap / big);
            }
            /* predicted decrease of the quadratic model with the unshifted matrix */
            double gd = 0.0, dHd = 0.0;
            for (int f = f0; f < f1; f++) {
                double *d = knot(m, m->dir, f, 1);
                const double *g = knot(m, m->grad, f, 1);
                for (int k = 0; k < nb; k++) d[k] *= scale;
                for (int k = 0; k < nb; k++) gd += g[k] * d[k];
                dHd += acl_band_quadratic(&m->bandRaw[f], d);
            }
            double pred = -(gd + 0.5 * dHd);
            for (size_t k = off; k < off + len; k++) m->xTrial[k] = m->x[k] + m->dir[k];
            double trial = objective(m, m->xTrial, f0, f1, NULL, 0);
            double actual = phi - trial, noise = 64.0 * DBL_EPSILON * fabs(phi);
            if (isfinite(trial) && (actual >= 0.1 * pred || (pred <= noise && actual >= -noise))) {
                accepted = 1;
                lambda = actual >= 0.75 * pred && scale == 1.0 ? 0.1 * shift : shift;
                continue;
            }
            /* A descent direction of a positive definite matrix that overshoots:
             * backtrack on the energy (Armijo) before shifting the matrix. */
            for (double alpha = 0.5; shift == 0.0 && !accepted && alpha > 0.5 / (1 << MAX_BACKTRACK); alpha *= 0.5) {
                for (size_t k = off; k < off + len; k++) m->xTrial[k] = m->x[k] + alpha * m->dir[k];
                trial = objective(m, m->xTrial, f0, f1, NULL, 0);
                accepted = isfinite(trial) && trial <= phi + 1e-4 * alpha * gd;
            }
            if (!accepted) {
                if (!convex && m->slack) convex = 1;
                else shift = shift == 0.0 ? fmax(lambda, 1e-8) : 4.0 * shift;
            }
        }
        if (!accepted) {
            snprintf(err, errLen, "no decrease of the energy along any shifted Newton direction (residual %.3g N)", res);
            return 1;
        }
        memcpy(m->x + off, m->xTrial + off, len * sizeof(double));
    }
    snprintf(err, errLen, "Newton did not converge in %d iterations (residual %.3g N > tolerance %.3g N)",
             m->p.maxIterations, res, fmax(m->p.tolerance, m->resFloor));
    return 1;
}

/* Equilibrium at the pose of m->x's tibial insertions: fibers are
 * independent, so each fiber is minimized on its own. */
static int solve_static(AclModel *m, char *err, size_t errLen)
{
    m->h = 0.0;
    for (int f = 0; f < m->N; f++)
        if (minimize(m, f, f + 1, err, errLen)) return 1;
    return 0;
}

/* Polyline length of fiber f with its knots' deviations from the chord
 * (a + t c) scaled by sigma. */
static double scaled_length(const AclModel *m, int f, const double a[3], const double c[3], double sigma)
{
    const int M = m->M;
    double len = 0.0, prev[3], cur[3];
    memcpy(prev, a, sizeof prev);
    for (int j = 1; j < M; j++) {
        const double *xj = m->x + 3 * ((size_t)f * (size_t)M + (size_t)j);
        double t = (double)j / (M - 1);
        for (int k = 0; k < 3; k++) cur[k] = a[k] + t * c[k] + sigma * (xj[k] - a[k] - t * c[k]);
        len += v3_dist(cur, prev);
        memcpy(prev, cur, sizeof prev);
    }
    return len;
}

/* Predictor for a new pose.  Along a path of poses the secant through the
 * last two equilibria is a first-order prediction of the next one: each
 * fiber's knots move by s times their last displacement, s the projection of
 * its tibial insertion's new displacement on the last one.  The part of the
 * insertion's displacement the secant does not cover is spread affinely
 * (knot j by j/(M-1)).  Without a usable secant, a fiber whose chord is
 * shorter than its rest length is slack and bends at nearly constant length,
 * so its deviation from the chord is scaled until its length is the rest
 * length (a straight one is bowed first). */
static void predict(AclModel *m, const double pose[12])
{
    const int M = m->M;
    for (int f = 0; f < m->N; f++) {
        double *a = knot(m, m->x, f, 0), *tib = knot(m, m->x, f, M - 1), d[3], dPrev[3] = {0, 0, 0}, c[3], target[3];
        acl_pose_apply(pose, m->tibiaLocal + 3 * f, target);
        v3_sub(target, tib, d);
        /* a displacement below 1e-9 of a segment is rounding (of a pose
         * composed in another frame, say): no motion, no direction */
        double floor = 1e-9 * m->axial[f * (M - 1)].d0;
        if (v3_norm(d) <= floor) { /* unmoved: start from the equilibrium itself */
            memcpy(tib, target, sizeof target);
            continue;
        }
        double sec = 0.0;
        if (m->hasPrev) {
            v3_sub(tib, knot(m, m->xPrev, f, M - 1), dPrev);
            double q = v3_dot(dPrev, dPrev);
            if (q > floor * floor) sec = fmin(fmax(v3_dot(d, dPrev) / q, 0.0), 2.0);
        }
        for (int j = 1; j < M; j++) {
            double *xj = knot(m, m->x, f, j), *pj = knot(m, m->xPrev, f, j);
            for (int k = 0; k < 3; k++) xj[k] += sec * (xj[k] - pj[k]) + (d[k] - sec * dPrev[k]) * j / (M - 1);
        }
        memcpy(tib, target, sizeof target);
        if (sec > 0.0) continue;
        double rest = rest_length(m, f);
        v3_sub(tib, a, c);
        if (M <= 2 || v3_norm(c) >= rest) continue;
        if (scaled_length(m, f, a, c, 1.0) < v3_norm(c) * (1.0 + 1e-9) && !buckle_kick(m, f)) continue;
        double lo = 0.0, hi = 1.0;
        while (scaled_length(m, f, a, c, hi) < rest && hi < 1e6) hi *= 2.0;
        for (int it = 0; it < 60; it++) {
            double mid = 0.5 * (lo + hi);
            if (scaled_length(m, f, a, c, mid) < rest) lo = mid;
            else hi = mid;
        }
        for (int j = 1; j < M - 1; j++) {
            double *xj = knot(m, m->x, f, j), t = (double)j / (M - 1);
            for (int k = 0; k < 3; k++) xj[k] = a[k] + t * c[k] + hi * (xj[k] - a[k] - t * c[k]);
        }
    }
}

/* Pose at fraction s of the way to `target`; the target itself at s = 1,
 * exactly as given (the geodesic would project a rotation that is
 * orthonormal only within the accepted 1e-6 onto SO(3)). */
static void interpolate_to(const double from[12], const double target[12], double s, double pose[12])
{
    if (s >= 1.0) memcpy(pose, target, 12 * sizeof(double));
    else acl_pose_interpolate(from, target, s, pose);
}

/* Quasistatic path following from the current pose to `target`: solve at
 * the target; where Newton fails, halve the pose increment (and grow it back
 * after successes). */
static int static_path(AclModel *m, const double target[12], char *err, size_t errLen)
{
    size_t n = nState(m);
    double from[12], pose[12];
    memcpy(from, m->pose, sizeof from);
    double done = 0.0, ds = 1.0;
    while (done < 1.0) {
        double s = fmin(1.0, done + ds);
        interpolate_to(from, target, s, pose);
        memcpy(m->x0, m->x, n * sizeof(double));
        predict(m, pose);
        if (solve_static(m, err, errLen) == 0) {
            memcpy(m->xPrev, m->x0, n * sizeof(double));
            m->hasPrev = 1;
            done = s;
            memcpy(m->pose, pose, sizeof pose);
            ds *= 2.0;
            m->st.steps++;
            continue;
        }
        memcpy(m->x, m->x0, n * sizeof(double));
        m->st.rejected++;
        ds *= 0.5;
        if (ds < 1.0 / (1 << MAX_BISECTIONS)) return 1;
        logf_(m, ACL_LOG_DEBUG, "quasistatic: halving the pose increment to %g (%s)", ds, err);
    }
    return 0;
}

static int coupled(const AclModel *m) { return m->etaLink > 0.0 && m->N >= 2 && m->M > 2; }

/* One backward Euler step of length h to `pose` from the state (x, v), the
 * damping directions frozen at the start (dirAtGuess = 0) or at the Newton
 * guess x + h v (1: the SDIRK stages, where the start is no state). */
static int implicit_substep(AclModel *m, const double pose[12], double h, int dirAtGuess, char *err, size_t errLen)
{
    size_t n = nState(m);
    memcpy(m->x0, m->x, n * sizeof(double));
    memcpy(m->v0, m->v, n * sizeof(double));
    for (size_t k = 0; k < n; k++) m->x[k] += h * m->v[k];
    place_tibia(m, m->x, pose);
    memcpy(m->xDir, dirAtGuess ? m->x : m->x0, n * sizeof(double));
    /* The inertia term's gradient m/h^2 (x - x0 - h v0) is rounded to
     * ~eps |x| m/h^2: short steps cannot get the residual below a small
     * tolerance, whereas this floor moves the knots by 16 ulps of the
     * largest coordinate only. */
    double big = 0.0;
    for (size_t k = 0; k < n; k++) big = fmax(big, fabs(m->x[k]));
    m->resFloor = 16.0 * DBL_EPSILON * big * m->massKnot / (h * h);
    m->h = h;
    int fail = 0;
    if (coupled(m)) fail = minimize(m, 0, m->N, err, errLen);
    else
        for (int f = 0; f < m->N && !fail; f++) fail = minimize(m, f, f + 1, err, errLen);
    m->h = 0.0;
    m->resFloor = 0.0;
    if (fail) {
        memcpy(m->x, m->x0, n * sizeof(double));
        memcpy(m->v, m->v0, n * sizeof(double));
        return 1;
    }
    for (size_t k = 0; k < n; k++) m->v[k] = (m->x[k] - m->x0[k]) / h;
    return 0;
}

/* Internal steps of a dynamic solver per communication step (MAX_KNOT_STEPS). */
static double max_internal_steps(const AclModel *m) { return fmax(1000.0, floor(MAX_KNOT_STEPS / (m->N * m->M))); }

/* Backward Euler from the current pose to `target` over h seconds, pose
 * interpolated across the step, internal steps <= maxStep, halved on failure. */
static int backward_euler_path(AclModel *m, const double target[12], double h, char *err, size_t errLen)
{
    double from[12], pose[12];
    memcpy(from, m->pose, sizeof from);
    double n = ceil(h / m->p.maxStep * (1.0 - 1e-12));
    if (n > max_internal_steps(m)) {
        snprintf(err, errLen, "backwardEuler: the communication step of %g s needs %.3g internal steps of maxStep "
                 "= %g s, more than %.0f (for %d x %d knots): take a shorter communication step or a larger "
                 "maxStep", h, n, m->p.maxStep, max_internal_steps(m), m->N, m->M);
        return 1;
    }
    double dsMax = 1.0 / (n < 1.0 ? 1.0 : n), ds = dsMax, done = 0.0;
    while (done < 1.0) {
        double s = fmin(1.0, done + ds);
        if (1.0 - s < 1e-12) s = 1.0;
        interpolate_to(from, target, s, pose);
        if (implicit_substep(m, pose, (s - done) * h, 0, err, errLen) == 0) {
            done = s;
            memcpy(m->pose, pose, sizeof pose);
            ds = fmin(2.0 * ds, dsMax);
            m->st.steps++;
            continue;
        }
        m->st.rejected++;
        ds *= 0.5;
        if (ds < dsMax / (1 << MAX_BISECTIONS)) return 1;
        logf_(m, ACL_LOG_DEBUG, "backward Euler: halving the internal step to %g s (%s)", ds * h, err);
    }
    return 0;
}

/* Adaptive solvers: the internal step to take at t seconds into a
 * communication step of h for the proposal H: the rest of the communication
 * step when H reaches its end (to rounding; *last is then set), else half
 * the rest when H would leave less than H, so that no sliver of a step is
 * left (its inertia term m/h^2 would swamp the Newton residual). */
static double step_to_take(double t, double h, double H, int *last)
{
    double rest = h - t;
    *last = H >= rest * (1.0 - 1e-12);
    if (*last) return rest;
    return H > 0.5 * rest ? 0.5 * rest : H;
}

/* An adaptive solver gives up when the step fell below MIN_STEP_RATIO of
 * the communication step or after MAX_REJECTS rejections in a row (a
 * controller that cannot find an acceptable step).  Nonzero then, with the
 * message in err. */
static int give_up(const char *solver, double t, double h, double next, int rejects, const char *why, char *err,
                   size_t errLen)
{
    if (next >= MIN_STEP_RATIO * h && rejects < MAX_REJECTS) return 0;
    snprintf(err, errLen, "%s solver gave up %.6g s into the communication step of %g s: %s, the internal step "
             "would be %.3g s (%s)", solver, t, h, rejects >= MAX_REJECTS ? "too many rejections in a row"
             : "step too small", next, why);
    return 1;
}

/* Nonzero (with the message in err) when a dynamic solver has taken
 * max_internal_steps in one communication step. */
static int too_many_steps(const AclModel *m, const char *solver, double t, double h, char *err, size_t errLen)
{
    if (m->st.steps + m->st.rejected < max_internal_steps(m)) return 0;
    snprintf(err, errLen, "%s solver: %.0f internal steps (the most for %d x %d knots) reached %.6g s into the "
             "communication step of %g s: take a shorter communication step", solver, max_internal_steps(m), m->N,
             m->M, t, h);
    return 1;
}

/* Normalized local error of an SDIRK step, e_x = gamma H (v_2 - v_1) for
 * every free knot relative to absTol + relTol L_f (L_f the rest length of
 * the knot's fiber); the Euclidean norm per knot, which does not depend on
 * the frame. */
static double sdirk_error(const AclModel *m, double gH)
{
    const int M = m->M;
    double worst = 0.0;
    for (int f = 0; f < m->N; f++) {
        double e[3], scale = m->p.absTol + m->p.relTol * rest_length(m, f);
        for (int j = 1; j < M - 1; j++) {
            size_t k = 3 * ((size_t)f * (size_t)M + (size_t)j);
            for (int q = 0; q < 3; q++) e[q] = gH * (m->v[k + q] - m->vStage[k + q]);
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
    for (int f = 0; f < m->N; f++) {
        double a[3], b[3], *x = knot(m, m->x, f, m->M - 1), *v = knot(m, m->v, f, m->M - 1);
        const double *local = m->tibiaLocal + 3 * f;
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
    const size_t n = nState(m);
    const double g = SDIRK_GAMMA, gH = g * H;
    interpolate_to(from, target, s1, pose);
    drive_insertions(m, from, target, h, s1, pose, gH);
    if (implicit_substep(m, pose, gH, 1, err, errLen)) return 1;
    memcpy(m->vStage, m->v, n * sizeof(double));
    for (size_t k = 0; k < n; k++) {
        m->x[k] = m->xn[k] + (1.0 - g) * H * m->vStage[k];
        m->v[k] = m->vn[k] + (1.0 - g) / g * (m->vStage[k] - m->vn[k]);
    }
    interpolate_to(from, target, s2, pose);
    drive_insertions(m, from, target, h, s2, pose, gH);
    return implicit_substep(m, pose, gH, 1, err, errLen);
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
    const size_t n = nState(m);
    const double gH = SDIRK_GAMMA * H;
    memcpy(m->xn, m->x, n * sizeof(double));
    memcpy(m->vn, m->v, n * sizeof(double));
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
static int sdirk_path(AclModel *m, const double target[12], double h, char *err, size_t errLen)
{
    const size_t n = nState(m);
    double from[12], pose[12], t = 0.0, H = m->hNext > 0.0 ? m->hNext : fmin(m->p.maxStep, h);
    char why[256];
    int rejects = 0;
    memcpy(from, m->pose, sizeof from);
    for (;;) {
        int last;
        if (too_many_steps(m, "implicit", t, h, err, errLen)) return 1;
        double dt = step_to_take(t, h, H, &last), e = 0.0;
        int fail = sdirk_step(m, from, target, h, t, dt, last, pose, &e, why, sizeof why);
        if (!fail && e <= 1.0) {
            double grow = e > 0.0 ? 0.9 / sqrt(e) : INFINITY;
            H = dt < H ? fmin(H, dt * fmax(0.2, grow)) : dt * fmin(2.0, fmax(0.2, grow));
            H = fmin(H, m->p.maxStep);
            memcpy(m->pose, pose, sizeof pose);
            m->st.steps++;
            m->st.error = fmax(m->st.error, e);
            rejects = 0;
            if (last) break;
            t += dt;
            continue;
        }
        memcpy(m->x, m->xn, n * sizeof(double));
        memcpy(m->v, m->vn, n * sizeof(double));
        m->st.rejected++;
        rejects++;
        if (fail) H = 0.5 * dt;
        else {
            H = dt * fmax(0.2, 0.9 / sqrt(e));
            snprintf(why, sizeof why, "error estimate %.3g > 1", e);
        }
        if (give_up("implicit", t, h, H, rejects, why, err, errLen)) return 1;
        logf_(m, ACL_LOG_DEBUG, "implicit: step of %g s at %g s rejected (%s), retrying with %g s", dt, t, why, H);
    }
    m->hNext = H;
    return 0;
}

/* Connector forces on every knot at (x, v), into F (3NM): elastic, and
 * viscous with the directions at x (axial damping along the segments,
 * bending damping through W(x), inter-fiber viscosity between the knots j of
 * the objective's pairs of fibers).  Returns the elastic energy; *power is
 * the viscous dissipation rate (W). */
static double forces(AclModel *m, const double *x, const double *v, double *F, double *power)
{
    const int N = m->N, M = m->M;
    const size_t n = nState(m);
    double U = objective(m, x, 0, N, F, 0), P = 0.0; /* m->h = 0: the elastic energy */
    for (size_t k = 0; k < n; k++) F[k] = -F[k];
    for (int f = 0; f < N; f++) {
        const size_t o = 3 * (size_t)f * (size_t)M;
        const double *xf = x + o, *vf = v + o;
        double *Ff = F + o;
        for (int s = 0; s < M - 1 && m->mu[f] > 0.0; s++) {
            double d[3], dv[3];
            v3_sub(xf + 3 * (s + 1), xf + 3 * s, d);
            double l = v3_norm(d);
            if (!(l > 0.0)) continue;
            v3_scale(d, 1.0 / l, d);
            v3_sub(vf + 3 * (s + 1), vf + 3 * s, dv);
            double q = v3_dot(d, dv);
            for (int k = 0; k < 3; k++) {
                Ff[3 * (s + 1) + k] -= m->mu[f] * q * d[k];
                Ff[3 * s + k] += m->mu[f] * q * d[k];
            }
            P += m->mu[f] * q * q;
        }
        for (int j = 1; j < M - 1; j++) {
            double mub = m->mub[f * M + j], W[27], w[3] = {0, 0, 0};
            if (!(mub > 0.0)) continue;
            acl_bend_rate_jacobian(xf + 3 * (j - 1), xf + 3 * j, xf + 3 * (j + 1), W);
            for (int r = 0; r < 3; r++)
                for (int k = 0; k < 9; k++) w[r] += W[9 * r + k] * vf[3 * (j - 1) + k];
            for (int k = 0; k < 9; k++) Ff[3 * (j - 1) + k] -= mub * (W[k] * w[0] + W[9 + k] * w[1] + W[18 + k] * w[2]);
            P += mub * v3_dot(w, w);
        }
    }
    if (m->etaLink > 0.0 && N >= 2) {
        int pairs = N == 2 ? 1 : N;
        for (int pi = 0; pi < pairs; pi++) {
            size_t a = 3 * (size_t)pi * (size_t)M, b = 3 * (size_t)((pi + 1) % N) * (size_t)M;
            for (int j = 1; j < M - 1; j++) {
                double e[3];
                for (int k = 0; k < 3; k++) e[k] = v[a + 3 * j + k] - v[b + 3 * j + k];
                for (int k = 0; k < 3; k++) {
                    F[a + 3 * j + k] -= m->etaLink * e[k];
                    F[b + 3 * j + k] += m->etaLink * e[k];
                }
                P += m->etaLink * v3_dot(e, e);
            }
        }
    }
    *power = P;
    return U;
}

/* Kinetic energy of the free knots (J). */
static double kinetic_energy(const AclModel *m, const double *v)
{
    double K = 0.0;
    for (int f = 0; f < m->N; f++)
        for (int j = 1; j < m->M - 1; j++) {
            const double *vj = v + 3 * ((size_t)f * (size_t)m->M + (size_t)j);
            K += 0.5 * m->massKnot * v3_dot(vj, vj);
        }
    return K;
}

/* The explicit solver's first step: maxStep, the communication step or the
 * stability limit of the stiffest oscillation, 2 / omega with omega^2 =
 * 4 lambda / massKnot (a knot between two segments of the largest segment
 * stiffness lambda), whichever is smallest.  The energy balance then
 * adjusts it. */
static double first_explicit_step(const AclModel *m, double h)
{
    double dt = fmin(m->p.maxStep, h), lambda = 0.0;
    for (int k = 0; k < m->N * (m->M - 1); k++) lambda = fmax(lambda, m->axial[k].lambda);
    if (m->massKnot > 0.0) dt = fmin(dt, sqrt(m->massKnot / lambda));
    return dt;
}

/* An upper bound of the explicit solver's internal step: the first step's
 * limits, and that of the strongest damping of the linearized chain,
 * 2 massKnot / c with c = 4 mu (axial) or 4 etaLink (between fibers), the
 * largest eigenvalues of the damping matrices. */
static double explicit_step_bound(const AclModel *m)
{
    double dt = first_explicit_step(m, INFINITY);
    for (int f = 0; f < m->N; f++)
        if (m->massKnot > 0.0 && m->mu[f] > 0.0) dt = fmin(dt, m->massKnot / (2.0 * m->mu[f]));
    if (m->massKnot > 0.0 && coupled(m)) dt = fmin(dt, m->massKnot / (2.0 * m->etaLink));
    return dt;
}

/* Semi-implicit (symplectic) Euler from the current pose to `target` over h
 * seconds: v += dt F(x, v) / massKnot, then x += dt v on the free knots; the
 * insertions move with the pose interpolated across the communication step
 * (velocity: displacement / dt).  Each step must balance its energy: with
 * E = kinetic + elastic energy, W the work of the insertions on the
 * ligament and D the dissipated energy (both trapezoidal over the step),
 *   |E_1 - E_0 - (W - D)| <= relTol max(E_0, E_1, |W|) + absTol^2 stiffness,
 * else dt is halved and the step retried; after GROW_AFTER accepted steps in
 * a row dt grows by GROW_FACTOR, up to maxStep.  A step shortened to fit the
 * communication step leaves dt as it was. */
static int explicit_path(AclModel *m, const double target[12], double h, char *err, size_t errLen)
{
    const int N = m->N, M = m->M;
    const size_t n = nState(m);
    const double eFloor = m->p.absTol * m->p.absTol * ligament_stiffness(m); /* J: a displacement absTol */
    double from[12], pose[12], t = 0.0, dt = m->hNext > 0.0 ? m->hNext : first_explicit_step(m, h);
    double P0, U0 = forces(m, m->x, m->v, m->fStart, &P0), K0 = kinetic_energy(m, m->v);
    int rejects = 0;
    double stable = explicit_step_bound(m);
    if (h / stable > max_internal_steps(m)) {
        snprintf(err, errLen, "explicit solver: the communication step of %g s needs at least %.3g internal steps "
                 "of at most %.3g s (the stability limits, or maxStep), more than %.0f (for %d x %d knots): take a "
                 "shorter communication step", h, h / stable, stable, max_internal_steps(m), m->N, m->M);
        return 1;
    }
    memcpy(from, m->pose, sizeof from);
    for (;;) {
        int last;
        if (too_many_steps(m, "explicit", t, h, err, errLen)) return 1;
        double tau = step_to_take(t, h, dt, &last);
        memcpy(m->xn, m->x, n * sizeof(double));
        memcpy(m->vn, m->v, n * sizeof(double));
        interpolate_to(from, target, last ? 1.0 : (t + tau) / h, pose);
        for (int f = 0; f < N; f++)
            for (int j = 1; j < M - 1; j++) {
                size_t k = 3 * ((size_t)f * (size_t)M + (size_t)j);
                for (int q = 0; q < 3; q++) {
                    m->v[k + q] = m->vn[k + q] + tau * m->fStart[k + q] / m->massKnot;
                    m->x[k + q] = m->xn[k + q] + tau * m->v[k + q];
                }
            }
        place_tibia(m, m->x, pose);
        double W = 0.0; /* work of the insertions on the ligament */
        for (int f = 0; f < N; f++)
            for (int j = 0; j < M; j += M - 1) {
                size_t k = 3 * ((size_t)f * (size_t)M + (size_t)j);
                for (int q = 0; q < 3; q++) m->v[k + q] = (m->x[k + q] - m->xn[k + q]) / tau;
            }
        double P1, U1 = forces(m, m->x, m->v, m->fEnd, &P1), K1 = kinetic_energy(m, m->v);
        for (int f = 0; f < N; f++)
            for (int j = 0; j < M; j += M - 1) {
                size_t k = 3 * ((size_t)f * (size_t)M + (size_t)j);
                for (int q = 0; q < 3; q++)
                    W -= 0.5 * (m->fStart[k + q] + m->fEnd[k + q]) * (m->x[k + q] - m->xn[k + q]);
            }
        double D = 0.5 * tau * (P0 + P1), E0 = K0 + U0, E1 = K1 + U1;
        double ratio = fabs(E1 - E0 - (W - D)) / (m->p.relTol * fmax(fmax(E0, E1), fabs(W)) + eFloor);
        if (ratio <= 1.0) {
            memcpy(m->fStart, m->fEnd, n * sizeof(double));
            P0 = P1, U0 = U1, K0 = K1;
            memcpy(m->pose, pose, sizeof pose);
            m->st.steps++;
            m->st.error = fmax(m->st.error, ratio);
            rejects = 0;
            if (++m->grown >= GROW_AFTER) {
                dt = fmin(GROW_FACTOR * dt, m->p.maxStep);
                m->grown = 0;
            }
            if (last) break;
            t += tau;
            continue;
        }
        char why[128];
        snprintf(why, sizeof why, "energy balance defect %.3g of its tolerance", ratio);
        memcpy(m->x, m->xn, n * sizeof(double));
        memcpy(m->v, m->vn, n * sizeof(double));
        m->st.rejected++;
        rejects++;
        m->grown = 0;
        dt = 0.5 * tau;
        if (give_up("explicit", t, h, dt, rejects, why, err, errLen)) return 1;
        logf_(m, ACL_LOG_DEBUG, "explicit: step of %g s at %g s rejected (%s), retrying with %g s", tau, t, why, dt);
    }
    m->hNext = dt;
    return 0;
}

/* ------------------------------------------------------------------ */
/* Outputs */

/* Connector forces on knot j of fiber f (elastic, plus viscous in dynamics). */
static void knot_force(const AclModel *m, int f, int j, int dynamic, double F[3])
{
    const int M = m->M;
    const double *x = m->x + 3 * (size_t)f * (size_t)M, *v = m->v + 3 * (size_t)f * (size_t)M;
    F[0] = F[1] = F[2] = 0.0;
    for (int s = j - 1; s <= j; s++) {
        if (s < 0 || s >= M - 1) continue;
        double fb[3], n[3], dv[3];
        acl_axial_connector(&m->axial[f * (M - 1) + s], x + 3 * s, x + 3 * (s + 1), fb, NULL);
        if (dynamic && m->mu[f] > 0.0) {
            v3_sub(x + 3 * (s + 1), x + 3 * s, n);
            double d = v3_norm(n);
            if (d > 0.0) {
                v3_scale(n, 1.0 / d, n);
                v3_sub(v + 3 * (s + 1), v + 3 * s, dv);
                double fv = m->mu[f] * v3_dot(n, dv);
                for (int k = 0; k < 3; k++) fb[k] -= fv * n[k];
            }
        }
        double sign = s + 1 == j ? 1.0 : -1.0;
        for (int k = 0; k < 3; k++) F[k] += sign * fb[k];
    }
    for (int c = j - 1; c <= j + 1; c++) {
        if (c < 1 || c > M - 2) continue;
        int local = j - (c - 1);
        double g[9];
        if (m->kb[f * M + c] > 0.0) {
            acl_bending_connector(m->kb[f * M + c], m->phi0[f * M + c], x + 3 * (c - 1), x + 3 * c,
                                  x + 3 * (c + 1), g, NULL);
            for (int k = 0; k < 3; k++) F[k] -= g[3 * local + k];
        }
        if (dynamic && m->mub[f * M + c] > 0.0) {
            double W[27], w[3] = {0, 0, 0};
            acl_bend_rate_jacobian(x + 3 * (c - 1), x + 3 * c, x + 3 * (c + 1), W);
            for (int r = 0; r < 3; r++)
                for (int k = 0; k < 9; k++) w[r] += W[9 * r + k] * v[3 * (c - 1) + k];
            for (int k = 0; k < 3; k++) {
                int a = 3 * local + k;
                F[k] -= m->mub[f * M + c] * (W[a] * w[0] + W[9 + a] * w[1] + W[18 + a] * w[2]);
            }
        }
    }
}

static void compute_outputs(AclModel *m)
{
    const int N = m->N, M = m->M;
    const int dynamic = m->p.solver != ACL_SOLVER_QUASISTATIC;
    AclOutputs *o = &m->out;
    memset(o->tibiaF, 0, sizeof o->tibiaF);
    memset(o->tibiaM, 0, sizeof o->tibiaM);
    memset(o->femurF, 0, sizeof o->femurF);
    o->energy = 0.0;
    for (int f = 0; f < N; f++) {
        const double *x = knot(m, m->x, f, 0), *v = knot(m, m->v, f, 0);
        double len = 0.0, rest = rest_length(m, f);
        for (int s = 0; s < M - 1; s++) {
            len += v3_dist(x + 3 * (s + 1), x + 3 * s);
            o->energy += acl_axial_connector(&m->axial[f * (M - 1) + s], x + 3 * s, x + 3 * (s + 1), NULL, NULL);
        }
        for (int j = 1; j < M - 1; j++)
            if (m->kb[f * M + j] > 0.0)
                o->energy += acl_bending_connector(m->kb[f * M + j], m->phi0[f * M + j], x + 3 * (j - 1),
                                                   x + 3 * j, x + 3 * (j + 1), NULL, NULL);
        /* tension of the last axial connector */
        const AclAxial *last = &m->axial[f * (M - 1) + M - 2];
        double n[3], e, t, dfdd;
        v3_sub(x + 3 * (M - 1), x + 3 * (M - 2), n);
        double d = v3_norm(n);
        acl_axial_eval(last, d, &e, &t, &dfdd);
        if (dynamic && d > 0.0) {
            double dv[3];
            v3_sub(v + 3 * (M - 1), v + 3 * (M - 2), dv);
            t += m->mu[f] * v3_dot(n, dv) / d;
        }
        o->fiberForce[f] = t;
        o->fiberLength[f] = len;
        o->fiberChord[f] = v3_dist(x + 3 * (M - 1), x);
        o->fiberStrain[f] = (len - rest) / rest;

        double Ft[3], Ff[3], arm[3], mom[3];
        knot_force(m, f, M - 1, dynamic, Ft);
        knot_force(m, f, 0, dynamic, Ff);
        v3_sub(x + 3 * (M - 1), m->pose, arm);
        v3_cross(arm, Ft, mom);
        for (int k = 0; k < 3; k++) {
            o->tibiaF[k] += Ft[k];
            o->femurF[k] += Ff[k];
            o->tibiaM[k] += mom[k];
        }
    }
    o->ligamentForce = v3_norm(o->tibiaF);
    o->kineticEnergy = dynamic ? kinetic_energy(m, m->v) : 0.0;
    if (m->p.geometryOutputs) {
        for (int i = 0; i < 3; i++) o->area[i] = acl_cross_section_area(m->x, N, M, 0.25 * (i + 1));
        o->volume = acl_enclosed_volume(m->x, N, M);
        for (int f = 0; f < N; f++)
            for (int k = 0; k < ACL_SHAPE_POINTS; k++)
                acl_point_at_fraction(knot(m, m->x, f, 0), M, (double)k / (ACL_SHAPE_POINTS - 1),
                                      o->fiberShape + 3 * ((size_t)f * ACL_SHAPE_POINTS + (size_t)k));
    } else {
        o->area[0] = o->area[1] = o->area[2] = o->volume = 0.0;
        memset(o->fiberShape, 0, 3 * (size_t)N * ACL_SHAPE_POINTS * sizeof(double));
    }
    o->iterations = m->st.iterations;
    o->residual = m->st.residual;
    o->steps = m->st.steps;
    o->rejectedSteps = m->st.rejected;
    o->errorEstimate = m->st.error;
}

/* ------------------------------------------------------------------ */
/* Life cycle */

void acl_model_free(AclModel *m)
{
    if (!m) return;
    free(m->axial);
    free(m->phi0);
    free(m->tibiaLocal);
    free(m->x);
    free(m->bandRaw);
    free(m->bandStore);
    free(m->outStore);
    free(m->jacobian);
    free(m);
}

static int allocate(AclModel *m)
{
    const size_t N = (size_t)m->N, M = (size_t)m->M, n = 3 * N * M;
    m->axial = calloc(N * (M - 1), sizeof *m->axial);
    m->phi0 = calloc(3 * N * M + 2 * N, sizeof(double));
    m->tibiaLocal = calloc(3 * N, sizeof(double));
    m->x = calloc(17 * n, sizeof(double));
    m->bandRaw = calloc(3 * N, sizeof(AclBand));
    size_t nb = 3 * (M > 2 ? M - 2 : 0), bandLen = nb * (BAND_KD + 1);
    m->bandStore = calloc(3 * N * bandLen + 1, sizeof(double));
    m->outStore = calloc((5 + 3 * ACL_SHAPE_POINTS) * N, sizeof(double));
    m->jacobian = calloc((size_t)ACL_JAC_ROWS(m->N) * 12, sizeof(double));
    if (!m->axial || !m->phi0 || !m->tibiaLocal || !m->x || !m->bandRaw || !m->bandStore ||
        !m->outStore || !m->jacobian)
        return 1;
    m->kb = m->phi0 + N * M;
    m->mub = m->phi0 + 2 * N * M;
    m->fiberEA = m->phi0 + 3 * N * M;
    m->mu = m->fiberEA + N;
    m->v = m->x + n;
    m->x0 = m->x + 2 * n;
    m->v0 = m->x + 3 * n;
    m->xTrial = m->x + 4 * n;
    m->grad = m->x + 5 * n;
    m->dir = m->x + 6 * n;
    m->backupX = m->x + 7 * n;
    m->backupV = m->x + 8 * n;
    m->xPrev = m->x + 9 * n;
    m->backupPrev = m->x + 10 * n;
    m->xDir = m->x + 11 * n;
    m->xn = m->x + 12 * n;
    m->vn = m->x + 13 * n;
    m->vStage = m->x + 14 * n;
    m->fStart = m->x + 15 * n;
    m->fEnd = m->x + 16 * n;
    m->bandSlack = m->bandRaw + N;
    m->bandWork = m->bandRaw + 2 * N;
    for (size_t f = 0; f < 3 * N; f++) {
        m->bandRaw[f].n = (int)nb;
        m->bandRaw[f].kd = BAND_KD;
        m->bandRaw[f].ab = m->bandStore + f * bandLen;
    }
    m->out.nFibers = m->N;
    m->out.fiberForce = m->outStore;
    m->out.fiberLength = m->outStore + N;
    m->out.fiberChord = m->outStore + 2 * N;
    m->out.fiberStrain = m->outStore + 3 * N;
    m->out.fiberStiffness = m->outStore + 4 * N;
    m->out.fiberShape = m->outStore + 5 * N;
    return 0;
}

/* Segment stiffness lambda = stiffnessScale EA / d0 (N/m): a fiber of M-1
 * equal segments in series has EA per unit strain.  Outputs fiberStiffness. */
static void apply_stiffness_scale(AclModel *m)
{
    const int M = m->M;
    for (int f = 0; f < m->N; f++) {
        double ea = m->p.stiffnessScale * m->fiberEA[f];
        for (int j = 0; j < M - 1; j++) m->axial[f * (M - 1) + j].lambda = ea / m->axial[f * (M - 1) + j].d0;
        m->out.fiberStiffness[f] = ea;
    }
    m->jacobianValid = 0;
}

int acl_model_set_stiffness_scale(AclModel *m, double scale, char *err, size_t errLen)
{
    AclParams p = m->p;
    p.stiffnessScale = scale;
    if (acl_params_check(&p, err, errLen)) return 1;
    if (m->p.stiffnessScale != scale) {
        m->p.stiffnessScale = scale;
        apply_stiffness_scale(m);
    }
    return 0;
}

/* The pose the model is driven to, from the pose it was given: finite; R a
 * rotation to within ROTATION_EXACT (rounding, or the finite differences of
 * a master's Jacobian: used as given), or to within ROTATION_REPAIR (replaced
 * by the nearest rotation, with a warning); no fiber's insertion distance
 * above MAX_STRETCH times its rest length.  Nonzero, with the reason in err,
 * for a pose refused. */
static int accept_pose(const AclModel *m, const double in[12], double out[12], char *err, size_t errLen)
{
    for (int i = 0; i < 12; i++)
        if (!isfinite(in[i])) {
            snprintf(err, errLen, "tibia pose element %d (%s) is not finite", i + 1, i < 3 ? "tibia.r" : "tibia.R");
            return 1;
        }
    memcpy(out, in, 12 * sizeof(double));
    double e = acl_pose_orthonormality_error(in);
    if (e > ROTATION_EXACT) {
        if (e > ROTATION_REPAIR || acl_pose_nearest_rotation(in + 3, out + 3)) {
            snprintf(err, errLen, "tibia.R is not a rotation: |R^T R - I|, |det R - 1| up to %.3g (accepted: %g, "
                     "re-orthonormalized up to %g)", e, ROTATION_EXACT, ROTATION_REPAIR);
            return 1;
        }
        logf_(m, ACL_LOG_WARNING, "tibia.R is not orthonormal (|R^T R - I|, |det R - 1| up to %.3g > %g): "
              "replaced by the nearest rotation", e, ROTATION_EXACT);
    }
    for (int f = 0; f < m->N; f++) {
        double tib[3], rest = rest_length(m, f);
        acl_pose_apply(out, m->tibiaLocal + 3 * f, tib);
        double d = v3_dist(tib, knot(m, m->x, f, 0));
        if (d > MAX_STRETCH * rest) {
            snprintf(err, errLen, "pose outside the ligament's range: fiber %d's insertions would be %.4g m apart, "
                     "%.3g times its rest length %.4g m (at most %g)", f + 1, d, d / rest, rest, MAX_STRETCH);
            return 1;
        }
    }
    return 0;
}

/* The model in the digitized shape at the acquisition pose: everything
 * acl_model_create does but solving (also used to restore a saved state). */
static AclModel *construct(const AclSpecimen *s, const AclParams *p, const AclLogger *log,
                           char *err, size_t errLen)
{
    if (acl_params_check(p, err, errLen)) return NULL;
    if (s->nFibers < 1 || !s->fibers) {
        snprintf(err, errLen, "specimen '%s' has no fibers", s->name);
        return NULL;
    }
    AclModel *m = calloc(1, sizeof *m);
    if (!m) {
        snprintf(err, errLen, "out of memory");
        return NULL;
    }
    m->p = *p;
    if (log) m->log = *log;
    m->N = s->nFibers;
    m->M = p->particlesPerFiber;
    if (allocate(m)) {
        acl_model_free(m);
        snprintf(err, errLen, "out of memory for %d fibers of %d knots", s->nFibers, p->particlesPerFiber);
        return NULL;
    }
    const int N = m->N, M = m->M;
    m->etaLink = M > 2 ? p->interFiberViscosity / (M - 2) : 0.0;
    m->massKnot = M > 2 ? p->mass / (N * (M - 2)) : 0.0;
    memcpy(m->pose, s->acquisitionPose, sizeof m->pose);

    for (int f = 0; f < N; f++) {
        const AclFiberData *fd = &s->fibers[f];
        double *xf = knot(m, m->x, f, 0);
        if (acl_spline_resample(fd->points, fd->nPoints, M, xf)) {
            snprintf(err, errLen, "fiber %d (%s): cannot resample its %d points", f + 1, fd->name, fd->nPoints);
            acl_model_free(m);
            return NULL;
        }
        /* The rest length is the digitized curve's over (1 + refStrain), at
         * any resolution; the knots are equally spaced in arc length, so the
         * segments share it equally. */
        double rest = acl_spline_length(fd->points, fd->nPoints) / (1.0 + fd->refStrain);
        double segRest = rest / (M - 1);
        for (int j = 0; j < M - 1; j++) {
            double d = v3_dist(xf + 3 * j, xf + 3 * (j + 1));
            if (!(d > 0.0) || !isfinite(d)) {
                snprintf(err, errLen, "fiber %d (%s): resampled knots %d and %d coincide", f + 1, fd->name, j + 1, j + 2);
                acl_model_free(m);
                return NULL;
            }
        }
        /* Per-fiber properties of the specimen take precedence; else the
         * paper's whole-ligament values, shared equally by the fibers in
         * N/m: a fiber of rest length L0 has stiffness/N N/m, i.e.
         * stiffness L0 / N per unit strain (and the same for damping). */
        m->fiberEA[f] = fd->given & ACL_FIBER_STIFFNESS ? fd->stiffness : p->stiffness * rest / N;
        m->mu[f] = (fd->given & ACL_FIBER_DAMPING ? fd->damping : p->damping * rest / N) / segRest;
        for (int j = 0; j < M - 1; j++) {
            AclAxial *ax = &m->axial[f * (M - 1) + j];
            ax->law = p->axialLaw;
            ax->buckles = M > 2;
            ax->d0 = segRest;
            ax->et = fd->given & ACL_FIBER_TRANSITION_STRAIN ? fd->transitionStrain : p->transitionStrain;
        }
        for (int j = 1; j < M - 1; j++) {
            /* A straight digitized fiber resamples to angles of ~1e-16 rad;
             * taken as exactly straight, since the bending law has structure
             * on the scale of phi0 (connectors.h) that rounding should not set. */
            double phi0 = acl_bend_angle(xf + 3 * (j - 1), xf + 3 * j, xf + 3 * (j + 1));
            m->phi0[f * M + j] = phi0 < ACL_STRAIGHT_ANGLE ? 0.0 : phi0;
            m->kb[f * M + j] = p->bendingStiffness / segRest;  /* EI / l: resolution independent */
            m->mub[f * M + j] = p->bendingDamping / segRest;
        }
        acl_pose_apply_inverse(s->acquisitionPose, xf + 3 * (M - 1), m->tibiaLocal + 3 * f);
    }
    apply_stiffness_scale(m);
    return m;
}

AclModel *acl_model_create(const AclSpecimen *s, const AclParams *p, const double pose[12],
                           const AclLogger *log, char *err, size_t errLen)
{
    if (!s || !p || !pose) {
        snprintf(err, errLen, "acl_model_create: NULL argument");
        return NULL;
    }
    AclModel *m = construct(s, p, log, err, errLen);
    if (!m) return NULL;

    /* Path-follow from the acquisition pose (where the fibers have their
     * digitized shape) to the initial pose. */
    char why[256];
    double start[12];
    if (accept_pose(m, pose, start, why, sizeof why)) {
        snprintf(err, errLen, "initial tibia pose refused: %s", why);
        acl_model_free(m);
        return NULL;
    }
    if (static_path(m, start, why, sizeof why)) {
        snprintf(err, errLen, "no equilibrium at the initial pose: %s", why);
        acl_model_free(m);
        return NULL;
    }
    m->hasPrev = 0; /* relaxing from the digitized shape is no path to extrapolate */
    compute_outputs(m);
    return m;
}

int acl_model_step(AclModel *m, const double pose[12], double h, char *err, size_t errLen)
{
    if (!m || !pose) {
        snprintf(err, errLen, "acl_model_step: NULL argument");
        return 1;
    }
    double target[12];
    if (accept_pose(m, pose, target, err, errLen)) return 1;
    pose = target;
    m->jacobianValid = 0;
    const int dynamic = m->p.solver != ACL_SOLVER_QUASISTATIC;
    if (!isfinite(h) || h < 0.0 || (dynamic && h == 0.0)) {
        snprintf(err, errLen, "communication step %g s is not allowed (%s)", h,
                 dynamic ? "the dynamic solvers need h > 0" : "needs h >= 0");
        return 1;
    }
    size_t n = nState(m);
    double pose0[12], hNext = m->hNext;
    memcpy(m->backupX, m->x, n * sizeof(double));
    memcpy(m->backupV, m->v, n * sizeof(double));
    memcpy(m->backupPrev, m->xPrev, n * sizeof(double));
    int hadPrev = m->hasPrev, grown = m->grown;
    StepStats st = m->st;
    memcpy(pose0, m->pose, sizeof pose0);
    memset(&m->st, 0, sizeof m->st);
    int fail;
    switch (m->p.solver) {
    case ACL_SOLVER_QUASISTATIC: fail = static_path(m, pose, err, errLen); break;
    case ACL_SOLVER_IMPLICIT: fail = sdirk_path(m, pose, h, err, errLen); break;
    case ACL_SOLVER_EXPLICIT: fail = explicit_path(m, pose, h, err, errLen); break;
    default: fail = backward_euler_path(m, pose, h, err, errLen); break;
    }
    if (fail) { /* everything a step or a state depends on, as before */
        memcpy(m->x, m->backupX, n * sizeof(double));
        memcpy(m->v, m->backupV, n * sizeof(double));
        memcpy(m->xPrev, m->backupPrev, n * sizeof(double));
        m->hasPrev = hadPrev;
        m->hNext = hNext;
        m->grown = grown;
        m->st = st;
        memcpy(m->pose, pose0, sizeof pose0);
        logf_(m, ACL_LOG_WARNING, "step refused, state kept: %s", err);
        return 1;
    }
    compute_outputs(m);
    return 0;
}

double acl_model_fiber_energy(AclModel *m, int fiber, const double *x, double *grad, double *hess)
{
    const int M = m->M, n = 3 * (M - 2);
    memcpy(knot(m, m->xTrial, fiber, 0), x, 3 * (size_t)M * sizeof(double));
    double h = m->h;
    m->h = 0.0;
    double e = objective(m, m->xTrial, fiber, fiber + 1, grad ? m->dir : NULL, hess != NULL);
    m->h = h;
    if (grad && n > 0) memcpy(grad, knot(m, m->dir, fiber, 1), (size_t)n * sizeof(double));
    if (hess)
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) hess[(size_t)i * (size_t)n + (size_t)j] = acl_band_get(&m->bandRaw[fiber], i, j);
    return e;
}

const AclOutputs *acl_model_outputs(const AclModel *m) { return &m->out; }
int acl_model_fiber_count(const AclModel *m) { return m->N; }
int acl_model_knot_count(const AclModel *m) { return m->M; }
const double *acl_model_knots(const AclModel *m, int fiber)
{
    return fiber >= 0 && fiber < m->N ? m->x + 3 * (size_t)fiber * (size_t)m->M : NULL;
}

/* ------------------------------------------------------------------ */
/* Linearization (directional derivatives) */

/* Hessian blocks of fiber f's energy that involve its tibial knot t = x_{M-1}:
 * Ett (3x3) and Eft (3(M-2) x 3, row-major; nonzero in the rows of the last
 * two free knots, coupled to t by the last axial and bending connectors). */
static void tibial_blocks(const AclModel *m, int f, double Ett[9], double *Eft)
{
    const int M = m->M;
    const double *x = m->x + 3 * (size_t)f * (size_t)M;
    double K[9], fb[3];
    memset(Ett, 0, 9 * sizeof(double));
    if (M > 2) memset(Eft, 0, 9 * (size_t)(M - 2) * sizeof(double));
    acl_axial_connector(&m->axial[f * (M - 1) + M - 2], x + 3 * (M - 2), x + 3 * (M - 1), fb, K);
    for (int k = 0; k < 9; k++) Ett[k] -= K[k]; /* E_tt = -dfb/dxb */
    if (M > 2)
        for (int k = 0; k < 9; k++) Eft[9 * (M - 3) + k] += K[k];
    double kb = M > 2 ? m->kb[f * M + M - 2] : 0.0;
    if (kb > 0.0) {
        double Hb[81];
        acl_bending_connector(kb, m->phi0[f * M + M - 2], x + 3 * (M - 3), x + 3 * (M - 2), x + 3 * (M - 1), NULL, Hb);
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) {
                Ett[3 * r + c] += Hb[(6 + r) * 9 + 6 + c];
                Eft[9 * (M - 3) + 3 * r + c] += Hb[(3 + r) * 9 + 6 + c];
                if (M > 3) Eft[9 * (M - 4) + 3 * r + c] += Hb[r * 9 + 6 + c];
            }
    }
}

/* Y = E_ff^-1 E_ft (3 columns of nb = 3 (M - 2)) for fiber f, its Hessian
 * assembled in bandRaw.  A buckled fiber may turn about its chord at no cost
 * (a null vector of E_ff that E_ft is orthogonal to at equilibrium), hence
 * the smallest shift that factorizes.  A fiber at a saddle (straight at zero
 * tension with a curved rest shape: bending alone makes straight unstable,
 * the point where a bowed fiber becomes taut) has an indefinite E_ff; its
 * response is then solved densely, with partial pivoting.  Nonzero if E_ff
 * is singular. */
static int free_knot_response(AclModel *m, int f, const double *Eft, double *Y)
{
    const int nb = 3 * (m->M - 2);
    for (double shift = 0.0; shift <= 1e-6; shift = shift == 0.0 ? 1e-14 : 10.0 * shift)
        if (factorize(m, f, shift, 0, NULL)) {
            for (int c = 0; c < 3; c++) {
                double *col = Y + (size_t)c * (size_t)nb;
                for (int i = 0; i < nb; i++) col[i] = Eft[3 * i + c];
                acl_band_solve(&m->bandWork[f], col);
            }
            return 0;
        }
    const AclBand *E = &m->bandRaw[f];
    const size_t n = (size_t)nb;
    double *A = malloc(n * (n + 3) * sizeof(double)), scale = acl_band_max_block_trace(E);
    if (!A) return 1;
    double *B = A + n * n; /* n x 3, row-major */
    for (size_t i = 0; i < n; i++) {
        for (size_t j = 0; j < n; j++) A[i * n + j] = acl_band_get(E, (int)i, (int)j);
        for (int c = 0; c < 3; c++) B[3 * i + (size_t)c] = Eft[3 * i + (size_t)c];
    }
    for (size_t k = 0; k < n; k++) {
        size_t p = k;
        for (size_t i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > fabs(A[p * n + k])) p = i;
        if (!(fabs(A[p * n + k]) > 1e-14 * scale)) {
            free(A);
            return 1;
        }
        if (p != k) {
            for (size_t j = 0; j < n; j++) {
                double t = A[k * n + j];
                A[k * n + j] = A[p * n + j];
                A[p * n + j] = t;
            }
            for (int c = 0; c < 3; c++) {
                double t = B[3 * k + (size_t)c];
                B[3 * k + (size_t)c] = B[3 * p + (size_t)c];
                B[3 * p + (size_t)c] = t;
            }
        }
        for (size_t i = k + 1; i < n; i++) {
            double l = A[i * n + k] / A[k * n + k];
            if (l == 0.0) continue;
            for (size_t j = k; j < n; j++) A[i * n + j] -= l * A[k * n + j];
            for (int c = 0; c < 3; c++) B[3 * i + (size_t)c] -= l * B[3 * k + (size_t)c];
        }
    }
    for (size_t k = n; k-- > 0;)
        for (int c = 0; c < 3; c++) {
            double v = B[3 * k + (size_t)c];
            for (size_t j = k + 1; j < n; j++) v -= A[k * n + j] * Y[(size_t)c * n + j];
            Y[(size_t)c * n + k] = v / A[k * n + k];
        }
    free(A);
    return 0;
}

static int pose_jacobian(AclModel *m, double *J, char *err, size_t errLen)
{
    const int N = m->N, M = m->M, nb = 3 * (M - 2);
    if (m->p.solver != ACL_SOLVER_QUASISTATIC) {
        snprintf(err, errLen, "directional derivatives are provided for the quasistatic solver only");
        return 1;
    }
    double *Y = M > 2 ? malloc(3 * (size_t)nb * sizeof(double)) : NULL;
    double *Eft = M > 2 ? malloc(3 * (size_t)nb * sizeof(double)) : NULL;
    if (M > 2 && (!Y || !Eft)) {
        free(Y);
        free(Eft);
        snprintf(err, errLen, "out of memory");
        return 1;
    }
    memset(J, 0, (size_t)ACL_JAC_ROWS(N) * 12 * sizeof(double));
    double hSave = m->h;
    m->h = 0.0;
    for (int f = 0; f < N; f++) {
        const double *x = knot(m, m->x, f, 0), *t = x + 3 * (M - 1);
        double Ett[9], Kc[9], Yb[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
        tibial_blocks(m, f, Ett, Eft);
        memcpy(Kc, Ett, sizeof Kc);
        if (M > 2) {
            objective(m, m->x, f, f + 1, NULL, 1);
            if (free_knot_response(m, f, Eft, Y)) {
                snprintf(err, errLen, "fiber %d: its stiffness matrix is singular", f + 1);
                m->h = hSave;
                free(Y);
                free(Eft);
                return 1;
            }
            /* Kc = Ett - Eft^T Y */
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++) {
                    double s = 0.0;
                    for (int i = 0; i < nb; i++) s += Eft[3 * i + r] * Y[(size_t)c * (size_t)nb + (size_t)i];
                    Kc[3 * r + c] -= s;
                }
            /* dx_{M-2}/dt = -(rows of knot M-2 in Y) */
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++) Yb[3 * r + c] = Y[(size_t)c * (size_t)nb + 3 * (size_t)(M - 3) + (size_t)r];
        }
        /* tension of the last segment: dT/dt = f'(d) n^T (I + Yb) */
        double n[3], e, ten, dfdd, dTdt[3];
        v3_sub(t, x + 3 * (M - 2), n);
        double d = v3_norm(n);
        acl_axial_eval(&m->axial[f * (M - 1) + M - 2], d, &e, &ten, &dfdd);
        if (d > 0.0) v3_scale(n, 1.0 / d, n);
        for (int c = 0; c < 3; c++) dTdt[c] = dfdd * (n[c] + n[0] * Yb[c] + n[1] * Yb[3 + c] + n[2] * Yb[6 + c]);

        double Ft[3], arm[3];
        knot_force(m, f, M - 1, 0, Ft);
        v3_sub(t, m->pose, arm);
        const double *pl = m->tibiaLocal + 3 * f;
        for (int c = 0; c < 12; c++) {
            /* dt/du and dr/du for input c: r_i (c < 3) or R_ij (c = 3 + 3i + j) */
            double dt[3] = {0, 0, 0}, dr[3] = {0, 0, 0}, dF[3], darm[3], m1[3], m2[3];
            if (c < 3) dt[c] = dr[c] = 1.0;
            else dt[(c - 3) / 3] = pl[(c - 3) % 3];
            for (int i = 0; i < 3; i++) dF[i] = -(Kc[3 * i] * dt[0] + Kc[3 * i + 1] * dt[1] + Kc[3 * i + 2] * dt[2]);
            v3_sub(dt, dr, darm);
            v3_cross(darm, Ft, m1);
            v3_cross(arm, dF, m2);
            for (int i = 0; i < 3; i++) {
                J[(ACL_JAC_TIBIA_F + i) * 12 + c] += dF[i];
                J[(ACL_JAC_TIBIA_M + i) * 12 + c] += m1[i] + m2[i];
            }
            J[(ACL_JAC_FIBER_FORCE + f) * 12 + c] = v3_dot(dTdt, dt);
        }
    }
    m->h = hSave;
    double F = m->out.ligamentForce;
    for (int c = 0; c < 12 && F > 0.0; c++)
        J[ACL_JAC_LIGAMENT_FORCE * 12 + c] = (m->out.tibiaF[0] * J[c] + m->out.tibiaF[1] * J[12 + c] +
                                              m->out.tibiaF[2] * J[24 + c]) / F;
    free(Y);
    free(Eft);
    return 0;
}

/* Computed once per state: a master's directional derivatives (one call per
 * seed, e.g. six for a 6x6 stiffness) all come from the same matrix. */
int acl_model_pose_jacobian(AclModel *m, double *J, char *err, size_t errLen)
{
    if (!m->jacobianValid) {
        if (pose_jacobian(m, m->jacobian, err, errLen)) return 1;
        m->jacobianValid = 1;
    }
    memcpy(J, m->jacobian, (size_t)ACL_JAC_ROWS(m->N) * 12 * sizeof(double));
    return 0;
}

/* ------------------------------------------------------------------ */
/* State: save and restore (acl_model.h; the byte codec is state.h)
 *
 * Model state, format version 3.  Little-endian, written field by field
 * (never a struct), no padding, no pointers:
 *
 *   u32  tag 0x4D4C4341 (the bytes "ACLM")
 *   u32  format version (ACL_MODEL_STATE_VERSION)
 *   u32  N, fibers (1..ACL_MAX_FIBERS)
 *   u32  M, knots per fiber (2..2560, = particlesPerFiber)
 *   the parameters in effect, in AclParams order:
 *        i32 particlesPerFiber, f64 stiffness, f64 stiffnessScale, f64 damping,
 *        f64 bendingStiffness, f64 bendingDamping, f64 interFiberViscosity,
 *        f64 mass, i32 solver, f64 tolerance, f64 maxStep,
 *        i32 geometryOutputs, i32 axialLaw, f64 transitionStrain,
 *        i32 maxIterations, f64 relTol, f64 absTol
 *   u64  fingerprint of the constants built from the specimen and the
 *        parameters (FNV-1a 64 of N, M, every axial connector's law, d0,
 *        et, the rest angles, bending stiffness and damping per knot, each
 *        fiber's EA before stiffnessScale and axial damping, the tibial
 *        insertions in the tibia frame, eta, knot mass, encoded as here): a
 *        state fits only a model built from the same specimen data with the
 *        same parameters but the tunable stiffnessScale, which it sets
 *   f64  pose[12] of the current state (r, then R row-major)
 *   u32  hasPrev (0 or 1): the quasistatic secant predictor has a history
 *   i32  iterations of the last step (>= 0)
 *   f64  largest knot force residual of the last step (>= 0)
 *   i32  internal steps accepted in the last step (>= 0)
 *   i32  internal steps rejected in the last step (>= 0)
 *   f64  error estimate of the last step (>= 0)
 *   f64  implicit and explicit: the next internal step (s, 0..maxStep; 0:
 *        none proposed yet)
 *   i32  explicit: steps accepted in a row since the step last changed
 *        (0..3)
 *   f64  x[3NM]      knot positions, fiber by fiber, knot by knot, x y z (m)
 *   f64  v[3NM]      knot velocities (m/s)
 *   f64  xPrev[3NM]  the equilibrium before the last one (secant predictor)
 *
 * Every f64 must be finite.  This is all a step depends on (the rest of the
 * model is scratch overwritten before use, or constants covered by the
 * fingerprint), so a restored model continues bit for bit as the saved one
 * would have; the outputs are not stored but recomputed from it, which gives
 * the same bits in the same binary. */

#define ACL_MODEL_STATE_TAG UINT32_C(0x4D4C4341)
#define ACL_MODEL_STATE_VERSION 3u

static uint64_t fingerprint(const AclModel *m)
{
    const size_t N = (size_t)m->N, M = (size_t)m->M;
    AclStateWriter w;
    acl_sw_init(&w, NULL, 0);
    acl_sw_u32(&w, (uint32_t)m->N);
    acl_sw_u32(&w, (uint32_t)m->M);
    for (size_t k = 0; k < N * (M - 1); k++) { /* lambda follows the tunable stiffnessScale */
        acl_sw_i32(&w, m->axial[k].law);
        acl_sw_f64(&w, m->axial[k].d0);
        acl_sw_f64(&w, m->axial[k].et);
    }
    acl_sw_f64s(&w, m->phi0, 3 * N * M + 2 * N); /* phi0, kb, mub, fiberEA, mu */
    acl_sw_f64s(&w, m->tibiaLocal, 3 * N);
    acl_sw_f64(&w, m->etaLink);
    acl_sw_f64(&w, m->massKnot);
    return w.hash;
}

static void write_state(const AclModel *m, AclStateWriter *w)
{
    size_t n = nState(m);
    acl_sw_u32(w, ACL_MODEL_STATE_TAG);
    acl_sw_u32(w, ACL_MODEL_STATE_VERSION);
    acl_sw_u32(w, (uint32_t)m->N);
    acl_sw_u32(w, (uint32_t)m->M);
    acl_state_write_params(w, &m->p);
    acl_sw_u64(w, fingerprint(m));
    acl_sw_f64s(w, m->pose, 12);
    acl_sw_u32(w, m->hasPrev ? 1u : 0u);
    acl_sw_i32(w, m->st.iterations);
    acl_sw_f64(w, m->st.residual);
    acl_sw_i32(w, m->st.steps);
    acl_sw_i32(w, m->st.rejected);
    acl_sw_f64(w, m->st.error);
    acl_sw_f64(w, m->hNext);
    acl_sw_i32(w, m->grown);
    acl_sw_f64s(w, m->x, n);
    acl_sw_f64s(w, m->v, n);
    acl_sw_f64s(w, m->xPrev, n);
}

/* Bytes of a model state of N fibers of M knots (the layout above). */
static size_t state_size_for(int N, int M)
{
    const size_t header = 4 * 4 + ACL_STATE_PARAMS_BYTES + 8, scalars = 12 * 8 + 4 + 4 + 8 + 4 + 4 + 8 + 8 + 4;
    return header + scalars + 3 * (3 * (size_t)N * (size_t)M) * 8;
}

size_t acl_model_state_size(const AclModel *m) { return state_size_for(m->N, m->M); }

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

/* The header of a model state, checked as far as it can be without a model. */
typedef struct {
    int N, M;
    AclParams p;
    uint64_t fingerprint;
    size_t dataPos; /* offset of pose[12] */
} StateHeader;

/* The scalars between the pose and the arrays. */
typedef struct {
    uint32_t hasPrev;
    StepStats st;
    double hNext;
    int grown;
} StateScalars;

/* Reads the scalars and checks their ranges (p: the state's parameters). */
static int read_scalars(AclStateReader *r, const AclParams *p, StateScalars *s)
{
    int32_t iterations = 0, steps = 0, rejected = 0, grown = 0;
    acl_sr_u32(r, &s->hasPrev, "hasPrev");
    if (!r->failed && s->hasPrev > 1) return acl_sr_fail(r, "hasPrev = %lu (0 or 1)", (unsigned long)s->hasPrev);
    acl_sr_i32(r, &iterations, "the iterations of the last step");
    if (!r->failed && iterations < 0) return acl_sr_fail(r, "negative iteration count %ld", (long)iterations);
    acl_sr_f64(r, &s->st.residual, "the residual of the last step");
    if (!r->failed && !(isfinite(s->st.residual) && s->st.residual >= 0.0))
        return acl_sr_fail(r, "the residual of the last step (%g) is not a finite value >= 0", s->st.residual);
    acl_sr_i32(r, &steps, "the internal steps of the last step");
    acl_sr_i32(r, &rejected, "the rejected internal steps of the last step");
    if (!r->failed && (steps < 0 || rejected < 0))
        return acl_sr_fail(r, "negative internal step counts %ld, %ld", (long)steps, (long)rejected);
    acl_sr_f64(r, &s->st.error, "the error estimate of the last step");
    if (!r->failed && !(isfinite(s->st.error) && s->st.error >= 0.0))
        return acl_sr_fail(r, "the error estimate of the last step (%g) is not a finite value >= 0", s->st.error);
    acl_sr_f64(r, &s->hNext, "the next internal step");
    if (!r->failed && !(s->hNext >= 0.0 && s->hNext <= p->maxStep))
        return acl_sr_fail(r, "the next internal step (%g s) is outside [0, maxStep = %g s]", s->hNext, p->maxStep);
    acl_sr_i32(r, &grown, "the accepted steps in a row");
    if (!r->failed && (grown < 0 || grown >= GROW_AFTER))
        return acl_sr_fail(r, "%ld accepted steps in a row (0..%d)", (long)grown, GROW_AFTER - 1);
    s->st.iterations = (int)iterations;
    s->st.steps = (int)steps;
    s->st.rejected = (int)rejected;
    s->grown = (int)grown;
    return r->failed;
}

/* Reads and checks the whole state (header, sizes, ranges, finite values)
 * without storing the arrays; h gets the header. */
static int check_state(const unsigned char *buf, size_t size, StateHeader *h, char *err, size_t errLen)
{
    AclStateReader r;
    uint32_t tag = 0, version = 0, N = 0, M = 0;
    StateScalars sc;
    char why[256];
    acl_sr_init(&r, buf, size, err, errLen);
    acl_sr_u32(&r, &tag, "the model state tag");
    if (!r.failed && tag != ACL_MODEL_STATE_TAG)
        return acl_sr_fail(&r, "not a model state (tag 0x%08lx, expected 0x%08lx)", (unsigned long)tag,
                           (unsigned long)ACL_MODEL_STATE_TAG);
    acl_sr_u32(&r, &version, "the model state version");
    if (!r.failed && version != ACL_MODEL_STATE_VERSION)
        return acl_sr_fail(&r, "model state format version %lu, this model reads version %u",
                           (unsigned long)version, ACL_MODEL_STATE_VERSION);
    acl_sr_u32(&r, &N, "the number of fibers");
    acl_sr_u32(&r, &M, "the number of knots per fiber");
    if (r.failed) return 1;
    if (N < 1 || N > ACL_MAX_FIBERS) return acl_sr_fail(&r, "model state with %lu fibers (1..%d)", (unsigned long)N, ACL_MAX_FIBERS);
    if (M < 2 || M > 2560) return acl_sr_fail(&r, "model state with %lu knots per fiber (2..2560)", (unsigned long)M);
    h->N = (int)N;
    h->M = (int)M;
    if (acl_state_read_params(&r, &h->p)) return 1;
    if (acl_params_check(&h->p, why, sizeof why)) return acl_sr_fail(&r, "model state: %s", why);
    if (h->p.particlesPerFiber != h->M)
        return acl_sr_fail(&r, "model state with %d knots per fiber but particlesPerFiber = %d", h->M,
                           h->p.particlesPerFiber);
    acl_sr_u64(&r, &h->fingerprint, "the model fingerprint");
    if (r.failed) return 1;
    size_t expected = state_size_for(h->N, h->M);
    if (size != expected)
        return acl_sr_fail(&r, "model state of %zu bytes, %zu expected for %d fibers of %d knots", size,
                           expected, h->N, h->M);
    h->dataPos = r.pos;
    acl_sr_finite(&r, NULL, 12, "the pose");
    if (read_scalars(&r, &h->p, &sc)) return 1;
    size_t n = 3 * (size_t)h->N * (size_t)h->M;
    acl_sr_finite(&r, NULL, n, "the knot positions");
    acl_sr_finite(&r, NULL, n, "the knot velocities");
    acl_sr_finite(&r, NULL, n, "the previous equilibrium");
    return r.failed;
}

int acl_model_state_peek(const unsigned char *buf, size_t size, int *nFibers, int *nKnots, AclParams *p,
                         char *err, size_t errLen)
{
    StateHeader h;
    if (!buf) {
        snprintf(err, errLen, "no model state (NULL)");
        return 1;
    }
    if (check_state(buf, size, &h, err, errLen)) return 1;
    if (nFibers) *nFibers = h.N;
    if (nKnots) *nKnots = h.M;
    if (p) *p = h.p;
    return 0;
}

/* Names the first parameter that differs (bitwise for the reals). */
static int params_differ(const AclParams *a, const AclParams *b, char *err, size_t errLen)
{
#define INT_FIELD(f)                                                                              \
    if (a->f != b->f) {                                                                           \
        snprintf(err, errLen, "parameter " #f " is %d in the state, %d in this model", a->f, b->f); \
        return 1;                                                                                 \
    }
#define REAL_FIELD(f)                                                                                  \
    if (memcmp(&a->f, &b->f, sizeof(double)) != 0) {                                                   \
        snprintf(err, errLen, "parameter " #f " is %.17g in the state, %.17g in this model", a->f, b->f); \
        return 1;                                                                                      \
    }
    INT_FIELD(particlesPerFiber)
    REAL_FIELD(stiffness) /* not stiffnessScale: tunable, the state's is adopted */
    REAL_FIELD(damping)
    REAL_FIELD(bendingStiffness)
    REAL_FIELD(bendingDamping)
    REAL_FIELD(interFiberViscosity)
    REAL_FIELD(mass)
    INT_FIELD(solver)
    REAL_FIELD(tolerance)
    REAL_FIELD(maxStep)
    INT_FIELD(geometryOutputs)
    INT_FIELD(axialLaw)
    REAL_FIELD(transitionStrain)
    INT_FIELD(maxIterations)
    REAL_FIELD(relTol)
    REAL_FIELD(absTol)
#undef INT_FIELD
#undef REAL_FIELD
    return 0;
}

int acl_model_state_read(AclModel *m, const unsigned char *buf, size_t size, char *err, size_t errLen)
{
    StateHeader h;
    AclStateReader r;
    char why[256];
    StateScalars sc;
    if (!m || !buf) {
        snprintf(err, errLen, "acl_model_state_read: NULL argument");
        return 1;
    }
    if (check_state(buf, size, &h, err, errLen)) return 1; /* m is not touched before this passed */
    if (h.N != m->N || h.M != m->M) {
        snprintf(err, errLen, "the state is of a model with %d fibers of %d knots, this one has %d of %d", h.N,
                 h.M, m->N, m->M);
        return 1;
    }
    if (params_differ(&h.p, &m->p, why, sizeof why)) {
        snprintf(err, errLen, "the state is of a model with other parameters: %s", why);
        return 1;
    }
    if (h.fingerprint != fingerprint(m)) {
        snprintf(err, errLen, "the state is of a model built from other specimen data (fingerprint "
                 "%016llx, this model %016llx)", (unsigned long long)h.fingerprint,
                 (unsigned long long)fingerprint(m));
        return 1;
    }
    size_t n = nState(m);
    acl_sr_init(&r, buf, size, err, errLen);
    acl_sr_bytes(&r, NULL, h.dataPos, "the header");
    acl_sr_finite(&r, m->pose, 12, "the pose");
    read_scalars(&r, &h.p, &sc);
    acl_sr_finite(&r, m->x, n, "the knot positions");
    acl_sr_finite(&r, m->v, n, "the knot velocities");
    acl_sr_finite(&r, m->xPrev, n, "the previous equilibrium");
    if (r.failed) return 1; /* cannot happen: check_state read the same */
    m->hasPrev = (int)sc.hasPrev;
    m->st = sc.st;
    m->hNext = sc.hNext;
    m->grown = sc.grown;
    m->h = 0.0;
    m->jacobianValid = 0;
    if (m->p.stiffnessScale != h.p.stiffnessScale) {
        m->p.stiffnessScale = h.p.stiffnessScale;
        apply_stiffness_scale(m);
    }
    compute_outputs(m);
    return 0;
}

AclModel *acl_model_create_from_state(const AclSpecimen *s, const unsigned char *buf, size_t size,
                                      const AclLogger *log, char *err, size_t errLen)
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
    AclModel *m = construct(s, &h.p, log, err, errLen);
    if (!m) return NULL;
    if (acl_model_state_read(m, buf, size, err, errLen)) {
        acl_model_free(m);
        return NULL;
    }
    return m;
}

const AclParams *acl_model_params(const AclModel *m) { return &m->p; }
