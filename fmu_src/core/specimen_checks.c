/* The specimen format's rules on the values read: rotations, the points and
 * lengths of fibers, the end of the file (specimen_parser.h). */
#include <math.h>

#include "number_text.h"
#include "pose.h"
#include "specimen_parser.h"

#define ROTATION_TOL       1e-6
#define MIN_POINT_DISTANCE 1e-9 /* m */
/* A ligament fiber runs from one insertion to the other: its digitized
 * polyline turns by at most 34 deg at a point and is at most 1.24 times its
 * chord in the specimens here (bowed slack fibers).  A turn beyond 90 deg
 * (folding back) or a polyline over twice its chord (a zig-zag, a loop) is
 * a digitizing error, on which the solver would fail far from the file. */
#define MAX_TURN_COS       0.0 /* cos 90 deg */
#define MAX_LENGTH_CHORD   2.0

int specimen_check_rotation(Parser *P, const double R[9])
{
    double RRt[9], det;
    int i, j;
    acl_mat3_mul_bt(R, R, RRt);
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++)
            if (!(fabs(RRt[3 * i + j] - (i == j ? 1.0 : 0.0)) <= ROTATION_TOL))
                return specimen_fail(P, P->line,
                                     "%s: the rotation is not orthonormal (R R^T differs from I by more than 1e-6)",
                                     specimen_shown(P, 0));
    det = acl_mat3_det(R);
    if (!(fabs(det - 1.0) <= ROTATION_TOL))
        return specimen_fail(P, P->line, "%s: the rotation has determinant %.9g, not +1", specimen_shown(P, 0), det);
    return 0;
}

int specimen_check_point(Parser *P, const AclFiberData *f, int k)
{
    const double *p = f->points + 3 * (size_t)k;
    double dx = p[0] - p[-3], dy = p[1] - p[-2], dz = p[2] - p[-1];
    double d2 = dx * dx, d;
    d2 += dy * dy;
    d2 += dz * dz;
    d = sqrt(d2);
    if (d < MIN_POINT_DISTANCE)
        return specimen_fail(P, P->line, "fiber %s: point %d coincides with the previous one (closer than 1e-9 m)",
                             f->name, k + 1);
    P->length += d;
    return 0;
}

/* The unit vector from point k to point k + 1 of f into u. */
static void segment_direction(const AclFiberData *f, int k, double u[3])
{
    const double *a = f->points + 3 * (size_t)k, *b = a + 3;
    double d = sqrt((b[0] - a[0]) * (b[0] - a[0]) + (b[1] - a[1]) * (b[1] - a[1]) + (b[2] - a[2]) * (b[2] - a[2]));
    for (int q = 0; q < 3; q++) u[q] = (b[q] - a[q]) / d;
}

static int check_fiber_shape(Parser *P, const AclFiberData *f)
{
    const double *first = f->points, *last = f->points + 3 * (size_t)(f->nPoints - 1);
    double chord = sqrt((last[0] - first[0]) * (last[0] - first[0]) + (last[1] - first[1]) * (last[1] - first[1]) +
                        (last[2] - first[2]) * (last[2] - first[2]));
    AclNumberText a;
    if (!(chord >= MIN_POINT_DISTANCE))
        return specimen_fail(P, P->fiberLine,
                             "fiber %s: its last point coincides with its first (a closed loop); a fiber runs from "
                             "its femoral insertion to its tibial one",
                             f->name);
    for (int k = 1; k + 1 < f->nPoints; k++) {
        double u[3], w[3];
        segment_direction(f, k - 1, u);
        segment_direction(f, k, w);
        double c = u[0] * w[0] + u[1] * w[1] + u[2] * w[2];
        if (c < MAX_TURN_COS)
            return specimen_fail(P, P->fiberLine, "fiber %s: it folds back at point %d (turns by %s deg, at most 90)",
                                 f->name, k + 1,
                                 acl_number_text(acos(fmax(-1.0, c)) * 180.0 / 3.14159265358979323846, 90.0, &a));
    }
    if (P->length > MAX_LENGTH_CHORD * chord)
        return specimen_fail(P, P->fiberLine,
                             "fiber %s: its points span %.6g m, %s times the %.6g m between its first and last "
                             "(at most 2: a zig-zag or a loop?)",
                             f->name, P->length, acl_number_text(P->length / chord, MAX_LENGTH_CHORD, &a), chord);
    return 0;
}

int specimen_check_pose_offset(Parser *P, const double pose[12], unsigned long line, const char *keyword)
{
    static const char *const what[3] = {"x", "y", "z"};
    AclNumberText t;
    for (int k = 0; k < 3; k++)
        if (!(fabs(pose[k] * P->scale) <= ACL_MAX_POSE_OFFSET))
            return specimen_fail(P, line,
                                 "%s: its %s = %s m is more than %g m from the femur frame's origin: are the values "
                                 "in the units of line %lu ('units %s')?",
                                 keyword, what[k],
                                 acl_number_text(pose[k] * P->scale, copysign(ACL_MAX_POSE_OFFSET, pose[k]), &t),
                                 ACL_MAX_POSE_OFFSET, P->unitsLine, P->scale == 1.0 ? "m" : "mm");
    return 0;
}

int specimen_check_fiber_length(Parser *P, const AclFiberData *f)
{
    /* A length a thousand times off is a file in the wrong unit; the bound
     * also keeps coordinates whose differences overflow (1e308) away from
     * the model.  Reported on the 'fiber' line. */
    if (!(P->length >= ACL_MIN_FIBER_LENGTH && P->length <= ACL_MAX_FIBER_LENGTH))
        return specimen_fail(P, P->fiberLine,
                             "fiber %s: its points span %.6g m (polyline), outside %g..%g m: "
                             "are they in the units of line %lu ('units %s')?",
                             f->name, P->length, ACL_MIN_FIBER_LENGTH, ACL_MAX_FIBER_LENGTH, P->unitsLine,
                             P->scale == 1.0 ? "m" : "mm");
    return check_fiber_shape(P, f);
}

int specimen_check_end(Parser *P)
{
    unsigned long last = P->line > 0 ? P->line : 1;
    const AclFiberData *f = P->spec.nFibers > 0 ? &P->spec.fibers[P->spec.nFibers - 1] : NULL;
    if (P->state == ST_END) return 0;
    if (P->state == ST_MAGIC) return specimen_fail(P, last, "empty file: no 'aclfiber-specimen 1' header");
    if (P->state == ST_POINTS)
        return specimen_fail(P, last, "missing 'end' (file truncated in fiber %s, %d of %d points)", f->name,
                             P->nPointsRead, f->nPoints);
    return specimen_fail(P, last, "missing 'end' (file truncated?)");
}
