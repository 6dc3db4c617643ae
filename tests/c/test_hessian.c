/* The assembled fiber energy, gradient and Newton matrix of the model (what
 * the quasistatic solver minimizes and factorizes) against finite
 * differences: the gradient against central differences of the energy, the
 * matrix against central differences of the gradient, for curved and
 * straight fibers, stretched, compressed and bent, with both axial laws.
 * test_connectors.c checks each connector; this checks their assembly into
 * the banded matrix (block placement, transposes, the fixed insertions). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "acl_model.h"
#include "check.h"

#define M 9
#define NFREE (3 * (M - 2))

static double urand(unsigned *s)
{
    *s = *s * 1103515245u + 12345u;
    return ((*s >> 8) & 0xffffff) / (double)0x1000000 - 0.5;
}

/* 5-point central difference of the energy and of the gradient along free
 * coordinate k: truncation O(h^4), with h = 1e-5 of a segment, far below the
 * 1e-7 relative tolerance; rounding ~ eps |E| / h for the energy, ~ eps
 * (connector force) / h ~ 1e-12 of the matrix entries for the gradient. */
static void fd(AclModel *m, int f, const double *x, int k, double h, double *dE, double *dg)
{
    static const double c[4] = {1.0 / 12, -8.0 / 12, 8.0 / 12, -1.0 / 12}, off[4] = {-2, -1, 1, 2};
    double xp[3 * M], g[NFREE];
    *dE = 0.0;
    memset(dg, 0, sizeof(double) * NFREE);
    for (int s = 0; s < 4; s++) {
        memcpy(xp, x, sizeof xp);
        xp[3 + k] += off[s] * h;
        *dE += c[s] * acl_model_fiber_energy(m, f, xp, g, NULL) / h;
        for (int i = 0; i < NFREE; i++) dg[i] += c[s] * g[i] / h;
    }
}

static void check_state(AclModel *m, int f, const double *x, double seg)
{
    double g[NFREE], H[NFREE * NFREE], dE, dg[NFREE];
    double E = acl_model_fiber_energy(m, f, x, g, H), h = 1e-5 * seg;
    double gmax = 0.0, hmax = 0.0;
    for (int i = 0; i < NFREE; i++) gmax = fmax(gmax, fabs(g[i]));
    for (int i = 0; i < NFREE * NFREE; i++) hmax = fmax(hmax, fabs(H[i]));
    for (int k = 0; k < NFREE; k++) {
        fd(m, f, x, k, h, &dE, dg);
        /* the energy difference cannot resolve forces below eps |E| / h (a
         * straight fiber's net knot forces are ~0 on top of large tensions) */
        CHECK_CLOSE(g[k], dE, 1e-7, 1e-7 * gmax + 1e3 * 2.2e-16 * fabs(E) / h);
        for (int i = 0; i < NFREE; i++) CHECK_CLOSE(H[i * NFREE + k], dg[i], 1e-7, 1e-7 * hmax);
    }
    for (int i = 0; i < NFREE; i++)
        for (int j = 0; j < i; j++) CHECK(H[i * NFREE + j] == H[j * NFREE + i], "matrix not symmetric at (%d, %d)", i, j);
}

int main(void)
{
    /* Two fibers of 30 mm: one bowed (curved rest shape), one straight. */
    double bowed[3 * 7], straight[3 * 2] = {0, 0, 0, 0.002, -0.03, 0.001};
    for (int i = 0; i < 7; i++) {
        double t = i / 6.0;
        bowed[3 * i] = 0.004 + 0.003 * sin(3.14159265358979 * t);
        bowed[3 * i + 1] = -0.03 * t;
        bowed[3 * i + 2] = 0.001 * t * t;
    }
    AclFiberData fibers[2] = {{.name = "bowed", .nPoints = 7, .points = bowed}, {.name = "straight", .nPoints = 2, .points = straight}};
    AclSpecimen s = {.name = "hessian", .nFibers = 2, .fibers = fibers, .acquisitionPose = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1}};
    const int laws[2] = {ACL_AXIAL_LINEAR, ACL_AXIAL_BLANKEVOORT};
    unsigned seed = 7;
    for (int li = 0; li < 2; li++) {
        AclParams p;
        acl_params_default(&p);
        p.particlesPerFiber = M;
        p.axialLaw = laws[li];
        p.bendingStiffness = 1e-4; /* large enough that bending terms are not lost in the axial ones */
        char err[256];
        AclModel *m = acl_model_create(&s, &p, s.acquisitionPose, NULL, err, sizeof err);
        REQUIRE(m != NULL);
        for (int f = 0; f < 2; f++) {
            const double *x0 = acl_model_knots(m, f);
            double seg = sqrt(pow(x0[3] - x0[0], 2) + pow(x0[4] - x0[1], 2) + pow(x0[5] - x0[2], 2));
            /* stretched 4%, compressed 4% (linear law only: the Blankevoort law
             * is flat there), and randomly bent; random parts of 0.2 segment
             * keep the Blankevoort strains away from its kinks at 0 and et. */
            for (int c = 0; c < 3; c++) {
                if (c == 1 && laws[li] == ACL_AXIAL_BLANKEVOORT) continue;
                double x[3 * M], scale = c == 0 ? 1.04 : (c == 1 ? 0.96 : 1.08);
                for (int j = 0; j < M; j++)
                    for (int q = 0; q < 3; q++) {
                        x[3 * j + q] = x0[q] + scale * (x0[3 * j + q] - x0[q]);
                        if (j > 0 && j < M - 1 && c == 2) x[3 * j + q] += 0.2 * seg * urand(&seed);
                    }
                snprintf(g_ctx, sizeof g_ctx, "law %d, fiber %d, case %d", laws[li], f, c);
                check_state(m, f, x, seg);
            }
        }
        acl_model_free(m);
    }
    return check_finish();
}
