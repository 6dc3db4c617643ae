/* The outputs of a state (AclOutputs): fiber tensions, lengths and strains,
 * the load on the tibia and the femur, energies, geometry, statistics. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "geometry.h"
#include "model_internal.h"
#include "pose.h"
#include "vec3.h"

void acl_particle_force(const AclModel *m, int f, int j, const double *x, const double *v, double F[3])
{
    const int M = m->lig.M;
    x += 3 * (size_t)f * (size_t)M;
    if (v) v += 3 * (size_t)f * (size_t)M;
    const double mu = m->lig.axialDamping[f];
    F[0] = F[1] = F[2] = 0.0;
    for (int s = j - 1; s <= j; s++) {
        if (s < 0 || s >= M - 1) continue;
        double fb[3], dv[3], gb[3];
        acl_axial_connector(&m->lig.axial[f * (M - 1) + s], x + 3 * s, x + 3 * (s + 1), fb, NULL);
        if (v && mu > 0.0) {
            v3_sub(v + 3 * (s + 1), v + 3 * s, dv);
            acl_axial_damper(mu, x + 3 * s, x + 3 * (s + 1), dv, gb, NULL);
            for (int k = 0; k < 3; k++) fb[k] -= gb[k];
        }
        double sign = s + 1 == j ? 1.0 : -1.0;
        for (int k = 0; k < 3; k++) F[k] += sign * fb[k];
    }
    for (int c = j - 1; c <= j + 1; c++) {
        if (c < 1 || c > M - 2) continue;
        int local = 3 * (j - (c - 1));
        double g[9];
        if (m->lig.bendStiffness[f * M + c] > 0.0) {
            acl_bending_term(m, f, c, x, g, NULL);
            for (int k = 0; k < 3; k++) F[k] -= g[local + k];
        }
        double mub = m->lig.bendDamping[f * M + c];
        if (v && mub > 0.0) {
            acl_bending_damper(mub, x + 3 * (c - 1), x + 3 * c, x + 3 * (c + 1), v + 3 * (c - 1), g, NULL);
            for (int k = 0; k < 3; k++) F[k] -= g[local + k];
        }
    }
}

void acl_fiber_loads(const AclModel *m, int f, const double *x, const double *v, const double pose[12],
                     double tibiaF[3], double tibiaM[3], double femurF[3])
{
    const int M = m->lig.M;
    const double *xf = acl_particle(m, (double *)x, f, 0);
    double arm[3];
    acl_particle_force(m, f, M - 1, x, v, tibiaF);
    acl_particle_force(m, f, 0, x, v, femurF);
    v3_sub(xf + 3 * (M - 1), pose, arm);
    v3_cross(arm, tibiaF, tibiaM);
    if (!acl_has_matrix(m)) return;
    /* The ground substance's share: anchor j moves with the tibia by s_j,
     * at the arm R w_j from the tibia's origin, and with the femur by 1 - s_j. */
    double *G = m->work.matrixGradient;
    acl_matrix_gradient(m, f, xf, G);
    for (int j = 0; j < M; j++) {
        double s = (double)j / (M - 1), Fj[3], mom[3];
        acl_pose_apply(pose, acl_particle(m, m->lig.matrixTibia, f, j), arm);
        v3_sub(arm, pose, arm);
        v3_scale(G + 3 * j, -s, Fj);
        v3_cross(arm, Fj, mom);
        for (int k = 0; k < 3; k++) {
            tibiaF[k] += Fj[k];
            tibiaM[k] += mom[k];
            femurF[k] -= (1.0 - s) * G[3 * j + k];
        }
    }
}

double acl_kinetic_energy(const AclModel *m, const double *v)
{
    double K = 0.0;
    for (int f = 0; f < m->lig.N; f++)
        for (int j = 1; j < m->lig.M - 1; j++)
            K += acl_inertia(m->lig.particleMass, v + 3 * ((size_t)f * (size_t)m->lig.M + (size_t)j), NULL);
    return K;
}

/* Tension of the last axial connector of fiber f (N), its viscous part too
 * in dynamics. */
static double fiber_tension(const AclModel *m, int f, int dynamic)
{
    const int M = m->lig.M;
    const double *x = acl_particle(m, m->state.x, f, M - 2), *v = acl_particle(m, m->state.v, f, M - 2);
    double e, t, dfdd;
    acl_axial_eval(&m->lig.axial[f * (M - 1) + M - 2], v3_dist(x + 3, x), &e, &t, &dfdd);
    if (dynamic) {
        double dv[3];
        v3_sub(v + 3, v, dv);
        t += acl_axial_damper_tension(m->lig.axialDamping[f], x, x + 3, dv);
    }
    return t;
}

static void geometry_outputs(AclModel *m)
{
    const int N = m->lig.N, M = m->lig.M;
    AclOutputs *o = &m->out;
    if (!m->lig.p.geometryOutputs) {
        o->area[0] = o->area[1] = o->area[2] = o->volume = 0.0;
        memset(o->fiberShape, 0, 3 * (size_t)N * ACL_SHAPE_POINTS * sizeof(double));
        return;
    }
    for (int i = 0; i < 3; i++) o->area[i] = acl_cross_section_area(m->state.x, N, M, 0.25 * (i + 1));
    o->volume = acl_enclosed_volume(m->state.x, N, M);
    for (int f = 0; f < N; f++)
        for (int k = 0; k < ACL_SHAPE_POINTS; k++)
            acl_point_at_fraction(acl_particle(m, m->state.x, f, 0), M, (double)k / (ACL_SHAPE_POINTS - 1),
                                  o->fiberShape + 3 * ((size_t)f * ACL_SHAPE_POINTS + (size_t)k));
}

void acl_compute_outputs(AclModel *m)
{
    const int N = m->lig.N, M = m->lig.M;
    const int dynamic = m->lig.p.solver != ACL_SOLVER_QUASISTATIC;
    AclOutputs *o = &m->out;
    memset(o->tibiaF, 0, sizeof o->tibiaF);
    memset(o->tibiaM, 0, sizeof o->tibiaM);
    memset(o->femurF, 0, sizeof o->femurF);
    acl_place_matrix(m, m->state.pose); /* the anchors of this state (a restored state's, say) */
    o->energy = acl_objective(m, NULL, m->state.x, 0, N, NULL, 0, NULL);
    for (int f = 0; f < N; f++) {
        const double *x = acl_particle(m, m->state.x, f, 0);
        double len = 0.0, rest = acl_rest_length(m, f);
        for (int s = 0; s < M - 1; s++) len += v3_dist(x + 3 * (s + 1), x + 3 * s);
        o->fiberForce[f] = fiber_tension(m, f, dynamic);
        o->fiberLength[f] = len;
        o->fiberChord[f] = v3_dist(x + 3 * (M - 1), x);
        o->fiberStrain[f] = (len - rest) / rest;

        double Ft[3], Ff[3], Mt[3];
        acl_fiber_loads(m, f, m->state.x, dynamic ? m->state.v : NULL, m->state.pose, Ft, Mt, Ff);
        for (int k = 0; k < 3; k++) {
            o->tibiaF[k] += Ft[k];
            o->femurF[k] += Ff[k];
            o->tibiaM[k] += Mt[k];
        }
    }
    o->ligamentForce = v3_norm(o->tibiaF);
    o->kineticEnergy = dynamic ? acl_kinetic_energy(m, m->state.v) : 0.0;
    geometry_outputs(m);
    o->iterations = m->state.st.iterations;
    o->residual = m->state.st.residual;
    o->steps = m->state.st.steps;
    o->rejectedSteps = m->state.st.rejected;
    o->errorEstimate = m->state.st.error;
}

/* The first output of m->out that is not finite or whose force exceeds
 * ACL_MAX_FORCE: nonzero, naming it in err.  No state of a human ligament
 * comes near (the ACL fails at ~2.2 kN), so such a state is a failed solve
 * (a step far too long for its pose change, or parameters far outside a
 * ligament's) that no step may report as OK. */
int acl_outputs_implausible(const AclModel *m, char *err, size_t errLen)
{
    const AclOutputs *o = &m->out;
    const int N = m->lig.N;
    const struct {
        const char *name;
        const double *v;
        size_t n;
        double bound; /* of |v| */
        const char *beyond;
    } outs[] = {
        {"fiber.force", o->fiberForce, (size_t)N, ACL_MAX_FORCE, ACL_MAX_FORCE_TEXT " N"},
        {"tibia.F", o->tibiaF, 3, ACL_MAX_FORCE, ACL_MAX_FORCE_TEXT " N"},
        {"femur.F", o->femurF, 3, ACL_MAX_FORCE, ACL_MAX_FORCE_TEXT " N"},
        {"tibia.M", o->tibiaM, 3, ACL_MAX_MOMENT, ACL_MAX_MOMENT_TEXT " N m"},
        {"fiber.length", o->fiberLength, (size_t)N, INFINITY, ""},
        {"fiber.chord", o->fiberChord, (size_t)N, INFINITY, ""},
        {"fiber.strain", o->fiberStrain, (size_t)N, INFINITY, ""},
        {"fiber.shape", o->fiberShape, 3 * (size_t)N * ACL_SHAPE_POINTS, INFINITY, ""},
        {"ligament.area", o->area, 3, INFINITY, ""},
        {"ligament.volume", &o->volume, 1, INFINITY, ""},
        {"ligament.energy", &o->energy, 1, INFINITY, ""},
        {"ligament.kineticEnergy", &o->kineticEnergy, 1, INFINITY, ""},
        {"solver.residual", &o->residual, 1, INFINITY, ""},
        {"solver.errorEstimate", &o->errorEstimate, 1, INFINITY, ""},
    };
    for (size_t i = 0; i < sizeof outs / sizeof outs[0]; i++)
        for (size_t k = 0; k < outs[i].n; k++) {
            double v = outs[i].v[k];
            if (isfinite(v) && fabs(v) <= outs[i].bound) continue;
            if (isfinite(v))
                snprintf(err, errLen, "%s[%zu] would be %.17g, beyond its plausibility bound of %s", outs[i].name,
                         k + 1, v, outs[i].beyond);
            else
                snprintf(err, errLen, "%s[%zu] would be %g", outs[i].name, k + 1, v);
            return 1;
        }
    return 0;
}
