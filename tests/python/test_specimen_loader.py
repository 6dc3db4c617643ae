"""The Python specimen and trajectory readers (python/aclfiber/specimen.py,
trajectory.py) against the format of data/README.md.

* both shipped specimens load, with their trajectories;
* each kind of malformed file is rejected as "FILE:LINE: problem" with the
  LINE the format prescribes;
* the trajectory pipeline X_i = T_i T0^-1 A, checked against moving a tibial
  point by hand;
* write/load round trip;
* random byte mutations of a valid file raise nothing but SpecimenError;
* where gcc is available, the C reader (fmu_src/core/specimen.c, through
  ctypes) accepts and rejects the same files, at the same line, with the same
  points to the bit.
"""

import math
import random
import re

import numpy as np
import pytest

from fmus import REPO

from aclfiber import jam  # noqa: E402
from aclfiber.specimen import (  # noqa: E402
    Fiber,
    Specimen,
    SpecimenError,
    format_specimen,
    load_specimen,
    parse_specimen,
    spline_length,
    write_specimen,
)
from aclfiber.trajectory import (  # noqa: E402
    HEADER,
    TrajectoryError,
    invert_pose,
    load_trajectory,
    pose,
    pose_to_vector,
    rot_x,
    rot_y,
    rot_z,
    vector_to_pose,
    write_trajectory,
)

SPECIMENS = REPO / "data" / "specimens"

VALID = """\
# a small valid specimen
aclfiber-specimen 1
name test_specimen
units mm
acquisition_pose 1 2 3  0 -1 0  1 0 0  0 0 1
sensor_reference 10 20 30  1 0 0  0 0 -1  0 1 0
parameter stiffness 75000
parameter mass 0.035
fibers 3
fiber A 3 0
0 0 0
1 -5 0.5
2 -10 1
fiber B 2 0.02    # straight
3 0 0
4 -10 0
fiber C 4 -0.1
-1 0 0
-0.5 -3 0.2
0 -6 0.3
0.5 -10 0
end
"""


def message_line(exc: Exception) -> int:
    m = re.match(r"^(.*):(\d+): \S", str(exc))
    assert m, f"not 'FILE:LINE: problem': {exc}"
    return int(m.group(2))


def reject(text, line, filename="spec.txt"):
    with pytest.raises(SpecimenError) as info:
        parse_specimen(text, filename)
    assert str(info.value).startswith(f"{filename}:{line}: "), str(info.value)
    return str(info.value)


# ---------------------------------------------------------------------------
# The shipped specimens


@pytest.mark.parametrize("folder", ["human_lenhart2015", "pig_synthetic"])
def test_shipped_specimens_load(folder):
    spec = load_specimen(SPECIMENS / folder)
    traj = load_trajectory(spec)
    # human_lenhart2015 keeps OpenSim's metres (its attachments read back bit for bit)
    assert (
        spec.name == folder
        and spec.units == {"human_lenhart2015": "m", "pig_synthetic": "mm"}[folder]
    )
    assert spec.path == SPECIMENS / folder / "specimen.txt"
    assert len({f.name for f in spec.fibers}) == len(spec.fibers)
    for fb in spec.fibers:
        assert fb.points.ndim == 2 and fb.points.shape[1] == 3 and len(fb.points) >= 2
        assert 0.015 < fb.rest_length < 0.05, fb.name  # metres
        assert -0.9 < fb.ref_strain < 1
    for T in (spec.acquisition_pose, spec.sensor_reference, *traj.tibia_poses):
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        assert np.allclose(T[3], [0, 0, 0, 1])
    assert traj.tibia_poses.shape == (len(traj), 4, 4) and traj.flexion_deg.shape == (len(traj),)
    assert abs(np.linalg.norm(traj.tibia_poses[:, :3, 3], axis=1)).max() < 0.1  # m, not mm
    # a stiffness for every fiber: the whole ligament's, or each fiber's own
    assert "stiffness" in spec.parameters or all(f.stiffness is not None for f in spec.fibers)


JAM = jam.reference_dir()


def _jam_acl_strands():
    """{PL1..PL6, AM1..AM6: (femoral point, tibial point, linear_stiffness,
    slack_length)} read from OpenSim JAM's lenhart2015 model excerpt, directly
    (not through data/scripts/make_lenhart2015.py)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(JAM / "lenhart2015_knee_excerpt.xml").getroot()
    strands = {}
    for lig in root.iter("Blankevoort1991Ligament"):
        m = re.fullmatch(r"ACL(pl|am)(\d)", lig.get("name"))
        if not m:
            continue
        pts = {
            pp.findtext("socket_parent_frame"): [float(v) for v in pp.findtext("location").split()]
            for pp in lig.iter("PathPoint")
        }
        strands[m.group(1).upper() + m.group(2)] = (
            pts["/bodyset/femur_distal_r"],
            pts["/bodyset/tibia_proximal_r"],
            float(lig.findtext("linear_stiffness")),
            float(lig.findtext("slack_length")),
        )
    return strands


def test_lenhart_specimen():
    """The rebuilt default specimen against OpenSim JAM's lenhart2015 itself:
    12 strands with its attachments to the bit, its stiffness, its slack
    lengths as rest lengths, Blankevoort with OpenSim's transition strain 0.06
    and no damping of its own (the FMU's `damping` applies); its passive flexion as the default
    trajectory (data/specimens/human_lenhart2015/README.md)."""
    if not (JAM / "lenhart2015_knee_excerpt.xml").exists():
        pytest.skip(f"{JAM} missing: no reference to compare with")
    spec = load_specimen(SPECIMENS / "human_lenhart2015")
    jam = _jam_acl_strands()
    assert len(jam) == 12 and len(spec.fibers) == 12
    assert sorted(f.name for f in spec.fibers) == sorted(jam)
    assert spec.units == "m"
    assert np.array_equal(spec.acquisition_pose, np.eye(4))  # the zero pose
    assert np.array_equal(spec.sensor_reference, np.eye(4))
    assert spec.parameters == {"axialLaw": 2.0, "transitionStrain": 0.06}
    assert spec.trajectories == ["passive_flexion", "anterior_laxity", "anterior_laxity_acld"]
    for fb in spec.fibers:
        F, B, k, slack = jam[fb.name]
        assert fb.points[0].tolist() == F and fb.points[-1].tolist() == B, fb.name
        assert fb.stiffness == k == 820.0
        assert fb.transition_strain == 0.06
        assert fb.damping is None
        assert fb.rest_length == pytest.approx(slack, rel=1e-9), fb.name
        chord = float(np.linalg.norm(np.subtract(B, F)))
        if chord >= slack:  # taut at the zero pose: the straight strand of OpenSim
            assert len(fb.points) == 2 and fb.ref_strain == pytest.approx(
                chord / slack - 1, rel=1e-12
            )
        else:  # slack: a bow whose curve is as long as the slack length
            assert len(fb.points) == 9 and abs(fb.ref_strain) < 1e-9
            assert fb.digitized_length > chord

    # the default trajectory: JAM's passive flexion, row for row
    traj = load_trajectory(spec)
    assert traj.name == "passive_flexion"
    knee = np.loadtxt(JAM / "passive_flexion_knee.csv", delimiter=",", skiprows=1)
    assert len(traj) == len(knee) == 251
    assert traj.time_s is not None and np.allclose(traj.time_s, knee[:, 0], rtol=0, atol=1e-12)
    assert np.allclose(traj.flexion_deg, np.degrees(knee[:, 1]), rtol=0, atol=1e-9)
    assert traj.flexion_deg[0] == 0 and traj.flexion_deg[-1] == pytest.approx(90.0, abs=1e-4)
    assert np.allclose(traj.tibia_poses[:, :3, 3], knee[:, 4:7], rtol=0, atol=1e-15)
    assert np.array_equal(traj.tibia_poses[0], np.eye(4))
    for name in spec.trajectories:
        other = load_trajectory(spec, name) if name != "passive_flexion" else traj
        assert other.name == name and len(other) > 1


def test_pig_specimen():
    spec = load_specimen(SPECIMENS / "pig_synthetic")
    traj = load_trajectory(spec)
    assert len(spec.fibers) == 9 and spec.fibers[0].name.endswith("medial")
    assert all(6 <= len(f.points) <= 12 and f.ref_strain == 0 for f in spec.fibers)
    assert spec.parameters == {"stiffness": 75000.0, "mass": 0.035, "particlesPerFiber": 20.0}
    assert not np.allclose(spec.sensor_reference, np.eye(4))
    assert traj.flexion_deg[0] == 140 and traj.flexion_deg[-1] == 0
    # the first sample is the digitization pose: T_1 = T0, so X_1 = A
    assert np.allclose(traj.sensor_poses[0], spec.sensor_reference, atol=1e-12)
    assert np.allclose(traj.tibia_poses[0], spec.acquisition_pose, atol=1e-12)


# ---------------------------------------------------------------------------
# Malformed files: each rejected with FILE:LINE


def test_valid_text_parses():
    spec = parse_specimen(VALID, "v.txt")
    assert [f.name for f in spec.fibers] == ["A", "B", "C"]
    assert [f.ref_strain for f in spec.fibers] == [0.0, 0.02, -0.1]
    assert spec.fibers[0].points[1].tolist() == [1 * 0.001, -5 * 0.001, 0.5 * 0.001]
    assert spec.acquisition_pose[:3, 3].tolist() == [0.001, 0.002, 0.003]
    assert spec.parameters == {"stiffness": 75000.0, "mass": 0.035}


def _lines(text):
    return text.split("\n")


def _replace_line(text, number, new):
    lines = _lines(text)
    lines[number - 1] = new
    return "\n".join(lines)


N_VALID_LINES = len(VALID.split("\n")) - 1  # 22: ends with LF


CASES = {
    # name: (text, LINE of the error)
    "empty file": ("", 1),
    "blank file": ("\n\n  \n", 3),
    "truncated in a fiber": ("\n".join(_lines(VALID)[:13]) + "\n", 13),
    "truncated before end": (VALID.replace("end\n", ""), N_VALID_LINES - 1),
    "missing end": (VALID.replace("end\n", "# no end\n"), N_VALID_LINES),
    "bad header": (VALID.replace("aclfiber-specimen 1", "aclfiber-spec 1"), 2),
    "bad version": (VALID.replace("aclfiber-specimen 1", "aclfiber-specimen 1.0"), 2),
    "header with 3 tokens": (VALID.replace("aclfiber-specimen 1", "aclfiber-specimen 1 x"), 2),
    "byte-order mark": ("\ufeff" + VALID, 1),
    "unknown keyword": (VALID.replace("units mm", "units mm\ncolour red"), 5),
    "duplicated name": (VALID.replace("units mm", "units mm\nname again"), 5),
    "duplicated pose": (
        VALID.replace("parameter mass", "acquisition_pose 0 0 0 1 0 0 0 1 0 0 0 1\nparameter mass"),
        8,
    ),
    "duplicated parameter": (VALID.replace("parameter mass 0.035", "parameter stiffness 1"), 8),
    "bad units": (VALID.replace("units mm", "units cm"), 4),
    "units with 2 values": (VALID.replace("units mm", "units mm m"), 4),
    "missing units": (VALID.replace("units mm\n", ""), 8),
    "missing name": (VALID.replace("name test_specimen\n", ""), 8),
    "name with a space-less bad byte": (
        VALID.replace("name test_specimen", "name test/specimen"),
        3,
    ),
    "name too long": (VALID.replace("name test_specimen", "name " + "n" * 64), 3),
    "fibers 0": (VALID.replace("fibers 3", "fibers 0"), 9),
    "fibers 65": (VALID.replace("fibers 3", "fibers 65"), 9),
    "fibers +3": (VALID.replace("fibers 3", "fibers +3"), 9),
    "more fibers declared": (VALID.replace("fibers 3", "fibers 4"), N_VALID_LINES),
    "fewer fibers declared": (VALID.replace("fibers 3", "fibers 2"), 17),
    "more points declared": (VALID.replace("fiber A 3 0", "fiber A 4 0"), 14),
    "fewer points declared": (VALID.replace("fiber A 3 0", "fiber A 2 0"), 13),
    "one-point fiber": (VALID.replace("fiber B 2 0.02", "fiber B 1 0.02"), 14),
    "100001 points": (VALID.replace("fiber B 2 0.02", "fiber B 100001 0.02"), 14),
    "point with 2 values": (VALID.replace("1 -5 0.5", "1 -5"), 12),
    "point with 4 values": (VALID.replace("1 -5 0.5", "1 -5 0.5 7"), 12),
    "non-numeric coordinate": (VALID.replace("1 -5 0.5", "1 -5 abc"), 12),
    "nan": (VALID.replace("1 -5 0.5", "1 nan 0.5"), 12),
    "inf": (VALID.replace("1 -5 0.5", "inf -5 0.5"), 12),
    "overflow": (VALID.replace("1 -5 0.5", "1e400 -5 0.5"), 12),
    "hex float": (VALID.replace("1 -5 0.5", "0x1p3 -5 0.5"), 12),
    "underscore": (VALID.replace("1 -5 0.5", "1_0 -5 0.5"), 12),
    "decimal comma": (VALID.replace("1 -5 0.5", "1 -5 0,5"), 12),
    "coincident points": (VALID.replace("1 -5 0.5", "0 0 0"), 12),
    "nearly coincident points": (VALID.replace("1 -5 0.5", "0 0 0.0000009"), 12),
    "duplicate fiber names": (VALID.replace("fiber C 4", "fiber A 4"), 17),
    "closed loop": (VALID.replace("0.5 -10 0", "-1 0 0"), 17),
    "fiber folds back": (VALID.replace("0 -6 0.3", "-1 0.5 0.1"), 17),
    "fiber over twice its chord": (
        VALID.replace(
            "fiber C 4 -0.1\n-1 0 0\n-0.5 -3 0.2\n0 -6 0.3\n0.5 -10 0",
            "fiber C 6 -0.1\n0 0 0\n10 0 0\n10 10 0\n0 10 0\n0 0 1\n10 0 1",
        ),
        17,
    ),
    "acquisition_pose beyond 1 m": (
        VALID.replace("acquisition_pose 1 2 3", "acquisition_pose 1 2 3e6"),
        5,
    ),
    "refstrain 1": (VALID.replace("fiber B 2 0.02", "fiber B 2 1"), 14),
    "refstrain -0.9": (VALID.replace("fiber B 2 0.02", "fiber B 2 -0.9"), 14),
    "refstrain not a number": (VALID.replace("fiber B 2 0.02", "fiber B 2 x"), 14),
    "fiber with 3 tokens": (VALID.replace("fiber B 2 0.02", "fiber B 2"), 14),
    "rotation not orthonormal": (
        VALID.replace("0 -1 0  1 0 0  0 0 1", "0 -1 0  1 0.01 0  0 0 1"),
        5,
    ),
    "rotation is a reflection": (VALID.replace("0 -1 0  1 0 0  0 0 1", "0 -1 0  1 0 0  0 0 -1"), 5),
    "rotation scaled": (VALID.replace("1 0 0  0 0 -1  0 1 0", "2 0 0  0 0 -2  0 2 0"), 6),
    "pose with 12 tokens": (VALID.replace("1 2 3  0 -1 0", "1 2  0 -1 0"), 5),
    "header keyword after fibers": (
        VALID.replace("fiber A 3 0", "parameter late 1\nfiber A 3 0"),
        10,
    ),
    "point before the first fiber": (VALID.replace("fiber A 3 0", "0 0 0\nfiber A 3 0"), 10),
    "content after end": (VALID + "end\n", N_VALID_LINES + 1),
    "end with a value": (VALID.replace("\nend\n", "\nend now\n"), N_VALID_LINES),
    "end before fibers": ("aclfiber-specimen 1\nname x\nunits m\nend\n", 4),
    "fiber before fibers": ("aclfiber-specimen 1\nname x\nunits m\nfiber a 2 0\n", 4),
    "NUL byte in a comment": (VALID.replace("# straight", "# str\0aight"), 14),
    "NUL byte after end": (VALID + "\0\n", N_VALID_LINES + 1),
    "line too long": (VALID.replace("# a small valid specimen", "#" * 4097), 1),
    "CR inside a line": (VALID.replace("1 -5 0.5", "1 -5\r0.5"), 12),
    "form feed separator": (VALID.replace("1 -5 0.5", "1\f-5 0.5"), 12),
    "parameter name not an identifier": (VALID.replace("parameter mass", "parameter 2mass"), 8),
    "parameter value": (VALID.replace("parameter mass 0.035", "parameter mass 35g"), 8),
    # optional KEY VALUE pairs on a fiber line (line 14: fiber B)
    "fiber unknown property": (VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 stiffnes 5"), 14),
    "fiber property of another case": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 Damping 5"),
        14,
    ),
    "fiber duplicated property": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 damping 1 damping 2"),
        14,
    ),
    "fiber duplicated property, other between": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 stiffness 1 damping 2 stiffness 1"),
        14,
    ),
    "fiber odd token count": (VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 stiffness"), 14),
    "fiber four pairs": (
        VALID.replace(
            "fiber B 2 0.02", "fiber B 2 0.02 stiffness 1 damping 1 transitionStrain 0.1 damping 2"
        ),
        14,
    ),
    "fiber stiffness 0": (VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 stiffness 0"), 14),
    "fiber stiffness negative": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 stiffness -5"),
        14,
    ),
    "fiber stiffness above 1e9": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 stiffness 1.0000000000000002e9"),
        14,
    ),
    "fiber transitionStrain 0": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 transitionStrain 0"),
        14,
    ),
    "fiber transitionStrain above 0.5": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 transitionStrain 0.5000000000000001"),
        14,
    ),
    "fiber damping negative": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 damping -1e-300"),
        14,
    ),
    "fiber damping above 1e9": (VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 damping 1e10"), 14),
    "fiber property nan": (VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 damping nan"), 14),
    "fiber property overflow": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 stiffness 1e400"),
        14,
    ),
    "fiber property not a number": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 0.02 stiffness 5N"),
        14,
    ),
    "fiber property and a bad strain": (
        VALID.replace("fiber B 2 0.02", "fiber B 2 1 stiffness 0"),
        14,
    ),
    # 'trajectory NAME' header lines (line 5: after units)
    "trajectory without a name": (VALID.replace("units mm", "units mm\ntrajectory"), 5),
    "trajectory with 2 names": (VALID.replace("units mm", "units mm\ntrajectory a b"), 5),
    "trajectory name with a slash": (VALID.replace("units mm", "units mm\ntrajectory a/b"), 5),
    "trajectory name too long": (VALID.replace("units mm", "units mm\ntrajectory " + "t" * 64), 5),
    "duplicated trajectory": (
        VALID.replace("units mm", "units mm\ntrajectory a\ntrajectory b\ntrajectory a"),
        7,
    ),
    "trajectory after fibers": (VALID.replace("fiber A 3 0", "trajectory late\nfiber A 3 0"), 10),
    "too many trajectories": (
        VALID.replace("units mm", "units mm\n" + "\n".join(f"trajectory t{i}" for i in range(65))),
        5 + 64,
    ),
    "too many parameters": (
        VALID.replace(
            "fibers 3", "".join(f"parameter p{i} {i}\n" for i in range(255)) + "fibers 3"
        ),
        9 + 254,
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_rejected_with_file_and_line(case):
    text, line = CASES[case]
    reject(text, line)


ACCEPTED = {
    "CRLF line ends": VALID.replace("\n", "\r\n"),
    "no final LF": VALID.rstrip("\n"),
    "comment glued to a number": VALID.replace("1 -5 0.5", "1 -5 0.5#x"),
    "tabs and blank lines": VALID.replace("1 -5 0.5", "\t1\t-5   0.5\t\n\n"),
    "line of exactly 4096 bytes": VALID.replace("# a small valid specimen", "#" * 4096),
    "numbers of every form": VALID.replace("1 -5 0.5", "+1. -.5e1 5E-1"),
    "leading zeros in counts": VALID.replace("fibers 3", "fibers 003"),
    "underflow": VALID.replace("1 -5 0.5", "1 -5 0.5 # 1e-400 below").replace(
        "2 -10 1", "2 -10 1e-400"
    ),
    "256 parameters": VALID.replace(
        "fibers 3", "".join(f"parameter p{i} {i}\n" for i in range(254)) + "fibers 3"
    ),
    "non-ASCII in comments": VALID.replace("# straight", "# gerade \u00fc\u00e9"),
    "non-consecutive equal points (a square loop, 90 deg at each corner)": VALID.replace(
        "fiber C 4 -0.1\n-1 0 0\n-0.5 -3 0.2\n0 -6 0.3\n0.5 -10 0",
        "fiber C 6 -0.1\n0 0 0\n5 0 0\n5 5 0\n0 5 0\n0 0 0\n0 -20 0",
    ),
    "fiber properties at their bounds": VALID.replace(
        "fiber B 2 0.02", "fiber B 2 0.02 damping 0 stiffness 1e9 transitionStrain 0.5"
    ),
    "fiber properties, some": VALID.replace(
        "fiber A 3 0", "fiber A 3 0 transitionStrain 1e-300"
    ).replace("fiber C 4 -0.1", "fiber C 4 -0.1\tdamping 1e9  stiffness 4.9e-324"),
    "64 trajectories": VALID.replace(
        "units mm", "units mm\n" + "\n".join(f"trajectory t{i}" for i in range(64))
    ),
    "trajectory names of every character": VALID.replace(
        "fibers 3", "trajectory A-z_0.9\ntrajectory " + "T" * 63 + "\nfibers 3"
    ),
}


@pytest.mark.parametrize("case", sorted(ACCEPTED))
def test_accepted(case):
    parse_specimen(ACCEPTED[case], "ok.txt")


def test_fiber_properties_and_trajectories():
    spec = parse_specimen(ACCEPTED["fiber properties, some"], "p.txt")
    A, B, C = spec.fibers
    assert (A.stiffness, A.transition_strain, A.damping) == (None, 1e-300, None)
    assert (B.stiffness, B.transition_strain, B.damping) == (None, None, None)
    assert (C.stiffness, C.transition_strain, C.damping) == (5e-324, None, 1e9)
    spec = parse_specimen(ACCEPTED["fiber properties at their bounds"], "p.txt")
    assert (spec.fibers[1].stiffness, spec.fibers[1].transition_strain, spec.fibers[1].damping) == (
        1e9,
        0.5,
        0.0,
    )
    spec = parse_specimen(ACCEPTED["trajectory names of every character"], "p.txt")
    assert spec.trajectories == ["A-z_0.9", "T" * 63]
    assert parse_specimen(VALID).trajectories == []
    msg = reject(CASES["fiber odd token count"][0], 14)
    assert msg.endswith(
        "'fiber' takes NAME NPOINTS REFSTRAIN and optional KEY VALUE pairs "
        "(stiffness, transitionStrain, damping), got 4 values"
    ), msg
    assert "got 11 values" in reject(CASES["fiber four pairs"][0], 14)
    assert "unknown property 'stiffnes'" in reject(CASES["fiber unknown property"][0], 14)
    assert "duplicated property 'damping'" in reject(CASES["fiber duplicated property"][0], 14)
    assert "stiffness 0 is outside (0, 1e9]" in reject(CASES["fiber stiffness 0"][0], 14)
    assert "is outside (0, 0.5]" in reject(CASES["fiber transitionStrain above 0.5"][0], 14)
    assert "is outside [0, 1e9]" in reject(CASES["fiber damping negative"][0], 14)
    assert "duplicated trajectory 'a'" in reject(CASES["duplicated trajectory"][0], 7)
    assert "more than 64 trajectories" in reject(CASES["too many trajectories"][0], 69)


def test_load_errors(tmp_path):
    with pytest.raises(SpecimenError) as info:
        load_specimen(tmp_path / "missing")
    assert message_line(info.value) == 0
    big = tmp_path / "big.txt"
    with open(big, "wb") as f:
        f.write(VALID.encode())
        f.seek(64 * 1024 * 1024)  # one byte over 64 MiB
        f.write(b"\n")
    with pytest.raises(SpecimenError) as info:
        load_specimen(big)
    assert message_line(info.value) == 0 and str(big) in str(info.value)
    folder = tmp_path / "folder"
    folder.mkdir()
    (folder / "specimen.txt").write_text(VALID)
    assert load_specimen(folder).name == "test_specimen"
    (folder / "specimen.txt").write_text(VALID.replace("units mm", "units inch"))
    with pytest.raises(SpecimenError, match=re.escape(str(folder / "specimen.txt")) + ":4: "):
        load_specimen(folder)


def test_specimen_error_is_value_error():
    assert issubclass(SpecimenError, ValueError) and issubclass(TrajectoryError, SpecimenError)


# ---------------------------------------------------------------------------
# Trajectories


def _folder_with(tmp_path, specimen_text, trajectory_text):
    folder = tmp_path / "spec"
    folder.mkdir(exist_ok=True)
    (folder / "specimen.txt").write_text(specimen_text)
    (folder / "trajectory.csv").write_text(trajectory_text)
    return folder


def _row(flexion, r, R):
    return ",".join(repr(float(v)) for v in [flexion, *r, *np.asarray(R).ravel()])


def test_trajectory_pipeline_by_hand(tmp_path):
    """X_i = T_i T0^-1 A: a tibial point moved by X_i (from its tibia-frame
    coordinates) lands where the paper's P_i = T_i T0^-1 P puts it."""
    A_R, A_r = rot_z(0.3) @ rot_x(-0.2), np.array([1.0, 2.0, 3.0])  # mm
    T0_R, T0_r = rot_y(1.1) @ rot_z(-0.4), np.array([30.0, -120.0, 15.0])  # mm
    text = VALID.replace(
        "acquisition_pose 1 2 3  0 -1 0  1 0 0  0 0 1",
        "acquisition_pose " + " ".join(repr(float(v)) for v in [*A_r, *A_R.ravel()]),
    )
    text = text.replace(
        "sensor_reference 10 20 30  1 0 0  0 0 -1  0 1 0",
        "sensor_reference " + " ".join(repr(float(v)) for v in [*T0_r, *T0_R.ravel()]),
    )
    samples = [
        (10.0, rot_y(1.1) @ rot_z(-0.4), [30.0, -120.0, 15.0]),  # = T0
        (20.0, rot_x(0.5) @ rot_y(0.9), [25.0, -110.0, 20.0]),
        (30.0, rot_z(2.0) @ rot_x(1.0), [-40.0, 5.0, 60.0]),
    ]
    csv = HEADER + "\n" + "\n".join(_row(f, r, R) for f, R, r in samples) + "\n"
    spec = load_specimen(_folder_with(tmp_path, text, csv))
    traj = load_trajectory(spec)
    assert traj.flexion_deg.tolist() == [10.0, 20.0, 30.0]

    P = spec.fibers[0].points[-1]  # tibial insertion, femur frame, m
    # by hand, in mm, no helper: the point in the sensor frame at digitization
    P_mm = P * 1000.0
    in_sensor = T0_R.T @ (P_mm - T0_r)
    in_tibia = A_R.T @ (P_mm - A_r)  # the point in the tibia frame
    for (_, R, r), X, T in zip(samples, traj.tibia_poses, traj.sensor_poses):
        expected = (R @ in_sensor + np.asarray(r)) / 1000.0  # P_i = T_i T0^-1 P
        via_fmu_input = X[:3, :3] @ (in_tibia / 1000.0) + X[:3, 3]
        assert np.allclose(via_fmu_input, expected, atol=1e-12)
        assert np.allclose(T[:3, 3], np.asarray(r) / 1000.0) and np.allclose(T[:3, :3], R)
        v = pose_to_vector(X)
        assert v.shape == (12,) and np.array_equal(v[:3], X[:3, 3])
        assert np.array_equal(v[3:], X[:3, :3].ravel()) and np.array_equal(vector_to_pose(v), X)
    # the first sample is the digitization: X_1 = A
    assert np.allclose(traj.tibia_poses[0][:3, :3], A_R, atol=1e-12)
    assert np.allclose(traj.tibia_poses[0][:3, 3], A_r / 1000.0, atol=1e-15)
    assert traj.pose_vectors().shape == (3, 12)


def test_pose_helpers():
    # right-handed rotations: +90 deg about z takes x to y, about y takes z to x
    assert np.allclose(rot_z(math.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(rot_y(math.pi / 2) @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(rot_x(math.pi / 2) @ [0, 1, 0], [0, 0, 1])
    T = pose(rot_x(0.3) @ rot_z(1.2), [1, 2, 3])
    assert np.allclose(invert_pose(T) @ T, np.eye(4))


TRAJ_CASES = {
    "bad header": (
        "flexion,x,y,z,R11,R12,R13,R21,R22,R23,R31,R32,R33\n0,0,0,0,1,0,0,0,1,0,0,0,1\n",
        1,
    ),
    "header with spaces": (HEADER.replace(",", ", ") + "\n0,0,0,0,1,0,0,0,1,0,0,0,1\n", 1),
    "no rows": (HEADER + "\n", 1),
    "empty": ("", 1),
    "12 fields": (HEADER + "\n0,0,0,0,1,0,0,0,1,0,0,0,1\n0,0,0,1,0,0,0,1,0,0,0,1\n", 3),
    "non-numeric": (HEADER + "\n0,0,0,0,1,0,0,0,1,0,0,0,1\n5,x,0,0,1,0,0,0,1,0,0,0,1\n", 3),
    "nan": (HEADER + "\n0,0,nan,0,1,0,0,0,1,0,0,0,1\n", 2),
    "overflow": (HEADER + "\n0,0,1e999,0,1,0,0,0,1,0,0,0,1\n", 2),
    "not orthonormal": (HEADER + "\n0,0,0,0,1,0,0,0,1,0,0,0,1\n0,0,0,0,1,0.1,0,0,1,0,0,0,1\n", 3),
    "reflection": (HEADER + "\n0,0,0,0,1,0,0,0,1,0,0,0,-1\n", 2),
    "blank line": (HEADER + "\n0,0,0,0,1,0,0,0,1,0,0,0,1\n\n0,0,0,0,1,0,0,0,1,0,0,0,1\n", 3),
    "NUL": (HEADER + "\n0,0,0,0,1,0,0,0,1,0,0,0,1\0\n", 2),
}


@pytest.mark.parametrize("case", sorted(TRAJ_CASES))
def test_trajectory_rejected(tmp_path, case):
    text, line = TRAJ_CASES[case]
    folder = _folder_with(tmp_path, VALID, text)
    with pytest.raises(TrajectoryError) as info:
        load_trajectory(folder)
    msg = str(info.value)
    assert msg.startswith(f"{folder / 'trajectory.csv'}:{line}: "), msg


def test_trajectory_accepts_crlf_and_spaces(tmp_path):
    text = HEADER + "\r\n 0 , 1,2,3,1,0,0,0,1,0,0,0,1\r\n"
    traj = load_trajectory(_folder_with(tmp_path, VALID, text))
    assert len(traj) == 1


def test_trajectory_missing(tmp_path):
    folder = tmp_path / "s"
    folder.mkdir()
    (folder / "specimen.txt").write_text(VALID)
    with pytest.raises(TrajectoryError) as info:
        load_trajectory(folder)
    assert message_line(info.value) == 0


# ---------------------------------------------------------------------------
# Writing


def test_write_load_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    fibers = [
        # steps of ~4 mm along z, ~1 mm across: fibers that do not fold back
        Fiber(f"f{i}", np.cumsum(rng.normal(0, 0.001, (n, 3)) + [0, 0, 0.004], axis=0), e)
        for i, (n, e) in enumerate([(2, 0.0), (7, 0.05), (13, -0.2)])
    ]
    A = pose(rot_z(0.7) @ rot_y(-0.3), [0.001, -0.02, 0.003])
    T0 = pose(rot_x(2.0), [0.1, 0.2, -0.3])
    for units in ("mm", "m"):
        spec = Specimen("round_trip", units, fibers, A, T0, {"stiffness": 1.5e5, "mass": 0.035})
        path = write_specimen(tmp_path, spec, comment="written by a test\nsecond line")
        assert path == tmp_path / "specimen.txt"
        text = path.read_text()
        assert text.startswith("# written by a test\n# second line\naclfiber-specimen 1\n")
        back = load_specimen(tmp_path)
        assert back.name == spec.name and back.units == units and back.parameters == spec.parameters
        assert [f.name for f in back.fibers] == [f.name for f in fibers]
        assert [f.ref_strain for f in back.fibers] == [f.ref_strain for f in fibers]
        for a, b in zip(back.fibers, fibers):
            assert np.allclose(a.points, b.points, rtol=0, atol=1e-15)
        assert np.allclose(back.acquisition_pose, A, rtol=0, atol=1e-15)
        assert np.allclose(back.sensor_reference, T0, rtol=0, atol=1e-15)
        assert format_specimen(back) == format_specimen(spec)  # stable

    flex = [0.0, 10.0]
    Ts = [T0, pose(rot_y(0.2), [0.01, 0.02, 0.03])]
    write_trajectory(tmp_path, flex, Ts, scale=1.0)  # the specimen is in m now
    traj = load_trajectory(tmp_path)
    assert np.allclose(traj.sensor_poses, Ts, atol=1e-15)
    assert np.allclose(traj.tibia_poses[0], A, atol=1e-14)


def test_write_refuses_invalid(tmp_path):
    bad = Specimen("bad name", "mm", [Fiber("a", np.zeros((2, 3)), 0.0)])
    with pytest.raises(SpecimenError):
        write_specimen(tmp_path, bad)
    assert not (tmp_path / "specimen.txt").exists()


def test_spline_length():
    # straight: the chord, whatever the spacing of the points
    pts = np.array([[0, 0, 0], [0.1, 0, 0], [0.7, 0, 0], [1.0, 0, 0]]) * 0.01
    assert spline_length(pts) == pytest.approx(0.01, rel=1e-13)
    # a densely sampled quarter circle: close to pi r / 2
    t = np.linspace(0, math.pi / 2, 200)
    arc = np.c_[np.cos(t), np.sin(t), 0 * t]
    assert spline_length(arc) == pytest.approx(math.pi / 2, rel=1e-6)


# ---------------------------------------------------------------------------
# Fuzz: mutations raise SpecimenError or nothing

SPECIAL = [
    b"#",
    b"\0",
    b"\r",
    b"\n",
    b" ",
    b"\t",
    b"nan",
    b"1e400",
    b"-",
    b".",
    b"e",
    b"fiber",
    b"end",
    b"fibers",
    b"name",
    b"0",
    b"1",
    b"99999999999999999999",
    b"\xff",
    b"\xef\xbb\xbf",
    b"parameter",
    b"units",
]


def mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(7)
        i = rng.randrange(len(b) + 1) if b else 0
        if op == 0 and b:
            b[min(i, len(b) - 1)] = rng.randrange(256)
        elif op == 1:
            b[i:i] = bytes([rng.randrange(256)])
        elif op == 2 and b:
            del b[i : i + rng.randint(1, 8)]
        elif op == 3:
            b[i:i] = rng.choice(SPECIAL)
        elif op == 4:  # duplicate or drop a line
            lines = bytes(b).split(b"\n")
            k = rng.randrange(len(lines))
            if rng.random() < 0.5:
                lines.insert(k, lines[k])
            else:
                del lines[k]
            b = bytearray(b"\n".join(lines))
        elif op == 5:  # truncate
            b = b[:i]
        else:  # swap two tokens' bytes on a line
            lines = bytes(b).split(b"\n")
            k = rng.randrange(len(lines))
            toks = lines[k].split(b" ")
            if len(toks) > 1:
                a, c = rng.sample(range(len(toks)), 2)
                toks[a], toks[c] = toks[c], toks[a]
                lines[k] = b" ".join(toks)
            b = bytearray(b"\n".join(lines))
    return bytes(b)


def fuzz_corpus(n=1500, seed=1996):
    rng = random.Random(seed)
    bases = [VALID.encode(), (SPECIMENS / "pig_synthetic" / "specimen.txt").read_bytes()]
    return [mutate(rng.choice(bases), rng) for _ in range(n)]


def test_fuzz_only_specimen_errors():
    accepted = 0
    for k, data in enumerate(fuzz_corpus()):
        try:
            parse_specimen(data, "fuzz.txt")
            accepted += 1
        except SpecimenError as e:
            message_line(e)
        except Exception as e:  # pragma: no cover - the failure being tested for
            pytest.fail(f"mutation {k} raised {type(e).__name__}: {e}\n{data[:300]!r}")
    assert 0 < accepted < 1500  # the mutations hit both sides


# ---------------------------------------------------------------------------
# Parity with the C reader

# the C reader: the cparser fixture of conftest.py


def _compare(cparse, data: bytes, label: str):
    c_err, c_spec = cparse(data)
    try:
        py = parse_specimen(data, "c.txt")
        py_err = None
    except SpecimenError as e:
        py_err, py = str(e), None
    if c_err is not None or py_err is not None:
        assert c_err is not None and py_err is not None, (
            f"{label}: C says {c_err!r}, Python says {py_err!r}\n{data[:400]!r}"
        )
        c_line, p_line = c_err.split(":")[1], py_err.split(":")[1]
        assert c_line == p_line, f"{label}: C {c_err!r} vs Python {py_err!r}\n{data[:400]!r}"
        return False
    assert c_spec["name"] == py.name
    assert [f[0] for f in c_spec["fibers"]] == [f.name for f in py.fibers]
    for (name, pts, e, props), fb in zip(c_spec["fibers"], py.fibers):
        assert np.array_equal(pts, fb.points), f"{label}: points of {name} differ"
        assert e == fb.ref_strain
        for attr, value in props.items():  # given or not, and the value to the bit
            assert value == getattr(fb, attr), (
                f"{label}: {name}.{attr}: C {value!r}, Python {getattr(fb, attr)!r}"
            )
    A = py.acquisition_pose
    assert c_spec["pose"] == [*A[:3, 3], *A[:3, :3].ravel()]
    assert c_spec["n_trajectories"] == len(py.trajectories), label
    assert c_spec["parameters"] == list(py.parameters.items()), (
        label
    )  # names and values, in file order
    return True


def test_c_parity_shipped_and_cases(cparser):
    for folder in ("human_lenhart2015", "pig_synthetic"):
        assert _compare(cparser, (SPECIMENS / folder / "specimen.txt").read_bytes(), folder)
    for name, (text, _) in CASES.items():
        _compare(cparser, text.encode("utf-8"), name)
    for name, text in ACCEPTED.items():
        assert _compare(cparser, text.encode("utf-8"), name)


def test_c_parity_fuzz(cparser):
    for k, data in enumerate(fuzz_corpus()):
        _compare(cparser, data, f"mutation {k}")


NEW_ERRORS = [
    c
    for c in CASES
    if c.startswith(("fiber ", "trajectory ", "duplicated trajectory", "too many trajectories"))
]


@pytest.mark.parametrize("case", sorted(NEW_ERRORS))
def test_c_parity_new_errors(cparser, case):
    """The fiber-property and trajectory errors: both readers refuse at the
    same line with the same message, word for word."""
    data = CASES[case][0].encode()
    c_err, _ = cparser(data)
    with pytest.raises(SpecimenError) as info:
        parse_specimen(data, "c.txt")
    assert c_err == str(info.value)
    assert c_err.startswith(f"c.txt:{CASES[case][1]}: ")
