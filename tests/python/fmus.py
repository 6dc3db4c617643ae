"""What the Python tests share: where the repository, the FMUs and the
default specimen are, and what to do when a test's FMU is missing.

The FMUs are looked for in $ACL_FMU_DIR (the sanitizer build sets it), else
in dist/ (built by `make fmu`; `make test` builds them first).  A missing FMU
skips the test, unless ACL_REQUIRE_FMU is set (`make test` sets it): then it
fails."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
try:
    import aclfiber  # noqa: F401  (installed by `make setup`)
except ImportError:  # a checkout without the package installed
    sys.path.insert(0, str(REPO / "python"))

DIST = Path(os.environ.get("ACL_FMU_DIR") or REPO / "dist")
FMU2 = DIST / "ACLFiber_fmi2.fmu"
FMU3 = DIST / "ACLFiber_fmi3.fmu"
FMUS = {2: FMU2, 3: FMU3}
SPECIMEN = REPO / "data" / "specimens" / "human_lenhart2015"


def missing(why):
    """Skip, or fail when ACL_REQUIRE_FMU is set."""
    if os.environ.get("ACL_REQUIRE_FMU"):
        pytest.fail(why + "; ACL_REQUIRE_FMU is set")
    pytest.skip(why + "; set ACL_REQUIRE_FMU=1 to fail instead")


def require(*paths):
    """The paths (default: both FMUs) exist, else :func:`missing`."""
    absent = [str(p) for p in (paths or (FMU2, FMU3)) if not p.exists()]
    if absent:
        missing(f"{', '.join(absent)} not built (run 'make fmu')")


def run_cli(*args, timeout=600):
    """`python -m aclfiber.cli ARGS` of this checkout in a subprocess."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "python"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "aclfiber.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=timeout)


def straight_specimen(folder):
    """The default specimen with every fiber replaced by the straight strand
    between its two attachments (its reference strain and properties kept),
    written to folder: at the acquisition pose a straight fiber is at uniform
    strain, an equilibrium, where a curved fiber's resampled polygon is not."""
    from aclfiber.specimen import Fiber, load_specimen, write_specimen

    spec = load_specimen(SPECIMEN)
    spec.fibers = [Fiber(f.name, f.points[[0, -1]].copy(), f.ref_strain, f.stiffness,
                         f.transition_strain, f.damping) for f in spec.fibers]
    spec.name = "straight"
    folder.mkdir(parents=True)
    write_specimen(folder, spec)
    return folder
