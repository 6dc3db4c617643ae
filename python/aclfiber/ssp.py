"""The coupled knee as an SSP 1.0 file: the ACL FMU and the knee FMU, connected.

    python -m aclfiber.ssp --acl dist/ACLFiber_fmi2.fmu --knee dist/ACLKnee_fmi2.fmu \\
        --out dist/ACLDrawer.ssp [--flexion 30] [--load 134]

The archive holds SystemStructure.ssd and the two FMUs under resources/.
Connections (FMI 2 scalar names):

    knee.tibia.r[i]    -> acl.tibia.r[i]      (m, femur frame)
    knee.tibia.R[i,j]  -> acl.tibia.R[i,j]    (tibia -> femur rotation)
    acl.tibia.F[i]     -> knee.acl.F[i]       (N, ACL force on the tibia, femur frame)
    acl.tibia.M[i]     -> knee.acl.M[i]       (N.m, about the tibia origin, femur frame)

The parameter set of the knee (inline ssv) sets the drawer test's inputs:
``flexion`` (rad) and ``load.F`` (N, along the tibia's anterior axis at
that flexion, applied from t = 0).  A master runs it with its own coupling
algorithm (Ecos and libcosim: fixed-step Jacobi); the stiffness-corrected
coupling needs the ACL's directional derivatives and is in aclfiber.couple.
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np

from .drawer import DEFAULT_FLEXION_DEG, DEFAULT_LOAD_N, anterior_axis, coupled_rotation_table
from .fmu import read_description
from .trajectory import POSE_INPUTS

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
# OMSimulator's vendor annotation (SSP 1.0, 2.6.2: ssc:Annotation of a type
# naming the vendor): without a master named for the system, OMSimulator
# cannot instantiate it ("[NewSystem] internal error"); other tools skip it.
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OMS_STEP = 1e-3  # s, the drawer's coupling step (aclfiber drawer, the Ecos and libcosim tests)
FIXED_TIME = (1980, 1, 1, 0, 0, 0)

LOAD = [f"tibia.{q}[{i}]" for q in "FM" for i in (1, 2, 3)]  # the ACL FMU's outputs
ACL_INPUTS = [f"acl.{q}[{i}]" for q in "FM" for i in (1, 2, 3)]  # the knee's inputs


def _connectors(component, groups):
    cs = ET.SubElement(component, f"{{{SSD}}}Connectors")
    for names, kind in groups:
        for name in names:
            c = ET.SubElement(cs, f"{{{SSD}}}Connector", name=name, kind=kind)
            ET.SubElement(c, f"{{{SSC}}}Real")


def _oms_master(system):
    """OMSimulator's fixed-step master for the system (its last child, as
    the SSD schema orders a system's annotations)."""
    note = ET.SubElement(
        ET.SubElement(system, f"{{{SSD}}}Annotations"),
        f"{{{SSC}}}Annotation",
        type="org.openmodelica",
    )
    info = ET.SubElement(
        ET.SubElement(note, f"{{{OMS}}}Annotations"), f"{{{OMS}}}SimulationInformation"
    )
    ET.SubElement(
        info,
        f"{{{OMS}}}FixedStepMaster",
        description="oms-ma",
        stepSize=repr(OMS_STEP),
        absoluteTolerance="0.0001",
        relativeTolerance="0.0001",
    )


def system_structure(acl_source, knee_source, flexion_deg, load_vector, stop_time=1.0):
    """SystemStructure.ssd as text."""
    for prefix, uri in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("oms", OMS)):
        ET.register_namespace(prefix, uri)
    root = ET.Element(f"{{{SSD}}}SystemStructureDescription", version="1.0", name="ACLDrawer")
    system = ET.SubElement(
        root,
        f"{{{SSD}}}System",
        name="drawer",
        description="ACL fiber model coupled to a rigid-tibia knee",
    )
    elements = ET.SubElement(system, f"{{{SSD}}}Elements")
    acl = ET.SubElement(
        elements,
        f"{{{SSD}}}Component",
        name="acl",
        source=acl_source,
        type="application/x-fmu-sharedlibrary",
    )
    _connectors(acl, ((POSE_INPUTS, "input"), (LOAD, "output")))
    knee = ET.SubElement(
        elements,
        f"{{{SSD}}}Component",
        name="knee",
        source=knee_source,
        type="application/x-fmu-sharedlibrary",
    )
    _connectors(
        knee,
        (
            (ACL_INPUTS + ["flexion"] + [f"load.F[{i}]" for i in (1, 2, 3)], "input"),
            (POSE_INPUTS, "output"),
        ),
    )
    bindings = ET.SubElement(knee, f"{{{SSD}}}ParameterBindings")
    values = ET.SubElement(
        ET.SubElement(bindings, f"{{{SSD}}}ParameterBinding"), f"{{{SSD}}}ParameterValues"
    )
    pset = ET.SubElement(values, f"{{{SSV}}}ParameterSet", version="1.0", name="drawer")
    params = ET.SubElement(pset, f"{{{SSV}}}Parameters")
    for name, value in [("flexion", math.radians(flexion_deg))] + [
        (f"load.F[{i + 1}]", float(load_vector[i])) for i in range(3)
    ]:
        p = ET.SubElement(params, f"{{{SSV}}}Parameter", name=name)
        ET.SubElement(p, f"{{{SSV}}}Real", value=repr(value))
    connections = ET.SubElement(system, f"{{{SSD}}}Connections")
    for name in POSE_INPUTS:
        ET.SubElement(
            connections,
            f"{{{SSD}}}Connection",
            startElement="knee",
            startConnector=name,
            endElement="acl",
            endConnector=name,
        )
    for out, into in zip(LOAD, ACL_INPUTS):
        ET.SubElement(
            connections,
            f"{{{SSD}}}Connection",
            startElement="acl",
            startConnector=out,
            endElement="knee",
            endConnector=into,
        )
    _oms_master(system)
    ET.SubElement(root, f"{{{SSD}}}DefaultExperiment", startTime="0.0", stopTime=repr(stop_time))
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_ssp(acl_fmu, knee_fmu, out, flexion_deg=DEFAULT_FLEXION_DEG, load_n=DEFAULT_LOAD_N):
    """Writes the SSP archive `out` (same inputs, same bytes); returns its path."""
    acl_fmu, knee_fmu, out = Path(acl_fmu), Path(knee_fmu), Path(out)
    for path, identifier in ((acl_fmu, "ACLFiber"), (knee_fmu, "ACLKnee")):
        md = read_description(path)
        if md.fmiVersion != "2.0" or md.coSimulation.modelIdentifier != identifier:
            raise ValueError(
                f"{path}: expected the FMI 2 {identifier} FMU, got "
                f"{md.coSimulation.modelIdentifier} FMI {md.fmiVersion}"
            )
    load = load_n * anterior_axis(math.radians(flexion_deg), coupled_rotation_table(knee_fmu))
    sources = {"acl": f"resources/{acl_fmu.name}", "knee": f"resources/{knee_fmu.name}"}
    ssd = system_structure(sources["acl"], sources["knee"], flexion_deg, np.asarray(load))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in (
            ("SystemStructure.ssd", ssd.encode()),
            (sources["acl"], acl_fmu.read_bytes()),
            (sources["knee"], knee_fmu.read_bytes()),
        ):
            zf.writestr(
                zipfile.ZipInfo(name, date_time=FIXED_TIME),
                data,
                compress_type=zipfile.ZIP_DEFLATED,
            )
    if out.exists() and out.read_bytes() == tmp.read_bytes():
        tmp.unlink()
    else:
        tmp.replace(out)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--acl", required=True, help="ACL FMU (FMI 2)")
    ap.add_argument("--knee", required=True, help="knee FMU (FMI 2)")
    ap.add_argument("--out", required=True, help="the .ssp file to write")
    ap.add_argument("--flexion", type=float, default=DEFAULT_FLEXION_DEG, metavar="DEG")
    ap.add_argument("--load", type=float, default=DEFAULT_LOAD_N, metavar="N")
    args = ap.parse_args(argv)
    try:
        print(write_ssp(args.acl, args.knee, args.out, args.flexion, args.load))
    except (OSError, ValueError) as e:
        print(f"aclfiber.ssp: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
