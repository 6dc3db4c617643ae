"""aclfiber sweep (aclfiber.sweep): a small Sobol' study run by the CLI on a
2-worker Dask LocalCluster gives the same samples.csv, bit for bit, as the
same study run serially in this process; a factor that cannot matter (the
dummy) gets indices of exactly zero (its samples equal the base samples),
and the one factor that does (the ligament's stiffness scale) carries the
output's variance; a Morris study agrees for the dummy; the specimen edits
are checked against the specimen's own points and numbers; a wrong study
file is refused with its file and key (exit code 2)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from fmus import FMU2, SPECIMEN, require, run_cli

from aclfiber import sweep
from aclfiber.specimen import load_specimen

STUDY = """
[study]
name = "small"
method = "{method}"
samples = 8
seed = 3
trajectories = ["passive_flexion"]
poses = 4
outputs = ["ligament.force", "fiber.force"]

[[factor]]
name = "scale"
kind = "ligament_scale"
range = [0.8, 1.2]

[[factor]]
name = "dummy"
kind = "dummy"
range = [0.0, 1.0]
"""


@pytest.fixture(scope="module")
def specimen():
    return load_specimen(SPECIMEN)


def _study(tmp_path, method="sobol", text=STUDY):
    path = tmp_path / f"{method}.toml"
    path.write_text(text.format(method=method))
    return path


@pytest.fixture(scope="module")
def cluster_run(tmp_path_factory):
    require()
    tmp = tmp_path_factory.mktemp("sweep")
    out = tmp / "cluster"
    p = run_cli("sweep", _study(tmp), "--workers", "2", "--out", out, "--fmu", FMU2, "-q")
    assert p.returncode == 0, p.stderr
    return tmp, out


def test_cluster_equals_serial_bit_for_bit(cluster_run, specimen):
    tmp, out = cluster_run
    study = sweep.load_study(_study(tmp), specimen)
    results = sweep.run_study(study, FMU2, SPECIMEN, serial=True)
    sweep.write_results(results, tmp / "serial", plot=False)
    assert (tmp / "serial" / "samples.csv").read_bytes() == (out / "samples.csv").read_bytes()
    doc = json.loads((out / "indices.json").read_text())
    assert (
        doc["metadata"]["ran_on"] == "LocalCluster(2 workers)"
        and doc["metadata"]["samples"] == 8 * 4
    )
    assert {p.name for p in out.iterdir()} >= {
        "indices_passive_flexion.png",
        "envelope_passive_flexion.png",
    }


def test_dummy_factor_has_zero_indices(cluster_run):
    doc = json.loads((cluster_run[1] / "indices.json").read_text())
    for output, r in doc["indices_of_peak"]["passive_flexion"].items():
        assert r["dummy"]["S1"] == 0.0 and r["dummy"]["ST"] == 0.0, (output, r["dummy"])
    force = doc["indices_of_peak"]["passive_flexion"]["ligament.force"]
    assert force["scale"]["ST"] > 0.5, force  # the only factor that acts


def test_morris_dummy_is_zero(tmp_path, specimen):
    require()
    study = sweep.load_study(_study(tmp_path, "morris"), specimen)
    study = replace(study, samples=3, outputs=("ligament.force",))
    results = sweep.run_study(study, FMU2, SPECIMEN, serial=True)
    assert len(results.X) == 3 * 3 and not results.errors
    r = sweep.indices(results)["passive_flexion"]["ligament.force"]
    assert r["dummy"]["mu_star"] == 0.0 and r["scale"]["mu_star"] > 0.0


def test_specimen_edits(specimen):
    factors = [
        sweep.Factor("s", "stiffness", 0.5, 2.0, fibers=("AM1",)),
        sweep.Factor("i", "insertion", -1e-3, 1e-3, fibers=("PL2",), direction=(0.0, 0.6, 0.8)),
        sweep.Factor("r", "reference_strain", 0.0, 0.05),
        sweep.Factor("k", "ligament_scale", 0.5, 2.0),
    ]
    variant, params = sweep.apply(specimen, factors, [1.5, 1e-3, 0.02, 0.7])
    by = {fb.name: fb for fb in specimen.fibers}
    new = {fb.name: fb for fb in variant.fibers}
    assert new["AM1"].stiffness == 1.5 * by["AM1"].stiffness
    assert new["AM2"].stiffness == by["AM2"].stiffness
    moved = np.asarray(new["PL2"].points) - np.asarray(by["PL2"].points)
    assert np.allclose(moved[0], 0.0, atol=1e-18)  # the femoral end stays
    assert np.allclose(moved[-1], [0.0, 0.6e-3, 0.8e-3], rtol=1e-12, atol=1e-18)
    assert all(fb.ref_strain == 0.02 for fb in variant.fibers)
    assert params == {"stiffnessScale": 0.7} and variant.path is None


@pytest.mark.parametrize(
    "edit, words",
    [
        (('dummy"\nrange', 'stiffnes"\nrange'), "kind 'stiffnes' is not one of"),
        (("range = [0.8, 1.2]", "range = [1.2, 0.8]"), "finite low < high"),
        (("samples = 8", "samples = 1"), "samples must be at least 2"),
        (('name = "scale"', 'name = "scale"\nfibers = ["XX9"]'), "no strand XX9"),
    ],
)
def test_bad_study_is_a_usage_error(tmp_path, edit, words):
    require()
    text = STUDY.replace(*edit)
    assert text != STUDY
    p = run_cli("sweep", _study(tmp_path, text=text), "--fmu", FMU2, "--out", tmp_path / "o")
    assert p.returncode == 2, p.stderr
    assert words in p.stderr and "sobol.toml" in p.stderr, p.stderr
