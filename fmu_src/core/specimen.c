/* Specimen file parser.  The format is specified in data/README.md
 * ("specimen.txt"); python/aclfiber/specimen.py must accept and
 * reject exactly the same files, so every rule here is a rule there. */
#include "acl_specimen.h"

#include <errno.h>
#include <locale.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_LINE 4096                        /* bytes, without LF and final CR */
#define MAX_FILE_BYTES ((size_t)64 * 1024 * 1024)
#define MAX_TOKENS 14                        /* longest valid line: pose, 13 */
#define MAX_PARAMETERS 256
#define MIN_POINT_DISTANCE 1e-9              /* m */
#define ROTATION_TOL 1e-6
#define NUMBUF (MAX_LINE + 16)

#if defined(__GNUC__)
#define ACL_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define ACL_PRINTF(a, b)
#endif

enum { ST_MAGIC, ST_HEADER, ST_FIBERS, ST_POINTS, ST_END };

typedef struct {
    const char *file;
    char *err;
    size_t errLen;
    unsigned long line;

    /* tokens of the current line (pointers into the text); ntok counts all
     * of them, only the first MAX_TOKENS are stored, and a token is only
     * indexed after the count has been checked */
    int ntok;
    const char *tok[MAX_TOKENS];
    size_t tlen[MAX_TOKENS];

    int state;
    int seenName, seenUnits, seenPose, seenSensor;
    double scale; /* 1 (m) or 0.001 (mm) */
    unsigned long unitsLine;
    double pose[12], sensor[12];

    int nParams;
    const char *paramName[MAX_PARAMETERS];
    size_t paramLen[MAX_PARAMETERS];

    const char *trajName[ACL_MAX_TRAJECTORIES];
    size_t trajLen[ACL_MAX_TRAJECTORIES];

    AclSpecimen spec;   /* being built; spec.nFibers = blocks started */
    int nDeclared;      /* from 'fibers'; spec.fibers has this many entries */
    int nPointsRead;    /* in the current fiber */
    unsigned long fiberLine; /* of the current fiber's 'fiber' record */
    double length;      /* of the current fiber's polyline so far, m */

    char shown[80];     /* a token quoted in a message */
    char numbuf[NUMBUF];
} Parser;

static int fail(Parser *P, unsigned long line, const char *fmt, ...) ACL_PRINTF(3, 4);

static int fail(Parser *P, unsigned long line, const char *fmt, ...)
{
    if (P->err != NULL && P->errLen > 0) {
        int k = snprintf(P->err, P->errLen, "%s:%lu: ", P->file, line);
        if (k >= 0 && (size_t)k < P->errLen) {
            va_list ap;
            va_start(ap, fmt);
            vsnprintf(P->err + k, P->errLen - (size_t)k, fmt, ap);
            va_end(ap);
        }
        P->err[P->errLen - 1] = '\0';
    }
    return 1;
}

/* A printable, bounded copy of a token for messages. */
static const char *show(Parser *P, const char *s, size_t n)
{
    size_t i, max = sizeof P->shown - 4;
    for (i = 0; i < n && i < max; i++) {
        unsigned char c = (unsigned char)s[i];
        P->shown[i] = (c >= 0x21 && c <= 0x7e) ? (char)c : '?';
    }
    if (n > max) {
        memcpy(P->shown + max, "...", 3);
        i = max + 3;
    }
    P->shown[i] = '\0';
    return P->shown;
}

static const char *showtok(Parser *P, int i)
{
    return show(P, P->tok[i], P->tlen[i]);
}

static int tokis(const Parser *P, int i, const char *word)
{
    size_t n = strlen(word);
    return P->tlen[i] == n && memcmp(P->tok[i], word, n) == 0;
}

static int is_digit(char c) { return c >= '0' && c <= '9'; }
static int is_alpha(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); }

/* number := [+-]? ( D+ ( '.' D* )? | '.' D+ ) ( [eE] [+-]? D+ )?,  D = [0-9] */
static int number_syntax(const char *s, size_t n)
{
    size_t i = 0, intd = 0, frac = 0, expd = 0;
    if (i < n && (s[i] == '+' || s[i] == '-'))
        i++;
    while (i < n && is_digit(s[i])) {
        i++;
        intd++;
    }
    if (i < n && s[i] == '.') {
        i++;
        while (i < n && is_digit(s[i])) {
            i++;
            frac++;
        }
    }
    if (intd == 0 && frac == 0)
        return 0;
    if (i < n && (s[i] == 'e' || s[i] == 'E')) {
        i++;
        if (i < n && (s[i] == '+' || s[i] == '-'))
            i++;
        while (i < n && is_digit(s[i])) {
            i++;
            expd++;
        }
        if (expd == 0)
            return 0;
    }
    return i == n;
}

/* Token i as a finite double; 0 on success, else a message. */
static int get_number(Parser *P, int i, const char *what, double *v)
{
    const char *s = P->tok[i];
    size_t n = P->tlen[i], k, o = 0;
    const char *dp;
    size_t dpl;
    char *end;
    double x;

    if (!number_syntax(s, n))
        return fail(P, P->line, "%s: '%s' is not a number", what, showtok(P, i));
    /* strtod honours LC_NUMERIC, which the host application may have set:
     * write the decimal point the current locale expects. */
    dp = localeconv()->decimal_point;
    if (dp == NULL || dp[0] == '\0')
        dp = ".";
    dpl = strlen(dp);
    if (dpl > 8)
        dpl = 8;
    for (k = 0; k < n; k++) {
        if (s[k] == '.') {
            memcpy(P->numbuf + o, dp, dpl);
            o += dpl;
        } else {
            P->numbuf[o++] = s[k];
        }
    }
    P->numbuf[o] = '\0';
    x = strtod(P->numbuf, &end);
    if (end != P->numbuf + o)
        return fail(P, P->line, "%s: '%s' is not a number", what, showtok(P, i));
    if (!isfinite(x))
        return fail(P, P->line, "%s: '%s' is out of range", what, showtok(P, i));
    *v = x;
    return 0;
}

/* Token i as a count in [lo, hi]; grammar [0-9]+. */
static int get_count(Parser *P, int i, const char *what, long lo, long hi, long *v)
{
    const char *s = P->tok[i];
    size_t n = P->tlen[i], k;
    long x = 0;
    for (k = 0; k < n; k++) {
        if (!is_digit(s[k]))
            return fail(P, P->line, "%s: '%s' is not a non-negative integer", what, showtok(P, i));
        if (x <= hi)
            x = 10 * x + (s[k] - '0');
    }
    if (x < lo || x > hi)
        return fail(P, P->line, "%s: %s is out of range %ld..%ld", what, showtok(P, i), lo, hi);
    *v = x;
    return 0;
}

/* name := [A-Za-z0-9_.-]{1,63} */
static int valid_name(const char *s, size_t n)
{
    size_t k;
    if (n < 1 || n >= ACL_NAME_LEN)
        return 0;
    for (k = 0; k < n; k++)
        if (!(is_alpha(s[k]) || is_digit(s[k]) || s[k] == '_' || s[k] == '.' || s[k] == '-'))
            return 0;
    return 1;
}

/* identifier := [A-Za-z_][A-Za-z0-9_]{0,62} */
static int valid_identifier(const char *s, size_t n)
{
    size_t k;
    if (n < 1 || n >= ACL_NAME_LEN || !(is_alpha(s[0]) || s[0] == '_'))
        return 0;
    for (k = 1; k < n; k++)
        if (!(is_alpha(s[k]) || is_digit(s[k]) || s[k] == '_'))
            return 0;
    return 1;
}

static int expect_tokens(Parser *P, int n, const char *usage)
{
    if (P->ntok != n)
        return fail(P, P->line, "'%s' takes %d value%s (%s), got %d", showtok(P, 0), n - 1,
                    n == 2 ? "" : "s", usage, P->ntok - 1);
    return 0;
}

/* 'KEYWORD x y z R11 ... R33' into pose[12]; the rotation must satisfy
 * |(R R^T)_ij - delta_ij| <= 1e-6 and |det R - 1| <= 1e-6. */
static int get_pose(Parser *P, double pose[12])
{
    const char *what[12] = {"x", "y", "z", "R11", "R12", "R13", "R21", "R22", "R23", "R31", "R32", "R33"};
    const double *R = pose + 3;
    double det;
    int i, j;
    if (expect_tokens(P, 13, "x y z R11 R12 R13 R21 R22 R23 R31 R32 R33"))
        return 1;
    for (i = 0; i < 12; i++)
        if (get_number(P, i + 1, what[i], &pose[i]))
            return 1;
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) {
            double d = R[3 * i] * R[3 * j];
            d += R[3 * i + 1] * R[3 * j + 1];
            d += R[3 * i + 2] * R[3 * j + 2];
            if (!(fabs(d - (i == j ? 1.0 : 0.0)) <= ROTATION_TOL))
                return fail(P, P->line, "%s: the rotation is not orthonormal (R R^T differs from I by more than 1e-6)",
                            showtok(P, 0));
        }
    }
    det = R[0] * (R[4] * R[8] - R[5] * R[7]);
    det -= R[1] * (R[3] * R[8] - R[5] * R[6]);
    det += R[2] * (R[3] * R[7] - R[4] * R[6]);
    if (!(fabs(det - 1.0) <= ROTATION_TOL))
        return fail(P, P->line, "%s: the rotation has determinant %.9g, not +1", showtok(P, 0), det);
    return 0;
}

static int is_header_keyword(const Parser *P)
{
    return tokis(P, 0, "name") || tokis(P, 0, "units") || tokis(P, 0, "acquisition_pose") ||
           tokis(P, 0, "sensor_reference") || tokis(P, 0, "parameter") || tokis(P, 0, "trajectory");
}

static int is_keyword(const Parser *P)
{
    return is_header_keyword(P) || tokis(P, 0, "aclfiber-specimen") || tokis(P, 0, "fibers") ||
           tokis(P, 0, "fiber") || tokis(P, 0, "end");
}

static int header_line(Parser *P)
{
    if (tokis(P, 0, "name")) {
        if (P->seenName)
            return fail(P, P->line, "duplicated keyword 'name'");
        if (expect_tokens(P, 2, "the specimen name"))
            return 1;
        if (!valid_name(P->tok[1], P->tlen[1]))
            return fail(P, P->line, "name '%s': 1 to 63 characters from A-Z a-z 0-9 _ . - expected",
                        showtok(P, 1));
        memcpy(P->spec.name, P->tok[1], P->tlen[1]);
        P->spec.name[P->tlen[1]] = '\0';
        P->seenName = 1;
        return 0;
    }
    if (tokis(P, 0, "units")) {
        if (P->seenUnits)
            return fail(P, P->line, "duplicated keyword 'units'");
        if (expect_tokens(P, 2, "mm or m"))
            return 1;
        if (tokis(P, 1, "mm"))
            P->scale = 0.001;
        else if (tokis(P, 1, "m"))
            P->scale = 1.0;
        else
            return fail(P, P->line, "units '%s': expected mm or m", showtok(P, 1));
        P->seenUnits = 1;
        P->unitsLine = P->line;
        return 0;
    }
    if (tokis(P, 0, "acquisition_pose")) {
        if (P->seenPose)
            return fail(P, P->line, "duplicated keyword 'acquisition_pose'");
        P->seenPose = 1;
        return get_pose(P, P->pose);
    }
    if (tokis(P, 0, "sensor_reference")) {
        if (P->seenSensor)
            return fail(P, P->line, "duplicated keyword 'sensor_reference'");
        P->seenSensor = 1;
        return get_pose(P, P->sensor);
    }
    if (tokis(P, 0, "parameter")) {
        double v;
        int i;
        if (expect_tokens(P, 3, "NAME VALUE"))
            return 1;
        if (!valid_identifier(P->tok[1], P->tlen[1]))
            return fail(P, P->line, "parameter name '%s': an identifier of at most 63 characters expected",
                        showtok(P, 1));
        for (i = 0; i < P->nParams; i++)
            if (P->paramLen[i] == P->tlen[1] && memcmp(P->paramName[i], P->tok[1], P->tlen[1]) == 0)
                return fail(P, P->line, "duplicated parameter '%s'", showtok(P, 1));
        if (P->nParams >= MAX_PARAMETERS)
            return fail(P, P->line, "more than %d parameters", MAX_PARAMETERS);
        if (get_number(P, 2, "parameter value", &v))
            return 1;
        P->paramName[P->nParams] = P->tok[1];
        P->paramLen[P->nParams] = P->tlen[1];
        P->nParams++;
        return 0;
    }
    if (tokis(P, 0, "trajectory")) {
        int i;
        int n = P->spec.nTrajectories;
        if (expect_tokens(P, 2, "the trajectory name"))
            return 1;
        if (!valid_name(P->tok[1], P->tlen[1]))
            return fail(P, P->line, "trajectory name '%s': 1 to 63 characters from A-Z a-z 0-9 _ . - expected",
                        showtok(P, 1));
        for (i = 0; i < n; i++)
            if (P->trajLen[i] == P->tlen[1] && memcmp(P->trajName[i], P->tok[1], P->tlen[1]) == 0)
                return fail(P, P->line, "duplicated trajectory '%s'", showtok(P, 1));
        if (n >= ACL_MAX_TRAJECTORIES)
            return fail(P, P->line, "more than %d trajectories", ACL_MAX_TRAJECTORIES);
        P->trajName[n] = P->tok[1];
        P->trajLen[n] = P->tlen[1];
        P->spec.nTrajectories = n + 1;
        return 0;
    }
    if (tokis(P, 0, "fibers")) {
        long n;
        int k;
        if (expect_tokens(P, 2, "the number of fibers"))
            return 1;
        if (!P->seenName)
            return fail(P, P->line, "missing 'name' before 'fibers'");
        if (!P->seenUnits)
            return fail(P, P->line, "missing 'units' before 'fibers'");
        if (get_count(P, 1, "fibers", 1, ACL_MAX_FIBERS, &n))
            return 1;
        P->spec.fibers = (AclFiberData *)calloc((size_t)n, sizeof(AclFiberData));
        if (P->spec.fibers == NULL)
            return fail(P, P->line, "out of memory");
        P->nDeclared = (int)n;
        for (k = 0; k < 3; k++)
            P->spec.acquisitionPose[k] = P->pose[k] * P->scale;
        for (k = 3; k < 12; k++)
            P->spec.acquisitionPose[k] = P->pose[k];
        P->state = ST_FIBERS;
        return 0;
    }
    if (tokis(P, 0, "fiber"))
        return fail(P, P->line, "'fiber' before 'fibers'");
    if (tokis(P, 0, "end"))
        return fail(P, P->line, "missing 'fibers' before 'end'");
    if (tokis(P, 0, "aclfiber-specimen"))
        return fail(P, P->line, "duplicated keyword 'aclfiber-specimen'");
    if (number_syntax(P->tok[0], P->tlen[0]))
        return fail(P, P->line, "point outside a fiber block");
    return fail(P, P->line, "unknown keyword '%s'", showtok(P, 0));
}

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
    const double hi[N_FIBER_PROPERTIES] = {ACL_MAX_FIBER_STIFFNESS, ACL_MAX_TRANSITION_STRAIN,
                                           ACL_MAX_FIBER_DAMPING};
    const int loOpen[N_FIBER_PROPERTIES] = {1, 1, 0};
    int t, k;
    value[0] = &f->stiffness;
    value[1] = &f->transitionStrain;
    value[2] = &f->damping;
    f->given = 0;
    for (t = 4; t < P->ntok; t += 2) {
        double v;
        for (k = 0; k < N_FIBER_PROPERTIES && !tokis(P, t, key[k]); k++)
            ;
        if (k == N_FIBER_PROPERTIES)
            return fail(P, P->line, "fiber %.*s: unknown property '%s' (stiffness, transitionStrain or damping)",
                        (int)P->tlen[1], P->tok[1], showtok(P, t));
        if (f->given & bit[k])
            return fail(P, P->line, "fiber %.*s: duplicated property '%s'", (int)P->tlen[1], P->tok[1], key[k]);
        if (get_number(P, t + 1, key[k], &v))
            return 1;
        if (!((loOpen[k] ? v > lo[k] : v >= lo[k]) && v <= hi[k]))
            return fail(P, P->line, "fiber %.*s: %s %s is outside %s", (int)P->tlen[1], P->tok[1], key[k],
                        showtok(P, t + 1), range[k]);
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
        return fail(P, P->line, "more fibers than declared (%d)", P->nDeclared);
    if (P->ntok < 4 || P->ntok > 4 + 2 * N_FIBER_PROPERTIES || P->ntok % 2 != 0)
        return fail(P, P->line, "'fiber' takes NAME NPOINTS REFSTRAIN and optional KEY VALUE pairs "
                    "(stiffness, transitionStrain, damping), got %d values", P->ntok - 1);
    if (!valid_name(P->tok[1], P->tlen[1]))
        return fail(P, P->line, "fiber name '%s': 1 to 63 characters from A-Z a-z 0-9 _ . - expected",
                    showtok(P, 1));
    for (i = 0; i < P->spec.nFibers; i++)
        if (strlen(P->spec.fibers[i].name) == P->tlen[1] &&
            memcmp(P->spec.fibers[i].name, P->tok[1], P->tlen[1]) == 0)
            return fail(P, P->line, "duplicated fiber name '%s'", showtok(P, 1));
    if (get_count(P, 2, "number of points", 2, ACL_MAX_POINTS, &np))
        return 1;
    if (get_number(P, 3, "reference strain", &e))
        return 1;
    if (!(e > -0.9 && e < 1.0))
        return fail(P, P->line, "reference strain %s: must be > -0.9 and < 1", showtok(P, 3));
    if (fiber_properties(P, &props))
        return 1;
    f = &P->spec.fibers[P->spec.nFibers];
    f->points = (double *)malloc(3 * (size_t)np * sizeof(double));
    if (f->points == NULL)
        return fail(P, P->line, "out of memory");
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
    const char *what[3] = {"x", "y", "z"};
    int k;
    if (P->ntok != 3)
        return fail(P, P->line, "fiber %s: a point takes 3 coordinates, got %d", f->name, P->ntok);
    for (k = 0; k < 3; k++) {
        double v;
        if (get_number(P, k, what[k], &v))
            return 1;
        p[k] = v * P->scale;
    }
    if (P->nPointsRead > 0) {
        double dx = p[0] - p[-3], dy = p[1] - p[-2], dz = p[2] - p[-1];
        double d2 = dx * dx, d;
        d2 += dy * dy;
        d2 += dz * dz;
        d = sqrt(d2);
        if (d < MIN_POINT_DISTANCE)
            return fail(P, P->line, "fiber %s: point %d coincides with the previous one (closer than 1e-9 m)",
                        f->name, P->nPointsRead + 1);
        P->length += d;
    }
    P->nPointsRead++;
    if (P->nPointsRead == f->nPoints) {
        /* A length a thousand times off is a file in the wrong unit; the
         * bound also keeps coordinates whose differences overflow (1e308)
         * away from the model.  Reported on the 'fiber' line. */
        if (!(P->length >= ACL_MIN_FIBER_LENGTH && P->length <= ACL_MAX_FIBER_LENGTH))
            return fail(P, P->fiberLine,
                        "fiber %s: its points span %.6g m (polyline), outside %g..%g m: "
                        "are they in the units of line %lu ('units %s')?",
                        f->name, P->length, ACL_MIN_FIBER_LENGTH, ACL_MAX_FIBER_LENGTH, P->unitsLine,
                        P->scale == 1.0 ? "m" : "mm");
        P->state = ST_FIBERS;
    }
    return 0;
}

static int content_line(Parser *P)
{
    switch (P->state) {
    case ST_MAGIC:
        if (!tokis(P, 0, "aclfiber-specimen"))
            return fail(P, P->line, "expected 'aclfiber-specimen 1' as the first line");
        if (P->ntok != 2)
            return fail(P, P->line, "expected 'aclfiber-specimen 1'");
        if (!tokis(P, 1, "1"))
            return fail(P, P->line, "unsupported format version '%s' (expected 1)", showtok(P, 1));
        P->state = ST_HEADER;
        return 0;
    case ST_HEADER:
        return header_line(P);
    case ST_FIBERS:
        if (tokis(P, 0, "fiber"))
            return fiber_line(P);
        if (tokis(P, 0, "end")) {
            if (P->ntok != 1)
                return fail(P, P->line, "'end' takes no values");
            if (P->spec.nFibers < P->nDeclared)
                return fail(P, P->line, "fewer fibers than declared: %d of %d", P->spec.nFibers,
                            P->nDeclared);
            P->state = ST_END;
            return 0;
        }
        if (is_header_keyword(P) || tokis(P, 0, "fibers") || tokis(P, 0, "aclfiber-specimen"))
            return fail(P, P->line, "'%s' must come before the fibers, once", showtok(P, 0));
        if (number_syntax(P->tok[0], P->tlen[0])) {
            if (P->spec.nFibers == 0)
                return fail(P, P->line, "point outside a fiber block");
            return fail(P, P->line, "fiber %s: more points than declared (%d)",
                        P->spec.fibers[P->spec.nFibers - 1].name,
                        P->spec.fibers[P->spec.nFibers - 1].nPoints);
        }
        return fail(P, P->line, "unknown keyword '%s'", showtok(P, 0));
    case ST_POINTS:
        if (is_keyword(P)) {
            const AclFiberData *f = &P->spec.fibers[P->spec.nFibers - 1];
            return fail(P, P->line, "fiber %s: fewer points than declared: %d of %d", f->name,
                        P->nPointsRead, f->nPoints);
        }
        return point_line(P);
    default:
        return fail(P, P->line, "content after 'end'");
    }
}

static void free_fibers(AclFiberData *fibers, int n)
{
    int i;
    if (fibers == NULL)
        return;
    for (i = 0; i < n; i++)
        free(fibers[i].points);
    free(fibers);
}

int acl_specimen_parse(const char *text, size_t len, const char *fileName, AclSpecimen *out,
                       char *err, size_t errLen)
{
    Parser *P;
    size_t pos = 0;
    int rc = 0, k;

    if (err != NULL && errLen > 0)
        err[0] = '\0';
    if (fileName == NULL)
        fileName = "<specimen>";
    if (out == NULL) {
        if (err != NULL && errLen > 0)
            snprintf(err, errLen, "%s:0: no output specimen given", fileName);
        return 1;
    }
    memset(out, 0, sizeof *out);
    if (text == NULL && len > 0) {
        if (err != NULL && errLen > 0)
            snprintf(err, errLen, "%s:0: no text given", fileName);
        return 1;
    }
    P = (Parser *)calloc(1, sizeof *P);
    if (P == NULL) {
        if (err != NULL && errLen > 0)
            snprintf(err, errLen, "%s:0: out of memory", fileName);
        return 1;
    }
    P->file = fileName;
    P->err = err;
    P->errLen = errLen;
    P->state = ST_MAGIC;
    P->scale = 1.0;
    for (k = 0; k < 12; k++)
        P->pose[k] = (k == 3 || k == 7 || k == 11) ? 1.0 : 0.0;

    while (rc == 0 && pos < len) {
        const char *p = text + pos;
        const char *nl = (const char *)memchr(p, '\n', len - pos);
        size_t n = nl != NULL ? (size_t)(nl - p) : len - pos, i;
        const char *hash;

        pos += n + (nl != NULL ? 1 : 0);
        if (P->line < (unsigned long)-1)
            P->line++;
        if (n > 0 && p[n - 1] == '\r')
            n--;
        if (memchr(p, '\0', n) != NULL) {
            rc = fail(P, P->line, "NUL byte in the file");
            break;
        }
        if (n > MAX_LINE) {
            rc = fail(P, P->line, "line longer than %d characters", MAX_LINE);
            break;
        }
        hash = (const char *)memchr(p, '#', n);
        if (hash != NULL)
            n = (size_t)(hash - p);

        P->ntok = 0;
        i = 0;
        while (i < n) {
            size_t s;
            while (i < n && (p[i] == ' ' || p[i] == '\t'))
                i++;
            if (i >= n)
                break;
            s = i;
            while (i < n && p[i] != ' ' && p[i] != '\t')
                i++;
            if (P->ntok < MAX_TOKENS) {
                P->tok[P->ntok] = p + s;
                P->tlen[P->ntok] = i - s;
            }
            P->ntok++;
        }
        if (P->ntok == 0)
            continue;
        rc = content_line(P);
    }

    if (rc == 0 && P->state != ST_END) {
        unsigned long last = P->line > 0 ? P->line : 1;
        if (P->state == ST_MAGIC)
            rc = fail(P, last, "empty file: no 'aclfiber-specimen 1' header");
        else if (P->state == ST_POINTS)
            rc = fail(P, last, "missing 'end' (file truncated in fiber %s, %d of %d points)",
                      P->spec.fibers[P->spec.nFibers - 1].name, P->nPointsRead,
                      P->spec.fibers[P->spec.nFibers - 1].nPoints);
        else
            rc = fail(P, last, "missing 'end' (file truncated?)");
    }

    if (rc == 0) {
        *out = P->spec;
    } else {
        free_fibers(P->spec.fibers, P->nDeclared);
        memset(out, 0, sizeof *out);
    }
    free(P);
    return rc;
}

/* Why a file could not be opened or read, for the common cases (strerror is
 * not required to be thread-safe, and instances may load in threads). */
static const char *io_reason(int e)
{
#ifdef ENOENT
    if (e == ENOENT)
        return ": no such file or directory";
#endif
#ifdef EACCES
    if (e == EACCES)
        return ": permission denied";
#endif
#ifdef EISDIR
    if (e == EISDIR)
        return ": it is a directory";
#endif
    (void)e;
    return "";
}

int acl_specimen_load(const char *path, AclSpecimen *out, char *err, size_t errLen)
{
    FILE *f;
    char *buf = NULL;
    size_t size = 0, cap = 0;
    int rc;
    const char *name = path != NULL ? path : "<specimen>";

    if (err != NULL && errLen > 0)
        err[0] = '\0';
    if (out != NULL)
        memset(out, 0, sizeof *out);
    if (path == NULL || out == NULL) {
        if (err != NULL && errLen > 0)
            snprintf(err, errLen, "%s:0: no %s given", name, path == NULL ? "file name" : "output specimen");
        return 1;
    }
    errno = 0;
    f = fopen(path, "rb");
    if (f == NULL) {
        if (err != NULL && errLen > 0)
            snprintf(err, errLen, "%s:0: cannot open the file%s", name, io_reason(errno));
        return 1;
    }
    for (;;) {
        size_t got;
        if (size == cap) {
            size_t ncap;
            char *nb;
            if (cap > MAX_FILE_BYTES)
                break;
            ncap = cap == 0 ? 65536 : 2 * cap;
            if (ncap > MAX_FILE_BYTES + 1)
                ncap = MAX_FILE_BYTES + 1;
            nb = (char *)realloc(buf, ncap);
            if (nb == NULL) {
                free(buf);
                fclose(f);
                if (err != NULL && errLen > 0)
                    snprintf(err, errLen, "%s:0: out of memory", name);
                return 1;
            }
            buf = nb;
            cap = ncap;
        }
        errno = 0;
        got = fread(buf + size, 1, cap - size, f);
        size += got;
        if (got == 0) {
            if (ferror(f)) {
                int e = errno;
                free(buf);
                fclose(f);
                if (err != NULL && errLen > 0)
                    snprintf(err, errLen, "%s:0: cannot read the file%s", name, io_reason(e));
                return 1;
            }
            break;
        }
    }
    fclose(f);
    if (size > MAX_FILE_BYTES) {
        free(buf);
        if (err != NULL && errLen > 0)
            snprintf(err, errLen, "%s:0: file larger than 64 MiB", name);
        return 1;
    }
    rc = acl_specimen_parse(buf, size, name, out, err, errLen);
    free(buf);
    return rc;
}

void acl_specimen_free(AclSpecimen *s)
{
    if (s == NULL)
        return;
    free_fibers(s->fibers, s->nFibers);
    memset(s, 0, sizeof *s);
}
