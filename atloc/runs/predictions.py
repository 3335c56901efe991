"""A run's predictions CSV (``RUN/predictions/<stem>.csv``): the one definition its writer and readers use.

``atloc eval`` writes one per sequence: a row per frame with the frame's id
(its format's id column: ``timestamp`` for RobotCar, ``frame`` for 7-Scenes and
Cambridge), the true and the predicted position and quaternion (w x y z) and
both errors. The viewers, the app and the tests read it back through
``read_predictions_csv``; the file's stem is the sequence's
(``atloc.data.aliases.sequence_stem``, read back by ``sequence_of_stem``).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Protocol

import numpy as np

from atloc.errors import AtLocError
from atloc.fileio import atomic_path

#: The true pose of a frame: position (metres) and unit quaternion (w x y z).
TRUE_COLUMNS = ("tx", "ty", "tz", "qw", "qx", "qy", "qz")
#: The predicted pose, the same columns with ``_pred``.
PREDICTED_COLUMNS = tuple(f"{c}_pred" for c in TRUE_COLUMNS)
#: The errors of the prediction: position (metres) and rotation (degrees).
ERROR_COLUMNS = ("t_error_m", "r_error_deg")
#: Every column after the id, in the file's order.
VALUE_COLUMNS = TRUE_COLUMNS + PREDICTED_COLUMNS + ERROR_COLUMNS


class PosePairs(Protocol):
    """What a predictions CSV is written from (``atloc.pose_metrics.FramePoses``): (N, 3) and (N, 4) arrays."""

    t_true: np.ndarray
    q_true: np.ndarray
    t_pred: np.ndarray
    q_pred: np.ndarray
    t_error_m: np.ndarray
    r_error_deg: np.ndarray


def write_predictions_csv(path: Path, poses: PosePairs, frame_ids: np.ndarray, id_name: str) -> None:
    """One row per frame: ``id_name``, then ``VALUE_COLUMNS`` (positions to 1e-6, quaternions to 1e-8); atomic."""
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([id_name, *VALUE_COLUMNS])
        t_err, r_err = poses.t_error_m, poses.r_error_deg
        for i in range(len(frame_ids)):
            w.writerow([int(frame_ids[i]), *np.round(poses.t_true[i], 6), *np.round(poses.q_true[i], 8),
                        *np.round(poses.t_pred[i], 6), *np.round(poses.q_pred[i], 8),
                        round(float(t_err[i]), 6), round(float(r_err[i]), 6)])


def read_predictions_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a predictions CSV as arrays, in the file's order (the id column first, under its own name)."""
    with Path(path).open() as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], np.array(rows[1:], dtype=np.float64).reshape(-1, len(rows[0]))
    return {name: body[:, i] for i, name in enumerate(header)}


def missing_column(columns: dict[str, np.ndarray]) -> str | None:
    """The first of ``VALUE_COLUMNS`` that ``columns`` lacks, or None."""
    return next((c for c in VALUE_COLUMNS if c not in columns), None)


def id_column(columns: dict[str, np.ndarray]) -> np.ndarray:
    """The id column (the first), as int64: (N,)."""
    if not columns:
        raise AtLocError("a predictions CSV without columns")
    return next(iter(columns.values())).astype(np.int64)


def predicted_pose(columns: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The predicted positions (N, 3) and quaternions (N, 4) (w x y z) of a predictions CSV's columns."""
    return (np.stack([columns[c] for c in PREDICTED_COLUMNS[:3]], 1),
            np.stack([columns[c] for c in PREDICTED_COLUMNS[3:]], 1))
