"""The aclfiber package built as a wheel (python/setup.py: CMake builds the
default specimen's FMUs into it and copies the sources), installed into a
fresh venv and used from a folder outside the clone:

* ``aclfiber.fmu_path`` finds the FMUs the package carries;
* ``aclfiber.fmu.open_fmu()`` with no path opens the FMI 2 one, whose
  outputs at initialization equal those of the clone's dist/ FMU, built by
  ``make fmu`` from the same sources (bit for bit: same code, same flags);
* ``aclfiber prom`` runs the default specimen's PROM with the packaged FMU;
* ``aclfiber build --specimen`` builds another specimen's FMUs from the
  sources the package carries.

The wheel is built without build isolation (the build requirements are
those of make setup's .venv); the fresh venv gets the wheel alone and sees
.venv's site-packages for the dependencies through a .pth file (not .venv's
editable aclfiber, whose finder is a .pth of .venv's own)."""

import json
import site
import subprocess
import sys

import pytest

from fmus import FMU2, PIG, REPO, require

from aclfiber import fmu as fmu_mod

OUTPUTS = ["ligament.force", "tibia.F[1]", "tibia.F[2]", "tibia.F[3]", "fiber[5].force"]
PROBE = f"""
import json, aclfiber
from aclfiber import fmu
paths = {{v: str(aclfiber.fmu_path(v)) for v in (2, 3)}}
with fmu.open_fmu() as f:
    values = [float(x) for x in f.read_reals({OUTPUTS!r})]
print(json.dumps({{"paths": paths, "module": aclfiber.__file__, "values": values}}))
"""


def _run(cmd, cwd, timeout=900):
    p = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
    assert p.returncode == 0, f"{cmd}: exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p.stdout


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    require()
    tmp = tmp_path_factory.mktemp("wheel")
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + ["-w", tmp / "wheels", REPO / "python"],
        cwd=tmp,
    )
    (wheel,) = (tmp / "wheels").glob("aclfiber-*.whl")
    env = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", env], cwd=tmp)
    py = env / "bin" / "python"
    purelib = _run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], tmp)
    with open(f"{purelib.strip()}/dependencies.pth", "w") as f:
        f.write("\n".join(site.getsitepackages()) + "\n")
    _run([py, "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel], cwd=tmp)
    return env, tmp / "work", wheel


def test_wheel_carries_the_fmus_and_the_sources(venv):
    import zipfile

    names = set(zipfile.ZipFile(venv[2]).namelist())
    for name in ("ACLFiber_fmi2.fmu", "ACLFiber_fmi3.fmu", "ACLKnee_fmi2.fmu", "ACLDrawer.ssp"):
        assert f"aclfiber/fmus/{name}" in names
    assert "aclfiber/source/buildscripts/CMakeLists.txt" in names
    assert "aclfiber/source/fmu_src/core/newton.c" in names
    assert "aclfiber/source/data/specimens/human_lenhart2015/specimen.txt" in names


def test_packaged_fmu_opens_outside_the_clone(venv):
    env, work, _ = venv
    work.mkdir(exist_ok=True)
    got = json.loads(_run([env / "bin" / "python", "-c", PROBE], cwd=work))
    assert str(REPO) not in got["module"], got["module"]  # the wheel's aclfiber, not the clone's
    for v in ("2", "3"):
        assert got["paths"][v].startswith(str(env)), got["paths"]
    with fmu_mod.open_fmu(FMU2) as f:
        expect = [float(x) for x in f.read_reals(OUTPUTS)]
    assert got["values"] == expect


def test_prom_from_the_wheel(venv):
    env, work, _ = venv
    work.mkdir(exist_ok=True)
    _run([env / "bin" / "aclfiber", "prom", "--out", "prom", "--no-plots", "-q"], cwd=work)
    summary = json.loads((work / "prom" / "summary.json").read_text())
    assert summary["fmu"].startswith(str(env)), summary["fmu"]  # the packaged FMU
    assert not (work / "build").exists()  # the packaged FMU, nothing built


def test_build_another_specimen_from_the_wheel(venv):
    env, work, _ = venv
    work.mkdir(exist_ok=True)
    out = _run([env / "bin" / "aclfiber", "build", "--specimen", PIG], cwd=work).split()
    paths = [(work / p).resolve() for p in out]  # build/specimens/<name>/dist of the folder
    assert [p.name for p in paths] == ["ACLFiber_fmi2.fmu", "ACLFiber_fmi3.fmu"]
    assert all(p.is_relative_to(work / "build" / "specimens") for p in paths), out
    assert fmu_mod.fiber_count(paths[0]) == 9
