"""PNG figures of a PROM run, after Martelli et al. 1996, Figs. 7-19.

    paths = plot_all(results, specimen, "results/prom", trajectory=trajectory)

One file per paper figure, for any specimen:

    fig07_chord_anterior.png     insertion distance (chord), anterior fibers
    fig08_chord_posterior.png    ... posterior fibers
    fig09_chord_medial_lateral.png  ... the medial and the lateral fiber
    fig10/11/12_length_*.png     curvilinear fiber length, same three groups
    fig13/14/15_force_*.png      fiber tension, same three groups
    fig16_resultant_force.png    force of the ligament on the tibia |tibia.F|
    fig17_cross_sections.png     cross-section areas 1 (proximal) .. 3 (distal)
    fig18_volume.png             ligament volume
    fig19_ligament_3d.png        3D view of the fibers at a few poses

Units on the figures: mm, N, mm2, mm3 against knee flexion in degrees.

Fiber groups (Figs. 7-15), see :func:`fiber_groups`:

* If every fiber name starts with ``AM`` or ``PL`` (anteromedial and
  posterolateral bundles, as in human specimens), anterior = AM*, posterior =
  PL*.
* Otherwise by position: a fiber is anterior if the x coordinate of its
  tibial insertion (last digitized point, specimen frame, +x anterior) is at
  or above the mean over all fibers, posterior if below.
* Medial and lateral: the first fiber (digitizing starts at the medial fiber,
  paper section 3) and the fiber most opposite to it in the circular ordering
  around the ligament, index n // 2.  This follows the specimen's fiber
  order: for a specimen not ordered from its medial fiber (e.g.
  human_lenhart2015, ordered by angle from anterior) the pair is simply two
  opposite fibers; the titles of Figs. 9, 12 and 15 name them.

Fig. 19: the fibers are drawn through the FMU's ``fiber[i].shape[k,j]``
outputs (points at equal fractions of each fiber's curvilinear length) at a
few poses spread over the flexion range.  Without them (an FMU without that
output, or geometryOutputs off) every fiber is drawn as its straight chord
between the insertions, the tibial insertion moved by the pose, and the
figure says so.  ``knots`` (e.g. the model's knots, if they become outputs)
overrides both.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .trajectory import vector_to_pose

__all__ = [
    "fiber_groups",
    "insertion_positions",
    "choose_poses",
    "plot_all",
    "plot_fiber_quantity",
    "plot_resultant_force",
    "plot_cross_sections",
    "plot_volume",
    "plot_ligament_3d",
    "fiber_shapes",
]

_GROUP_TITLES = {
    "anterior": "anterior fibers",
    "posterior": "posterior fibers",
    "medial_lateral": "medial fiber and lateral fiber",
}

# (figure numbers per group, output field, y label, scale from SI, file stem,
#  caption as in the paper)
_FIBER_FIGS = [
    (
        (7, 8, 9),
        "chord",
        "insertion distance (mm)",
        1e3,
        "chord",
        "Distances between insertions of {group}",
    ),
    (
        (10, 11, 12),
        "length",
        "fiber length (mm)",
        1e3,
        "length",
        "Length of {group} computed by the model",
    ),
    (
        (13, 14, 15),
        "force",
        "fiber force (N)",
        1.0,
        "force",
        "Forces exerted by {group} computed by the model",
    ),
]


def _names(specimen, n=None):
    names = [fb.name for fb in specimen.fibers] if specimen is not None else []
    if n is not None and len(names) != n:
        names = [f"fiber {i + 1}" for i in range(n)]
    return names


def fiber_groups(specimen):
    """Group fibers for Figs. 7-15.

    Returns {"anterior": [i...], "posterior": [i...], "medial_lateral": [i, j],
    "rule": text}; indices are 0-based into specimen.fibers."""
    names = [fb.name for fb in specimen.fibers]
    n = len(names)
    if n and all(re.match(r"(?i)(AM|PL)", name) for name in names):
        anterior = [i for i, name in enumerate(names) if name[:2].upper() == "AM"]
        posterior = [i for i, name in enumerate(names) if name[:2].upper() == "PL"]
        rule = "by name: anterior = AM*, posterior = PL*"
    else:
        x = np.array([np.asarray(fb.points, dtype=float)[-1, 0] for fb in specimen.fibers])
        mean = x.mean() if n else 0.0
        anterior = [i for i in range(n) if x[i] >= mean]
        posterior = [i for i in range(n) if x[i] < mean]
        rule = "by position: tibial insertion x >= mean x is anterior (+x anterior)"
    ml = [0, n // 2] if n > 1 else list(range(n))
    rule += "; medial = first fiber, lateral = fiber n//2 (opposite in the ordering)"
    return {"anterior": anterior, "posterior": posterior, "medial_lateral": ml, "rule": rule}


def _acquisition_pose(specimen):
    for attr in ("acquisition_pose", "acquisitionPose"):
        p = getattr(specimen, attr, None)
        if p is not None:
            return vector_to_pose(p)
    return np.eye(4)


def insertion_positions(specimen, poses):
    """Insertion points in the femur frame (m).

    Returns (femoral (n_fibers, 3), tibial (n_poses, n_fibers, 3)).  The
    digitized points are in the femur frame at the acquisition pose; the
    tibial insertion (last point) moves with the tibia: at pose T it is at
    T A^-1 p, A the specimen's acquisition pose (identity if not given)."""
    fem = np.array([np.asarray(fb.points, dtype=float)[0] for fb in specimen.fibers])
    tib_acq = np.array([np.asarray(fb.points, dtype=float)[-1] for fb in specimen.fibers])
    A = _acquisition_pose(specimen)
    p_t = (tib_acq - A[:3, 3]) @ A[:3, :3]  # tibia frame: R^T (p - r)
    poses = np.asarray(poses, dtype=float)
    if poses.ndim == 2:
        poses = poses[None]
    Ts = np.array([vector_to_pose(T) for T in poses])
    tib = np.einsum("kij,fj->kfi", Ts[:, :3, :3], p_t) + Ts[:, None, :3, 3]
    return fem, tib


def _count(names, pattern):
    """How many n = 1, 2, ... have pattern.format(n) among the column names."""
    n = 0
    while pattern.format(n + 1) in names:
        n += 1
    return n


def fiber_shapes(results, picks):
    """The FMU's fiber.shape output at the given rows: (k, n_fibers, P, 3) in
    m, or None if the results have no shape columns or they are all zero
    (geometryOutputs off)."""
    names = results.dtype.names
    nf = _count(names, "fiber[{}].shape[1,1]")
    if nf == 0:
        return None
    npts = _count(names, "fiber[1].shape[{},1]")
    out = np.zeros((len(picks), nf, npts, 3))
    for i in range(nf):
        for k in range(npts):
            for j in range(3):
                out[:, i, k, j] = results[f"fiber[{i + 1}].shape[{k + 1},{j + 1}]"][picks]
    return None if not np.any(out) else out


def _fiber_forces(results, picks):
    """(len(picks), n_fibers) of fiber[i].force, or None without them."""
    nf = _count(results.dtype.names, "fiber[{}].force")
    if nf == 0:
        return None
    return np.stack([results[f"fiber[{i + 1}].force"][picks] for i in range(nf)], axis=1)


def choose_poses(flexion_deg, count=4):
    """Indices of `count` samples spread evenly over the flexion range."""
    flexion_deg = np.asarray(flexion_deg, dtype=float)
    targets = np.linspace(flexion_deg.min(), flexion_deg.max(), count)
    picks = []
    for t in targets:
        k = int(np.argmin(np.abs(flexion_deg - t)))
        if k not in picks:
            picks.append(k)
    return picks


def _figure(title, xlabel="knee flexion (deg)", ylabel=""):
    fig = Figure(figsize=(7.5, 4.8), dpi=120, layout="constrained")
    ax = fig.add_subplot()
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _label(specimen, results):
    meta = dict(results.dtype.metadata or {})
    return getattr(specimen, "name", None) or meta.get("specimen") or "specimen"


def _note_if_zero(ax, values):
    """Say why a geometry plot is flat at zero (geometryOutputs off)."""
    if not np.any(values):
        ax.text(
            0.5,
            0.5,
            "all zero: the run had geometryOutputs = false",
            ha="center",
            va="center",
            transform=ax.transAxes,
            color="0.3",
        )


def _save(fig, path):
    fig.savefig(path)
    return Path(path)


def plot_fiber_quantity(
    results, specimen, quantity, indices, path, title, ylabel, scale=1.0, ylim=None, relative=False
):
    """Plot fiber[i].<quantity> of the given fibers against flexion.

    relative: the change from the first pose (its value, mm, in the legend;
    for lengths).
    ylim: the y range (shared by the figures of one quantity).  Forces get
    the compression band: below 0 a fiber is slack, buckled or held by the
    ground substance, and carries at most its Euler load (mN)."""
    flex = results["flexion_deg"]
    names = _names(specimen)
    fig, ax = _figure(title, ylabel=ylabel)
    for i in indices:
        y = results[f"fiber[{i + 1}].{quantity}"] * scale
        label = names[i] if i < len(names) else f"fiber {i + 1}"
        if relative:
            label += f" ({y[0]:.1f} mm at {flex[0]:.0f} deg)"  # lengths, mm
            y = y - y[0]
        ax.plot(flex, y, marker=".", markersize=3, linewidth=1.2, label=label)
    if ylim is not None:
        ax.set_ylim(ylim)
    if quantity == "force":
        bottom = ax.get_ylim()[0]
        if bottom < 0.0:
            ax.axhspan(bottom, 0.0, color="0.88", zorder=0, label="compression")
            ax.set_ylim(bottom=bottom)
        ax.axhline(0.0, color="0.3", linewidth=0.8)
        fig.supxlabel(
            "Below 0: compression, of a slack fiber only (buckled, or held by the ground "
            "substance): at most its Euler load, mN. Same y range in Figs. 13-15.",
            fontsize=7,
            color="0.3",
        )
    if indices:
        ax.legend(title="fiber", fontsize=8, ncol=2 if len(indices) > 6 else 1)
    else:
        ax.text(
            0.5, 0.5, "no fiber in this group", ha="center", va="center", transform=ax.transAxes
        )
    return _save(fig, path)


def _shared_range(results, quantity, indices, scale):
    """A y range for every figure of a quantity: its extremes over the fibers
    shown, with a margin; for forces from a little below 0 (the compression
    band shows) to at least 1 N."""
    cols = [results[f"fiber[{i + 1}].{quantity}"] * scale for i in indices]
    if not cols:
        return None
    lo, hi = float(min(c.min() for c in cols)), float(max(c.max() for c in cols))
    if quantity == "force":
        hi = max(hi, 1.0)
        return (min(lo * 1.1, -0.04 * hi), 1.05 * hi)
    pad = 0.05 * (hi - lo) or 0.5
    return (lo - pad, hi + pad)


def plot_resultant_force(results, specimen, path):
    name = _label(specimen, results)
    fig, ax = _figure(
        f"Fig. 16 - Resulting force exerted by the ACL on the insertions\n"
        f"{name}, computed by the model",
        ylabel="resultant force |F| (N)",
    )
    ax.plot(
        results["flexion_deg"],
        results["ligament.force"],
        marker=".",
        markersize=3,
        label="ligament.force = |tibia.F|",
    )
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_cross_sections(results, specimen, path):
    name = _label(specimen, results)
    fig, ax = _figure(
        f"Fig. 17 - ACL cross-section areas of {name} during PROM\n"
        f"(1 the most proximal, 3 the most distal)",
        ylabel="area (mm$^2$)",
    )
    where = {
        1: "1 (proximal, 1/4 of the length)",
        2: "2 (middle)",
        3: "3 (distal, 3/4 of the length)",
    }
    for j in (1, 2, 3):
        ax.plot(
            results["flexion_deg"],
            results[f"ligament.area[{j}]"] * 1e6,
            marker=".",
            markersize=3,
            label=where[j],
        )
    ax.legend(title="cross-section", fontsize=8)
    _note_if_zero(ax, [results[f"ligament.area[{j}]"] for j in (1, 2, 3)])
    return _save(fig, path)


def plot_volume(results, specimen, path):
    name = _label(specimen, results)
    fig, ax = _figure(
        f"Fig. 18 - ACL volume of {name} during PROM computed by the model",
        ylabel="volume (mm$^3$)",
    )
    ax.plot(
        results["flexion_deg"],
        results["ligament.volume"] * 1e9,
        marker=".",
        markersize=3,
        color="tab:purple",
        label="ligament.volume",
    )
    ax.legend(fontsize=8)
    _note_if_zero(ax, results["ligament.volume"])
    return _save(fig, path)


# The 3D views (Fig. 19, the animation): the same for every specimen, in the
# femur frame's convention of the specimens (data/README.md: x anterior,
# y proximal, z lateral): anterior to the right, proximal up, looking along
# the lateral axis.  (x, z, y) as display (X, Y, Z) is a reflection, so the
# depth axis is inverted to keep the picture right-handed (not mirrored).
VIEW_AXES = (0, 2, 1)
VIEW_MIRRORED = True
# Below this tension a fiber is drawn as slack (grey, dashed): under the
# ground substance a slack fiber's force is of the order of mN.
SLACK_N = 0.1


def plot_ligament_3d(
    specimen, poses, flexion_deg, path, knots=None, title=None, source="given knots", forces=None
):
    """Fig. 19: the fibers at a few poses, femur frame, mm, one large panel
    per pose, the same box and view (VIEW_AXES) in every panel.

    poses: (k, 4, 4) tibia poses of the chosen samples; flexion_deg: (k,).
    knots: None (straight chords between the insertions are drawn) or, per
    chosen pose, an (n_fibers, M, 3) array of points along each fiber (m);
    source names them in the title.  forces: (k, n_fibers) tensions (N):
    fibers coloured on one scale with a colour bar, slack ones grey and
    dashed; None: a colour per fiber with a legend."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.ticker import MaxNLocator

    poses = np.asarray(poses, dtype=float)
    k = len(poses)
    fem, tib = insertion_positions(specimen, poses)
    nf = len(fem)
    names = _names(specimen, nf)
    if forces is not None:
        forces = np.asarray(forces, dtype=float)
        peak = float(forces.max())
        norm = Normalize(vmin=0.0, vmax=peak if peak > 0.0 else 1.0)
        cmap = colormaps["plasma"]
    else:
        table = colormaps["tab10" if nf <= 10 else "tab20"]
        colors = [table(i % table.N) for i in range(nf)]
    perm = VIEW_AXES
    axis_names = [f"{'xyz'[a]} (mm)" for a in perm]

    def show(p):  # specimen coordinates (m) -> display coordinates (mm)
        return np.asarray(p, dtype=float)[..., list(perm)] * 1e3

    # One box for all panels so that the shapes can be compared.
    pts = [show(fem), show(tib).reshape(-1, 3)]
    if knots is not None:
        pts += [show(kn).reshape(-1, 3) for kn in knots]
    allp = np.vstack(pts)
    margin = 0.05 * (allp.max(0) - allp.min(0)).max() + 1e-9
    lo, hi = allp.min(0) - margin, allp.max(0) + margin

    cols = 2 if k > 1 else 1
    nrows = int(np.ceil(k / cols))
    fig = Figure(figsize=(6.4 * cols + 1.0, 5.6 * nrows + 0.8), dpi=110, layout="constrained")
    axes = []
    for p in range(k):
        ax = fig.add_subplot(nrows, cols, p + 1, projection="3d")
        axes.append(ax)
        for i in range(nf):
            line = show(knots[p][i]) if knots is not None else show(np.vstack([fem[i], tib[p, i]]))
            if forces is None:
                style = {
                    "color": colors[i],
                    "linewidth": 1.5,
                    "label": names[i] if p == 0 else None,
                }
            elif forces[p, i] > SLACK_N:
                style = {"color": cmap(norm(forces[p, i])), "linewidth": 2.4}
            else:
                style = {"color": "0.6", "linewidth": 1.2, "linestyle": "--"}
            ax.plot(line[:, 0], line[:, 1], line[:, 2], **style)
        for ring, marker in ((show(fem), "^"), (show(tib[p]), "o")):
            closed = np.vstack([ring, ring[:1]])
            ax.plot(closed[:, 0], closed[:, 1], closed[:, 2], color="0.4", linewidth=0.8)
            ax.scatter(ring[:, 0], ring[:, 1], ring[:, 2], color="0.2", marker=marker, s=12)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        if VIEW_MIRRORED:
            ax.invert_yaxis()
        ax.set_box_aspect(tuple(hi - lo))
        ax.yaxis.set_major_locator(MaxNLocator(3))  # the depth axis is short: few ticks
        ax.view_init(elev=12, azim=-75)
        ax.set_xlabel(axis_names[0])
        ax.set_ylabel(axis_names[1])
        ax.set_zlabel(axis_names[2])
        label = f"flexion {float(flexion_deg[p]):.1f} deg"
        if forces is not None:
            label += f", ACL {float(np.clip(forces[p], 0.0, None).sum()):.1f} N (sum of tensions)"
        ax.set_title(label, fontsize=10)
    name = getattr(specimen, "name", "specimen")
    what = (
        f"fibers drawn through {source}"
        if knots is not None
        else "straight chords between the insertions: the results have no fiber shape "
        "(no fiber.shape output, or geometryOutputs off), so bending is not shown"
    )
    fig.suptitle(
        title
        or f"Fig. 19 - ACL deformations during PROM, {name} (femur frame: x anterior, y proximal, "
        f"z lateral; triangles femoral, circles tibial insertions)\n{what}",
        fontsize=10,
    )
    if forces is not None:
        bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes, shrink=0.6)
        bar.set_label(f"fiber tension (N); grey dashed: below {SLACK_N:g} N (slack)")
    else:
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(
            handles, labels, loc="outside lower center", ncol=min(len(labels), 6), fontsize=7
        )
    return _save(fig, path)


def plot_all(results, specimen, out_dir, trajectory=None, knots=None, poses_3d=4):
    """Write every figure into out_dir; returns the list of PNG paths.

    trajectory: the run's trajectory (tibia_poses) for Fig. 19; without it
    Fig. 19 is skipped.  knots: optional points along the fibers for Fig. 19
    (default: the fiber.shape outputs in results), a mapping {pose index:
    (n_fibers, M, 3)} or a sequence aligned with
    choose_poses(results["flexion_deg"], poses_3d)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = _label(specimen, results)
    groups = fiber_groups(specimen)
    paths = []
    for numbers, quantity, ylabel, scale, stem, caption in _FIBER_FIGS:
        every = sorted({i for g in ("anterior", "posterior", "medial_lateral") for i in groups[g]})
        # lengths: their change over the PROM (the fibers differ by more than they change)
        relative = quantity == "length"
        ylim = None if relative else _shared_range(results, quantity, every, scale)
        if relative:
            ylabel = "length change from the first pose (mm)"
        for number, group in zip(numbers, ("anterior", "posterior", "medial_lateral")):
            idx = groups[group]
            title = (
                f"Fig. {number} - "
                + caption.format(group=_GROUP_TITLES[group])
                + f"\n{name} during PROM"
            )
            if group == "medial_lateral" and len(idx) == 2:
                names = _names(specimen)
                title += f" (medial: {names[idx[0]]}, lateral: {names[idx[1]]})"
            paths.append(
                plot_fiber_quantity(
                    results,
                    specimen,
                    quantity,
                    idx,
                    out_dir / f"fig{number:02d}_{stem}_{group}.png",
                    title,
                    ylabel,
                    scale,
                    ylim=ylim,
                    relative=relative,
                )
            )
    paths.append(plot_resultant_force(results, specimen, out_dir / "fig16_resultant_force.png"))
    if "ligament.area[1]" in results.dtype.names:
        paths.append(plot_cross_sections(results, specimen, out_dir / "fig17_cross_sections.png"))
    if "ligament.volume" in results.dtype.names:
        paths.append(plot_volume(results, specimen, out_dir / "fig18_volume.png"))
    if trajectory is not None:
        picks = choose_poses(results["flexion_deg"], poses_3d)
        poses = np.asarray(trajectory.tibia_poses, dtype=float)[picks]
        source = "given knots"
        if knots is not None:
            sel = [knots[k] for k in picks] if isinstance(knots, dict) else list(knots)
        else:
            sel = fiber_shapes(results, picks)
            source = "the FMU's fiber.shape output (points at equal fractions of the length)"
        paths.append(
            plot_ligament_3d(
                specimen,
                poses,
                results["flexion_deg"][picks],
                out_dir / "fig19_ligament_3d.png",
                knots=sel,
                source=source,
                forces=_fiber_forces(results, picks),
            )
        )
    return paths
