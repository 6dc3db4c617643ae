"""The variable table of the knee FMU (ACLKnee), the model the ACL FMU is
coupled to; see variables.py for the record format and generate.py for what
is generated from it.  The core is fmu_src/knee (knee_model.h documents the
model, its frames and signs); the starts below are the FMU's defaults and
equal knee_params_default (checked by tests/c/test_knee_table.c).
"""

import math
import re
from pathlib import Path

from variables import LOG_CATEGORIES, UNITS, Var, _out, _param  # noqa: F401 (shared)

MODEL_NAME = "ACLKnee"
MODEL_IDENTIFIER = "ACLKnee"
DESCRIPTION = (
    "Rigid tibia in a six-degree-of-freedom knee with the femur fixed: flexion "
    "prescribed, the other five coordinates dynamic, passive restraints other than "
    "the ACL as nonlinear springs and dampers; the ACL load is an input."
)
VERSION = "0.1.0"
ENUMERATIONS = {}

C_PREFIX = "KNEE"
C_HEADER = "knee_variables.h"
C_CORE_HEADER = "knee_model.h"
C_STRUCTS = {"parameter": "KneeParams", "input": "KneeInputs", "output": "KneeOutputs"}
DIRECTIONAL_DERIVATIVES = False
USES_SPECIMEN = False

DEG = math.pi / 180.0
MM = 1e-3

# Rajagopal et al. 2016 coupled internal rotation at 0, 10, ..., 120 deg of
# flexion (as in the PROM of data/specimens/human_lenhart2015).
COUPLED_ROTATION_DEG = [
    0.0,
    3.406864,
    6.268101,
    8.629776,
    10.537840,
    12.038244,
    13.177055,
    14.000224,
    14.553816,
    14.883725,
    15.036017,
    15.056643,
    14.991670,
]

# (name, what it is, slack, toe, stiffness) in the order of KneeRestraintId,
# in SI units (m, N/m; rad, N.m/rad).  Sources and reasons: docs/coupling.md,
# "Coupling with a knee model".
RESTRAINTS = [
    (
        "pcl",
        "posterior cruciate: resists posterior translation (coordinates[1] < 0)",
        1 * MM,
        2 * MM,
        100e3,
    ),
    (
        "anteriorSecondary",
        "capsule, medial collateral, menisci: resist anterior translation",
        2 * MM,
        6 * MM,
        12e3,
    ),
    (
        "contact",
        "tibiofemoral contact: resists the tibia moving up into the femur",
        0.0,
        0.5 * MM,
        2000e3,
    ),
    ("distraction", "collaterals and capsule: resist distraction", 0.0, 1 * MM, 200e3),
    ("medial", "eminence and collaterals: resist medial translation", 1 * MM, 1 * MM, 100e3),
    ("lateral", "eminence and collaterals: resist lateral translation", 1 * MM, 1 * MM, 100e3),
    ("lcl", "lateral collateral: resists varus", 2 * DEG, 3 * DEG, 10 / DEG),
    ("mcl", "medial collateral: resists valgus", 2 * DEG, 3 * DEG, 10 / DEG),
    ("internalCapsule", "capsule: resists internal rotation", 5 * DEG, 10 * DEG, 0.5 / DEG),
    ("externalCapsule", "capsule: resists external rotation", 5 * DEG, 10 * DEG, 0.5 / DEG),
]

# The ligament strands of fmu_src/knee/knee_ligaments.h (generated from OpenSim
# JAM's lenhart2015 by data/scripts/make_knee_ligaments.py): their count and
# names, for the per-strand outputs.
_LIGAMENTS_C = Path(__file__).resolve().parents[1] / "fmu_src" / "knee" / "knee_ligaments.c"
LIGAMENT_NAMES = re.findall(r'^\s*\{"(\w+)",', _LIGAMENTS_C.read_text(), re.M)
N_LIGAMENTS = len(LIGAMENT_NAMES)

_ROTATIONAL = {"lcl", "mcl", "internalCapsule", "externalCapsule"}

# The inputs' accepted ranges are listed once, in C: the KNEE_*_MIN/MAX lines
# of fmu_src/knee/knee_model.h (with the reasons for them), which the core
# checks; here they become min and max of the inputs in both model
# descriptions and in the generated table the FMI layer checks a set against.
_MODEL_H = Path(__file__).resolve().parents[1] / "fmu_src" / "knee" / "knee_model.h"
INPUT_LIMITS = {
    name: float(value)
    for name, value in re.findall(
        r"^#define (KNEE_\w+_M(?:IN|AX))\s+\(?([-+0-9.eE]+)\)?", _MODEL_H.read_text(), re.M
    )
}


def _input_range(bound: str) -> dict:
    """min, max and the range text of an input bounded by KNEE_<bound>_MIN
    and _MAX, or by +-KNEE_<bound>_MAX when there is no _MIN."""
    hi = INPUT_LIMITS[f"KNEE_{bound}_MAX"]
    lo = INPUT_LIMITS.get(f"KNEE_{bound}_MIN", -hi)
    return {"min": lo, "max": hi, "range": f"[{lo:g}, {hi:g}]"}


def _restraint_params():
    out = []
    for i, (name, what, slack, toe, k) in enumerate(RESTRAINTS):
        lin, stiff = ("1", "N.m/rad") if name in _ROTATIONAL else ("m", "N/m")
        out += [
            _param(
                f"{name}.slack",
                "Real",
                slack,
                lin,
                f"Slack of the {what}",
                core=f"restraint[{i}].slack",
            ),
            _param(
                f"{name}.toe",
                "Real",
                toe,
                lin,
                f"Toe length of the {what}",
                core=f"restraint[{i}].toe",
            ),
            _param(
                f"{name}.stiffness",
                "Real",
                k,
                stiff,
                f"Stiffness past the toe of the {what}",
                core=f"restraint[{i}].stiffness",
            ),
        ]
    return out


UNITS = dict(
    UNITS,
    **{
        "N.m/rad": {"kg": 1, "m": 2, "s": -2},
        "N.m.s/rad": {"kg": 1, "m": 2, "s": -1},
        "kg.m2": {"kg": 1, "m": 2},
    },
)

COORDINATES = (
    "coordinates of the tibia about the reference pose of the flexion, reference "
    "tibia frame: 1 anterior translation (drawer, m), 2 superior translation (m), "
    "3 lateral translation (m), 4 rotation about the anterior axis (varus +, rad), "
    "5 internal rotation (rad)"
)

VARIABLES = [
    Var("time", "independent", "continuous", "Real", None, "s", "Simulation time"),
    # Inputs: flexion reached at the end of the next doStep, loads held over it.
    Var(
        "flexion",
        "input",
        "continuous",
        "Real",
        0.0,
        "1",
        "Knee flexion (rad, positive = flexion), prescribed",
        core="flexion",
        **_input_range("FLEXION"),
    ),
    Var(
        "load.F",
        "input",
        "continuous",
        "Real",
        [0.0] * 3,
        "N",
        "External force on the tibia, femur frame",
        shape=(3,),
        core="loadF",
        **_input_range("LOAD_F"),
    ),
    Var(
        "load.M",
        "input",
        "continuous",
        "Real",
        [0.0] * 3,
        "N.m",
        "External moment on the tibia about the tibia frame origin, femur frame",
        shape=(3,),
        core="loadM",
        **_input_range("LOAD_M"),
    ),
    Var(
        "acl.F",
        "input",
        "continuous",
        "Real",
        [0.0] * 3,
        "N",
        "Force of the ACL on the tibia (the ACL FMU's tibia.F), femur frame",
        shape=(3,),
        core="aclF",
        **_input_range("ACL_F"),
    ),
    Var(
        "acl.M",
        "input",
        "continuous",
        "Real",
        [0.0] * 3,
        "N.m",
        "Moment of the ACL on the tibia about the tibia frame origin (the ACL FMU's tibia.M), "
        "femur frame",
        shape=(3,),
        core="aclM",
        **_input_range("ACL_M"),
    ),
    Var(
        "acl.K",
        "input",
        "continuous",
        "Real",
        [0.0] * 36,
        None,
        "ACL stiffness at the pose of the step's start, K = -d(F, M)/d(dr, dtheta) "
        "(N/m, N, N.m/rad blocks; 0: plain coupling)",
        shape=(6, 6),
        core="aclK",
        **_input_range("ACL_K"),
    ),
    # Parameters.
    _param("mass", "Real", 3.5, "kg", "Mass of the shank"),
    _param("com", "Real", [0.0, -0.186, 0.0], "m", "Centre of mass, tibia frame", shape=(3,)),
    _param(
        "inertia",
        "Real",
        [0.0591, 0.006, 0.0591],
        "kg.m2",
        "Central moments of inertia about the tibia axes",
        shape=(3,),
    ),
    _param(
        "coupledRotation",
        "Real",
        [d * DEG for d in COUPLED_ROTATION_DEG],
        "1",
        "Internal rotation (rad) of the reference pose at flexion 0, 10, ..., 120 deg",
        shape=(13,),
    ),
    *_restraint_params(),
    _param(
        "referenceOffset",
        "Real",
        [0.0] * 3,
        "m",
        "Origin of the tibia frame in the reference pose, femur frame (r0: r = r0 + R_F d)",
        shape=(3,),
    ),
    _param(
        "referenceAdduction",
        "Real",
        0.0,
        "1",
        "Adduction (rad) of the reference pose: R_F = Rz(-flexion) Rx(a0) Ry(coupled rotation)",
    ),
    _param("translationalDamping", "Real", 300.0, "N.s/m", "Damping of each translation"),
    _param("rotationalDamping", "Real", 2.0, "N.m.s/rad", "Damping of each free rotation"),
    _param("maxStep", "Real", 1e-4, "s", "Largest internal (backward Euler) step"),
    _param("tolerance", "Real", 1e-9, "1", "Newton tolerance relative to the force scale"),
    _param("maxIterations", "Integer", 50, None, "Newton iterations per internal step"),
    _param(
        "ligaments",
        "Integer",
        0,
        None,
        "1: the non-ACL ligaments of OpenSim JAM's lenhart2015 knee act as straight "
        "Blankevoort strands (PCL, MCL, LCL, popliteofibular, posterior capsule); 0: off",
    ),
    # Outputs.
    _out(
        "tibia.r",
        "m",
        "Origin of the tibia frame in the femur frame (the ACL FMU's tibia.r)",
        "r",
        shape=(3,),
    ),
    _out(
        "tibia.R",
        "1",
        "Rotation tibia frame -> femur frame (the ACL FMU's tibia.R)",
        "R",
        shape=(3, 3),
    ),
    _out("coordinates", None, "The " + COORDINATES, "q", shape=(5,)),
    _out("velocities", None, "Rates of the coordinates (m/s, rad/s)", "qdot", shape=(5,)),
    _out(
        "restraint.Q",
        None,
        "Generalized force of the passive restraints and damping on the coordinates (N, N.m)",
        "restraintQ",
        shape=(5,),
    ),
    _out(
        "restraint.F",
        "N",
        "Force of the passive restraints and damping on the tibia, femur frame",
        "restraintF",
        shape=(3,),
    ),
    _out(
        "restraint.M",
        "N.m",
        "Moment of the passive restraints and damping on the tibia about its origin, femur frame",
        "restraintM",
        shape=(3,),
    ),
    _out("contact.force", "N", "Tibiofemoral contact force (>= 0)", "contactForce"),
    _out(
        "ligament.force",
        "N",
        "Tension of each ligament strand (" + ", ".join(LIGAMENT_NAMES) + "; 0 with ligaments = 0)",
        "ligamentForce",
        shape=(N_LIGAMENTS,),
    ),
    _out(
        "ligament.strain",
        "1",
        "Strain of each ligament strand, (l - slack length) / slack length",
        "ligamentStrain",
        shape=(N_LIGAMENTS,),
    ),
    _out(
        "ligaments.F",
        "N",
        "Force of all ligament strands on the tibia, femur frame",
        "ligamentsF",
        shape=(3,),
    ),
    _out(
        "ligaments.M",
        "N.m",
        "Moment of all ligament strands on the tibia about its origin, femur frame",
        "ligamentsM",
        shape=(3,),
    ),
    _out("energy", "J", "Kinetic energy plus the restraints' elastic energy", "energy"),
    _out(
        "solver.iterations",
        None,
        "Newton iterations of the last step",
        "iterations",
        type_="Integer",
    ),
]


def documentation_html(spec, e):
    """The model-specific part of documentation/index.html (e: html.escape)."""
    return """<h2>Frames, units and signs</h2>
<ul>
<li>All values are SI (m, rad, N, N&middot;m, s, kg).</li>
<li>The femur frame is fixed: femur_distal_r of a right knee, x anterior, y superior,
z lateral. <code>tibia.r</code>, <code>tibia.R</code> are the tibia frame in it (a tibia
point p is at r + R p), the inputs of the ACL FMU.</li>
<li>Flexion is prescribed: the reference pose at flexion &phi; is
R<sub>F</sub> = Rz(&minus;&phi;) Rx(a<sub>0</sub>) Ry(&psi;(&phi;)), r<sub>F</sub> = r<sub>0</sub>,
&psi; interpolated in <code>coupledRotation</code>, a<sub>0</sub> = <code>referenceAdduction</code>,
r<sub>0</sub> = <code>referenceOffset</code>. The five coordinates are about it: r = r<sub>0</sub> + R<sub>F</sub> d,
R = R<sub>F</sub> Ry(a<sub>y</sub>) Rx(a<sub>x</sub>).</li>
<li>Loads (<code>load.*</code>, <code>acl.*</code>, <code>restraint.*</code>) are in the femur
frame, moments about the tibia frame origin; <code>acl.F</code>, <code>acl.M</code> are the
ACL FMU's <code>tibia.F</code>, <code>tibia.M</code>.</li>
<li><code>acl.K</code>: the ACL's stiffness at the pose of the step's start; over the step the
ACL load is (acl.F, acl.M) &minus; K (r &minus; r<sub>0</sub>, log(R R<sub>0</sub><sup>T</sup>)).
Zero (the default) is the plain zero-order-hold coupling.</li>
<li><code>ligaments</code> = 1: the non-ACL ligaments of OpenSim JAM's lenhart2015 knee
(PCL, MCL, LCL, popliteofibular ligament, posterior capsule; Lenhart et al. 2015) act as straight
strands with the Blankevoort 1991 law; JAM's wrapping surfaces are not modelled.</li>
<li>Each doStep integrates backward Euler in internal steps of at most
<code>maxStep</code>; a failed step returns Discard and keeps the state.</li>
</ul>"""
