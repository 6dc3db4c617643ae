"""`aclfiber validate --quick`: the report, its data and its figures are
written, and the numbers in report.md are those recomputed here from the data
files it wrote (strand CSVs, the pig PROM CSV), with code of this test."""

from __future__ import annotations

import csv
import importlib.util
import json
import re
import shutil

import numpy as np
import pytest

from fmus import FMU2, PIG, require, run_cli

if importlib.util.find_spec("opensim") is None:
    pytest.skip("opensim is not installed (pip install opensim==4.6)", allow_module_level=True)

from aclfiber.specimen import load_specimen  # noqa: E402
from aclfiber.validate import JAM_PASSIVE_FLEXION  # noqa: E402


def _columns(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return {name: np.array([float(r[k]) for r in rows[1:]]) for k, name in enumerate(rows[0])}


def _table(report, header_start):
    """Rows (lists of cell strings) of the markdown table whose header starts
    with header_start."""
    lines = report.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header_start))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def _close(text, value, digits=3):
    """A number printed with `digits` significant digits equals value."""
    shown = float(text)
    return (
        abs(shown - value)
        <= 0.51 * 10 ** (np.floor(np.log10(max(abs(value), 1e-300))) - digits + 1) + 1e-300
    )


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    require(FMU2)
    if shutil.which("cmake") is None:
        pytest.skip("cmake not found: the pig specimen's FMU cannot be built")
    folder = tmp_path_factory.mktemp("validate")
    proc = run_cli("validate", "--quick", "--out", folder, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "wrote" in proc.stderr  # the summary line
    return folder


def test_files_written(out):
    for name in (
        "report.md",
        "summary.json",
        "pig_prom.csv",
        "pig_martelli.png",
        "jam_total_force.png",
        "strands_passive_flexion_force.png",
        "strands_passive_flexion_length.png",
        "strands_anterior_laxity_force.png",
        "strands_anterior_laxity_length.png",
        "strands_passive_flexion.csv",
        "strands_anterior_laxity.csv",
        "strands_anterior_laxity_acld.csv",
    ):
        p = out / name
        assert p.is_file() and p.stat().st_size > 0, name
        if name.endswith(".png"):
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert p.stat().st_size > 20_000, f"{name} looks empty"


def test_opensim_numbers_match_the_data(out):
    report = (out / "report.md").read_text()
    doc = json.loads((out / "summary.json").read_text())
    strands = doc["metadata"]["strands"]
    rows = _table(report, "| trajectory | poses | knots |")
    assert len(rows) == 2 * len(doc["opensim"])
    for row in rows:
        name, poses, knots = row[0], int(row[1]), row[2]
        data = _columns(out / f"strands_{name}.csv")
        label = "straight" if knots == "2" else "default"
        F = np.array([data[f"{s}.opensim.force"] for s in strands]).T
        L = np.array([data[f"{s}.opensim.length"] for s in strands]).T
        Ff = np.array([data[f"{s}.{label}.force"] for s in strands]).T
        Lf = np.array([data[f"{s}.{label}.length"] for s in strands]).T
        Cf = np.array([data[f"{s}.{label}.chord"] for s in strands]).T
        assert len(F) == poses
        dF = np.abs(Ff - F)
        assert _close(row[3], dF.max()), (name, label)
        assert _close(row[4], np.max(dF / np.maximum(np.abs(F), 1.0))), (name, label)
        assert _close(row[5], 1e3 * np.abs(Lf - L).max()), (name, label)
        assert _close(row[6], np.max(np.abs(Lf - L) / L)), (name, label)
        assert _close(row[7], 1e3 * np.abs(Cf - L).max()), (name, label)
        assert abs(float(row[8]) - F.max()) <= 0.051
        # what the validation claims
        if label == "straight":
            assert np.max(dF / np.maximum(np.abs(F), 1.0)) <= 1e-9, name
            assert np.max(np.abs(Lf - L) / L) <= 1e-9, name
        else:
            assert dF.max() <= 0.5, name


def test_jam_table_matches_the_data(out):
    report = (out / "report.md").read_text()
    data = _columns(out / "strands_passive_flexion.csv")
    strands = json.loads((out / "summary.json").read_text())["metadata"]["strands"]
    flex = data["flexion_deg"]
    start = np.flatnonzero(flex <= flex.min() + 1e-9)[-1]
    f = flex[start:]
    assert np.all(np.diff(f) >= 0)
    totals = {
        key: sum(data[f"{s}.{key}.force"] for s in strands)[start:]
        for key in ("opensim", "straight", "default")
    }
    rows = _table(report, "| flexion (deg) | JAM (N) |")
    assert [(float(r[0]), float(r[1])) for r in rows] == list(JAM_PASSIVE_FLEXION)
    for r in rows:
        angle = float(r[0])
        for col, key in ((2, "opensim"), (3, "straight"), (4, "default")):
            assert abs(float(r[col]) - np.interp(angle, f, totals[key])) <= 0.051, (angle, key)


def _pig_row(rows, check):
    return next(r for r in rows if r[0] == check)


def test_pig_checks_match_the_data(out):
    report = (out / "report.md").read_text()
    data = _columns(out / "pig_prom.csv")
    names = [fb.name for fb in load_specimen(PIG).fibers]
    flex = data["flexion_deg"]
    i_flex, i_ext = int(np.argmax(flex)), int(np.argmin(flex))
    rows = _table(report, "| check | finding (paper) |")
    assert len(rows) >= 8
    for r in rows:
        assert r[2] == "PASS" or r[2].startswith("FAIL: "), r

    F = data["ligament.force"]
    row = _pig_row(rows, "force rises in extension")
    assert f"resultant {F[i_flex]:.1f} N at {flex[i_flex]:.0f} deg, {F[i_ext]:.1f} N" in row[3]
    assert f"peak {F.max():.1f} N" in row[3]
    assert (row[2] == "PASS") == bool(
        F[i_ext] > F[i_flex]
        and F[flex < 70].mean() > F[flex >= 70].mean()
        and flex[np.argmax(F)] <= 35
    )

    V = data["ligament.volume"]
    row = _pig_row(rows, "volume grows")
    assert f"volume {1e9 * V[i_flex]:.0f} mm3" in row[3] and f"{1e9 * V[i_ext]:.0f} mm3" in row[3]
    assert (row[2] == "PASS") == bool(V[i_ext] > V[i_flex])

    row = _pig_row(rows, "cross-sections nearly constant")
    ranges = [
        np.ptp(data[f"ligament.area[{k}]"]) / data[f"ligament.area[{k}]"].mean() for k in (1, 2, 3)
    ]
    shown = [float(x) for x in re.findall(r"([0-9.]+)%", row[3])[:3]]
    assert np.allclose(shown, 100 * np.array(ranges), atol=0.051)
    assert (row[2] == "PASS") == bool(max(ranges) <= 0.2)

    length = np.array([data[f"{n}.length"] for n in names]).T
    chord = np.array([data[f"{n}.chord"] for n in names]).T
    force = np.array([data[f"{n}.force"] for n in names]).T
    row = _pig_row(rows, "curvilinear length >= chord, equal when taut")
    assert f"max {1e3 * (length - chord).max():.2f} mm" in row[3]

    row = _pig_row(rows, "forces within 0-180 N")
    assert f"to {force.max():.1f} N; resultant {F.min():.1f} to {F.max():.1f} N" in row[3]

    posterior = [k for k, n in enumerate(names) if "poster" in n.lower()]
    row = _pig_row(rows, "posterior fibers bent in flexion, recruited in extension")
    for k in posterior:
        assert f"{names[k]} {100 * (length[i_flex, k] / chord[i_flex, k] - 1):.1f}%" in row[3]
