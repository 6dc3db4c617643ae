"""The stability envelope (aclfiber stability) and the FMU's handling of
poses and steps at the extremes.

* `aclfiber stability --quick` through the CLI: every case of every solver
  passes (solved, or refused with a reason and solved with a shorter step;
  in the trajectory and random-pose groups, quasistatic only, solved), and
  envelope.json has the structure summary.md's tables are made from; every
  refused case is listed in both with where it stopped and the FMU's message.
* The combined group (every axis at once): the full run's Sobol sample and
  the quick run's cases put one value of each axis in each equal stratum
  of its range (checked from the values, on each axis alone), the FMU
  parameters are those of the sample, every case is solved or a listed
  refusal, counted by kind in summary.md.
* The report's listing and the poses of the new groups without the FMU: a
  refused and a failed case in summary.md; knee_coordinates against
  knee_pose; the screw interpolation against scipy's expm and logm; the
  random poses within the PROM envelope about the specimen's passive path.
* The cases are what they claim to be: the FMU's own fiber.chord at the
  stretch, crimp and coincidence poses against the rest lengths.
* Bad poses: tibia.R off a rotation by 1e-4 is replaced by the nearest
  rotation (compared with the polar factor from numpy's SVD) with a logged
  warning; beyond 1e-3, a reflection, or a pose that would stretch a fiber
  beyond twice its rest length: Discard with the reason, the outputs kept.
* ligament.kineticEnergy: 0 for quasistatic; with the explicit solver and
  no damping, kinetic + elastic energy is conserved at rest (to relTol).
"""

import json

import numpy as np
import pytest
from scipy.linalg import expm, logm

from fmus import FMU2, FMU3, SPECIMEN, require, run_cli

from aclfiber import (
    fmu as fmu_mod,  # noqa: E402
    stability,  # noqa: E402
)
from aclfiber.jam import COORDINATES, knee_coordinates, knee_pose  # noqa: E402
from aclfiber.prom import run_parameters  # noqa: E402
from aclfiber.trajectory import load_trajectory, pose_to_vector, vector_to_pose  # noqa: E402


@pytest.fixture(scope="module")
def envelope(tmp_path_factory):
    require(FMU2)
    out = tmp_path_factory.mktemp("stability")
    proc = run_cli("stability", "--quick", "--out", out, "--fmu", FMU2, timeout=900)
    doc = json.loads((out / "envelope.json").read_text())
    return out, doc, proc


def test_every_case_passes(envelope):
    _, doc, proc = envelope
    failed = [(r["solver"], r["name"], r["reason"]) for r in doc["cases"] if not r["passed"]]
    assert not failed, failed
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_structure(envelope):
    out, doc, _ = envelope
    assert doc["format"] == "aclfiber-stability/1"
    assert (out / "summary.md").read_text().startswith("# Stability envelope")
    assert set(doc["summary"]) == set(stability.SOLVERS)
    groups = {
        "stiffness x step",
        "damping",
        "mass",
        "bending",
        "resolution",
        "increment",
        "range",
        "extreme",
    }
    groups.add("combined")
    assert set(stability.GROUPS) == groups | {"trajectory", "random poses"}
    for solver in stability.SOLVERS:
        rs = [r for r in doc["cases"] if r["solver"] == solver]
        knee = {"trajectory", "random poses"} if solver == "quasistatic" else set()
        assert {r["group"] for r in rs} == groups | knee, solver
        for r in rs:
            assert r["outcome"] in ("solved", "refused"), r
            assert r["refusal_fails"] == (r["group"] in knee), r
            if r["outcome"] == "solved":
                assert r["completed_steps"] == r["steps"], r
                assert not r["refused"] and r["at"] is None, r
            else:
                assert r["reason"] and r["message"] and r["refused"], r
        e = doc["summary"][solver]
        assert e["solved"] + len(e["refused"]) == e["cases"]
        assert not e["failed"]
        assert sum(g["cases"] for g in e["groups"].values()) == e["cases"]
        assert set(e["largest_solved_step_s_by_stiffness"]) == {"100", "1e+08"}
    # the trajectory group: every trajectory of the specimen, both laws, 2 and 20 knots
    trajectories = [r["values"] for r in doc["cases"] if r["group"] == "trajectory"]
    assert {(v["trajectory"], v["axial_law"], v["knots"]) for v in trajectories} == {
        (t, law, m)
        for t in ("passive_flexion", "anterior_laxity", "anterior_laxity_acld")
        for law in ("linear", "blankevoort")
        for m in (2, 20)
    }
    random = [r for r in doc["cases"] if r["group"] == "random poses"]
    assert len(random) == 2 * stability.QUICK["random knots"][20]
    assert all(r["steps"] == stability.RANDOM_STEPS + stability.HOLD_STEPS for r in random)
    # the ends of the ranges are in the quick sweep
    values = [r["values"] for r in doc["cases"]]
    assert {v.get("step_s") for v in values} >= {1e-8, 10.0}
    assert {v.get("knots") for v in values} >= {2}
    assert {v.get("flexion_deg") for v in values} >= {-15.0, 160.0, 60.0}
    assert {v.get("translation_mm") for v in values} >= {20.0}


def test_refusals_were_retried(envelope):
    """A refusal was followed by a shorter step that succeeded, unless the FMU
    refused the step as implausible (a pose change faster than 100 m/s at the
    tibial insertion: the shorter step, its pose increment shortened alike,
    is as fast); both kinds occur in the quick sweep."""
    _, doc, _ = envelope
    refused = [r for r in doc["cases"] if r["outcome"] == "refused"]
    implausible = [r for r in refused if r.get("implausible")]
    assert len(implausible) < len(refused), (
        "the sweep should reach the explicit solver's step limit"
    )
    assert implausible, "the sweep's 1e-8 s steps of 5 deg should be refused as implausible"
    for r in refused:
        if r.get("implausible"):
            assert any(p in r["message"] for p in stability.IMPLAUSIBLE), r
            assert r["retry_step_s"] is None, r  # no shorter step tried
        else:
            assert r["retry_step_s"] is not None and r["retry_step_s"] < r["step_s"], r


def test_refused_cases_listed(envelope):
    """Every refused case is in the summary (JSON and markdown) with its
    parameters, the step (its time, pose and knee coordinates) and the FMU's
    message."""
    out, doc, _ = envelope
    md = (out / "summary.md").read_text()
    for solver, e in doc["summary"].items():
        cases = [r for r in doc["cases"] if r["solver"] == solver and r["refused"]]
        assert [x["name"] for x in e["refused"]] == [r["name"] for r in cases]
        for x, r in zip(e["refused"], cases):
            assert x["parameters"] == r["parameters"] and x["message"] == r["message"]
            at = x["at"]
            assert 1 <= at["step"] <= r["steps"] and len(at["pose"]) == 12
            assert at["t_s"] == pytest.approx((at["step"] - 1) * r["step_s"])
            assert set(at["knee"]) == {
                f"{c}_{'deg' if j < 3 else 'mm'}" for j, c in enumerate(COORDINATES)
            }
            rows = [
                line
                for line in md.splitlines()
                if f"| {r['name']} |" in line
                and r["message"][:60] in line
                and f"step {at['step']} " in line
            ]
            assert rows, (solver, r["name"])


# The combined group's axes as the issue and docs/stability.md state them
# (each one-axis group's range; inter-fiber viscosity over the damping's
# factors, tolerance 1e-8..1e-4 N, maxIterations 30..300): lowest, highest,
# scale (log-uniform; int: log-uniform rounded; zero: 0 on the lowest eighth
# of the unit interval, log-uniform above it).
AXES = {
    "stiffness_N_per_m": (1e2, 1e8, "log"),
    "step_s": (1e-8, 10.0, "log"),
    "damping_factor": (1e-2, 1e4, "zero"),
    "mass_kg": (1e-6, 1.0, "log"),
    "bending_factor": (1.0, 1e3, "zero"),
    "knots": (2, 1000, "int"),
    "flexion_deg": (0.1, 60.0, "log"),
    "translation_mm": (0.01, 20.0, "log"),
    "viscosity_factor": (1e-2, 1e4, "zero"),
    "tolerance_N": (1e-8, 1e-4, "log"),
    "max_iterations": (30, 300, "int"),
}


def _unit_interval(v, lo, hi, scale):
    """Where in the unit interval the value v of an axis came from: (a, b)."""

    def u(x):
        return float(np.clip(np.log(x / lo) / np.log(hi / lo), 0.0, 1.0))

    if scale == "zero":
        return (0.0, 0.125) if v == 0 else (0.125 + 0.875 * u(v),) * 2
    if scale == "int":
        assert v == int(v)
        return u(max(v - 0.5, lo)), u(v + 0.5)
    return (u(v),) * 2


def assert_stratified(points, sharp=False):
    """Each axis's values of n points: within its range, and one in each of n
    equal strata of its unit interval (the k lowest strata hold k points, each
    point's interval counted as below a boundary when it surely is, or might
    be); sharp: also n/8 zeros on the zero axes."""
    n = len(points)
    for axis, (lo, hi, scale) in AXES.items():
        values = [p[axis] for p in points]
        assert all(lo <= v <= hi or (scale == "zero" and v == 0) for v in values), axis
        spans = [_unit_interval(v, lo, hi, scale) for v in values]
        for k in range(1, n):
            surely = sum(b < k / n for _, b in spans)
            maybe = sum(a < k / n for a, _ in spans)
            assert surely <= k <= maybe, (axis, k, sorted(values))
        if sharp and scale == "zero":
            assert values.count(0.0) == n // 8, axis


def test_combined_sample_fills_every_range():
    """The full run's sample (and its first points, the quick run's) spreads
    every axis over its whole range, each axis on its own."""
    full = stability.combined_samples(stability.COMBINED_SAMPLES)
    assert stability.COMBINED_SAMPLES >= 64 and set(full[0]) == set(AXES)
    assert_stratified(full, sharp=True)
    quick = stability.QUICK["combined"]
    assert stability.combined_samples(quick) == full[:quick]
    assert_stratified(full[:quick])
    for k in (8, 16, 32):
        assert_stratified(full[:k])


def test_combined_group(envelope):
    """The quick run's combined cases: the same stratified sample for every
    solver, the FMU parameters those of the sample, every case solved or a
    listed refusal, the refusals counted by kind, every sample in
    summary.md's table."""
    out, doc, _ = envelope
    md = (out / "summary.md").read_text()
    defaults = doc["metadata"]["defaults"]
    n = stability.QUICK["combined"]
    samples = None
    for solver in stability.SOLVERS:
        rs = [r for r in doc["cases"] if r["solver"] == solver and r["group"] == "combined"]
        points = [{a: r["values"][a] for a in AXES} for r in rs]
        assert len(points) == n and (samples is None or points == samples), solver
        samples = points
        assert_stratified(points)
        for r, v in zip(rs, points):
            p = r["parameters"]
            assert p["stiffnessScale"] * defaults["ligament_stiffness"] == pytest.approx(
                v["stiffness_N_per_m"], rel=1e-12
            )
            assert p["damping"] == pytest.approx(v["damping_factor"] * defaults["damping"])
            assert p["interFiberViscosity"] == pytest.approx(
                v["viscosity_factor"] * defaults["interFiberViscosity"]
            )
            assert p["bendingStiffness"] == pytest.approx(
                v["bending_factor"] * defaults["bendingStiffness"]
            )
            assert (p["mass"], p["particlesPerFiber"], p["tolerance"], p["maxIterations"]) == (
                v["mass_kg"],
                v["knots"],
                v["tolerance_N"],
                v["max_iterations"],
            )
            assert r["step_s"] == v["step_s"] and r["steps"] == 1 + stability.HOLD_STEPS
            assert r["passed"] and (r["outcome"] == "solved") != r["refused"], r
        e = doc["summary"][solver]
        refused = [x for x in e["refused"] if x["group"] == "combined"]
        assert [x["name"] for x in refused] == [r["name"] for r in rs if r["refused"]]
        assert all(x["kind"] != "other" and x["failure"] is None for x in refused), refused
        by_kind = e["combined_refused_by_kind"]
        assert sum(by_kind.values()) == len(refused) == e["groups"]["combined"]["refused"]
        for kind, count in by_kind.items():
            assert count == sum(x["kind"] == kind for x in refused)
            row = next(line for line in md.splitlines() if line.startswith(f"| {kind} |"))
            cells = row.strip("|").split("|")[1:]
            assert int(cells[stability.SOLVERS.index(solver)]) == count, row
    for j, v in enumerate(samples, 1):
        assert any(
            line.startswith(f"| {j} | {v['stiffness_N_per_m']:.3g} | {v['step_s']:.3g} |")
            for line in md.splitlines()
        ), j
    assert "Combined extremes" in md


def test_refusal_kinds():
    """The FMU's refusal messages (as it words them, docs/fmi-interface.md)
    to their kinds."""
    kind = stability.refusal_kind
    assert kind("... at 120.5 m/s (at most 100 m/s): a pose jump") == (
        "insertion speed beyond 100 m/s (implausible)"
    )
    assert "work budget" in kind(
        "implicit solver: work budget of the call used up: 5000040 particle evaluations"
    )
    assert kind(
        "explicit solver: the communication step of 10 s needs at least 9.77e+05 "
        "internal steps of at most 1.02e-05 s"
    ) == ("internal-step limit")
    assert kind("Newton did not converge in 31 iterations (residual 1e-4 N)") == (
        "Newton did not converge"
    )
    assert kind("fiber[1].force would be 2e5, beyond its plausibility bound") == (
        "output beyond its plausibility bound (implausible)"
    )
    assert kind("something new") == "other"


def _record(group, name, **extra):
    at = {
        "step": 3,
        "t_s": 0.02,
        "h_s": 0.01,
        "pose": [0.0] * 12,
        "knee": {f"{c}_{'deg' if j < 3 else 'mm'}": 1.5 * j for j, c in enumerate(COORDINATES)},
    }
    r = {
        "group": group,
        "name": name,
        "solver": "quasistatic",
        "parameters": {"solver": "quasistatic", "axialLaw": 2, "particlesPerFiber": 2560},
        "values": {},
        "step_s": 0.01,
        "outcome": "refused",
        "passed": False,
        "refused": True,
        "message": "Newton did not converge in 100 iterations (residual 3e-06 N > 1e-06 N)",
        "reason": "step 3 of a knee's motion refused",
        "at": at,
        "retry_step_s": None,
    }
    r.update(extra)
    return r


def test_summary_lists_refusals_and_failures():
    """summary.md of a made-up document: the refused case's row (parameters,
    where, the message, the outcome) and the failure's line."""
    cases = [
        _record("trajectory", "passive_flexion, blankevoort, particlesPerFiber 2560"),
        _record("damping", "damping 1e4", passed=True, retry_step_s=1e-3, outcome="refused"),
        _record(
            "extreme",
            "stretch",
            refused=False,
            message=None,
            outcome="FAILED",
            reason="hold step 7: the mechanical energy grew",
        ),
    ]
    meta = {
        "quick": False,
        "date": "today",
        "cpu_model": "cpu",
        "cpu_count": 2,
        "git_commit": "0123456789abcdef",
        "git_dirty": False,
        "cases": 3,
        "wall_s": 1.0,
    }
    doc = {"metadata": meta, "cases": cases}
    doc["summary"] = stability.summarize(doc)
    e = doc["summary"]["quasistatic"]
    assert [r["name"] for r in e["refused"]] == [cases[0]["name"], cases[1]["name"]]
    assert [r["name"] for r in e["failed"]] == [cases[0]["name"], cases[2]["name"]]
    assert e["groups"]["trajectory"] == {"cases": 1, "solved": 0, "refused": 1, "failed": 1}
    md = stability.summary_markdown(doc)
    row = next(line for line in md.splitlines() if line.startswith("| trajectory | passive"))
    for text in (
        "axialLaw 2, particlesPerFiber 2560",
        "step 3 (t 0.02 s, h 0.01 s)",
        "flexion 0.00, add 1.50, rot 3.00 deg; t (4.50, 6.00, 7.50) mm",
        "Newton did not converge in 100 iterations",
        "**FAILED**",
    ):
        assert text in row, (text, row)
    assert "| 0.001 s | passed |" in md
    assert "- extreme: stretch (axialLaw 2, particlesPerFiber 2560): hold step 7" in md


# --------------------------------------------------------------------------
# The poses of the knee's-motion groups


def test_knee_coordinates_invert_knee_pose():
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = np.concatenate([rng.uniform(-3.0, 3.0, 3), rng.normal(0.0, 0.02, 3)])
        q[1] = rng.uniform(-1.5, 1.5)  # knee_add_r within (-pi/2, pi/2): unique
        T = knee_pose(*q)
        assert np.allclose(knee_coordinates(T), q, atol=1e-12, rtol=0)
        assert np.allclose(knee_coordinates(pose_to_vector(T)), q, atol=1e-12, rtol=0)


def test_screw_interpolation_against_scipy():
    """stability._toward, the SE(3) exponential and logarithm in closed form,
    against scipy's matrix exponential and logarithm of the 4x4 poses."""
    rng = np.random.default_rng(6)
    for _ in range(8):  # scipy's logm takes about 0.1 s
        a, b = (knee_pose(*rng.uniform(-1.5, 1.5, 3), *rng.normal(0.0, 0.02, 3)) for _ in range(2))
        log = np.real(logm(np.linalg.solve(a, b)))
        for s in (1e-7, 0.3, 1.0):
            got = vector_to_pose(stability._toward(pose_to_vector(a), pose_to_vector(b), s))
            assert np.allclose(got, a @ expm(s * log), atol=1e-12, rtol=0)
    a = pose_to_vector(knee_pose(0.3, 0.1, -0.2, 0.001, 0.002, 0.003))
    b = a.copy()
    b[:3] += [0.01, -0.02, 0.005]  # a pure translation
    assert np.allclose(stability._toward(a, b, 0.25)[:3], a[:3] + 0.25 * (b[:3] - a[:3]))


def test_random_poses_in_envelope(specimen):
    """The random poses' knee coordinates: flexion within PROM_FLEXION_DEG,
    the others within +-PROM_OFFSETS of passive_flexion's at that flexion
    (interpolated here from the trajectory's coordinates; held beyond its
    range), filling the envelope."""
    trajectory = load_trajectory(specimen, "passive_flexion")
    f, vectors = stability.flexion_path(trajectory)
    poses = stability.Poses(trajectory, np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1))
    q = np.array([knee_coordinates(v) for v in vectors])
    assert np.allclose(np.degrees(q[:, 0]), f, atol=1e-9)  # JAM's flexion is knee_flex_r
    drawn = np.array([knee_coordinates(v) for v in stability.random_prom_poses(poses, 120)])
    deg = np.degrees(drawn[:, 0])
    lo, hi = stability.PROM_FLEXION_DEG
    assert lo <= deg.min() < lo + 5.0 and hi - 5.0 < deg.max() <= hi
    half = np.array([stability.PROM_OFFSETS[c] for c in COORDINATES[1:]])
    passive = np.array([[np.interp(d, f, q[:, j]) for j in range(1, 6)] for d in deg])
    offset = (drawn[:, 1:] - passive) / half
    assert np.all(np.abs(offset) <= 1.0 + 1e-9)
    assert np.all(offset.min(axis=0) < -0.9) and np.all(offset.max(axis=0) > 0.9)


# --------------------------------------------------------------------------
# The poses of the extreme cases, checked through the FMU's own outputs


@pytest.fixture(scope="module")
def setup(specimen):
    require(FMU2)
    trajectory = load_trajectory(specimen)
    md = fmu_mod.read_description(FMU2)
    base = run_parameters(md, specimen, SPECIMEN)
    fem, tib, rest, _ = stability._geometry(FMU2, base, stability.flexion_path(trajectory)[1][0])
    return base, stability.Poses(trajectory, fem, tib, rest)


def _start(path, base, pose, params=None):
    return fmu_mod.open_fmu(path, parameters={**base, **(params or {})}, inputs=pose)


def _chords(base, pose, params=None):
    with _start(FMU2, base, pose, params) as f:
        n = fmu_mod.fiber_count(f.md)
        return f.read_reals([f"fiber[{i}].chord" for i in range(1, n + 1)])


def test_extreme_poses(setup):
    base, poses = setup
    stretch = poses.along_axis_until(np.max, 1.5, -0.2, 0.0)
    ratio = _chords(base, poses.translated(stretch)) / poses.rest
    assert abs(ratio.max() - 1.5) < 1e-6
    ratio = _chords(base, poses.crimped()) / poses.rest
    assert ratio.max() < 0.1
    i = int(np.argmin(np.linalg.norm(poses.tib - poses.fem, axis=1)))
    chords = _chords(base, poses.translated(poses.fem[i] - poses.tib[i]))
    assert chords[i] < 1e-12


# --------------------------------------------------------------------------
# Bad poses


@pytest.mark.parametrize("path", [FMU2, FMU3], ids=["fmi2", "fmi3"])
def test_rotation_repaired_to_nearest(setup, path):
    require(path)
    base, poses = setup
    target = poses.flexed(5.0)
    R = target[3:].reshape(3, 3)
    E = np.array([[1.0, 0.5, -0.3], [0.5, -2.0, 0.7], [-0.3, 0.7, 0.4]])
    bad = target.copy()
    bad[3:] = (R @ (np.eye(3) + 2e-4 * E) + 1e-4 * np.outer([1, 0, 0], [0, 1, 0])).ravel()
    U, _, Vt = np.linalg.svd(bad[3:].reshape(3, 3))
    nearest = target.copy()
    nearest[3:] = (U @ Vt).ravel()
    out = []
    for pose in (nearest, bad):
        with _start(path, base, poses.zero) as f:
            f.set_inputs(pose)
            f.do_step(0.0, 0.01)
            out.append(np.asarray(f.read_values(), dtype=float))
            log = "\n".join(f.messages)
    assert "replaced by the nearest rotation" in log
    assert np.allclose(out[0], out[1], rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("path", [FMU2, FMU3], ids=["fmi2", "fmi3"])
@pytest.mark.parametrize("what", ["sheared 2e-3", "reflection", "1 m away"])
def test_bad_pose_refused(setup, path, what):
    require(path)
    base, poses = setup
    bad = poses.flexed(5.0)
    if what == "sheared 2e-3":
        bad[4] += 2e-3
        expect = "not a rotation"
    elif what == "reflection":
        bad[3:6] *= -1.0
        expect = "not a rotation"
    else:
        bad[0] += 1.0
        expect = "outside the ligament's range"
    with _start(path, base, poses.zero) as f:
        before = np.asarray(f.read_values(), dtype=float)
        f.set_inputs(bad)
        with pytest.raises(fmu_mod.FMUError) as e:
            f.do_step(0.0, 0.01)
        assert e.value.status == "DISCARD", e.value
        assert expect in "\n".join(f.messages)
        assert np.array_equal(before, np.asarray(f.read_values(), dtype=float))


def test_kinetic_energy(setup):
    base, poses = setup
    with _start(FMU2, base, poses.zero) as f:
        f.set_inputs(poses.flexed(5.0))
        f.do_step(0.0, 0.01)
        assert f.read_reals(["ligament.kineticEnergy"])[0] == 0.0
    params = {
        "solver": "explicit",
        "damping": 0.0,
        "interFiberViscosity": 0.0,
        "bendingDamping": 0.0,
        "relTol": 1e-6,
        "absTol": 1e-10,
    }
    with _start(FMU2, base, poses.zero, params) as f:
        f.set_inputs(poses.flexed(2.0))
        f.do_step(0.0, 0.002)
        E, steps = [f.read_reals(["ligament.energy", "ligament.kineticEnergy"])], [0]
        for k in range(5):  # at rest: no work on the ligament, no dissipation
            f.do_step(0.002 * (k + 1), 0.002)
            E.append(f.read_reals(["ligament.energy", "ligament.kineticEnergy"]))
            steps.append(steps[-1] + int(f.read_values()[f.output_names.index("solver.steps")]))
    E = np.array(E)
    assert E[:, 1].min() > 1e-4 * E.sum(axis=1).max(), "the ligament should be vibrating"
    total = E.sum(axis=1)
    # each internal step balances its energy to relTol times the energy
    bound = np.array(steps) * params["relTol"] * total.max()
    assert np.all(np.abs(total - total[0]) <= bound), (total - total[0], bound)


def test_accuracy_check_can_fail():
    """The sweep's per-step test refuses what it should (so that a pass means something)."""
    seen = {"solver.steps": 1, "max_abs_x": 0.05}
    ok = stability._step_ok
    assert ok("quasistatic", {"tolerance": 1e-6}, (9e-7, 0.0), seen, 0.01, 12) is None
    assert "solver.residual" in ok("quasistatic", {"tolerance": 1e-6}, (2e-6, 0.0), seen, 0.01, 12)
    assert ok("implicit", {}, (1.0, 0.99), seen, 0.01, 12) is None
    assert "errorEstimate" in ok("implicit", {}, (0.0, 1.5), seen, 0.01, 12)
    assert "errorEstimate" in ok("explicit", {}, (0.0, float("nan")), seen, 0.01, 12)
    # backwardEuler: the floor 16 eps |x| m/h^2 is 2.9e-4 N at h = 1e-8 s, 2.9e-12 N at 10 ms
    assert ok("backwardEuler", {"tolerance": 1e-6}, (2e-4, 0.0), seen, 1e-8, 12) is None
    assert "solver.residual" in ok(
        "backwardEuler", {"tolerance": 1e-6}, (4e-4, 0.0), seen, 1e-8, 12
    )
    assert "solver.residual" in ok(
        "backwardEuler", {"tolerance": 1e-6}, (2e-6, 0.0), seen, 0.01, 12
    )
