"""The knee_r joint of OpenSim JAM's lenhart2015 model as poses of the tibia.

The six coordinates of `knee_r` (a CustomJoint, parent frame
`femur_distal_r`, child frame `tibia_proximal_r`, no offset frames; see
`../shared/reference/opensim_jam_lenhart2015/lenhart2015_knee_excerpt.xml`)
give the pose X = [R, r] of the tibia frame in the femur frame:

    R = Rz(-knee_flex_r) Rx(knee_add_r) Ry(knee_rot_r)   (body-fixed sequence)
    r = (knee_tx_r, knee_ty_r, knee_tz_r)                 (parent-frame axes)

so that a tibia point p is at r + R p, as the FMU's inputs want it.
tests/python/test_opensim_peer.py checks this reading against OpenSim's own
CustomJoint built from the excerpt.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import numpy as np

from .trajectory import pose, rot_x, rot_y, rot_z

COORDINATES = ("knee_flex_r", "knee_add_r", "knee_rot_r", "knee_tx_r", "knee_ty_r", "knee_tz_r")


def knee_pose(flex: float, add: float, rot: float, tx: float, ty: float, tz: float) -> np.ndarray:
    """4x4 pose (tibia_proximal_r -> femur_distal_r) of the knee_r coordinates
    (rad, m)."""
    return pose(rot_z(-flex) @ rot_x(add) @ rot_y(rot), (tx, ty, tz))


@dataclass
class JamStates:
    time: np.ndarray         # (n,) s
    coordinates: np.ndarray  # (n, 6) rad, rad, rad, m, m, m in the order of COORDINATES
    path: Path

    def poses(self) -> np.ndarray:
        """(n, 4, 4) tibia poses."""
        return np.array([knee_pose(*q) for q in self.coordinates])

    @property
    def flexion_deg(self) -> np.ndarray:
        return np.degrees(self.coordinates[:, 0])


def load_states(path: Union[str, Path]) -> JamStates:
    """A coordinates CSV of the shared reference data (time, then COORDINATES)."""
    path = Path(path)
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    expected = ["time", *COORDINATES]
    if header != expected:
        raise ValueError(f"{path}: header {header}, expected {expected}")
    data = np.array([[float(x) for x in row] for row in rows[1:]])
    return JamStates(data[:, 0], data[:, 1:], path)
