"""Open and drive an ACLFiber FMU (FMI 2 or FMI 3 co-simulation) with fmpy.

This module is the only place that talks FMI.  It uses fmpy's low-level
classes (``FMU2Slave``, ``FMU3Slave``) so that every call is explicit:

    with open_fmu("dist/ACLFiber_fmi2.fmu", parameters={"stiffness": 2e5},
                  inputs=pose_vector) as fmu:
        row0 = fmu.read_outputs()            # equilibrium at the initial pose
        fmu.set_inputs(next_pose_vector)
        fmu.do_step(0.0, 0.01)               # the pose is reached at t + h
        row1 = fmu.read_outputs()

Outputs are returned as numpy structured records whose field names are the
FMI 2 scalar names (``fiber[3].force``, ``tibia.F[2]``, ...) for both FMI
versions, so results of the two FMUs can be compared column by column.  An
FMI 3 array element is named like its FMI 2 twin (buildscripts/generate.py):
under the ``fiber`` prefix the first index is the fiber's and goes on the
prefix (``fiber.force`` -> ``fiber[i].force``, ``fiber.shape`` ->
``fiber[i].shape[k,j]``); any other array gets the index appended
(``tibia.F[1]``, ``tibia.R[2,3]``).  Indices are 1-based, row-major.

Every failing FMI call raises :class:`FMUError`, which names the call and
carries the messages the FMU logged.  The instance is always terminated and
freed when the ``with`` block ends, also after an error.
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free
from fmpy.fmi1 import FMICallException
from fmpy.model_description import read_model_description

from .trajectory import vector_to_pose

__all__ = [
    "FMUError",
    "FMU",
    "open_fmu",
    "extracted",
    "read_description",
    "variables",
    "fiber_count",
    "scalar_names",
]

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

# Types whose values are read into float64 columns; every other output type
# (integers, enumerations, booleans) is read into int64 columns.
_REAL_TYPES = {"Real", "Float64", "Float32"}


class FMUError(RuntimeError):
    """An FMI call failed or the FMU cannot be used.

    Attributes: ``call`` (the FMI function or step, e.g. ``fmi2DoStep``),
    ``status`` (FMI status name or None), ``messages`` (the FMU's log lines,
    oldest first, at most the last 200)."""

    def __init__(self, call, problem, status=None, messages=()):
        self.call = call
        self.status = status
        self.messages = list(messages)
        text = f"{call}: {problem}"
        if self.messages:
            text += "\nFMU log:\n" + "\n".join("  " + m for m in self.messages[-20:])
        super().__init__(text)

    @property
    def refused_parameter(self):
        """The FMU's reason when it refused a parameter value (its log line
        "...: invalid parameter: REASON"), else None: a wrong input, not a
        failure of the model."""
        for m in reversed(self.messages):
            head, sep, reason = m.partition("invalid parameter: ")
            if sep:
                return reason.strip()
        return None


# --------------------------------------------------------------------------
# Model description


def read_description(path):
    """The fmpy ``ModelDescription`` of an FMU file or extracted folder."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"FMU not found: {path}")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as e:  # fmpy raises plain Exception on malformed files
        raise FMUError("read_model_description", f"cannot read {path}: {e}") from e
    return md


@contextlib.contextmanager
def extracted(path, prefix="aclfiber_fmu_"):
    """The FMU unzipped into a temporary folder, removed after the block: many
    runs open it without unzipping it each time, and a rebuild of the .fmu
    meanwhile does not mix binaries."""
    tmp = tempfile.mkdtemp(prefix=prefix)
    try:
        yield Path(extract(str(path), tmp))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def provides_directional_derivatives(path):
    """Whether the FMU's co-simulation interface declares directional
    derivatives (read from the XML: fmpy 0.3.32 does not read FMI 3's
    providesDirectionalDerivatives)."""
    import xml.etree.ElementTree as ET
    import zipfile

    path = Path(path)
    if path.is_dir():
        root = ET.parse(path / "modelDescription.xml").getroot()
    else:
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None:
        return False
    return any(
        cs.get(a) in ("true", "1")
        for a in ("providesDirectionalDerivative", "providesDirectionalDerivatives")
    )


def _dims(md, var):
    """Shape of a model variable: () for a scalar (FMI 2 and FMI 3)."""
    shape = []
    for d in getattr(var, "dimensions", None) or []:
        if d.start is not None:
            shape.append(int(d.start))
        else:  # the size is held by a structural parameter
            ref = next(v for v in md.modelVariables if v.valueReference == d.valueReference)
            shape.append(int(ref.start))
    return tuple(shape)


def _size(md, var):
    """Number of scalar elements of a variable."""
    return int(np.prod(_dims(md, var), dtype=np.int64))


def scalar_names(md, var):
    """FMI 2 style scalar names of a variable's elements (row-major)."""
    shape = _dims(md, var)
    if not shape:
        return [var.name]
    head, dot, tail = var.name.partition(".")
    names = []
    for idx in itertools.product(*(range(1, n + 1) for n in shape)):
        if head == "fiber" and dot:  # the first index is the fiber's
            inner = f"[{','.join(map(str, idx[1:]))}]" if len(idx) > 1 else ""
            names.append(f"fiber[{idx[0]}].{tail}{inner}")
        else:
            names.append(f"{var.name}[{','.join(map(str, idx))}]")
    return names


def variables(path_or_md):
    """All model variables as a structured array, one row per variable.

    Fields: name, causality, variability, type, shape (e.g. "12" or "3x3", ""
    for scalars), unit, start, min, max ("" where the model description
    gives none), choices (an enumeration's "value=name" items, comma
    separated), description.
    """
    md = path_or_md if hasattr(path_or_md, "modelVariables") else read_description(path_or_md)
    rows = []
    for v in md.modelVariables:
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        shape = "x".join(map(str, _dims(md, v)))
        items = getattr(v.declaredType, "items", None) or []
        rows.append(
            (
                v.name,
                v.causality or "",
                v.variability or "",
                v.type or "",
                shape,
                unit or "",
                "" if v.start is None else str(v.start),
                "" if v.min is None else str(v.min),
                "" if v.max is None else str(v.max),
                ",".join(f"{i.value}={i.name}" for i in items),
                v.description or "",
            )
        )
    width = max([len(r[-1]) for r in rows] + [1])
    dtype = [
        ("name", "U64"),
        ("causality", "U24"),
        ("variability", "U16"),
        ("type", "U16"),
        ("shape", "U16"),
        ("unit", "U16"),
        ("start", "U256"),
        ("min", "U32"),
        ("max", "U32"),
        ("choices", "U256"),
        ("description", f"U{max(width, 1)}"),
    ]
    return np.array(rows, dtype=dtype)


def fiber_count(path_or_md):
    """Number of fibers the FMU was built for (from its ``fiber...force`` outputs)."""
    md = path_or_md if hasattr(path_or_md, "modelVariables") else read_description(path_or_md)
    n = 0
    for v in md.modelVariables:
        if re.fullmatch(r"fiber\[\d+\]\.force", v.name):
            n += 1
        elif v.name == "fiber.force":
            n += _size(md, v)
    if n == 0:
        raise FMUError("fiber_count", "the FMU has no fiber force outputs; is it an ACLFiber FMU?")
    return n


# --------------------------------------------------------------------------
# Values: conversion from user input (CLI strings) to FMI values


def _convert(var, value):
    """Convert a Python or string value to what fmpy's setter for var expects."""
    t = var.type
    try:
        if t in _REAL_TYPES:
            return float(value)
        if t == "Boolean":
            if isinstance(value, str):
                low = value.strip().lower()
                if low in ("1", "true", "yes", "on"):
                    return True
                if low in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            return bool(value)
        if t == "String":
            return str(value)
        if (
            t == "Enumeration"
            and isinstance(value, str)
            and not value.strip().lstrip("-").isdigit()
        ):
            items = var.declaredType.items if var.declaredType is not None else []
            for item in items:
                if item.name.lower() == value.strip().lower():
                    return int(item.value)
            names = ", ".join(f"{i.name} ({i.value})" for i in items)
            raise ValueError(f"{value!r} is not one of {names}")
        # Integer, Int8..UInt64, Enumeration given as a number
        f = float(value)
        if f != int(f):
            raise ValueError(value)
        return int(f)
    except (TypeError, ValueError) as e:
        detail = str(e) if "is not one of" in str(e) else f"{value!r} is not a valid {t}"
        raise ValueError(f"parameter {var.name}: {detail}") from None


# --------------------------------------------------------------------------
# The instance


class FMU:
    """One instantiated co-simulation FMU with real inputs, an ACLFiber or an
    ACLKnee one (use :func:`open_fmu`, or this class directly to time
    initialization separately).

    path: .fmu file or extracted folder.  logging_on: False keeps only the
    FMU's warning and error categories on (their messages go into
    ``messages`` and into every FMUError); True enables all categories.
    After construction: ``set_parameters`` / ``set_inputs``, then
    ``initialize``, then ``set_inputs`` / ``do_step`` / ``read_outputs``;
    ``close`` (or the end of a ``with`` block) frees the instance."""

    def __init__(self, path, instance_name="aclfiber", logging_on=False):
        self.path = Path(path)
        self.md = read_description(self.path)
        self.fmi_version = self.md.fmiMajorVersion
        if self.fmi_version not in (2, 3):
            raise FMUError(
                "open", f"{self.path}: FMI {self.md.fmiVersion} is not supported (2 or 3)"
            )
        if self.md.coSimulation is None:
            raise FMUError("open", f"{self.path}: not a co-simulation FMU")
        self.messages = collections.deque(maxlen=200)
        self._by_name = {v.name: v for v in self.md.modelVariables}
        self._unzipdir = None
        self._slave = None
        self._callbacks = None
        self._instantiated = False
        self._initialized = False
        self._prefix = "fmi2" if self.fmi_version == 2 else "fmi3"
        self._setup_io()
        self._open(instance_name, logging_on)

    # -- layout of inputs and outputs ------------------------------------

    def _setup_io(self):
        md = self.md
        self.inputs = [v for v in md.modelVariables if v.causality == "input"]
        self.outputs = [v for v in md.modelVariables if v.causality == "output"]
        self.parameters = [
            v for v in md.modelVariables if v.causality in ("parameter", "structuralParameter")
        ]
        self.input_names = [n for v in self.inputs for n in scalar_names(md, v)]
        self.output_names = [n for v in self.outputs for n in scalar_names(md, v)]
        # Outputs grouped by getter: (getter type, [vr...], n values, [column index...])
        groups = collections.OrderedDict()
        col = 0
        fields = []
        self._real_outputs = {}  # FMI 2 scalar name -> (variable, element)
        for v in self.outputs:
            n = _size(md, v)
            if v.type in _REAL_TYPES:
                for k, name in enumerate(scalar_names(md, v)):
                    self._real_outputs[name] = (v, k)
            key = self._api_type(v)
            g = groups.setdefault(key, ([], [], []))
            g[0].append(v.valueReference)
            g[1].append(n)
            g[2].extend(range(col, col + n))
            kind = np.float64 if v.type in _REAL_TYPES else np.int64
            fields.extend((name, kind) for name in scalar_names(md, v))
            col += n
        self._output_groups = [(k, vrs, sum(ns), cols) for k, (vrs, ns, cols) in groups.items()]
        self.output_dtype = np.dtype(fields)
        self._input_vrs = []
        for v in self.inputs:
            if v.type not in _REAL_TYPES:
                raise FMUError(
                    "open", f"input {v.name} has type {v.type}; only real inputs are supported"
                )
            self._input_vrs.append((v.valueReference, _size(md, v)))
        self.n_inputs = sum(n for _, n in self._input_vrs)

    def _api_type(self, v):
        """Name of the fmpy getter/setter suffix for a variable."""
        if self.fmi_version == 2:
            return {
                "Real": "Real",
                "Integer": "Integer",
                "Enumeration": "Integer",
                "Boolean": "Boolean",
                "String": "String",
            }[v.type]
        return {"Enumeration": "Int64"}.get(v.type, v.type)

    # -- lifetime ---------------------------------------------------------

    def _log(self, status, category, message):
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        cat = (
            category.decode("utf-8", "replace") if isinstance(category, bytes) else (category or "")
        )
        self.messages.append(f"[{label}]{' ' + cat if cat else ''} {text}".rstrip())

    def _open(self, instance_name, logging_on):
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        if self.path.is_dir():
            unzipdir = self.path
        else:
            self._unzipdir = tempfile.mkdtemp(prefix="aclfiber_fmu_")
            unzipdir = extract(str(self.path), self._unzipdir)
        cls = FMU2Slave if self.fmi_version == 2 else FMU3Slave
        try:
            self._slave = cls(
                guid=self.md.guid,
                unzipDirectory=str(unzipdir),
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=instance_name,
            )
        except Exception as e:  # missing binary for this platform, bad library
            self._cleanup_files()
            raise FMUError("load", f"{self.path}: {e}") from e

        try:
            if self.fmi_version == 2:
                from fmpy.fmi2 import (
                    fmi2CallbackAllocateMemoryTYPE,
                    fmi2CallbackFreeMemoryTYPE,
                    fmi2CallbackFunctions,
                    fmi2CallbackLoggerTYPE,
                )

                # No fmpy.logging.addLoggerProxy: its native proxy keeps ONE
                # process-wide logger, so it would hand the messages of every
                # later fmpy instance (fmpy's default callbacks use it too) to
                # this closure, and crash once it is freed.  Not needed: the
                # FMU passes no format arguments and writes '%' as '%%'.
                def logger(env, instance, status, category, message):
                    text = (
                        message.decode("utf-8", "replace")
                        if isinstance(message, bytes)
                        else message
                    )
                    self._log(status, category, (text or "").replace("%%", "%"))

                cb = fmi2CallbackFunctions()
                cb.logger = fmi2CallbackLoggerTYPE(logger)
                cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
                cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
                self._callbacks = (cb, logger)
                self._call("fmi2Instantiate", self._slave.instantiate, callbacks=cb, loggingOn=True)
            else:

                def log_message(env, status, category, message):
                    self._log(status, category, message)

                self._callbacks = log_message
                self._call(
                    "fmi3InstantiateCoSimulation",
                    self._slave.instantiate,
                    loggingOn=True,
                    logMessage=log_message,
                )
        except BaseException:
            self._release_library()
            self._cleanup_files()
            raise
        self._instantiated = True
        try:
            self._select_log_categories(logging_on)
        except BaseException:
            self.close()
            raise

    def _select_log_categories(self, everything):
        """The instance is created with logging on, so that errors during
        instantiation are seen; then, unless ``everything``, only the status
        categories (warnings, discards, errors) stay on: the FMU's log is
        kept for the error messages without the cost of per-step events."""
        if everything:
            return
        names = [c.name for c in self.md.logCategories]
        keep = [n for n in names if n.startswith("logStatus")]
        if keep and len(keep) < len(names):
            self._call(f"{self._prefix}SetDebugLogging", self._slave.setDebugLogging, True, keep)

    def _call(self, name, fn, *args, **kwargs):
        """Run one fmpy call; turn a failure into FMUError with the log."""
        try:
            return fn(*args, **kwargs)
        except FMICallException as e:
            status = _STATUS[e.status] if 0 <= e.status < len(_STATUS) else str(e.status)
            raise FMUError(e.function, f"returned {status}", status, self.messages) from None
        except FMUError:
            raise
        except Exception as e:
            raise FMUError(name, str(e), None, self.messages) from e

    def initialize(self, start_time=0.0, tolerance=None):
        """Enter and exit initialization mode: the FMU solves the initial pose."""
        if self.fmi_version == 2:
            self._call(
                "fmi2SetupExperiment",
                self._slave.setupExperiment,
                tolerance=tolerance,
                startTime=start_time,
            )
            self._call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)
            self._call("fmi2ExitInitializationMode", self._slave.exitInitializationMode)
        else:
            self._call(
                "fmi3EnterInitializationMode",
                self._slave.enterInitializationMode,
                tolerance=tolerance,
                startTime=start_time,
            )
            self._call("fmi3ExitInitializationMode", self._slave.exitInitializationMode)
        self._initialized = True

    def close(self):
        """Terminate (if initialized) and free the instance; idempotent."""
        if self._slave is None:
            return
        try:
            if self._initialized:
                try:
                    self._slave.terminate()
                except Exception:
                    pass  # the instance may be in an error state; still free it
            if self._instantiated:
                fn = getattr(self._slave, f"{self._prefix}FreeInstance")
                fn(self._slave.component)
        finally:
            self._initialized = self._instantiated = False
            self._release_library()
            self._cleanup_files()

    def _release_library(self):
        if self._slave is not None:
            try:
                self._slave.freeLibrary()
            except Exception:
                pass
            self._slave = None

    def _cleanup_files(self):
        if self._unzipdir is not None:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # -- values -----------------------------------------------------------

    def set_parameters(self, parameters):
        """Set parameters by name ({name: value}); values may be strings.

        Raises ValueError for an unknown name, a variable that is not a
        parameter or a value that does not fit the variable's type."""
        for name, value in (parameters or {}).items():
            var = self._by_name.get(name)
            if var is None or var.causality not in ("parameter", "structuralParameter"):
                known = ", ".join(sorted(v.name for v in self.parameters))
                if var is None:
                    raise ValueError(f"unknown parameter {name!r}; parameters: {known}")
                raise ValueError(
                    f"{name} is not a parameter but an {var.causality}; parameters: {known}"
                )
            self._set(var, [_convert(var, value)])

    def _set(self, var, values):
        api = self._api_type(var)
        setter = getattr(self._slave, f"set{api}")
        self._call(f"{self._prefix}Set{api}", setter, [var.valueReference], values)

    def get_parameters(self):
        """Current values of all scalar parameters, {name: value}."""
        out = {}
        for v in self.parameters:
            if _dims(self.md, v):
                continue
            api = self._api_type(v)
            getter = getattr(self._slave, f"get{api}")
            value = self._call(f"{self._prefix}Get{api}", getter, [v.valueReference])[0]
            if isinstance(value, bytes):
                value = value.decode("utf-8", "replace")
            out[v.name] = value
        return out

    def set_inputs(self, values):
        """Set all inputs in FMI 2 scalar order (for ACLFiber: the 12 pose floats)."""
        values = np.asarray(values, dtype=float).ravel()
        if values.size != self.n_inputs:
            raise ValueError(f"expected {self.n_inputs} input values, got {values.size}")
        if not np.all(np.isfinite(values)):
            raise ValueError("input values must be finite")
        vrs = [vr for vr, _ in self._input_vrs]
        if self.fmi_version == 2:
            self._call("fmi2SetReal", self._slave.setReal, vrs, values.tolist())
        else:
            self._call("fmi3SetFloat64", self._slave.setFloat64, vrs, values.tolist())

    def do_step(self, t, h):
        """Advance from t by h; the inputs set before are reached at t + h."""
        if self.fmi_version == 2:
            self._call("fmi2DoStep", self._slave.doStep, t, h)
        else:
            _, terminate, _, _ = self._call("fmi3DoStep", self._slave.doStep, t, h)
            if terminate:
                raise FMUError("fmi3DoStep", "the FMU asked to terminate", None, self.messages)

    def get_state(self):
        """A copy of the FMU's state (fmi2GetFMUstate / fmi3GetFMUState), for
        ``set_state`` -- a master's rollback before retrying a refused step --
        and ``free_state``."""
        return self._call(f"{self._prefix}GetFMUState", self._slave.getFMUState)

    def set_state(self, state):
        self._call(f"{self._prefix}SetFMUState", self._slave.setFMUState, state)

    def free_state(self, state):
        self._call(f"{self._prefix}FreeFMUState", self._slave.freeFMUState, state)

    def read_values(self):
        """All output values as a flat list in ``output_names`` order."""
        flat = [None] * len(self.output_names)
        for api, vrs, n, cols in self._output_groups:
            getter = getattr(self._slave, f"get{api}")
            if self.fmi_version == 2:
                vals = self._call(f"fmi2Get{api}", getter, vrs)
            else:
                vals = self._call(f"fmi3Get{api}", getter, vrs, n)
            for c, val in zip(cols, vals):
                flat[c] = val
        return flat

    def read_reals(self, names):
        """Some real outputs by FMI 2 scalar name, without reading every
        output (for a master's inner loop)."""
        try:
            at = [self._real_outputs[n] for n in names]
        except KeyError as e:
            raise ValueError(f"{e.args[0]!r} is not a real output of {self.path}") from None
        variables = list({id(v): v for v, _ in at}.values())
        vrs = [v.valueReference for v in variables]
        if self.fmi_version == 2:
            vals = self._call("fmi2GetReal", self._slave.getReal, vrs)
        else:
            vals = self._call(
                "fmi3GetFloat64",
                self._slave.getFloat64,
                vrs,
                sum(_size(self.md, v) for v in variables),
            )
        start, k = {}, 0
        for v in variables:
            start[id(v)] = k
            k += _size(self.md, v) if self.fmi_version == 3 else 1
        return np.array([vals[start[id(v)] + e] for v, e in at], dtype=float)

    def read_integers(self, names):
        """Some scalar integer outputs by name (e.g. ``solver.iterations``),
        without reading every output."""
        variables = []
        for n in names:
            v = self._by_name.get(n)
            if v is None or v.causality != "output" or v.type in _REAL_TYPES or _dims(self.md, v):
                raise ValueError(f"{n!r} is not a scalar integer output of {self.path}")
            variables.append(v)
        out = []
        for v in variables:  # one call each: the getter depends on the type
            api = self._api_type(v)
            getter = getattr(self._slave, f"get{api}")
            out.append(int(self._call(f"{self._prefix}Get{api}", getter, [v.valueReference])[0]))
        return out

    def directional_derivative(self, unknowns, seed):
        """Derivatives of the outputs named in ``unknowns`` (FMI 2 scalar names
        for FMI 2; variable names, whole arrays, for FMI 3) along ``seed``, a
        direction in the inputs in ``set_inputs`` order (12 pose values)."""
        knowns = [vr for vr, _ in self._input_vrs]
        seed = [float(x) for x in np.asarray(seed, dtype=float).ravel()]
        vrs = [self._by_name[n].valueReference for n in unknowns]
        if self.fmi_version == 2:
            return self._call(
                "fmi2GetDirectionalDerivative",
                self._slave.getDirectionalDerivative,
                vrs,
                knowns,
                seed,
            )
        n = sum(_size(self.md, self._by_name[name]) for name in unknowns)
        return self._call(
            "fmi3GetDirectionalDerivative",
            self._slave.getDirectionalDerivative,
            vrs,
            knowns,
            seed,
            n,
        )

    def ligament_stiffness(self, pose_vector):
        """The 6x6 stiffness of the ligament at the current (quasistatic)
        equilibrium, K = -d(tibia.F, tibia.M) / d(dr, dtheta) for a small rigid
        displacement of the tibia at ``pose_vector`` (its 12 input values):
        dr the translation of the tibia frame origin, dtheta a rotation vector
        (R -> exp([dtheta]x) R), all in the femur frame; blocks in N/m, N/rad,
        N (= N.m/m) and N.m/rad.  From the FMU's directional derivatives."""
        R = vector_to_pose(pose_vector)[:3, :3]
        names = (
            ["tibia.F", "tibia.M"]
            if self.fmi_version == 3
            else [f"tibia.{q}[{i}]" for q in "FM" for i in (1, 2, 3)]
        )
        K = np.empty((6, 6))
        for k in range(6):
            seed = np.zeros(12)
            if k < 3:
                seed[k] = 1.0
            else:
                w = np.zeros(3)
                w[k - 3] = 1.0
                skew = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
                seed[3:] = (skew @ R).ravel()
            K[:, k] = -np.asarray(self.directional_derivative(names, seed))
        return K

    def read_outputs(self):
        """All outputs as one numpy record (field names = FMI 2 scalar names)."""
        return np.array(tuple(self.read_values()), dtype=self.output_dtype)


def open_fmu(
    path=None,
    parameters=None,
    inputs=None,
    start_time=0.0,
    tolerance=None,
    logging_on=False,
    instance_name="aclfiber",
):
    """Load, instantiate, set parameters and initial inputs, and initialize.

    path: the FMU; None: the default specimen's FMI 2 FMU
    (:func:`aclfiber.build.fmu_path`).  Returns an :class:`FMU` usable as a
    context manager; the instance is freed on every path out of the
    ``with`` block (and here, if setup fails)."""
    if path is None:
        from .build import fmu_path

        path = fmu_path(2)
    fmu = FMU(path, instance_name=instance_name, logging_on=logging_on)
    try:
        fmu.set_parameters(parameters)
        if inputs is not None:
            fmu.set_inputs(inputs)
        fmu.initialize(start_time=start_time, tolerance=tolerance)
    except BaseException:
        fmu.close()
        raise
    return fmu
