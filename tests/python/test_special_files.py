"""Special files where a specimen or trajectory file belongs (issue 13): a
named pipe, a device or a directory is refused by name, before it is opened,
by the FMUs (the `specimen` parameter, a folder's specimen.txt, the embedded
resources/specimen.txt) and by the Python loaders.

Opening a named pipe for reading blocks until a writer comes: before the fix
ExitInitializationMode never returned.  So each case runs in a child
process with a timeout, and a hang fails the test instead of stalling CI.

Without the FMUs the FMU tests are skipped, unless ACL_REQUIRE_FMU is set.
"""

import os
import shutil
from pathlib import Path

import pytest

from fmus import SPECIMEN, run_child

TIMEOUT_S = 60
PIPE_PHRASE = "is not a regular file (a pipe, a device or a socket)"

pytestmark = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes here")

# The child: initialize FMU `folder` (FMI `version`) with `specimen` (or the
# embedded one if empty) and print the status and the log.
_FMU_CHILD = """
import sys
sys.path.insert(0, sys.argv[4])
from fmpy import read_model_description
from slave import Slave, status_of
version, folder, specimen = int(sys.argv[1]), sys.argv[2], sys.argv[3]
s = Slave(version, read_model_description(folder), folder)
s.enter_init()
if specimen:
    s.fmu.setString([s.v["specimen"]], [specimen])
print("status", status_of(s.fmu.exitInitializationMode))
print(s.log())
"""


def _child(code: str, *args) -> str:
    return run_child(code, *args, timeout=TIMEOUT_S)  # a hang fails the test


def _initialize(version, folder, specimen="") -> str:
    return _child(_FMU_CHILD, version, folder, specimen, Path(__file__).parent)


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "specimen pipe.txt"
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("version", [2, 3])
def test_pipe_as_specimen_parameter(unzipped, fifo, version):
    out = _initialize(version, unzipped[version], fifo)
    assert "status 3" in out and f"{fifo}:0: {PIPE_PHRASE}" in out, out


@pytest.mark.parametrize("version", [2, 3])
def test_pipe_in_specimen_folder(unzipped, tmp_path, version):
    """A folder whose specimen.txt is a pipe: the pipe is named."""
    folder = tmp_path / "folder"
    folder.mkdir()
    os.mkfifo(folder / "specimen.txt")
    out = _initialize(version, unzipped[version], folder)
    assert "status 3" in out and f"{folder / 'specimen.txt'}:0: {PIPE_PHRASE}" in out, out


@pytest.mark.parametrize("version", [2, 3])
def test_pipe_as_embedded_specimen(unzipped, tmp_path, version):
    copy = shutil.copytree(unzipped[version], tmp_path / "fmu")
    resource = copy / "resources" / "specimen.txt"
    resource.unlink()
    os.mkfifo(resource)
    out = _initialize(version, copy)
    assert "status 3" in out and f"{resource}:0: {PIPE_PHRASE}" in out, out


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
@pytest.mark.parametrize("version", [2, 3])
def test_device_as_specimen(unzipped, version):
    """/dev/zero never ends: refused at once, not after 64 MiB of zeros."""
    out = _initialize(version, unzipped[version], "/dev/zero")
    assert "status 3" in out and f"/dev/zero:0: {PIPE_PHRASE}" in out, out


def test_directory_is_named(unzipped, tmp_path):
    """A folder without specimen.txt is not a specimen file."""
    out = _initialize(2, unzipped[2], tmp_path)
    assert "status 3" in out and f"{tmp_path}:0: is not a regular file (a directory)" in out


def test_good_specimen_still_loads(unzipped):
    """The check refuses no regular file: the default specimen's folder and file."""
    for spec in (SPECIMEN, SPECIMEN / "specimen.txt"):
        out = _initialize(2, unzipped[2], spec)
        assert "status 0" in out, out


_PY_CHILD = """
import sys
from aclfiber.specimen import SpecimenError, load_specimen
from aclfiber.trajectory import load_trajectory
kind, path = sys.argv[1], sys.argv[2]
try:
    if kind == "specimen":
        load_specimen(path)
    else:
        load_trajectory(load_specimen(sys.argv[3]), path)
except SpecimenError as e:
    print("refused", e)
"""


@pytest.mark.parametrize("kind", ["specimen", "trajectory"])
def test_python_loaders_refuse_a_pipe(fifo, kind):
    out = _child(_PY_CHILD, kind, fifo, SPECIMEN)
    assert f"refused {fifo}:0: {PIPE_PHRASE}" in out, out
