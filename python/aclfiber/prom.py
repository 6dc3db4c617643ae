"""Passive range of motion (PROM): drive an FMU along a specimen's trajectory.

``run_prom`` steps the FMU once per trajectory sample and returns one row per
pose (a numpy structured array); ``write_results`` writes ``prom.csv``,
``summary.json`` and ``summary.txt``; ``summarize`` computes the summary as a
plain dict.

Time base: the FMU is initialized at the first pose (t = 0; its initial
equilibrium is row 0), then the pose k is set and ``doStep(t_k-1, h)`` reaches
it at t_k = k h (or at the trajectory's own times if it has a ``time_s``
field).  For the quasistatic solver h only labels the samples; the implicit
solver integrates over it.

Timing: per row, ``cpu_s`` (time.process_time) and ``wall_s``
(time.perf_counter) cover setting the pose, ``doStep`` and reading the
outputs; row 0 covers initialization (the initial equilibrium) and its
reading.  The loop totals are measured around the stepping loop alone (no
unzipping, CSV, plotting or model description parsing) and stored with the
other run information in ``results.dtype.metadata``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from . import fmu as fmu_mod, stepping
from .records import jsonable
from .specimen import load_specimen
from .trajectory import load_trajectory, pose_vectors

__all__ = [
    "PromError",
    "run_prom",
    "summarize",
    "write_results",
    "write_csv",
    "read_csv",
    "fiber_names",
    "run_parameters",
    "parameter_values",
    "DEFAULT_STEP",
]

DEFAULT_STEP = 0.01  # s, communication step when the trajectory has no times


class PromError(ValueError):
    """The inputs of a PROM run do not fit together (e.g. fiber counts)."""


def run_prom(
    specimen_dir,
    fmu_path,
    params=None,
    progress=None,
    step=DEFAULT_STEP,
    logging_on=False,
    trajectory=None,
):
    """Run the PROM of a specimen through an FMU.

    specimen_dir: specimen folder (see data/README.md).
    fmu_path: an ACLFiber FMU (FMI 2 or 3) built for the same fiber count.
    params: {FMI parameter name: value}; values may be strings as on the CLI.
        They override the specimen's own ``parameter`` lines, which the FMU
        applies itself; ``specimen`` is set to the absolute path of the
        specimen folder: the results are those of that specimen whatever the
        FMU embeds (pass ``{"specimen": ""}`` to run the embedded one); see
        :func:`run_parameters`.
    progress: optional callable progress(done, total, flexion_deg), called
        after each pose.
    step: communication step (s) used when the trajectory has no times.
    trajectory: None (the specimen's default trajectory), the name of one of
        its trajectories, or a trajectory file (aclfiber.trajectory.trajectory_path).

    Returns a structured array, one row per pose, fields: ``pose`` (0-based),
    ``time_s``, ``flexion_deg``, every FMU output under its FMI 2 name, then
    (quasistatic solver, FMU with directional derivatives) the 6x6 ligament
    stiffness ``K[i,j]`` (see ``aclfiber.fmu.FMU.ligament_stiffness``; i, j
    = 1..6 over dr_x, dr_y, dr_z, dtheta_x, dtheta_y, dtheta_z), then
    ``cpu_s`` and ``wall_s`` (of the step, not of the stiffness).  ``results.dtype.metadata`` holds the run
    information (specimen, FMU, parameter values read back from the FMU,
    fiber names, loop timings).
    """
    specimen_dir = Path(specimen_dir)
    specimen = load_specimen(specimen_dir)
    trajectory = load_trajectory(specimen, trajectory)
    fmu_path = Path(fmu_path)
    flexion = np.asarray(trajectory.flexion_deg, dtype=float)
    poses = np.asarray(trajectory.tibia_poses, dtype=float)
    n = len(flexion)
    if n == 0:
        raise PromError(f"{specimen_dir}: the trajectory has no poses")
    times = getattr(trajectory, "time_s", None)
    times = np.arange(n) * float(step) if times is None else np.asarray(times, dtype=float)
    if np.any(np.diff(times) <= 0):
        raise PromError("trajectory times must increase")

    md = fmu_mod.read_description(fmu_path)
    n_fmu = fmu_mod.fiber_count(md)
    n_spec = len(specimen.fibers)
    if n_fmu != n_spec:
        raise PromError(
            f"{fmu_path} was built for {n_fmu} fibers but specimen {specimen.name} has "
            f"{n_spec}; build a matching FMU with 'aclfiber build --specimen {specimen_dir}' "
            f"(or run 'aclfiber prom' without --fmu)"
        )

    params = run_parameters(md, specimen, specimen_dir, params)

    inputs = pose_vectors(poses)
    with_k = False  # quasistatic and directional derivatives: known once initialized
    stiffness = []  # per pose: the 36 values of K

    def at_point(k, _values):
        nonlocal with_k
        if k == 0:
            quasistatic = int(f.get_parameters().get("solver", 1)) == 1
            with_k = quasistatic and fmu_mod.provides_directional_derivatives(fmu_path)
        if with_k:
            stiffness.append(f.ligament_stiffness(inputs[k]).ravel().tolist())
        if progress:
            progress(k + 1, n, flexion[k])

    with fmu_mod.FMU(fmu_path, logging_on=logging_on) as f:
        run = stepping.run(
            f,
            inputs,
            stepping.Schedule.from_times(times),
            params,
            at_point=at_point,
            flexion_deg=flexion,
        )
        if run.error:
            raise run.error
        parameters = f.get_parameters()
        dtype = [("pose", np.int64), ("time_s", np.float64), ("flexion_deg", np.float64)]
        dtype += list(f.output_dtype.descr)
        fmi_version = f.fmi_version
    values = [v + (stiffness[k] if with_k else []) for k, v in enumerate(run.values)]
    cpu, wall = run.cpu_s, run.wall_s
    # the stepping loop only: the steps' own times, not the stiffness evaluations
    loop_cpu = float(np.sum(cpu[1:]))
    loop_wall = float(np.sum(wall[1:]))

    k_names = [f"K[{i},{j}]" for i in range(1, 7) for j in range(1, 7)] if with_k else []
    dtype += [(name, np.float64) for name in k_names] + [
        ("cpu_s", np.float64),
        ("wall_s", np.float64),
    ]
    rows = np.array(
        [(k, times[k], flexion[k], *values[k], cpu[k], wall[k]) for k in range(n)], dtype=dtype
    )
    meta = {
        "specimen": specimen.name,
        "specimen_path": str(specimen_dir.resolve()),
        "trajectory": trajectory.name,
        "trajectory_path": str(Path(trajectory.path).resolve()),
        "fiber_names": fiber_names(specimen),
        "fmu": str(fmu_path.resolve()),
        "fmi_version": fmi_version,
        "model_name": md.modelName,
        "parameters": parameters,
        "parameter_choices": _choice_names(md, parameters),
        "parameters_set": {k: str(v) for k, v in params.items()},
        "poses": n,
        "loop_cpu_s": loop_cpu,
        "loop_wall_s": loop_wall,
        "init_cpu_s": float(cpu[0]),
        "init_wall_s": float(wall[0]),
    }
    # Run information rides on the dtype: kept by slicing and copies.
    return rows.view(np.dtype(rows.dtype, metadata=meta))


def run_parameters(md, specimen, specimen_dir, params=None):
    """The parameters a run sets: ``specimen`` = the specimen folder, then the
    caller's params.  The FMU applies the specimen's own ``parameter`` lines
    itself (those the caller does not set), so the run is that of this
    specimen even through an FMU that embeds another one."""
    known = {v.name for v in md.modelVariables if v.causality == "parameter"}
    out = {}
    if "specimen" in known:  # the folder, or the file where it is not the folder's specimen.txt
        path = getattr(specimen, "path", None)
        where = path if path is not None and path.name != "specimen.txt" else None
        where = where or getattr(specimen, "folder", None) or Path(specimen_dir)
        out["specimen"] = str(Path(where).resolve())
    out.update(params or {})
    return out


def parameter_values(md, specimen, params=None):
    """The values of the parameters in effect in such a run: the model
    description's starts, the specimen's ``parameter`` lines, the caller's
    params, each overriding the one before (as the FMU applies them)."""
    out = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    out.update({k: v for k, v in (getattr(specimen, "parameters", None) or {}).items() if k in out})
    out.update(params or {})
    return out


def fiber_names(specimen):
    return [fb.name for fb in specimen.fibers]


def _meta(results):
    return dict(results.dtype.metadata or {})


def _n_fibers(results):
    n = 0
    while f"fiber[{n + 1}].force" in results.dtype.names:
        n += 1
    return n


def _argext(values, fn):
    k = int(fn(values))
    return float(values[k]), k


def summarize(results, specimen=None):
    """The run summary as a JSON-ready dict (SI units, names say the unit)."""
    meta = _meta(results)
    names = fiber_names(specimen) if specimen is not None else meta.get("fiber_names")
    nf = _n_fibers(results)
    if not names or len(names) != nf:
        names = [f"fiber{i + 1}" for i in range(nf)]
    flex = results["flexion_deg"]

    def rng(col):
        v = results[col]
        lo, klo = _argext(v, np.argmin)
        hi, khi = _argext(v, np.argmax)
        return {
            "min": lo,
            "min_at_flexion_deg": float(flex[klo]),
            "max": hi,
            "max_at_flexion_deg": float(flex[khi]),
        }

    fibers = {}
    for i, name in enumerate(names, start=1):
        force = results[f"fiber[{i}].force"]
        peak, k = _argext(force, np.argmax)
        # a fiber never in tension has no angle of peak force (its largest is
        # the mN compression of a buckled fiber, or 0)
        taut = bool(peak > 0.0)
        entry = {
            "index": i,
            "peak_force_N": peak,
            "peak_at_flexion_deg": float(flex[k]) if taut else None,
            "never_taut": not taut,
        }
        for q, unit in (("length", "m"), ("chord", "m"), ("strain", "1")):
            col = f"fiber[{i}].{q}"
            if col in results.dtype.names:
                r = rng(col)
                entry[f"{q}_{unit}"] = {"min": r["min"], "max": r["max"]}
        fibers[name] = entry

    summary = {
        "specimen": meta.get("specimen", getattr(specimen, "name", None)),
        "fmu": meta.get("fmu"),
        "fmi_version": meta.get("fmi_version"),
        "poses": int(len(results)),
        "flexion_deg": {"min": float(flex.min()), "max": float(flex.max())},
        "fibers": fibers,
    }
    for col, key in (
        ("ligament.force", "ligament_force_N"),
        ("ligament.volume", "ligament_volume_m3"),
        ("ligament.energy", "ligament_energy_J"),
    ):
        if col in results.dtype.names:
            summary[key] = rng(col)
    areas = {}
    for j in (1, 2, 3):
        col = f"ligament.area[{j}]"
        if col in results.dtype.names:
            areas[str(j)] = rng(col)
    if areas:
        summary["ligament_area_m2"] = areas
    if "solver.residual" in results.dtype.names:
        res = results["solver.residual"]
        worst, k = _argext(res, np.argmax)
        summary["largest_residual_N"] = {"value": worst, "pose": k, "flexion_deg": float(flex[k])}
    if "solver.iterations" in results.dtype.names:
        it = results["solver.iterations"]
        summary["iterations"] = {
            "total": int(it.sum()),
            "max": int(it.max()),
            "mean": float(it.mean()),
        }
    summary["timing"] = {
        "loop_cpu_s": meta.get("loop_cpu_s"),
        "loop_wall_s": meta.get("loop_wall_s"),
        "steps": int(max(len(results) - 1, 0)),
        "mean_step_wall_s": (
            meta["loop_wall_s"] / (len(results) - 1)
            if meta.get("loop_wall_s") is not None and len(results) > 1
            else None
        ),
        "max_step_wall_s": float(results["wall_s"][1:].max()) if len(results) > 1 else None,
        "init_cpu_s": meta.get("init_cpu_s"),
        "init_wall_s": meta.get("init_wall_s"),
        "note": "process_time / perf_counter around the stepping loop only "
        "(set pose, doStep, read outputs); initialization excluded",
    }
    summary["parameters"] = meta.get("parameters", {})
    summary["parameter_choices"] = meta.get("parameter_choices", {})
    summary["run"] = run_identity(
        meta.get("specimen_path"),
        meta.get("trajectory"),
        meta.get("parameters_set", {}),
        meta.get("fmu"),
    )
    return summary


def run_identity(specimen_path, trajectory, params, fmu):
    """What makes two PROM runs the same run (aclfiber prom refuses to
    overwrite the results of another without --force)."""
    return {
        "specimen": str(specimen_path),
        "trajectory": trajectory,
        # the specimen parameter is the specimen above
        "parameters_set": {k: str(v) for k, v in (params or {}).items() if k != "specimen"},
        "fmu": str(fmu),
    }


def _fmt(x, scale=1.0, digits=4):
    if x is None:
        return "-"
    return f"{x * scale:.{digits}g}"


def _choice_names(md, parameters):
    """{name: its value's name} of the enumeration parameters."""
    out = {}
    for v in md.modelVariables:
        items = getattr(v.declaredType, "items", None)
        if items and v.name in parameters:
            out[v.name] = next((i.name for i in items if i.value == str(parameters[v.name])), "?")
    return out


def summary_text(summary):
    """A human-readable summary (mm, N, mm2, mm3)."""
    s = summary
    w = max([len("fiber")] + [len(name) for name in s["fibers"]])
    lines = [
        f"PROM of specimen {s['specimen']}  ({s['poses']} poses, flexion "
        f"{s['flexion_deg']['min']:.1f} .. {s['flexion_deg']['max']:.1f} deg)",
        f"FMU: {s['fmu']} (FMI {s['fmi_version']})",
        "",
        f"{'fiber':<{w}} {'peak F (N)':>11} {'at (deg)':>9} {'length (mm)':>17} "
        f"{'chord (mm)':>17} {'strain':>17}",
    ]

    def span(e, key, scale, digits=2):
        if key not in e:
            return "-"
        return f"{e[key]['min'] * scale:7.{digits}f} .. {e[key]['max'] * scale:7.{digits}f}"

    for name, e in s["fibers"].items():
        peak = (
            f"{'never taut':>21}"
            if e.get("never_taut")
            else f"{e['peak_force_N']:11.3f} {e['peak_at_flexion_deg']:9.1f}"
        )
        lines.append(
            f"{name:<{w}} {peak} "
            f"{span(e, 'length_m', 1e3):>17} {span(e, 'chord_m', 1e3):>17} "
            f"{span(e, 'strain_1', 1, 4):>17}"
        )
    lines.append("")
    if "ligament_force_N" in s:
        f = s["ligament_force_N"]
        lines.append(
            f"resultant force: {f['min']:.3f} N (at {f['min_at_flexion_deg']:.1f} deg) .. "
            f"{f['max']:.3f} N (at {f['max_at_flexion_deg']:.1f} deg)"
        )
    for j, a in s.get("ligament_area_m2", {}).items():
        lines.append(f"cross-section {j}: {a['min'] * 1e6:.3f} .. {a['max'] * 1e6:.3f} mm2")
    if "ligament_volume_m3" in s:
        v = s["ligament_volume_m3"]
        lines.append(f"volume: {v['min'] * 1e9:.1f} .. {v['max'] * 1e9:.1f} mm3")
    if "ligament_energy_J" in s:
        v = s["ligament_energy_J"]
        lines.append(f"elastic energy: {v['min']:.4g} .. {v['max']:.4g} J")
    lines.append("")
    t = s["timing"]
    lines.append(
        f"solve time (stepping loop, {t['steps']} steps): "
        f"cpu {_fmt(t['loop_cpu_s'])} s, wall {_fmt(t['loop_wall_s'])} s, "
        f"mean {_fmt(t['mean_step_wall_s'], 1e3)} ms/step, "
        f"max {_fmt(t['max_step_wall_s'], 1e3)} ms/step"
    )
    if t.get("init_wall_s") is not None:
        lines.append(
            f"initialization (first equilibrium): cpu {_fmt(t['init_cpu_s'])} s, "
            f"wall {_fmt(t['init_wall_s'])} s"
        )
    if "iterations" in s:
        it = s["iterations"]
        lines.append(
            f"solver iterations: total {it['total']}, max {it['max']} per step, "
            f"mean {it['mean']:.2f}"
        )
    if "largest_residual_N" in s:
        r = s["largest_residual_N"]
        lines.append(
            f"largest residual: {r['value']:.3g} N at pose {r['pose']} ({r['flexion_deg']:.1f} deg)"
        )
    if s.get("parameters"):
        lines.append("")
        lines.append("parameters (read back from the FMU):")
        w = max(len(k) for k in s["parameters"])
        names = s.get("parameter_choices", {})
        lines += [
            f"  {k:<{w}}  {names[k]} ({v})" if k in names else f"  {k:<{w}}  {v}"
            for k, v in s["parameters"].items()
        ]
    return "\n".join(lines) + "\n"


def write_csv(path, results):
    """Write every column of results; header = field names (FMI 2 names).

    Standard CSV (RFC 4180): names with a comma, such as
    ``fiber[1].shape[1,2]``, are quoted.  Floats are written as Python's
    repr (shortest round-trip form, always with '.' or an exponent), so they
    read back bit for bit and never look like integers."""
    names = results.dtype.names
    ints = [results.dtype[name].kind in "iub" for name in names]
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(names)
        for row in results.tolist():
            writer.writerow([str(int(v)) if i else repr(float(v)) for v, i in zip(row, ints)])


def read_csv(path):
    """Read a prom.csv back into a structured array (int columns stay int64:
    pose and solver.iterations)."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        names = next(reader)
        rows = [r for r in reader if r]
    data = list(zip(*rows)) if rows else [[] for _ in names]
    fields, columns = [], []
    for name, col in zip(names, data):
        if all(v.lstrip("+-").isdigit() for v in col):
            values = np.array([int(v) for v in col], dtype=np.int64)
        else:
            values = np.array([float(v) for v in col], dtype=np.float64)
        fields.append((name, values.dtype))
        columns.append(values)
    out = np.zeros(len(rows), dtype=fields)
    for name, values in zip(names, columns):
        out[name] = values
    return out


def write_results(out_dir, results, specimen=None):
    """Write prom.csv, summary.json and summary.txt into out_dir (created).

    Returns {"csv": path, "json": path, "txt": path}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "csv": out_dir / "prom.csv",
        "json": out_dir / "summary.json",
        "txt": out_dir / "summary.txt",
    }
    write_csv(paths["csv"], results)
    summary = summarize(results, specimen)
    paths["json"].write_text(json.dumps(jsonable(summary), indent=2) + "\n")
    paths["txt"].write_text(summary_text(summary))
    return paths
