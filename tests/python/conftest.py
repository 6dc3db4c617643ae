"""The fixtures the Python tests share (paths and helpers: fmus.py)."""

import ctypes
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

from fmus import CORE, FMUS, KNEES, SPECIMEN, c_library, require


def _descriptions(paths):
    require(*paths.values())
    return {v: read_model_description(str(f)) for v, f in paths.items()}


def _unzipped(paths, folder):
    require(*paths.values())
    return {v: Path(extract(str(f), unzipdir=str(folder / f"fmi{v}"))) for v, f in paths.items()}


@pytest.fixture(scope="module")
def md():
    """{2: model description, 3: ...} of the ACLFiber FMUs."""
    return _descriptions(FMUS)


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory):
    """{2: folder, 3: folder} with the ACLFiber FMUs extracted, for this module."""
    return _unzipped(FMUS, tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="module")
def knee_md():
    """{2: model description, 3: ...} of the ACLKnee FMUs."""
    return _descriptions(KNEES)


@pytest.fixture(scope="module")
def knee_unzipped(tmp_path_factory):
    """{2: folder, 3: folder} with the ACLKnee FMUs extracted, for this module."""
    return _unzipped(KNEES, tmp_path_factory.mktemp("knee"))


@pytest.fixture(scope="module")
def specimen():
    """The default specimen (data/specimens/human_lenhart2015)."""
    from aclfiber.specimen import load_specimen

    return load_specimen(SPECIMEN)


@pytest.fixture(scope="module")
def prom_poses():
    """(n, 12) FMU inputs along the default specimen's default trajectory."""
    from aclfiber.trajectory import load_trajectory

    return load_trajectory(SPECIMEN).pose_vectors()


@pytest.fixture
def straight_specimen(tmp_path):
    """A folder with the default specimen, every fiber replaced by the
    straight strand between its two attachments (its reference strain and
    properties kept): at the acquisition pose a straight fiber is at uniform
    strain, an equilibrium, where a curved fiber's resampled polygon is not."""
    from aclfiber.specimen import Fiber, load_specimen, write_specimen

    spec = load_specimen(SPECIMEN)
    spec.fibers = [
        Fiber(
            f.name,
            f.points[[0, -1]].copy(),
            f.ref_strain,
            f.stiffness,
            f.transition_strain,
            f.damping,
        )
        for f in spec.fibers
    ]
    spec.name = "straight"
    folder = tmp_path / "straight"
    folder.mkdir(parents=True)
    write_specimen(folder, spec)
    return folder


class _CFiber(ctypes.Structure):
    """AclFiberData of fmu_src/core/acl_specimen.h, field for field."""

    _fields_ = [
        ("name", ctypes.c_char * 64),
        ("nPoints", ctypes.c_int),
        ("points", ctypes.POINTER(ctypes.c_double)),
        ("refStrain", ctypes.c_double),
        ("given", ctypes.c_uint),
        ("stiffness", ctypes.c_double),
        ("transitionStrain", ctypes.c_double),
        ("damping", ctypes.c_double),
    ]


class _CParameter(ctypes.Structure):
    """AclSpecimenParameter of fmu_src/core/acl_specimen.h, field for field."""

    _fields_ = [("name", ctypes.c_char * 64), ("value", ctypes.c_double)]


class _CSpecimen(ctypes.Structure):
    """AclSpecimen of fmu_src/core/acl_specimen.h, field for field."""

    _fields_ = [
        ("name", ctypes.c_char * 64),
        ("nFibers", ctypes.c_int),
        ("fibers", ctypes.POINTER(_CFiber)),
        ("acquisitionPose", ctypes.c_double * 12),
        ("nTrajectories", ctypes.c_int),
        ("nParameters", ctypes.c_int),
        ("parameters", ctypes.POINTER(_CParameter)),
    ]


# the ACL_FIBER_* bits of AclFiberData.given -> (C field, Fiber attribute)
_C_PROPERTIES = {
    1: ("stiffness", "stiffness"),
    2: ("transitionStrain", "transition_strain"),
    4: ("damping", "damping"),
}


@pytest.fixture(scope="module")
def cparser(tmp_path_factory):
    """parse(data) of the C specimen reader (fmu_src/core/specimen*.c and the
    rotation checks of pose.c and the number texts it uses), through ctypes."""
    sources = sorted(p.name for p in CORE.glob("specimen*.c")) + ["pose.c", "number_text.c"]
    lib = c_library(tmp_path_factory.mktemp("cspec"), "libaclspecimen", *sources)
    lib.acl_specimen_parse.argtypes = [
        ctypes.c_char_p,
        ctypes.c_size_t,
        ctypes.c_char_p,
        ctypes.POINTER(_CSpecimen),
        ctypes.c_char_p,
        ctypes.c_size_t,
    ]
    lib.acl_specimen_parse.restype = ctypes.c_int
    lib.acl_specimen_free.argtypes = [ctypes.POINTER(_CSpecimen)]

    def parse(data: bytes):
        """(None, specimen dict) or (error message, None)."""
        spec = _CSpecimen()
        err = ctypes.create_string_buffer(1024)
        rc = lib.acl_specimen_parse(data, len(data), b"c.txt", ctypes.byref(spec), err, 1024)
        if rc != 0:
            return err.value.decode("latin-1"), None
        fibers = []
        for i in range(spec.nFibers):
            f = spec.fibers[i]
            pts = np.ctypeslib.as_array(f.points, shape=(f.nPoints * 3,)).reshape(-1, 3).copy()
            props = {
                attr: (getattr(f, field) if f.given & bit else None)
                for bit, (field, attr) in _C_PROPERTIES.items()
            }
            assert f.given & ~7 == 0, f"unknown bits in given: {f.given:#x}"
            fibers.append((f.name.decode(), pts, f.refStrain, props))
        parameters = [
            (spec.parameters[i].name.decode(), spec.parameters[i].value)
            for i in range(spec.nParameters)
        ]
        result = dict(
            name=spec.name.decode(),
            fibers=fibers,
            pose=list(spec.acquisitionPose),
            n_trajectories=spec.nTrajectories,
            parameters=parameters,
        )
        lib.acl_specimen_free(ctypes.byref(spec))
        return None, result

    return parse
