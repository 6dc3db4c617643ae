"""Paths and helpers of the Python tests, a module the tests import: its
constants are used when a test module is imported (pytest fixtures are not
there yet) and by the test files run as scripts in a child process (without
pytest's conftest.py).  The shared fixtures are in conftest.py.

Importing it puts this checkout's python/ first on sys.path, so that the
tests (also the test files run as scripts) use this checkout's
``aclfiber`` whether or not a package is installed.

The FMUs are looked for in $ACL_FMU_DIR (the sanitizer build sets it), else
in dist/ (built by `make fmu`; `make test` builds them first).  A missing FMU
skips the test, unless ACL_REQUIRE_FMU is set (`make test` sets it): then it
fails."""

import ctypes
import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "python"))
DIST = Path(os.environ.get("ACL_FMU_DIR") or REPO / "dist")
FMU2 = DIST / "ACLFiber_fmi2.fmu"
FMU3 = DIST / "ACLFiber_fmi3.fmu"
FMUS = {2: FMU2, 3: FMU3}
KNEE2 = DIST / "ACLKnee_fmi2.fmu"
KNEE3 = DIST / "ACLKnee_fmi3.fmu"
KNEES = {2: KNEE2, 3: KNEE3}
SPECIMEN = REPO / "data" / "specimens" / "human_lenhart2015"
CORE = REPO / "fmu_src" / "core"
PIG = REPO / "data" / "specimens" / "pig_synthetic"


def missing(why):
    """Skip, or fail when ACL_REQUIRE_FMU is set."""
    if os.environ.get("ACL_REQUIRE_FMU"):
        pytest.fail(why + "; ACL_REQUIRE_FMU is set")
    pytest.skip(why + "; set ACL_REQUIRE_FMU=1 to fail instead")


def import_importer(module):
    """A co-simulation importer of the test extra (ecospy, libcosimpy), else
    :func:`missing`.  ecospy's native library needs libtbb.so.12 and carries
    no search path for it: the runtime of the ``tbb`` wheel (in the test
    extra, installed under the venv's lib/) is loaded first, so that the
    dynamic loader finds the library by its soname without Debian's libtbb12."""
    tbb = Path(sys.prefix) / "lib" / "libtbb.so.12"
    if tbb.exists():
        ctypes.CDLL(str(tbb), mode=ctypes.RTLD_GLOBAL)
    try:
        return importlib.import_module(module)
    except ImportError as e:
        missing(
            f"{module} is not installed ({e}); it is in the test extra: "
            "pip install -e 'python[test]' (make setup does)"
        )
    except OSError as e:  # the package is there, its native library cannot load
        missing(f"{module} cannot load its native library: {e}")


def require(*paths):
    """The paths (default: both ACLFiber FMUs) exist, else :func:`missing`."""
    absent = [str(p) for p in (paths or (FMU2, FMU3)) if not p.exists()]
    if absent:
        missing(f"{', '.join(absent)} not built (run 'make fmu')")


def c_library(folder, name, *sources):
    """fmu_src/core/SOURCES compiled with gcc into a shared library in folder,
    loaded (ctypes.CDLL); skips without gcc or the sources, fails if the
    build does."""
    gcc = shutil.which("gcc")
    paths = [CORE / s for s in sources]
    if gcc is None or not all(p.exists() for p in paths):
        pytest.skip(f"gcc or {', '.join(map(str, paths))} missing: cannot build {name}")
    suffix = {"win32": ".dll", "darwin": ".dylib"}.get(sys.platform, ".so")
    out = Path(folder) / (name + suffix)
    cmd = [
        gcc,
        "-std=c99",
        "-O2",
        "-fPIC",
        "-shared",
        "-I",
        str(CORE),
        *map(str, paths),
        "-o",
        str(out),
        "-lm",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        pytest.fail(f"building {name} failed:\n" + " ".join(cmd) + "\n" + res.stderr)
    return ctypes.CDLL(str(out))


def run_cli(*args, timeout=600, env=None):
    """`python -m aclfiber.cli ARGS` of this checkout in a subprocess (``env``:
    variables set or replaced in its environment)."""
    env = {**os.environ, **(env or {})}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "python"), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "aclfiber.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )


def run_child(code: str, *args, timeout: float) -> str:
    """The standard output of `python -c CODE ARGS` with this checkout's
    ``aclfiber``, which must exit with 0; a child that hangs raises
    TimeoutExpired after ``timeout`` seconds, so that the test fails instead
    of stalling CI."""
    proc = subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ, PYTHONPATH=str(REPO / "python")),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


# The knee's restraints, written out from knee_model.h's KneeRestraintId (not
# read from the FMU): (name, coordinate index 0..4, sigma)
RESTRAINTS = [
    ("pcl", 0, -1),
    ("anteriorSecondary", 0, +1),
    ("contact", 1, +1),
    ("distraction", 1, -1),
    ("medial", 2, -1),
    ("lateral", 2, +1),
    ("lcl", 3, +1),
    ("mcl", 3, -1),
    ("internalCapsule", 4, +1),
    ("externalCapsule", 4, -1),
]
