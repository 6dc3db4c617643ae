"""Specimen files: the digitized surface fibers of one ligament.

The format is specified in data/README.md ("specimen.txt"); the C parser
fmu_src/core/specimen.c reads the same format and must accept and reject the
same files.  Everything returned here is in SI units: points and the
translation parts of the poses in metres.
"""

from __future__ import annotations

import math
import os
import re
import stat
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "SpecimenError",
    "Fiber",
    "Specimen",
    "load_specimen",
    "parse_specimen",
    "write_specimen",
    "format_specimen",
    "spline_length",
    "specimen_file",
    "MAX_FIBERS",
    "MAX_POINTS",
    "MAX_NAME",
    "MAX_LINE",
    "MAX_FILE",
    "ROTATION_TOL",
    "MIN_POINT_DISTANCE",
    "MIN_FIBER_LENGTH",
    "MAX_FIBER_LENGTH",
    "MAX_PARAMETERS",
    "is_rotation",
    "orthonormality_error",
]

MAGIC = "aclfiber-specimen"
VERSION = "1"
MAX_FIBERS = 64
MAX_POINTS = 100_000
MAX_NAME = 63  # characters (bytes) of a name token
MAX_LINE = 4096  # bytes of a line, without its LF and final CR
MAX_FILE = 64 * 1024 * 1024  # bytes
ROTATION_TOL = 1e-6  # largest |(R R^T)_ij - delta_ij| and |det R - 1|
MIN_POINT_DISTANCE = 1e-9  # m, between consecutive points of a fiber
# m, plausible polyline length of a fiber: a file in the wrong unit makes a
# fiber of 1 to 100 mm a thousand times too long or too short
MIN_FIBER_LENGTH = 1e-4
MAX_FIBER_LENGTH = 1.0
MAX_POSE_OFFSET = 1.0  # m, of a pose's translation from the femur frame's origin
# A ligament fiber's digitized polyline turns by at most 90 deg at a point
# and is at most twice its chord (fmu_src/core/specimen_checks.c says why)
MAX_LENGTH_CHORD = 2.0
MAX_PARAMETERS = 256
UNITS = {"mm": 1e-3, "m": 1.0}
SPECIMEN_FILE = "specimen.txt"

PathLike = str | Path


def number_text(x: float, other: float) -> str:
    """x as the FMU prints it beside ``other`` in messages: %g's six
    significant digits, or as many more as it takes to read on x's side of
    other (fmu_src/core/number_text.c)."""
    shown = f"{other:g}"
    for digits in range(6, 17):
        text = f"{x:.{digits}g}"
        read = float(text)
        if x == other or math.isnan(x) or math.isnan(other):
            return text
        if (read > other if x > other else read < other) and text != shown:
            return text
    return f"{x:.17g}"


class SpecimenError(ValueError):
    """A specimen (or trajectory) file is malformed: "FILE:LINE: problem"."""


@dataclass
class Fiber:
    name: str
    points: np.ndarray  # (n, 3), m, femur frame at the acquisition pose
    ref_strain: float = 0.0  # strain of the digitized shape
    # Optional properties of the 'fiber' line; None: the FMU's whole-ligament
    # parameters apply (data/README.md, "Per-fiber properties").
    stiffness: float | None = None  # N per unit strain (EA)
    transition_strain: float | None = None  # 1, Blankevoort toe region
    damping: float | None = None  # N s per unit strain rate

    @property
    def digitized_length(self) -> float:
        """Length (m) of the natural cubic spline through the points."""
        return spline_length(self.points)

    @property
    def rest_length(self) -> float:
        """Rest length (m) = digitized length / (1 + ref_strain)."""
        return self.digitized_length / (1.0 + self.ref_strain)


def _identity() -> np.ndarray:
    return np.eye(4)


@dataclass
class Specimen:
    name: str
    units: str  # units of the file: "mm" or "m"
    fibers: list[Fiber]  # ordered around the ligament
    acquisition_pose: np.ndarray = field(default_factory=_identity)  # 4x4, m
    sensor_reference: np.ndarray = field(default_factory=_identity)  # 4x4, m
    parameters: dict[str, float] = field(default_factory=dict)  # SI
    trajectories: list[str] = field(default_factory=list)  # names; the first is the default
    path: Path | None = None  # the specimen.txt read

    @property
    def folder(self) -> Path | None:
        return None if self.path is None else self.path.parent

    @property
    def scale(self) -> float:
        """Metres per file unit."""
        return UNITS[self.units]


# ---------------------------------------------------------------------------
# Reading.  Every rule below is a rule of fmu_src/core/specimen.c too.

_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
_COUNT = re.compile(r"[0-9]+\Z")
_NAME = re.compile(r"[A-Za-z0-9_.-]{1,63}\Z")  # specimen and fiber names
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,62}\Z")  # parameter names
_SEPARATORS = re.compile(rb"[ \t]+")  # tokens: split on spaces and tabs
_HEADER_KEYWORDS = (
    "name",
    "units",
    "acquisition_pose",
    "sensor_reference",
    "parameter",
    "trajectory",
)
# Optional 'fiber' line properties: key -> (attribute, low, high, low excluded).
FIBER_PROPERTIES = {
    "stiffness": ("stiffness", 0.0, 1e9, True),
    "transitionStrain": ("transition_strain", 0.0, 0.5, True),
    "damping": ("damping", 0.0, 1e9, False),
}
_RANGE_TEXT = {"stiffness": "(0, 1e9]", "transitionStrain": "(0, 0.5]", "damping": "[0, 1e9]"}
MAX_TRAJECTORIES = 64
_KEYWORDS = _HEADER_KEYWORDS + (MAGIC, "fibers", "fiber", "end")
_POSE_FIELDS = ("x", "y", "z", "R11", "R12", "R13", "R21", "R22", "R23", "R31", "R32", "R33")


def orthonormality_error(R: np.ndarray) -> tuple[float, float]:
    """(largest |(R R^T)_ij - delta_ij|, det R) of a 3x3 matrix."""
    R = np.asarray(R, dtype=float)
    return float(np.max(np.abs(R @ R.T - np.eye(3)))), float(np.linalg.det(R))


def is_rotation(R: np.ndarray, tol: float = ROTATION_TOL) -> bool:
    """R R^T = I and det R = +1, each within ``tol`` (the file formats' test)."""
    return _rotation_problem([float(v) for v in np.asarray(R, dtype=float).ravel()], tol) is None


def _rotation_problem(R: Sequence[float], tol: float = ROTATION_TOL) -> str | None:
    """None if the row-major 3x3 R is a rotation, else what is wrong.  The
    arithmetic is that of specimen.c, term by term, so both agree at the edge."""
    for i in range(3):
        for j in range(3):
            d = R[3 * i] * R[3 * j]
            d += R[3 * i + 1] * R[3 * j + 1]
            d += R[3 * i + 2] * R[3 * j + 2]
            if not abs(d - (1.0 if i == j else 0.0)) <= tol:
                return (
                    f"the rotation is not orthonormal (R R^T differs from I by more than {tol:g})"
                )
    det = R[0] * (R[4] * R[8] - R[5] * R[7])
    det -= R[1] * (R[3] * R[8] - R[5] * R[6])
    det += R[2] * (R[3] * R[7] - R[4] * R[6])
    if not abs(det - 1.0) <= tol:
        return f"the rotation has determinant {det:.9g}, not +1"
    return None


def _shown(token: str, limit: int = 76) -> str:
    """A printable, bounded copy of a token for messages."""
    text = "".join(c if "\x21" <= c <= "\x7e" else "?" for c in token[:limit])
    return text + "..." if len(token) > limit else text


class _Parser:
    """The state machine of specimen.c: magic line, header, fiber blocks, end."""

    def __init__(self, filename: str):
        self.filename = filename
        self.line = 0
        self.state = "magic"
        self.name: str | None = None
        self.units: str | None = None
        self.units_line = 0
        self.scale = 1.0
        self.poses: dict[str, list[float]] = {}
        self.pose_lines: dict[str, int] = {}
        self.parameters: dict[str, float] = {}
        self.trajectories: list[str] = []
        self.n_declared = 0
        self.fibers: list[Fiber] = []
        self.points: list[list[float]] = []  # of the fiber being read
        self.n_points = 0
        self.fiber_line = 0  # its 'fiber' record
        self.length = 0.0  # its polyline so far, m

    def fail(self, problem: str, line: int | None = None) -> SpecimenError:
        return SpecimenError(f"{self.filename}:{self.line if line is None else line}: {problem}")

    # -- tokens -------------------------------------------------------------
    def number(self, token: str, what: str) -> float:
        if not _NUMBER.match(token):
            raise self.fail(f"{what}: '{_shown(token)}' is not a number")
        value = float(token)
        if not math.isfinite(value):
            raise self.fail(f"{what}: '{_shown(token)}' is out of range")
        return value

    def count(self, token: str, what: str, lo: int, hi: int) -> int:
        if not _COUNT.match(token):
            raise self.fail(f"{what}: '{_shown(token)}' is not a non-negative integer")
        value = int(token)
        if not lo <= value <= hi:
            raise self.fail(f"{what}: {_shown(token)} is out of range {lo}..{hi}")
        return value

    def expect(self, toks: list[str], n: int, usage: str) -> None:
        if len(toks) != n:
            raise self.fail(
                f"'{_shown(toks[0])}' takes {n - 1} value{'' if n == 2 else 's'} "
                f"({usage}), got {len(toks) - 1}"
            )

    def pose(self, toks: list[str]) -> list[float]:
        self.expect(toks, 13, " ".join(_POSE_FIELDS))
        v = [self.number(t, w) for t, w in zip(toks[1:], _POSE_FIELDS)]
        problem = _rotation_problem(v[3:])
        if problem is not None:
            raise self.fail(f"{toks[0]}: {problem}")
        return v

    # -- lines --------------------------------------------------------------
    def content(self, toks: list[str]) -> None:
        if self.state == "magic":
            if toks[0] != MAGIC:
                raise self.fail(f"expected '{MAGIC} {VERSION}' as the first line")
            if len(toks) != 2:
                raise self.fail(f"expected '{MAGIC} {VERSION}'")
            if toks[1] != VERSION:
                raise self.fail(
                    f"unsupported format version '{_shown(toks[1])}' (expected {VERSION})"
                )
            self.state = "header"
        elif self.state == "header":
            self.header(toks)
        elif self.state == "fibers":
            self.between_fibers(toks)
        elif self.state == "points":
            if toks[0] in _KEYWORDS:
                raise self.fail(
                    f"fiber {self.fibers_name()}: fewer points than declared: "
                    f"{len(self.points)} of {self.n_points}"
                )
            self.point(toks)
        else:
            raise self.fail("content after 'end'")

    def header(self, toks: list[str]) -> None:
        key = toks[0]
        if key == "name":
            if self.name is not None:
                raise self.fail("duplicated keyword 'name'")
            self.expect(toks, 2, "the specimen name")
            if not _NAME.match(toks[1]):
                raise self.fail(
                    f"name '{_shown(toks[1])}': 1 to {MAX_NAME} characters "
                    "from A-Z a-z 0-9 _ . - expected"
                )
            self.name = toks[1]
        elif key == "units":
            if self.units is not None:
                raise self.fail("duplicated keyword 'units'")
            self.expect(toks, 2, "mm or m")
            if toks[1] not in UNITS:
                raise self.fail(f"units '{_shown(toks[1])}': expected mm or m")
            self.units = toks[1]
            self.units_line = self.line
            self.scale = UNITS[toks[1]]
        elif key in ("acquisition_pose", "sensor_reference"):
            if key in self.poses:
                raise self.fail(f"duplicated keyword '{key}'")
            self.poses[key] = self.pose(toks)
            self.pose_lines[key] = self.line
        elif key == "parameter":
            self.expect(toks, 3, "NAME VALUE")
            if not _IDENTIFIER.match(toks[1]):
                raise self.fail(
                    f"parameter name '{_shown(toks[1])}': an identifier of at most "
                    f"{MAX_NAME} characters expected"
                )
            if toks[1] in self.parameters:
                raise self.fail(f"duplicated parameter '{toks[1]}'")
            if len(self.parameters) >= MAX_PARAMETERS:
                raise self.fail(f"more than {MAX_PARAMETERS} parameters")
            self.parameters[toks[1]] = self.number(toks[2], "parameter value")
        elif key == "trajectory":
            self.expect(toks, 2, "the trajectory name")
            if not _NAME.match(toks[1]):
                raise self.fail(
                    f"trajectory name '{_shown(toks[1])}': 1 to {MAX_NAME} characters "
                    "from A-Z a-z 0-9 _ . - expected"
                )
            if toks[1] in self.trajectories:
                raise self.fail(f"duplicated trajectory '{toks[1]}'")
            if len(self.trajectories) >= MAX_TRAJECTORIES:
                raise self.fail(f"more than {MAX_TRAJECTORIES} trajectories")
            self.trajectories.append(toks[1])
        elif key == "fibers":
            self.expect(toks, 2, "the number of fibers")
            if self.name is None:
                raise self.fail("missing 'name' before 'fibers'")
            if self.units is None:
                raise self.fail("missing 'units' before 'fibers'")
            self.n_declared = self.count(toks[1], "fibers", 1, MAX_FIBERS)
            self.check_pose_offsets()
            self.state = "fibers"
        elif key == "fiber":
            raise self.fail("'fiber' before 'fibers'")
        elif key == "end":
            raise self.fail("missing 'fibers' before 'end'")
        elif key == MAGIC:
            raise self.fail(f"duplicated keyword '{MAGIC}'")
        elif _NUMBER.match(key):
            raise self.fail("point outside a fiber block")
        else:
            raise self.fail(f"unknown keyword '{_shown(key)}'")

    def between_fibers(self, toks: list[str]) -> None:
        key = toks[0]
        if key == "fiber":
            self.fiber(toks)
        elif key == "end":
            if len(toks) != 1:
                raise self.fail("'end' takes no values")
            if len(self.fibers) < self.n_declared:
                raise self.fail(
                    f"fewer fibers than declared: {len(self.fibers)} of {self.n_declared}"
                )
            self.state = "end"
        elif key in _HEADER_KEYWORDS or key in ("fibers", MAGIC):
            raise self.fail(f"'{key}' must come before the fibers, once")
        elif _NUMBER.match(key):
            if not self.fibers:
                raise self.fail("point outside a fiber block")
            raise self.fail(
                f"fiber {self.fibers[-1].name}: more points than declared "
                f"({len(self.fibers[-1].points)})"
            )
        else:
            raise self.fail(f"unknown keyword '{_shown(key)}'")

    def fiber(self, toks: list[str]) -> None:
        if len(self.fibers) >= self.n_declared:
            raise self.fail(f"more fibers than declared ({self.n_declared})")
        n = len(toks)
        if n < 4 or n > 4 + 2 * len(FIBER_PROPERTIES) or n % 2:
            raise self.fail(
                "'fiber' takes NAME NPOINTS REFSTRAIN and optional KEY VALUE pairs "
                f"(stiffness, transitionStrain, damping), got {n - 1} values"
            )
        name = toks[1]
        if not _NAME.match(name):
            raise self.fail(
                f"fiber name '{_shown(name)}': 1 to {MAX_NAME} characters "
                "from A-Z a-z 0-9 _ . - expected"
            )
        if any(f.name == name for f in self.fibers):
            raise self.fail(f"duplicated fiber name '{name}'")
        self.n_points = self.count(toks[2], "number of points", 2, MAX_POINTS)
        e = self.number(toks[3], "reference strain")
        if not (e > -0.9 and e < 1.0):
            raise self.fail(f"reference strain {_shown(toks[3])}: must be > -0.9 and < 1")
        props: dict[str, float] = {}
        for key, value in zip(toks[4::2], toks[5::2]):
            if key not in FIBER_PROPERTIES:
                raise self.fail(
                    f"fiber {name}: unknown property '{_shown(key)}' "
                    "(stiffness, transitionStrain or damping)"
                )
            attr, lo, hi, lo_open = FIBER_PROPERTIES[key]
            if attr in props:
                raise self.fail(f"fiber {name}: duplicated property '{key}'")
            v = self.number(value, key)
            if not ((v > lo if lo_open else v >= lo) and v <= hi):
                raise self.fail(
                    f"fiber {name}: {key} {_shown(value)} is outside {_RANGE_TEXT[key]}"
                )
            props[attr] = v
        self.fibers.append(Fiber(name, np.empty((0, 3)), e, **props))
        self.points = []
        self.fiber_line = self.line
        self.length = 0.0
        self.state = "points"

    def fibers_name(self) -> str:
        return self.fibers[-1].name

    def point(self, toks: list[str]) -> None:
        if len(toks) != 3:
            raise self.fail(
                f"fiber {self.fibers_name()}: a point takes 3 coordinates, got {len(toks)}"
            )
        p = [self.number(t, w) * self.scale for t, w in zip(toks, "xyz")]
        if self.points:
            q = self.points[-1]
            dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
            d2 = dx * dx
            d2 += dy * dy
            d2 += dz * dz
            d = math.sqrt(d2)
            if d < MIN_POINT_DISTANCE:
                raise self.fail(
                    f"fiber {self.fibers_name()}: point {len(self.points) + 1} coincides "
                    f"with the previous one (closer than {MIN_POINT_DISTANCE:g} m)"
                )
            self.length += d
        self.points.append(p)
        if len(self.points) == self.n_points:
            if not MIN_FIBER_LENGTH <= self.length <= MAX_FIBER_LENGTH:
                raise self.fail(
                    f"fiber {self.fibers_name()}: its points span {self.length:.6g} m "
                    f"(polyline), outside {MIN_FIBER_LENGTH:g}..{MAX_FIBER_LENGTH:g} m: "
                    f"are they in the units of line {self.units_line} "
                    f"('units {self.units}')?",
                    self.fiber_line,
                )
            self.check_shape()
            self.fibers[-1].points = np.array(self.points, dtype=float)
            self.points = []
            self.state = "fibers"

    def check_pose_offsets(self) -> None:
        """The poses' translations, in metres now that the units are known."""
        for key in ("acquisition_pose", "sensor_reference"):
            for k, w in enumerate("xyz"):
                v = self.poses[key][k] * self.scale if key in self.poses else 0.0
                if not abs(v) <= MAX_POSE_OFFSET:
                    raise self.fail(
                        f"{key}: its {w} = {number_text(v, math.copysign(MAX_POSE_OFFSET, v))} m "
                        f"is more than {MAX_POSE_OFFSET:g} m "
                        f"from the femur frame's origin: are the values in the units of line "
                        f"{self.units_line} ('units {self.units}')?",
                        self.pose_lines[key],
                    )

    def check_shape(self) -> None:
        """No closed loop, no fold back, no zig-zag (the complete fiber)."""
        name, pts = self.fibers_name(), self.points
        first, last = pts[0], pts[-1]
        chord = math.sqrt(
            (last[0] - first[0]) * (last[0] - first[0])
            + (last[1] - first[1]) * (last[1] - first[1])
            + (last[2] - first[2]) * (last[2] - first[2])
        )
        if not chord >= MIN_POINT_DISTANCE:
            raise self.fail(
                f"fiber {name}: its last point coincides with its first (a closed loop); a "
                "fiber runs from its femoral insertion to its tibial one",
                self.fiber_line,
            )

        def direction(k: int) -> list[float]:
            a, b = pts[k], pts[k + 1]
            d = math.sqrt(
                (b[0] - a[0]) * (b[0] - a[0])
                + (b[1] - a[1]) * (b[1] - a[1])
                + (b[2] - a[2]) * (b[2] - a[2])
            )
            return [(b[q] - a[q]) / d for q in range(3)]

        for k in range(1, len(pts) - 1):
            u, w = direction(k - 1), direction(k)
            c = u[0] * w[0] + u[1] * w[1] + u[2] * w[2]
            if c < 0.0:
                angle = math.acos(max(-1.0, c)) * 180.0 / math.pi
                raise self.fail(
                    f"fiber {name}: it folds back at point {k + 1} (turns by "
                    f"{number_text(angle, 90.0)} deg, at most 90)",
                    self.fiber_line,
                )
        if self.length > MAX_LENGTH_CHORD * chord:
            raise self.fail(
                f"fiber {name}: its points span {self.length:.6g} m, "
                f"{number_text(self.length / chord, MAX_LENGTH_CHORD)} times the {chord:.6g} m between its first "
                "and last (at most 2: a zig-zag or a loop?)",
                self.fiber_line,
            )

    def finish(self) -> Specimen:
        last = max(self.line, 1)
        if self.state == "magic":
            raise self.fail(f"empty file: no '{MAGIC} {VERSION}' header", last)
        if self.state == "points":
            raise self.fail(
                f"missing 'end' (file truncated in fiber {self.fibers_name()}, "
                f"{len(self.points)} of {self.n_points} points)",
                last,
            )
        if self.state != "end":
            raise self.fail("missing 'end' (file truncated?)", last)
        poses = {}
        for key in ("acquisition_pose", "sensor_reference"):
            T = np.eye(4)
            if key in self.poses:
                v = self.poses[key]
                T[:3, 3] = np.array(v[:3]) * self.scale
                T[:3, :3] = np.array(v[3:]).reshape(3, 3)
            poses[key] = T
        assert self.name is not None and self.units is not None
        return Specimen(
            name=self.name,
            units=self.units,
            fibers=self.fibers,
            acquisition_pose=poses["acquisition_pose"],
            sensor_reference=poses["sensor_reference"],
            parameters=self.parameters,
            trajectories=self.trajectories,
        )


def _encoded(text: str, filename: str) -> bytes:
    """A str as the bytes of a file: UTF-8, and the lone surrogates U+DC80..
    U+DCFF that Python's surrogateescape decoding makes of undecodable bytes
    back to those bytes.  Any other lone surrogate cannot be a file's content."""
    try:
        return text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError as e:
        line = text.count("\n", 0, e.start) + 1
        raise SpecimenError(
            f"{filename}:{line}: character U+{ord(text[e.start]):04X} (a lone "
            "surrogate) cannot be encoded as UTF-8"
        ) from None


def parse_specimen(
    data: bytes | bytearray | memoryview | str, filename: str = "<specimen>"
) -> Specimen:
    """Parse specimen text (bytes, or str encoded as UTF-8); ``filename`` is
    used in messages.  Raises SpecimenError("FILE:LINE: problem").  Like
    acl_specimen_parse, no size limit here: load_specimen enforces 64 MiB."""
    if isinstance(data, str):
        data = _encoded(data, filename)
    elif isinstance(data, (bytearray, memoryview)):
        data = bytes(data)
    elif not isinstance(data, bytes):
        raise TypeError(f"specimen text must be bytes or str, not {type(data).__name__}")
    parser = _Parser(filename)
    lines = data.split(b"\n")
    if lines[-1] == b"":
        lines.pop()  # the terminator of the last line is no line
    for number, raw in enumerate(lines, start=1):
        parser.line = number
        if raw.endswith(b"\r"):
            raw = raw[:-1]
        if b"\0" in raw:
            raise parser.fail("NUL byte in the file")
        if len(raw) > MAX_LINE:
            raise parser.fail(f"line longer than {MAX_LINE} characters")
        raw = raw.split(b"#", 1)[0]
        toks = [t.decode("latin-1") for t in _SEPARATORS.split(raw) if t]
        if toks:
            parser.content(toks)
    return parser.finish()


def specimen_file(folder_or_file: PathLike) -> Path:
    """The specimen.txt of a specimen folder, or the file itself."""
    p = Path(folder_or_file)
    return p / SPECIMEN_FILE if p.is_dir() else p


def read_bounded(path: Path, error: type) -> bytes:
    """The bytes of a regular data file of at most MAX_FILE bytes; otherwise,
    or if it cannot be read, ``error`` ("FILE:0: problem").  A directory, pipe,
    device or socket is refused before it is opened: opening a named pipe
    blocks until a writer comes, and a device may never end."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        mode = None  # open() below says why
    if mode is not None and not stat.S_ISREG(mode):
        kind = "a directory" if stat.S_ISDIR(mode) else "a pipe, a device or a socket"
        raise error(f"{path}:0: is not a regular file ({kind})")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE + 1)
    except OSError as e:
        raise error(f"{path}:0: cannot read: {e.strerror or e}") from e
    except ValueError as e:  # e.g. a NUL byte in the path
        shown = str(path).replace("\0", "\\0")
        raise error(f"{shown}:0: cannot read: {e}") from e
    if len(data) > MAX_FILE:
        raise error(f"{path}:0: file larger than {MAX_FILE // (1024 * 1024)} MiB")
    return data


def load_specimen(folder_or_file: PathLike) -> Specimen:
    """Read a specimen folder (its specimen.txt) or file."""
    path = specimen_file(folder_or_file)
    spec = parse_specimen(read_bounded(path, SpecimenError), str(path))
    spec.path = path
    return spec


# ---------------------------------------------------------------------------
# Writing


def _num(v: float, lo: float = -math.inf, hi: float = math.inf) -> str:
    """v with 15 significant digits (short, and the same text when what was
    read is written again) where they read back as v, else exactly (repr):
    so a file reproduces its numbers bit for bit, 1.7976931348623157e308
    does not become 1.79769313486232e+308 (which overflows), nor a strain
    0.9999999999999999 1 (outside (lo, hi))."""
    v = float(v)
    text = f"{v:.15g}"
    if text == "-0":
        return "0"
    back = float(text)
    return text if back == v and lo < back < hi else repr(v)


def _scaled_num(v: float, scale: float) -> str:
    """The text of a length v (m) in file units of ``scale`` metres: the
    shortest of 15, 16, 17 significant digits (and the neighbours of the
    17-digit value) that the reader's float(text) * scale turns back into v
    exactly, else repr(v / scale).  With scale 1 this is _num(v).  (Judging
    the text in file units instead, float(text) == v / scale, loses the last
    bit of a length in mm: 6.6e-05 m written as 0.06600000000000001 reads
    back as 6.600000000000001e-05, and writing what was read changes the
    text.)"""
    v = float(v)
    if scale == 1.0:
        return _num(v)
    x = v * (1.0 / scale)
    candidates = [f"{x:.15g}", f"{x:.16g}", f"{x:.17g}"]
    if math.isfinite(x):
        candidates += [repr(math.nextafter(x, -math.inf)), repr(math.nextafter(x, math.inf))]
    for text in candidates:
        back = float(text)
        if back * scale == v and math.isfinite(back):
            return "0" if text in ("-0", "-0.0") else text
    return repr(x)


def format_specimen(spec: Specimen, comment: str = "") -> str:
    """Specimen text for ``spec`` (points in metres, written in spec.units).

    ``comment`` is written first, each line prefixed with '# '."""
    if spec.units not in UNITS:
        raise ValueError(f"units must be 'mm' or 'm', got {spec.units!r}")
    out: list[str] = [f"# {line}".rstrip() for line in comment.splitlines()]
    out += [f"{MAGIC} {VERSION}", f"name {spec.name}", f"units {spec.units}"]
    for key, T in (
        ("acquisition_pose", spec.acquisition_pose),
        ("sensor_reference", spec.sensor_reference),
    ):
        T = np.asarray(T, dtype=float)
        if not np.array_equal(T, np.eye(4)):
            out.append(
                key
                + " "
                + " ".join(
                    [_scaled_num(v, UNITS[spec.units]) for v in T[:3, 3]]
                    + [_num(v) for v in T[:3, :3].ravel()]
                )
            )
    for pname, value in spec.parameters.items():
        out.append(f"parameter {pname} {_num(value)}")
    out += [f"trajectory {name}" for name in spec.trajectories]
    out.append(f"fibers {len(spec.fibers)}")
    for fb in spec.fibers:
        pts = np.asarray(fb.points, dtype=float)
        props = "".join(
            f" {key} {_num(getattr(fb, attr))}"
            for key, (attr, *_) in FIBER_PROPERTIES.items()
            if getattr(fb, attr) is not None
        )
        out.append(f"fiber {fb.name} {len(pts)} {_num(fb.ref_strain, -0.9, 1.0)}{props}")
        out += [" ".join(_scaled_num(c, UNITS[spec.units]) for c in p) for p in pts]
    out.append("end")
    return "\n".join(out) + "\n"


def write_specimen(path: PathLike, spec: Specimen, comment: str = "") -> Path:
    """Write ``spec`` to ``path`` (a file, or a folder: its specimen.txt) and
    check that it reads back.  Returns the file written."""
    path = Path(path)
    if path.is_dir():
        path = path / SPECIMEN_FILE
    text = format_specimen(spec, comment)
    parse_specimen(text, str(path))  # never write a file we would reject
    path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------
# Geometry shared with the C code (fmu_src/core/spline.h)


def spline_length(points: Sequence[Sequence[float]]) -> float:
    """Length of the curve the C code resamples: the natural cubic spline
    through the points, parameterized by cumulative chord length
    (scipy CubicSpline(t, pts, bc_type='natural')), integrated per segment."""
    from scipy.integrate import quad
    from scipy.interpolate import CubicSpline

    pts = np.asarray(points, dtype=float)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    if len(pts) == 2:
        return float(seg[0])
    t = np.concatenate([[0.0], np.cumsum(seg)])
    d = CubicSpline(t, pts, bc_type="natural").derivative()
    speed = lambda s: float(np.linalg.norm(d(s)))  # noqa: E731
    return float(
        sum(
            quad(speed, t[i], t[i + 1], epsabs=0.0, epsrel=1e-13, limit=200)[0]
            for i in range(len(t) - 1)
        )
    )
