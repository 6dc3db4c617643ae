"""buildscripts/system_deps.sh, the Makefile's check of the Debian packages
no wheel provides: on a machine without them and without a way to install
them (here: a PATH with no apt-get, clang or valgrind), it stops with exit
code 1 and the exact apt-get line; with them it passes.  The install branch
(root with apt-get) is what CI's fresh machine and the bare-chroot run of
docs/tests.md exercise."""

import os
import shutil
import subprocess
import sys

import pytest

from fmus import REPO

SCRIPT = REPO / "buildscripts" / "system_deps.sh"


def _bin(tmp_path, *tools):
    """A folder of links to the given tools (and what the script itself runs)."""
    folder = tmp_path / "bin"
    folder.mkdir()
    for tool in ("bash", "id", *tools):
        os.symlink(shutil.which(tool), folder / tool)
    return folder


def _run(folder, target):
    env = {"PATH": str(folder), "PYTHON": sys.executable}
    return subprocess.run(
        ["bash", str(SCRIPT), target], env=env, capture_output=True, text=True, timeout=60
    )


def test_missing_packages_name_the_install_line(tmp_path):
    p = _run(_bin(tmp_path), "test")
    assert p.returncode == 1, p.stdout + p.stderr
    assert "apt-get install -y -q clang valgrind unzip" in p.stderr, p.stderr


def test_demo_needs_no_test_tools(tmp_path):
    p = _run(_bin(tmp_path), "demo")
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.mark.skipif(
    not all(map(shutil.which, ("clang", "valgrind", "unzip"))),
    reason="clang, valgrind or unzip absent",
)
def test_present_packages_pass(tmp_path):
    p = _run(_bin(tmp_path, "clang", "valgrind", "unzip"), "test")
    assert p.returncode == 0, p.stdout + p.stderr


def test_unknown_target_is_a_usage_error(tmp_path):
    p = _run(_bin(tmp_path), "bench")
    assert p.returncode == 2 and "usage" in p.stderr
