"""``aclfiber sweep``: sensitivity and uncertainty studies of the ACL FMU.

A study file (TOML, ``data/studies/*.toml``) names the factors, their
ranges, the trajectories and the outputs::

    [study]
    name = "strand_stiffness"
    method = "sobol"                  # Saltelli sampling, Sobol' indices; or "morris"
    samples = 16                      # N: sobol runs N (D + 2) samples, morris N (D + 1)
    seed = 1
    trajectories = ["passive_flexion"]
    poses = 11                        # evenly spaced poses of each (omit: all)
    outputs = ["ligament.force", "fiber.force"]
    parameters = { particlesPerFiber = 20 }   # FMU parameters of every sample

    [[factor]]
    kind = "stiffness"                # EA of the strands, times the factor
    fibers = ["AM1", "AM2"]           # omit: every strand
    range = [0.8, 1.2]

Factor kinds: ``stiffness`` (EA scale), ``reference_strain`` (the strain
of the digitized shape, value), ``transition_strain`` (Blankevoort's, value),
``insertion`` (the strands' ``end``, "tibial" or "femoral", moved by the
factor in m along ``direction``, femur frame; the shape follows linearly in
arc length), ``ligament_scale`` (the FMU's ``stiffnessScale``) and ``dummy``
(changes nothing: its indices must come out zero).  Sampling and indices
are SALib's.

Every sample runs in its own FMU instance, with its specimen written to a
folder of its own and given to the FMU's ``specimen`` parameter, as a Dask
task: on a ``LocalCluster`` of ``workers`` processes, on an existing
cluster (``scheduler``), or serially in this process.  The results are the
same bit for bit whichever runs them (each sample is a deterministic run of
the same FMU).  Written: ``samples.csv`` (one row per sample, trajectory and
pose: the factors, then the outputs), ``indices.json`` (per output of
interest, its peak over each trajectory's poses: S1 and ST with 95 %
confidence intervals, or Morris' mu* and sigma), ``indices.png`` and
``envelope_<trajectory>.png`` (the ligament force's spread against flexion).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import tempfile
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .specimen import Specimen, load_specimen, write_specimen

KINDS = (
    "stiffness",
    "reference_strain",
    "transition_strain",
    "insertion",
    "ligament_scale",
    "dummy",
)
METHODS = ("sobol", "morris")
ENDS = ("tibial", "femoral")


class StudyError(ValueError):
    """The study file is wrong: the message names the file and the key."""


@dataclass(frozen=True)
class Factor:
    name: str
    kind: str
    low: float
    high: float
    fibers: tuple[str, ...] = ()  # () = every strand
    end: str = "tibial"  # insertion
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)  # insertion, unit, femur frame


@dataclass(frozen=True)
class Study:
    name: str
    method: str
    samples: int
    seed: int
    trajectories: tuple[str, ...]
    poses: int | None
    outputs: tuple[str, ...]
    factors: tuple[Factor, ...]
    parameters: dict = field(default_factory=dict)
    source: str = ""


# ---------------------------------------------------------------------------
# The study file


def _get(table, key, kind, where, default=None, required=False):
    if key not in table:
        if required:
            raise StudyError(f"{where}: missing '{key}'")
        return default
    value = table[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise StudyError(f"{where}: '{key}' must be a {kind.__name__}, got {value!r}")
    return value


def _factor(t, k, where, names) -> Factor:
    at = f"{where}: factor {k + 1}"
    kind = _get(t, "kind", str, at, required=True)
    if kind not in KINDS:
        raise StudyError(f"{at}: kind {kind!r} is not one of {', '.join(KINDS)}")
    rng = _get(t, "range", list, at, required=True)
    if len(rng) != 2 or not all(isinstance(v, int | float) for v in rng):
        raise StudyError(f"{at}: range must be [low, high], got {rng!r}")
    low, high = float(rng[0]), float(rng[1])
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise StudyError(f"{at}: range must have finite low < high, got {rng!r}")
    fibers = tuple(_get(t, "fibers", list, at, default=[]))
    unknown = [f for f in fibers if f not in names]
    if unknown:
        raise StudyError(
            f"{at}: no strand {', '.join(map(str, unknown))} (the specimen has {', '.join(names)})"
        )
    end = _get(t, "end", str, at, default="tibial")
    if end not in ENDS:
        raise StudyError(f"{at}: end must be one of {', '.join(ENDS)}, got {end!r}")
    d = np.asarray(_get(t, "direction", list, at, default=[1.0, 0.0, 0.0]), dtype=float)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 0:
        raise StudyError(f"{at}: direction must be three finite numbers, not all zero")
    lows = {
        "stiffness": 0.0,
        "ligament_scale": 0.0,
        "reference_strain": -0.9,
        "transition_strain": 0.0,
    }
    if kind in lows and low <= lows[kind]:
        raise StudyError(f"{at}: a {kind} range must lie above {lows[kind]:g}, got {rng!r}")
    default_name = f"{kind}" + (f"[{','.join(fibers)}]" if fibers else "")
    return Factor(
        name=_get(t, "name", str, at, default=default_name),
        kind=kind,
        low=low,
        high=high,
        fibers=fibers,
        end=end,
        direction=tuple(d / np.linalg.norm(d)),
    )


def load_study(path, specimen: Specimen) -> Study:
    """The study of a TOML file, checked against the specimen's strands."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise StudyError(f"{path}: {e}") from None
    where = str(path)
    s = _get(doc, "study", dict, where, required=True)
    at = f"{where}: [study]"
    method = _get(s, "method", str, at, default="sobol")
    if method not in METHODS:
        raise StudyError(f"{at}: method must be one of {', '.join(METHODS)}, got {method!r}")
    samples = _get(s, "samples", int, at, required=True)
    if samples < 2:
        raise StudyError(f"{at}: samples must be at least 2, got {samples}")
    poses = _get(s, "poses", int, at)
    if poses is not None and poses < 1:
        raise StudyError(f"{at}: poses must be at least 1, got {poses}")
    trajectories = tuple(_get(s, "trajectories", list, at, default=specimen.trajectories[:1]))
    missing = [t for t in trajectories if t not in specimen.trajectories]
    if missing or not trajectories:
        raise StudyError(
            f"{at}: trajectories {missing or '[]'} not among the specimen's ({', '.join(specimen.trajectories)})"
        )
    names = [fb.name for fb in specimen.fibers]
    factors = tuple(
        _factor(t, k, where, names)
        for k, t in enumerate(_get(doc, "factor", list, where, default=[]))
    )
    if not factors:
        raise StudyError(f"{where}: no [[factor]]")
    if len({f.name for f in factors}) != len(factors):
        raise StudyError(f"{where}: two factors have the same name")
    outputs = tuple(_get(s, "outputs", list, at, default=["ligament.force"]))
    return Study(
        name=_get(s, "name", str, at, default=path.stem),
        method=method,
        samples=samples,
        seed=_get(s, "seed", int, at, default=1),
        trajectories=trajectories,
        poses=poses,
        outputs=outputs,
        factors=factors,
        parameters=dict(_get(s, "parameters", dict, at, default={})),
        source=where,
    )


def output_names(study: Study, n_fibers: int) -> list[str]:
    """The scalar outputs read at each pose: ``fiber.X`` stands for every fiber's."""
    out = []
    for name in study.outputs:
        if name.startswith("fiber.") and "[" not in name:
            out += [f"fiber[{i + 1}].{name[6:]}" for i in range(n_fibers)]
        else:
            out.append(name)
    return out


# ---------------------------------------------------------------------------
# Samples


def problem(study: Study) -> dict:
    return {
        "num_vars": len(study.factors),
        "names": [f.name for f in study.factors],
        "bounds": [[f.low, f.high] for f in study.factors],
    }


def sample(study: Study) -> np.ndarray:
    """The factor values of every sample, (n, D): SALib's Saltelli (Sobol',
    first and total order) or Morris (4 levels) design."""
    if study.method == "sobol":
        from SALib.sample import sobol

        return sobol.sample(problem(study), study.samples, calc_second_order=False, seed=study.seed)
    from SALib.sample import morris

    return morris.sample(problem(study), study.samples, num_levels=4, seed=study.seed)


def apply(
    specimen: Specimen, factors: Sequence[Factor], x: Sequence[float]
) -> tuple[Specimen, dict]:
    """The specimen and the FMU parameters of one sample."""
    fibers = list(specimen.fibers)
    params = {}
    for f, value in zip(factors, x):
        if f.kind == "ligament_scale":
            params["stiffnessScale"] = float(value)
            continue
        for i, fb in enumerate(fibers):
            if f.kind == "dummy" or (f.fibers and fb.name not in f.fibers):
                continue
            if f.kind == "stiffness":
                if fb.stiffness is None:
                    raise StudyError(f"strand {fb.name} has no stiffness in the specimen to scale")
                fibers[i] = replace(fb, stiffness=fb.stiffness * float(value))
            elif f.kind == "reference_strain":
                fibers[i] = replace(fb, ref_strain=float(value))
            elif f.kind == "transition_strain":
                fibers[i] = replace(fb, transition_strain=float(value))
            elif f.kind == "insertion":
                pts = np.asarray(fb.points, dtype=float)
                arc = np.concatenate(
                    [[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
                )
                s = arc / arc[-1]
                w = s if f.end == "tibial" else 1.0 - s
                fibers[i] = replace(fb, points=pts + float(value) * np.outer(w, f.direction))
    return replace(
        specimen, fibers=fibers, path=None
    ), params  # path None: not the original's folder


@dataclass(frozen=True)
class Task:
    """One sample: what a worker needs (picklable)."""

    index: int
    x: tuple[float, ...]
    fmu: str
    specimen_dir: str
    study: Study
    poses: dict  # trajectory -> (k, 12) pose vectors
    names: tuple[str, ...]


def run_sample(task: Task) -> dict:
    """Runs one sample through every trajectory of the study; returns
    {"index", "values": {trajectory: (k, n_outputs)}, "error", "cpu_s"}."""
    from . import fmu as fmu_mod, stepping

    c = time.process_time()
    specimen = load_specimen(task.specimen_dir)
    variant, extra = apply(specimen, task.study.factors, task.x)
    out = {"index": task.index, "values": {}, "error": None}
    with tempfile.TemporaryDirectory(prefix="aclfiber-sweep-") as tmp:
        write_specimen(tmp, variant, comment=f"sample {task.index} of {task.study.name}")
        # the sample's specimen through the FMU's specimen parameter (as prom.run_parameters)
        params = {"specimen": str(Path(tmp).resolve()), **task.study.parameters, **extra}
        for name, poses in task.poses.items():
            with fmu_mod.FMU(task.fmu) as f:
                run = stepping.run(
                    f,
                    poses,
                    stepping.Schedule.fixed(len(poses), 0.01),
                    params,
                    read=lambda f: f.read_reals(list(task.names)),
                )
            if run.error is not None:
                out["error"] = f"{name}: {run.error}"
                break
            out["values"][name] = np.asarray(run.values, dtype=float)
    out["cpu_s"] = time.process_time() - c
    return out


# ---------------------------------------------------------------------------
# Running a study


@dataclass
class Results:
    study: Study
    X: np.ndarray  # (n, D)
    names: list[str]
    flexion: dict  # trajectory -> (k,) deg
    values: list[dict]  # per sample: trajectory -> (k, n_outputs)
    errors: list[tuple[int, str]]
    meta: dict


def study_poses(study: Study, specimen: Specimen) -> tuple[dict, dict]:
    from .trajectory import load_trajectory

    poses, flexion = {}, {}
    for name in study.trajectories:
        tr = load_trajectory(specimen, name)
        vec = tr.pose_vectors()
        fl = np.asarray(tr.flexion_deg, dtype=float)
        if study.poses is not None and study.poses < len(vec):
            k = np.unique(np.linspace(0, len(vec) - 1, study.poses).round().astype(int))
            vec, fl = vec[k], fl[k]
        poses[name], flexion[name] = np.asarray(vec), fl
    return poses, flexion


def run_study(
    study: Study,
    fmu: str | Path,
    specimen_dir: str | Path,
    workers: int = 2,
    scheduler: str | None = None,
    serial: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Results:
    """Runs every sample of the study (serially, on a LocalCluster of
    ``workers`` processes, or on the cluster at ``scheduler``)."""
    from . import fmu as fmu_mod

    specimen = load_specimen(specimen_dir)
    names = output_names(study, len(specimen.fibers))
    X = sample(study)
    poses, flexion = study_poses(study, specimen)
    tasks = [
        Task(
            k,
            tuple(map(float, X[k])),
            str(Path(fmu).resolve()),
            str(Path(specimen_dir).resolve()),
            study,
            poses,
            tuple(names),
        )
        for k in range(len(X))
    ]
    fmu_mod.read_description(fmu)  # a bad FMU fails here, not in every task
    w, c = time.perf_counter(), time.process_time()
    done = []
    if serial:
        for t in tasks:
            done.append(run_sample(t))
            if progress:
                progress(len(done), len(tasks))
        where = "serial"
    else:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler is None:
            # silence_logs: the workers' heartbeat errors when the cluster
            # shuts down are noise; a task's own error reaches fut.result()
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.CRITICAL,
            )
        try:
            with Client(scheduler or cluster) as client:
                futures = client.map(run_sample, tasks, pure=False)
                for fut in as_completed(futures):
                    done.append(fut.result())
                    if progress:
                        progress(len(done), len(tasks))
                where = scheduler or f"LocalCluster({workers} workers)"
        finally:
            if cluster is not None:
                cluster.close()
    done.sort(key=lambda r: r["index"])
    meta = {
        "study": study.source,
        "fmu": str(Path(fmu).resolve()),
        "specimen": str(Path(specimen_dir).resolve()),
        "samples": len(tasks),
        "ran_on": where,
        "wall_s": time.perf_counter() - w,
        "main_cpu_s": time.process_time() - c,
        "sample_cpu_s": float(sum(r["cpu_s"] for r in done)),
    }
    return Results(
        study=study,
        X=X,
        names=names,
        flexion=flexion,
        values=[r["values"] for r in done],
        errors=[(r["index"], r["error"]) for r in done if r["error"]],
        meta=meta,
    )


# ---------------------------------------------------------------------------
# Indices and output


def peaks(results: Results, trajectory: str, name: str) -> np.ndarray:
    """The peak over the trajectory's poses of output `name`, per sample."""
    j = results.names.index(name)
    return np.array([v[trajectory][:, j].max() for v in results.values])


def indices(results: Results) -> dict:
    """{trajectory: {output: indices}} of each output's peak over the poses
    (nothing if a sample failed: the designs need every sample)."""
    if results.errors:
        return {}
    prob = problem(results.study)
    out = {}
    for tr in results.study.trajectories:
        out[tr] = {}
        for name in results.names:
            Y = peaks(results, tr, name)
            if results.study.method == "sobol":
                from SALib.analyze import sobol

                r = sobol.analyze(prob, Y, calc_second_order=False, seed=results.study.seed)
                keys = ("S1", "S1_conf", "ST", "ST_conf")
            else:
                from SALib.analyze import morris

                r = morris.analyze(prob, results.X, Y, num_levels=4, seed=results.study.seed)
                keys = ("mu_star", "mu_star_conf", "sigma")
            out[tr][name] = {
                f.name: {k: float(np.asarray(r[k])[i]) for k in keys}
                for i, f in enumerate(results.study.factors)
            }
    return out


def write_results(results: Results, out: Path, plot: bool = True) -> list[Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "samples.csv", out / "indices.json"]
    factors = [f.name for f in results.study.factors]
    with open(written[0], "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["sample", "trajectory", "pose", "flexion_deg", *factors, *results.names])
        for k, v in enumerate(results.values):
            for tr, table in v.items():
                for p, row in enumerate(table):
                    wr.writerow(
                        [k, tr, p, repr(float(results.flexion[tr][p]))]
                        + [repr(float(x)) for x in results.X[k]]
                        + [repr(float(y)) for y in row]
                    )
    doc = {
        "metadata": results.meta,
        "method": results.study.method,
        "factors": [f.__dict__ for f in results.study.factors],
        "errors": [{"sample": k, "error": e} for k, e in results.errors],
        "indices_of_peak": indices(results),
    }
    written[1].write_text(json.dumps(doc, indent=2) + "\n")
    if plot and not results.errors:
        written += _plots(results, doc["indices_of_peak"], out)
    return written


def _plots(results: Results, idx: dict, out: Path) -> list[Path]:
    from matplotlib.figure import Figure

    paths = []
    names = [f.name for f in results.study.factors]
    sobol = results.study.method == "sobol"
    for tr, per_output in idx.items():
        target = "ligament.force" if "ligament.force" in per_output else next(iter(per_output))
        r = per_output[target]
        fig = Figure(figsize=(7.5, 4.2), dpi=120, layout="constrained")
        ax = fig.add_subplot()
        x = np.arange(len(names))
        if sobol:
            for off, key, label in ((-0.18, "S1", "first order S1"), (0.18, "ST", "total ST")):
                ax.bar(
                    x + off,
                    [r[n][key] for n in names],
                    0.36,
                    yerr=[r[n][f"{key}_conf"] for n in names],
                    capsize=3,
                    label=label,
                )
            ax.set_ylabel("Sobol' index (95 % confidence)")
        else:
            ax.bar(
                x,
                [r[n]["mu_star"] for n in names],
                0.5,
                yerr=[r[n]["mu_star_conf"] for n in names],
                capsize=3,
            )
            ax.set_ylabel("Morris mu* (N)")
        ax.set_xticks(x, names, rotation=20, ha="right", fontsize=8)
        ax.axhline(0.0, color="0.3", linewidth=0.8)
        ax.grid(True, axis="y", alpha=0.3)
        if sobol:
            ax.legend(fontsize=8)
        ax.set_title(
            f"{results.study.name}: sensitivity of the peak {target} over {tr}\n"
            f"{results.meta['samples']} samples ({results.study.method})",
            fontsize=9,
        )
        paths.append(out / f"indices_{tr}.png")
        fig.savefig(paths[-1])
        if "ligament.force" in results.names:
            j = results.names.index("ligament.force")
            Y = np.array([v[tr][:, j] for v in results.values])  # (samples, poses)
            fl = results.flexion[tr]
            order = np.argsort(fl, kind="stable")
            fig = Figure(figsize=(7.5, 4.2), dpi=120, layout="constrained")
            ax = fig.add_subplot()
            ax.fill_between(
                fl[order], Y.min(0)[order], Y.max(0)[order], alpha=0.25, label="min..max"
            )
            lo, hi = np.percentile(Y, [5, 95], axis=0)
            ax.fill_between(fl[order], lo[order], hi[order], alpha=0.45, label="5..95 %")
            ax.plot(
                fl[order],
                np.median(Y, 0)[order],
                "k.-",
                linewidth=1.2,
                label="median (a dot per pose)",
            )
            ax.set_xlabel("knee flexion (deg)")
            ax.set_ylabel("ACL force (N)")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
            ax.set_title(
                f"{results.study.name}: ACL force over {tr}, {results.meta['samples']} samples",
                fontsize=9,
            )
            paths.append(out / f"envelope_{tr}.png")
            fig.savefig(paths[-1])
    return paths
