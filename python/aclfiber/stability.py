"""Stability envelope of the ACLFiber FMU (``aclfiber stability``).

    doc = run_envelope("dist/ACLFiber_fmi2.fmu", quick=True, progress=print)
    write_outputs(doc, "results/stability")    # envelope.json, summary.md

Every case drives one FMU instance (FMI 2) from the 0 deg pose of the
default specimen's PROM through a few communication steps of length ``h``
to a target pose, then holds that pose for HOLD_STEPS steps, for each
solver.  The axes (one at a time from the default parameters unless said):

``stiffness x step``
    whole-ligament stiffness 1e2..1e8 N/m (set through stiffnessScale, so
    that fibers with a stiffness of their own follow) against communication steps
    1e-8..10 s (two steps of 5 deg of flexion, then the hold);
``damping``, ``mass``, ``bending``, ``resolution``
    damping 0..1e4 x default, total mass 1e-6..1 kg, bending stiffness
    0..1e3 x default, particlesPerFiber 2..1000 (h = 10 ms);
``increment``
    the whole pose increment in one step of 10 ms: anterior translation of
    the tibia 0.01..20 mm, flexion 0.1..60 deg;
``range``
    hyperextension to -15 deg and deep flexion to 160 deg (beyond the
    recorded 0..120 deg the flexion screw of the last recorded degree is
    continued);
``extreme``
    the tibia translated along the ligament until the most stretched fiber's
    insertions are 1.5 rest lengths apart (in five steps, and in one); moved
    (translated and rotated, 76 deg for the default specimen) to bring the
    tibial insertions closest to the femoral ones, every fiber's below 10 %
    of its rest length (fully crimped fibers); translated until one fiber's
    insertions coincide; and a 90 deg twist of the tibia about the
    ligament's axis, which makes the fibers cross.

Two more groups, quasistatic only, are a real knee's motion (issue 12: a
slack fiber's equilibrium must be found wherever a knee goes):

``trajectory``
    every trajectory of the specimen, sample by sample from its first pose,
    for both axial laws at particlesPerFiber 2..2560;
``random poses``
    poses drawn within the PROM envelope (:data:`PROM_FLEXION_DEG`,
    :data:`PROM_OFFSETS`, :func:`random_prom_poses`), each reached from the
    0 deg pose in RANDOM_STEPS steps along the screw joining them, for both
    axial laws at particlesPerFiber 2..2560 (fewer poses at the finer
    resolutions).

The last group combines the extremes:

``combined``
    a scrambled Sobol sample (seed COMBINED_SEED, COMBINED_SAMPLES points,
    QUICK["combined"] in --quick: the first of them) over every axis at once
    (:data:`COMBINED_AXES`): stiffness, communication step, damping, mass,
    bending stiffness, particlesPerFiber, the pose increment (flexion and
    anterior translation, in one step of h), inter-fiber viscosity,
    tolerance and maxIterations, each over its one-axis group's range, the
    same points for every solver.  The report counts its refusals
    (:data:`REFUSAL_KINDS`) and failures (:func:`failure_kind`) by kind and
    tabulates every sample.

The dynamic solvers run with ``maxStep`` = h, so that their own error or
energy control decides the internal step (backwardEuler: one step per
communication step).

A case **passes** when every step is either

* *solved*: status OK, every output finite, the solver's own accuracy test
  met (quasistatic and backwardEuler: ``solver.residual`` <= ``tolerance``;
  implicit and explicit: ``solver.errorEstimate`` <= 1), and during the hold
  (the tibia at rest, so no work is done on the ligament) the mechanical
  energy ``ligament.energy + ligament.kineticEnergy`` grows by no more than
  ENERGY_GROWTH of its largest value (dissipation may only lower it; the
  allowance is the quasistatic rounding, or the dynamic solvers' relTol); or
* *refused*: Discard or Error with a logged reason, the outputs after the
  refusal equal to those before (the state kept), and after a rollback
  (fmi2SetFMUstate to the state saved before the step, as a master does) a
  shorter step -- h/10, h/100, ... with the pose increment shortened alike,
  down to RETRY_DIVISIONS -- succeeds, unless the FMU refused the step as
  implausible (IMPLAUSIBLE: a tibial insertion faster than 100 m/s, which
  a shorter step with its pose increment shortened alike is too, or a force
  beyond the plausibility bound).  The case ends at the refusal.
  In the trajectory and random-pose groups a refusal fails the case (a
  knee's motion must be solved; no shorter step is tried).

Anything else fails the case: a failed initialization (every value of the
envelope is within the parameters' accepted ranges), a status OK with a
non-finite output or a missed tolerance, energy growth, a refusal without a
reason or with a changed state, or no shorter step that succeeds.

Every refused case is listed in the report (summary.md and envelope.json's
``summary``) with its parameters, the step refused (number, time, the pose
as 12 values and as knee_r coordinates) and the FMU's logged message; every
failed case likewise, with why it failed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from . import fmu as fmu_mod, stepping
from .jam import COORDINATES, knee_coordinates, knee_pose
from .records import machine_metadata
from .specimen import load_specimen
from .trajectory import load_trajectory, pose_to_vector, vector_to_pose

__all__ = [
    "Case",
    "make_cases",
    "random_prom_poses",
    "run_case",
    "run_envelope",
    "summarize",
    "summary_markdown",
    "combined_samples",
    "refusal_kind",
    "write_outputs",
    "SOLVERS",
    "GROUPS",
]

SOLVERS = ("quasistatic", "implicit", "explicit", "backwardEuler")
GROUPS = (
    "stiffness x step",
    "damping",
    "mass",
    "bending",
    "resolution",
    "increment",
    "range",
    "extreme",
    "trajectory",  # quasistatic only, as the next
    "random poses",
    "combined",
)
HOLD_STEPS = 2
DEFAULT_STEP = 0.01  # s, the communication step of the one-axis cases
RETRY_DIVISIONS = (10, 100, 1000, 10000, 100000, 1000000)
# The FMU's messages for a step refused as implausible before it is solved
# (docs/fmi-interface.md "Plausibility bounds"): a pose change faster than
# any knee moves, or outputs beyond the plausibility bounds.
IMPLAUSIBLE = ("m/s (at most", "beyond its plausibility bound")
# What a refusal was, from the FMU's message: the first kind whose phrase it
# holds (the budgets before the solver's own limits, as a message that gave
# up names the limit it met last).
REFUSAL_KINDS = (
    ("insertion speed beyond 100 m/s (implausible)", ("m/s (at most",)),
    ("output beyond its plausibility bound (implausible)", ("beyond its plausibility bound",)),
    ("work budget used up", ("work budget of the call used up",)),
    ("CPU-time guard", ("CPU-time guard",)),
    ("internal-step limit", ("internal steps of", "internal steps (the most")),
    ("solver gave up (halvings, rejections)", ("gave up",)),
    ("Newton did not converge", ("did not converge",)),
    ("fiber stretched beyond its bound", ("times its rest length",)),
)
ENERGY_GROWTH = {"quasistatic": 1e-9}  # of the largest mechanical energy; dynamic: relTol

STIFFNESS = (1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8)
STEPS = (1e-8, 1e-6, 1e-4, 1e-2, 1.0, 10.0)
DAMPING_FACTOR = (0.0, 1e-2, 1.0, 1e2, 1e4)
MASS = (1e-6, 1e-4, 1e-2, 1.0)
BENDING_FACTOR = (0.0, 1.0, 1e1, 1e2, 1e3)
KNOTS = (2, 3, 5, 20, 100, 300, 1000)
TRANSLATION_MM = (0.01, 0.1, 1.0, 5.0, 20.0)
FLEXION_DEG = (0.1, 1.0, 10.0, 30.0, 60.0)
AXIAL_LAWS = {1: "linear", 2: "blankevoort"}  # the FMU's axialLaw enumeration
TRAJECTORY_KNOTS = (2, 20, 80, 320, 1280, 2560)
# particlesPerFiber: random poses run (the first of one draw, so that the sets nest)
RANDOM_KNOTS = {2: 120, 20: 120, 80: 24, 320: 24, 1280: 12, 2560: 12}
RANDOM_STEPS = 5  # steps from the 0 deg pose to a random pose, along the screw
RANDOM_SEED = 12

# The PROM envelope of the random poses, in the knee_r coordinates of JAM's
# lenhart2015 joint (aclfiber.jam; femur_distal_r: x anterior, y superior,
# z lateral): flexion uniform in PROM_FLEXION_DEG (issue 12), each other
# coordinate that of the specimen's default trajectory at that flexion (held
# at its ends beyond the recorded 0..90 deg) plus a uniform offset within
# +-PROM_OFFSETS.  The offsets are the intact knee's passive laxity, plus a
# margin; a laxity (the total range of a test) read as +-half of it about the
# passive path, a rotation as measured from it:
#   knee_add_r (varus-valgus): 6.7 deg total at full extension in vivo
#     (Markolf, Graff-Radford, Amstutz 1978, J Bone Joint Surg Am 60:664);
#     JAM's anterior laxity runs (intact and ACL-deficient) deviate from its
#     passive flexion by -3.7..+0.9 deg -> +-5 deg;
#   knee_rot_r (internal-external): 12.1 deg internal, 10.1 deg external at
#     30 deg in intact cadaver knees (Komzak et al. 2013, The Knee 20:551);
#     JAM's runs -6.9..+3.7 deg -> +-15 deg;
#   knee_tx_r (anterior-posterior): total laxity 3.7 mm at extension, 5.5 mm
#     at 20 deg, 4.8 mm at 90 deg (Markolf 1978), 5.8 mm at 30 deg (Komzak
#     2013); JAM's 100 N drawer of the intact knee +3.6 / -2.5 mm -> +-6 mm
#     (the ACL-deficient drawer, +20 mm, is its own trajectory);
#   knee_ty_r, knee_tz_r (proximal-distal, medial-lateral): JAM's runs
#     deviate by -3.5..+0.8 and -2.0..+0.9 mm -> +-4 and +-3 mm.
# Within it no fiber is stretched beyond 1.4 rest lengths (1.35 in the 120
# drawn, 1.39 in 5000; the FMU refuses poses beyond 2): a refusal there is
# the solver's, not the pose's.  58 % of the fiber-poses drawn are slack.
PROM_FLEXION_DEG = (-5.0, 120.0)
PROM_OFFSETS = {
    "knee_add_r": math.radians(5.0),
    "knee_rot_r": math.radians(15.0),
    "knee_tx_r": 6e-3,
    "knee_ty_r": 4e-3,
    "knee_tz_r": 3e-3,
}

# The combined group: every axis at once, a scrambled Sobol sample (a net:
# the first 2^m points put one value of each axis in each of 2^m equal strata
# of its range, and the quick run's points are the first of the full run's),
# the same points for every solver.  Each axis spans its one-axis group's
# range (COMBINED_AXES: name, lowest, highest, scale); "log" is log-uniform,
# "int" log-uniform rounded to an integer, "zero+log" is 0 on the lowest
# ZERO_SHARE of the unit interval and log-uniform from the group's smallest
# non-zero value on the rest.  Inter-fiber viscosity has no group of its own:
# it spans the damping's factors; tolerance and maxIterations two decades and
# one about their defaults (1e-6 N, 100), where a solve can still converge in
# double precision at 1e8 N/m.  The pose increment (flexion, then anterior
# translation of the tibia) is reached in one communication step of h.
COMBINED_AXES = (
    ("stiffness_N_per_m", STIFFNESS[0], STIFFNESS[-1], "log"),
    ("step_s", STEPS[0], STEPS[-1], "log"),
    ("damping_factor", DAMPING_FACTOR[1], DAMPING_FACTOR[-1], "zero+log"),
    ("mass_kg", MASS[0], MASS[-1], "log"),
    ("bending_factor", BENDING_FACTOR[1], BENDING_FACTOR[-1], "zero+log"),
    ("knots", KNOTS[0], KNOTS[-1], "int"),
    ("flexion_deg", FLEXION_DEG[0], FLEXION_DEG[-1], "log"),
    ("translation_mm", TRANSLATION_MM[0], TRANSLATION_MM[-1], "log"),
    ("viscosity_factor", DAMPING_FACTOR[1], DAMPING_FACTOR[-1], "zero+log"),
    ("tolerance_N", 1e-8, 1e-4, "log"),
    ("max_iterations", 30, 300, "int"),
)
ZERO_SHARE = 1.0 / 8.0
COMBINED_SAMPLES = 128  # per solver in the full run (a power of 2)
COMBINED_SEED = 13

# --quick (make test): both ends of most axes, nothing in between; resolution
# up to 50 knots, the largest pose increments only, the trajectories at 2 and
# 20 knots and a few random poses at 20 (about a minute).
QUICK = {
    "stiffness": (1e2, 1e8),
    "steps": (1e-8, 1e-2, 10.0),
    "damping": (0.0, 1e4),
    "mass": (1e-6, 1.0),
    "bending": (0.0, 1e3),
    "knots": (2, 50),
    "translation": (20.0,),
    "flexion": (60.0,),
    "trajectory knots": (2, 20),
    "random knots": {20: 12},
    "combined": 4,
}


@dataclass
class Case:
    group: str
    name: str
    solver: str
    parameters: dict  # FMU parameters over the specimen's
    start: np.ndarray  # (12,) initial pose
    path: list  # target poses, one per communication step
    h: float
    values: dict = field(default_factory=dict)  # the axis values, for the tables
    refusal_fails: bool = False  # a knee's motion: a refused step fails the case

    def all_parameters(self) -> dict:
        p = {"solver": self.solver}
        if self.solver != "quasistatic":
            p["maxStep"] = min(self.h, 10.0)
        p.update(self.parameters)
        return p


# --------------------------------------------------------------------------
# Poses


def flexion_path(trajectory):
    """(flexion (k,), pose vectors (k, 12)) of the samples of a trajectory
    that flex beyond every sample before them, from its last sample at the
    starting flexion on (a trajectory may settle there first, as JAM's do):
    a path along which flexion is a coordinate."""
    f = np.asarray(trajectory.flexion_deg, dtype=float)
    keep = [int(np.flatnonzero(f <= f[0] + 1e-6)[-1])]
    for k in range(keep[0] + 1, len(f)):
        if f[k] > f[keep[-1]]:
            keep.append(k)
    return f[keep], trajectory.pose_vectors()[keep]


class Poses:
    """Poses of the tibia built from the specimen's PROM (its flexion_path)
    and from the ligament's geometry at its first pose (insertions and rest
    lengths as the FMU reports them there)."""

    def __init__(self, trajectory, insertions_femur, insertions_tibia, rest):
        self.flexion, self.vectors = flexion_path(trajectory)
        self.fem = np.asarray(insertions_femur)  # (N, 3) at the 0 deg pose
        self.tib = np.asarray(insertions_tibia)  # (N, 3) at the 0 deg pose
        self.rest = np.asarray(rest)  # (N,)
        self._knee = None  # knee_r coordinates of the flexion path, when asked for

    @property
    def zero(self) -> np.ndarray:
        return self.vectors[0].copy()

    def flexed(self, deg: float) -> np.ndarray:
        """The pose at ``deg`` of flexion: between recorded poses along the
        screw joining them; beyond the record along its end screw."""
        f, V = self.flexion, self.vectors
        k = int(np.clip(np.searchsorted(f, deg) - 1, 0, len(f) - 2))
        return _toward(V[k], V[k + 1], (deg - f[k]) / (f[k + 1] - f[k]))

    def translated(self, d) -> np.ndarray:
        v = self.zero
        v[:3] += d
        return v

    def axis(self) -> np.ndarray:
        """Unit vector from the tibial to the femoral insertions' centroid."""
        u = self.fem.mean(axis=0) - self.tib.mean(axis=0)
        return u / np.linalg.norm(u)

    def ratios(self, d) -> np.ndarray:
        """Insertion distance / rest length of every fiber after translating the tibia by d."""
        return np.linalg.norm(self.tib + d - self.fem, axis=1) / self.rest

    def along_axis_until(
        self, measure: Callable, target: float, lo: float, hi: float
    ) -> np.ndarray:
        """The translation s u (u the ligament axis) with s in [lo, hi] (m) at
        which measure(ratios) = target, by bisection; measure must decrease
        with s there."""
        u = self.axis()
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            if measure(self.ratios(mid * u)) > target:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi) * u

    def crimped(self) -> np.ndarray:
        """The pose (a rigid motion of the 0 deg pose) that brings the tibial
        insertions closest to the femoral ones: the mean of insertion
        distance / rest length minimized, from the weighted least-squares
        alignment (Kabsch, weights 1 / rest^2) by Nelder-Mead."""
        from scipy.optimize import minimize

        c = self.tib.mean(axis=0)
        w = 1.0 / self.rest**2
        a, b = self.tib - c, self.fem - c
        ca, cb = (w @ a) / w.sum(), (w @ b) / w.sum()
        U, _, Vt = np.linalg.svd(((b - cb) * w[:, None]).T @ (a - ca))
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
        R0 = U @ D @ Vt

        def motion(q):
            R = Rotation.from_rotvec(q[:3]).as_matrix()
            M = np.eye(4)
            M[:3, :3] = R
            M[:3, 3] = c + q[3:] - R @ c
            return M

        def mean_ratio(q):
            M = motion(q)
            return float(
                np.mean(
                    np.linalg.norm(self.tib @ M[:3, :3].T + M[:3, 3] - self.fem, axis=1) / self.rest
                )
            )

        q0 = np.concatenate([Rotation.from_matrix(R0).as_rotvec(), cb - R0 @ ca])
        q = minimize(
            mean_ratio,
            q0,
            method="Nelder-Mead",
            options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 20000},
        ).x
        return pose_to_vector(motion(q) @ vector_to_pose(self.zero))

    def in_envelope(self, deg: float, offsets) -> np.ndarray:
        """The pose at ``deg`` of flexion whose other knee_r coordinates
        (add, rot in rad; tx, ty, tz in m) are those of the flexion path at
        that flexion, held at the path's ends beyond it, plus ``offsets``."""
        if self._knee is None:
            q = np.array([knee_coordinates(v) for v in self.vectors])
            # the path's own flexion coordinate less its flexion label (0 for JAM's
            # trajectories), so that a specimen labelled otherwise stays on its path
            q[:, 0] -= np.radians(self.flexion)
            self._knee = q
        q = self._knee
        at = np.array([np.interp(deg, self.flexion, q[:, j]) for j in range(6)])
        at[0] += math.radians(deg)
        at[1:] += np.asarray(offsets, dtype=float)
        return pose_to_vector(knee_pose(*at))

    def twisted(self, deg: float) -> np.ndarray:
        """The 0 deg pose rotated by ``deg`` about the ligament axis through
        the tibial insertions' centroid."""
        u, c = self.axis(), self.tib.mean(axis=0)
        K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        Q = expm(math.radians(deg) * K)
        T = vector_to_pose(self.zero)
        R = Q @ T[:3, :3]
        r = Q @ (T[:3, 3] - c) + c
        return np.concatenate([r, R.ravel()])


def random_prom_poses(poses: Poses, n: int, seed: int = RANDOM_SEED) -> list:
    """n poses drawn uniformly within the PROM envelope (PROM_FLEXION_DEG,
    PROM_OFFSETS) about the flexion path of ``poses``; the first k of n are
    those of a draw of k."""
    rng = np.random.default_rng(seed)
    lo, hi = PROM_FLEXION_DEG
    half = np.array([PROM_OFFSETS[c] for c in COORDINATES[1:]])
    out = []
    for _ in range(n):
        deg, unit = rng.uniform(lo, hi), rng.uniform(-1.0, 1.0, 5)
        out.append(poses.in_envelope(deg, unit * half))
    return out


def knee_values(vector) -> dict:
    """The knee_r coordinates of a pose (FMU inputs) in degrees and millimetres."""
    q = knee_coordinates(vector)
    return {
        f"{name}_{'deg' if j < 3 else 'mm'}": float(np.degrees(v) if j < 3 else v * 1e3)
        for j, (name, v) in enumerate(zip(COORDINATES, q))
    }


def chord_clearance(fem, tib) -> float:
    """Smallest distance between two fibers' chords (segments femoral ->
    tibial insertion), m: 0 when they cross."""
    best = math.inf
    n = len(fem)
    for i in range(n):
        for j in range(i + 1, n):
            best = min(best, _segment_distance(fem[i], tib[i], fem[j], tib[j]))
    return best


def _segment_distance(p0, p1, q0, q1) -> float:
    # the closest points of the two segments, by minimizing over a fine grid
    # and refining: exact enough for a clearance report
    s = np.linspace(0.0, 1.0, 201)
    P = p0 + np.outer(s, p1 - p0)
    Q = q0 + np.outer(s, q1 - q0)
    d = np.linalg.norm(P[:, None, :] - Q[None, :, :], axis=2)
    return float(d.min())


# --------------------------------------------------------------------------
# Cases


def _toward(start, target, s):
    """The pose at fraction s of the rigid motion from start to target (along
    its screw): start exp(s log(start^-1 target)), the exponential and
    logarithm of SE(3) in closed form (scipy's expm and logm of the 4x4
    matrix give the same to rounding, at a hundred times the cost)."""
    a, b = vector_to_pose(start), vector_to_pose(target)
    d = np.linalg.solve(a, b)
    w = Rotation.from_matrix(d[:3, :3]).as_rotvec()
    v = np.linalg.solve(_translation_map(w), d[:3, 3])
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(s * w).as_matrix()
    m[:3, 3] = _translation_map(s * w) @ (s * v)
    return pose_to_vector(a @ m)


def _translation_map(w):
    """V with exp of the twist (rotation vector w, v) translating by V v:
    I + (1 - cos t) / t^2 [w] + (t - sin t) / t^3 [w]^2, t = |w|."""
    t = float(np.linalg.norm(w))
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if t < 1e-6:  # the series, to rounding
        return np.eye(3) + W / 2.0 + W @ W / 6.0
    return np.eye(3) + (1.0 - math.cos(t)) / t**2 * W + (t - math.sin(t)) / t**3 * (W @ W)


def _steps(start, target, n):
    """n poses from start to target, evenly along the screw joining them."""
    return [_toward(start, target, k / n) for k in range(1, n + 1)]


def combined_samples(n: int, seed: int = COMBINED_SEED) -> list[dict]:
    """n points (a power of 2) of the combined group: {axis: value} over
    COMBINED_AXES; the first k of n are those of a draw of k."""
    from scipy.stats import qmc

    m = int(round(math.log2(n)))
    if 2**m != n:
        raise ValueError(f"the combined sample needs a power of 2 points, not {n}")
    unit = qmc.Sobol(len(COMBINED_AXES), scramble=True, seed=seed).random_base2(m)
    out = []
    for u in unit:
        point = {}
        for (name, lo, hi, scale), x in zip(COMBINED_AXES, u):
            if scale == "zero+log":
                if x < ZERO_SHARE:
                    point[name] = 0.0
                    continue
                x = (x - ZERO_SHARE) / (1.0 - ZERO_SHARE)
            v = lo * (hi / lo) ** float(x)
            point[name] = int(round(v)) if scale == "int" else v
        out.append(point)
    return out


def _combined_case_parameters(point: dict, defaults: dict) -> dict:
    return {
        "stiffnessScale": point["stiffness_N_per_m"] / defaults["ligament_stiffness"],
        "damping": point["damping_factor"] * defaults["damping"],
        "mass": point["mass_kg"],
        "bendingStiffness": point["bending_factor"] * defaults["bendingStiffness"],
        "particlesPerFiber": point["knots"],
        "interFiberViscosity": point["viscosity_factor"] * defaults["interFiberViscosity"],
        "tolerance": point["tolerance_N"],
        "maxIterations": point["max_iterations"],
    }


def make_cases(
    poses: Poses, defaults: dict, quick: bool = False, solvers=SOLVERS, trajectories=None
) -> list:
    """The cases of the envelope (``defaults``: the FMU's start values of
    damping and bendingStiffness, and the ligament's stiffness in N/m at
    stiffnessScale 1; ``trajectories``: {name: (pose vectors (k, 12),
    communication step s)} of the trajectory group)."""
    q = QUICK if quick else {}
    zero = poses.zero
    flex = [poses.flexed(5.0), poses.flexed(10.0)]
    crimp = poses.crimped()
    cases = []

    def add(group, name, solver, params, path, h=DEFAULT_STEP, start=zero, fails=False, **values):
        cases.append(
            Case(group, name, solver, dict(params), np.asarray(start), list(path), h, values, fails)
        )

    for solver in solvers:
        for k in q.get("stiffness", STIFFNESS):
            for h in q.get("steps", STEPS):
                add(
                    "stiffness x step",
                    f"stiffness {k:g} N/m, h {h:g} s",
                    solver,
                    {"stiffnessScale": k / defaults["ligament_stiffness"]},
                    flex,
                    h,
                    stiffness_N_per_m=k,
                    step_s=h,
                )
        for c in q.get("damping", DAMPING_FACTOR):
            add(
                "damping",
                f"damping {c:g} x default",
                solver,
                {"damping": c * defaults["damping"]},
                flex,
                factor=c,
            )
        for mass in q.get("mass", MASS):
            add("mass", f"mass {mass:g} kg", solver, {"mass": mass}, flex, mass_kg=mass)
        for c in q.get("bending", BENDING_FACTOR):
            add(
                "bending",
                f"bending stiffness {c:g} x default",
                solver,
                {"bendingStiffness": c * defaults["bendingStiffness"]},
                flex,
                factor=c,
            )
        for m in q.get("knots", KNOTS):
            add(
                "resolution",
                f"particlesPerFiber {m}",
                solver,
                {"particlesPerFiber": m},
                flex,
                knots=m,
            )
        for mm in q.get("translation", TRANSLATION_MM):
            add(
                "increment",
                f"anterior translation {mm:g} mm in one step",
                solver,
                {},
                [poses.translated([mm * 1e-3, 0.0, 0.0])],
                translation_mm=mm,
            )
        for deg in q.get("flexion", FLEXION_DEG):
            add(
                "increment",
                f"flexion {deg:g} deg in one step",
                solver,
                {},
                [poses.flexed(deg)],
                flexion_deg=deg,
            )
        add(
            "range",
            "hyperextension to -15 deg",
            solver,
            {},
            [poses.flexed(-5.0 * k) for k in (1, 2, 3)],
            flexion_deg=-15.0,
        )
        add(
            "range",
            "deep flexion to 160 deg",
            solver,
            {},
            [poses.flexed(120.0 + 10.0 * k) for k in (1, 2, 3, 4)],
            start=poses.flexed(120.0),
            flexion_deg=160.0,
        )
        stretch = poses.along_axis_until(np.max, 1.5, -0.2, 0.0)
        add(
            "extreme",
            "stretch to 1.5 rest lengths in five steps",
            solver,
            {},
            _steps(zero, poses.translated(stretch), 5),
            max_ratio=1.5,
        )
        add(
            "extreme",
            "stretch to 1.5 rest lengths in one step",
            solver,
            {},
            [poses.translated(stretch)],
            max_ratio=1.5,
        )
        add(
            "extreme",
            "shortening below 10 % of the rest length (crimped)",
            solver,
            {},
            _steps(zero, crimp, 5),
            max_ratio=0.1,
        )
        i = int(np.argmin(np.linalg.norm(poses.tib - poses.fem, axis=1)))
        add(
            "extreme",
            f"insertions of fiber {i + 1} coincide",
            solver,
            {},
            _steps(zero, poses.translated(poses.fem[i] - poses.tib[i]), 5),
            fiber=i + 1,
        )
        add(
            "extreme",
            "twist of 90 deg about the ligament axis (fibers cross)",
            solver,
            {},
            [poses.twisted(30.0 * k) for k in (1, 2, 3)],
            twist_deg=90.0,
        )
    points = combined_samples(q.get("combined", COMBINED_SAMPLES))
    for solver in solvers:
        for j, point in enumerate(points):
            target = poses.flexed(point["flexion_deg"])
            target[0] += point["translation_mm"] * 1e-3
            add(
                "combined",
                f"combined {j + 1}: h {point['step_s']:.3g} s, flexion "
                f"{point['flexion_deg']:.3g} deg + {point['translation_mm']:.3g} mm anterior",
                solver,
                _combined_case_parameters(point, defaults),
                [target],
                point["step_s"],
                sample=j + 1,
                **point,
            )
    if "quasistatic" not in solvers:
        return cases
    for name, (vectors, h) in (trajectories or {}).items():
        for law, law_name in AXIAL_LAWS.items():
            for m in q.get("trajectory knots", TRAJECTORY_KNOTS):
                add(
                    "trajectory",
                    f"{name}, {law_name}, particlesPerFiber {m}",
                    "quasistatic",
                    {"axialLaw": law, "particlesPerFiber": m},
                    vectors[1:],
                    h,
                    start=vectors[0],
                    fails=True,
                    trajectory=name,
                    axial_law=law_name,
                    knots=m,
                )
    counts = q.get("random knots", RANDOM_KNOTS)
    drawn = random_prom_poses(poses, max(counts.values()))
    for law, law_name in AXIAL_LAWS.items():
        for m, n in counts.items():
            for j, target in enumerate(drawn[:n]):
                k = knee_values(target)
                add(
                    "random poses",
                    f"random pose {j + 1} (flexion {k['knee_flex_r_deg']:.1f} deg), "
                    f"{law_name}, particlesPerFiber {m}",
                    "quasistatic",
                    {"axialLaw": law, "particlesPerFiber": m},
                    _steps(zero, target, RANDOM_STEPS),
                    fails=True,
                    random_pose=j + 1,
                    axial_law=law_name,
                    knots=m,
                    knee=k,
                )
    return cases


# --------------------------------------------------------------------------
# One case


ENERGY = ["ligament.energy", "ligament.kineticEnergy"]  # outputs read after every step
CHECK = ["solver.residual", "solver.errorEstimate"]


def _step_ok(solver, params, check, values, h, n_fibers) -> str | None:
    """None when the solver met its accuracy test, else why not.  The
    backwardEuler residual may reach the rounding floor of its inertia term,
    16 eps max|x| m_knot / h_i^2 (h_i = h / solver.steps, max|x| from the
    shape points, 1 % added for knots off them), as the FMU documents."""
    residual, estimate = check
    if solver in ("quasistatic", "backwardEuler"):
        allowed = float(params.get("tolerance", 1e-6))
        knots = int(params.get("particlesPerFiber", 20))
        if solver == "backwardEuler" and knots > 2:
            m_knot = float(params.get("mass", 0.035)) / (n_fibers * (knots - 2))
            h_i = h / max(1, int(values["solver.steps"]))
            floor = 16 * np.finfo(float).eps * 1.01 * values["max_abs_x"] * m_knot / h_i**2
            allowed = max(allowed, floor)
        if not residual <= allowed:
            return f"solver.residual {residual:.3g} N > {allowed:g} N"
    elif not estimate <= 1.0:
        return f"solver.errorEstimate {estimate:.3g} > 1"
    return None


def run_case(fmu_dir, case: Case, base: dict) -> dict:
    """Run one case through the FMU extracted in ``fmu_dir``; its record."""
    params = dict(base)
    params.update(case.all_parameters())
    rec = {
        "group": case.group,
        "name": case.name,
        "solver": case.solver,
        "parameters": {k: v for k, v in case.all_parameters().items()},
        "values": case.values,
        "step_s": case.h,
        "steps": len(case.path) + HOLD_STEPS,
        "refusal_fails": case.refusal_fails,
        "outcome": None,
        "passed": False,
        "reason": None,
        "refused": False,  # the FMU refused the initialization or a step
        "message": None,  # its last logged message there
        "at": None,  # where the case ended short of its last step: see _where
        "completed_steps": 0,
        "internal_steps": 0,
        "max_energy_growth_J": 0.0,
        "retry_step_s": None,
        "cpu_s": None,
    }
    growth_allowed = ENERGY_GROWTH.get(case.solver, float(params.get("relTol", 1e-4)))
    poses = [np.asarray(case.start)] + list(case.path) + [case.path[-1]] * HOLD_STEPS
    # the step to point k starts where the steps before it ended (t summed step by step)
    t = [0.0]
    for _ in poses[2:]:
        t.append(t[-1] + case.h)
    schedule = stepping.Schedule(0.0, t, [case.h] * (len(poses) - 1))
    c0 = time.process_time()
    point = [0]  # the point being reached: 0 initialization, k the step to pose k

    def fail(why):
        rec["outcome"], rec["reason"] = "FAILED", why
        rec["at"] = _where(point[0], schedule, poses)
        rec["cpu_s"] = time.process_time() - c0
        return rec

    def refused_init(messages, error):
        rec["refused"], rec["message"] = True, _last(messages) or str(error)
        return fail(f"initialization failed: {rec['message']}")

    with fmu_mod.FMU(fmu_dir) as f:
        at_steps = f.output_names.index("solver.steps")
        shape = [i for i, n in enumerate(f.output_names) if ".shape[" in n]
        n_fibers = fmu_mod.fiber_count(f.md)
        saved = {}  # before each step: the state and the outputs
        energies = []

        def before_step(k):
            point[0] = k
            saved["state"] = f.get_state()
            saved["outputs"] = np.asarray(f.read_values(), dtype=float)
            # the log holds the last 200 messages only: the step's own from here
            f.messages.clear()

        def at_point(k, _):
            """The checks of a step that returned OK: why it fails the case, or None."""
            if k == 0:
                return None
            f.free_state(saved["state"])
            values = np.asarray(f.read_values(), dtype=float)
            rec["completed_steps"] = k
            rec["internal_steps"] += int(values[at_steps])
            if not np.all(np.isfinite(values)):
                bad = [n for n, v in zip(f.output_names, values) if not np.isfinite(v)]
                return f"step {k} returned OK with non-finite outputs: {bad[:5]}"
            seen = {
                "solver.steps": values[at_steps],
                "max_abs_x": float(np.max(np.abs(values[shape]))),
            }
            why = _step_ok(case.solver, params, f.read_reals(CHECK), seen, case.h, n_fibers)
            if why:
                return f"step {k} returned OK but {why}"
            energies.append(float(np.sum(f.read_reals(ENERGY))))
            if k > len(case.path):  # a hold step: no work is done on the ligament
                growth = energies[-1] - energies[-2]
                rec["max_energy_growth_J"] = max(rec["max_energy_growth_J"], growth)
                allowed = growth_allowed * max(energies) + 1e-15
                if growth > allowed:
                    return (
                        f"hold step {k}: the mechanical energy grew by {growth:.3g} J "
                        f"(allowed {allowed:.3g} J)"
                    )
            return None

        try:
            run = stepping.run(
                f, poses, schedule, params, read=None, before_step=before_step, at_point=at_point
            )
        except fmu_mod.FMUError as e:  # every value of the envelope is in the accepted ranges
            return refused_init(e.messages, e)
        e = run.error
        if e is not None and e.point == 0:
            return refused_init(e.error.messages, e.error)
        if e is not None and e.stage != "step":
            raise e.error
        if run.stopped:
            return fail(run.stopped)
        if e is not None:
            why = _refusal(f, e, saved, schedule, poses, rec, retry=not case.refusal_fails)
            if not why and case.refusal_fails:
                why = f"step {e.point} of a knee's motion refused ({rec['message']})"
            if why:
                return fail(why)
            rec["passed"] = True
            rec["at"] = _where(e.point, schedule, poses)
            rec["cpu_s"] = time.process_time() - c0
            return rec
        rec["outcome"], rec["passed"] = "solved", True
        rec["final_energy_J"] = energies[-1] if energies else None
        rec["cpu_s"] = time.process_time() - c0
    return rec


def _refusal(f, e, saved, schedule, poses, rec, retry=True) -> str | None:
    """The step to point e.point was refused: None when that is a refusal the
    envelope accepts (a logged reason, the outputs unchanged, and -- with
    ``retry`` -- a shorter step from the state saved before it succeeds),
    else why not.  Records the reason and the retried step in rec."""
    k, state = e.point, saved["state"]
    reason = _last(list(f.messages))
    after = np.asarray(f.read_values(), dtype=float)
    rec["outcome"], rec["reason"] = "refused", reason
    rec["refused"], rec["message"] = True, reason
    try:
        if not reason:
            return f"step {k} refused ({e.error.status}) without a logged reason"
        if not np.array_equal(saved["outputs"], after, equal_nan=True):
            return f"step {k} refused but the outputs changed"
        if not retry:
            return None
        if any(phrase in reason for phrase in IMPLAUSIBLE):
            rec["implausible"] = True  # no shorter step at the same speed can do better
            return None
        rec["retry_step_s"] = _retry(
            f, state, schedule.t[k - 1], schedule.h[k - 1], poses[k - 1], poses[k]
        )
    finally:
        f.free_state(state)
    if rec["retry_step_s"] is None:
        return (
            f"step {k} refused ({reason}) and no shorter step down to "
            f"h/{RETRY_DIVISIONS[-1]} succeeded"
        )
    return None


def _where(k, schedule, poses) -> dict:
    """Point k of a case (0: the initialization at the start pose; k >= 1: the
    step from t over h to pose k): its number, times, pose (the FMU's 12
    inputs) and that pose's knee_r coordinates (deg, mm)."""
    t, h = (schedule.start_time, 0.0) if k == 0 else (schedule.t[k - 1], schedule.h[k - 1])
    return {
        "step": k,
        "t_s": float(t),
        "h_s": float(h),
        "pose": [float(x) for x in poses[k]],
        "knee": knee_values(poses[k]),
    }


def _last(messages) -> str:
    msgs = [m.strip() for m in messages if m and m.strip()]
    return msgs[-1][:400] if msgs else ""


def _retry(f, state, t, h, start, target) -> float | None:
    """Roll back to ``state`` and try one shorter step toward ``target``; the
    first step length that succeeds, or None."""
    for div in RETRY_DIVISIONS:
        f.set_state(state)
        partial = _toward(start, target, 1.0 / div)
        try:
            f.set_inputs(partial)
            f.do_step(t, h / div)
            return h / div
        except fmu_mod.FMUError:
            continue
    return None


# --------------------------------------------------------------------------
# The envelope


def _geometry(fmu_dir, base, start):
    """Insertions (femoral, tibial), rest lengths and the ligament's stiffness
    (N/m, every fiber straight and taut: sum of EA / L0) at the start pose,
    from the FMU."""
    with fmu_mod.open_fmu(fmu_dir, parameters=base, inputs=start) as f:
        n = fmu_mod.fiber_count(f.md)
        names = (
            [f"fiber[{i}].shape[1,{j}]" for i in range(1, n + 1) for j in (1, 2, 3)]
            + [f"fiber[{i}].shape[11,{j}]" for i in range(1, n + 1) for j in (1, 2, 3)]
            + [f"fiber[{i}].length" for i in range(1, n + 1)]
            + [f"fiber[{i}].strain" for i in range(1, n + 1)]
            + [f"fiber[{i}].stiffness" for i in range(1, n + 1)]
        )
        v = f.read_reals(names)
    fem, tib = v[: 3 * n].reshape(n, 3), v[3 * n : 6 * n].reshape(n, 3)
    length, strain, ea = v[6 * n : 7 * n], v[7 * n : 8 * n], v[8 * n :]
    rest = length / (1.0 + strain)
    return fem, tib, rest, float(np.sum(ea / rest))


def run_envelope(
    fmu_path,
    specimen_dir=None,
    quick=False,
    progress: Callable | None = None,
    solvers=SOLVERS,
    groups=None,
) -> dict:
    """Run every case (of ``groups`` only, when given); the JSON-ready document."""
    from .build import default_specimen, repo_root
    from .prom import parameter_values, run_parameters

    unknown = set(groups or ()) - set(GROUPS)
    if unknown:
        raise ValueError(f"unknown groups {sorted(unknown)}; the groups: {', '.join(GROUPS)}")
    say = progress or (lambda text: None)
    specimen_dir = Path(specimen_dir or default_specimen())
    specimen = load_specimen(specimen_dir)
    trajectory = load_trajectory(specimen)
    w0 = time.perf_counter()
    with fmu_mod.extracted(fmu_path, "aclfiber_stability_") as fmu_dir:
        md = fmu_mod.read_description(fmu_dir)
        base = run_parameters(md, specimen, specimen_dir)
        values = parameter_values(md, specimen)
        defaults = {
            k: float(values[k]) for k in ("damping", "bendingStiffness", "interFiberViscosity")
        }
        fem, tib, rest, defaults["ligament_stiffness"] = _geometry(
            fmu_dir, base, flexion_path(trajectory)[1][0]
        )
        poses = Poses(trajectory, fem, tib, rest)
        trajectories = {}
        for name in specimen.trajectories or [trajectory.name]:
            tr = load_trajectory(specimen, name)
            times = tr.time_s
            h = float(np.mean(np.diff(times))) if times is not None else DEFAULT_STEP
            trajectories[tr.name] = (tr.pose_vectors(), h)
        cases = make_cases(poses, defaults, quick, solvers, trajectories)
        if groups:
            cases = [c for c in cases if c.group in groups]
        say(f"{len(cases)} cases ({'quick' if quick else 'full'}) on {specimen.name}")
        records = []
        for i, case in enumerate(cases, 1):
            r = run_case(fmu_dir, case, base)
            records.append(r)
            extra = f" ({r['reason'][:120]})" if r["reason"] else ""
            say(
                f"  [{i}/{len(cases)}] {case.solver:13s} {case.name}: {r['outcome']}"
                f"{'' if r['passed'] else ' <-- FAIL'}{extra if not r['passed'] or r['outcome'] != 'solved' else ''}"
                f" [{r['cpu_s']:.2f} s]"
            )
        twist = poses.twisted(90.0)
        T = vector_to_pose(twist) @ np.linalg.inv(vector_to_pose(poses.zero))
        tib_twisted = (T[:3, :3] @ tib.T).T + T[:3, 3]
        meta = machine_metadata(repo_root())
        meta.update(
            {
                "fmu": str(Path(fmu_path).resolve()),
                "specimen": specimen.name,
                "quick": bool(quick),
                "groups": sorted({c.group for c in cases}),
                "cases": len(records),
                "wall_s": time.perf_counter() - w0,
                "defaults": defaults,
                "hold_steps": HOLD_STEPS,
                "retry_divisions": list(RETRY_DIVISIONS),
                "random_steps": RANDOM_STEPS,
                "random_seed": RANDOM_SEED,
                "prom_envelope": {
                    "flexion_deg": list(PROM_FLEXION_DEG),
                    "offsets": {
                        c: math.degrees(v) if c in ("knee_add_r", "knee_rot_r") else v * 1e3
                        for c, v in PROM_OFFSETS.items()
                    },
                    "offset_units": "deg (knee_add_r, knee_rot_r), mm (translations)",
                },
                "energy_growth_allowed": {s: ENERGY_GROWTH.get(s, "relTol") for s in solvers},
                "geometry": {
                    "rest_length_m": rest.tolist(),
                    "insertion_ratio_at_0deg": (np.linalg.norm(tib - fem, axis=1) / rest).tolist(),
                    "chord_clearance_at_0deg_m": chord_clearance(fem, tib),
                    "chord_clearance_twisted_90deg_m": chord_clearance(fem, tib_twisted),
                },
            }
        )
        doc = {"format": "aclfiber-stability/1", "metadata": meta, "cases": records}
        doc["summary"] = summarize(doc)
        return doc


def refusal_kind(message) -> str:
    """The kind of a refusal (REFUSAL_KINDS) from the FMU's message; "other" if none."""
    for kind, phrases in REFUSAL_KINDS:
        if any(p in (message or "") for p in phrases):
            return kind
    return "other"


# Why a case failed, from its reason (run_case's wording), for the counts
FAILURE_KINDS = (
    ("returned OK with non-finite outputs", "non-finite outputs"),
    ("returned OK but", "returned OK, its accuracy test missed"),
    ("mechanical energy grew", "energy grew at rest"),
    ("refused but the outputs changed", "refused, the outputs changed"),
    ("without a logged reason", "refused without a reason"),
)


def failure_kind(r) -> str:
    """The kind of a failed case: a refused initialization or a refusal no
    shorter step got past, by the FMU's message; else by why it failed."""
    reason = r["reason"] or ""
    if reason.startswith("initialization failed"):
        return f"initialization refused: {refusal_kind(r['message'])}"
    if "no shorter step" in reason:
        return f"refused, no shorter step solved: {refusal_kind(r['message'])}"
    if "of a knee's motion refused" in reason:
        return f"knee's motion refused: {refusal_kind(r['message'])}"
    for phrase, kind in FAILURE_KINDS:
        if phrase in reason:
            return kind
    return "other"


def _listed(r) -> dict:
    """What the report says of a refused or failed case."""
    return {
        "group": r["group"],
        "name": r["name"],
        "parameters": r["parameters"],
        "values": r["values"],
        "kind": refusal_kind(r["message"]) if r.get("refused") else None,
        "failure": None if r["passed"] else failure_kind(r),
        "at": r["at"],
        "message": r["message"],
        "reason": r["reason"],
        "retry_step_s": r["retry_step_s"],
        "passed": r["passed"],
    }


def summarize(doc) -> dict:
    """Per solver: counts by outcome (and by group), every refused case (the
    FMU refused its initialization or a step: where, and the FMU's message),
    every failed case, and the largest communication step solved (not
    refused) against stiffness."""
    out = {}
    for solver in sorted({r["solver"] for r in doc["cases"]}, key=SOLVERS.index):
        rs = [r for r in doc["cases"] if r["solver"] == solver]
        largest = {}
        for r in rs:
            if r["group"] != "stiffness x step":
                continue
            k = r["values"]["stiffness_N_per_m"]
            if r["outcome"] == "solved":
                largest[k] = max(largest.get(k, 0.0), r["step_s"])
            else:
                largest.setdefault(k, 0.0)
        groups = {}
        for r in rs:
            g = groups.setdefault(r["group"], {"cases": 0, "solved": 0, "refused": 0, "failed": 0})
            g["cases"] += 1
            g["solved"] += r["outcome"] == "solved"
            g["refused"] += bool(r.get("refused"))
            g["failed"] += not r["passed"]
        refused_by_kind, failed_by_kind = {}, {}
        for r in rs:
            if r["group"] != "combined":
                continue
            if r.get("refused"):
                kind = refusal_kind(r["message"])
                refused_by_kind[kind] = refused_by_kind.get(kind, 0) + 1
            if not r["passed"]:
                kind = failure_kind(r)
                failed_by_kind[kind] = failed_by_kind.get(kind, 0) + 1
        out[solver] = {
            "cases": len(rs),
            "solved": sum(r["outcome"] == "solved" for r in rs),
            "groups": groups,
            "refused": [_listed(r) for r in rs if r.get("refused")],
            "failed": [_listed(r) for r in rs if not r["passed"]],
            "largest_solved_step_s_by_stiffness": {f"{k:g}": v for k, v in sorted(largest.items())},
            "combined_refused_by_kind": refused_by_kind,
            "combined_failed_by_kind": failed_by_kind,
        }
    return out


def _cell(text) -> str:
    """Text for a markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _parameters_text(parameters) -> str:
    return (
        ", ".join(
            f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
            for k, v in parameters.items()
            if k != "solver"
        )
        or "defaults"
    )


def _at_text(at) -> str:
    """Where a case stopped: the step, its time, and the pose in knee_r coordinates."""
    if at is None:
        return ""
    k = at["knee"]
    pose = (
        f"flexion {k['knee_flex_r_deg']:.2f}, add {k['knee_add_r_deg']:.2f}, "
        f"rot {k['knee_rot_r_deg']:.2f} deg; t ({k['knee_tx_r_mm']:.2f}, "
        f"{k['knee_ty_r_mm']:.2f}, {k['knee_tz_r_mm']:.2f}) mm"
    )
    if at["step"] == 0:
        return f"initialization at t {at['t_s']:g} s; {pose}"
    return f"step {at['step']} (t {at['t_s']:.6g} s, h {at['h_s']:g} s); {pose}"


def summary_markdown(doc) -> str:
    s, meta = doc["summary"], doc["metadata"]
    lines = [
        f"# Stability envelope ({'quick' if meta['quick'] else 'full'} run)",
        "",
        f"{meta['date']}, {meta['cpu_model']} ({meta['cpu_count']} CPUs); git "
        f"{str(meta['git_commit'])[:12]}{' (dirty)' if meta['git_dirty'] else ''}; "
        f"{meta['cases']} cases in {meta['wall_s']:.0f} s.",
        "",
        "| solver | cases | solved | refused | failed |",
        "|---|---|---|---|---|",
    ]
    for solver, e in s.items():
        lines.append(
            f"| {solver} | {e['cases']} | {e['solved']} | {len(e['refused'])} | "
            f"{len(e['failed'])} |"
        )
    solvers = list(s)
    groups = [g for g in GROUPS if any(g in e["groups"] for e in s.values())]
    lines += [
        "",
        "By group: cases (solved / refused / failed). Refused: the FMU refused the "
        "initialization or a step; such a case passes where the step then "
        "succeeded shorter, and fails in the trajectory and random-pose groups.",
        "",
        "| group | " + " | ".join(solvers) + " |",
        "|---" * (len(solvers) + 1) + "|",
    ]
    for group in groups:
        cells = []
        for solver in solvers:
            g = s[solver]["groups"].get(group)
            cells.append(
                f"{g['cases']} ({g['solved']} / {g['refused']} / {g['failed']})" if g else "-"
            )
        lines.append(f"| {group} | " + " | ".join(cells) + " |")
    ks = sorted({k for e in s.values() for k in e["largest_solved_step_s_by_stiffness"]}, key=float)
    if ks:
        lines += [
            "",
            "Largest communication step solved without refusal (s), against the "
            "whole-ligament stiffness (N/m); 0: every step tried was refused:",
            "",
            "| solver | " + " | ".join(ks) + " |",
            "|---" * (len(ks) + 1) + "|",
        ]
        for solver, e in s.items():
            row = e["largest_solved_step_s_by_stiffness"]
            lines.append(
                f"| {solver} | " + " | ".join(f"{row.get(k, float('nan')):g}" for k in ks) + " |"
            )
    lines += _combined_markdown(doc)
    for solver, e in s.items():
        if e["refused"]:
            lines += [
                "",
                f"Refused by {solver} ({len(e['refused'])}): the case, its parameters, "
                "where (the pose in knee_r coordinates), the FMU's message, the "
                "shorter step that then succeeded (failed cases: see below):",
                "",
                "| group | case | parameters | where | FMU's message | shorter step | case |",
                "|---|---|---|---|---|---|---|",
            ]
            for r in e["refused"]:
                retry = f"{r['retry_step_s']:g} s" if r["retry_step_s"] else "not tried"
                cells = (
                    r["group"],
                    r["name"],
                    _parameters_text(r["parameters"]),
                    _at_text(r["at"]),
                    r["message"],
                    retry,
                    "passed" if r["passed"] else "**FAILED**",
                )
                lines.append("| " + " | ".join(_cell(x) for x in cells) + " |")
        if e["failed"]:
            lines += ["", f"**FAILED** with {solver} ({len(e['failed'])}):", ""]
            lines += [
                f"- {r['group']}: {r['name']} ({_parameters_text(r['parameters'])}): "
                f"{r['reason']}" + (f" [{_at_text(r['at'])}]" if r["at"] else "")
                for r in e["failed"]
            ]
    return "\n".join(lines) + "\n"


_COMBINED_COLUMNS = (  # the combined cases' table: axis, heading, format
    ("stiffness_N_per_m", "stiffness (N/m)", "{:.3g}"),
    ("step_s", "h (s)", "{:.3g}"),
    ("flexion_deg", "flexion (deg)", "{:.3g}"),
    ("translation_mm", "anterior (mm)", "{:.3g}"),
    ("damping_factor", "damping (x default)", "{:.3g}"),
    ("mass_kg", "mass (kg)", "{:.3g}"),
    ("bending_factor", "bending (x default)", "{:.3g}"),
    ("knots", "particles", "{}"),
    ("viscosity_factor", "viscosity (x default)", "{:.3g}"),
    ("tolerance_N", "tolerance (N)", "{:.3g}"),
    ("max_iterations", "maxIterations", "{}"),
)


def _combined_markdown(doc) -> list:
    """The combined group's part of summary.md: counts per solver, the
    refusals by kind, and every sample with its axis values and outcome per
    solver (R: refused and solved shorter, I: refused as implausible, F:
    failed)."""
    s = doc["summary"]
    rs = [r for r in doc["cases"] if r["group"] == "combined"]
    if not rs:
        return []
    solvers = [x for x in s if any(r["solver"] == x for r in rs)]
    lines = [
        "",
        "Combined extremes: every axis at once, a scrambled Sobol sample "
        f"({len({r['values']['sample'] for r in rs})} points, the same for every solver):",
        "",
        "| solver | cases | solved | refused | failed |",
        "|---|---|---|---|---|",
    ]
    for x in solvers:
        g = s[x]["groups"]["combined"]
        lines.append(f"| {x} | {g['cases']} | {g['solved']} | {g['refused']} | {g['failed']} |")
    kinds = [k for k, _ in REFUSAL_KINDS] + ["other"]
    kinds = [k for k in kinds if any(k in s[x]["combined_refused_by_kind"] for x in solvers)]
    failures = sorted({k for x in solvers for k in s[x]["combined_failed_by_kind"]})
    for title, key, rows, cell in (
        (
            "Combined cases refused, by reason (from the FMU's message):",
            "combined_refused_by_kind",
            kinds,
            str,
        ),
        (
            "Combined cases **failed**, by reason (each listed below):",
            "combined_failed_by_kind",
            failures,
            _cell,
        ),
    ):
        if not rows:
            continue
        lines += [
            "",
            title,
            "",
            "| reason | " + " | ".join(solvers) + " |",
            "|---" * (len(solvers) + 1) + "|",
        ]
        for k in rows:
            counts = [str(s[x][key].get(k, 0)) for x in solvers]
            lines.append(f"| {cell(k)} | " + " | ".join(counts) + " |")
    outcome = {}
    for r in rs:
        mark = (
            "F"
            if not r["passed"]
            else "I"
            if r.get("implausible")
            else "R"
            if r["refused"]
            else "ok"
        )
        outcome[(r["values"]["sample"], r["solver"])] = mark
    samples = sorted({r["values"]["sample"]: r["values"] for r in rs}.items())
    lines += [
        "",
        "The combined samples and each solver's outcome (ok: solved; R: refused, "
        "then solved at a shorter step; I: refused as implausible; F: failed):",
        "",
        "| sample | "
        + " | ".join(h for _, h, _ in _COMBINED_COLUMNS)
        + " | "
        + " | ".join(solvers)
        + " |",
        "|---" * (len(_COMBINED_COLUMNS) + len(solvers) + 1) + "|",
    ]
    for j, v in samples:
        cells = [fmt.format(v[a]) for a, _, fmt in _COMBINED_COLUMNS]
        cells += [outcome.get((j, x), "-") for x in solvers]
        lines.append(f"| {j} | " + " | ".join(cells) + " |")
    return lines


def write_outputs(doc, out_dir) -> list:
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "envelope.json", out / "summary.md"]
    paths[0].write_text(json.dumps(doc, indent=1, allow_nan=False, default=float) + "\n")
    paths[1].write_text(summary_markdown(doc))
    return paths
