/* What the files of the specimen parser share; its interface is
 * acl_specimen.h.
 *
 *   specimen_lex.c      a line into tokens, a token into a number, count or name
 *   specimen_records.c  the records (keyword lines and points) into the specimen
 *   specimen_checks.c   the rules on the values read: rotations, the points
 *                       and lengths of fibers, the end of the file
 *   specimen.c          parse, load and free
 *
 * The format is specified in data/README.md ("specimen.txt");
 * python/aclfiber/specimen.py must accept and reject exactly the same files,
 * so every rule here is a rule there.  Every int function returns 0 on
 * success and nonzero, with the message in the parser, on failure. */
#ifndef ACL_SPECIMEN_PARSER_H
#define ACL_SPECIMEN_PARSER_H

#include <stddef.h>

#include "acl_specimen.h"

#define SPECIMEN_MAX_LINE   4096 /* bytes, without LF and final CR */
#define SPECIMEN_MAX_TOKENS 14   /* longest valid line: a pose, 13 */

#if defined(__GNUC__)
#define ACL_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define ACL_PRINTF(a, b)
#endif

/* Where the parser is in the file: before the magic line, in the header,
 * between fibers, in a fiber's points, after 'end'. */
enum { ST_MAGIC, ST_HEADER, ST_FIBERS, ST_POINTS, ST_END };

typedef struct {
    const char *file;
    char *err;
    size_t errLen;
    unsigned long line;

    /* tokens of the current line (pointers into the text); ntok counts all
     * of them, only the first SPECIMEN_MAX_TOKENS are stored, and a token is
     * only indexed after the count has been checked */
    int ntok;
    const char *tok[SPECIMEN_MAX_TOKENS];
    size_t tlen[SPECIMEN_MAX_TOKENS];

    int state;
    int seenName, seenUnits, seenPose, seenSensor;
    double scale; /* 1 (m) or 0.001 (mm) */
    unsigned long unitsLine, poseLine, sensorLine;
    double pose[12], sensor[12];

    const char *trajName[ACL_MAX_TRAJECTORIES];
    size_t trajLen[ACL_MAX_TRAJECTORIES];

    AclSpecimen spec;        /* being built; spec.nFibers = blocks started */
    int nDeclared;           /* from 'fibers'; spec.fibers has this many entries */
    int nPointsRead;         /* in the current fiber */
    unsigned long fiberLine; /* of the current fiber's 'fiber' record */
    double length;           /* of the current fiber's polyline so far, m */

    char shown[80]; /* a token quoted in a message */
    char numbuf[SPECIMEN_MAX_LINE + 16];
} Parser;

/* specimen_lex.c */

/* Writes "file:line: message" into the parser's message buffer; returns 1. */
int specimen_fail(Parser *P, unsigned long line, const char *fmt, ...) ACL_PRINTF(3, 4);
/* Splits a line (n bytes, comment removed) into the parser's tokens. */
void specimen_split_line(Parser *P, const char *line, size_t n);
/* Token i, printable and bounded, for messages (valid until the next call). */
const char *specimen_shown(Parser *P, int i);
/* Nonzero if token i is the NUL-terminated word (a keyword, a name). */
int specimen_token_is(const Parser *P, int i, const char *word);
/* Nonzero if s[0..n) is a number of the format's grammar. */
int specimen_is_number(const char *s, size_t n);
/* Nonzero if s[0..n) is a name ([A-Za-z0-9_.-]{1,63}) or an identifier
 * ([A-Za-z_][A-Za-z0-9_]{0,62}). */
int specimen_is_name(const char *s, size_t n);
int specimen_is_identifier(const char *s, size_t n);
/* Token i as a finite double, or as a count in [lo, hi]; what names it in
 * the message. */
int specimen_number(Parser *P, int i, const char *what, double *v);
int specimen_count(Parser *P, int i, const char *what, long lo, long hi, long *v);
/* The line has exactly n tokens (the keyword and its values). */
int specimen_expect_tokens(Parser *P, int n, const char *usage);

/* specimen_records.c */

/* The current line (at least one token) into the specimen being built. */
int specimen_record(Parser *P);

/* specimen_checks.c */

/* |(R R^T)_ij - delta_ij| <= 1e-6 and |det R - 1| <= 1e-6. */
int specimen_check_rotation(Parser *P, const double R[9]);
/* Point k (k >= 1) of fiber f is not within 1e-9 m of point k - 1; adds
 * their distance to the fiber's length. */
int specimen_check_point(Parser *P, const AclFiberData *f, int k);
/* The complete fiber's polyline length is plausible (acl_specimen.h), and
 * its shape a ligament fiber's: no closed loop, no fold. */
int specimen_check_fiber_length(Parser *P, const AclFiberData *f);
/* The translation of a pose read on `line` as `keyword` (in the file's
 * units) is within ACL_MAX_POSE_OFFSET of the femur frame's origin. */
int specimen_check_pose_offset(Parser *P, const double pose[12], unsigned long line, const char *keyword);
/* At the end of the text: the file was complete. */
int specimen_check_end(Parser *P);

#endif
