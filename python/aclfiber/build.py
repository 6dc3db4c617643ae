"""Build the ACLFiber FMUs for a specimen with CMake.

The fiber count of an FMU is fixed when it is built (the specimen is embedded
and the variable table has one set of fiber outputs per fiber), so a specimen
with another fiber count needs its own FMUs.  ``build_fmu`` configures
``buildscripts/`` in a build folder of its own per specimen
(``build/specimens/<name>`` in the repository), builds, and runs the ``fmus``
target with ``FMU_OUTPUT_DIR`` = ``out_dir`` (default
``build/specimens/<name>/dist``), so the FMUs of the default build in
``dist/`` are never overwritten.  CMake's own dependency tracking
decides what is out of date, so calling it again is cheap when nothing
changed.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

__all__ = [
    "BuildError",
    "repo_root",
    "source_root",
    "shipped",
    "fmu_path",
    "default_specimen",
    "specimen_build_dir",
    "build_fmu",
    "build_fmus",
]


class BuildError(RuntimeError):
    """CMake is missing or the build failed; the message has the tail of its log."""


def repo_root():
    """The repository root (the folder with buildscripts/), or None when the
    package is installed away from its sources."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "buildscripts").is_dir() and (parent / "python" / "aclfiber").is_dir():
            return parent
    return None


PACKAGE = Path(__file__).resolve().parent


def source_root():
    """Where buildscripts/, fmu_src/ and the default specimen are: the
    repository, or the copy an installed package carries (aclfiber/source,
    python/setup.py); None if neither is there."""
    root = repo_root()
    if root is None and (PACKAGE / "source" / "buildscripts").is_dir():
        root = PACKAGE / "source"
    return root


def shipped(name):
    """A file of the default build, e.g. ``ACLKnee_fmi2.fmu``: the one an
    installed package carries (aclfiber/fmus), else the repository's dist/
    (``make fmu``).  FileNotFoundError names where it was looked for."""
    places = [PACKAGE / "fmus" / name]
    if repo_root() is not None:
        places.append(repo_root() / "dist" / name)
    for path in places:
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"no {name}: not in the installed package ({places[0]})"
        + (f" nor in {places[1]} (run 'make fmu' first)" if len(places) > 1 else "")
    )


def fmu_path(version=2):
    """The ACLFiber FMU of the default specimen for FMI `version` (2 or 3) (:func:`shipped`)."""
    if str(version) not in ("2", "3"):
        raise ValueError(f"FMI version must be 2 or 3, got {version!r}")
    return shipped(f"ACLFiber_fmi{version}.fmu")


def default_specimen():
    root = source_root()
    return None if root is None else root / "data" / "specimens" / "human_lenhart2015"


def _safe(name):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "specimen"


def specimen_build_dir(specimen_dir, root=None):
    """build/specimens/<name>: the folder's name, or a file's (its folder's
    for a specimen.txt)."""
    root = Path(root or repo_root() or ".")
    path = Path(specimen_dir).resolve()
    name = path.parent.name if path.is_file() and path.name == "specimen.txt" else path.name
    return root / "build" / "specimens" / _safe(name)


def _run(cmd, log, verbose, progress=None):
    """Run cmd, its output into log (and stderr if verbose); progress(text)
    sees CMake's "[ NN%] ..." lines as they come."""
    log.write("$ " + " ".join(map(str, cmd)) + "\n")
    log.flush()
    proc = subprocess.Popen(
        [str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines = []
    for line in proc.stdout:
        lines.append(line)
        log.write(line)
        if verbose:
            sys.stderr.write(line)
        if progress is not None and line.startswith("["):
            progress("building: " + line.strip())
    proc.wait()
    log.flush()
    if proc.returncode != 0:
        tail = "".join(lines[-25:]).strip()
        raise BuildError(
            f"{cmd[0]} failed (exit {proc.returncode}): {' '.join(map(str, cmd))}\n"
            f"{tail}\n(full log: {log.name})"
        )


def build_fmus(specimen_dir, out_dir=None, build_dir=None, jobs=2, verbose=False, progress=None):
    """Build both FMUs for a specimen; returns {2: path, 3: path} in out_dir.
    progress(text): told of the build's steps (CMake's percentages).

    out_dir defaults to the build folder's ``dist``; the build folder, to
    build/specimens/<name> of the repository, or of the current folder
    where the package is installed away from one."""
    root = source_root()
    if root is None:
        raise BuildError(
            "cannot find the sources (buildscripts/) in the repository or the "
            "installed aclfiber package; build FMUs from a source checkout"
        )
    if shutil.which("cmake") is None:
        raise BuildError("cmake not found on PATH; it is needed to build FMUs")
    specimen_dir = Path(specimen_dir).resolve()  # a folder (its specimen.txt) or a file
    if not specimen_dir.exists():
        raise FileNotFoundError(f"specimen folder or file not found: {specimen_dir}")
    build_dir = Path(build_dir) if build_dir else specimen_build_dir(specimen_dir, repo_root())
    out_dir = Path(out_dir) if out_dir else build_dir / "dist"
    build_dir.mkdir(parents=True, exist_ok=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    log_path = build_dir / "aclfiber-build.log"
    with open(log_path, "w") as log:
        _run(
            [
                "cmake",
                "-S",
                root / "buildscripts",
                "-B",
                build_dir,
                f"-DSPECIMEN={specimen_dir}",
                f"-DPython3_EXECUTABLE={sys.executable}",
                f"-DFMU_OUTPUT_DIR={out_dir.resolve()}",
                "-DCMAKE_BUILD_TYPE=Release",
            ],
            log,
            verbose,
            progress,
        )
        # the fmus target builds what the FMUs need (not the C tests)
        _run(
            ["cmake", "--build", build_dir, "--target", "fmus", "-j", str(jobs)],
            log,
            verbose,
            progress,
        )
    result = {}
    for version in (2, 3):
        path = out_dir / f"ACLFiber_fmi{version}.fmu"
        if not path.is_file():
            raise BuildError(f"the build produced no {path.name} in {out_dir} (log: {log_path})")
        result[version] = path
    return result


def build_fmu(
    specimen_dir, out_dir=None, fmi_version=2, build_dir=None, jobs=2, verbose=False, progress=None
):
    """Build the FMUs for a specimen and return the path of the requested one."""
    if int(fmi_version) not in (2, 3):
        raise ValueError("fmi_version must be 2 or 3")
    return build_fmus(specimen_dir, out_dir, build_dir, jobs, verbose, progress)[int(fmi_version)]
