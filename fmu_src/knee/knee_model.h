/* Knee model core: the rigid tibia the ACL FMU is coupled to (no FMI types).
 *
 * Frames, units, signs
 * --------------------
 * SI units throughout (m, rad, kg, s, N, N·m).  The femur frame is fixed: the
 * specimen frame femur_distal_r of a right knee, x anterior, y superior,
 * z lateral.  The tibia pose is X = [R, r]: a tibia point p is at r + R p in
 * the femur frame; R is stored row-major.
 *
 * Flexion phi (rad, positive = flexion) is prescribed.  The reference
 * (neutral) pose at flexion phi is
 *   R_F(phi) = Rz(-phi) Rx(a0) Ry(psi(phi)),  r_F = r0,
 * psi the coupled internal rotation of the passive path, interpolated
 * linearly in `coupledRotation` (values at 0, 10, ..., 120 deg; held constant
 * outside), a0 = referenceAdduction and r0 = referenceOffset constant (0 by
 * default: the Rajagopal path; a reference pose taken from another model,
 * e.g. OpenSim JAM's knee_r coordinates (flex, add, rot, tx, ty, tz) at one
 * flexion, is a0 = add, psi = rot, r0 = (tx, ty, tz)), with
 *   Rx(a) = [[1,0,0],[0,c,-s],[0,s,c]], Ry(a) = [[c,0,s],[0,1,0],[-s,0,c]],
 *   Rz(a) = [[c,-s,0],[s,c,0],[0,0,1]].
 * Five free coordinates q = (dx, dy, dz, ax, ay) (KNEE_DX...KNEE_AY) are taken
 * relative to the reference pose, in the reference tibia frame (x anterior,
 * y superior along the tibia, z lateral):
 *   r = r0 + R_F d,  d = (dx, dy, dz)   dx > 0: anterior drawer of the tibia
 *   R = R_F Ry(ay) Rx(ax)                ay > 0: internal rotation;
 *                                        ax > 0: distal tibia moves medially
 *                                        (varus, for this right knee).
 *
 * Generalized forces
 * ------------------
 * A force F and a moment M on the tibia (femur frame, M about the tibia
 * origin r) do the virtual work F·dr + M·dw, dw the spatial angular
 * variation; with phi held,
 *   Q_d = R_F^T F,  Q_ax = M · a_x,  Q_ay = M · a_y,
 *   a_x = R_F Ry(ay) e_x (the tibia's anterior axis before ax), a_y = R_F e_y.
 * Applied loads: the external load (load.F, load.M) and the ACL (acl.F,
 * acl.M, with the stiffness correction below), both in the femur frame about
 * the tibia origin.  No gravity.
 *
 * Passive restraints other than the ACL: each a one-sided spring on one
 * coordinate q_i with direction sigma = +-1, slack s >= 0, toe length t >= 0,
 * stiffness k > 0, acting on the engagement u = sigma q_i - s:
 *   f(u) = 0 (u <= 0),  k u^2 / (2 t) (0 < u < t),  k (u - t/2) (u >= t),
 * C1, the toe/linear law of Blankevoort & Huiskes 1991 in displacement
 * (t = 0: linear); elastic energy k u^3 / (6 t) in the toe, k t^2/6 +
 * k u (u - t)/2 beyond.  Its generalized force on q_i is -sigma f(u).  The
 * coordinate and direction of each restraint are fixed (knee_restraint_info);
 * slack, toe and stiffness are parameters (stiffness 0: the restraint is
 * off).  Linear damping -c qdot_i acts on every coordinate (translational /
 * rotational coefficient).
 *
 * Ligament strands (parameter ligaments = 1): the non-ACL ligaments of
 * OpenSim JAM's lenhart2015 knee (knee_ligaments.h, generated from the model
 * by data/scripts/make_knee_ligaments.py), each a straight strand from a
 * femur point p_f (femur frame) to a tibia point p_t (tibia frame): length
 * l = |r + R p_t - p_f|, strain e = (l - l0) / l0 and tension, OpenSim's
 * Blankevoort1991Ligament without damping (k linear_stiffness in N per unit
 * strain, l0 slack_length, et transition_strain),
 *   f(e) = 0 (e <= 0),  k e^2 / (2 et) (0 < e < et),  k (e - et/2) (e >= et),
 * elastic energy l0 k e^3 / (6 et) in the toe, l0 k (et^2/6 + e (e - et)/2)
 * beyond.  The tension pulls the tibia point towards p_f; its generalized
 * force is Q_i = -f dl/dq_i (the strand's force and its moment about r,
 * through J^T), its Jacobian the exact second derivative of the energy.  JAM's
 * wrapping surfaces are not modelled (a wrapped strand is straight here).
 *
 * Mass matrix: constant, the rigid shank's kinetic energy
 *   T = 1/2 m |ddot + w x c|^2 + 1/2 w^T I_c w,  w = (axdot, aydot, 0),
 * (tibia axes, c the centre of mass, I_c = diag(inertia) central) linearized
 * about q = 0, as the 5x5 matrix in the order of q.  Neglected: the
 * velocity-dependent (gyroscopic, flexion-rate) terms and the variation of the
 * mass matrix with q and phi, i.e. the model is meant for slow motion about
 * the reference path (the drawer test holds flexion fixed and moves slowly).
 *
 * ACL stiffness correction
 * ------------------------
 * acl.K (6x6, row-major) is the ACL's stiffness at the pose (r0, R0) the tibia
 * had at the start of the step, K = -d(F, M)/d(dr, dtheta), dr the
 * displacement of the tibia origin, dtheta the rotation vector of R R0^T
 * (femur frame).  Over the step the ACL load is
 *   (F, M)_acl = (acl.F, acl.M) - K (r - r0, log(R R0^T)).
 * K = 0 is the plain zero-order-hold coupling.
 *
 * Integration
 * -----------
 * A communication step of length h is split into n = ceil(h / maxStep) equal
 * substeps (h / maxStep is rounded down when within a relative 1e-9 of an
 * integer, so that rounding does not add a substep).  Flexion goes linearly from its value
 * at the start of the step to the input value; loads are held.  Each substep
 * is backward Euler on (q, qdot): with dv = v1 - v0 and q1 = q0 + hs v1,
 *   G(dv) = M dv / hs - Q(phi1, q1, v1) = 0,
 * solved by Newton's method on dv with the analytic Jacobian (restraints,
 * damping, the q-dependence of a_x, and the K term through the kinematics and
 * the inverse left Jacobian of SO(3)), a dense LU solve with partial pivoting
 * and a backtracking line search on |G|.  Converged: max_i |G_i| <= tolerance
 * * S, S the largest magnitude of the terms of the balance (inertia, each
 * restraint force and f'(u) |q_i|, damping, load and ACL components; N and
 * N·m mixed, the lever arms of the knee being ~0.1 m).  Non-convergence in
 * maxIterations, non-finite values, a bad input or argument fail the step
 * without modifying the model.
 *
 * Error handling: every function returning int returns KNEE_OK (0) or a
 * nonzero KneeStatus, KNEE_EINVAL for a bad argument, parameter, input or
 * state, KNEE_ESOLVER for a step whose solution failed; the message goes into
 * err[errLen] (if err is not NULL), written only on failure.  Messages name
 * the offending field with 1-based indices ("load.F[1]", "acl.K[1,2]",
 * "com[2]", "pcl.toe").  No global mutable state: instances are independent. */
#ifndef ACL_KNEE_MODEL_H
#define ACL_KNEE_MODEL_H

#include <stddef.h>

#include "knee_ligaments.h"

#define KNEE_N_COUPLED 13 /* coupledRotation table: 0, 10, ..., 120 deg */

/* Accepted ranges of the inputs, the one list of them: knee_check_inputs
 * refuses a value outside, buildscripts/knee_variables.py reads these lines
 * into the FMU's model descriptions (min, max) and into the FMI layer's table,
 * which refuses an out-of-range value when it is set.  The load bounds hold
 * each element: |x| <= bound.  Reasons (an adult human knee):
 *  - flexion -0.5 .. 2.6 rad (-29 .. 149 deg): beyond hyperextension (a few
 *    degrees, pathologically ~20) and deep passive flexion (~150 deg);
 *  - load.F 1e4 N: in vivo tibiofemoral loads reach 3-4 body weights in
 *    gait and up to ~8 in estimates for landing (< 6 kN at 75 kg);
 *  - load.M 1e3 N.m: peak knee moments are ~50-300 N.m (gait, jumping); a
 *    force of 1e4 N at 0.1 m, the size of the knee, is 1e3 N.m;
 *  - acl.F 1e5 N, acl.M 1e4 N.m: the ACL FMU's own plausibility bounds
 *    (ACL_MAX_FORCE, ACL_MAX_MOMENT: about 45 times the ACL's failure load
 *    of ~2.2 kN, Woo et al. 1991), so that whatever it returns as OK is
 *    accepted here; its moment about the tibia origin is ~20 N.m at 1.7 kN;
 *  - acl.K 1e7 (N/m, N, N.m/rad; one bound for the whole matrix, as FMI 3
 *    has one min and max per array): the ACL's structural stiffness is
 *    ~2.4e5 N/m (Woo et al. 1991); the ACL FMU's K was at most 3.0e5 N/m,
 *    2.7e3 N and 23 N.m/rad in a stiffness-coupled drawer up to 1.7 kN of
 *    ACL force (default specimen, 30 deg). */
#define KNEE_FLEXION_MIN (-0.5) /* rad */
#define KNEE_FLEXION_MAX 2.6
#define KNEE_LOAD_F_MAX  1e4 /* N */
#define KNEE_LOAD_M_MAX  1e3 /* N.m */
#define KNEE_ACL_F_MAX   1e5 /* N */
#define KNEE_ACL_M_MAX   1e4 /* N.m */
#define KNEE_ACL_K_MAX   1e7 /* N/m, N, N.m/rad */

#define KNEE_MAX_SUBSTEPS  10000000 /* per communication step: h / maxStep */
#define KNEE_STATE_DOUBLES 12       /* q[5], qdot[5], flexion, iterations of the last step */

enum { KNEE_DX, KNEE_DY, KNEE_DZ, KNEE_AX, KNEE_AY };

typedef enum { KNEE_OK = 0, KNEE_EINVAL = 1, KNEE_ESOLVER = 2 } KneeStatus;

typedef enum {
    KNEE_PCL,                /* dx, -1: posterior translation */
    KNEE_ANTERIOR_SECONDARY, /* dx, +1: capsule, medial collateral, menisci */
    KNEE_CONTACT,            /* dy, +1: tibiofemoral contact */
    KNEE_DISTRACTION,        /* dy, -1: collaterals and capsule */
    KNEE_MEDIAL,             /* dz, -1: eminence and collaterals */
    KNEE_LATERAL,            /* dz, +1 */
    KNEE_LCL,                /* ax, +1: varus */
    KNEE_MCL,                /* ax, -1: valgus */
    KNEE_INTERNAL_CAPSULE,   /* ay, +1 */
    KNEE_EXTERNAL_CAPSULE,   /* ay, -1 */
    KNEE_N_RESTRAINTS
} KneeRestraintId;

typedef struct {
    const char *name; /* parameter prefix: "pcl", "anteriorSecondary", ... */
    int coordinate;   /* KNEE_DX ... KNEE_AY */
    int direction;    /* sigma: +1 or -1 */
} KneeRestraintInfo;

/* NULL outside 0 <= i < KNEE_N_RESTRAINTS. */
const KneeRestraintInfo *knee_restraint_info(int i);

typedef struct {
    double slack, toe, stiffness; /* m, m, N/m or rad, rad, N·m/rad */
} KneeRestraint;

typedef struct {
    double mass;                            /* kg */
    double com[3];                          /* m, tibia frame */
    double inertia[3];                      /* kg·m², central, about the tibia axes */
    double coupledRotation[KNEE_N_COUPLED]; /* rad */
    KneeRestraint restraint[KNEE_N_RESTRAINTS];
    double referenceOffset[3];   /* m, femur frame: r0 of the reference pose */
    double referenceAdduction;   /* rad: a0 of the reference pose */
    double translationalDamping; /* N·s/m */
    double rotationalDamping;    /* N·m·s/rad */
    double maxStep;              /* s */
    double tolerance;            /* relative to the force scale S */
    int maxIterations;           /* Newton iterations per substep */
    int ligaments;               /* 1: the ligament strands act, 0: not */
} KneeParams;

/* Defaults:
 *  - shank (Winter 2009, Biomechanics and Motor Control of Human Movement,
 *    4th ed., Table 4.1, 75 kg adult, 0.43 m shank): mass 3.5 kg,
 *    com (0, -0.186, 0) m, inertia (0.0591, 0.006, 0.0591) kg·m²; the table
 *    gives transverse radii of gyration only, the axial 0.006 is an estimate;
 *  - coupledRotation: the Rajagopal et al. 2016 knee (as in the PROM of
 *    data/specimens/human_lenhart2015), 0, 3.406864, 6.268101, 8.629776,
 *    10.537840, 12.038244, 13.177055, 14.000224, 14.553816, 14.883725,
 *    15.036017, 15.056643, 14.991670 deg;
 *  - restraints (slack, toe, stiffness): pcl 1 mm, 2 mm, 100 N/mm;
 *    anteriorSecondary 2 mm, 6 mm, 12 N/mm; contact 0, 0.5 mm, 2000 N/mm;
 *    distraction 0, 1 mm, 200 N/mm; medial, lateral 1 mm, 1 mm, 100 N/mm;
 *    lcl, mcl 2 deg, 3 deg, 10 N·m/deg; internalCapsule, externalCapsule
 *    5 deg, 10 deg, 0.5 N·m/deg;
 *  - referenceOffset 0, referenceAdduction 0;
 *  - damping 300 N·s/m and 2 N·m·s/rad: choices, not from the literature
 *    (damping ratio 0.7 of the drawer on anteriorSecondary's linear part);
 *  - maxStep 1e-4 s, tolerance 1e-9, maxIterations 50;
 *  - ligaments 0 (the strands off: the coordinate restraints above stand
 *    for every passive structure; `aclfiber drawer --jam` turns them on and
 *    the coordinate restraints they replace off). */
void knee_params_default(KneeParams *p);
/* Checks every field (finite and in range); the message names the field. */
int knee_params_check(const KneeParams *p, char *err, size_t errLen);

typedef struct {
    double flexion;            /* rad, at the end of the step */
    double loadF[3], loadM[3]; /* external load, femur frame, about r */
    double aclF[3], aclM[3];   /* ACL load at the start of the step, idem */
    double aclK[36];           /* ACL stiffness at the start of the step */
} KneeInputs;

typedef struct {
    double r[3], R[9];    /* tibia pose, femur frame, R row-major */
    double q[5], qdot[5]; /* coordinates, velocities */
    /* Generalized force of the restraints plus damping (N, N·m), and the
     * same as a load on the tibia (femur frame, about r): F = R_F Q_d,
     * M = Q_ax a_x + Q_ay a_y, i.e. no moment along a_x x a_y = R_F Ry(ay) e_z
     * (the tibia's mediolateral axis, about which flexion is prescribed). */
    double restraintQ[5];
    double restraintF[3], restraintM[3];
    double contactForce; /* N, >= 0: the contact restraint's force */
    /* Ligament strands (0 with ligaments = 0): tension (N) and strain of
     * each, and their total force on the tibia and its moment about r
     * (femur frame; the moment includes the component along the flexion
     * axis, which restraintM leaves out). */
    double ligamentForce[KNEE_N_LIGAMENTS], ligamentStrain[KNEE_N_LIGAMENTS];
    double ligamentsF[3], ligamentsM[3];
    double energy;  /* J: kinetic + restraints' elastic energy */
    int iterations; /* Newton iterations of the last step (all substeps) */
} KneeOutputs;

typedef struct KneeModel KneeModel;

/* At rest in the reference pose (q = 0, qdot = 0) at in->flexion; NULL on
 * failure. */
KneeModel *knee_model_create(const KneeParams *p, const KneeInputs *in, char *err, size_t errLen);
void knee_model_free(KneeModel *m);
/* Advances by h > 0 to the inputs `in` (flexion reached at the end). */
int knee_model_step(KneeModel *m, const KneeInputs *in, double h, char *err, size_t errLen);
const KneeOutputs *knee_model_outputs(const KneeModel *m);

/* The dynamic state: q[5], qdot[5], flexion at the last communication point,
 * and the Newton iterations of the last step (an output, so that a restored
 * model reads exactly as the saved one).  set_state checks it (finite,
 * flexion in range, iterations a whole number >= 0), recomputes the outputs
 * and leaves the model unchanged on failure. */
void knee_model_get_state(const KneeModel *m, double s[KNEE_STATE_DOUBLES]);
int knee_model_set_state(KneeModel *m, const double s[KNEE_STATE_DOUBLES], char *err, size_t errLen);

/* ---- The model's pieces, for tests and couplings (no checks) ---- */

/* Pose of the tibia at flexion phi and coordinates q. */
void knee_pose(const KneeParams *p, double flexion, const double q[5], double r[3], double R[9]);
/* Q = J^T (F, M) of a load on the tibia (femur frame, about r). */
void knee_generalized_force(const KneeParams *p, double flexion, const double q[5], const double F[3],
                            const double M[3], double Q[5]);
/* The restraint law f(u); *dfdu and *energy if not NULL. */
double knee_restraint_law(const KneeRestraint *r, double u, double *dfdu, double *energy);
/* The strand law: tension f (N) of a strand of the given stiffness (N per
 * unit strain), slack length l0 (m) and transition strain at length l (m);
 * *dfdl (N/m) and *energy (J) if not NULL. */
double knee_strand_law(double stiffness, double slackLength, double transitionStrain, double length, double *dfdl,
                       double *energy);
/* The constant 5x5 mass matrix, row-major. */
void knee_mass_matrix(const KneeParams *p, double M[25]);
/* Total generalized force (restraints, damping, load, ACL with its stiffness
 * correction about the pose (r0, R0)) at (flexion, q, qdot), and, if dQdq is
 * not NULL, its analytic Jacobian dQ/dq (row-major, with phi and qdot held)
 * as used by Newton's method. */
void knee_forces(const KneeParams *p, const KneeInputs *in, const double r0[3], const double R0[9], double flexion,
                 const double q[5], const double qdot[5], double Q[5], double dQdq[25]);

#endif
