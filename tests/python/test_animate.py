"""aclfiber.animate (aclfiber prom --animate) on synthetic results: two
straight fibers whose tibial ends move, one taut and one slack.  The GIF has
one frame per chosen row, the still is the frame of the largest ligament
force, and results without fiber shapes are refused with the reason."""

import numpy as np
import pytest
from PIL import Image

from fmus import run_cli

from aclfiber import animate

ROWS, FIBERS, POINTS = 30, 2, 5


def _results(with_shapes=True):
    names = [("flexion_deg", float), ("ligament.force", float)]
    names += [(f"fiber[{i + 1}].force", float) for i in range(FIBERS)]
    names += [
        (f"fiber[{i + 1}].shape[{k + 1},{j + 1}]", float)
        for i in range(FIBERS)
        for k in range(POINTS)
        for j in range(3)
    ]
    r = np.zeros(ROWS, dtype=names)
    r["flexion_deg"] = np.linspace(0.0, 120.0, ROWS)
    r["fiber[1].force"] = np.linspace(0.0, 50.0, ROWS)
    r["fiber[2].force"] = -1e-3  # a buckled slack fiber
    r["ligament.force"] = r["fiber[1].force"]
    if with_shapes:
        for i in range(FIBERS):
            for k in range(POINTS):
                s = k / (POINTS - 1)
                r[f"fiber[{i + 1}].shape[{k + 1},1]"] = 0.005 * i + s * 0.01 * np.sin(
                    np.radians(r["flexion_deg"])
                )
                r[f"fiber[{i + 1}].shape[{k + 1},2]"] = -0.03 * s
                r[f"fiber[{i + 1}].shape[{k + 1},3]"] = 0.002 * i
    return r


def test_frame_rows_spread_and_include_the_ends():
    assert animate.frame_rows(100, 5) == [0, 25, 50, 74, 99]
    assert animate.frame_rows(3, 60) == [0, 1, 2]
    assert animate.frame_rows(0, 60) == []


def test_animation_has_a_frame_per_row_and_the_peak_still(tmp_path):
    gif, still = tmp_path / "a.gif", tmp_path / "peak.png"
    written = animate.write_animation(_results(), None, gif, frames=12, still=still)
    assert written == [gif, still]
    with Image.open(gif) as im:
        assert im.n_frames == 12
    with Image.open(still) as im:
        assert im.size[0] > 500 and im.size[1] > 400


def test_results_without_shapes_are_refused(tmp_path):
    with pytest.raises(ValueError, match="no fiber shapes"):
        animate.write_animation(_results(with_shapes=False), None, tmp_path / "a.gif")


def test_prom_help_offers_animate():
    p = run_cli("prom", "--help", timeout=60)
    assert p.returncode == 0 and "--animate" in p.stdout
