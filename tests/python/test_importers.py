"""The FMUs in dist/ run in co-simulation importers that nobody here wrote
(issue 3): ecospy (Ecos) and libcosimpy (libcosim, the Open Simulation
Platform's engine), both from PyPI, pinned in python/pyproject.toml.

Each importer drives the default specimen's PROM (121 tibia poses, the pose
set before doStep(t, h) reached at t + h, h = 0.01 s) and its outputs are
compared, every output at every pose, with fmpy's run of the same FMU
(aclfiber.prom.run_prom).  All importers run the embedded specimen
(resources/specimen.txt) and get the specimen's own ``parameter`` lines as
parameters; the fmpy reference does the same (``specimen = ""``).

How each importer is driven, through its public Python API:

* ecospy: EcosSimulationStructure.add_model, the parameters as a parameter
  set applied by EcosSimulation.init, then per pose EcosSimulation.set_real
  on every input ("acl::tibia.r[1]" ...) and step(); outputs with
  get_real / get_integer.  Ecos buffers the sets and passes them to the FMU
  before its doStep, and reads the outputs after it, so a set before
  step() is the pose reached at the end of that step.
* libcosimpy: CosimExecution.from_step_size (10 ms in ns), a
  CosimLocalSlave, the parameters and the first pose as real initial
  values, an override manipulator (slave_real_values) for the pose of each
  step, and a time-series observer for the outputs.  libcosim initializes
  the FMU inside the first step() call, so the equilibrium at the first
  pose is only seen by an observer; the time-series observer records it as
  step 0.

Known limits of these importers (pinned versions), each pinned by a test:

* ecospy 0.7.2, FMI 3: Ecos's FMI layer (fmilibcpp over fmi4c) treats every
  FMI 3 variable as a scalar and calls fmi3Get/SetFloat64 with nValues = 1,
  so our array variables (tibia.r, tibia.R, fiber.force, tibia.F, ...) are
  refused by the FMU ("nValues = 1, but the value references have 3
  elements"), which is what FMI 3 requires of it; Ecos ignores the error
  status (the pose stays where it was, array values read are not the
  FMU's) and logs it only at debug level.  The pose cannot be set, so the
  PROM cannot be driven; the scalar outputs are compared at the start pose
  instead.  (Ecos also prints 'Function "fmi3GetVersion" is not provided
  by this FMU': it asks fmi4c for the version before fmi4c has loaded the
  FMU's library, gets fmi4c's placeholder, and falls back to "3.0"; the
  FMU exports fmi3GetVersion.  Harmless.)
* libcosimpy 0.0.6 supports FMI 1 and 2 only: cosim_local_slave_create
  refuses the FMI 3 FMU ("Unsupported FMI version"), and the wrapper does
  not check for the NULL it returns (CosimExecution.add_local_slave then
  crashes the process), so that test calls the C function directly.
* Both skip enumeration variables (solver, axialLaw): those parameters keep
  their defaults in these importers.
* libcosim's FMI Library logs "[FMI2XML] Start attribute is required for
  this causality, variability and initial combination" for the variable
  `time`: an FMI Library bug (modelon-community/fmi-library issue 21,
  fixed upstream in pull request 129) that the bundled version still has;
  FMI 2.0 (2.2.7) requires the independent variable to have no start, as
  ours does.  The message is harmless.

ecospy's native library needs Debian's libtbb12 (libtbb.so.12); .ci/run
installs it.  Without dist/ACLFiber_fmi{2,3}.fmu, ecospy, libcosimpy or
libtbb.so.12 the tests are skipped, unless the environment variable
ACL_REQUIRE_FMU is set (`make test` sets it): then they fail.
"""

import importlib

import numpy as np
import pytest

from fmus import FMU2, FMU3, SPECIMEN, import_importer, require

from aclfiber import fmu as fmu_mod, prom  # noqa: E402
from aclfiber.specimen import load_specimen  # noqa: E402
from aclfiber.trajectory import load_trajectory  # noqa: E402

H = 0.01  # s, the communication step (prom.DEFAULT_STEP)
H_NS = 10_000_000  # the same in libcosim's nanoseconds
RTOL = 1e-9
INSTANCE = "acl"


@pytest.fixture(scope="module")
def ecospy():
    require()
    return import_importer("ecospy")


@pytest.fixture(scope="module")
def libcosimpy():
    require()
    mod = import_importer("libcosimpy")
    for sub in (
        "CosimExecution",
        "CosimSlave",
        "CosimManipulator",
        "CosimObserver",
        "CosimEnums",
        "CosimLogging",
    ):
        importlib.import_module(f"libcosimpy.{sub}")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)  # its default traces every FMU message
    return mod


# ---------------------------------------------------------------------------
# The PROM and fmpy's reference run


class Prom:
    """The default specimen's PROM as the importers see it."""

    def __init__(self):
        specimen = load_specimen(SPECIMEN)
        md = fmu_mod.read_description(FMU2)
        self.poses = load_trajectory(specimen).pose_vectors().tolist()
        self.inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        # (FMI 2 name, "Real" or "Integer"), in the order of run_prom's columns
        self.outputs = [(v.name, v.type) for v in md.modelVariables if v.causality == "output"]
        params = dict(specimen.parameters)  # every run uses the embedded specimen
        # The embedded specimen's parameter lines are the FMU's start values
        # (some are enumerations, which Ecos and libcosim cannot set), so the
        # importers need to set none of them.
        start = {v.name: v.start for v in md.modelVariables}
        assert all(float(start[k]) == float(v) for k, v in params.items()), params
        self.parameters = {}


@pytest.fixture(scope="module")
def prom_run():
    require()
    return Prom()


def reference(fmu):
    """fmpy's run: one row per pose, columns as Prom.outputs."""
    results = prom.run_prom(SPECIMEN, fmu, params={"specimen": ""})
    md = fmu_mod.read_description(FMU2)
    names = [v.name for v in md.modelVariables if v.causality == "output"]
    return np.column_stack([results[n].astype(float) for n in names])


@pytest.fixture(scope="module")
def reference2(prom_run):
    return reference(FMU2)


def assert_same_outputs(rows, ref, names, label):
    """|x - ref| <= RTOL (|ref| + column scale), the column scale being the
    largest |ref| of that output over the PROM.

    The floor: many outputs cross or sit at zero (tibia.M components change
    sign, a slack fiber's force is ~1e-3 N of compression beside peaks of
    20-30 N, fiber shapes have coordinates near the frame origin), where a
    relative bound means nothing; a difference coming from how an importer
    represents inputs or times would be relative to the output's own scale,
    so 1e-9 of the column's largest magnitude is the same 1e-9 relative
    bound, measured on the scale of the quantity.  Returns the largest
    difference relative to |ref| where |ref| is above that floor."""
    rows = np.asarray(rows, dtype=float)
    assert rows.shape == ref.shape, f"{label}: {rows.shape} values, fmpy has {ref.shape}"
    assert np.all(np.isfinite(rows)), f"{label}: non-finite outputs"
    scale = np.abs(ref).max(axis=0)
    diff = np.abs(rows - ref)
    bound = RTOL * (np.abs(ref) + scale)
    bad = np.argwhere(diff > bound)
    if bad.size:
        k, j = bad[np.argmax((diff / np.maximum(bound, 1e-300))[tuple(bad.T)])]
        pytest.fail(
            f"{label}: {len(bad)} values differ from fmpy's beyond {RTOL:g}; worst "
            f"{names[j]} at pose {k}: {float(rows[k, j])!r} vs {float(ref[k, j])!r}"
        )
    significant = np.abs(ref) > RTOL * scale
    return float(np.max(np.where(significant, diff / np.where(significant, np.abs(ref), 1.0), 0.0)))


# ---------------------------------------------------------------------------
# ecospy (Ecos)


def ecos_model(ecospy, fmu):
    structure = ecospy.EcosSimulationStructure()
    structure.add_model(INSTANCE, str(fmu))
    return structure


def test_ecospy_fmi2_prom(ecospy, prom_run, reference2):
    p = prom_run
    with ecos_model(ecospy, FMU2) as structure:
        assert structure.add_parameter_set(
            "prom", {f"{INSTANCE}::{k}": v for k, v in p.parameters.items()}
        )
        with ecospy.EcosSimulation(structure=structure, step_size=H) as sim:

            def set_pose(values):
                for name, x in zip(p.inputs, values):
                    sim.set_real(f"{INSTANCE}::{name}", x)

            def read():
                return [
                    sim.get_integer(f"{INSTANCE}::{n}")
                    if t == "Integer"
                    else sim.get_real(f"{INSTANCE}::{n}")
                    for n, t in p.outputs
                ]

            set_pose(p.poses[0])
            assert sim.init(parameter_set="prom"), ecospy.lib.EcosLib.get_last_error()
            for k, value in p.parameters.items():
                assert sim.get_real(f"{INSTANCE}::{k}") == value
            rows = [read()]
            for k, pose in enumerate(p.poses[1:], start=1):
                set_pose(pose)
                t = sim.step()
                assert t == pytest.approx(k * H, rel=1e-12, abs=0)
                rows.append(read())
            sim.terminate()
    worst = assert_same_outputs(rows, reference2, [n for n, _ in p.outputs], "ecospy FMI 2")
    print(
        f"ecospy {ecospy_version(ecospy)} FMI 2: {len(rows)} poses x {len(p.outputs)} "
        f"outputs, largest relative difference from fmpy {worst:.3g}"
    )


def ecospy_version(ecospy):
    return repr(ecospy.lib.EcosLib.version())


SCALAR_OUTPUTS = [
    ("ligament.force", "Real"),
    ("ligament.volume", "Real"),
    ("ligament.energy", "Real"),
    ("solver.residual", "Real"),
    ("solver.iterations", "Integer"),
]


def test_ecospy_fmi3_scalar_outputs(ecospy, prom_run):
    """What Ecos reaches of the FMI 3 FMU: it loads, instantiates,
    initializes and steps it, and its scalar outputs equal fmpy's.  The pose
    inputs are arrays that Ecos cannot set (next test), so both runs stay at
    the start pose, the identity (the PROM's first pose)."""
    steps = 5
    with fmu_mod.open_fmu(FMU3, parameters=prom_run.parameters) as f:
        names = f.output_names
        ref = []
        for k in range(steps + 1):
            if k:
                f.do_step((k - 1) * H, H)
            values = dict(zip(names, f.read_values()))
            ref.append([values[n] for n, _ in SCALAR_OUTPUTS])
    with ecos_model(ecospy, FMU3) as structure:
        structure.add_parameter_set(
            "p", {f"{INSTANCE}::{k}": v for k, v in prom_run.parameters.items()}
        )
        with ecospy.EcosSimulation(structure=structure, step_size=H) as sim:
            assert sim.init(parameter_set="p"), ecospy.lib.EcosLib.get_last_error()
            rows = []
            for k in range(steps + 1):
                if k:
                    sim.step()
                rows.append(
                    [
                        sim.get_integer(f"{INSTANCE}::{n}")
                        if t == "Integer"
                        else sim.get_real(f"{INSTANCE}::{n}")
                        for n, t in SCALAR_OUTPUTS
                    ]
                )
            sim.terminate()
    assert_same_outputs(
        rows,
        np.array(ref, float),
        [n for n, _ in SCALAR_OUTPUTS],
        "ecospy FMI 3 (scalars, start pose)",
    )
    assert np.array(ref)[0, 0] > 1.0  # a stretched ligament, not a vacuous comparison


def test_ecospy_fmi3_arrays_unreachable(ecospy, prom_run, capfd):
    """Pins the limitation documented above: Ecos passes an FMI 3 array
    variable to fmi3SetFloat64 / fmi3GetFloat64 with nValues = 1, our FMU
    refuses the call (as FMI 3 requires), the pose is left unchanged.  When a
    newer ecospy handles arrays, this test fails: drive the PROM through it
    then, as for FMI 2."""
    lib = ecospy.lib.EcosLib
    lib.set_log_level("debug")  # the only level at which Ecos shows the FMU's errors
    try:
        with ecos_model(ecospy, FMU3) as structure:
            with ecospy.EcosSimulation(structure=structure, step_size=H) as sim:
                assert sim.init()
                f0 = sim.get_real(f"{INSTANCE}::ligament.force")
                sim.set_real(f"{INSTANCE}::tibia.r", 0.002)  # accepted by name ...
                sim.step()
                f1 = sim.get_real(f"{INSTANCE}::ligament.force")
                sim.get_real(f"{INSTANCE}::tibia.F")  # read with nValues = 1
                sim.terminate()
    finally:
        lib.set_log_level("info")
    log = capfd.readouterr().out
    assert "fmi3SetFloat64: nValues = 1, but the value references have 3 elements" in log
    assert "fmi3GetFloat64: nValues = 1, but the value references have 3 elements" in log
    # ... but refused: a 2 mm drawer would change the force by tens of newtons
    assert f1 == pytest.approx(f0, rel=1e-9)


# ---------------------------------------------------------------------------
# libcosimpy (libcosim)


def test_libcosimpy_fmi2_prom(libcosimpy, prom_run, reference2):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    p = prom_run
    n = len(p.poses)
    execution = CosimExecution.from_step_size(step_size=H_NS)
    slave = CosimLocalSlave(fmu_path=str(FMU2), instance_name=INSTANCE)
    index = execution.add_local_slave(local_slave=slave)
    assert index >= 0
    vr = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    inputs = [vr[name] for name in p.inputs]
    for name, value in p.parameters.items():
        assert execution.real_initial_value(index, vr[name], value)
    for ref, value in zip(inputs, p.poses[0]):
        assert execution.real_initial_value(index, ref, value)
    override = CosimManipulator.create_override()
    assert execution.add_manipulator(manipulator=override)
    series = CosimObserver.create_time_series()
    assert execution.add_observer(observer=series)
    kinds = {"Real": CosimVariableType.REAL, "Integer": CosimVariableType.INTEGER}
    for name, t in p.outputs:
        assert series.start_time_series(index, vr[name], kinds[t]), name

    for pose in p.poses[1:]:
        assert override.slave_real_values(index, inputs, pose)
        assert execution.step(), "libcosim step failed"
    status = execution.status()
    assert status.current_time == (n - 1) * H_NS

    columns = []
    for name, t in p.outputs:
        get = (
            series.time_series_integer_samples
            if t == "Integer"
            else series.time_series_real_samples
        )
        # Step 0 (the initialization) alone: libcosimpy 0.0.6 drops one
        # sample per step number 0 it returns (it counts zeros to trim the
        # unused buffer), so ask for two and keep the first.
        times0, steps0, first = get(index, vr[name], from_step=0, sample_count=2)
        times, steps, rest = get(index, vr[name], from_step=1, sample_count=n - 1)
        assert steps0[0] == 0 and times0[0] == 0, name
        assert list(steps) == list(range(1, n)), name
        assert list(times) == [k * H_NS for k in range(1, n)], name
        columns.append([first[0]] + list(rest))
    rows = np.array(columns, dtype=float).T
    worst = assert_same_outputs(rows, reference2, [n for n, _ in p.outputs], "libcosimpy FMI 2")
    print(
        f"libcosimpy {libcosim_version()} FMI 2: {rows.shape[0]} poses x {rows.shape[1]} "
        f"outputs, largest relative difference from fmpy {worst:.3g}"
    )


def libcosim_version():
    from libcosimpy.__about__ import __version__

    return __version__


def test_libcosimpy_fmi3_unsupported(libcosimpy):
    """Pins the limitation documented above: libcosim refuses FMI 3.  Called
    through the C function, since the wrapper passes the NULL it returns on
    to the execution (a segmentation fault).  When a newer libcosimpy
    accepts FMI 3, this test fails: drive the PROM through it then."""
    from ctypes import c_char_p, c_void_p

    from libcosimpy._internal import get_last_error_message, libcosimc, wrap_function

    create = wrap_function(
        lib=libcosimc(),
        funcname="cosim_local_slave_create",
        argtypes=[c_char_p, c_char_p],
        restype=c_void_p,
    )
    assert create(str(FMU3).encode(), INSTANCE.encode()) is None
    assert "Unsupported FMI version" in get_last_error_message()
