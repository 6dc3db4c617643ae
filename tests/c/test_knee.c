/* Unit tests of the knee model core (fmu_src/knee: knee_model.h).
 *
 * Each quantity is compared with something computed independently of the
 * model's code path:
 *  - the restraint law with its closed form (written out here), its
 *    derivative and force with central differences of the force and energy;
 *  - the kinematics with the rotation matrices composed here (the rotation
 *    log, shared with the ligament, is tested in test_pose.c);
 *  - the generalized forces with the virtual work of finite differences of
 *    the pose, the mass matrix with the kinetic energy of finite-difference
 *    velocities of the rigid shank, the Newton Jacobian with central
 *    differences of the generalized forces;
 *  - the dynamics with the analytic period of a linear oscillator, the
 *    energy decay of backward Euler on a convex potential, static equilibria
 *    with the inverse of the restraint law, the ACL stiffness correction
 *    with the equilibrium of a linear spring in parallel with the restraint
 *    and with the monolithic model it makes the coupling equal to;
 *  - rejections by the field names in the messages, failed steps and state
 *    round trips bit for bit.
 *
 * Finite differences: the 5-point stencil (error h^4/30 |f^(5)|, rounding
 * ~1.5 eps |f| / h) with h = 1e-6 (m or rad) for the Jacobians, 3-point
 * central differences with h = 1e-6 for virtual work and velocities (error
 * h^2 |f'''| / 6 ~ 1e-12 relative on the 1-rad scale of the rotations and the
 * 10-mm scale of translations, rounding ~1e-10 relative).  No stencil
 * straddles a kink of a restraint law (every engaged restraint is >= 100
 * stencil widths inside its toe or linear region). */
#include "knee_model.h"
#include "pose.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "check.h"

#define PI  3.14159265358979323846
#define DEG (PI / 180.0)

/* ------------------------------------------------------------------ */
/* Independent helpers */

static void mul3(const double A[9], const double B[9], double C[9])
{
    double T[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            T[3 * i + j] = 0.0;
            for (int k = 0; k < 3; k++) T[3 * i + j] += A[3 * i + k] * B[3 * k + j];
        }
    memcpy(C, T, sizeof T);
}
static void mul3_bt(const double A[9], const double B[9], double C[9])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            C[3 * i + j] = 0.0;
            for (int k = 0; k < 3; k++) C[3 * i + j] += A[3 * i + k] * B[3 * j + k];
        }
}
static void mv3(const double A[9], const double x[3], double y[3])
{
    for (int i = 0; i < 3; i++) y[i] = A[3 * i] * x[0] + A[3 * i + 1] * x[1] + A[3 * i + 2] * x[2];
}
static void mtv3(const double A[9], const double x[3], double y[3])
{
    for (int i = 0; i < 3; i++) y[i] = A[i] * x[0] + A[3 + i] * x[1] + A[6 + i] * x[2];
}
static double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static void cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}
/* Elementary rotations (about x, y, z) as documented in knee_model.h. */
static void rot(int axis, double a, double R[9])
{
    double c = cos(a), s = sin(a);
    int i = (axis + 1) % 3, j = (axis + 2) % 3;
    memset(R, 0, 9 * sizeof *R);
    R[4 * axis] = 1.0;
    R[4 * i] = R[4 * j] = c;
    R[3 * i + j] = -s;
    R[3 * j + i] = s;
}
/* Small-rotation vector of D ~ I: vee of its skew part. */
static void small_rot(const double D[9], double w[3])
{
    w[0] = 0.5 * (D[7] - D[5]);
    w[1] = 0.5 * (D[2] - D[6]);
    w[2] = 0.5 * (D[3] - D[1]);
}

static double max_abs(const double *a, int n)
{
    double s = 0.0;
    for (int i = 0; i < n; i++) s = fmax(s, fabs(a[i]));
    return s;
}

static void zero_inputs(KneeInputs *in, double flexion)
{
    memset(in, 0, sizeof *in);
    in->flexion = flexion;
}

/* The documented law, written out: f(u) and the inverse of f. */
static double law_f(const KneeRestraint *r, double u)
{
    double k = r->stiffness, t = r->toe;
    if (u <= 0.0) return 0.0;
    if (u < t) return k * u * u / (2.0 * t);
    return k * (u - t / 2.0);
}
static double law_df(const KneeRestraint *r, double u)
{
    if (u <= 0.0) return 0.0;
    return u < r->toe ? r->stiffness * u / r->toe : r->stiffness;
}
static double law_inverse(const KneeRestraint *r, double f)
{
    if (f <= 0.0) return 0.0;
    if (f < r->stiffness * r->toe / 2.0) return sqrt(2.0 * r->toe * f / r->stiffness);
    return f / r->stiffness + r->toe / 2.0;
}
/* Solution x >= 0 of ks x + f(x - s) = F: a linear spring ks in parallel
 * with a restraint of slack s, branch by branch. */
static double parallel_solution(const KneeRestraint *r, double ks, double F)
{
    double s = r->slack, k = r->stiffness, t = r->toe;
    if (F <= ks * s) return F / ks;
    if (t > 0.0) {
        double a = k / (2.0 * t), c = ks * s - F;
        double u = (-ks + sqrt(ks * ks - 4.0 * a * c)) / (2.0 * a);
        if (u < t) return s + u;
    }
    return (F + k * (s + t / 2.0)) / (ks + k);
}

static int outputs_equal(const KneeOutputs *a, const KneeOutputs *b)
{
    return !memcmp(a->r, b->r, sizeof a->r) && !memcmp(a->R, b->R, sizeof a->R) && !memcmp(a->q, b->q, sizeof a->q) &&
           !memcmp(a->qdot, b->qdot, sizeof a->qdot) && !memcmp(a->restraintQ, b->restraintQ, sizeof a->restraintQ) &&
           !memcmp(a->restraintF, b->restraintF, sizeof a->restraintF) &&
           !memcmp(a->restraintM, b->restraintM, sizeof a->restraintM) &&
           !memcmp(&a->contactForce, &b->contactForce, sizeof a->contactForce) &&
           !memcmp(&a->energy, &b->energy, sizeof a->energy) && a->iterations == b->iterations;
}

/* ------------------------------------------------------------------ */
/* Restraint law */

static double law_force_at(const KneeRestraint *r, double u) { return knee_restraint_law(r, u, NULL, NULL); }
static double law_energy_at(const KneeRestraint *r, double u)
{
    double e;
    knee_restraint_law(r, u, NULL, &e);
    return e;
}
static double fd5(double (*fn)(const KneeRestraint *, double), const KneeRestraint *r, double u, double h)
{
    return (8.0 * (fn(r, u + h) - fn(r, u - h)) - (fn(r, u + 2 * h) - fn(r, u - 2 * h))) / (12.0 * h);
}

static void test_restraint_law(void)
{
    KneeParams p;
    knee_params_default(&p);
    KneeRestraint linear = {0.0, 0.0, 5e4};
    for (int i = 0; i <= KNEE_N_RESTRAINTS; i++) {
        const KneeRestraint *r = i < KNEE_N_RESTRAINTS ? &p.restraint[i] : &linear;
        snprintf(g_ctx, sizeof g_ctx, "law %s", i < KNEE_N_RESTRAINTS ? knee_restraint_info(i)->name : "linear");
        double L = r->toe > 0.0 ? r->toe : 1e-3; /* the law's length scale */
        const double fr[] = {-1.0, -0.3, 0.05, 0.3, 0.7, 0.95, 1.05, 1.5, 4.0};
        for (size_t j = 0; j < sizeof fr / sizeof fr[0]; j++) {
            double u = fr[j] * L, d, e;
            double f = knee_restraint_law(r, u, &d, &e);
            double h = 1e-4 * L; /* >= 100 h from u = 0 and u = t */
            CHECK_CLOSE(f, law_f(r, u), 1e-14, 0.0);
            CHECK_CLOSE(d, law_df(r, u), 1e-14, 0.0);
            CHECK_CLOSE(d, fd5(law_force_at, r, u, h), 1e-9, 1e-12 * r->stiffness);
            CHECK_CLOSE(f, fd5(law_energy_at, r, u, h), 1e-9, 1e-12 * r->stiffness * L);
            CHECK(e >= 0.0 && f >= 0.0 && d >= 0.0, "negative energy %g, force %g or stiffness %g", e, f, d);
        }
        /* C1 at u = 0 and u = t: across a gap 2 delta, f changes by at most
         * 2 delta k and f' by at most 2 delta k / t (a jump of f' would be k). */
        for (int side = 0; side < 2; side++) {
            double ub = side ? r->toe : 0.0;
            for (double delta = 1e-6 * L; delta >= 1e-10 * L; delta *= 0.01) {
                double dm, dp, em, ep;
                double fm = knee_restraint_law(r, ub - delta, &dm, &em),
                       fp = knee_restraint_law(r, ub + delta, &dp, &ep);
                double k = r->stiffness, slope = r->toe > 0.0 ? k / r->toe : 0.0;
                CHECK(fabs(fp - fm) <= 2.0 * delta * k * 1.01, "f jumps by %g at u = %g", fp - fm, ub);
                if (r->toe > 0.0)
                    CHECK(fabs(dp - dm) <= 2.0 * delta * slope * 1.01 + 1e-12 * k, "f' jumps by %g at u = %g", dp - dm,
                          ub);
                CHECK(fabs(ep - em) <= 2.0 * delta * fmax(fp, fm) * 1.01 + 1e-15 * k * L * L, "energy jumps by %g",
                      ep - em);
            }
            double d, e, f = knee_restraint_law(r, ub, &d, &e);
            CHECK_CLOSE(f, side ? r->stiffness * r->toe / 2.0 : 0.0, 1e-14, 0.0);
            CHECK_CLOSE(e, side ? r->stiffness * r->toe * r->toe / 6.0 : 0.0, 1e-14, 0.0);
        }
    }
    /* coordinates and directions as documented */
    static const int coord[KNEE_N_RESTRAINTS] = {KNEE_DX, KNEE_DX, KNEE_DY, KNEE_DY, KNEE_DZ,
                                                 KNEE_DZ, KNEE_AX, KNEE_AX, KNEE_AY, KNEE_AY};
    static const int dir[KNEE_N_RESTRAINTS] = {-1, +1, +1, -1, -1, +1, +1, -1, +1, -1};
    g_ctx[0] = 0;
    for (int i = 0; i < KNEE_N_RESTRAINTS; i++)
        CHECK(knee_restraint_info(i)->coordinate == coord[i] && knee_restraint_info(i)->direction == dir[i],
              "restraint %d (%s): coordinate %d direction %d", i, knee_restraint_info(i)->name,
              knee_restraint_info(i)->coordinate, knee_restraint_info(i)->direction);
    CHECK(knee_restraint_info(-1) == NULL && knee_restraint_info(KNEE_N_RESTRAINTS) == NULL, "out of range info");
    /* defaults in SI */
    CHECK_CLOSE(p.restraint[KNEE_PCL].stiffness, 1e5, 1e-15, 0.0);
    CHECK_CLOSE(p.restraint[KNEE_ANTERIOR_SECONDARY].toe, 6e-3, 1e-15, 0.0);
    CHECK_CLOSE(p.restraint[KNEE_LCL].stiffness, 10.0 / DEG, 1e-15, 0.0);
    CHECK_CLOSE(p.restraint[KNEE_EXTERNAL_CAPSULE].slack, 5.0 * DEG, 1e-15, 0.0);
    CHECK_CLOSE(p.coupledRotation[12], 14.991670 * DEG, 1e-15, 0.0);
}

/* ------------------------------------------------------------------ */
/* Kinematics, generalized forces, mass matrix */

/* R_F(phi) composed here, psi interpolated here. */
static void reference_rotation(const KneeParams *p, double phi, double RF[9])
{
    double x = phi / (10.0 * DEG), psi;
    if (x <= 0.0)
        psi = p->coupledRotation[0];
    else if (x >= 12.0)
        psi = p->coupledRotation[12];
    else {
        int i = (int)floor(x);
        psi = (1.0 - (x - i)) * p->coupledRotation[i] + (x - i) * p->coupledRotation[i + 1];
    }
    double A[9], B[9];
    rot(2, -phi, A);
    rot(1, psi, B);
    mul3(A, B, RF);
}

static void test_kinematics(void)
{
    KneeParams p;
    knee_params_default(&p);
    const double phis[] = {-0.3, 0.0, 10.0 * DEG, 25.0 * DEG, 0.7, 119.0 * DEG, 120.0 * DEG, 2.5};
    const double q[5] = {2e-3, -1e-3, 1.5e-3, 0.1, -0.2};
    for (size_t j = 0; j < sizeof phis / sizeof phis[0]; j++) {
        snprintf(g_ctx, sizeof g_ctx, "kinematics, phi = %g", phis[j]);
        double RF[9], A[9], B[9], R[9], r[3], rm[3], Rm[9];
        reference_rotation(&p, phis[j], RF);
        rot(1, q[KNEE_AY], A);
        rot(0, q[KNEE_AX], B);
        mul3(A, B, R);
        mul3(RF, R, R);
        mv3(RF, q, r);
        knee_pose(&p, phis[j], q, rm, Rm);
        for (int k = 0; k < 3; k++) CHECK_CLOSE(rm[k], r[k], 0.0, 1e-16);
        for (int k = 0; k < 9; k++) CHECK_CLOSE(Rm[k], R[k], 0.0, 4e-16);
        double zero[5] = {0}, r0[3], R0[9];
        knee_pose(&p, phis[j], zero, r0, R0);
        for (int k = 0; k < 3; k++) CHECK(r0[k] == 0.0, "reference origin moved");
        for (int k = 0; k < 9; k++) CHECK_CLOSE(R0[k], RF[k], 0.0, 4e-16);
    }
    /* 25 deg: psi halfway between the 20 and 30 deg entries */
    g_ctx[0] = 0;
    {
        double zero[5] = {0}, r[3], R[9], Ry[9], Rz[9], RF[9];
        knee_pose(&p, 25.0 * DEG, zero, r, R);
        rot(2, -25.0 * DEG, Rz);
        rot(1, 0.5 * (6.268101 + 8.629776) * DEG, Ry);
        mul3(Rz, Ry, RF);
        for (int k = 0; k < 9; k++) CHECK_CLOSE(R[k], RF[k], 0.0, 1e-12);
    }
    /* signs at phi = 0: ay > 0 turns the anterior axis medially (-z),
     * ax > 0 moves the distal tibia (-y) medially, flexion swings it
     * posteriorly (-x), dx > 0 is anterior. */
    {
        double r[3], R[9], e[3], qa[5] = {0, 0, 0, 0, 0.1};
        knee_pose(&p, 0.0, qa, r, R);
        mv3(R, (double[3]){1, 0, 0}, e);
        CHECK(e[2] < 0.0, "internal rotation: anterior axis z = %g", e[2]);
        double qb[5] = {0, 0, 0, 0.1, 0};
        knee_pose(&p, 0.0, qb, r, R);
        mv3(R, (double[3]){0, -1, 0}, e);
        CHECK(e[2] < 0.0, "varus: distal axis z = %g", e[2]);
        double qz[5] = {0};
        knee_pose(&p, 0.5, qz, r, R);
        mv3(R, (double[3]){0, -1, 0}, e);
        CHECK(e[0] < 0.0, "flexion: distal axis x = %g", e[0]);
        double qd[5] = {1e-3, 0, 0, 0, 0};
        knee_pose(&p, 0.0, qd, r, R);
        CHECK(r[0] > 0.0, "drawer: r = %g", r[0]);
    }
}

/* Virtual work of (F, M) along e_i from finite differences of the pose. */
static double virtual_work(const KneeParams *p, double phi, const double q[5], int i, const double F[3],
                           const double M[3])
{
    const double eps = 1e-6;
    double qp[5], qm[5], rp[3], rm[3], Rp[9], Rm[9], D[9], w[3], dr[3];
    memcpy(qp, q, sizeof qp);
    memcpy(qm, q, sizeof qm);
    qp[i] += eps;
    qm[i] -= eps;
    knee_pose(p, phi, qp, rp, Rp);
    knee_pose(p, phi, qm, rm, Rm);
    mul3_bt(Rp, Rm, D);
    small_rot(D, w);
    for (int k = 0; k < 3; k++) dr[k] = rp[k] - rm[k];
    return (dot3(F, dr) + dot3(M, w)) / (2.0 * eps);
}

static void test_generalized_forces(void)
{
    KneeParams p;
    knee_params_default(&p);
    const double F[3] = {12.0, -30.0, 7.0}, M[3] = {1.5, -0.8, 2.2};
    const double qs[3][5] = {{0, 0, 0, 0, 0}, {2e-3, -1e-3, 1.5e-3, 0.1, -0.2}, {-4e-3, 2e-3, -1e-3, -0.3, 0.6}};
    const double phis[3] = {0.0, 0.7, 1.9};
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            snprintf(g_ctx, sizeof g_ctx, "generalized force, phi %g, q %d", phis[b], a);
            double Q[5];
            knee_generalized_force(&p, phis[b], qs[a], F, M, Q);
            for (int i = 0; i < 5; i++)
                CHECK_CLOSE(Q[i], virtual_work(&p, phis[b], qs[a], i, F, M), 1e-9, 1e-9 * max_abs(F, 3));
        }

    /* the outputs' restraint load reproduces the restraint generalized force */
    g_ctx[0] = 0;
    KneeInputs in;
    zero_inputs(&in, 0.7);
    char err[256];
    KneeModel *m = knee_model_create(&p, &in, err, sizeof err);
    if (!m) {
        CHECK(0, "create: %s", err);
        return;
    }
    double s[KNEE_STATE_DOUBLES] = {4e-3, 0.3e-3, -1.7e-3, 6 * DEG, -9 * DEG, 0.02, -0.01, 0.03, 0.1, -0.2, 0.7};
    CHECK(knee_model_set_state(m, s, err, sizeof err) == 0, "set_state: %s", err);
    const KneeOutputs *o = knee_model_outputs(m);
    double Q[5];
    knee_generalized_force(&p, 0.7, s, o->restraintF, o->restraintM, Q);
    for (int i = 0; i < 5; i++) CHECK_CLOSE(Q[i], o->restraintQ[i], 1e-12, 1e-12 * max_abs(o->restraintQ, 5));
    /* restraintQ by hand: the engaged restraints and the damping */
    const KneeRestraint *R = p.restraint;
    double ref[5] = {-law_f(&R[KNEE_ANTERIOR_SECONDARY], s[0] - R[KNEE_ANTERIOR_SECONDARY].slack),
                     -law_f(&R[KNEE_CONTACT], s[1]), law_f(&R[KNEE_MEDIAL], -s[2] - R[KNEE_MEDIAL].slack),
                     -law_f(&R[KNEE_LCL], s[3] - R[KNEE_LCL].slack),
                     law_f(&R[KNEE_EXTERNAL_CAPSULE], -s[4] - R[KNEE_EXTERNAL_CAPSULE].slack)};
    for (int i = 0; i < 5; i++) {
        ref[i] -= (i < 3 ? p.translationalDamping : p.rotationalDamping) * s[5 + i];
        CHECK_CLOSE(o->restraintQ[i], ref[i], 1e-13, 0.0);
    }
    CHECK_CLOSE(o->contactForce, law_f(&R[KNEE_CONTACT], s[1]), 1e-14, 0.0);
    CHECK(o->contactForce > 0.0, "contact force %g", o->contactForce);
    knee_model_free(m);
}

/* Kinetic energy of the rigid shank moving with qdot = u at q = 0, from the
 * finite-difference velocities of the pose. */
static double kinetic_energy_fd(const KneeParams *p, double phi, const double u[5])
{
    const double eps = 1e-6;
    double qp[5], qm[5], rp[3], rm[3], Rp[9], Rm[9], r[3], R[9], D[9], w[3], v[3], Rc[3], wxc[3], wb[3];
    for (int i = 0; i < 5; i++) qp[i] = eps * u[i], qm[i] = -eps * u[i];
    knee_pose(p, phi, qp, rp, Rp);
    knee_pose(p, phi, qm, rm, Rm);
    double zero[5] = {0};
    knee_pose(p, phi, zero, r, R);
    mul3_bt(Rp, Rm, D);
    small_rot(D, w);
    for (int k = 0; k < 3; k++) w[k] /= 2.0 * eps, v[k] = (rp[k] - rm[k]) / (2.0 * eps);
    mv3(R, p->com, Rc);
    cross3(w, Rc, wxc);
    for (int k = 0; k < 3; k++) v[k] += wxc[k];
    mtv3(R, w, wb);
    return 0.5 * p->mass * dot3(v, v) +
           0.5 * (p->inertia[0] * wb[0] * wb[0] + p->inertia[1] * wb[1] * wb[1] + p->inertia[2] * wb[2] * wb[2]);
}

static void test_mass_matrix(void)
{
    KneeParams p;
    knee_params_default(&p);
    const double coms[2][3] = {{0.0, -0.186, 0.0}, {0.012, -0.17, 0.025}};
    for (int c = 0; c < 2; c++) {
        snprintf(g_ctx, sizeof g_ctx, "mass matrix, com %d", c);
        memcpy(p.com, coms[c], sizeof p.com);
        double M[25], ref[25];
        knee_mass_matrix(&p, M);
        /* polarization: M_ii = 2 T(e_i), M_ij = T(e_i + e_j) - T(e_i) - T(e_j) */
        double Ti[5];
        for (int i = 0; i < 5; i++) {
            double u[5] = {0};
            u[i] = 1.0;
            Ti[i] = kinetic_energy_fd(&p, 0.7, u);
            ref[6 * i] = 2.0 * Ti[i];
        }
        for (int i = 0; i < 5; i++)
            for (int j = 0; j < i; j++) {
                double u[5] = {0};
                u[i] = u[j] = 1.0;
                ref[5 * i + j] = ref[5 * j + i] = kinetic_energy_fd(&p, 0.7, u) - Ti[i] - Ti[j];
            }
        for (int i = 0; i < 25; i++) CHECK_CLOSE(M[i], ref[i], 0.0, 1e-9 * p.mass);
        for (int i = 0; i < 5; i++)
            for (int j = 0; j < 5; j++) CHECK(M[5 * i + j] == M[5 * j + i], "asymmetric at %d,%d", i, j);
    }
}

/* ------------------------------------------------------------------ */
/* Newton Jacobian */

static void test_jacobian(void)
{
    KneeParams p;
    knee_params_default(&p);
    KneeInputs in;
    zero_inputs(&in, 0.7);
    const double F[3] = {40, -120, 25}, M[3] = {2.5, -1.2, 3.0}, F0[3] = {-15, 22, 7}, M0[3] = {0.3, 0.2, -0.4};
    memcpy(in.loadF, F, sizeof F);
    memcpy(in.loadM, M, sizeof M);
    memcpy(in.aclF, F0, sizeof F0);
    memcpy(in.aclM, M0, sizeof M0);
    /* a non-symmetric stiffness: translational ~3e4 N/m, rotational ~10
     * N·m/rad, coupling ~300 N/rad */
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++) {
            double scale = i < 3 && j < 3 ? 3e4 : (i >= 3 && j >= 3 ? 10.0 : 300.0);
            in.aclK[6 * i + j] = scale * ((i == j ? 1.0 : 0.0) + 0.3 * sin(1.0 + 7.0 * i + 3.0 * j));
        }
    /* engaged: anteriorSecondary (toe, u = 3 mm), contact (toe, 0.2 mm),
     * medial (toe, 0.5 mm), lcl (toe, 2 deg), internalCapsule (toe, 7 deg) */
    const double q[5] = {5e-3, 0.2e-3, -1.5e-3, 4 * DEG, 12 * DEG}, v[5] = {0.01, -0.02, 0.005, 0.1, -0.3};
    const double q0[5] = {4e-3, 0.1e-3, -1e-3, 1 * DEG, 2 * DEG};
    double r0[3], R0[9];
    knee_pose(&p, 0.6, q0, r0, R0);
    double Q[5], J[25], ref[25];
    knee_forces(&p, &in, r0, R0, 0.7, q, v, Q, J);
    const double h = 1e-6;
    for (int k = 0; k < 5; k++) {
        double o[4][5], qq[5];
        static const double off[4] = {1, -1, 2, -2};
        for (int s = 0; s < 4; s++) {
            memcpy(qq, q, sizeof qq);
            qq[k] += off[s] * h;
            knee_forces(&p, &in, r0, R0, 0.7, qq, v, o[s], NULL);
        }
        for (int i = 0; i < 5; i++) ref[5 * i + k] = (8.0 * (o[0][i] - o[1][i]) - (o[2][i] - o[3][i])) / (12.0 * h);
    }
    /* row scale: the largest entry of the row (N/m and N/rad, or N·m/m and
     * N·m/rad); FD rounding ~ eps |Q| / h ~ 1e-8 */
    for (int i = 0; i < 5; i++) {
        snprintf(g_ctx, sizeof g_ctx, "Jacobian row %d", i);
        double rs = max_abs(ref + 5 * i, 5);
        for (int j = 0; j < 5; j++) CHECK_CLOSE(J[5 * i + j], ref[5 * i + j], 1e-7, 1e-9 * rs + 1e-6);
    }
    /* the K term matters: without it the Jacobian differs */
    KneeInputs in0 = in;
    memset(in0.aclK, 0, sizeof in0.aclK);
    double J0[25], Q0[5];
    knee_forces(&p, &in0, r0, R0, 0.7, q, v, Q0, J0);
    g_ctx[0] = 0;
    CHECK(fabs(J0[0] - J[0]) > 1e3, "K term missing from the Jacobian");
    /* damping: Q(v + dv) - Q(v) = -c dv */
    for (int i = 0; i < 5; i++) {
        double vv[5], Qv[5];
        memcpy(vv, v, sizeof vv);
        vv[i] += 0.1;
        knee_forces(&p, &in, r0, R0, 0.7, q, vv, Qv, NULL);
        for (int j = 0; j < 5; j++)
            CHECK_CLOSE(Qv[j] - Q[j], i == j ? -0.1 * (i < 3 ? p.translationalDamping : p.rotationalDamping) : 0.0,
                        1e-9, 1e-9);
    }
}

/* ------------------------------------------------------------------ */
/* Ligament strands (OpenSim's Blankevoort1991Ligament without damping) */

/* The documented strand law, written out: tension and elastic energy at
 * length l (k N per unit strain, slack length l0, transition strain et). */
static double strand_f(double k, double l0, double et, double l)
{
    double e = (l - l0) / l0;
    if (e <= 0.0) return 0.0;
    return e < et ? k * e * e / (2.0 * et) : k * (e - et / 2.0);
}
static double strand_energy(double k, double l0, double et, double l)
{
    /* l0 * integral of f over the strain, by Simpson's rule on each branch
     * (exact: f is quadratic in the toe, linear beyond) */
    double e = (l - l0) / l0, w = 0.0;
    if (e <= 0.0) return 0.0;
    double a = fmin(e, et), m = 0.5 * a;
    w += a / 6.0 * (0.0 + 4.0 * strand_f(k, l0, et, l0 * (1.0 + m)) + strand_f(k, l0, et, l0 * (1.0 + a)));
    if (e > et) {
        double b = 0.5 * (et + e);
        w += (e - et) / 6.0 *
             (strand_f(k, l0, et, l0 * (1.0 + et)) + 4.0 * strand_f(k, l0, et, l0 * (1.0 + b)) +
              strand_f(k, l0, et, l0 * (1.0 + e)));
    }
    return l0 * w;
}

/* The strands' elastic energy at (flexion, q), from the pose and the table. */
static double strands_energy(const KneeParams *p, double flexion, const double q[5])
{
    double r[3], R[9], E = 0.0;
    knee_pose(p, flexion, q, r, R);
    for (int i = 0; i < KNEE_N_LIGAMENTS; i++) {
        const KneeLigament *g = &KNEE_LIGAMENTS[i];
        double x[3], d[3];
        mv3(R, g->tibia, x);
        for (int j = 0; j < 3; j++) d[j] = r[j] + x[j] - g->femur[j];
        E += strand_energy(g->stiffness, g->slackLength, g->transitionStrain,
                           sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]));
    }
    return E;
}

static void test_strand_law(void)
{
    const double k = 500.0, l0 = 0.03, et = 0.06, h = 1e-7;
    static const double strains[] = {-0.2, -1e-3, 1e-3, 0.02, 0.059, 0.061, 0.1, 0.3};
    g_ctx[0] = 0;
    for (size_t i = 0; i < sizeof strains / sizeof *strains; i++) {
        double l = l0 * (1.0 + strains[i]), d, w;
        snprintf(g_ctx, sizeof g_ctx, "strand law at strain %g", strains[i]);
        double f = knee_strand_law(k, l0, et, l, &d, &w);
        CHECK_CLOSE(f, strand_f(k, l0, et, l), 1e-14, 0.0);
        CHECK_CLOSE(w, strand_energy(k, l0, et, l), 1e-12, 1e-18);
        /* f' against central differences of f, f against those of the energy */
        double fp[4], wp[4];
        static const double off[4] = {1, -1, 2, -2};
        for (int s = 0; s < 4; s++) fp[s] = knee_strand_law(k, l0, et, l + off[s] * h, NULL, &wp[s]);
        CHECK_CLOSE(d, (8.0 * (fp[0] - fp[1]) - (fp[2] - fp[3])) / (12.0 * h), 1e-7, 1e-9 * k / l0);
        CHECK_CLOSE(f, (8.0 * (wp[0] - wp[1]) - (wp[2] - wp[3])) / (12.0 * h), 1e-7, 1e-9 * k);
    }
    /* C1 at the transition strain, slack at and below l0 */
    double d1, d2;
    g_ctx[0] = 0;
    CHECK_CLOSE(knee_strand_law(k, l0, et, l0 * (1.0 + et) * (1 - 1e-15), &d1, NULL),
                knee_strand_law(k, l0, et, l0 * (1.0 + et) * (1 + 1e-15), &d2, NULL), 1e-12, 0.0);
    CHECK_CLOSE(d1, d2, 1e-12, 0.0);
    CHECK_CLOSE(knee_strand_law(k, l0, et, l0 * (1.0 + et), NULL, NULL), k * et / 2.0, 1e-14, 0.0);
    CHECK(knee_strand_law(k, l0, et, l0, &d1, NULL) == 0.0 && d1 == 0.0, "a strand at its slack length pulls");
}

/* The strands' generalized force is minus the gradient of their energy
 * (central differences of the energy computed here), equals J^T of their
 * force and moment (the outputs ligaments.F, .M), and the Newton Jacobian
 * equals central differences of the generalized force. */
static int test_strands(void)
{
    KneeParams p;
    knee_params_default(&p);
    for (int i = 0; i < KNEE_N_RESTRAINTS; i++) p.restraint[i].stiffness = 0.0;
    p.ligaments = 1;
    /* OpenSim JAM's pose at the start of its anterior laxity load (25 deg,
     * knee_add_r 1.82 deg, knee_rot_r -2.84 deg, t (1.21, 1.05, -1.95) mm) */
    for (int i = 0; i < KNEE_N_COUPLED; i++) p.coupledRotation[i] = -2.8394 * DEG;
    p.referenceAdduction = 1.8232 * DEG;
    p.referenceOffset[0] = 1.2086e-3, p.referenceOffset[1] = 1.0476e-3, p.referenceOffset[2] = -1.9504e-3;
    const double phi = 25.0 * DEG, v[5] = {0};
    /* drawn anteriorly, with varus and external rotation: PCL slack, MCL and
     * LCL strands in toe and linear regions */
    static const double qs[3][5] = {{6e-3, -1e-3, 0.5e-3, 2 * DEG, -3 * DEG},
                                    {-4e-3, -2e-3, -1e-3, -3 * DEG, 6 * DEG},
                                    {1e-3, -3e-3, 2e-3, 1.5 * DEG, 0.5 * DEG}};
    KneeInputs in;
    zero_inputs(&in, phi);
    double r0[3] = {0}, R0[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    for (int a = 0; a < 3; a++) {
        const double *q = qs[a];
        double Q[5], J[25], ref[25], rq[3], Rq[9];
        knee_forces(&p, &in, r0, R0, phi, q, v, Q, J);
        /* no stencil on a kink: every strand's strain away from 0 and et by
         * more than the stencil moves it (~2 h / l0 ~ 1e-4) */
        knee_pose(&p, phi, q, rq, Rq);
        int engaged = 0;
        for (int i = 0; i < KNEE_N_LIGAMENTS; i++) {
            const KneeLigament *g = &KNEE_LIGAMENTS[i];
            double x[3], d[3];
            mv3(Rq, g->tibia, x);
            for (int j = 0; j < 3; j++) d[j] = rq[j] + x[j] - g->femur[j];
            double e = (sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) - g->slackLength) / g->slackLength;
            snprintf(g_ctx, sizeof g_ctx, "pose %d strand %s", a, g->name);
            CHECK(fabs(e) > 2e-4 && fabs(e - g->transitionStrain) > 2e-4, "strain %g at a kink", e);
            engaged += e > 0.0;
        }
        snprintf(g_ctx, sizeof g_ctx, "pose %d", a);
        CHECK(engaged >= 3, "only %d strands engaged", engaged);
        const double h = 1e-6;
        static const double off[4] = {1, -1, 2, -2};
        for (int kk = 0; kk < 5; kk++) {
            double o[4][5], E[4], qq[5];
            for (int s = 0; s < 4; s++) {
                memcpy(qq, q, sizeof qq);
                qq[kk] += off[s] * h;
                knee_forces(&p, &in, r0, R0, phi, qq, v, o[s], NULL);
                E[s] = strands_energy(&p, phi, qq);
            }
            double grad = (8.0 * (E[0] - E[1]) - (E[2] - E[3])) / (12.0 * h);
            CHECK_CLOSE(Q[kk], -grad, 1e-6, 1e-6);
            for (int i = 0; i < 5; i++)
                ref[5 * i + kk] = (8.0 * (o[0][i] - o[1][i]) - (o[2][i] - o[3][i])) / (12.0 * h);
        }
        for (int i = 0; i < 5; i++) {
            double rs = max_abs(ref + 5 * i, 5);
            CHECK(rs > 0.0, "row %d of the Jacobian is zero", i);
            for (int j = 0; j < 5; j++) CHECK_CLOSE(J[5 * i + j], ref[5 * i + j], 1e-6, 1e-8 * rs + 1e-6);
            for (int j = 0; j < i; j++) /* a potential's Hessian is symmetric */
                CHECK_CLOSE(J[5 * i + j], J[5 * j + i], 1e-9, 1e-9 * rs);
        }
        /* the outputs: Q = J^T (ligaments.F, ligaments.M), the energy, the strand forces */
        KneeModel *m = knee_model_create(&p, &in, NULL, 0);
        REQUIRE(m);
        double st[KNEE_STATE_DOUBLES] = {0};
        memcpy(st, q, 5 * sizeof *q);
        st[10] = phi;
        REQUIRE(knee_model_set_state(m, st, NULL, 0) == 0);
        const KneeOutputs *out = knee_model_outputs(m);
        double Qf[5], sum = 0.0;
        knee_generalized_force(&p, phi, q, out->ligamentsF, out->ligamentsM, Qf);
        for (int i = 0; i < 5; i++) {
            CHECK_CLOSE(out->restraintQ[i], Q[i], 1e-12, 1e-12);
            CHECK_CLOSE(Qf[i], Q[i], 1e-12, 1e-12);
        }
        CHECK_CLOSE(out->energy, strands_energy(&p, phi, q), 1e-12, 1e-15);
        for (int i = 0; i < KNEE_N_LIGAMENTS; i++) {
            const KneeLigament *g = &KNEE_LIGAMENTS[i];
            CHECK_CLOSE(out->ligamentForce[i],
                        strand_f(g->stiffness, g->slackLength, g->transitionStrain,
                                 g->slackLength * (1.0 + out->ligamentStrain[i])),
                        1e-12, 1e-12);
            sum += out->ligamentForce[i];
        }
        CHECK(sum > 1.0, "strands carry %g N", sum);
        knee_model_free(m);
    }
    /* ligaments = 0: no strand acts */
    p.ligaments = 0;
    double Q[5];
    knee_forces(&p, &in, r0, R0, phi, qs[0], v, Q, NULL);
    g_ctx[0] = 0;
    CHECK(max_abs(Q, 5) == 0.0, "strands act with ligaments = 0");
    return 0;
}

/* ------------------------------------------------------------------ */
/* Dynamics */

/* Runs `steps` steps of h with constant inputs; returns 0 or the failure. */
static int run(KneeModel *m, const KneeInputs *in, double h, int steps)
{
    char err[512];
    for (int i = 0; i < steps; i++)
        if (knee_model_step(m, in, h, err, sizeof err)) {
            CHECK(0, "step %d: %s", i, err);
            return 1;
        }
    return 0;
}

/* dx released from 1 mm with linear restraints on dx and everything else
 * stiff: period 2 pi sqrt(m / k). */
static int free_oscillation(const double com[3], int decoupled)
{
    KneeParams p;
    knee_params_default(&p);
    const double k = 12e3;
    memcpy(p.com, com, sizeof p.com);
    for (int i = 0; i < KNEE_N_RESTRAINTS; i++) {
        p.restraint[i].slack = p.restraint[i].toe = 0.0;
        if (knee_restraint_info(i)->coordinate == KNEE_DX)
            p.restraint[i].stiffness = k;
        else
            p.restraint[i].stiffness *= 1000.0;
    }
    p.translationalDamping = p.rotationalDamping = 0.0;
    p.maxStep = 1e-5;
    KneeInputs in;
    zero_inputs(&in, 30 * DEG);
    char err[256];
    KneeModel *m = knee_model_create(&p, &in, err, sizeof err);
    REQUIRE(m);
    double s[KNEE_STATE_DOUBLES] = {1e-3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 30 * DEG};
    REQUIRE(knee_model_set_state(m, s, err, sizeof err) == 0);
    const double h = 1e-4, T = 2 * PI * sqrt(p.mass / k);
    double crossings[5], t = 0.0, prev = 1e-3;
    int nc = 0;
    while (nc < 5 && t < 4 * T) {
        if (run(m, &in, h, 1)) break;
        t += h;
        double x = knee_model_outputs(m)->q[KNEE_DX];
        if ((prev > 0.0) != (x > 0.0)) crossings[nc++] = t - h * x / (x - prev);
        prev = x;
    }
    REQUIRE(nc == 5);
    double period = (crossings[4] - crossings[0]) / 2.0;
    CHECK_CLOSE(period, T, 0.01, 0.0);
    /* the inertia coupling to the (finitely) stiff coordinates shifts it by
     * ~1e-4 */
    CHECK_CLOSE(period, T, 1e-3, 0.0);
    if (decoupled) {
        /* backward Euler turns the phase by atan(w hs) per substep: a period
         * longer by (w hs)^2 / 3 ~ 1e-7 */
        double hs = p.maxStep, w = 2 * PI / T;
        CHECK_CLOSE(period, 2 * PI * hs / atan(w * hs), 1e-9, 0.0);
    }
    knee_model_free(m);
    return 0;
}

static void test_free_oscillation(void)
{
    snprintf(g_ctx, sizeof g_ctx, "free oscillation, default com");
    free_oscillation((double[3]){0.0, -0.186, 0.0}, 1);
    /* an off-axis centre of mass couples dx to ay by inertia */
    snprintf(g_ctx, sizeof g_ctx, "free oscillation, off-axis com");
    free_oscillation((double[3]){0.01, -0.186, 0.02}, 0);
}

static int test_energy_decay(void)
{
    snprintf(g_ctx, sizeof g_ctx, "energy decay");
    KneeParams p;
    knee_params_default(&p);
    p.com[0] = 0.01, p.com[2] = 0.015; /* couple all coordinates by inertia */
    KneeInputs in;
    zero_inputs(&in, 0.5);
    char err[256];
    KneeModel *m = knee_model_create(&p, &in, err, sizeof err);
    REQUIRE(m);
    double s[KNEE_STATE_DOUBLES] = {3e-3, -0.3e-3, 1.5e-3, 4 * DEG, -8 * DEG, 0.1, 0.0, -0.05, 0.5, 1.0, 0.5};
    REQUIRE(knee_model_set_state(m, s, err, sizeof err) == 0);
    double E0 = knee_model_outputs(m)->energy, E = E0;
    int increases = 0;
    for (int i = 0; i < 500; i++) {
        if (run(m, &in, 1e-3, 1)) break;
        double En = knee_model_outputs(m)->energy;
        if (En > E + 1e-13 * E0) increases++;
        E = En;
    }
    CHECK(increases == 0, "energy increased in %d steps", increases);
    /* the toe regions release their last energy slowly (the restoring force
     * vanishes quadratically at the slack) */
    CHECK(E < 1e-2 * E0, "energy %g of %g not dissipated", E, E0);
    knee_model_free(m);
    return 0;
}

/* A constant load held at flexion 30 deg until rest: the loaded coordinate
 * at the inverse of its restraint law, zero residual. */
static int static_case(const char *label, const double F[3], const double M[3], int coord, int restraint, double Qload)
{
    snprintf(g_ctx, sizeof g_ctx, "static %s", label);
    KneeParams p;
    knee_params_default(&p);
    KneeInputs in;
    zero_inputs(&in, 30 * DEG);
    memcpy(in.loadF, F, sizeof in.loadF);
    memcpy(in.loadM, M, sizeof in.loadM);
    char err[256];
    KneeModel *m = knee_model_create(&p, &in, err, sizeof err);
    REQUIRE(m);
    REQUIRE(run(m, &in, 0.01, 400) == 0);
    const KneeOutputs *o = knee_model_outputs(m);
    const KneeRestraint *r = &p.restraint[restraint];
    double sigma = knee_restraint_info(restraint)->direction;
    double expect = sigma * (r->slack + law_inverse(r, fabs(Qload)));
    CHECK_CLOSE(o->q[coord], expect, 0.0, 1e-6);
    double Ql[5];
    knee_generalized_force(&p, 30 * DEG, o->q, F, M, Ql);
    CHECK_CLOSE(Ql[coord], Qload, 1e-9, 0.0);
    for (int i = 0; i < 5; i++) CHECK_CLOSE(o->restraintQ[i] + Ql[i], 0.0, 0.0, 1e-6 * fabs(Qload));
    for (int i = 0; i < 5; i++) CHECK_CLOSE(o->qdot[i], 0.0, 0.0, 1e-8);
    knee_model_free(m);
    return 0;
}

static void test_static(void)
{
    KneeParams p;
    knee_params_default(&p);
    double r[3], RF[9], n[3], ay[3], zero[5] = {0}, M0[3] = {0, 0, 0}, F0[3] = {0, 0, 0};
    knee_pose(&p, 30 * DEG, zero, r, RF);
    mv3(RF, (double[3]){1, 0, 0}, n); /* anterior axis of the reference tibia */
    mv3(RF, (double[3]){0, 1, 0}, ay);
    double F[3], M[3];
    for (int k = 0; k < 3; k++) F[k] = 100.0 * n[k];
    static_case("anterior 100 N (linear region)", F, M0, KNEE_DX, KNEE_ANTERIOR_SECONDARY, 100.0);
    for (int k = 0; k < 3; k++) F[k] = 20.0 * n[k];
    static_case("anterior 20 N (toe region)", F, M0, KNEE_DX, KNEE_ANTERIOR_SECONDARY, 20.0);
    for (int k = 0; k < 3; k++) F[k] = -150.0 * n[k];
    static_case("posterior 150 N", F, M0, KNEE_DX, KNEE_PCL, -150.0);
    for (int k = 0; k < 3; k++) M[k] = 5.0 * n[k];
    static_case("varus 5 N·m", F0, M, KNEE_AX, KNEE_LCL, 5.0);
    for (int k = 0; k < 3; k++) M[k] = 2.0 * ay[k];
    static_case("internal 2 N·m", F0, M, KNEE_AY, KNEE_INTERNAL_CAPSULE, 2.0);
}

/* ------------------------------------------------------------------ */
/* ACL stiffness correction */

/* Drives the model with the ACL as a linear spring ks on the coordinate
 * `coord` (dx: along n, or ay: about n) through the coupling inputs: each
 * step acl.F/acl.M = the spring's load at the step's start pose, acl.K its
 * stiffness.  Returns the coordinate after time T in steps of h (monolithic
 * = one step from rest, acl.F = 0, acl.K only). */
static int acl_spring_run(int coord, double ks, const double load[6], double T, double h, int correct, double *out)
{
    KneeParams p;
    knee_params_default(&p);
    const double phi = 30 * DEG;
    double r[3], RF[9], n[3], zero[5] = {0};
    knee_pose(&p, phi, zero, r, RF);
    mv3(RF, (double[3]){coord == KNEE_DX ? 1.0 : 0.0, coord == KNEE_AY ? 1.0 : 0.0, 0.0}, n);
    KneeInputs in;
    zero_inputs(&in, phi);
    memcpy(in.loadF, load, 3 * sizeof *load);
    memcpy(in.loadM, load + 3, 3 * sizeof *load);
    int off = coord == KNEE_DX ? 0 : 3;
    if (correct)
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) in.aclK[6 * (off + i) + off + j] = ks * n[i] * n[j];
    char err[256];
    KneeModel *m = knee_model_create(&p, &in, err, sizeof err);
    REQUIRE(m);
    int steps = (int)lround(T / h);
    for (int s = 0; s < steps; s++) {
        const KneeOutputs *o = knee_model_outputs(m);
        /* the spring's load at the current pose: -ks n (n . r) or, about n,
         * -ks n (n . log R_F^T R) with R_F^T R = Ry(ay) */
        double x;
        if (coord == KNEE_DX)
            x = dot3(n, o->r);
        else {
            double D[9], th[3];
            mul3_bt(o->R, RF, D);
            acl_rotation_log(D, th);
            x = dot3(n, th);
        }
        for (int i = 0; i < 3; i++) {
            double f = -ks * x * n[i];
            if (coord == KNEE_DX)
                in.aclF[i] = f;
            else
                in.aclM[i] = f;
        }
        if (knee_model_step(m, &in, h, err, sizeof err)) {
            CHECK(0, "step %d: %s", s, err);
            knee_model_free(m);
            return 1;
        }
    }
    *out = knee_model_outputs(m)->q[coord];
    knee_model_free(m);
    return 0;
}

static void test_stiffness_correction(void)
{
    KneeParams p;
    knee_params_default(&p);
    double r[3], RF[9], n[3], ny[3], zero[5] = {0};
    knee_pose(&p, 30 * DEG, zero, r, RF);
    mv3(RF, (double[3]){1, 0, 0}, n);
    mv3(RF, (double[3]){0, 1, 0}, ny);

    /* drawer: 30 N/mm in parallel with anteriorSecondary, 100 N anterior */
    const double ks = 3e4, Fa = 100.0;
    double load[6] = {Fa * n[0], Fa * n[1], Fa * n[2], 0, 0, 0};
    double expect = parallel_solution(&p.restraint[KNEE_ANTERIOR_SECONDARY], ks, Fa);
    double mono, cosim, cosim5, half, zoh;
    snprintf(g_ctx, sizeof g_ctx, "ACL spring on dx, monolithic");
    if (acl_spring_run(KNEE_DX, ks, load, 3.0, 3.0, 1, &mono) == 0) CHECK_CLOSE(mono, expect, 0.0, 1e-6);
    snprintf(g_ctx, sizeof g_ctx, "ACL spring on dx, coupled h = 0.01");
    if (acl_spring_run(KNEE_DX, ks, load, 3.0, 0.01, 1, &cosim) == 0) CHECK_CLOSE(cosim, expect, 0.0, 1e-6);
    /* the corrected coupling is the monolithic model at any step: compare
     * the transient at 0.05 s (mid-swing, dx ~ 2 mm) */
    snprintf(g_ctx, sizeof g_ctx, "ACL spring on dx, transient");
    if (acl_spring_run(KNEE_DX, ks, load, 0.05, 0.05, 1, &half) == 0 &&
        acl_spring_run(KNEE_DX, ks, load, 0.05, 0.01, 1, &cosim) == 0 &&
        acl_spring_run(KNEE_DX, ks, load, 0.05, 0.005, 1, &cosim5) == 0 &&
        acl_spring_run(KNEE_DX, ks, load, 0.05, 0.005, 0, &zoh) == 0) {
        CHECK_CLOSE(cosim, half, 0.0, 1e-11);
        CHECK_CLOSE(cosim5, half, 0.0, 1e-11);
        /* the plain zero-order hold (K = 0) lags: the check above would see it */
        CHECK(fabs(zoh - half) > 1e-7, "zero-order hold %.17g vs monolithic %.17g", zoh, half);
    }

    /* axial rotation: 10 N·m/rad about the tibia axis in parallel with
     * internalCapsule, 3 N·m internal: tests the rotation block and the log */
    const double kr = 10.0, Ta = 3.0;
    double torque[6] = {0, 0, 0, Ta * ny[0], Ta * ny[1], Ta * ny[2]};
    expect = parallel_solution(&p.restraint[KNEE_INTERNAL_CAPSULE], kr, Ta);
    snprintf(g_ctx, sizeof g_ctx, "ACL spring on ay, monolithic");
    if (acl_spring_run(KNEE_AY, kr, torque, 3.0, 3.0, 1, &mono) == 0) CHECK_CLOSE(mono, expect, 0.0, 1e-6);
    snprintf(g_ctx, sizeof g_ctx, "ACL spring on ay, coupled h = 0.01");
    if (acl_spring_run(KNEE_AY, kr, torque, 3.0, 0.01, 1, &cosim) == 0) CHECK_CLOSE(cosim, expect, 0.0, 1e-6);
    CHECK(expect > p.restraint[KNEE_INTERNAL_CAPSULE].slack + 0.05, "weak case: ay = %g", expect);
}

/* ------------------------------------------------------------------ */
/* Rejections */

static int expect_param_error(const KneeParams *p, const char *name)
{
    snprintf(g_ctx, sizeof g_ctx, "bad parameter %s", name);
    char err[256] = "", err2[256] = "";
    KneeInputs in;
    zero_inputs(&in, 0.0);
    int rc = knee_params_check(p, err, sizeof err);
    CHECK(rc == KNEE_EINVAL, "knee_params_check returned %d", rc);
    CHECK(strstr(err, name) != NULL, "message '%s' does not name %s", err, name);
    KneeModel *m = knee_model_create(p, &in, err2, sizeof err2);
    CHECK(m == NULL && strstr(err2, name) != NULL, "create: '%s'", err2);
    knee_model_free(m);
    return 0;
}

static void test_bad_params(void)
{
    KneeParams d, p;
    knee_params_default(&d);
    char err[256];
    g_ctx[0] = 0;
    CHECK(knee_params_check(&d, err, sizeof err) == 0, "defaults rejected: %s", err);
#define BAD(field, value, name)                                                                                        \
    do {                                                                                                               \
        p = d;                                                                                                         \
        p.field = value;                                                                                               \
        expect_param_error(&p, name);                                                                                  \
    } while (0)
    BAD(mass, 0.0, "mass");
    BAD(mass, NAN, "mass");
    BAD(com[1], NAN, "com[2]");
    BAD(com[0], 2.0, "com[1]");
    BAD(inertia[2], -1.0, "inertia[3]");
    BAD(inertia[0], 1.0, "inertia[1]"); /* exceeds the sum of the others */
    BAD(coupledRotation[4], INFINITY, "coupledRotation[5]");
    BAD(translationalDamping, -1.0, "translationalDamping");
    BAD(rotationalDamping, NAN, "rotationalDamping");
    BAD(maxStep, 0.0, "maxStep");
    BAD(tolerance, 0.0, "tolerance");
    BAD(maxIterations, 0, "maxIterations");
    for (int i = 0; i < KNEE_N_RESTRAINTS; i++) {
        char name[64];
        const char *rn = knee_restraint_info(i)->name;
        snprintf(name, sizeof name, "%s.slack", rn);
        BAD(restraint[i].slack, -1e-3, name);
        snprintf(name, sizeof name, "%s.toe", rn);
        BAD(restraint[i].toe, NAN, name);
        snprintf(name, sizeof name, "%s.stiffness", rn);
        BAD(restraint[i].stiffness, -1.0, name); /* 0 is accepted: the restraint is off */
    }
    BAD(referenceOffset[1], 0.2, "referenceOffset[2]");
    BAD(referenceAdduction, NAN, "referenceAdduction");
    BAD(ligaments, 2, "ligaments");
    p = d;
    p.restraint[KNEE_PCL].stiffness = 0.0;
    p.ligaments = 1;
    CHECK(knee_params_check(&p, err, sizeof err) == 0, "a restraint off with the strands on rejected: %s", err);
#undef BAD
    CHECK(knee_params_check(NULL, err, sizeof err) != 0, "NULL parameters accepted");
}

static int test_bad_inputs(void)
{
    KneeParams p;
    knee_params_default(&p);
    KneeInputs good;
    zero_inputs(&good, 0.4);
    good.loadF[0] = 30.0;
    char err[256];
    g_ctx[0] = 0;
    KneeModel *m = knee_model_create(&p, &good, err, sizeof err);
    REQUIRE(m);
    REQUIRE(run(m, &good, 0.01, 3) == 0);
    double s0[KNEE_STATE_DOUBLES], s1[KNEE_STATE_DOUBLES];
    knee_model_get_state(m, s0);
    KneeOutputs o0 = *knee_model_outputs(m);

    /* non-finite, and the next double beyond each end of the ranges */
    const struct {
        const char *name;
        double value;
    } cases[] = {
        {"flexion", NAN},
        {"flexion", nextafter(KNEE_FLEXION_MAX, INFINITY)},
        {"flexion", nextafter(KNEE_FLEXION_MIN, -INFINITY)},
        {"load.F[2]", NAN},
        {"load.M[3]", INFINITY},
        {"acl.F[1]", NAN},
        {"acl.M[2]", -INFINITY},
        {"acl.K[2,2]", NAN},
        {"acl.K[6,5]", INFINITY},
        {"load.F[1]", -1e12},
        {"load.F[3]", nextafter(KNEE_LOAD_F_MAX, INFINITY)},
        {"load.M[1]", -nextafter(KNEE_LOAD_M_MAX, INFINITY)},
        {"acl.F[2]", nextafter(KNEE_ACL_F_MAX, INFINITY)},
        {"acl.M[3]", -nextafter(KNEE_ACL_M_MAX, INFINITY)},
        {"acl.K[1,6]", nextafter(KNEE_ACL_K_MAX, INFINITY)},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        KneeInputs in = good;
        double *f[] = {&in.flexion,  &in.flexion,  &in.flexion, &in.loadF[1], &in.loadM[2],
                       &in.aclF[0],  &in.aclM[1],  &in.aclK[7], &in.aclK[34], &in.loadF[0],
                       &in.loadF[2], &in.loadM[0], &in.aclF[1], &in.aclM[2],  &in.aclK[5]};
        *f[c] = cases[c].value;
        snprintf(g_ctx, sizeof g_ctx, "bad input %s = %g", cases[c].name, cases[c].value);
        err[0] = 0;
        int rc = knee_model_step(m, &in, 0.01, err, sizeof err);
        CHECK(rc == KNEE_EINVAL && strstr(err, cases[c].name), "step: rc %d, '%s'", rc, err);
        KneeModel *m2 = knee_model_create(&p, &in, err, sizeof err);
        CHECK(m2 == NULL && strstr(err, cases[c].name), "create: '%s'", err);
        knee_model_free(m2);
        knee_model_get_state(m, s1);
        CHECK(!memcmp(s0, s1, sizeof s0) && outputs_equal(&o0, knee_model_outputs(m)), "model changed");
    }
    /* each end of each range is accepted (the step may fail to solve, not on the range) */
    for (int c = 0; c < 12; c++) {
        KneeInputs in = good;
        double *f[] = {&in.flexion, &in.loadF[1], &in.loadM[2], &in.aclF[0], &in.aclM[1], &in.aclK[35]};
        const double lo[] = {KNEE_FLEXION_MIN, -KNEE_LOAD_F_MAX, -KNEE_LOAD_M_MAX,
                             -KNEE_ACL_F_MAX,  -KNEE_ACL_M_MAX,  -KNEE_ACL_K_MAX};
        const double hi[] = {KNEE_FLEXION_MAX, KNEE_LOAD_F_MAX, KNEE_LOAD_M_MAX,
                             KNEE_ACL_F_MAX,   KNEE_ACL_M_MAX,  KNEE_ACL_K_MAX};
        *f[c / 2] = c % 2 ? hi[c / 2] : lo[c / 2];
        snprintf(g_ctx, sizeof g_ctx, "input %d at %.17g", c / 2, *f[c / 2]);
        KneeModel *m2 = knee_model_create(&p, &in, err, sizeof err);
        CHECK(m2 != NULL, "create: '%s'", err);
        if (m2) {
            err[0] = 0;
            int rc = knee_model_step(m2, &in, 0.001, err, sizeof err);
            CHECK(rc != KNEE_EINVAL, "step: '%s'", err);
        }
        knee_model_free(m2);
    }
    static const struct {
        double h;
        const char *what;
    } hs[] = {{0.0, "step size"}, {-0.01, "step size"}, {NAN, "step size"}, {INFINITY, "step size"}, {1e4, "maxStep"}};
    for (size_t c = 0; c < sizeof hs / sizeof hs[0]; c++) {
        snprintf(g_ctx, sizeof g_ctx, "bad h = %g", hs[c].h);
        err[0] = 0;
        int rc = knee_model_step(m, &good, hs[c].h, err, sizeof err);
        CHECK(rc == KNEE_EINVAL && strstr(err, hs[c].what), "step: rc %d, '%s'", rc, err);
        knee_model_get_state(m, s1);
        CHECK(!memcmp(s0, s1, sizeof s0) && outputs_equal(&o0, knee_model_outputs(m)), "model changed");
    }
    /* bad states */
    for (int i = 0; i < KNEE_STATE_DOUBLES; i++) {
        snprintf(g_ctx, sizeof g_ctx, "bad state[%d]", i + 1);
        double bad[KNEE_STATE_DOUBLES];
        memcpy(bad, s0, sizeof bad);
        bad[i] = NAN;
        CHECK(knee_model_set_state(m, bad, err, sizeof err) == KNEE_EINVAL, "NaN state accepted");
        knee_model_get_state(m, s1);
        CHECK(!memcmp(s0, s1, sizeof s0) && outputs_equal(&o0, knee_model_outputs(m)), "model changed");
    }
    {
        double bad[KNEE_STATE_DOUBLES];
        memcpy(bad, s0, sizeof bad);
        bad[10] = 3.0;
        g_ctx[0] = 0;
        CHECK(knee_model_set_state(m, bad, err, sizeof err) == KNEE_EINVAL && strstr(err, "flexion"),
              "out-of-range flexion state: '%s'", err);
    }
    for (int k = 0; k < 2; k++) {
        double bad[KNEE_STATE_DOUBLES];
        memcpy(bad, s0, sizeof bad);
        bad[11] = k ? -1.0 : 2.5;
        CHECK(knee_model_set_state(m, bad, err, sizeof err) == KNEE_EINVAL && strstr(err, "iterations"),
              "iterations %g accepted: '%s'", bad[11], err);
    }
    /* a NULL error buffer is allowed */
    KneeInputs in = good;
    in.flexion = NAN;
    CHECK(knee_model_step(m, &in, 0.01, NULL, 0) == KNEE_EINVAL, "NaN flexion accepted");
    knee_model_free(m);
    return 0;
}

/* Newton failing part-way through a step leaves the model as it was. */
static int test_failed_step(void)
{
    snprintf(g_ctx, sizeof g_ctx, "failed step");
    KneeParams p;
    knee_params_default(&p);
    p.maxIterations = 1;
    KneeInputs in;
    zero_inputs(&in, 0.3);
    char err[512];
    KneeModel *m = knee_model_create(&p, &in, err, sizeof err);
    REQUIRE(m);
    REQUIRE(run(m, &in, 0.01, 2) == 0); /* at rest: converged in 0 iterations */
    double s0[KNEE_STATE_DOUBLES], s1[KNEE_STATE_DOUBLES];
    knee_model_get_state(m, s0);
    KneeOutputs o0 = *knee_model_outputs(m);
    /* a drawer load: the first substeps are free (linear, 1 iteration), the
     * toe region of anteriorSecondary needs more */
    double r[3], RF[9], zero[5] = {0};
    knee_pose(&p, 0.3, zero, r, RF);
    for (int k = 0; k < 3; k++) in.loadF[k] = 300.0 * RF[3 * k];
    in.flexion = 0.35;
    int rc = 0;
    for (int i = 0; i < 20 && rc == 0; i++) {
        knee_model_get_state(m, s0);
        o0 = *knee_model_outputs(m);
        rc = knee_model_step(m, &in, 0.01, err, sizeof err);
    }
    CHECK(rc == KNEE_ESOLVER, "no solver failure (rc %d)", rc);
    CHECK(strstr(err, "Newton") != NULL && strstr(err, "substep") != NULL, "message '%s'", err);
    const char *at = strstr(err, "substep ");
    int k = 0;
    CHECK(at && sscanf(at, "substep %d", &k) == 1 && k > 1, "failed in substep %d, not part-way: '%s'", k, err);
    knee_model_get_state(m, s1);
    CHECK(!memcmp(s0, s1, sizeof s0), "state changed by a failed step");
    CHECK(outputs_equal(&o0, knee_model_outputs(m)), "outputs changed by a failed step");
    knee_model_free(m);
    return 0;
}

/* ------------------------------------------------------------------ */
/* State round trip */

static void varying_inputs(KneeInputs *in, int i, const double n[3])
{
    zero_inputs(in, 0.2 + 0.02 * i);
    for (int k = 0; k < 3; k++) {
        in->loadF[k] = 60.0 * sin(0.3 * i) * n[k] + 5.0 * k;
        in->loadM[k] = 0.5 * cos(0.2 * i) * (k == 1);
        in->aclF[k] = -20.0 * n[k];
    }
    for (int j = 0; j < 6; j++) in->aclK[7 * j] = j < 3 ? 2e4 : 5.0;
    in->aclK[1] = 3e3;
}

static int test_state_round_trip(void)
{
    snprintf(g_ctx, sizeof g_ctx, "state round trip");
    KneeParams p;
    knee_params_default(&p);
    double r[3], RF[9], zero[5] = {0}, n[3];
    knee_pose(&p, 0.2, zero, r, RF);
    mv3(RF, (double[3]){1, 0, 0}, n);
    KneeInputs in;
    varying_inputs(&in, 0, n);
    char err[256];
    KneeModel *a = knee_model_create(&p, &in, err, sizeof err);
    REQUIRE(a);
    for (int i = 1; i <= 5; i++) {
        varying_inputs(&in, i, n);
        REQUIRE(knee_model_step(a, &in, 0.01, err, sizeof err) == 0);
    }
    double s[KNEE_STATE_DOUBLES];
    knee_model_get_state(a, s);
    const KneeOutputs saved = *knee_model_outputs(a);
    KneeOutputs ref[10];
    for (int i = 0; i < 10; i++) {
        varying_inputs(&in, 6 + i, n);
        REQUIRE(knee_model_step(a, &in, 0.01, err, sizeof err) == 0);
        ref[i] = *knee_model_outputs(a);
    }
    CHECK(ref[9].iterations > 0, "no Newton iterations");
    KneeInputs other;
    zero_inputs(&other, 1.5);
    KneeModel *b = knee_model_create(&p, &other, err, sizeof err);
    REQUIRE(b);
    REQUIRE(knee_model_set_state(b, s, err, sizeof err) == 0);
    CHECK(saved.iterations > 0 && outputs_equal(&saved, knee_model_outputs(b)),
          "a fresh model set to the state reads as the saved one");
    /* and the original restored to the same point */
    REQUIRE(knee_model_set_state(a, s, err, sizeof err) == 0);
    for (int i = 0; i < 10; i++) {
        varying_inputs(&in, 6 + i, n);
        REQUIRE(knee_model_step(b, &in, 0.01, err, sizeof err) == 0);
        REQUIRE(knee_model_step(a, &in, 0.01, err, sizeof err) == 0);
        CHECK(outputs_equal(&ref[i], knee_model_outputs(b)), "fresh model differs at step %d", i);
        CHECK(outputs_equal(&ref[i], knee_model_outputs(a)), "restored model differs at step %d", i);
    }
    double sa[KNEE_STATE_DOUBLES], sb[KNEE_STATE_DOUBLES];
    knee_model_get_state(a, sa);
    knee_model_get_state(b, sb);
    CHECK(!memcmp(sa, sb, sizeof sa), "states differ");
    knee_model_free(a);
    knee_model_free(b);
    return 0;
}

int main(void)
{
    test_restraint_law();
    test_kinematics();
    test_generalized_forces();
    test_mass_matrix();
    test_jacobian();
    test_strand_law();
    test_strands();
    test_free_oscillation();
    test_energy_decay();
    test_static();
    test_stiffness_correction();
    test_bad_params();
    test_bad_inputs();
    test_failed_step();
    test_state_round_trip();
    return check_finish();
}
