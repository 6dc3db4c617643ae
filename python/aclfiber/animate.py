"""The ligament through a PROM as an animated GIF (``aclfiber prom --animate``).

Each frame draws the fibers through the FMU's ``fiber[i].shape`` output
(femur frame, mm, the view of Fig. 19: :data:`aclfiber.plots.VIEW_AXES`),
coloured by their tension ``fiber[i].force`` on one colour scale for the
whole run, with a colour bar; a fiber that carries no tension (slack, or in
the mN compression of a buckled fiber) is drawn grey and dashed.  Written
with matplotlib's Pillow writer, so no package beyond matplotlib is needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .plots import SLACK_N, VIEW_AXES, VIEW_MIRRORED, _names, fiber_shapes

SLACK = "0.6"  # the colour of a fiber without tension


def frame_rows(n_rows: int, frames: int) -> list[int]:
    """At most `frames` result rows, evenly spaced, the first and last among them."""
    if n_rows <= 0:
        return []
    return sorted(set(np.linspace(0, n_rows - 1, min(frames, n_rows)).round().astype(int)))


def write_animation(
    results, specimen, path, frames: int = 60, fps: float = 8.0, still: Path | None = None
) -> list[Path]:
    """Writes the GIF at `path` (and, if `still` is given, the frame of the
    largest ligament force as a PNG there); returns the paths written.
    Raises ValueError if the results have no fiber shapes (geometryOutputs off)."""
    from matplotlib import colormaps
    from matplotlib.animation import PillowWriter
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    rows = frame_rows(len(results), frames)
    shapes = fiber_shapes(results, rows)
    if shapes is None:
        raise ValueError(
            "the results have no fiber shapes to animate (geometryOutputs is off, "
            "or the FMU has no fiber.shape output)"
        )
    nf = shapes.shape[1]
    force = np.array([results[f"fiber[{i + 1}].force"][rows] for i in range(nf)]).T  # (k, nf)
    total = results["ligament.force"][rows]
    flexion = results["flexion_deg"][rows]
    peak = float(force.max())
    norm = Normalize(vmin=0.0, vmax=peak if peak > 0.0 else 1.0)
    cmap = colormaps["plasma"]
    names = _names(specimen, nf)

    perm, odd = VIEW_AXES, VIEW_MIRRORED
    mm = shapes[..., list(perm)] * 1e3
    pts = mm.reshape(-1, 3)
    margin = 0.05 * (pts.max(0) - pts.min(0)).max() + 1e-9
    lo, hi = pts.min(0) - margin, pts.max(0) + margin  # one box for the run, equal scales

    fig = Figure(figsize=(8.0, 6.4), dpi=100, layout="constrained")
    ax = fig.add_subplot(projection="3d")
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.7, pad=0.08)
    bar.set_label(f"fiber tension (N); grey dashed: below {SLACK_N:g} N (slack)")
    fig.suptitle(
        f"{getattr(specimen, 'name', 'specimen')} through its PROM (femur frame; "
        "triangles femoral, circles tibial insertions)",
        fontsize=10,
    )

    def draw(k: int) -> None:
        ax.cla()
        for i in range(nf):
            line = mm[k, i]
            taut = force[k, i] > SLACK_N
            ax.plot(
                line[:, 0],
                line[:, 1],
                line[:, 2],
                color=cmap(norm(force[k, i])) if taut else SLACK,
                linestyle="-" if taut else "--",
                linewidth=2.4 if taut else 1.2,
            )
        for end, marker in ((0, "^"), (-1, "o")):
            ax.scatter(
                mm[k, :, end, 0], mm[k, :, end, 1], mm[k, :, end, 2], c="0.2", marker=marker, s=10
            )
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        if odd:
            ax.invert_yaxis()  # keeps the view right-handed: no mirror image
        ax.set_box_aspect(tuple(hi - lo))
        ax.view_init(elev=12, azim=-75)
        for setter, a in zip((ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), perm):
            setter(f"{'xyz'[a]} (mm)")
        slack = [names[i] for i in range(nf) if not force[k, i] > SLACK_N]
        ax.set_title(
            f"flexion {flexion[k]:.1f} deg, ACL force {total[k]:.1f} N; "
            f"slack: {', '.join(slack) if slack else 'none'}",
            fontsize=10,
        )

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi=fig.dpi):
        for k in range(len(rows)):
            draw(k)
            writer.grab_frame()
    written = [path]
    if still is not None:
        draw(int(np.argmax(total)))
        fig.savefig(still)
        written.append(Path(still))
    return written
