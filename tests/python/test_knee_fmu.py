"""The knee FMUs dist/ACLKnee_fmi{2,3}.fmu (the rigid tibia of
fmu_src/knee/knee_model.h behind the shared FMI layer of fmu_src/fmi),
driven through fmpy's FMU2Slave / FMU3Slave.  What is checked against what:

* packaging: fmpy's validator finds nothing; the capability flags in the
  XML (FMU states, serialization, variable step size, no directional
  derivatives); the shared FMI layer inside the FMU is byte for byte the
  one in dist/ACLFiber_fmi{2,3}.fmu and in fmu_src/;
* statics against closed forms computed here with numpy from the model
  description's start values: a load along the reference anterior axis
  R_F e_x at rest gives coordinates[1] = the analytic inverse of the
  anteriorSecondary (toe and linear region) or pcl restraint law, its
  elastic energy, restraint.Q[1] = -load; for a general load at an off-grid
  flexion the outputs satisfy the generalized-force balance
  Q_load + restraint.Q = 0 with Q_load = (R_F^T F, M.a_x, M.a_y) and
  restraint.Q from the restraint laws and damping, restraint.F/M = the
  same as a load, and tibia.r = R_F d, tibia.R = R_F Ry(ay) Rx(ax) from the
  coordinate outputs; an ACL load (with or without acl.K) rests where the
  same external load does; the unloaded pose is R_F (psi held outside the
  table);
* dynamics: inside the slack the drawer follows backward Euler on
  m v' = f - c v with ceil(h / maxStep) substeps, recomputed here;
* energy: inside the slack it is the kinetic energy of the header's mass
  model; once the load is removed it never increases (backward Euler with
  a convex potential and damping dissipates), and decays;
* FMU states: rollback and redo, serialize / deserialize in a fresh
  instance, in the other FMI version and in a new process continue bit for
  bit, solver.iterations included; the serialized layout documented in fmu_state.c / knee_adapter.c
  matches; corrupted, truncated, patched and ACL FMU states are refused
  with the reason in the log, and the instance goes on unaffected;
* reset: parameters read back their start values, a rerun equals a fresh
  instance bit for bit;
* input ranges: every input has min and max in both model descriptions;
  the FMU accepts each end and refuses the next double outside (and NaN,
  infinities, load.F = -1e12 N) when it is set, with Error, the element's
  name, the value printed exactly and the range, changing nothing (a run
  goes on bit for bit as one that never saw the set); a state carrying such
  an input is refused; bad parameters -> Error at the end of
  initialization naming the parameter; directional derivatives -> Error;
* two instances interleaved in one process equal separate runs bit for bit.

Without the FMUs the tests are skipped, unless ACL_REQUIRE_FMU is set (then
they fail).  Run as a script (`python test_knee_fmu.py continue ...`) this
file is the new process of the serialization test.
"""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmus import FMUS, KNEES, REPO, RESTRAINTS, require
from slave import H, Slave as BaseSlave, bits, status_of

from aclfiber.trajectory import rot_x as rx, rot_y as ry, rot_z as rz

OK, DISCARD, ERROR = 0, 2, 3
DEG = np.pi / 180.0
VERSIONS = [pytest.param(2, id="fmi2"), pytest.param(3, id="fmi3")]
STATE_DOUBLES = 12  # q[5], qdot[5], flexion, iterations (knee_model.h)
Load = tuple[float, Sequence[float], Sequence[float]]  # flexion (rad), load.F, load.M


def law(u: float, t: float, k: float) -> float:
    """Restraint force at engagement u: 0, k u^2/(2t) in the toe, k (u - t/2)."""
    if u <= 0.0:
        return 0.0
    return k * u * u / (2.0 * t) if u < t else k * (u - t / 2.0)


def law_energy(u: float, t: float, k: float) -> float:
    """The integral of law from 0 to u."""
    if u <= 0.0:
        return 0.0
    return k * u**3 / (6.0 * t) if u < t else k * t * t / 6.0 + k * u * (u - t) / 2.0


def law_inverse(f: float, t: float, k: float) -> float:
    """The engagement u >= 0 with law(u) = f > 0."""
    return np.sqrt(2.0 * t * f / k) if f < k * t / 2.0 else f / k + t / 2.0


def starts(md, name: str) -> np.ndarray:
    """Start values of a variable from the model description (FMI 2: the
    scalars name[i]; FMI 3: the array's start list)."""
    by_name = {v.name: v for v in md.modelVariables}
    if name in by_name:
        return np.array([float(x) for x in str(by_name[name].start).split()])
    scalars = [v for v in md.modelVariables if re.fullmatch(re.escape(name) + r"\[\d+\]", v.name)]
    scalars.sort(key=lambda v: int(v.name[len(name) + 1 : -1]))
    return np.array([float(v.start) for v in scalars])


def start(md, name: str) -> float:
    (x,) = starts(md, name)
    return x


def reference_rotation(md, phi: float) -> np.ndarray:
    """R_F = Rz(-phi) Ry(psi(phi)), psi interpolated in coupledRotation."""
    table = starts(md, "coupledRotation")
    assert table.shape == (13,)
    psi = np.interp(phi, np.arange(13) * 10.0 * DEG, table)
    return rz(-phi) @ ry(psi)


# ---------------------------------------------------------------------------
# One instance of either FMI version


class Knee(BaseSlave):
    """A knee FMU instance (or any FMU with real and integer variables) with
    its log.  Variables are addressed by their FMI 3 name ("load.F"), values
    as arrays; the FMI 2 scalars name[i] are gathered in index order."""

    def __init__(self, version: int, md, folder: Path, name: str = "knee"):
        super().__init__(version, md, folder, name)
        self.vrs: dict[str, list[int]] = {}
        self.types: dict[str, str] = {}
        self.sizes: dict[str, int] = {}  # number of scalar elements
        self.causality: dict[str, str] = {}
        self.order: list[str] = []  # variables in value reference order
        groups: dict[str, list[tuple[tuple[int, ...], int]]] = {}
        for v in sorted(md.modelVariables, key=lambda v: v.valueReference):
            m = re.fullmatch(r"(.*?)\[([\d,]+)\]", v.name) if version == 2 else None
            base, idx = (m.group(1), tuple(map(int, m.group(2).split(",")))) if m else (v.name, ())
            if base not in groups:
                self.order.append(base)
                self.types[base] = v.type
            groups.setdefault(base, []).append((idx, v.valueReference))
            self.sizes[base] = (
                self.sizes.get(base, 0) + 1
                if version == 2
                else int(np.prod([int(d.start) for d in v.dimensions or []]))
            )
            self.causality[base] = v.causality
        for base, items in groups.items():
            self.vrs[base] = [vr for _, vr in sorted(items)]
        self.output_names = [n for n in self.order if self.causality[n] == "output"]

    # values

    def set(self, name: str, values) -> None:
        values = list(np.atleast_1d(np.asarray(values)).ravel())
        assert len(values) == self.sizes[name], name
        integer = self.types[name] in ("Integer", "Int32")
        if self.version == 2:
            (self.fmu.setInteger if integer else self.fmu.setReal)(
                self.vrs[name], [int(x) if integer else float(x) for x in values]
            )
        elif integer:
            self.fmu.setInt32(self.vrs[name], [int(x) for x in values])
        else:
            self.fmu.setFloat64(self.vrs[name], [float(x) for x in values])

    def get(self, name: str) -> np.ndarray:
        integer = self.types[name] in ("Integer", "Int32")
        if self.version == 2:
            vals = (self.fmu.getInteger if integer else self.fmu.getReal)(self.vrs[name])
        elif integer:
            vals = self.fmu.getInt32(self.vrs[name], self.sizes[name])
        else:
            vals = self.fmu.getFloat64(self.vrs[name], self.sizes[name])
        return np.array(vals, dtype=np.float64)

    def set_load(
        self, flexion: float, F: Sequence[float] = (0, 0, 0), M: Sequence[float] = (0, 0, 0)
    ) -> None:
        self.set("flexion", flexion)
        self.set("load.F", F)
        self.set("load.M", M)

    def outputs(self) -> np.ndarray:
        """Every output, in value reference order, as one float64 vector."""
        return np.concatenate([self.get(n) for n in self.output_names])

    # life cycle

    def init(self, params: dict | None = None, flexion: float = 0.0, F=(0, 0, 0), M=(0, 0, 0)):
        self.enter_init()
        for k, x in (params or {}).items():
            self.set(k, x)
        self.set_load(flexion, F, M)
        self.fmu.exitInitializationMode()
        return self

    def run(self, n: int, h: float = H) -> np.ndarray:
        rows = []
        for _ in range(n):
            self.do_step(h)
            rows.append(self.outputs())
        return np.array(rows)

    def history(self, loads: Iterable[Load]) -> np.ndarray:
        rows = []
        for phi, F, M in loads:
            self.set_load(phi, F, M)
            self.do_step()
            rows.append(self.outputs())
        return np.array(rows)


# ---------------------------------------------------------------------------
# Fixtures and a common load history


# Fixtures knee_md, knee_unzipped: conftest.py


def knee(version: int, knee_md, knee_unzipped, name: str = "knee") -> Knee:
    return Knee(version, knee_md[version], knee_unzipped[version], name)


def load_history(n: int, offset: int = 0, scale: float = 1.0) -> list[Load]:
    """Steps offset ... offset + n - 1 of a drawer-like history: flexion
    swinging about 30 deg, an anterior force between 10 and 110 N (toe and
    linear regions of anteriorSecondary), side forces and a moment."""
    out = []
    for i in range(offset, offset + n):
        s = np.sin(0.15 * i)
        out.append(
            (
                30 * DEG + 5 * DEG * s,
                (scale * (60.0 + 50.0 * s), -20.0 * scale, 8.0 * scale * s),
                (0.5 * scale, 1.5 * scale * s, -0.3 * scale),
            )
        )
    return out


# ---------------------------------------------------------------------------
# 1. Packaging


@pytest.mark.parametrize("version", VERSIONS)
def test_validates(version):
    require(*KNEES.values())
    assert validate_fmu(str(KNEES[version])) == []


@pytest.mark.parametrize("version", VERSIONS)
def test_capabilities_declared(version, knee_md):
    with zipfile.ZipFile(KNEES[version]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    assert cs is not None and root.find("ModelExchange") is None
    s = "state" if version == 2 else "State"
    expected = {
        f"canGetAndSetFMU{s}": "true",
        f"canSerializeFMU{s}": "true",
        "canHandleVariableCommunicationStepSize": "true",
    }
    for attr, value in expected.items():
        assert cs.get(attr) == value, attr
    # absent or false, in either spelling (fmpy 0.3.32 does not read FMI 3's)
    for dd in ("providesDirectionalDerivative", "providesDirectionalDerivatives"):
        assert cs.get(dd, "false") == "false", dd
    flags = knee_md[version].coSimulation
    assert flags.canGetAndSetFMUstate and flags.canSerializeFMUstate
    assert flags.canHandleVariableCommunicationStepSize


@pytest.mark.parametrize("version", VERSIONS)
def test_shared_fmi_layer_is_byte_identical(version):
    require(KNEES[version], FMUS[version])
    fmi_layer = [
        "fmu_instance.c",
        "fmu_instance.h",
        "fmu_internal.h",
        "fmu_log.c",
        "fmu_model.h",
        "fmu_resources.c",
        "fmu_state.c",
        "fmu_variables.c",
        f"fmi{version}Functions.c",
    ]
    shared = {
        **dict.fromkeys(fmi_layer, "fmi"),
        **dict.fromkeys(["state.c", "state.h", "pose.c", "pose.h", "vec3.h"], "core"),
    }
    with zipfile.ZipFile(KNEES[version]) as kz, zipfile.ZipFile(FMUS[version]) as az:
        names = set(kz.namelist())
        assert "sources/knee_adapter.c" in names and "sources/acl_adapter.c" not in names
        for f, folder in shared.items():
            mine = kz.read(f"sources/{f}")
            assert mine == az.read(f"sources/{f}"), f"{f} differs from the ACL FMU's"
            assert mine == (REPO / "fmu_src" / folder / f).read_bytes(), f"{f} differs from fmu_src"
        other = "fmi3Functions.c" if version == 2 else "fmi2Functions.c"
        assert f"sources/{other}" not in names


# ---------------------------------------------------------------------------
# 2. Statics


EQUILIBRIA = [  # (restraint, load along R_F e_x in N, region of the law reached)
    pytest.param("anteriorSecondary", 20.0, "toe", id="anterior-toe"),
    pytest.param("anteriorSecondary", 100.0, "linear", id="anterior-linear"),
    pytest.param("pcl", -50.0, "toe", id="pcl-toe"),
    pytest.param("pcl", -300.0, "linear", id="pcl-linear"),
]


def check_pose(md, phi: float, out: dict[str, np.ndarray]) -> None:
    """tibia.r = R_F d, tibia.R = R_F Ry(ay) Rx(ax), from the coordinates."""
    RF = reference_rotation(md, phi)
    q = out["coordinates"]
    np.testing.assert_allclose(out["tibia.r"], RF @ q[:3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        out["tibia.R"].reshape(3, 3), RF @ ry(q[4]) @ rx(q[3]), rtol=0, atol=1e-14
    )


@pytest.mark.parametrize("restraint, force, region", EQUILIBRIA)
@pytest.mark.parametrize("version", VERSIONS)
def test_drawer_equilibrium_inverts_the_restraint_law(
    version, restraint, force, region, knee_md, knee_unzipped
):
    """A load f along the reference anterior axis: at rest only the drawer
    moves, by the slack plus the inverse of the restraint law at |f|."""
    m = knee_md[version]
    phi = 30 * DEG
    RF = reference_rotation(m, phi)
    F = force * RF[:, 0]  # R_F e_x: the reference anterior axis
    s = knee(version, knee_md, knee_unzipped).init(flexion=phi)
    s.set_load(phi, F)
    s.run(100)  # 1 s: at rest
    out = {n: s.get(n) for n in s.output_names}
    slack, toe, k = (start(m, f"{restraint}.{p}") for p in ("slack", "toe", "stiffness"))
    sigma = 1.0 if restraint == "anteriorSecondary" else -1.0
    u = law_inverse(abs(force), toe, k)
    assert (u < toe) == (region == "toe")
    q = out["coordinates"]
    assert abs(q[0] - sigma * (slack + u)) <= 1e-7, (q[0], sigma * (slack + u))
    np.testing.assert_allclose(q[1:], 0.0, atol=1e-12)  # the load has no other component
    np.testing.assert_allclose(out["velocities"], 0.0, atol=1e-9)
    np.testing.assert_allclose(out["restraint.Q"], [-force, 0, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(out["restraint.F"], -F, atol=1e-6)
    np.testing.assert_allclose(out["restraint.M"], 0.0, atol=1e-9)
    assert 0.0 <= out["contact.force"][0] < 1e-9
    assert out["energy"][0] == pytest.approx(law_energy(u, toe, k), rel=1e-6)
    check_pose(m, phi, out)
    s.close()


@pytest.mark.parametrize(
    "F, in_contact",
    [
        pytest.param((200.0, 120.0, 60.0), True, id="compression"),
        pytest.param((80.0, -150.0, 60.0), False, id="distraction"),
    ],
)
@pytest.mark.parametrize("version", VERSIONS)
def test_general_load_balance_and_pose(version, F, in_contact, knee_md, knee_unzipped):
    """An off-grid flexion (psi interpolated) and a load engaging restraints
    on all five coordinates: at rest the restraints balance the generalized
    load, both computed here from the coordinates."""
    m = knee_md[version]
    phi = 47 * DEG
    F = np.array(F)
    M = np.array([4.0, 1.5, -1.0])
    s = knee(version, knee_md, knee_unzipped).init(flexion=phi)
    s.set_load(phi, F, M)
    s.run(400)  # 4 s: the varus mode rings down slowly
    out = {n: s.get(n) for n in s.output_names}
    q, v = out["coordinates"], out["velocities"]
    check_pose(m, phi, out)

    RF = reference_rotation(m, phi)
    ax, ay = RF @ ry(q[4]) @ np.array([1.0, 0, 0]), RF @ np.array([0, 1.0, 0])
    q_load = np.concatenate([RF.T @ F, [M @ ax, M @ ay]])
    c = [start(m, "translationalDamping")] * 3 + [start(m, "rotationalDamping")] * 2
    q_restraint = -np.array(c) * v
    engaged = set()
    for name, i, sigma in RESTRAINTS:
        u = sigma * q[i] - start(m, f"{name}.slack")
        q_restraint[i] -= sigma * law(u, start(m, f"{name}.toe"), start(m, f"{name}.stiffness"))
        if u > 0:
            engaged.add(i)
    assert engaged == {0, 1, 2, 3, 4}  # every coordinate is restrained
    np.testing.assert_allclose(out["restraint.Q"], q_restraint, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(q_load + out["restraint.Q"], 0.0, atol=1e-6 * np.abs(q_load).max())
    np.testing.assert_allclose(out["restraint.F"], RF @ out["restraint.Q"][:3], atol=1e-9)
    np.testing.assert_allclose(
        out["restraint.M"], out["restraint.Q"][3] * ax + out["restraint.Q"][4] * ay, atol=1e-9
    )
    contact = law(
        q[1] - start(m, "contact.slack"), start(m, "contact.toe"), start(m, "contact.stiffness")
    )
    assert (contact > 0) == in_contact
    assert out["contact.force"][0] == pytest.approx(contact, rel=1e-9, abs=1e-12)
    s.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_free_drawer_is_backward_euler(version, knee_md, knee_unzipped):
    """Inside the slack the drawer is m v' = f - c v (dx is decoupled for a
    centre of mass on the tibia's y axis): the outputs follow backward Euler
    with n = ceil(h / maxStep) equal substeps (h / maxStep within 1e-9 of an
    integer rounded down), recomputed here."""
    m = knee_md[version]
    phi, f = 30 * DEG, 10.0
    mass, c, max_step = start(m, "mass"), start(m, "translationalDamping"), start(m, "maxStep")
    assert np.all(starts(m, "com")[[0, 2]] == 0.0)
    s = knee(version, knee_md, knee_unzipped).init(flexion=phi)
    s.set_load(phi, f * reference_rotation(m, phi)[:, 0])
    x = v = 0.0
    for h in (0.01037, 0.005, 0.01 * (1 + 1e-11), 0.002, 0.0033):
        n = h / max_step
        n = round(n) if abs(n - round(n)) <= 1e-9 * n else int(np.ceil(n))
        hs = h / n
        for _ in range(n):
            v = (mass * v + hs * f) / (mass + hs * c)
            x += hs * v
        s.do_step(h)
        q, qdot = s.get("coordinates"), s.get("velocities")
        assert q[0] == pytest.approx(x, rel=1e-10) and qdot[0] == pytest.approx(v, rel=1e-10), h
        assert q[0] < start(m, "anteriorSecondary.slack")
        assert s.get("energy")[0] == pytest.approx(0.5 * mass * v * v, rel=1e-12)
        assert s.get("restraint.Q")[0] == pytest.approx(-c * v, rel=1e-12)  # damping only
    s.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_energy_in_the_slack_is_kinetic(version, knee_md, knee_unzipped):
    """Moving within every slack (dy not loaded), `energy` is the kinetic
    energy T = m/2 |v_d + w x c|^2 + w.I w/2, w = (axdot, aydot, 0)."""
    m = knee_md[version]
    phi = 30 * DEG
    mass, com, inertia = start(m, "mass"), starts(m, "com"), starts(m, "inertia")
    RF = reference_rotation(m, phi)
    s = knee(version, knee_md, knee_unzipped).init(flexion=phi)
    s.set_load(phi, RF @ [10.0, 0.0, 3.0], RF @ [0.3, 0.05, 0.0])
    for _ in range(5):
        s.do_step()
        q, v = s.get("coordinates"), s.get("velocities")
        assert np.all(np.abs(q) < [2e-3, 1e-15, 1e-3, 2 * DEG, 5 * DEG])  # nothing engaged
        w = np.array([v[3], v[4], 0.0])
        kinetic = 0.5 * mass * np.sum((v[:3] + np.cross(w, com)) ** 2) + 0.5 * w @ (inertia * w)
        assert kinetic > 1e-4 and s.get("energy")[0] == pytest.approx(kinetic, rel=1e-12)
    s.close()


@pytest.mark.parametrize("stiffness", [pytest.param(False, id="K=0"), pytest.param(True, id="K")])
@pytest.mark.parametrize("version", VERSIONS)
def test_acl_load_at_rest_equals_external_load(version, stiffness, knee_md, knee_unzipped):
    """acl.F, acl.M act like load.F, load.M; the stiffness correction
    -K (r - r0, log(R R0^T)) vanishes at rest, so acl.K does not move the
    equilibrium (only how it is reached)."""
    phi = 47 * DEG
    F, M = np.array([200.0, 120.0, 60.0]), np.array([4.0, 1.5, -1.0])
    K = np.zeros((6, 6))
    if stiffness:
        a = np.arange(36.0).reshape(6, 6) / 36.0
        K = np.diag([5e3, 5e3, 5e3, 20.0, 20.0, 20.0]) + 10.0 * (a + a.T)
    rest = {}
    for via in ("load", "acl"):
        s = knee(version, knee_md, knee_unzipped, via).init(flexion=phi)
        s.set(f"{via}.F", F)
        s.set(f"{via}.M", M)
        s.set("acl.K", K if via == "acl" else np.zeros(36))
        s.run(400)
        rest[via] = s.get("coordinates")
        s.close()
    np.testing.assert_allclose(rest["acl"], rest["load"], rtol=0, atol=1e-9)
    assert np.all(np.abs(rest["load"]) > 1e-4)


@pytest.mark.parametrize("version", VERSIONS)
def test_unloaded_pose_is_the_reference_pose(version, knee_md, knee_unzipped):
    m = knee_md[version]
    for phi in (0.0, 30 * DEG, 47 * DEG, 125 * DEG, -0.3):
        s = knee(version, knee_md, knee_unzipped).init(flexion=phi)
        s.run(3)
        assert np.all(s.get("coordinates") == 0.0) and np.all(s.get("velocities") == 0.0)
        np.testing.assert_allclose(
            s.get("tibia.R").reshape(3, 3), reference_rotation(m, phi), rtol=0, atol=1e-15
        )
        assert s.get("energy")[0] == 0.0
        s.close()


# ---------------------------------------------------------------------------
# 3. Energy


@pytest.mark.parametrize(
    "damping",
    [
        pytest.param((300.0, 2.0), id="default-damping"),
        pytest.param((5.0, 0.05), id="light-damping"),
    ],
)
@pytest.mark.parametrize("version", VERSIONS)
def test_energy_decreases_after_unloading(version, damping, knee_md, knee_unzipped):
    phi = 30 * DEG
    s = knee(version, knee_md, knee_unzipped).init(
        {"translationalDamping": damping[0], "rotationalDamping": damping[1]}, flexion=phi
    )
    s.set_load(phi, (120.0, -60.0, 30.0), (4.0, 3.0, 1.0))
    s.run(30)
    e = [s.get("energy")[0]]
    assert e[0] > 0.05
    s.set_load(phi)
    for _ in range(150):
        s.do_step()
        e.append(s.get("energy")[0])
    e = np.array(e)
    rises = np.diff(e)
    assert rises.max() <= 1e-12, (rises.argmax(), rises.max())
    assert e[-1] < (1e-3 if damping[0] >= 300.0 else 0.9) * e[0]
    s.close()


# ---------------------------------------------------------------------------
# 4. FMU states


@pytest.mark.parametrize("version", VERSIONS)
def test_state_rollback_and_fresh_instance(version, knee_md, knee_unzipped):
    k, n = 12, 15
    s = knee(version, knee_md, knee_unzipped, "a").init(flexion=30 * DEG)
    s.history(load_history(k))
    state = s.get_state()
    at_state = s.outputs()
    original = s.history(load_history(n, k))
    s.set_state(state)
    assert s.t == pytest.approx(k * H, abs=1e-12)
    assert bits(s.outputs()) == bits(at_state)
    assert s.get("solver.iterations")[0] == at_state[-1] > 0
    assert bits(s.history(load_history(n, k))) == bits(original)

    data = s.serialize(state)
    s.free_state(state)
    fresh = knee(version, knee_md, knee_unzipped, "fresh")
    restored = fresh.deserialize(data)
    fresh.set_state(restored)
    fresh.free_state(restored)
    assert bits(fresh.outputs()) == bits(at_state)
    assert bits(fresh.history(load_history(n, k))) == bits(original)
    mine, theirs = fresh.get_state(), s.get_state()  # both at k + n, same history
    assert fresh.serialize(mine) == s.serialize(theirs)
    fresh.free_state(mine)
    s.free_state(theirs)

    other = knee(
        5 - version, knee_md, knee_unzipped, "other version"
    )  # the format restores into both
    st = other.deserialize(data)
    other.set_state(st)
    other.free_state(st)
    assert bits(other.history(load_history(n, k))) == bits(original)
    for x in (s, fresh, other):
        x.close()


def _child(argv: list[str]) -> int:
    """The new process: extract the FMU anew, deserialize and set the state,
    continue the history; save the outputs (first row: right after set)."""
    version, fmu, state_file, k, n, out_file, work = argv
    version, k, n = int(version), int(k), int(n)
    folder = Path(extract(fmu, unzipdir=str(Path(work) / "child_fmu")))
    s = Knee(version, read_model_description(str(folder)), folder, "child")
    s.continue_saved(state_file, lambda: s.history(load_history(n, k)), out_file)
    return 0


@pytest.mark.parametrize("version", VERSIONS)
def test_serialized_state_continues_in_new_process(version, knee_md, knee_unzipped, tmp_path):
    k, n = 10, 20
    s = knee(version, knee_md, knee_unzipped).init({"mass": 4.2}, flexion=30 * DEG)
    s.history(load_history(k))
    state = s.get_state()
    (tmp_path / "state.bin").write_bytes(s.serialize(state))
    s.free_state(state)
    expected = np.array([s.outputs()] + list(s.history(load_history(n, k))))
    s.close()
    proc = subprocess.run(
        [
            sys.executable,
            str(Path(__file__).resolve()),
            "continue",
            str(version),
            str(KNEES[version]),
            str(tmp_path / "state.bin"),
            str(k),
            str(n),
            str(tmp_path / "out.npy"),
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ),
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = np.load(tmp_path / "out.npy")
    assert got.shape == expected.shape
    assert bits(got) == bits(expected)


def fix_checksum(data: bytes) -> bytes:
    """The serialized state with its FNV-1a 64 checksum recomputed."""
    h = 0xCBF29CE484222325
    for b in data[:-8]:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return data[:-8] + struct.pack("<Q", h)


def layout(data: bytes) -> dict[str, int]:
    """Offsets in a serialized knee state, from the formats documented in
    fmu_state.c (envelope) and knee_adapter.c (the model's section: flag,
    58 f64 + 2 i32 parameters (maxIterations, ligaments), 49 f64 inputs, 12 f64
    model state)."""
    (token_len,) = struct.unpack_from("<I", data, 36)
    o = {"token": 40}
    o["fmi_state"] = 40 + token_len
    o["time"] = o["fmi_state"] + 4 + 8
    o["section_size"] = o["time"] + 8
    o["section"] = o["section_size"] + 8
    o["mass"] = o["section"] + 4
    o["maxIterations"] = o["mass"] + 58 * 8
    o["flexion_input"] = o["maxIterations"] + 8
    o["model"] = o["flexion_input"] + 49 * 8
    o["end"] = o["model"] + STATE_DOUBLES * 8
    return o


@pytest.mark.parametrize("version", VERSIONS)
def test_serialized_layout_is_as_documented(version, knee_md, knee_unzipped):
    s = knee(version, knee_md, knee_unzipped).init({"mass": 4.25}, flexion=30 * DEG)
    s.history(load_history(7))
    phi = load_history(7)[-1][0]
    data = s.serialize(s.get_state())
    o = layout(data)
    assert data[:8] == b"ACLKNEE1"
    assert struct.unpack_from("<IId", data, 8) == (0x01020304, 2, 1.5)
    assert struct.unpack_from("<QII", data, 24) == (len(data), version, o["fmi_state"] - 40)
    assert data[40 : o["fmi_state"]].decode() == knee_md[version].guid
    assert struct.unpack_from("<I", data, o["fmi_state"])[0] == 3  # step mode
    assert struct.unpack_from("<d", data, o["time"])[0] == s.get("time")[0]
    assert struct.unpack_from("<Q", data, o["section_size"])[0] == o["end"] - o["section"]
    assert o["end"] + 8 == len(data)
    assert struct.unpack_from("<I", data, o["section"])[0] == 1  # a model state follows
    assert struct.unpack_from("<d", data, o["mass"])[0] == 4.25
    assert struct.unpack_from("<i", data, o["maxIterations"])[0] == 50
    assert struct.unpack_from("<d", data, o["flexion_input"])[0] == phi
    x = np.frombuffer(data, "<f8", STATE_DOUBLES, o["model"])
    assert bits(x[:5]) == bits(s.get("coordinates")) and bits(x[5:10]) == bits(s.get("velocities"))
    assert x[10] == phi
    assert fix_checksum(data) == data
    s.close()


def _acl_state(version: int, tmp_path: Path) -> bytes:
    """A serialized state of the ACL FMU (in 'instantiated': no specimen pose
    needed)."""
    folder = Path(extract(str(FMUS[version]), unzipdir=str(tmp_path / f"acl{version}")))
    a = Knee(version, read_model_description(str(folder)), folder, "acl")
    st = a.get_state()
    data = a.serialize(st)
    a.free_state(st)
    a.fmu.freeInstance()
    return data


@pytest.mark.parametrize("version", VERSIONS)
def test_bad_states_refused_and_instance_unaffected(version, knee_md, knee_unzipped, tmp_path):
    require(FMUS[version])
    k, n = 8, 10
    s = knee(version, knee_md, knee_unzipped, "s").init(flexion=30 * DEG)
    s.history(load_history(k))
    state = s.get_state()
    good = s.serialize(state)
    o = layout(good)

    def patched(offset: int, raw: bytes, fix: bool = True) -> bytes:
        d = bytearray(good)
        d[offset : offset + len(raw)] = raw
        return fix_checksum(bytes(d)) if fix else bytes(d)

    flip = o["model"] + 3
    bad = {
        "flipped byte": (patched(flip, bytes([good[flip] ^ 0x10]), fix=False), "checksum"),
        "one byte short": (good[:-1], "truncated"),
        "half": (good[: len(good) // 2], "truncated"),
        "trailing byte": (good + b"\0", "trailing"),
        "ACL FMU state": (_acl_state(version, tmp_path), "not a state of this FMU"),
        "NaN coordinate": (patched(o["model"], struct.pack("<d", float("nan"))), "not finite"),
        "negative mass": (patched(o["mass"], struct.pack("<d", -1.0)), "parameter mass = -1"),
        "model flag 2": (patched(o["section"], struct.pack("<I", 2)), "model flag"),
        "flexion 5 rad": (patched(o["model"] + 80, struct.pack("<d", 5.0)), "flexion = 5"),
        "load.F[1] -1e12 N": (
            patched(o["flexion_input"] + 8, struct.pack("<d", -1e12)),
            "value -1e+12 for 'load.F[1]'",
        ),
    }
    before = s.outputs()
    for what, (data, reason) in bad.items():
        s.messages.clear()
        try:
            restored = s.deserialize(data)
        except FMICallException as e:
            assert e.status == ERROR, what
        else:  # refused when set (the model state's flexion is checked then)
            assert status_of(s.set_state, restored) == ERROR, what
            s.free_state(restored)
        assert any(st == ERROR and reason in msg for st, msg in s.messages), (what, s.log())
        assert bits(s.outputs()) == bits(before), what

    reference = knee(version, knee_md, knee_unzipped, "reference").init(flexion=30 * DEG)
    reference.history(load_history(k))
    assert bits(s.history(load_history(n, k))) == bits(reference.history(load_history(n, k)))
    s.free_state(state)
    s.close()
    reference.close()


# ---------------------------------------------------------------------------
# 5. Reset


@pytest.mark.parametrize("version", VERSIONS)
def test_reset_restores_defaults_and_rerun_equals_fresh(version, knee_md, knee_unzipped):
    m = knee_md[version]
    changed = {
        "mass": 5.0,
        "translationalDamping": 120.0,
        "anteriorSecondary.toe": 0.004,
        "coupledRotation": np.linspace(0.0, 0.2, 13),
        "maxIterations": 30,
    }
    s = knee(version, knee_md, knee_unzipped, "s").init(changed, flexion=40 * DEG)
    s.history(load_history(10))
    for name, value in changed.items():
        assert np.all(s.get(name) == np.atleast_1d(value)), name
    s.fmu.reset()
    s.enter_init()
    for name in changed:
        assert bits(s.get(name)) == bits(starts(m, name)), name
    assert s.get("flexion")[0] == 0.0 and s.get("time")[0] == 0.0
    s.fmu.exitInitializationMode()
    s.fmu.reset()
    s.init(flexion=30 * DEG)
    rerun = s.history(load_history(20))
    fresh = knee(version, knee_md, knee_unzipped, "fresh").init(flexion=30 * DEG)
    assert bits(rerun) == bits(fresh.history(load_history(20)))
    s.close()
    fresh.close()


# ---------------------------------------------------------------------------
# 6. Bad inputs and parameters


def input_ranges(md) -> dict[str, tuple[float, float]]:
    """min and max of every input (FMI 3 name) from a model description; in
    FMI 2 every scalar of a variable must carry the same ones."""
    out: dict[str, tuple[float, float]] = {}
    for v in md.modelVariables:
        if v.causality == "input":
            base = re.sub(r"\[[\d,]+\]$", "", v.name)
            r = (float(v.min), float(v.max))
            assert out.setdefault(base, r) == r, v.name
    return out


# A refused set: "value X for 'NAME' is outside its accepted range [LO, HI]".
REFUSED = re.compile(r"value (\S+) for '([^']+)' is outside its accepted range \[(\S+), (\S+)\]")


def refusals(s: Knee) -> list[tuple[str, float, float, float]]:
    """(name, value, lo, hi) of each refused set in the log, numbers read back."""
    return [
        (m.group(2), float(m.group(1)), float(m.group(3)), float(m.group(4)))
        for st, msg in s.messages
        if st == ERROR
        for m in [REFUSED.search(msg)]
        if m
    ]


def scalar_name(knee_md, s: Knee, name: str, e: int) -> str:
    """The FMI 2 name of element e (0-based) of variable name, e.g. acl.K[1,2]."""
    by_vr = {v.valueReference: v.name for v in knee_md[2].modelVariables}
    return by_vr[s.vrs[name][0] + e]


INPUTS = ["flexion", "load.F", "load.M", "acl.F", "acl.M", "acl.K"]


def test_every_input_has_a_range(knee_md):
    for version in (2, 3):
        ranges = input_ranges(knee_md[version])
        assert sorted(ranges) == sorted(INPUTS)
        assert all(lo < hi for lo, hi in ranges.values())
    assert input_ranges(knee_md[2]) == input_ranges(knee_md[3])


@pytest.mark.parametrize("name", INPUTS)
@pytest.mark.parametrize("version", VERSIONS)
def test_input_range_boundaries(version, name, knee_md, knee_unzipped):
    """The range of the model description is the one the FMU checks, to the
    last bit: each end accepted when set (and by the step), the next double
    outside refused with the element's name, the value printed so that it
    reads outside the range, and the range exactly; a refused set changes
    nothing."""
    lo, hi = input_ranges(knee_md[version])[name]
    s = knee(version, knee_md, knee_unzipped).init(flexion=30 * DEG)
    s.history(load_history(2))
    state = s.get_state()
    n = s.sizes[name]
    for e in sorted({0, n - 1}):
        element = scalar_name(knee_md, s, name, e)
        for value in (lo, hi):
            x = s.get(name)
            x[e] = value
            s.messages.clear()
            assert status_of(s.set, name, x) == OK, (element, value, s.log())
            assert s.get(name)[e] == value
            s.messages.clear()
            status_of(s.fmu.doStep, s.t, H)  # the step may fail to solve, not on the range
            assert "outside" not in s.log() and element not in s.log(), s.log()
            s.set_state(state)
        before = s.get(name)
        for value in (np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf), -1e300, np.nan, np.inf):
            x = before.copy()
            x[e] = value
            s.messages.clear()
            assert status_of(s.set, name, x) == ERROR, (element, value)
            assert bits(s.get(name)) == bits(before), element
            got = refusals(s)
            assert len(got) == 1, s.log()
            what, printed, got_lo, got_hi = got[0]
            assert what == element and (got_lo, got_hi) == (lo, hi), s.log()
            assert not lo <= printed <= hi, s.log()  # NaN too
            assert printed == value or not abs(value) >= 1e300, s.log()  # -1e300, inf exactly
    s.free_state(state)
    s.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_huge_load_refused_and_run_unaffected(version, knee_md, knee_unzipped):
    """The adversarial finding: load.F = -1e12 N was accepted and moved the
    tibia 150 km in one 1 ms step.  Now the set is refused, also when the
    good elements come first in the same call, and the run goes on as if it
    had not been made."""
    k, n = 3, 5
    s = knee(version, knee_md, knee_unzipped).init(flexion=30 * DEG)
    s.history(load_history(k))
    before = s.get("load.F")
    for F in ((-1e12, 0.0, 0.0), (50.0, 20.0, -1e12)):
        s.messages.clear()
        assert status_of(s.set, "load.F", F) == ERROR
        assert bits(s.get("load.F")) == bits(before)
        (what, printed, _, _), *_ = refusals(s)
        assert what == f"load.F[{F.index(-1e12) + 1}]" and printed == -1e12, s.log()
    reference = knee(version, knee_md, knee_unzipped, "reference").init(flexion=30 * DEG)
    reference.history(load_history(k))
    assert bits(s.history(load_history(n, k))) == bits(reference.history(load_history(n, k)))
    s.close()
    reference.close()


@pytest.mark.parametrize(
    "bad, name",
    [
        pytest.param({"load.F": (float("nan"), 0.0, 0.0)}, "load.F[1]", id="nan-load"),
        pytest.param({"load.M": (0.0, 0.0, float("inf"))}, "load.M[3]", id="inf-moment"),
        pytest.param({"flexion": 5.0}, "flexion", id="flexion-5rad"),
    ],
)
@pytest.mark.parametrize("version", VERSIONS)
def test_bad_input_refused_when_set(version, bad, name, knee_md, knee_unzipped):
    """In initialization mode and in step mode: Error at the set naming the
    input, nothing changed, the run goes on as a reference that never saw it."""
    k, n = 6, 6
    s = knee(version, knee_md, knee_unzipped)
    s.enter_init()
    for var, value in bad.items():
        s.messages.clear()
        assert status_of(s.set, var, value) == ERROR
        assert any(st == ERROR and f"'{name}'" in msg for st, msg in s.messages), s.log()
    s.set_load(30 * DEG)
    s.fmu.exitInitializationMode()
    s.history(load_history(k))
    before, t = s.outputs(), s.t
    phi, F, M = load_history(1, k)[0]
    s.set_load(phi, F, M)
    for var, value in bad.items():
        s.messages.clear()
        assert status_of(s.set, var, value) == ERROR
        assert any(st == ERROR and f"'{name}'" in msg for st, msg in s.messages), s.log()
    assert bits(s.outputs()) == bits(before)
    assert s.get("time")[0] == t
    reference = knee(version, knee_md, knee_unzipped, "reference").init(flexion=30 * DEG)
    reference.history(load_history(k))
    assert bits(s.history(load_history(n, k))) == bits(reference.history(load_history(n, k)))
    s.close()
    reference.close()


@pytest.mark.parametrize(
    "params, name",
    [
        pytest.param({"mass": -1.0}, "mass", id="mass"),
        pytest.param({"pcl.toe": -0.001}, "pcl.toe", id="pcl-toe"),
        pytest.param({"com": (0.0, float("nan"), 0.0)}, "com[2]", id="com-nan"),
        pytest.param({"maxIterations": 0}, "maxIterations", id="maxIterations"),
    ],
)
@pytest.mark.parametrize("version", VERSIONS)
def test_bad_parameter_refused_at_initialization(version, params, name, knee_md, knee_unzipped):
    s = knee(version, knee_md, knee_unzipped)
    s.enter_init()
    for var, value in params.items():
        s.set(var, value)
    s.messages.clear()
    assert status_of(s.fmu.exitInitializationMode) == ERROR
    assert any(st == ERROR and f"parameter {name} " in msg for st, msg in s.messages), s.log()
    s.fmu.freeInstance()


@pytest.mark.parametrize("version", VERSIONS)
def test_directional_derivative_not_supported(version, knee_md, knee_unzipped):
    s = knee(version, knee_md, knee_unzipped).init(flexion=30 * DEG)
    s.do_step()
    unknown, known = s.vrs["coordinates"][:1], s.vrs["load.F"][:1]
    s.messages.clear()
    if version == 2:
        st = status_of(s.fmu.getDirectionalDerivative, unknown, known, [1.0])
    else:
        st = status_of(s.fmu.getDirectionalDerivative, unknown, known, [1.0], 5)
    assert st == ERROR
    assert "not supported" in s.log()
    s.do_step()  # the instance is still usable
    s.close()


# ---------------------------------------------------------------------------
# 7. Instances are independent


@pytest.mark.parametrize("version", VERSIONS)
def test_two_instances_equal_one(version, knee_md, knee_unzipped):
    n = 25
    params_b = {"mass": 2.5, "anteriorSecondary.stiffness": 20e3}
    alone_a = knee(version, knee_md, knee_unzipped, "alone a").init(flexion=30 * DEG)
    ref_a = alone_a.history(load_history(n))
    alone_a.close()
    alone_b = knee(version, knee_md, knee_unzipped, "alone b").init(params_b, flexion=20 * DEG)
    ref_b = alone_b.history(load_history(n, 40, scale=-1.5))
    alone_b.close()

    a = knee(version, knee_md, knee_unzipped, "a").init(flexion=30 * DEG)
    b = knee(version, knee_md, knee_unzipped, "b").init(params_b, flexion=20 * DEG)
    rows_a, rows_b = [], []
    for la, lb in zip(load_history(n), load_history(n, 40, scale=-1.5)):
        a.set_load(*la)
        b.set_load(*lb)
        b.do_step()
        a.do_step()
        rows_a.append(a.outputs())
        rows_b.append(b.outputs())
    assert bits(rows_a) == bits(ref_a) and bits(rows_b) == bits(ref_b)
    assert bits(rows_a) != bits(rows_b)
    a.close()
    b.close()


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "continue":
        sys.exit(_child(sys.argv[2:]))
    sys.exit("usage: test_knee_fmu.py continue VERSION FMU STATE K N OUT WORKDIR")
