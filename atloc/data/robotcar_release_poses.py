"""The poses the AtLoc release computed from a RobotCar INS log: ground truth ``release``
(``atloc.data.robotcar_poses``, docs/data.md).

The pose of the last GOOD row at or before each image (a zero-order hold), nothing dropped, no coverage policy;
before the first row the release's own wrap of the index (``release_ins_poses``).
"""

from __future__ import annotations

import numpy as np

from atloc.data.rigid import make_pose
from atloc.data.robotcar_ins import InsLog


def release_ins_poses(ins: InsLog, timestamps: np.ndarray) -> np.ndarray:
    """The poses the AtLoc release computed at ``timestamps`` from the GOOD rows of ``ins`` (docs/data.md).

    The release calls ``interpolate_ins_poses`` of the samarth-robo fork of the
    SDK under Python 2.7, where ``/`` on int64 arrays is floor division and
    ``x / 0`` is 0. With ``upper`` the first row after ``t`` (bisect) and
    ``lower = upper - 1``, the fraction ``(t - t_lower) / (t_upper - t_lower)``
    is then a whole number:

    - inside the log it is 0: the last row at or before ``t`` (a zero-order hold);
    - past the last row ``upper`` is clamped to it, ``0 / 0 = 0``: the last row;
    - before the first row ``lower = -1`` indexes the last row *read* (the
      fork stops at the first GOOD row at or after the latest timestamp), and
      the fraction is ``floor((t_last - t) / (t_last - t_first))``: 1 (the
      first row) unless ``t`` lies more than the log's span before it, when
      the pose is extrapolated along the line and arc as the fork's formulas do.

    Args:
        ins: the GOOD rows of an INS log (``read_ins(path, "good")``).
        timestamps: (M,) int64 microseconds.

    Returns:
        (M, 4, 4) float64 body-to-world poses, absolute UTM (the version of the
        fork the release pins reports them so: docs/data.md).
    """
    t = np.asarray(timestamps, dtype=np.int64)
    read = int(np.searchsorted(ins.timestamps, t.max(), side="left")) + 1  # the rows the fork reads
    rows = ins.timestamps[:read]
    upper = np.minimum(np.searchsorted(rows, t, side="right"), len(rows) - 1)
    lower = np.searchsorted(rows, t, side="right") - 1  # -1 before the first row: Python's last element
    lower_ts = rows[lower]
    span = rows[upper] - lower_ts
    fraction = np.where(span == 0, 0, (t - lower_ts) // np.where(span == 0, 1, span))  # floor, x / 0 = 0
    lo, up = lower % len(rows), upper
    f = fraction.astype(np.float64)[:, None]
    pos = (1 - f) * ins.positions[lo] + f * ins.positions[up]
    rot = ins.rotations[lo].copy()
    rot[fraction == 1] = ins.rotations[up[fraction == 1]]
    far = (fraction != 0) & (fraction != 1)
    if far.any():  # slerp beyond its ends: along the shorter arc from the lower row, ``fraction`` times over
        from scipy.spatial.transform import Rotation

        r_lo = Rotation.from_matrix(ins.rotations[lo[far]])
        step = (r_lo.inv() * Rotation.from_matrix(ins.rotations[up[far]])).as_rotvec()
        rot[far] = (r_lo * Rotation.from_rotvec(step * f[far])).as_matrix()
    return make_pose(rot, pos)
