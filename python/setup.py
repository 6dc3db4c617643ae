"""The CMake-driven part of building the aclfiber package (the metadata is in
pyproject.toml).  A regular build (``pip install ./python``, ``pip wheel
./python``) also puts into the package, beside the Python modules:

* ``aclfiber/fmus/``: the FMUs of the default specimen and the SSP file,
  built by ``buildscripts/`` (CMake's ``fmus`` target) as ``make fmu`` does;
* ``aclfiber/source/``: the C sources, ``buildscripts/`` and the default
  specimen, so that ``aclfiber build --specimen DIR`` and ``aclfiber prom``
  work where the package is installed, away from a clone.

An editable install (``make setup``) builds nothing: the clone's ``dist/``
and sources are used.  CMake, a C compiler and make are needed; the FMI
headers come from fmpy, a build requirement.
"""

import os
import shutil
import sys
import tempfile
from pathlib import Path

from setuptools import Distribution, setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SPECIMEN = Path("data") / "specimens" / "human_lenhart2015"
# What a build of the FMUs reads (tests/c is left out: the fmus target does
# not need it, and CMake adds the C tests only where they exist).
SOURCES = [Path("fmu_src"), Path("buildscripts"), SPECIMEN]


class BuildWithFMUs(build_py):
    def run(self):
        super().run()
        if self.editable_mode:
            return
        if not (REPO / "buildscripts" / "CMakeLists.txt").exists():
            raise RuntimeError(
                f"aclfiber is built from a clone of ACLFiber: no {REPO}/buildscripts"
            )
        package = Path(self.build_lib) / "aclfiber"
        source = package / "source"
        shutil.rmtree(source, ignore_errors=True)
        for rel in SOURCES:
            shutil.copytree(
                REPO / rel, source / rel, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
            )
        fmus = package / "fmus"
        shutil.rmtree(fmus, ignore_errors=True)
        # the aclfiber being built: its build module here, and for the
        # build's Python steps (generate.py, python -m aclfiber.ssp)
        sys.path.insert(0, str(HERE))
        os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])
        from aclfiber.build import build_fmus

        with tempfile.TemporaryDirectory(prefix="aclfiber-build-") as build:
            build_fmus(REPO / SPECIMEN, out_dir=fmus, build_dir=build, jobs=os.cpu_count() or 2)
        shutil.rmtree(fmus / "cross-check", ignore_errors=True)  # the FMI cross-check tree


class BinaryDistribution(Distribution):
    """The FMUs carry this platform's binaries: a platform wheel, not py3-none-any."""

    def has_ext_modules(self):
        return True


setup(cmdclass={"build_py": BuildWithFMUs}, distclass=BinaryDistribution)
