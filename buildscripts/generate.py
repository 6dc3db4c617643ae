#!/usr/bin/env python3
"""Generate an FMU's descriptions and C header from its variable table.

    generate.py [--model acl] --specimen DIR --out DIR --sources a.c ... fmu_instance.c
    generate.py --model knee --out DIR --sources ...
    generate.py --specimen DIR --variables-doc docs/variables.md

The table is variables.py (model acl, the ligament; needs a specimen) or
knee_variables.py (model knee).  Writes into --out:
    fmi2/modelDescription.xml
    fmi3/modelDescription.xml
    fmi3/buildDescription.xml
    acl_variables.h or        value references, counts, defaults, token and
    knee_variables.h          the variable table the FMI layer indexes
    documentation/index.html  what the FMU is, its variables, conventions
    specimen.txt              (acl) the specimen file, embedded as a resource

--sources are the C files (base names) common to both FMUs; fmi2Functions.c
or fmi3Functions.c is added per FMI version.  Files whose content did not
change are not rewritten, so a re-run does not trigger a rebuild.
"""

import argparse
import html
import importlib
import json
import os
import sys
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO / "python"))

import variables as V  # noqa: E402  (the model described; select_model switches it)

# --model -> the module holding that model's table.
MODELS = {"acl": "variables", "knee": "knee_variables"}


def select_model(name):
    """Makes the functions below describe the model `name` (a key of MODELS)."""
    global V
    V = importlib.import_module(MODELS[name])


# Fixed namespace of the instantiation tokens (uuid5 needs one).
TOKEN_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "urn:aclfiber:fmu")
C_STANDARD = "C11"
TOOL = "ACLFiber buildscripts/generate.py"


class GenerateError(Exception):
    pass


# ---------------------------------------------------------------------------
# Resolving the table for one specimen


def specimen_file(path):
    """The specimen text file of a specimen folder (or the file itself)."""
    path = Path(path)
    return path / "specimen.txt" if path.is_dir() else path


def _coerce(var, value):
    """A specimen parameter value (float) as the variable's type."""
    if var.type == "Real":
        return float(value)
    if var.type == "String":
        raise GenerateError(f"parameter {var.name}: a string cannot be set in the specimen")
    if float(value) != int(value):
        raise GenerateError(f"parameter {var.name} must be an integer, got {value}")
    value = int(value)
    if var.type == "Boolean":
        if value not in (0, 1):
            raise GenerateError(f"parameter {var.name} is a Boolean: 0 or 1, got {value}")
        return bool(value)
    if var.type == "Enumeration":
        items = {v: n for n, v, _ in V.ENUMERATIONS[var.enum]}
        if value not in items:
            raise GenerateError(
                f"parameter {var.name}: {value} is not one of "
                + ", ".join(f"{v} ({n})" for v, n in items.items())
            )
    return value


def resolve(spec):
    """The variables for this specimen (None for a model without one): one
    dict per variable with its final shape, value reference, element names,
    starts and descriptions."""
    fibers = [f.name for f in spec.fibers] if spec is not None else []
    n_fibers = len(fibers)
    if n_fibers == 0 and any(v.per_fiber for v in V.VARIABLES):
        raise GenerateError("the specimen has no fibers")
    by_name = {v.name: v for v in V.VARIABLES}
    overrides = dict(getattr(spec, "parameters", {}) or {})
    for name in overrides:
        if name not in by_name or by_name[name].causality != "parameter":
            raise GenerateError(
                f"the specimen sets unknown parameter '{name}'; parameters are: "
                + ", ".join(v.name for v in V.VARIABLES if v.causality == "parameter")
            )

    out, vr = [], 0
    for v in V.VARIABLES:
        shape = ((n_fibers,) if v.per_fiber else ()) + tuple(v.shape)
        n = 1
        for d in shape:
            n *= d
        start = v.start
        if v.name in overrides:
            start = _coerce(v, overrides[v.name])
        if start is None:
            starts = None
        elif isinstance(start, (list, tuple)):
            starts = list(start)
        else:
            starts = [start]
        if starts is not None and len(starts) != n:
            raise GenerateError(f"{v.name}: {len(starts)} start values for {n} elements")

        # FMI 2 scalar names and descriptions, row-major.  The fiber index
        # goes on the first name component: fiber[i].force, fiber[i].shape[k,j].
        inner = shape[1:] if v.per_fiber else shape
        idx = [""]
        for d in inner:
            idx = [f"{a},{k + 1}" if a else f"{k + 1}" for a in idx for k in range(d)]
        suffix = [f"[{a}]" for a in idx] if inner else [""]
        if v.per_fiber:
            head, _, tail = v.name.partition(".")
            names2 = [f"{head}[{i + 1}].{tail}{s}" for i in range(n_fibers) for s in suffix]
            descs2 = [
                v.description.format(fiber=fibers[i]) for i in range(n_fibers) for _ in suffix
            ]
            desc3 = (
                v.description.format(fiber="i")
                + "; fibers: "
                + ", ".join(f"{i + 1} {f}" for i, f in enumerate(fibers))
            )
        else:
            names2 = [f"{v.name}{s}" for s in suffix]
            descs2 = [v.description] * n
            desc3 = v.description

        out.append(
            dict(
                name=v.name,
                causality=v.causality,
                variability=v.variability,
                type=v.type,
                unit=v.unit,
                enum=v.enum,
                core=v.core,
                per_fiber=v.per_fiber,
                shape=list(shape),
                n=n,
                vr=vr,
                starts=starts,
                names2=names2,
                descs2=descs2,
                description=desc3,
                **{
                    k: getattr(v, k, None)
                    for k in ("min", "max", "range")
                    if getattr(v, k, None) is not None
                },
            )
        )
        vr += n
    return out


def instantiation_token(resolved, specimen_bytes):
    """uuid5 of the resolved variable table and the specimen file contents."""
    table = json.dumps(resolved, sort_keys=True, separators=(",", ":"))
    data = table + "\n" + specimen_bytes.decode("utf-8", errors="replace")
    return "{" + str(uuid.uuid5(TOKEN_NAMESPACE, data)) + "}"


# ---------------------------------------------------------------------------
# XML


def _fmt(value, type_):
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Real":
        return repr(float(value))
    return str(value)


def _unit_definitions(parent, resolved):
    used = sorted({r["unit"] for r in resolved if r["unit"]})
    units = ET.SubElement(parent, "UnitDefinitions")
    for name in used:
        u = ET.SubElement(units, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(e) for k, e in V.UNITS[name].items()})


def _log_categories(parent):
    cats = ET.SubElement(parent, "LogCategories")
    for name, desc in V.LOG_CATEGORIES:
        ET.SubElement(cats, "Category", name=name, description=desc)


def _default_experiment(parent):
    ET.SubElement(parent, "DefaultExperiment", startTime="0.0", stopTime="1.0", stepSize="0.01")


def _root(version, token):
    attrs = {"fmiVersion": version, "modelName": V.MODEL_NAME}
    attrs["guid" if version == "2.0" else "instantiationToken"] = token
    attrs.update(
        description=V.DESCRIPTION,
        version=V.VERSION,
        generationTool=TOOL,
        variableNamingConvention="structured",
    )
    if version == "2.0":
        attrs["numberOfEventIndicators"] = "0"
    return ET.Element("fmiModelDescription", attrs)


def _tostring(root):
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def fmi2_model_description(resolved, token, sources):
    root = _root("2.0", token)
    cs = ET.SubElement(
        root,
        "CoSimulation",
        modelIdentifier=V.MODEL_IDENTIFIER,
        canHandleVariableCommunicationStepSize="true",
        canNotUseMemoryManagementFunctions="true",
        canGetAndSetFMUstate="true",
        canSerializeFMUstate="true",
        providesDirectionalDerivative=_fmt(V.DIRECTIONAL_DERIVATIVES, "Boolean"),
        canBeInstantiatedOnlyOncePerProcess="false",
    )
    files = ET.SubElement(cs, "SourceFiles")
    for s in sources:
        ET.SubElement(files, "File", name=s)
    _unit_definitions(root, resolved)
    types = ET.SubElement(root, "TypeDefinitions") if V.ENUMERATIONS else None
    for name, items in V.ENUMERATIONS.items():
        st = ET.SubElement(types, "SimpleType", name=name)
        en = ET.SubElement(st, "Enumeration")
        for item, value, desc in items:
            ET.SubElement(en, "Item", name=item, value=str(value), description=desc)
    _log_categories(root)
    _default_experiment(root)

    mv = ET.SubElement(root, "ModelVariables")
    index, outputs = 0, []  # index: 1-based position in ModelVariables
    for r in resolved:
        for e in range(r["n"]):
            index += 1
            attrs = {
                "name": r["names2"][e],
                "valueReference": str(r["vr"] + e),
                "description": r["descs2"][e],
                "causality": r["causality"],
                "variability": r["variability"],
            }
            sv = ET.SubElement(mv, "ScalarVariable", attrs)
            type_attrs = {}
            if r["enum"]:
                type_attrs["declaredType"] = r["enum"]
            if r["unit"]:
                type_attrs["unit"] = r["unit"]
            if r["starts"] is not None:
                type_attrs["start"] = _fmt(r["starts"][e], r["type"])
            type_attrs.update(_range_attrs(r))
            ET.SubElement(sv, r["type"], type_attrs)
            if r["causality"] == "output":
                outputs.append(index)
    ms = ET.SubElement(root, "ModelStructure")
    for tag in ("Outputs", "InitialUnknowns"):  # outputs are all initial="calculated"
        el = ET.SubElement(ms, tag)
        for i in outputs:
            ET.SubElement(el, "Unknown", index=str(i))
    return _tostring(root)


def _range_attrs(r):
    """min and max of a variable whose range includes them."""
    return {k: _fmt(r[k], r["type"]) for k in ("min", "max") if r.get(k) is not None}


FMI3_TYPES = {
    "Real": "Float64",
    "Integer": "Int32",
    "Boolean": "Boolean",
    "String": "String",
    "Enumeration": "Enumeration",
}


def fmi3_model_description(resolved, token):
    root = _root("3.0", token)
    ET.SubElement(
        root,
        "CoSimulation",
        modelIdentifier=V.MODEL_IDENTIFIER,
        canHandleVariableCommunicationStepSize="true",
        canGetAndSetFMUState="true",
        canSerializeFMUState="true",
        providesDirectionalDerivatives=_fmt(V.DIRECTIONAL_DERIVATIVES, "Boolean"),
        canBeInstantiatedOnlyOncePerProcess="false",
    )
    _unit_definitions(root, resolved)
    types = ET.SubElement(root, "TypeDefinitions") if V.ENUMERATIONS else None
    for name, items in V.ENUMERATIONS.items():
        et = ET.SubElement(types, "EnumerationType", name=name)
        for item, value, desc in items:
            ET.SubElement(et, "Item", name=item, value=str(value), description=desc)
    _log_categories(root)
    _default_experiment(root)

    mv = ET.SubElement(root, "ModelVariables")
    outputs = []
    for r in resolved:
        attrs = {
            "name": r["name"],
            "valueReference": str(r["vr"]),
            "description": r["description"],
            "causality": r["causality"],
            "variability": r["variability"],
        }
        if r["enum"]:
            attrs["declaredType"] = r["enum"]
        if r["unit"]:
            attrs["unit"] = r["unit"]
        if r["starts"] is not None and r["type"] != "String":
            attrs["start"] = " ".join(_fmt(s, r["type"]) for s in r["starts"])
        attrs.update(_range_attrs(r))
        el = ET.SubElement(mv, FMI3_TYPES[r["type"]], attrs)
        if r["starts"] is not None and r["type"] == "String":
            ET.SubElement(el, "Start", value=r["starts"][0])
        for d in r["shape"]:
            ET.SubElement(el, "Dimension", start=str(d))
        if r["causality"] == "output":
            outputs.append(r["vr"])
    ms = ET.SubElement(root, "ModelStructure")
    for tag in ("Output", "InitialUnknown"):
        for vr in outputs:
            ET.SubElement(ms, tag, valueReference=str(vr))
    return _tostring(root)


def fmi3_build_description(sources):
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=V.MODEL_IDENTIFIER)
    sfs = ET.SubElement(bc, "SourceFileSet", language=C_STANDARD)
    for s in sources:
        ET.SubElement(sfs, "SourceFile", name=s)
    return _tostring(root)


# ---------------------------------------------------------------------------
# C header


def _c_string(s):
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif 32 <= ord(ch) < 127:
            out.append(ch)
        else:
            out.append("?")
    return '"' + "".join(out) + '"'


def _c_ident(name):
    return "".join(c if c.isalnum() else "_" for c in name)


C_TYPES = {"Real": "double", "Integer": "int", "Boolean": "int", "Enumeration": "int"}


def c_header(resolved, token, spec):
    P = V.C_PREFIX
    params, inputs, outputs = (V.C_STRUCTS[k] for k in ("parameter", "input", "output"))
    n_scalars = sum(r["n"] for r in resolved)
    guard = V.C_HEADER.upper().replace(".", "_")
    L = []
    w = L.append
    w(
        f"/* Generated by buildscripts/generate.py from buildscripts/{V.__name__}.py"
        + (" and" if spec else ".  Do not edit. */")
    )
    if spec:
        w(f" * the specimen '{_c_string(spec.name)[1:-1]}'.  Do not edit. */")
    w(f"#ifndef {guard}")
    w(f"#define {guard}")
    w("")
    w("#include <stddef.h>")
    w('#include "fmu_model.h"')
    w(f'#include "{V.C_CORE_HEADER}"')
    w("")
    w(f"#define {P}_MODEL_IDENTIFIER {_c_string(V.MODEL_IDENTIFIER)}")
    w(f"#define {P}_INSTANTIATION_TOKEN {_c_string(token)}")
    if spec:
        w(f"#define {P}_SPECIMEN_NAME {_c_string(spec.name)}")
        w(f"#define {P}_N_FIBERS {len(spec.fibers)}")
    w(f"#define {P}_N_VARIABLES {len(resolved)}")
    w(f"/* FMI 2 value references are 0 .. {P}_N_SCALARS - 1 */")
    w(f"#define {P}_N_SCALARS {n_scalars}")
    w("")
    w("/* Value reference (FMI 3; FMI 2: of element 1, the others follow")
    w(" * row-major) and element count of each variable. */")
    for r in resolved:
        ident = _c_ident(r["name"])
        w(f"#define {P}_VR_{ident} {r['vr']}")
        w(f"#define {P}_N_{ident} {r['n']}")
    w("")
    w(
        f"/* Parameter defaults: {V.__name__}.py"
        + (", overridden by the specimen. */" if spec else ". */")
    )
    for r in resolved:
        if r["causality"] == "parameter" and r["n"] == 1:
            v = r["starts"][0]
            if r["type"] == "String":
                lit = _c_string(v)
            elif r["type"] == "Real":
                lit = repr(float(v))
            else:
                lit = str(int(v))
            w(f"#define {P}_DEFAULT_{_c_ident(r['name'])} {lit}")
    w("")
    w("/* Where a value lives (FmuVariable.location): offset is a byte offset into")
    w(f" * {params}, {inputs or 'pose[12]'} or {outputs} (an output field may be a pointer to")
    w(" * the elements); a String parameter is held by the adapter. */")
    w(f"typedef enum {{ {P}_AT_TIME, {P}_AT_STRING, {P}_AT_PARAMS, {P}_AT_INPUTS,")
    w(f"               {P}_AT_OUTPUTS, {P}_AT_OUTPUTS_PTR }} {P.title()}VarLocation;")
    w("")
    w(f"static const FmuVariable {P}_VARIABLES[{P}_N_VARIABLES] = {{")
    for r in resolved:
        core, t = r["core"], r["type"]
        if r["causality"] == "independent":
            loc, off = "TIME", "0"
        elif r["causality"] == "parameter":
            loc, off = (
                ("STRING", "0") if core is None else ("PARAMS", f"offsetof({params}, {core})")
            )
        elif r["causality"] == "input":
            loc, off = "INPUTS", str(int(core)) if inputs is None else f"offsetof({inputs}, {core})"
        else:
            loc = "OUTPUTS_PTR" if r["per_fiber"] else "OUTPUTS"
            off = f"offsetof({outputs}, {core})"
        # an input's min and max are checked by the FMI layer when it is set
        ranged = r["causality"] == "input" and "min" in r and "max" in r
        lo, hi = (repr(float(r[k])) for k in ("min", "max")) if ranged else ("0.0", "0.0")
        cols = r["shape"][1] if len(r["shape"]) == 2 and not r["per_fiber"] else 0
        w(
            f"    {{{_c_string(r['name'])}, {r['vr']}, {r['n']}, "
            f"FMU_CAUSALITY_{r['causality'].upper()}, FMU_TYPE_{t.upper()}, {P}_AT_{loc}, {off}, "
            f"{int(r['variability'] == 'tunable')}, {int(ranged)}, {lo}, {hi}, {cols}}},"
        )
    w("};")
    w("")
    w("/* Start value of every scalar, indexed by FMI 2 value reference (0 for")
    w(" * the time, outputs and String parameters). */")
    w(f"static const double {P}_START[{P}_N_SCALARS] = {{")
    for r in resolved:
        vals = r["starts"] if r["starts"] is not None and r["type"] != "String" else [0] * r["n"]
        w(f"    /* {r['name']} */")
        for i in range(0, len(vals), 12):
            w("    " + ", ".join(repr(float(x)) for x in vals[i : i + 12]) + ",")
    w("};")
    w("")
    w("/* Compile-time checks that the table's C types match the core structs. */")
    struct_of = {"parameter": params, "input": inputs, "output": outputs}
    for r in resolved:
        struct = struct_of.get(r["causality"])
        if struct and r["core"] is not None:
            ctype = C_TYPES[r["type"]]
            field = f"((({struct} *)0)->{r['core']})"
            if r["per_fiber"]:
                cond = (
                    f"sizeof({field}) == sizeof({ctype} *) && sizeof(*{field}) == sizeof({ctype})"
                )
            elif r["n"] > 1:
                cond = f"sizeof({field}) == {r['n']} * sizeof({ctype})"
            else:
                cond = f"sizeof({field}) == sizeof({ctype})"
            w(f"typedef char {P.lower()}_check_{_c_ident(r['name'])}[({cond}) ? 1 : -1];")
    for c_name, value in getattr(V, "C_CONSTANT_CHECKS", {}).items():
        w(f"typedef char {P.lower()}_check_{c_name.lower()}[({c_name} == {value}) ? 1 : -1];")
    w("")
    w("#endif")
    return "\n".join(L) + "\n"


# ---------------------------------------------------------------------------
# Documentation


def documentation(resolved, spec, token):
    e = html.escape
    rows = []
    for r in resolved:
        if r["n"] == 1:
            names2 = r["names2"][0]
        else:
            names2 = f"{r['names2'][0]} .. {r['names2'][-1]}"
        shape = "&times;".join(map(str, r["shape"])) or "scalar"
        start = "" if r["starts"] is None else " ".join(_fmt(s, r["type"]) for s in r["starts"])
        if r["enum"]:
            items = ", ".join(f"{n}={v}" for n, v, _ in V.ENUMERATIONS[r["enum"]])
            typ = f"Enumeration {r['enum']} ({items})"
        else:
            typ = r["type"]
        rows.append(
            f"<tr><td><code>{e(r['name'])}</code></td><td><code>{e(names2)}</code></td>"
            f"<td>{shape}</td><td>{e(r['causality'])}</td><td>{e(typ)}</td>"
            f"<td>{e(r['unit'] or '')}</td><td>{e(start if len(start) < 60 else start[:57] + '...')}</td>"
            f"<td>{e(r.get('range', ''))}</td><td>{e(r['description'])}</td></tr>"
        )
    return f"""<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{e(V.MODEL_NAME)}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 6px;vertical-align:top}}</style>
</head>
<body>
<h1>{e(V.MODEL_NAME)} {e(V.VERSION)}</h1>
<p>{e(V.DESCRIPTION)} Co-simulation FMU (FMI 2.0 and FMI 3.0, same variables;
FMI 3 uses arrays where FMI 2 has indexed scalars).</p>
{V.documentation_html(spec, e)}
<p>Instantiation token {e(token)}.</p>

<h2>Variables</h2>
<table>
<tr><th>FMI 3 name</th><th>FMI 2 names</th><th>shape</th><th>causality</th><th>type</th>
<th>unit</th><th>start</th><th>accepted range</th><th>description</th></tr>
{chr(10).join(rows)}
</table>
</body>
</html>
"""


def markdown_table(resolved):
    """The variable table of docs/variables.md."""
    lines = [
        "| FMI 3 name | FMI 2 names | shape | causality | type | unit | start | range | description |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in resolved:
        names2 = r["names2"][0] if r["n"] == 1 else f"{r['names2'][0]} .. {r['names2'][-1]}"
        shape = "x".join(map(str, r["shape"])) or "scalar"
        start = "" if r["starts"] is None else " ".join(_fmt(v, r["type"]) for v in r["starts"])
        typ = r["type"]
        if r["enum"]:
            typ += " (" + ", ".join(f"{n}={v}" for n, v, _ in V.ENUMERATIONS[r["enum"]]) + ")"
        desc = r["description"].replace("|", "/")
        lines.append(
            f"| `{r['name']}` | `{names2}` | {shape} | {r['causality']} | {typ} | "
            f"{r['unit'] or ''} | {start if len(start) < 40 else start[:37] + '...'} | "
            f"{r.get('range', '')} | {desc} |"
        )
    return "\n".join(lines) + "\n"


def _repo_path(path):
    """path as written from the repository root, when it lies inside it."""
    path = Path(path).resolve()
    try:
        return path.relative_to(REPO).as_posix()
    except ValueError:
        return str(path)


def variables_doc(spec, specimen, doc):
    """The whole generated page `doc` (docs/variables.md): the ligament's
    variable table for spec, read from the folder or file `specimen`, and the
    command that regenerates the page."""
    command = (
        f"python buildscripts/generate.py --specimen {_repo_path(specimen)} "
        f"--variables-doc {_repo_path(doc)}"
    )
    params = ", ".join(f"`{n}`" for n in (spec.parameters or {})) or "none"
    return (
        f"# Variables of {V.MODEL_NAME}\n\n"
        f"Generated, do not edit: `{command}` rewrites this page from "
        f"`buildscripts/variables.py` (the ligament's parameters: `fmu_src/core/acl_parameters.h`), "
        f"the single source of both model descriptions and of the C value-reference header; "
        f"`tests/python/test_readme.py` checks that it is current. The range column is the "
        f"accepted range, as the core's messages state it.\n\n"
        f"Shown for the specimen `{spec.name}` ({len(spec.fibers)} fibers); parameter starts "
        f"come from the table, overridden by the specimen's `parameter` lines (here: {params}). "
        f"FMI 3 has arrays where FMI 2 has indexed scalars (row i, column j; the fiber index "
        f"on the first name component). Frames, units and signs: "
        f"[the FMI interface](fmi-interface.md).\n\n" + markdown_table(resolve(spec))
    )


# ---------------------------------------------------------------------------


def write_if_changed(path, text):
    path = Path(path)
    data = text.encode("utf-8") if isinstance(text, str) else text
    if path.exists() and path.read_bytes() == data:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def load(specimen):
    """The specimen (None without one) and its file's bytes (b"")."""
    if specimen is None:
        return None, b""
    from aclfiber.specimen import load_specimen

    spec_file = specimen_file(specimen)
    if not spec_file.is_file():
        raise GenerateError(f"specimen file not found: {spec_file}")
    try:
        spec = load_specimen(specimen)
    except Exception as e:  # SpecimenError, OSError: report as a build error
        raise GenerateError(f"cannot read the specimen {spec_file}: {e}") from e
    return spec, spec_file.read_bytes()


def generate(specimen, out, sources):
    if (specimen is None) == V.USES_SPECIMEN:
        raise GenerateError(
            f"the model {V.MODEL_NAME} "
            + ("needs --specimen" if V.USES_SPECIMEN else "takes no --specimen")
        )
    spec, spec_bytes = load(specimen)
    resolved = resolve(spec)
    token = instantiation_token(resolved, spec_bytes)

    common = list(sources)
    if len(set(common)) != len(common):
        raise GenerateError("duplicate source file names: " + " ".join(common))
    out = Path(out)
    write_if_changed(
        out / "fmi2" / "modelDescription.xml",
        fmi2_model_description(resolved, token, common + ["fmi2Functions.c"]),
    )
    write_if_changed(out / "fmi3" / "modelDescription.xml", fmi3_model_description(resolved, token))
    write_if_changed(
        out / "fmi3" / "buildDescription.xml", fmi3_build_description(common + ["fmi3Functions.c"])
    )
    write_if_changed(out / V.C_HEADER, c_header(resolved, token, spec))
    write_if_changed(out / "documentation" / "index.html", documentation(resolved, spec, token))
    if spec is not None:
        write_if_changed(out / "specimen.txt", spec_bytes)
    return token


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--model",
        choices=sorted(MODELS),
        default="acl",
        help="the FMU: acl (the ligament, default) or knee",
    )
    ap.add_argument("--specimen", help="specimen folder (or its specimen.txt); model acl only")
    ap.add_argument("--out", help="output folder")
    ap.add_argument(
        "--sources", nargs="*", default=[], help="C source base names common to both FMUs"
    )
    ap.add_argument(
        "--variables-doc",
        metavar="FILE",
        help="instead: write the variable table page (docs/variables.md)",
    )
    args = ap.parse_args(argv)
    select_model(args.model)
    try:
        if args.variables_doc:
            if args.model != "acl" or args.specimen is None:
                ap.error("--variables-doc is for model acl and needs --specimen")
            spec, _ = load(args.specimen)
            write_if_changed(
                args.variables_doc, variables_doc(spec, args.specimen, args.variables_doc)
            )
            return 0
        if not args.out:
            ap.error("--out is required")
        generate(args.specimen, args.out, [Path(s).name for s in args.sources])
    except GenerateError as e:
        print(f"generate.py: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
