/* Specimen files: the digitized fibers of one ligament.
 *
 * The format is specified in data/README.md; python/aclfiber/specimen.py reads
 * the same format and must accept and reject the same files.  All lengths are
 * converted to metres here; parameters in the file are SI already.  The
 * parser's files: specimen_parser.h. */
#ifndef ACL_SPECIMEN_H
#define ACL_SPECIMEN_H

#include <stddef.h>

#define ACL_NAME_LEN              64
#define ACL_MAX_FIBERS            64
#define ACL_MAX_POINTS            100000 /* per fiber: bounds memory for hostile files */
#define ACL_MAX_TRAJECTORIES      64     /* 'trajectory NAME' lines */
#define ACL_MAX_PARAMETERS        256    /* 'parameter NAME VALUE' lines */
/* Accepted ranges of the optional fiber properties. */
#define ACL_MAX_FIBER_STIFFNESS   1e9 /* N per unit strain */
#define ACL_MAX_FIBER_DAMPING     1e9 /* N s per unit strain rate */
#define ACL_MAX_TRANSITION_STRAIN 0.5

/* Plausible length (m) of a fiber: the polyline through its points, after the
 * unit conversion.  A file in the wrong unit (numbers in mm under 'units m',
 * or in m under 'units mm') makes a fiber of 1 to 100 mm 1000 times too long
 * or too short, outside these bounds, so it is refused. */
#define ACL_MIN_FIBER_LENGTH 1e-4
#define ACL_MAX_FIBER_LENGTH 1.0
/* m: the farthest a specimen's pose may put the tibia from the femur frame's
 * origin (a knee is a tenth of that) */
#define ACL_MAX_POSE_OFFSET  1.0

typedef struct {
    char name[ACL_NAME_LEN];
    int nPoints;      /* >= 2 */
    double *points;   /* 3*nPoints, m, femur frame at the acquisition pose;
                           points[0..2] femoral insertion, last = tibial insertion */
    double refStrain; /* rest length = digitized length / (1 + refStrain) */
    /* Optional per-fiber properties of the 'fiber' line (data/README.md),
     * each used only if its bit is in `given`; else the whole-ligament
     * parameters apply (acl_model.h). */
    unsigned given;          /* ACL_FIBER_* bits */
    double stiffness;        /* N per unit strain (EA) */
    double transitionStrain; /* 1, Blankevoort toe region */
    double damping;          /* N s per unit strain rate */
} AclFiberData;
enum { ACL_FIBER_STIFFNESS = 1u, ACL_FIBER_TRANSITION_STRAIN = 2u, ACL_FIBER_DAMPING = 4u };

/* A 'parameter NAME VALUE' line: the start value of the FMU parameter NAME
 * (data/README.md), as parsed (SI, not scaled by 'units'). */
typedef struct {
    char name[ACL_NAME_LEN]; /* an identifier; the names of a file differ */
    double value;
} AclSpecimenParameter;

typedef struct {
    char name[ACL_NAME_LEN];
    int nFibers;
    AclFiberData *fibers;             /* ordered around the ligament */
    double acquisitionPose[12];       /* tibia frame -> femur frame when digitized:
                                    r[3] (m), then R row-major; default identity */
    int nTrajectories;                /* 'trajectory' lines (names are for the Python
                                    harness; the model does not use them) */
    int nParameters;                  /* 'parameter' lines */
    AclSpecimenParameter *parameters; /* nParameters, in file order; NULL if none */
} AclSpecimen;

/* Parse specimen text.  fileName is used in messages only.  Returns 0, or on
 * failure nonzero, with *out zeroed and "file:line: problem" in err.  A
 * parsed specimen owns memory: free it with acl_specimen_free. */
int acl_specimen_parse(const char *text, size_t len, const char *fileName, AclSpecimen *out, char *err, size_t errLen);

/* What is at a path, without opening it (opening a named pipe blocks). */
typedef enum { ACL_FILE_MISSING, ACL_FILE_REGULAR, ACL_FILE_DIRECTORY, ACL_FILE_SPECIAL } AclFileKind;
AclFileKind acl_file_kind(const char *path);

/* Read and parse a file: only a regular file (a directory, pipe, device or
 * socket is refused by name, before it is opened).  A file larger than 64 MiB (67 108 864 bytes; the
 * bound of data/README.md) is refused with "FILE:0: file larger than 64 MiB"
 * after reading at most one byte more, so a huge file costs no more memory. */
int acl_specimen_load(const char *path, AclSpecimen *out, char *err, size_t errLen);

/* Frees what s holds and zeroes it (again harmless). */
void acl_specimen_free(AclSpecimen *s);

#endif
