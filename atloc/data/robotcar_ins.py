"""The INS log of an Oxford RobotCar sequence (``gps/ins.csv``) and its interpolation at the image timestamps
(docs/design.md §4, docs/data.md).

A row's pose is the vehicle body's, which is the camera pose (as in the papers): body-to-world, rotation
``R = Rz(yaw) Ry(pitch) Rx(roll)``, position ``(northing, easting, altitude)`` in absolute UTM. ``read_ins`` keeps
every row, whatever its ``ins_status``, as the dataset SDK's ``interpolate_ins_poses`` reads them (``rows="all"``),
or the ``INS_SOLUTION_GOOD`` rows only (``"good"``); a row kept must hold finite numbers. ``interpolate_ins``
interpolates the position linearly and the rotation by slerp, under a coverage policy (what happens to images
the rows kept do not bracket):

- **Gaps.** An image inside a gap between consecutive rows longer than
  ``max_gap_s`` (default 5 s) is dropped; shorter gaps are interpolated
  across. With every row the log is 50 Hz, so only a hole in the log itself
  drops frames; with GOOD rows only, stretches flagged
  ``INS_BAD_GPS_AGREEMENT`` become gaps (what each policy keeps of the real
  LOOP sequences: docs/data.md).
- **Ends.** An image up to ``max_extrapolation_s`` (default 1 s) before the
  first or after the last row is extrapolated with that row's velocity
  (``velocity_north``, ``velocity_east``, ``-velocity_down``), holding its
  rotation; farther out it is dropped. (Real sequences start or end a little
  outside their INS log, docs/data.md; the SDK divides by zero there.)
- An image exactly at a row's timestamp gets that row's pose.

Nothing wraps around or shifts by an index.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atloc.data.rigid import euler_zyx_to_matrix, make_pose
from atloc.errors import DatasetError, first_line

#: Where a sequence folder holds its INS log.
INS_FILE = "gps/ins.csv"
#: The published header of ins.csv (the generator writes it; the reader finds its columns by name).
INS_HEADER: tuple[str, ...] = (
    "timestamp", "ins_status", "latitude", "longitude", "altitude", "northing", "easting", "down", "utm_zone",
    "velocity_north", "velocity_east", "velocity_down", "roll", "pitch", "yaw",
)
#: The ``ins_status`` of a good solution, and of the rows whose GPS disagreed (the gaps of the GOOD rows).
INS_GOOD = "INS_SOLUTION_GOOD"
INS_BAD = "INS_BAD_GPS_AGREEMENT"
#: Which INS rows ``read_ins`` keeps: every row or only GOOD ones.
INS_ROWS: tuple[str, ...] = ("all", "good")
#: Columns of ins.csv the reader uses; the others of the published header are ignored.
INS_COLUMNS: tuple[str, ...] = (
    "timestamp", "ins_status", "northing", "easting", "altitude",
    "velocity_north", "velocity_east", "velocity_down", "roll", "pitch", "yaw",
)
_INS_NUMERIC = tuple(c for c in INS_COLUMNS if c != "ins_status")
#: The coverage policy's defaults (module docstring).
MAX_GAP_S = 5.0
MAX_EXTRAPOLATION_S = 1.0


@dataclass
class InsLog:
    """The rows of one ins.csv that give the ground truth (every row, or only GOOD ones).

    Attributes:
        path: the file.
        timestamps: (N,) int64 microseconds, strictly increasing.
        positions: (N, 3) float64 (northing, easting, altitude), metres.
        velocities: (N, 3) float64 time derivative of ``positions``, m/s.
        rotations: (N, 3, 3) float64 body-to-world, ``Rz(yaw) Ry(pitch) Rx(roll)``.
        lines: (N,) int64 line number of each row in the file (for messages).
        rows: total data rows in the file, GOOD or not.
        not_good: how many of the rows kept are not INS_SOLUTION_GOOD.
    """

    path: Path
    timestamps: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    rotations: np.ndarray
    lines: np.ndarray
    rows: int
    not_good: int = 0

    def __len__(self) -> int:
        return len(self.timestamps)


def read_ins(path: Path, rows: str = "all") -> InsLog:
    """Parse and validate ``gps/ins.csv``; keep every row (``rows="all"``) or the GOOD ones (``"good"``).

    Parsed with pandas in one pass after a cheap per-line field count (so a
    malformed line is reported with its number rather than silently padded).
    """
    import pandas as pd  # here, not at the top: a sequence whose poses are cached never parses its log

    path = Path(path)
    if rows not in INS_ROWS:
        raise DatasetError(f"ins rows must be one of {INS_ROWS}, got {rows!r}")
    if not path.is_file():
        raise DatasetError("INS file not found", path)
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise DatasetError("empty INS file", path)
    header = [h.strip() for h in lines[0].decode("utf-8", "replace").strip().split(",")]
    missing = [c for c in INS_COLUMNS if c not in header]
    if missing:
        raise DatasetError(f"missing columns {', '.join(missing)}", path, 1)
    body = lines[1:]
    if not body:
        raise DatasetError("no data rows", path)
    commas = np.fromiter((b.count(b",") for b in body), dtype=np.int64, count=len(body))
    bad = np.flatnonzero(commas != len(header) - 1)
    if bad.size:
        i = bad[0]
        what = "blank line" if not body[i].strip() else f"{commas[i] + 1} fields, expected {len(header)}"
        raise DatasetError(f"malformed row: {what}", path, i + 2)
    try:
        df = pd.read_csv(io.BytesIO(raw), usecols=list(INS_COLUMNS), skip_blank_lines=True)
    except (ValueError, pd.errors.ParserError) as exc:
        raise DatasetError(f"cannot parse ({first_line(exc)})", path) from None
    # no blank lines remain inside the body, so row i is on line i + 2
    for col in _INS_NUMERIC:
        s = df[col]
        if not pd.api.types.is_numeric_dtype(s):
            num = pd.to_numeric(s, errors="coerce")
            i = int(np.flatnonzero((num.isna() & s.notna()).to_numpy())[0])
            raise DatasetError(f"{col} {str(s.iloc[i])[:30]!r} is not a number", path, i + 2)
    ts = df["timestamp"]
    if not pd.api.types.is_integer_dtype(ts):
        v = ts.to_numpy(dtype=np.float64)
        i = int(np.flatnonzero(~np.isfinite(v) | (v != np.round(v)))[0])
        raise DatasetError(f"timestamp {ts.iloc[i]!r} is not an integer", path, i + 2)
    t_all = ts.to_numpy(dtype=np.int64)
    bad = np.flatnonzero(np.diff(t_all) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise DatasetError(f"timestamps not strictly increasing ({t_all[i]} after {t_all[i - 1]})", path, i + 2)
    is_good = (df["ins_status"].astype(str).str.strip() == INS_GOOD).to_numpy()
    if rows == "good" and not is_good.any():
        raise DatasetError(f"no {INS_GOOD} row among {len(df)} rows", path)
    used = is_good if rows == "good" else np.ones(len(df), dtype=bool)
    values = np.array(df.loc[used, list(_INS_NUMERIC[1:])].to_numpy(dtype=np.float64))  # own, writable copy
    line_no = np.flatnonzero(used).astype(np.int64) + 2
    finite = np.isfinite(values).all(axis=1)
    if not finite.all():
        what = "a GOOD row" if rows == "good" else \
            "a row (ground truth sdk uses every row; --ground-truth sdk-good or release use GOOD rows only)"
        raise DatasetError(f"NaN or inf in {what}", path, int(line_no[np.argmin(finite)]))
    north, east, alt, vn, ve, vd, roll, pitch, yaw = np.ascontiguousarray(values.T)
    return InsLog(
        path=path,
        timestamps=t_all[used],
        positions=np.stack([north, east, alt], axis=1),
        # altitude is up while the INS velocity is north-east-down
        velocities=np.stack([vn, ve, -vd], axis=1),
        rotations=euler_zyx_to_matrix(roll, pitch, yaw),
        lines=line_no,
        rows=len(df),
        not_good=int((used & ~is_good).sum()),
    )


# ---------------------------------------------------------------- interpolation


def interpolate_ins(
    ins: InsLog,
    timestamps: np.ndarray,
    max_gap_s: float = MAX_GAP_S,
    max_extrapolation_s: float = MAX_EXTRAPOLATION_S,
) -> tuple[np.ndarray, np.ndarray]:
    """INS poses at ``timestamps`` under the coverage policy (module docstring).

    Args:
        ins: the rows of an INS log that give the ground truth.
        timestamps: (M,) int64 microseconds.

    Returns:
        poses (M, 4, 4) float64 body-to-world (identity where not kept) and
        keep (M,) bool: the frames the policy keeps.
    """
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(timestamps, dtype=np.int64)
    tg = ins.timestamps
    n = len(tg)
    # Work in seconds from the first row: differences of int64 are exact
    # and small, so float64 loses nothing.
    x = (t - tg[0]) / 1e6
    xg = (tg - tg[0]) / 1e6
    k = np.searchsorted(tg, t, side="right") - 1  # last row at or before t; -1 before the log
    exact = (k >= 0) & (tg[np.clip(k, 0, n - 1)] == t)
    before = k < 0
    after = (k == n - 1) & ~exact
    inside = ~before & ~after & ~exact
    kk = np.clip(k, 0, max(n - 2, 0))
    gap = xg[np.minimum(kk + 1, n - 1)] - xg[kk]
    keep_inside = inside & (gap <= max_gap_s)
    keep_before = before & (xg[0] - x <= max_extrapolation_s)
    keep_after = after & (x - xg[-1] <= max_extrapolation_s)
    keep = exact | keep_inside | keep_before | keep_after

    pos = np.zeros((len(t), 3))
    rot = np.broadcast_to(np.eye(3), (len(t), 3, 3)).copy()
    ke = k[exact]
    pos[exact], rot[exact] = ins.positions[ke], ins.rotations[ke]
    if keep_inside.any():  # needs n >= 2, which "inside" implies
        xi = x[keep_inside]
        pos[keep_inside] = np.stack([np.interp(xi, xg, ins.positions[:, d]) for d in range(3)], axis=1)
        slerp = Slerp(xg, Rotation.from_matrix(ins.rotations))
        rot[keep_inside] = slerp(xi).as_matrix()
    for mask, i in ((keep_before, 0), (keep_after, n - 1)):
        dt = x[mask] - xg[i]
        pos[mask] = ins.positions[i] + dt[:, None] * ins.velocities[i]
        rot[mask] = ins.rotations[i]
    return make_pose(rot, pos), keep
