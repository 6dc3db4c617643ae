/* The specimen parser's records: each line, by the parser's place in the
 * file, into the specimen being built (specimen_parser.h). */
#include <stdlib.h>
#include <string.h>

#include "specimen_parser.h"

/* ------------------------------------------------------------------ */
/* Header */

static int is_header_keyword(const Parser *P)
{
    return specimen_token_is(P, 0, "name") || specimen_token_is(P, 0, "units") ||
           specimen_token_is(P, 0, "acquisition_pose") || specimen_token_is(P, 0, "sensor_reference") ||
           specimen_token_is(P, 0, "parameter") || specimen_token_is(P, 0, "trajectory");
}

static int is_keyword(const Parser *P)
{
    return is_header_keyword(P) || specimen_token_is(P, 0, "aclfiber-specimen") || specimen_token_is(P, 0, "fibers") ||
           specimen_token_is(P, 0, "fiber") || specimen_token_is(P, 0, "end");
}

static int magic_line(Parser *P)
{
    if (!specimen_token_is(P, 0, "aclfiber-specimen"))
        return specimen_fail(P, P->line, "expected 'aclfiber-specimen 1' as the first line");
    if (P->ntok != 2) return specimen_fail(P, P->line, "expected 'aclfiber-specimen 1'");
    if (!specimen_token_is(P, 1, "1"))
        return specimen_fail(P, P->line, "unsupported format version '%s' (expected 1)", specimen_shown(P, 1));
    P->state = ST_HEADER;
    return 0;
}

static int name_line(Parser *P)
{
    if (P->seenName) return specimen_fail(P, P->line, "duplicated keyword 'name'");
    if (specimen_expect_tokens(P, 2, "the specimen name")) return 1;
    if (!specimen_is_name(P->tok[1], P->tlen[1]))
        return specimen_fail(P, P->line, "name '%s': 1 to 63 characters from A-Z a-z 0-9 _ . - expected",
                             specimen_shown(P, 1));
    memcpy(P->spec.name, P->tok[1], P->tlen[1]);
    P->spec.name[P->tlen[1]] = '\0';
    P->seenName = 1;
    return 0;
}

static int units_line(Parser *P)
{
    if (P->seenUnits) return specimen_fail(P, P->line, "duplicated keyword 'units'");
    if (specimen_expect_tokens(P, 2, "mm or m")) return 1;
    if (specimen_token_is(P, 1, "mm"))
        P->scale = 0.001;
    else if (specimen_token_is(P, 1, "m"))
        P->scale = 1.0;
    else
        return specimen_fail(P, P->line, "units '%s': expected mm or m", specimen_shown(P, 1));
    P->seenUnits = 1;
    P->unitsLine = P->line;
    return 0;
}

/* 'KEYWORD x y z R11 ... R33' into pose[12], once (*seen), on *line. */
static int pose_line(Parser *P, int *seen, unsigned long *line, double pose[12])
{
    static const char *const what[12] = {"x", "y", "z", "R11", "R12", "R13", "R21", "R22", "R23", "R31", "R32", "R33"};
    int i;
    if (*seen) return specimen_fail(P, P->line, "duplicated keyword '%s'", specimen_shown(P, 0));
    *seen = 1;
    *line = P->line;
    if (specimen_expect_tokens(P, 13, "x y z R11 R12 R13 R21 R22 R23 R31 R32 R33")) return 1;
    for (i = 0; i < 12; i++)
        if (specimen_number(P, i + 1, what[i], &pose[i])) return 1;
    return specimen_check_rotation(P, pose + 3);
}

/* 'parameter NAME VALUE', kept in file order. */
static int parameter_line(Parser *P)
{
    AclSpecimenParameter *grown;
    double v;
    int i, n = P->spec.nParameters;
    if (specimen_expect_tokens(P, 3, "NAME VALUE")) return 1;
    if (!specimen_is_identifier(P->tok[1], P->tlen[1]))
        return specimen_fail(P, P->line, "parameter name '%s': an identifier of at most 63 characters expected",
                             specimen_shown(P, 1));
    for (i = 0; i < n; i++)
        if (specimen_token_is(P, 1, P->spec.parameters[i].name))
            return specimen_fail(P, P->line, "duplicated parameter '%s'", specimen_shown(P, 1));
    if (n >= ACL_MAX_PARAMETERS) return specimen_fail(P, P->line, "more than %d parameters", ACL_MAX_PARAMETERS);
    if (specimen_number(P, 2, "parameter value", &v)) return 1;
    grown = (AclSpecimenParameter *)realloc(P->spec.parameters, (size_t)(n + 1) * sizeof *grown);
    if (grown == NULL) return specimen_fail(P, P->line, "out of memory");
    P->spec.parameters = grown;
    memcpy(grown[n].name, P->tok[1], P->tlen[1]);
    grown[n].name[P->tlen[1]] = '\0';
    grown[n].value = v;
    P->spec.nParameters = n + 1;
    return 0;
}

/* 'trajectory NAME': counted, the names only checked (they are for the
 * Python harness). */
static int trajectory_line(Parser *P)
{
    int i, n = P->spec.nTrajectories;
    if (specimen_expect_tokens(P, 2, "the trajectory name")) return 1;
    if (!specimen_is_name(P->tok[1], P->tlen[1]))
        return specimen_fail(P, P->line, "trajectory name '%s': 1 to 63 characters from A-Z a-z 0-9 _ . - expected",
                             specimen_shown(P, 1));
    for (i = 0; i < n; i++)
        if (P->trajLen[i] == P->tlen[1] && memcmp(P->trajName[i], P->tok[1], P->tlen[1]) == 0)
            return specimen_fail(P, P->line, "duplicated trajectory '%s'", specimen_shown(P, 1));
    if (n >= ACL_MAX_TRAJECTORIES) return specimen_fail(P, P->line, "more than %d trajectories", ACL_MAX_TRAJECTORIES);
    P->trajName[n] = P->tok[1];
    P->trajLen[n] = P->tlen[1];
    P->spec.nTrajectories = n + 1;
    return 0;
}

/* 'fibers N': the end of the header. */
static int fibers_line(Parser *P)
{
    long n;
    int k;
    if (specimen_expect_tokens(P, 2, "the number of fibers")) return 1;
    if (!P->seenName) return specimen_fail(P, P->line, "missing 'name' before 'fibers'");
    if (!P->seenUnits) return specimen_fail(P, P->line, "missing 'units' before 'fibers'");
    if (specimen_count(P, 1, "fibers", 1, ACL_MAX_FIBERS, &n)) return 1;
    /* the units are known now */
    if (P->seenPose && specimen_check_pose_offset(P, P->pose, P->poseLine, "acquisition_pose")) return 1;
    if (P->seenSensor && specimen_check_pose_offset(P, P->sensor, P->sensorLine, "sensor_reference")) return 1;
    P->spec.fibers = (AclFiberData *)calloc((size_t)n, sizeof(AclFiberData));
    if (P->spec.fibers == NULL) return specimen_fail(P, P->line, "out of memory");
    P->nDeclared = (int)n;
    for (k = 0; k < 3; k++) P->spec.acquisitionPose[k] = P->pose[k] * P->scale;
    for (k = 3; k < 12; k++) P->spec.acquisitionPose[k] = P->pose[k];
    P->state = ST_FIBERS;
    return 0;
}

static int header_line(Parser *P)
{
    if (specimen_token_is(P, 0, "name")) return name_line(P);
    if (specimen_token_is(P, 0, "units")) return units_line(P);
    if (specimen_token_is(P, 0, "acquisition_pose")) return pose_line(P, &P->seenPose, &P->poseLine, P->pose);
    if (specimen_token_is(P, 0, "sensor_reference")) return pose_line(P, &P->seenSensor, &P->sensorLine, P->sensor);
    if (specimen_token_is(P, 0, "parameter")) return parameter_line(P);
    if (specimen_token_is(P, 0, "trajectory")) return trajectory_line(P);
    if (specimen_token_is(P, 0, "fibers")) return fibers_line(P);
    if (specimen_token_is(P, 0, "fiber")) return specimen_fail(P, P->line, "'fiber' before 'fibers'");
    if (specimen_token_is(P, 0, "end")) return specimen_fail(P, P->line, "missing 'fibers' before 'end'");
    if (specimen_token_is(P, 0, "aclfiber-specimen"))
        return specimen_fail(P, P->line, "duplicated keyword 'aclfiber-specimen'");
    if (specimen_is_number(P->tok[0], P->tlen[0])) return specimen_fail(P, P->line, "point outside a fiber block");
    return specimen_fail(P, P->line, "unknown keyword '%s'", specimen_shown(P, 0));
}

/* ------------------------------------------------------------------ */
/* Fibers */

/* The optional KEY VALUE pairs after a fiber's REFSTRAIN, in any order, each
 * at most once, into f's properties and its `given` bits. */
#define N_FIBER_PROPERTIES 3
static int fiber_properties(Parser *P, AclFiberData *f)
{
    static const unsigned bit[N_FIBER_PROPERTIES] = {ACL_FIBER_STIFFNESS, ACL_FIBER_TRANSITION_STRAIN,
                                                     ACL_FIBER_DAMPING};
    double *value[N_FIBER_PROPERTIES];
    static const char *const key[N_FIBER_PROPERTIES] = {"stiffness", "transitionStrain", "damping"};
    static const char *const range[N_FIBER_PROPERTIES] = {"(0, 1e9]", "(0, 0.5]", "[0, 1e9]"};
    const double lo[N_FIBER_PROPERTIES] = {0.0, 0.0, 0.0};
    const double hi[N_FIBER_PROPERTIES] = {ACL_MAX_FIBER_STIFFNESS, ACL_MAX_TRANSITION_STRAIN, ACL_MAX_FIBER_DAMPING};
    const int loOpen[N_FIBER_PROPERTIES] = {1, 1, 0};
    int t, k;
    value[0] = &f->stiffness;
    value[1] = &f->transitionStrain;
    value[2] = &f->damping;
    f->given = 0;
    for (t = 4; t < P->ntok; t += 2) {
        double v;
        for (k = 0; k < N_FIBER_PROPERTIES && !specimen_token_is(P, t, key[k]); k++)
            ;
        if (k == N_FIBER_PROPERTIES)
            return specimen_fail(P, P->line,
                                 "fiber %.*s: unknown property '%s' (stiffness, transitionStrain or damping)",
                                 (int)P->tlen[1], P->tok[1], specimen_shown(P, t));
        if (f->given & bit[k])
            return specimen_fail(P, P->line, "fiber %.*s: duplicated property '%s'", (int)P->tlen[1], P->tok[1],
                                 key[k]);
        if (specimen_number(P, t + 1, key[k], &v)) return 1;
        if (!((loOpen[k] ? v > lo[k] : v >= lo[k]) && v <= hi[k]))
            return specimen_fail(P, P->line, "fiber %.*s: %s %s is outside %s", (int)P->tlen[1], P->tok[1], key[k],
                                 specimen_shown(P, t + 1), range[k]);
        *value[k] = v;
        f->given |= bit[k];
    }
    return 0;
}

static int fiber_line(Parser *P)
{
    AclFiberData *f;
    long np;
    double e;
    AclFiberData props;
    memset(&props, 0, sizeof props); /* properties not given stay 0 */
    int i;
    if (P->spec.nFibers >= P->nDeclared)
        return specimen_fail(P, P->line, "more fibers than declared (%d)", P->nDeclared);
    if (P->ntok < 4 || P->ntok > 4 + 2 * N_FIBER_PROPERTIES || P->ntok % 2 != 0)
        return specimen_fail(P, P->line,
                             "'fiber' takes NAME NPOINTS REFSTRAIN and optional KEY VALUE pairs "
                             "(stiffness, transitionStrain, damping), got %d values",
                             P->ntok - 1);
    if (!specimen_is_name(P->tok[1], P->tlen[1]))
        return specimen_fail(P, P->line, "fiber name '%s': 1 to 63 characters from A-Z a-z 0-9 _ . - expected",
                             specimen_shown(P, 1));
    for (i = 0; i < P->spec.nFibers; i++)
        if (specimen_token_is(P, 1, P->spec.fibers[i].name))
            return specimen_fail(P, P->line, "duplicated fiber name '%s'", specimen_shown(P, 1));
    if (specimen_count(P, 2, "number of points", 2, ACL_MAX_POINTS, &np)) return 1;
    if (specimen_number(P, 3, "reference strain", &e)) return 1;
    if (!(e > -0.9 && e < 1.0))
        return specimen_fail(P, P->line, "reference strain %s: must be > -0.9 and < 1", specimen_shown(P, 3));
    if (fiber_properties(P, &props)) return 1;
    f = &P->spec.fibers[P->spec.nFibers];
    f->points = (double *)malloc(3 * (size_t)np * sizeof(double));
    if (f->points == NULL) return specimen_fail(P, P->line, "out of memory");
    P->spec.nFibers++;
    memcpy(f->name, P->tok[1], P->tlen[1]);
    f->name[P->tlen[1]] = '\0';
    f->nPoints = (int)np;
    f->refStrain = e;
    f->given = props.given;
    f->stiffness = props.stiffness;
    f->transitionStrain = props.transitionStrain;
    f->damping = props.damping;
    P->nPointsRead = 0;
    P->fiberLine = P->line;
    P->length = 0.0;
    P->state = ST_POINTS;
    return 0;
}

static int point_line(Parser *P)
{
    AclFiberData *f = &P->spec.fibers[P->spec.nFibers - 1];
    double *p = f->points + 3 * (size_t)P->nPointsRead;
    static const char *const what[3] = {"x", "y", "z"};
    int k;
    if (P->ntok != 3)
        return specimen_fail(P, P->line, "fiber %s: a point takes 3 coordinates, got %d", f->name, P->ntok);
    for (k = 0; k < 3; k++) {
        double v;
        if (specimen_number(P, k, what[k], &v)) return 1;
        p[k] = v * P->scale;
    }
    if (P->nPointsRead > 0 && specimen_check_point(P, f, P->nPointsRead)) return 1;
    P->nPointsRead++;
    if (P->nPointsRead == f->nPoints) {
        if (specimen_check_fiber_length(P, f)) return 1;
        P->state = ST_FIBERS;
    }
    return 0;
}

/* A line between fibers: a fiber, 'end', or a misplaced line. */
static int between_fibers_line(Parser *P)
{
    if (specimen_token_is(P, 0, "fiber")) return fiber_line(P);
    if (specimen_token_is(P, 0, "end")) {
        if (P->ntok != 1) return specimen_fail(P, P->line, "'end' takes no values");
        if (P->spec.nFibers < P->nDeclared)
            return specimen_fail(P, P->line, "fewer fibers than declared: %d of %d", P->spec.nFibers, P->nDeclared);
        P->state = ST_END;
        return 0;
    }
    if (is_header_keyword(P) || specimen_token_is(P, 0, "fibers") || specimen_token_is(P, 0, "aclfiber-specimen"))
        return specimen_fail(P, P->line, "'%s' must come before the fibers, once", specimen_shown(P, 0));
    if (specimen_is_number(P->tok[0], P->tlen[0])) {
        if (P->spec.nFibers == 0) return specimen_fail(P, P->line, "point outside a fiber block");
        return specimen_fail(P, P->line, "fiber %s: more points than declared (%d)",
                             P->spec.fibers[P->spec.nFibers - 1].name, P->spec.fibers[P->spec.nFibers - 1].nPoints);
    }
    return specimen_fail(P, P->line, "unknown keyword '%s'", specimen_shown(P, 0));
}

int specimen_record(Parser *P)
{
    switch (P->state) {
    case ST_MAGIC: return magic_line(P);
    case ST_HEADER: return header_line(P);
    case ST_FIBERS: return between_fibers_line(P);
    case ST_POINTS:
        if (is_keyword(P)) {
            const AclFiberData *f = &P->spec.fibers[P->spec.nFibers - 1];
            return specimen_fail(P, P->line, "fiber %s: fewer points than declared: %d of %d", f->name, P->nPointsRead,
                                 f->nPoints);
        }
        return point_line(P);
    default: return specimen_fail(P, P->line, "content after 'end'");
    }
}
