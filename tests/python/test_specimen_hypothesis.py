"""Property tests (Hypothesis) of the Python specimen reader and writer,
python/aclfiber/specimen.py, against the format of data/README.md:

* any bytes, and any str (lone surrogates included), give a Specimen or a
  SpecimenError "FILE:LINE: problem" with LINE inside the input, nothing else;
  a str decoded from bytes with surrogateescape reads as those bytes;
* valid files with lines or tokens deleted, duplicated, swapped or replaced,
  bytes inserted, or cut anywhere: a Specimen that obeys every rule, or a
  SpecimenError with a line;
* the C reader (fmu_src/core/specimen.c through ctypes, the fixture of
  test_specimen_loader.py; skipped without gcc) accepts and rejects the same
  mutated files, at the same line, with the same points to the bit;
* the plausible fiber length that catches files in the wrong unit, at its
  bounds, the same in both readers;
* generated valid specimens survive format_specimen -> parse_specimen: exactly
  where the numbers have at most 15 significant digits, within 1e-14
  otherwise (or the text is refused, never silently wrong); the optional
  fiber properties and the trajectory names come back exactly;
* load_specimen of any path name that does not exist: SpecimenError at line 0.

Reproducible and bounded: derandomized, no example database, a few hundred
examples per property (the file runs in well under 30 s).
"""

import math
import re
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from fmus import REPO
from test_specimen_loader import VALID, _compare  # noqa: E402

from aclfiber.specimen import (  # noqa: E402
    MAX_FIBER_LENGTH,
    MAX_FIBERS,
    MAX_PARAMETERS,
    MAX_POINTS,
    MIN_FIBER_LENGTH,
    MIN_POINT_DISTANCE,
    UNITS,
    Fiber,
    Specimen,
    SpecimenError,
    format_specimen,
    is_rotation,
    load_specimen,
    parse_specimen,
)

SPECIMENS = REPO / "data" / "specimens"
BASES = [
    VALID.encode(),
    (SPECIMENS / "human_lenhart2015" / "specimen.txt").read_bytes(),
    (SPECIMENS / "pig_synthetic" / "specimen.txt").read_bytes(),
]


def bounded(n):
    return settings(
        max_examples=n,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


# ---------------------------------------------------------------------------
# What every outcome must satisfy


def n_lines(data: bytes) -> int:
    """Lines as the format counts them (a 0-byte file has one)."""
    return data.count(b"\n") + (0 if data.endswith(b"\n") else 1)


def line_of(error: SpecimenError, filename: str = "fuzz.txt") -> int:
    m = re.match(re.escape(filename) + r":(\d+): \S", str(error))
    assert m, f"not '{filename}:LINE: problem': {error}"
    return int(m.group(1))


def check_specimen(spec: Specimen) -> None:
    """Every rule of data/README.md holds for an accepted specimen."""
    assert re.fullmatch(r"[A-Za-z0-9_.-]{1,63}", spec.name) and spec.units in UNITS
    assert 1 <= len(spec.fibers) <= MAX_FIBERS
    assert len({f.name for f in spec.fibers}) == len(spec.fibers)
    for fb in spec.fibers:
        assert re.fullmatch(r"[A-Za-z0-9_.-]{1,63}", fb.name)
        assert fb.points.ndim == 2 and fb.points.shape[1] == 3 and 2 <= len(fb.points) <= MAX_POINTS
        assert np.isfinite(fb.points).all() and -0.9 < fb.ref_strain < 1
        length = 0.0
        for q, p in zip(fb.points[:-1].tolist(), fb.points[1:].tolist()):
            dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
            d2 = dx * dx
            d2 += dy * dy
            d2 += dz * dz
            assert math.sqrt(d2) >= MIN_POINT_DISTANCE
            length += math.sqrt(d2)
        assert MIN_FIBER_LENGTH <= length <= MAX_FIBER_LENGTH
        assert fb.stiffness is None or 0 < fb.stiffness <= 1e9
        assert fb.transition_strain is None or 0 < fb.transition_strain <= 0.5
        assert fb.damping is None or 0 <= fb.damping <= 1e9
    for T in (spec.acquisition_pose, spec.sensor_reference):
        assert T.shape == (4, 4) and np.isfinite(T).all() and T[3].tolist() == [0, 0, 0, 1]
        assert is_rotation(T[:3, :3])
    assert len(spec.parameters) <= MAX_PARAMETERS
    assert len(spec.trajectories) <= 64 and len(set(spec.trajectories)) == len(spec.trajectories)
    assert all(re.fullmatch(r"[A-Za-z0-9_.-]{1,63}", t) for t in spec.trajectories)
    assert all(
        re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,62}", k) and math.isfinite(v)
        for k, v in spec.parameters.items()
    )


def outcome(data: bytes):
    """("ok", specimen) or ("error", line), after checking either."""
    try:
        spec = parse_specimen(data, "fuzz.txt")
    except SpecimenError as e:
        line = line_of(e)
        assert 1 <= line <= n_lines(data), (str(e), n_lines(data))
        return "error", line
    check_specimen(spec)
    return "ok", spec


# ---------------------------------------------------------------------------
# Arbitrary input


@bounded(300)
@given(st.binary(max_size=2000))
def test_any_bytes(data):
    outcome(data)


# The format's own pieces, so that arbitrary input also gets past the header.
PIECES = [
    b"aclfiber-specimen 1\n",
    b"name s\n",
    b"units mm\n",
    b"units m\n",
    b"fibers 1\n",
    b"fibers 2\n",
    b"fiber A 2 0\n",
    b"fiber B 3 0.1\n",
    b"0 0 0\n",
    b"20 0 0\n",
    b"0 -25 3\n",
    b"0.02 0 0\n",
    b"end\n",
    b"parameter k 1\n",
    b"acquisition_pose 0 0 0 1 0 0 0 1 0 0 0 1\n",
    b"# c\n",
    b"\n",
    b"\r\n",
    b" ",
    b"\t",
    b"\0",
    b"#",
    b"1e400 ",
    b"nan ",
    b"\xff",
    b"trajectory t\n",
    b"trajectory u\n",
    b"fiber C 2 0 stiffness 820 damping 0\n",
    b"fiber D 2 0 transitionStrain 0.5\n",
    b" stiffness 1",
    b" damping -1",
    b" transitionStrain 0.6",
]


@bounded(300)
@given(st.lists(st.sampled_from(PIECES), max_size=30).map(b"".join))
def test_any_sequence_of_pieces(data):
    outcome(data)


CHARACTERS = st.one_of(
    st.characters(), st.characters(categories=["Cs"]), st.sampled_from("\n\t #0.")
)


@bounded(200)
@given(
    st.sampled_from(["", VALID[: len(VALID) // 2]]),
    st.text(CHARACTERS, max_size=300),
    st.sampled_from(["", VALID[len(VALID) // 2 :]]),
)
def test_any_text(head, middle, tail):
    """A str is read as its UTF-8 bytes; a lone surrogate outside the
    surrogateescape range cannot be, and is a SpecimenError at its line."""
    text = head + middle + tail
    try:
        data = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError as e:
        with pytest.raises(SpecimenError) as info:
            parse_specimen(text, "fuzz.txt")
        assert line_of(info.value) == text.count("\n", 0, e.start) + 1
        return
    try:
        via_text = ("ok", parse_specimen(text, "fuzz.txt"))
    except SpecimenError as e:
        via_text = ("error", str(e))
    via_bytes = outcome(data)
    assert via_text[0] == via_bytes[0]
    if via_text[0] == "error":
        assert line_of_str(via_text[1]) == via_bytes[1]


def line_of_str(message: str) -> int:
    return int(re.match(r"fuzz\.txt:(\d+): ", message).group(1))


@bounded(200)
@given(st.binary(max_size=400), st.sampled_from(BASES))
def test_surrogateescape_text_reads_as_its_bytes(junk, base):
    """Undecodable bytes kept in a str by surrogateescape are those bytes."""
    data = base[: len(base) // 2] + junk + base[len(base) // 2 :]
    text = data.decode("utf-8", "surrogateescape")
    a, b = outcome(data), None
    try:
        b = ("ok", parse_specimen(text, "fuzz.txt"))
    except SpecimenError as e:
        b = ("error", line_of(e))
    assert a[0] == b[0] and (a[0] == "ok" or a[1] == b[1])


# ---------------------------------------------------------------------------
# Mutated valid files

TOKENS = [
    b"aclfiber-specimen",
    b"1",
    b"name",
    b"units",
    b"mm",
    b"m",
    b"acquisition_pose",
    b"sensor_reference",
    b"parameter",
    b"fibers",
    b"fiber",
    b"end",
    b"0",
    b"-0",
    b"1e400",
    b"1e-400",
    b"nan",
    b"inf",
    b"+.5",
    b"5.",
    b"0.999",
    b"-0.9",
    b"100000",
    b"100001",
    b"64",
    b"65",
    b"007",
    b"2",
    b"25",
    b"0.02",
    b"1e-9",
    b"#",
    b"\t",
    b"\r",
    b"\0",
    b"\xff",
    b"x" * 80,
    b"trajectory",
    b"stiffness",
    b"transitionStrain",
    b"damping",
    b"Stiffness",
    b"0.5",
    b"0.5000000000000001",
    b"1e9",
    b"1000000000.0000001",
    b"4.9e-324",
    b"-1e-300",
]

OPS = [
    "delete line",
    "duplicate line",
    "swap lines",
    "replace line",
    "delete token",
    "duplicate token",
    "replace token",
    "insert token",
    "insert bytes",
    "truncate",
]


@st.composite
def mutated(draw):
    base = draw(
        st.one_of(
            st.sampled_from(BASES), valid_specimens().map(lambda s: format_specimen(s).encode())
        )
    )
    lines = base.split(b"\n")
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(OPS))
        k = draw(st.integers(0, len(lines) - 1))
        toks = lines[k].split(b" ")
        t = draw(st.integers(0, len(toks) - 1))
        if op == "delete line":
            del lines[k]
        elif op == "duplicate line":
            lines.insert(k, lines[k])
        elif op == "swap lines":
            j = draw(st.integers(0, len(lines) - 1))
            lines[k], lines[j] = lines[j], lines[k]
        elif op == "replace line":
            lines[k] = draw(st.sampled_from(PIECES)).rstrip(b"\n")
        elif op == "delete token":
            del toks[t]
        elif op == "duplicate token":
            toks.insert(t, toks[t])
        elif op == "replace token":
            toks[t] = draw(st.one_of(st.sampled_from(TOKENS), st.binary(max_size=6)))
        elif op == "insert token":
            toks.insert(t, draw(st.sampled_from(TOKENS)))
        if op.endswith("token"):
            lines[k] = b" ".join(toks)
        if op in ("insert bytes", "truncate"):
            data = b"\n".join(lines)
            i = draw(st.integers(0, len(data)))
            if op == "insert bytes":
                data = data[:i] + draw(st.binary(min_size=1, max_size=8)) + data[i:]
            else:
                data = data[:i]
            lines = data.split(b"\n")
        if not lines:
            lines = [b""]
    return b"\n".join(lines)


@bounded(300)
@given(mutated())
def test_mutated_files(data):
    outcome(data)


@bounded(250)
@given(mutated())
def test_mutated_files_c_agrees(cparser, data):  # noqa: F811  (the imported fixture)
    _compare(cparser, data, "mutated")


# ---------------------------------------------------------------------------
# Wrong units: the plausible fiber length, at its bounds, in both readers


def _one_fiber(units, *points):
    return (
        f"aclfiber-specimen 1\nname s\nunits {units}\nfibers 1\nfiber A {len(points)} 0\n"
        + "".join(f"{p}\n" for p in points)
        + "end\n"
    ).encode()


LENGTHS = {
    # name: (file, refused?)
    "mm numbers under units m": (_one_fiber("m", "0 0 0", "25 10 3"), True),
    "m numbers under units mm": (_one_fiber("mm", "0 0 0", "0.025 0.01 0.003"), True),
    "exactly 1 m": (_one_fiber("m", "0 0 0", "1 0 0"), False),
    "1 m and an ulp": (_one_fiber("m", "0 0 0", "1.0000000000000002 0 0"), True),
    "1 m as a polyline": (_one_fiber("m", "0 0 0", "0.5 0 0", "0.5 0.5 0"), False),
    "just over 1 m as a polyline": (
        _one_fiber("m", "0 0 0", "0.5 0 0", "0.5 0.5 0", "0.5 0.5 1e-6"),
        True,
    ),
    "0.1 mm": (_one_fiber("mm", "0 0 0", "0.1 0 0"), False),
    "just under 0.1 mm": (_one_fiber("mm", "0 0 0", "0.0999999 0 0"), True),
    "differences overflow": (_one_fiber("m", "-1e308 0 0", "1e308 0 0"), True),
}


@pytest.mark.parametrize("case", sorted(LENGTHS))
def test_fiber_length_bounds(cparser, case):  # noqa: F811  (the imported fixture)
    data, refused = LENGTHS[case]
    kind, result = outcome(data)
    assert (kind == "error") == refused, result
    if refused:
        assert result == 5  # the fiber line
        with pytest.raises(SpecimenError, match="units of line 3"):
            parse_specimen(data, "fuzz.txt")
    assert _compare(cparser, data, case) == (not refused)


# ---------------------------------------------------------------------------
# Writing and reading back

NAMES = st.text(string.ascii_letters + string.digits + "_.-", min_size=1, max_size=63)
IDENTIFIERS = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,62}", fullmatch=True)


def _length(points) -> float:
    length = 0.0
    for q, p in zip(points[:-1], points[1:]):
        dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
        d2 = dx * dx
        d2 += dy * dy
        d2 += dz * dz
        length += math.sqrt(d2)
    return length


@st.composite
def rotations(draw):
    """A rotation from a unit quaternion (entries of full precision)."""
    q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    assume(np.linalg.norm(q) > 0.1)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@st.composite
def fiber_properties(draw, exact):
    """Some of a fiber line's optional properties, each in its range, at its
    bounds now and then: stiffness (0, 1e9], transitionStrain (0, 0.5],
    damping [0, 1e9]; short decimals with exact=True, full precision else."""
    if exact:
        values = {
            "stiffness": st.integers(1, 10**12).map(lambda k: k / 1000),
            "transition_strain": st.integers(1, 5000).map(lambda k: k / 10000),
            "damping": st.integers(0, 10**12).map(lambda k: k / 1000),
        }
    else:
        values = {
            "stiffness": st.floats(0, 1e9, exclude_min=True),
            "transition_strain": st.floats(0, 0.5, exclude_min=True),
            "damping": st.floats(0, 1e9),
        }
    chosen = draw(st.lists(st.sampled_from(sorted(values)), unique=True, max_size=3))
    return {k: draw(values[k]) for k in chosen}


@st.composite
def valid_specimens(draw, exact=False):
    """A Specimen that obeys every rule.  Coordinates are whole micrometres,
    written with at most 6 decimals in the file's units, and stored as the
    reader computes them (value * 0.001 for mm), so that they survive
    15-digit writing exactly; with exact=False, rotations and parameter
    values have full precision."""
    units = draw(st.sampled_from(sorted(UNITS)))
    um = (lambda k: (k / 1000) * 0.001) if units == "mm" else (lambda k: k / 1e6)
    names = draw(st.lists(NAMES, min_size=1, max_size=4, unique=True))
    fibers = []
    for name in names:
        start = draw(st.lists(st.integers(-60000, 60000), min_size=3, max_size=3))
        # a fiber runs on from one insertion to the other: each step goes
        # 5000..8000 along the fiber's axis (one of +-x, +-y, +-z) and at most
        # 2000 across, so that it turns by less than 90 deg and its polyline
        # is less than twice its chord (the shape rules)
        axis, sign = draw(st.integers(0, 2)), draw(st.sampled_from([-1, 1]))
        across = st.integers(-2000, 2000)
        steps = draw(
            st.lists(st.tuples(st.integers(5000, 8000), across, across), min_size=1, max_size=7)
        )
        ks = [start]
        for along, a, b in steps:
            s = [a, b]
            s.insert(axis, sign * along)
            ks.append([p + q for p, q in zip(ks[-1], s)])
        points = [[um(k) for k in p] for p in ks]
        assume(MIN_FIBER_LENGTH <= _length(points) <= MAX_FIBER_LENGTH)
        strain = draw(st.integers(-8999, 9999)) / 10000
        fibers.append(Fiber(name, np.array(points), strain, **draw(fiber_properties(exact))))

    def pose():
        T = np.eye(4)
        T[:3, 3] = [
            um(k) for k in draw(st.lists(st.integers(-(10**6), 10**6), min_size=3, max_size=3))
        ]
        T[:3, :3] = draw(
            st.sampled_from(
                [np.eye(3), np.diag([1.0, -1, -1]), np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])]
            )
            if exact
            else rotations()
        )
        return T

    A = pose() if draw(st.booleans()) else np.eye(4)
    T0 = pose() if draw(st.booleans()) else np.eye(4)
    values = (
        st.integers(-(10**9), 10**9).map(lambda k: k / 1000)
        if exact
        else st.floats(allow_nan=False, allow_infinity=False)
    )
    params = draw(st.dictionaries(IDENTIFIERS, values, max_size=4))
    trajectories = draw(st.lists(NAMES, max_size=4, unique=True))
    return Specimen(draw(NAMES), units, fibers, A, T0, params, trajectories)


def _same(back: Specimen, spec: Specimen, exact: bool) -> None:
    assert back.name == spec.name and back.units == spec.units
    assert [f.name for f in back.fibers] == [f.name for f in spec.fibers]
    assert [f.ref_strain for f in back.fibers] == [f.ref_strain for f in spec.fibers]
    for a, b in zip(back.fibers, spec.fibers):
        assert np.array_equal(a.points, b.points), (a.name, a.points - b.points)
        # the fiber properties are written so that they read back bit for bit
        assert (a.stiffness, a.transition_strain, a.damping) == (
            b.stiffness,
            b.transition_strain,
            b.damping,
        )
    assert back.trajectories == spec.trajectories
    assert list(back.parameters) == list(spec.parameters)
    for T, U in (
        (back.acquisition_pose, spec.acquisition_pose),
        (back.sensor_reference, spec.sensor_reference),
    ):
        assert np.array_equal(T[:3, 3], U[:3, 3])
        if exact:
            assert np.array_equal(T, U)
        else:
            assert np.allclose(T, U, rtol=0, atol=1e-14)
    for k, v in spec.parameters.items():
        if exact:
            assert back.parameters[k] == v
        else:
            assert back.parameters[k] == pytest.approx(v, rel=1e-14, abs=0)


@bounded(100)
@given(valid_specimens(exact=True), st.text(string.printable, max_size=80))
def test_round_trip_exact(spec, comment):
    text = format_specimen(spec, comment)
    back = parse_specimen(text, "rt.txt")
    check_specimen(back)
    _same(back, spec, exact=True)
    assert format_specimen(back, comment) == text


@bounded(100)
@given(valid_specimens())
def test_round_trip_full_precision(spec):
    """15 significant digits: the rotations and parameters come back within
    1e-14, and writing what was read gives the same text."""
    text = format_specimen(spec)
    back = parse_specimen(text, "rt.txt")
    check_specimen(back)
    _same(back, spec, exact=False)
    assert format_specimen(back) == text


@bounded(150)
@given(
    valid_specimens(exact=True),
    st.text(max_size=200),
    st.floats(min_value=-0.9, max_value=1.0, exclude_min=True, exclude_max=True),
)
def test_written_text_is_read_back_or_refused(spec, comment, strain):
    """Anything format_specimen writes (any comment, any valid strain) reads
    back as the specimen, or is refused with a line, never silently wrong."""
    spec.fibers[0].ref_strain = strain
    text = format_specimen(spec, comment)
    try:
        back = parse_specimen(text, "rt.txt")
    except SpecimenError as e:
        assert 1 <= line_of(e, "rt.txt") <= n_lines(text.encode("utf-8", "surrogateescape"))
        return
    check_specimen(back)
    assert back.fibers[0].ref_strain == pytest.approx(strain, rel=1e-14, abs=0)
    for a, b in zip(back.fibers, spec.fibers):
        assert np.array_equal(a.points, b.points)
        assert (a.stiffness, a.transition_strain, a.damping) == (
            b.stiffness,
            b.transition_strain,
            b.damping,
        )
    assert back.trajectories == spec.trajectories


# ---------------------------------------------------------------------------
# Loading


@bounded(200)
@given(st.text(max_size=40))
def test_load_missing_path(name):
    """A path that does not exist (any name: NUL bytes, '..', empty) is a
    SpecimenError at line 0, naming the file."""
    base = REPO / "build-no-such-folder"
    assume(not base.exists())
    with pytest.raises(SpecimenError) as info:
        load_specimen(str(base) + "/" + name)  # never resolves: base does not exist
    message = str(info.value)
    assert message.startswith(str(base)) and ":0: cannot read" in message, message


# ---------------------------------------------------------------------------
# Fiber properties and trajectory lines in both readers


@bounded(150)
@given(valid_specimens())
def test_valid_specimens_c_agrees(cparser, spec):  # noqa: F811  (the imported fixture)
    """What format_specimen writes (fiber properties and trajectory lines
    included) is accepted by the C reader too, with the same values."""
    assert _compare(cparser, format_specimen(spec).encode(), "valid")


PROPERTY_TOKENS = st.one_of(
    st.sampled_from(
        [
            "stiffness",
            "transitionStrain",
            "damping",
            "Stiffness",
            "stiffnes",
            "trajectory",
            "0",
            "-0",
            "1",
            "0.06",
            "0.5",
            "0.5000000000000001",
            "1e9",
            "1000000000.0000001",
            "4.9e-324",
            "-1e-300",
            "1e400",
            "nan",
            "x",
            "+.5",
            "5.",
        ]
    ),
    st.floats(-2e9, 2e9).map(repr),
)


@bounded(300)
@given(
    st.lists(PROPERTY_TOKENS, max_size=9),
    st.lists(st.sampled_from(["t", "u", "t/", "", "a b", "T" * 63, "T" * 64]), max_size=4),
)
def test_fiber_properties_and_trajectories_c_agrees(cparser, tokens, trajectories):  # noqa: F811
    """Any tokens after a fiber's REFSTRAIN (keys known or not, repeated,
    out of range, an odd count) and any trajectory lines: both readers
    accept or refuse alike, at the same line, with the same message."""
    text = VALID.replace("fiber B 2 0.02", " ".join(["fiber B 2 0.02", *tokens]))
    text = text.replace(
        "units mm", "\n".join(["units mm", *(f"trajectory {t}" for t in trajectories)])
    )
    data = text.encode()
    c_err, _ = cparser(data)
    try:
        parse_specimen(data, "c.txt")
        py_err = None
    except SpecimenError as e:
        py_err = str(e)
    assert c_err == py_err
    _compare(cparser, data, "properties")
