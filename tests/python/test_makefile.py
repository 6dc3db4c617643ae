"""The Makefile: `make clean` removes what the build and the commands made
and leaves every tracked file (run on a scratch tree with the Makefile, the
committed reports under results/ as `git ls-files results` lists them, and
files as the build and the commands leave them); `make fmu SPECIMEN=...` of
another specimen builds and writes beside the default build, never over it
(its commands, printed by make -n)."""

import shutil
import subprocess

import pytest

from fmus import REPO


def test_make_clean_keeps_tracked_files(tmp_path):
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout: the tracked files are unknown")
    tracked = subprocess.run(
        ["git", "ls-files", "results"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    assert tracked, "no committed reports under results/"
    shutil.copy(REPO / "Makefile", tmp_path / "Makefile")
    made = [
        "build/x.o",
        "build-sanitize/y",
        "dist/ACLFiber_fmi2.fmu",
        "python/build/lib/z.py",
        "results/prom/prom.csv",
        "results/bench/work_precision.png",
        "results/sweep/s/samples.csv",
    ]
    for rel in tracked + made:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(rel)
    subprocess.run(["make", "-s", "clean"], cwd=tmp_path, check=True, capture_output=True)
    for rel in tracked:
        assert (tmp_path / rel).read_text() == rel, rel
    for rel in made:
        assert not (tmp_path / rel).exists(), rel
    assert not (tmp_path / "results" / "prom").exists()


def _commands(*args):
    return subprocess.run(
        ["make", "-n", "fmu", *args], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout


def test_another_specimens_fmus_go_beside_the_default_ones():
    default = _commands()
    assert f"-DFMU_OUTPUT_DIR={REPO}/dist " in default and "-B build " in default
    pig = _commands("SPECIMEN=data/specimens/pig_synthetic")
    assert f"-DFMU_OUTPUT_DIR={REPO}/dist/pig_synthetic " in pig, pig
    assert "-B build/specimens/pig_synthetic " in pig and "-B build " not in pig
