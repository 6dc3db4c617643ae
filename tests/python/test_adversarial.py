"""The adversarial cases of issue 13 that concern the work of a call and the
plausibility of what it returns, each in a child process with a timeout, so
that a hang or a runaway call fails the test instead of stalling CI:

* every call returns, solved or refused with a logged reason, within
  CPU_LIMIT_S of CPU: doStep(h = 1000) and other long steps of each dynamic
  solver, parameters at the ends of their accepted ranges (stiffness 1e12,
  damping 1e9, interFiberViscosity 1e9), and an initialization at tolerance
  1e-12 with maxIterations 100000 at 200 particles (before the work budget:
  146 s of CPU, 45 s, over 120 s and 370 s);
* a dynamic step whose pose change would move a tibial insertion faster
  than 100 m/s is refused before it is integrated (before: a step of 1e-15 s
  turning the tibia 1 deg returned OK with 2.4e13 N), and the same pose
  reached over a plausible step is then solved;
* a step whose forces would exceed the plausibility bound is refused with
  the outputs as they were;
* a warning logged during a step makes it return Warning;
* directional derivatives: NaN or infinite seeds are refused, and a refused
  call in initialization mode builds nothing (the FMU state stays as small);
* a number in a refusal reads back as the value given.

Without the FMUs the tests are skipped, unless ACL_REQUIRE_FMU is set.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fmus import SPECIMEN, run_child

CPU_LIMIT_S = 10.0  # of one call (issue 13)
TIMEOUT_S = 120  # of a whole child
OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3

# The child: instance of FMU `folder` (FMI `version`) with the parameters of
# the case, initialized at the first pose and stepped through the others;
# prints, as JSON, each call's status, its CPU time, the FMU's time after it
# and its log.
_CHILD = """
import json, sys, time
from ctypes import byref
sys.path.insert(0, sys.argv[3])
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import fmi3Boolean, fmi3Float64
from slave import Slave
version, folder, case = int(sys.argv[1]), sys.argv[2], json.loads(sys.argv[4])
md = read_model_description(folder)
types = {v.name: v.type for v in md.modelVariables}
s = Slave(version, md, folder)
NAMES = ["tibia.r[%d]" % i for i in (1, 2, 3)] + [
    "tibia.R[%d,%d]" % (i, j) for i in (1, 2, 3) for j in (1, 2, 3)]
def set_pose(p):
    if version == 2:
        s.fmu.setReal([s.v[n] for n in NAMES], p)
    else:
        s.fmu.setFloat64([s.v["tibia.r"]], p[:3])
        s.fmu.setFloat64([s.v["tibia.R"]], p[3:])
def call(f, *args):  # the FMI status the raw function f returns (fmpy raises above Warning)
    n = len(s.messages)
    c0 = time.process_time()
    try:
        st = int(f(s.fmu.component, *args))
    except FMICallException as e:
        st = e.status
    cpu = time.process_time() - c0
    return {"status": st, "cpu": cpu, "log": [m for _, m in s.messages[n:]]}
def do_step(component, t, h):
    if version == 2:
        return s.fmu.fmi2DoStep(component, t, h, 1)
    flags, last = [fmi3Boolean() for _ in range(3)], fmi3Float64()
    return s.fmu.fmi3DoStep(component, t, h, fmi3Boolean(True), *map(byref, flags), byref(last))
s.enter_init()
out = {"set": [], "steps": []}
for name, value in case["parameters"].items():
    if types[name] in ("Real", "Float64"):
        f, v = (s.fmu.setReal if version == 2 else s.fmu.setFloat64), value
    elif version == 2:
        f, v = s.fmu.setInteger, int(value)
    else:  # FMI 3: enumerations are Int64
        f, v = (s.fmu.setInt64 if types[name] == "Enumeration" else s.fmu.setInt32), int(value)
    out["set"].append(call(lambda _, *a: f(*a) or 0, [s.v[name]], [v]))
set_pose(case["poses"][0])
exit_init = s.fmu.fmi2ExitInitializationMode if version == 2 else s.fmu.fmi3ExitInitializationMode
out["init"] = call(exit_init)
if out["init"]["status"] <= 1:
    t = 0.0
    for pose, h in zip(case["poses"][1:], case["steps"]):
        set_pose(pose)
        r = call(do_step, t, h)
        if r["status"] <= 1:
            t += h
        r["time"] = s.time()
        out["steps"].append(r)
        if r["status"] > 2 or (r["status"] == 2 and version == 2):
            break
print(json.dumps(out))
"""

_TRAJECTORY = np.loadtxt(
    SPECIMEN / "trajectories" / "passive_flexion.csv", delimiter=",", skiprows=1
)


def _pose(row: int) -> list[float]:
    """The 12 pose inputs of passive_flexion's row (tibia.r, then tibia.R row-major)."""
    return [float(x) for x in _TRAJECTORY[row, 2:14]]


def _run(unzipped, version: int, parameters: dict, poses, steps) -> dict:
    case = {"parameters": parameters, "poses": poses, "steps": steps}
    here = Path(__file__).parent
    out = run_child(_CHILD, version, unzipped[version], here, json.dumps(case), timeout=TIMEOUT_S)
    return json.loads(out.strip().splitlines()[-1])


def _calls(out: dict) -> list[dict]:
    """The initialization and the steps, after every parameter was accepted."""
    assert all(c["status"] == OK for c in out["set"]), out["set"]
    return [out["init"], *out["steps"]]


IMPLICIT, EXPLICIT, BACKWARD_EULER = 2, 3, 4

BUDGET = "work budget of the call used up"

# (name, parameters, poses (rows of passive_flexion), communication steps,
# the phrase of the refusal that ends the case, None: every call solved).
# The specimen's fibers carry their own EA, so the whole-ligament stiffness
# 1e12 of the finding has no effect here: the stiffest is stiffnessScale 1e3.
BUDGET_CASES = [
    ("implicit, h = 1000 s", {"solver": IMPLICIT}, [0, 200], [1000.0], BUDGET),
    ("implicit, h = 10 s", {"solver": IMPLICIT}, [0, 200], [10.0], BUDGET),
    ("backwardEuler, h = 10 s", {"solver": BACKWARD_EULER}, [0, 200], [10.0], BUDGET),
    (
        "explicit, h = 1000 s",
        {"solver": EXPLICIT},
        [0, 200],
        [1000.0],
        "explicit solver: the communication step of 1000 s needs at least",
    ),
    (
        "implicit, stiffnessScale 1e3",
        {"solver": IMPLICIT, "stiffnessScale": 1e3},
        [0, 1],
        [0.01],
        None,
    ),
    ("implicit, damping 1e9 N s/m", {"solver": IMPLICIT, "damping": 1e9}, [0, 1], [0.01], BUDGET),
    (
        "implicit, interFiberViscosity 1e9 N s/m",
        {"solver": IMPLICIT, "interFiberViscosity": 1e9},
        [0, 1],
        [0.01],
        BUDGET,
    ),
    (
        "initialization at tolerance 1e-12, maxIterations 100000, 200 particles",
        {"tolerance": 1e-12, "maxIterations": 100000, "particlesPerFiber": 200},
        [100],
        [],
        BUDGET,
    ),
]


@pytest.mark.parametrize(
    "name, parameters, rows, steps, ends", BUDGET_CASES, ids=[c[0] for c in BUDGET_CASES]
)
def test_every_call_is_bounded(unzipped, name, parameters, rows, steps, ends):
    """Each call within CPU_LIMIT_S of CPU, solved or refused with the
    expected reason (a refused step keeps the FMU's time)."""
    out = _run(unzipped, 3, parameters, [_pose(r) for r in rows], steps)
    calls = _calls(out)
    for k, c in enumerate(calls):
        assert c["cpu"] <= CPU_LIMIT_S, f"call {k} took {c['cpu']:.1f} s of CPU: {c['log'][-3:]}"
    refused = [c for c in calls if c["status"] >= DISCARD]
    if ends is None:
        assert not refused and len(calls) == len(rows), [c["log"][-1:] for c in refused]
    else:
        assert len(refused) == 1 and refused[0] is calls[-1], [c["status"] for c in calls]
        assert any(ends in m for m in refused[0]["log"]), refused[0]["log"]
        if len(calls) > 1:
            assert calls[-1]["time"] == sum(steps[: len(calls) - 2]), calls[-1]


QUASISTATIC = 1


@pytest.mark.parametrize("solver", [QUASISTATIC, IMPLICIT, EXPLICIT, BACKWARD_EULER])
def test_extreme_step_sizes(unzipped, solver):
    """Steps of 1e-300, 1e-15, 1e-6 and 1e3 s at a held pose, then one of
    10 ms along the motion: each solved or refused with a reason within
    CPU_LIMIT_S, every solved step's time right (_calls, test_every_call_is_bounded),
    and the FMU still usable after them (the last step solved)."""
    hold = _pose(0)
    steps = [1e-300, 1e-15, 1e-6, 1e3, 0.01]
    out = _run(unzipped, 3, {"solver": solver}, [hold] * 5 + [_pose(1)], steps)
    t = 0.0
    for k, c in enumerate(_calls(out)[1:], start=1):
        assert c["cpu"] <= CPU_LIMIT_S, f"step {k} took {c['cpu']:.1f} s of CPU"
        if c["status"] >= DISCARD:
            assert c["log"], f"step {k} refused without a reason"
        else:
            t += steps[k - 1]
        assert c["time"] == t
    assert out["steps"][-1]["status"] == OK, out["steps"][-1]["log"]


def _turned(pose: list[float], deg: float) -> list[float]:
    """The pose with its rotation turned by deg about the femur's x axis."""
    a = math.radians(deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    R = rx @ np.asarray(pose[3:]).reshape(3, 3)
    return pose[:3] + [float(x) for x in R.ravel()]


@pytest.mark.parametrize("solver", [IMPLICIT, EXPLICIT, BACKWARD_EULER])
def test_pose_jump_refused_before_it_is_integrated(unzipped, solver):
    """doStep(1e-15 s) turning the tibia by 1 deg (an insertion speed of
    ~1e12 m/s) is refused with the speed named; then the same pose over
    10 ms (~0.07 m/s) is solved, from the same time."""
    start = _pose(0)
    turned = _turned(start, 1.0)
    out = _run(unzipped, 3, {"solver": solver}, [start, turned, turned], [1e-15, 0.01])
    jump, step = out["steps"]
    assert jump["status"] == DISCARD and jump["time"] == 0.0
    assert any("m/s (at most 100 m/s)" in m for m in jump["log"]), jump["log"]
    assert step["status"] == OK and step["time"] == 0.01, step["log"]


def test_implausible_force_refused(unzipped):
    """At stiffnessScale 1000 the 90 deg pose of passive_flexion (about 165 N
    of ACL force at scale 1) would take over 1e5 N: refused; a step to a pose
    with less force is solved after it."""
    out = _run(
        unzipped, 3, {"stiffnessScale": 1000.0}, [_pose(0), _pose(250), _pose(1)], [0.01, 0.01]
    )
    refused, solved = out["steps"]
    assert refused["status"] == DISCARD and refused["time"] == 0.0
    assert any("beyond its plausibility bound of 1e5 N" in m for m in refused["log"]), refused[
        "log"
    ]
    assert solved["status"] == OK, solved["log"]


def test_warning_logged_means_warning_returned(unzipped):
    """A rotation 1e-4 off orthonormal is repaired with a warning: doStep
    returns Warning, not OK."""
    pose = _pose(1)
    pose[3] *= 1.0 + 1e-4
    out = _run(unzipped, 3, {}, [_pose(0), pose], [0.01])
    step = out["steps"][0]
    assert any("replaced by the nearest rotation" in m for m in step["log"]), step["log"]
    assert step["status"] == WARNING


def test_parameter_value_printed_exactly(unzipped):
    """A tolerance one ulp below its accepted minimum 1e-12 is refused with
    the value printed so that it reads below the bound (with %g it would
    read 1e-12, the bound itself)."""
    below = float(np.nextafter(1e-12, 0.0))
    out = _run(unzipped, 3, {"tolerance": below}, [_pose(0)], [])
    refusals = [c for c in (*out["set"], out["init"]) if c["status"] == ERROR]
    assert refusals, out
    text = next(m for c in refusals for m in c["log"] if "tolerance =" in m)
    value = text.split("tolerance = ")[1].split()[0]
    assert float(value) < 1e-12, text


def _slave(unzipped, version: int):
    from fmpy import read_model_description

    from slave import Slave

    return Slave(version, read_model_description(str(unzipped[version])), unzipped[version])


def _derivative(s, unknown: str, known: str, seed: float):
    vu, vk = [s.v[unknown]], [s.v[known]]
    if s.version == 2:
        return s.fmu.getDirectionalDerivative(vu, vk, [seed])
    return s.fmu.getDirectionalDerivative(vu, vk, [seed, 0.0, 0.0], 3)  # FMI 3: whole arrays


def _state_size(s) -> int:
    state = s.get_state()
    size = len(s.serialize(state))
    (s.fmu.freeFMUstate if s.version == 2 else s.fmu.freeFMUState)(state)
    return size


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("seed", [math.nan, math.inf])
def test_non_finite_seed_refused(unzipped, version, seed):
    """A NaN or infinite seed is refused with Error and its name (before: NaN
    returned with OK); a finite seed then works."""
    from slave import status_of

    s = _slave(unzipped, version)
    try:
        s.enter_init()
        s.fmu.exitInitializationMode()
        r1 = "tibia.r[1]" if version == 2 else "tibia.r"
        f1 = "tibia.F[1]" if version == 2 else "tibia.F"
        assert status_of(_derivative, s, f1, r1, seed) == ERROR
        assert "not a finite number" in s.log()
        assert all(math.isfinite(x) for x in _derivative(s, f1, r1, 1.0))
    finally:
        s.close()


@pytest.mark.parametrize("version", [2, 3])
def test_refused_derivative_in_initialization_builds_nothing(unzipped, version):
    """In initialization mode, a directional derivative refused (the implicit
    solver provides none) leaves the FMU state as small as before it (before:
    it built the model, 342 -> 17 894 bytes); the initialization then works."""
    from slave import status_of

    s = _slave(unzipped, version)
    try:
        s.enter_init()
        if version == 2:
            s.fmu.setInteger([s.v["solver"]], [IMPLICIT])
        else:
            s.fmu.setInt64([s.v["solver"]], [IMPLICIT])
        before = _state_size(s)
        r1 = "tibia.r[1]" if version == 2 else "tibia.r"
        f1 = "tibia.F[1]" if version == 2 else "tibia.F"
        assert status_of(_derivative, s, f1, r1, 1.0) == ERROR
        assert "quasistatic solver only" in s.log()
        assert _state_size(s) == before
        s.fmu.exitInitializationMode()
    finally:
        s.close()
