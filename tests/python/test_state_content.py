"""Restored FMU states are checked for content, not only for their checksum
(issue 13): a serialized state whose bytes were edited and whose FNV-1a 64
checksum was recomputed, as an attacker or a buggy tool would, is refused when
its content is one the FMU could not have written:

* a particle off its insertion, beyond the stretch bound, or at 1e300;
* a tibia rotation that is no rotation (zero, doubled);
* a time before the start time or beyond the FMU's time bound;
* a quasistatic residual above the tolerance, an error estimate above 1;

with Error and a logged reason naming what is wrong, the instance unchanged
(its outputs bit for bit) and still usable (a doStep afterwards is OK), for FMI
2 and 3.  The unedited state, its checksum recomputed the same way, is
accepted: that checks the checksum helper.  After a restore the outputs are
recomputed from the particles, so a stored residual is not what is reported.
A state saved in FMI 2's 'step failed' restores into an FMI 3 instance as step
mode, as before the failed step, and an FMI 3 state after a Discard into an
FMI 2 instance as step mode.

The format is documented in fmu_src/fmi/fmu_state.c (the envelope),
fmu_src/fmi/acl_adapter.c (the ligament's section) and
fmu_src/core/model_state.c (the model state); the helpers below read it from
those comments, not from the FMU.  Each edit runs in a child process with a
timeout: a state that slipped through could make the next doStep hang.

Without the FMUs the tests are skipped, unless ACL_REQUIRE_FMU is set.
"""

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from test_fmu_state import Slave

from fmus import run_child
from slave import status_of

TIMEOUT_S = 120
ERROR, DISCARD = 3, 2
VERSIONS = [pytest.param(2, id="fmi2"), pytest.param(3, id="fmi3")]

FNV_OFFSET, FNV_PRIME = 0xCBF29CE484222325, 0x100000001B3
MODEL_TAG = b"ACLM"  # u32 0x4D4C4341, little-endian
SCALARS = (
    4 + 4 + 8 + 4 + 4 + 8 + 8 + 4
)  # history, iterations, residual, steps, rejected, error, hNext, grown


def fnv1a64(data: bytes) -> int:
    h = FNV_OFFSET
    for b in data:
        h = ((h ^ b) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


def with_checksum(data: bytes) -> bytes:
    """The state with its trailing checksum recomputed over every byte before it."""
    return data[:-8] + struct.pack("<Q", fnv1a64(data[:-8]))


def offsets(data: bytes) -> dict:
    """Byte offsets of the fields the tests edit."""
    (token_len,) = struct.unpack_from("<I", data, 36)
    o = {"fmi_state": 40 + token_len}
    o["start_time"] = o["fmi_state"] + 4
    o["time"] = o["start_time"] + 8
    # the model state is the last bytes before the checksum, after its u64 size
    end = len(data) - 8
    pos = data.find(MODEL_TAG, o["time"] + 16)
    while pos >= 0 and struct.unpack_from("<Q", data, pos - 8)[0] != end - pos:
        pos = data.find(MODEL_TAG, pos + 1)
    assert pos >= 0, "no model state in the serialized state"
    n, m = struct.unpack_from("<II", data, pos + 8)
    arrays = 4 * 3 * n * m * 8  # x, v, xPrev, xPrev2
    o["x"] = end - arrays
    o["scalars"] = o["x"] - SCALARS
    o["pose"] = o["scalars"] - 96
    o["residual"] = o["scalars"] + 8
    o["error"] = o["scalars"] + 24
    o["N"], o["M"] = n, m
    return o


def edited(data: bytes, edits) -> bytes:
    """data with f64 values written at (offset, value) pairs, checksum recomputed."""
    b = bytearray(data)
    for off, value in edits:
        struct.pack_into("<d", b, off, value)
    return with_checksum(bytes(b))


def particle(o, fiber, j, k=0):
    """Offset of coordinate k of particle j (0-based) of fiber (0-based)."""
    return o["x"] + 8 * (3 * (fiber * o["M"] + j) + k)


def edit(case: str, data: bytes) -> bytes:
    o = offsets(data)
    f64 = lambda off: struct.unpack_from("<d", data, off)[0]  # noqa: E731
    last = o["M"] - 1
    R = [o["pose"] + 8 * (3 + i) for i in range(9)]
    cases = {
        "unedited": [],
        "tibial knot 0.5 m off": [(particle(o, 0, last), f64(particle(o, 0, last)) + 0.5)],
        "femoral knot moved": [(particle(o, 0, 0), f64(particle(o, 0, 0)) + 1e-3)],
        "free knot 0.5 m off": [(particle(o, 0, 5), f64(particle(o, 0, 5)) + 0.5)],
        "knot at 1e300": [(particle(o, 0, 5), 1e300)],
        "zero rotation": [(r, 0.0) for r in R],
        "doubled rotation": [(r, 2 * f64(r)) for r in R],
        "time -5": [(o["time"], -5.0)],
        "time 1e308": [(o["time"], 1e308)],
        "residual 1e300": [(o["residual"], 1e300)],
        "error estimate 2": [(o["error"], 2.0)],
        "check value an ulp off": [
            (data.index(struct.pack("<d", 1.5)), float(np.nextafter(1.5, 2.0)))
        ],
    }
    return edited(data, cases[case])


# the phrase each refusal's message must contain
REASONS = {
    "tibial knot 0.5 m off": "fiber 1's tibial insertion is",
    "femoral knot moved": "fiber 1's femoral insertion is",
    "free knot 0.5 m off": "times its rest length",
    "knot at 1e300": "segment 5 of fiber 1",
    "zero rotation": "tibia.R is not a rotation",
    "doubled rotation": "tibia.R is not a rotation",
    "time -5": "before the start time",
    "time 1e308": "beyond",
    "residual 1e300": "exceeds the tolerance",
    "error estimate 2": "the error estimate of the last step",
    # printed so that it does not read as the value it should be
    "check value an ulp off": "the double check value reads 1.5000000000000002, not 1.5",
}

# The child: a quasistatic instance after three steps of the default
# trajectory, its state edited as `case`, deserialized and set; prints JSON.
_CHILD = """
import json, sys
sys.path.insert(0, sys.argv[4])
from fmpy import read_model_description
from aclfiber.trajectory import load_trajectory
from fmus import SPECIMEN
from slave import bits, status_of
from test_state_content import Slave, edit
version, folder, case = int(sys.argv[1]), sys.argv[2], sys.argv[3]
poses = load_trajectory(SPECIMEN).pose_vectors()
s = Slave(version, read_model_description(folder), folder).init(1, poses[0])
s.run(poses[1:4])
state = s.get_state()
data = edit(case, s.serialize(state))
s.run(poses[4:5])  # the instance moves on, so that a restore shows
before, t = s.outputs(), s.time()
status = status_of(s.deserialize, data, state)
if status == 0:
    status = status_of(s.set_state, state)
after, t_after = s.outputs(), s.time()
residual = s.get_real("solver.residual")
step = status_of(s.step, poses[5])
print(json.dumps({"status": status, "unchanged": bits(after) == bits(before) and t_after == t,
                  "t": t_after, "residual": residual, "step": step, "log": s.log()}))
"""


def _run(version, folder, case) -> dict:
    out = run_child(_CHILD, version, folder, case, Path(__file__).parent, timeout=TIMEOUT_S)
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.parametrize("case", list(REASONS))
@pytest.mark.parametrize("version", VERSIONS)
def test_edited_state_refused(version, case, unzipped):
    r = _run(version, unzipped[version], case)
    assert r["status"] == ERROR, (case, r["log"][-2000:])
    assert REASONS[case] in r["log"], r["log"][-2000:]
    assert r["unchanged"], "the refused state changed the instance"
    assert r["step"] == 0, r["log"][-2000:]  # still usable


@pytest.mark.parametrize("version", VERSIONS)
def test_unedited_state_accepted(version, unzipped):
    """The checksum helper gives the FMU's checksum: the state is accepted and
    restores the time three steps back, and the residual reported is the
    equilibrium residual at the restored particles, within the tolerance."""
    r = _run(version, unzipped[version], "unedited")
    assert r["status"] == 0, r["log"][-2000:]
    assert r["t"] == pytest.approx(0.03, abs=1e-12) and not r["unchanged"]
    assert 0.0 <= r["residual"] <= 1e-6
    assert r["step"] == 0


def _discarding(version, md, folder, specimen):
    """An instance on straight fibers whose next step (a 1 cm jump with
    maxIterations = 1) is discarded (as in test_fmu_state.py)."""
    s = Slave(version, md[version], folder[version], f"d{version}")
    s.enter_init()
    s.fmu.setString([s.v["specimen"]], [str(specimen)])
    s.set_int("solver", 1)
    s.set_int("maxIterations", 1)
    s.set_real("matrixStiffness", 0.0)
    s.fmu.exitInitializationMode()
    return s


START = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
JUMP = np.concatenate([[-0.01, 0.0, 0.0], START[3:]])


def _state_after_discard(version, md, unzipped, specimen):
    """An instance of FMI `version` whose second step was discarded, and its
    serialized state, got at the time before that step."""
    a = _discarding(version, md, unzipped, specimen)
    a.set_pose(START)
    a.do_step()
    a.set_pose(JUMP)
    assert status_of(a.do_step) == DISCARD
    a.t -= 0.01
    return a, a.serialize(a.get_state())


def test_fmi2_step_failed_state_into_fmi3(md, unzipped, straight_specimen):
    """Saved in FMI 2's 'step failed', set into FMI 3: step mode at the time
    before the failed step; doStep works (before the fix: only terminate or
    reset did)."""
    a, data = _state_after_discard(2, md, unzipped, straight_specimen)
    b = _discarding(3, md, unzipped, straight_specimen)
    b.set_state(b.deserialize(data))
    assert b.time() == pytest.approx(0.01, abs=1e-15)
    b.set_pose(START)
    assert status_of(b.do_step) == 0, b.log()[-2000:]
    assert "restored as step mode" in b.log()
    # FMI 2 into FMI 2 stays 'step failed' (a master rolls back from there)
    c = _discarding(2, md, unzipped, straight_specimen)
    c.set_state(c.deserialize(data))
    assert status_of(c.do_step) == ERROR
    for s in (a, b, c):
        s.close()


def test_fmi3_state_after_discard_into_fmi2(md, unzipped, straight_specimen):
    """FMI 3 stays in step mode after a Discard: its state, set into FMI 2, is
    step mode too, and doStep works."""
    a, data = _state_after_discard(3, md, unzipped, straight_specimen)
    b = _discarding(2, md, unzipped, straight_specimen)
    b.set_state(b.deserialize(data))
    assert b.time() == pytest.approx(0.01, abs=1e-15)
    b.set_pose(START)
    assert status_of(b.do_step) == 0, b.log()[-2000:]
    for s in (a, b):
        s.close()
