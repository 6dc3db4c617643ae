"""The scenarios of ``aclfiber bench`` and one run of the FMU through one
(:func:`run_case`), compared with another run (:func:`compare`).

Scenarios, all on the default specimen (data/specimens/human_lenhart2015):

``prom-quasistatic``
    the specimen's PROM, 0..120 deg, 121 poses, one communication step of
    0.01 s per pose as ``aclfiber prom`` does.  An equilibrium path: only the
    ``quasistatic`` solver applies; reference: quasistatic at tolerance
    1e-11 N.
``prom-dynamic``
    the same poses driven dynamically at a clinical speed, 0 to 120 deg in
    1 s (communication step 1/120 s).  All four solvers; reference: the
    converged dynamic solution (``implicit``, relTol 1e-10, absTol 1e-13 m),
    checked by a run at relTol 1e-11 (its own uncertainty is the difference).
    The model bias -- what neglecting dynamics costs -- is the dynamic
    reference against the quasistatic path at the same poses.
``drawer-fast``
    from the 0 deg pose an anterior tibial translation of 5 mm in 10 ms (the
    tibia origin moved linearly along the femur +x axis), then held 10 ms;
    communication step 0.5 ms.  All four solvers; reference as prom-dynamic.

Each solver is swept over its accuracy parameter (the record's
``tolerance``): quasistatic ``tolerance`` (N), implicit and explicit
``relTol`` (absTol = relTol x 1e-3 m; ``maxStep`` = the communication step,
so that the error control alone decides the step), backwardEuler
``maxStep`` (s), from min(1e-2 s, communication step) down four decades.
A run whose step is refused (FMUError: Discard) is recorded with
``failed`` = true and the reason, at the CPU time it had spent.

Measurements per run: ``cpu_s``, the process CPU time spent in the FMU's
doStep calls of the stepping loop (time.process_time around each call: the
FMU's own work plus one ctypes call, not the get/set of outputs);
``init_cpu_s``, the same around initialization (the first pose's solve);
``wall_s``, time.perf_counter around the steps through fmpy (set pose,
doStep, read every output); ``steps`` = the sum of ``solver.steps`` over
the loop; ``iterations`` = the sum of ``solver.iterations`` over the loop,
``init_iterations`` that of the initialization; ``max_force_error_N`` = max over communication points and fibers
of |fiber force - reference|; ``max_position_error_m`` = max over
communication points, fibers and the 11 shape points of the distance to the
reference's point.  Dynamics are compared at the communication points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import fmu as fmu_mod, stepping

__all__ = [
    "BenchError",
    "Scenario",
    "Run",
    "SCENARIOS",
    "SOLVERS",
    "SCENARIO_SOLVERS",
    "TOLERANCE_PARAMETER",
    "TOLERANCE_UNIT",
    "make_scenario",
    "solver_parameters",
    "dynamic_reference_parameters",
    "sweep",
    "run_case",
    "compare",
    "peak_force",
]

SCENARIOS = ("prom-quasistatic", "prom-dynamic", "drawer-fast")
SOLVERS = ("quasistatic", "implicit", "explicit", "backwardEuler")
# The solvers swept in each scenario: the quasistatic PROM is an equilibrium
# path, which only the quasistatic solver computes.
SCENARIO_SOLVERS = {
    "prom-quasistatic": ("quasistatic",),
    "prom-dynamic": SOLVERS,
    "drawer-fast": SOLVERS,
}
# The FMU parameter each solver's sweep varies (the record's "tolerance").
TOLERANCE_PARAMETER = {
    "quasistatic": "tolerance",
    "implicit": "relTol",
    "explicit": "relTol",
    "backwardEuler": "maxStep",
}
TOLERANCE_UNIT = {"quasistatic": "N", "implicit": "1", "explicit": "1", "backwardEuler": "s"}
ABS_TOL_PER_REL_TOL = 1e-3  # m: absTol = relTol * 1e-3 m

PROM_STEP = 0.01  # s per pose, as aclfiber prom (prom.DEFAULT_STEP)
DYNAMIC_DURATION = 1.0  # s for 0..120 deg
DRAWER_TRANSLATION = 5e-3  # m along the femur +x axis
DRAWER_RAMP = 10e-3  # s
DRAWER_HOLD = 10e-3  # s
DRAWER_STEP = 0.5e-3  # s

QUASISTATIC_REFERENCE = {"solver": "quasistatic", "tolerance": 1e-11}
# The converged dynamic reference: implicit at (relTol, relTol of its check);
# absTol = relTol x 1e-3 m (1e-13 m at 1e-10).  --quick: a looser pair, the
# check by halving, which costs 1.4x rather than 3x the reference (steps go
# as relTol^-1/2 for the order-2 SDIRK).
DYNAMIC_REFERENCE = (1e-10, 1e-11)
QUICK_DYNAMIC_REFERENCE = (1e-7, 5e-8)

# Sweeps: the full run one point per decade, the quick run coarser; both
# span at least four decades for every solver.
_FULL = {
    "quasistatic": [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9],
    "relTol": [1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6],
    "maxStep_decades": [0, 1, 2, 3, 4],
}
_QUICK = {
    "quasistatic": [1e-3, 1e-5, 1e-7, 1e-9],
    "relTol": [1e-1, 1e-3, 1e-5],
    "maxStep_decades": [0, 2, 4],
}


class BenchError(ValueError):
    """The bench cannot run with what it was given (e.g. an FMU built for
    another fiber count); the CLI reports it as a usage error."""


# --------------------------------------------------------------------------
# Scenarios


@dataclass
class Scenario:
    name: str
    description: str
    times: np.ndarray  # (n,) communication points, s; times[0] = start
    poses: np.ndarray  # (n, 12) FMU inputs at the communication points
    solvers: tuple
    flexion_deg: np.ndarray | None = None

    @property
    def step(self) -> float:
        return float(self.times[1] - self.times[0])

    @property
    def points(self) -> int:
        return len(self.times)

    def info(self) -> dict:
        return {
            "description": self.description,
            "communication_step_s": self.step,
            "points": self.points,
            "duration_s": float(self.times[-1] - self.times[0]),
            "solvers": list(self.solvers),
        }


def make_scenario(name, trajectory, poses=None) -> Scenario:
    """One of SCENARIOS from the specimen's trajectory.  ``poses``: for the
    two PROM scenarios, the number of leading poses to keep (quick runs)."""
    vectors = trajectory.pose_vectors()
    flexion = np.asarray(trajectory.flexion_deg, dtype=float)
    if name in ("prom-quasistatic", "prom-dynamic"):
        n = len(vectors) if poses is None else min(int(poses), len(vectors))
        if name == "prom-quasistatic":
            h = PROM_STEP
            what = (
                f"quasistatic PROM, {flexion[0]:g}..{flexion[n - 1]:g} deg, {n} poses, "
                f"{h:g} s per pose"
            )
        else:
            span = float(flexion[-1] - flexion[0]) or 1.0
            h = DYNAMIC_DURATION / (len(vectors) - 1)  # 1/120 s: 120 deg in 1 s
            what = (
                f"PROM poses {flexion[0]:g}..{flexion[n - 1]:g} deg driven dynamically, "
                f"{span / DYNAMIC_DURATION:g} deg/s (communication step {h:.6g} s, {n} points)"
            )
        return Scenario(
            name,
            what,
            np.arange(n) * h,
            vectors[:n].copy(),
            SCENARIO_SOLVERS[name],
            flexion[:n].copy(),
        )
    if name == "drawer-fast":
        h = DRAWER_STEP
        n = int(round((DRAWER_RAMP + DRAWER_HOLD) / h)) + 1
        times = np.arange(n) * h
        base = vectors[0]
        out = np.repeat(base[None, :], n, axis=0)
        out[:, 0] = base[0] + DRAWER_TRANSLATION * np.minimum(times / DRAWER_RAMP, 1.0)
        what = (
            f"anterior tibial translation {DRAWER_TRANSLATION * 1e3:g} mm in "
            f"{DRAWER_RAMP * 1e3:g} ms from the {flexion[0]:g} deg pose (femur +x), held "
            f"{DRAWER_HOLD * 1e3:g} ms; communication step {h * 1e3:g} ms"
        )
        return Scenario(name, what, times, out, SCENARIO_SOLVERS[name], np.full(n, flexion[0]))
    raise BenchError(f"unknown scenario {name!r}; scenarios: {', '.join(SCENARIOS)}")


def solver_parameters(solver, tolerance, step):
    """The FMU parameters of one sweep point (``step``: communication step)."""
    if solver == "quasistatic":
        return {"solver": "quasistatic", "tolerance": float(tolerance)}
    if solver in ("implicit", "explicit"):
        return {
            "solver": solver,
            "relTol": float(tolerance),
            "absTol": float(tolerance) * ABS_TOL_PER_REL_TOL,
            "maxStep": float(step),
        }
    if solver == "backwardEuler":
        return {"solver": "backwardEuler", "maxStep": float(tolerance)}
    raise BenchError(f"unknown solver {solver!r}; solvers: {', '.join(SOLVERS)}")


def dynamic_reference_parameters(step, check=False, quick=False):
    """The implicit reference of a dynamic scenario (``check``: its check run)."""
    rel = (QUICK_DYNAMIC_REFERENCE if quick else DYNAMIC_REFERENCE)[1 if check else 0]
    return {
        "solver": "implicit",
        "relTol": rel,
        "absTol": rel * ABS_TOL_PER_REL_TOL,
        "maxStep": float(step),
    }


def sweep(solver, step, quick=False):
    """The values of the solver's TOLERANCE_PARAMETER, loosest first."""
    table = _QUICK if quick else _FULL
    if solver == "quasistatic":
        return list(table["quasistatic"])
    if solver in ("implicit", "explicit"):
        return list(table["relTol"])
    if solver == "backwardEuler":
        # From 1e-2 s, capped at the communication step, down four decades
        # (below 1e-6 s where the cap is below 1e-2 s, to keep four decades).
        h0 = min(1e-2, float(step))
        return [h0 * 10.0**-k for k in table["maxStep_decades"]]
    raise BenchError(f"unknown solver {solver!r}")


# --------------------------------------------------------------------------
# One run


@dataclass
class Run:
    """One run of the FMU through a scenario.  ``forces``: (points, fibers);
    ``shapes``: (points, fibers, 11, 3), None without geometry outputs; both
    cover the communication points reached (all of them unless failed)."""

    scenario: str
    solver: str
    tolerance: float | None
    parameters: dict
    particlesPerFiber: int
    cpu_s: float | None = None
    init_cpu_s: float | None = None
    wall_s: float | None = None
    steps: int = 0
    rejected_steps: int = 0
    iterations: int = 0  # solver.iterations summed over the doSteps
    init_iterations: int = 0  # solver.iterations of the initialization (the first pose)
    points: int = 0
    failed: bool = False
    failure: str | None = None
    forces: np.ndarray | None = None
    shapes: np.ndarray | None = None
    errors: dict = field(default_factory=dict)

    def record(self) -> dict:
        """The JSON record (errors from :func:`compare` against the reference)."""
        return {
            "scenario": self.scenario,
            "solver": self.solver,
            "tolerance_parameter": TOLERANCE_PARAMETER.get(self.solver),
            "tolerance": self.tolerance,
            "particlesPerFiber": self.particlesPerFiber,
            "cpu_s": self.cpu_s,
            "wall_s": self.wall_s,
            "init_cpu_s": self.init_cpu_s,
            "max_force_error_N": self.errors.get("max_force_error_N"),
            "max_position_error_m": self.errors.get("max_position_error_m"),
            "relative_force_error": self.errors.get("relative_force_error"),
            "steps": self.steps,
            "rejected_steps": self.rejected_steps,
            "iterations": self.iterations,
            "init_iterations": self.init_iterations,
            "points": self.points,
            "failed": self.failed,
            "failure": self.failure,
            "parameters": dict(self.parameters),
        }


class _Layout:
    """Where the outputs the bench reads are in FMU.read_values()."""

    def __init__(self, f, n_fibers):
        index = {name: i for i, name in enumerate(f.output_names)}
        self.force = np.array([index[f"fiber[{i}].force"] for i in range(1, n_fibers + 1)])
        self.shape = np.array(
            [
                [[index[f"fiber[{i}].shape[{k},{j}]"] for j in (1, 2, 3)] for k in range(1, 12)]
                for i in range(1, n_fibers + 1)
            ]
        )
        self.steps = index["solver.steps"]
        self.rejected = index["solver.rejectedSteps"]
        self.iterations = index["solver.iterations"]


def _problem(e):
    """The first line of an FMUError and the FMU's last log line."""
    text = str(e).split("\nFMU log:")[0]
    msgs = [m for m in getattr(e, "messages", []) if m.strip()]
    if msgs:
        text += " -- " + msgs[-1].strip()
    return text[:600]


def run_case(
    fmu_path,
    scenario: Scenario,
    parameters,
    base_parameters=None,
    solver=None,
    tolerance=None,
    budget_s=None,
    n_fibers=None,
    heartbeat=None,
    heartbeat_s=30.0,
) -> Run:
    """Run ``scenario`` once with ``parameters`` (over ``base_parameters``).

    Initialization solves the first communication point; then each point k
    is set and reached by doStep(t[k-1], t[k] - t[k-1]).  A Discard (or any
    FMUError) after the FMU is set up ends the run as failed; so does the
    stepping loop taking more than ``budget_s`` of CPU time (of this process,
    where the FMU runs: unlike wall time, not lengthened by a loaded machine).  ``heartbeat``:
    callable(text), told where a long run is every ``heartbeat_s`` seconds."""
    params = dict(base_parameters or {})
    params.update(parameters)
    solver = solver or str(params.get("solver", "quasistatic"))
    knots = int(params.get("particlesPerFiber", 20))
    geometry = str(params.get("geometryOutputs", True)).lower() not in ("false", "0", "no", "off")
    run = Run(scenario.name, solver, tolerance, dict(parameters), knots)
    n = scenario.points
    times = scenario.times
    clock = {}  # the stepping loop's start (after the initialization) and last heartbeat

    def at_point(k, v):
        a = np.asarray(v, dtype=float)
        forces[k] = a[lay.force]
        if shapes is not None:
            shapes[k] = a[lay.shape]
        now, cpu = time.perf_counter(), time.process_time()
        if k == 0:
            clock["start"] = clock["beat"] = now
            clock["cpu"] = cpu
            run.init_iterations = int(v[lay.iterations])
            return None
        run.steps += int(v[lay.steps])
        run.rejected_steps += int(v[lay.rejected])
        run.iterations += int(v[lay.iterations])
        if heartbeat is not None and now - clock["beat"] >= heartbeat_s:
            clock["beat"] = now
            heartbeat(
                f"    ... t = {times[k]:.4g} of {times[-1]:.4g} s after "
                f"{now - clock['start']:.0f} s, {run.steps} steps"
            )
        if budget_s is not None and cpu - clock["cpu"] > budget_s and k < n - 1:
            return (
                f"CPU-time budget of {budget_s:g} s exceeded at t = {times[k]:.6g} s "
                f"(point {k} of {n - 1})"
            )
        return None

    with fmu_mod.FMU(fmu_path) as f:
        nf = n_fibers or fmu_mod.fiber_count(f.md)
        lay = _Layout(f, nf)
        forces = np.empty((n, nf))
        shapes = np.empty((n, nf, 11, 3)) if geometry else None
        try:  # an unknown name or a value of the wrong type: ValueError, the caller's error
            steps = stepping.run(
                f, scenario.poses, stepping.Schedule.from_times(times), params, at_point=at_point
            )
        except fmu_mod.FMUError as e:  # a value the FMU refuses
            run.failed, run.failure = True, "parameters refused: " + _problem(e)
            return run
    e = steps.error
    if steps.points == 0:
        run.failed, run.failure = True, "initialization: " + _problem(e.error)
        return run
    run.init_cpu_s = steps.call_cpu_s[0]
    run.cpu_s = float(sum(steps.call_cpu_s[1:]))
    run.wall_s = float(sum(steps.wall_s[1:]))
    if e is not None or steps.stopped:
        run.failed = True
        run.failure = steps.stopped or (
            f"at t = {times[e.point]:.6g} s (point {e.point} of {n - 1}): {_problem(e.error)}"
        )
    run.points = steps.points
    run.forces = forces[: run.points]
    run.shapes = None if shapes is None else shapes[: run.points]
    return run


def compare(run: Run, ref: Run | None, peak_force=None) -> dict:
    """Largest differences of run against ref over their common points: force
    (N, over points and fibers), position (m, distance of the shape points),
    and the force difference relative to ``peak_force``.  None where either
    side has no data (a failed run, no geometry outputs)."""
    out = {"max_force_error_N": None, "max_position_error_m": None, "relative_force_error": None}
    if ref is None or run.forces is None or ref.forces is None or run.failed or ref.failed:
        return out
    n = min(len(run.forces), len(ref.forces))
    if n == 0:
        return out
    out["max_force_error_N"] = float(np.max(np.abs(run.forces[:n] - ref.forces[:n])))
    if run.shapes is not None and ref.shapes is not None:
        d = np.linalg.norm(run.shapes[:n] - ref.shapes[:n], axis=-1)
        out["max_position_error_m"] = float(np.max(d))
    if peak_force:
        out["relative_force_error"] = out["max_force_error_N"] / peak_force
    return out


def peak_force(run: Run | None):
    if run is None or run.forces is None or run.failed:
        return None
    return float(np.max(np.abs(run.forces)))
