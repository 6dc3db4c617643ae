/* The fiber ACL model (Martelli et al. 1996, INRIA RR-2924): public API of the
 * core.  No FMI types here; fmu_src/fmi/ wraps this.
 *
 * Frames: every position is in the femur frame (fixed).  A pose is 12
 * doubles: r[3], the tibia frame origin in the femur frame (m), then R[9]
 * row-major, the rotation tibia frame -> femur frame.  A tibia point p_t (tibia
 * frame) is at r + R p_t.  The identity pose is the specimen's acquisition
 * pose unless the specimen gives acquisitionPose. */
#ifndef ACL_MODEL_H
#define ACL_MODEL_H

#include <stddef.h>
#include "acl_parameters.h"
#include "acl_specimen.h"

/* The solvers (the numbers are the FMU's enumeration):
 *   quasistatic:   the equilibrium at each pose (no time, no mass);
 *   implicit:      adaptive 2-stage SDIRK of Alexander (L-stable, order 2)
 *                  with an embedded first-order error estimate;
 *   explicit:      semi-implicit (symplectic) Euler with a step control by
 *                  the energy balance of each step (the paper's approach);
 *   backwardEuler: backward Euler at a fixed internal step <= maxStep. */
typedef enum {
    ACL_SOLVER_QUASISTATIC = 1,
    ACL_SOLVER_IMPLICIT = 2,
    ACL_SOLVER_EXPLICIT = 3,
    ACL_SOLVER_BACKWARD_EULER = 4
} AclSolverKind;
typedef enum { ACL_AXIAL_LINEAR = 1, ACL_AXIAL_BLANKEVOORT = 2 } AclAxialLaw;

/* Model parameters: the fields of the list in acl_parameters.h, with their
 * units, defaults and ranges there (int for Integer, Boolean and the
 * enumerations, double for Real); what they mean is in docs/model.md. */
#define ACL_CTYPE_Integer     int
#define ACL_CTYPE_Boolean     int
#define ACL_CTYPE_AclSolver   int
#define ACL_CTYPE_AclAxialLaw int
#define ACL_CTYPE_Real        double
typedef struct {
#define ACL_PARAM_FIELD(name, type, ...) ACL_CTYPE_##type name;
    ACL_PARAMETERS(ACL_PARAM_FIELD)
#undef ACL_PARAM_FIELD
} AclParams;

void acl_params_default(AclParams *p);

/* Checks every parameter; on failure names it and its accepted range. */
int acl_params_check(const AclParams *p, char *err, size_t errLen);

/* The parameters by name (for the FMI layer and the specimen's `parameter`
 * lines): the index of a parameter in the list, -1 if there is none. */
int acl_param_index(const char *name);
int acl_param_count(void);
const char *acl_param_name(int index);
/* The accepted range, as "[lo, hi]", "(lo, hi]" or "(lo, hi)". */
void acl_param_range(int index, char *buf, size_t len);
/* Sets parameter `index` to value (an Integer, Boolean or enumeration must
 * be integral); nonzero with a message if it cannot be (the range is
 * checked by acl_params_check). */
int acl_param_set(AclParams *p, int index, double value, char *err, size_t errLen);
/* Names the first parameter that differs (reals bitwise), tunable ones
 * skipped if skipTunable; 0 if none does. */
int acl_params_differ(const AclParams *a, const AclParams *b, int skipTunable, char *err, size_t errLen);

typedef enum { ACL_LOG_ERROR = 0, ACL_LOG_WARNING = 1, ACL_LOG_INFO = 2, ACL_LOG_DEBUG = 3 } AclLogLevel;
typedef struct {
    void (*message)(void *ctx, AclLogLevel level, const char *text);
    void *ctx;
} AclLogger;

/* Points per fiber in AclOutputs.fiberShape: the fiber's shape sampled at
 * equal fractions 0, 0.1, ..., 1 of its curvilinear length, independent of
 * particlesPerFiber (for drawing the ligament, the paper's Fig. 19). */
#define ACL_SHAPE_POINTS 11

/* Plausibility bounds (docs/fmi-interface.md).  No step or initialization
 * reports a force beyond ACL_MAX_FORCE (about 45 times the human ACL's
 * failure load, 2160 N: Woo et al. 1991), a moment beyond ACL_MAX_MOMENT
 * (that force at 0.1 m, the size of the knee) or a non-finite output: it
 * fails instead.  A dynamic step whose pose change would move a tibial insertion
 * faster than ACL_MAX_INSERTION_SPEED (no knee motion comes near; the tibia
 * of a sprinting leg moves at a few m/s) is refused before it is integrated. */
#define ACL_MAX_FORCE_TEXT      "1e5"
#define ACL_MAX_FORCE           1e5 /* N */
#define ACL_MAX_MOMENT_TEXT     "1e4"
#define ACL_MAX_MOMENT          1e4   /* N m */
#define ACL_MAX_INSERTION_SPEED 100.0 /* m/s */

typedef struct {
    int nFibers;
    double *fiberShape;     /* m, femur frame, [fiber][point][xyz], zero if !geometryOutputs */
    double *fiberForce;     /* N, tension of the last axial connector (positive = tension) */
    double *fiberLength;    /* m, curvilinear length */
    double *fiberChord;     /* m, insertion-to-insertion distance */
    double *fiberStrain;    /* 1, (length - rest length) / rest length */
    double *fiberStiffness; /* N per unit strain: the fiber's EA, stiffnessScale included */
    double tibiaF[3];       /* N, force of the ligament on the tibia, femur frame */
    double tibiaM[3];       /* N m, its moment about the tibia frame origin, femur frame */
    double femurF[3];       /* N, force of the ligament on the femur, femur frame */
    double ligamentForce;   /* N, |tibiaF| */
    double area[3];         /* m^2, cross-sections at 1/4, 1/2, 3/4 of the fibers' length */
    double volume;          /* m^3, enclosed by the fiber surface and the insertion caps */
    double energy;          /* J, elastic energy */
    double kineticEnergy;   /* J, kinetic energy of the particles (0 for quasistatic) */
    int iterations;         /* Newton iterations of the last step */
    double residual;        /* N, largest particle force residual after the last step */
    int steps;              /* internal steps (quasistatic: pose increments) accepted in the last step */
    int rejectedSteps;      /* internal steps rejected in the last step (error test, Newton or energy
                           * balance failures, quasistatic bisections) */
    double errorEstimate;   /* 1, the largest error estimate of the accepted internal steps relative to
                           * its tolerance (<= 1): implicit the local error, explicit the energy
                           * balance defect; 0 for quasistatic and backwardEuler */
} AclOutputs;

typedef struct AclModel AclModel;

/* Builds the model and solves the equilibrium at the given initial pose.
 * Returns NULL (with a message in err) on invalid input or solver failure. */
AclModel *acl_model_create(const AclSpecimen *s, const AclParams *p, const double pose[12], const AclLogger *log,
                           char *err, size_t errLen);

/* Advances by h seconds to the target pose (reached at the end of the step;
 * the dynamic solvers interpolate the pose over the step and need h > 0).
 * Returns 0 on success; on failure the state is left as before the call. */
int acl_model_step(AclModel *m, const double pose[12], double h, char *err, size_t errLen);

/* Sets the tunable stiffnessScale: every fiber's EA becomes scale times its
 * specimen (or whole-ligament) value from the next step on.  Nonzero, with
 * a message and nothing changed, if scale is outside its range. */
int acl_model_set_stiffness_scale(AclModel *m, double scale, char *err, size_t errLen);

const AclOutputs *acl_model_outputs(const AclModel *m);
int acl_model_fiber_count(const AclModel *m);
int acl_model_particle_count(const AclModel *m); /* per fiber */
/* Particle positions, 3*M doubles per fiber, femur frame (m). */
const double *acl_model_particles(const AclModel *m, int fiber);

/* For verification and linearization: the elastic energy (J) of fiber
 * `fiber` with its M particles at x (3*M doubles, insertions included; the
 * model's own rest lengths and angles), its gradient with respect to the
 * M - 2 free particles (grad: 3(M-2) doubles, N) and the Newton
 * matrix the quasistatic solver factorizes, the energy's Hessian (hess: dense
 * row-major 3(M-2) x 3(M-2), N/m).  grad and hess may be NULL.  Uses the
 * model's workspace only; its state is unchanged. */
double acl_model_fiber_energy(AclModel *m, int fiber, const double *x, double *grad, double *hess);

/* Linearization of the quasistatic equilibrium: the derivatives of outputs
 * with respect to the 12 pose inputs (r[3], then R[9] row-major, each element
 * varied on its own, as an FMI importer seeds them), from the condensed
 * stiffness of each fiber (the stiffness of its tibial particle minus the
 * coupling through its free particles, solved with the factorized banded
 * matrix).  J has ACL_JAC_ROWS(N) rows of 12, row-major, in this order: */
enum {
    ACL_JAC_TIBIA_F = 0,        /* 3 rows: tibia.F */
    ACL_JAC_TIBIA_M = 3,        /* 3 rows: tibia.M */
    ACL_JAC_LIGAMENT_FORCE = 6, /* 1 row: |tibia.F| (0 where tibia.F = 0) */
    ACL_JAC_FIBER_FORCE = 7     /* N rows: fiber forces */
};
#define ACL_JAC_ROWS(nFibers) (7 + (nFibers))
/* Returns nonzero with a message for the dynamic solvers (their outputs
 * depend on the step, not only on the pose) or when out of memory. */
int acl_model_pose_jacobian(AclModel *m, double *J, char *err, size_t errLen);

/* State save and restore (for FMU states).  The model state is a versioned,
 * pointer-free, little-endian byte string (format in model.c): the
 * parameters, a fingerprint of the model's constants, the pose, the particle
 * positions and velocities, the quasistatic predictor's history, the adaptive
 * solvers' internal step and the last step's statistics.  A model restored from it steps and outputs bit for bit
 * as the saved one (the quasistatic residual is recomputed from the
 * particles: the same bits when the step's last pose increment had the
 * largest, model_state.c). */
size_t acl_model_state_size(const AclModel *m);
/* Writes acl_model_state_size(m) bytes; nonzero (and a message) if size is smaller. */
int acl_model_state_write(const AclModel *m, unsigned char *buf, size_t size, char *err, size_t errLen);
/* Restores a state into m.  Refuses (nonzero, a message, m unchanged) a
 * malformed or truncated state (wrong tag, version, counts or size, a
 * non-finite value, parameters out of range, a pose that is no rotation) and
 * a state of another model (other N or M, other parameters, other specimen
 * data): 1; and one of this model whose content it could not have
 * (particles off their insertions or beyond the stretch bound, outputs that
 * would not be finite: model_state.c): ACL_STATE_CONTENT_REFUSED.  The
 * outputs are recomputed from the restored particles. */
#define ACL_STATE_CONTENT_REFUSED 2
int acl_model_state_read(AclModel *m, const unsigned char *buf, size_t size, char *err, size_t errLen);
/* Checks a state as far as possible without a model; gives its fiber and
 * particle counts and parameters (any output may be NULL). */
int acl_model_state_peek(const unsigned char *buf, size_t size, int *nFibers, int *nParticles, AclParams *p, char *err,
                         size_t errLen);
/* Builds the model of specimen s with the parameters saved in the state and
 * restores the state, without solving anything.  NULL (and a message) if the
 * state is refused, e.g. because s is not the specimen it was saved from. */
AclModel *acl_model_create_from_state(const AclSpecimen *s, const unsigned char *buf, size_t size, const AclLogger *log,
                                      char *err, size_t errLen);
/* The parameters the model was built with. */
const AclParams *acl_model_params(const AclModel *m);

void acl_model_free(AclModel *m);

#endif
