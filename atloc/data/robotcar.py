"""Reader for Oxford RobotCar in its on-disk format (docs/design.md §4).

Layout::

    <root>/<scene>/train_split.txt, test_split.txt    one sequence name (or alias) per line, # comments
    <root>/<scene>/<seq>/stereo.timestamps            lines "<microseconds> <chunk>"
    <root>/<scene>/<seq>/gps/ins.csv                  the INS solution, header on line 1
    <root>/<scene>/<seq>/stereo/centre/<timestamp>.png  raw Bayer GBRG, 1280x960
    <root>/<scene>/atloc_dataset.json                 only in generated datasets

Without split files the paper splits (``PAPER_SPLITS``) are used for the
scenes ``loop`` and ``full``. Generated datasets (``atloc synth street``) are
written in the same format and load through this very reader; their
``atloc_dataset.json`` declares intrinsics and aliases (LOOP1, ...).

Ground truth (``ground_truth``, docs/data.md; ``GROUND_TRUTHS``). Image ``i`` gets a pose at its own
timestamp (no one-frame lag, docs/design.md §9); the pose is body-to-world, rotation ``R = Rz(yaw) Ry(pitch)
Rx(roll)``, position ``(northing, easting, altitude)`` in absolute UTM: the INS pose is the camera pose, as in
the papers.

- ``"sdk"`` (default, the official protocol): **every** row of ``ins.csv``,
  whatever its ``ins_status``, as the dataset SDK's ``interpolate_ins_poses``
  reads them; position interpolated linearly, rotation by slerp. The papers'
  LOOP and FULL test sets are over all images. A row used must hold finite numbers.
- ``"sdk-good"``: the same over ``INS_SOLUTION_GOOD`` rows only; images in the
  stretches between them are interpolated across short gaps and dropped in long ones.
- ``"release"``: what the AtLoc release computed (``release_ins_poses``): the
  pose of the last GOOD row at or before the image (a zero-order hold), nothing
  dropped, no coverage policy.

Coverage policy of ``sdk`` and ``sdk-good`` (what happens to images the rows used do not bracket):

- **Gaps.** An image inside a gap between consecutive rows used longer than
  ``max_gap_s`` (default 5 s) is dropped; shorter gaps are interpolated
  across. With every row the log is 50 Hz, so only a hole in the log itself
  drops frames; with GOOD rows only, stretches flagged
  ``INS_BAD_GPS_AGREEMENT`` become gaps (what each policy keeps of the real
  LOOP sequences: docs/data.md).
- **Ends.** An image up to ``max_extrapolation_s`` (default 1 s) before the
  first or after the last row used is extrapolated with that row's velocity
  (``velocity_north``, ``velocity_east``, ``-velocity_down``), holding its
  rotation; farther out it is dropped. (Real sequences start or end a little
  outside their INS log, docs/data.md; the SDK divides by zero there.)
- An image exactly at a row's timestamp gets that row's pose.

Dropped frames are counted in ``Sequence.dropped`` and reported by one
warning per sequence. Nothing wraps around or shifts by an index, except
where ``release`` reproduces the release's own wrap (``release_ins_poses``).
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from atloc.data.aliases import PAPER_ALIASES, PAPER_SPLITS, merged_aliases, resolve_sequences
from atloc.data.bayer import demosaic_gbrg
from atloc.data.formats import DatasetFormat, DisplayFrame
from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.data.scene import check_scene_folder, read_text, sequence_dirs, split_lines, wanted_sequences
from atloc.data.undistort import CameraModel
from atloc.errors import DatasetError, first_line
from atloc.data.rigid import euler_zyx_to_matrix, make_pose
from atloc.fileio import atomic_path, default_cache_dir
from atloc.standard_tables import HLOC_OUTDOOR, StandardTables

log = logging.getLogger(__name__)

INS_GOOD = "INS_SOLUTION_GOOD"
#: Which INS rows ``read_ins`` keeps: every row or only GOOD ones.
INS_ROWS: tuple[str, ...] = ("all", "good")
#: The ground truths (module docstring): the SDK's interpolation over every row or over GOOD rows, or the release's.
GROUND_TRUTHS: tuple[str, ...] = ("sdk", "sdk-good", "release")
#: The INS rows each ground truth reads.
ROWS_OF: dict[str, str] = {"sdk": "all", "sdk-good": "good", "release": "good"}
#: Columns of ins.csv the reader uses; the others of the published header are ignored.
INS_COLUMNS: tuple[str, ...] = (
    "timestamp", "ins_status", "northing", "easting", "altitude",
    "velocity_north", "velocity_east", "velocity_down", "roll", "pitch", "yaw",
)
_INS_NUMERIC = tuple(c for c in INS_COLUMNS if c != "ins_status")
SPLIT_FILES = {"train": "train_split.txt", "test": "test_split.txt"}

#: Bumblebee XB3 stereo_narrow_left (the centre camera) at 1280x960, from the SDK's camera models.
DEFAULT_INTRINSICS = Intrinsics(fx=964.828979, fy=964.828979, cx=643.788025, cy=484.407990, width=1280, height=960)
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


# ---------------------------------------------------------------- files


def read_timestamps(path: Path) -> np.ndarray:
    """``stereo.timestamps`` -> (N,) int64 microseconds, validated strictly increasing."""
    text = read_text(path)
    stamps, lines = [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 2:
            raise DatasetError(f"expected '<microseconds> <chunk>', got {len(fields)} fields", path, lineno)
        try:
            stamps.append(int(fields[0]))
            int(fields[1])
        except ValueError:
            raise DatasetError(f"not an integer in {line.strip()[:60]!r}", path, lineno) from None
        lines.append(lineno)
    if not stamps:
        raise DatasetError("no timestamps", path)
    t = np.array(stamps, dtype=np.int64)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = bad[0] + 1
        raise DatasetError(f"timestamps not strictly increasing ({t[i]} after {t[i - 1]})", path, lines[i])
    return t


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


def read_split(path: Path) -> list[tuple[str, int]]:
    """(sequence name, line number) of each entry of a MapNet-style split file."""
    entries = split_lines(path, comments=True)
    for line, lineno in entries:
        if len(line.split()) != 1:
            raise DatasetError(f"expected one sequence name per line, got {line[:60]!r}", path, lineno)
    return entries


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


# ---------------------------------------------------------------- index


def check_ground_truth(ground_truth: str, max_gap_s: float = MAX_GAP_S,
                       max_extrapolation_s: float = MAX_EXTRAPOLATION_S) -> None:
    """DatasetError (one line) for an unknown ground truth, or a coverage option given with ``release``."""
    if ground_truth not in GROUND_TRUTHS:
        raise DatasetError(f"ground truth must be one of {', '.join(GROUND_TRUTHS)}, got {ground_truth!r}")
    if ground_truth == "release":
        given = [f"{name} {value:g}" for name, value, default in (
            ("max_gap_s", max_gap_s, MAX_GAP_S), ("max_extrapolation_s", max_extrapolation_s, MAX_EXTRAPOLATION_S))
            if value != default]
        if given:
            raise DatasetError(f"{', '.join(given)}: the release ground truth has no coverage policy (it holds "
                               f"the last GOOD row and drops no frame); use sdk or sdk-good")


def read_sequence(
    seq_dir: Path,
    require_images: bool = True,
    max_gap_s: float = MAX_GAP_S,
    max_extrapolation_s: float = MAX_EXTRAPOLATION_S,
    ground_truth: str = "sdk",
) -> Sequence:
    """One sequence folder: image timestamps with their ground-truth INS poses (module docstring)."""
    check_ground_truth(ground_truth, max_gap_s, max_extrapolation_s)
    if not seq_dir.is_dir():
        raise DatasetError("sequence folder not found", seq_dir)
    ids, poses, dropped = sequence_poses(seq_dir, ground_truth, max_gap_s, max_extrapolation_s)
    if dropped:
        log.warning(
            "%s: %d of %d frames dropped (outside the INS coverage of ground truth %s: gap > %g s or more than "
            "%g s beyond the rows)", seq_dir.name, dropped, len(ids) + dropped, ground_truth, max_gap_s,
            max_extrapolation_s,
        )
    centre = seq_dir / "stereo" / "centre"
    paths = [centre / f"{ts}.png" for ts in ids]
    if require_images:
        present = set(os.listdir(centre)) if centre.is_dir() else set()  # one listing, not 3000 stats
        for p in paths:
            if p.name not in present:
                raise DatasetError("missing image file", p)
    return Sequence(name=seq_dir.name, frame_ids=ids, image_paths=paths, poses=poses, dropped=dropped)


# ---------------------------------------------------------------- the poses of a sequence, cached

#: The poses cache's format; bump it when what ``sequence_poses`` computes from the same files changes
#: (the key also holds this module's source, so an edit here never reads an older entry).
POSES_VERSION = 1
_SOURCE_DIGEST = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]


def poses_key(seq_dir: Path, ground_truth: str, max_gap_s: float, max_extrapolation_s: float) -> str:
    """What identifies a sequence's kept frames and poses: the ground-truth policy, the format version and this
    module's source, and each file read (``stereo.timestamps``, ``gps/ins.csv``) by path, size, mtime and ctime
    (as the image store's key: a rewrite changes the ctime even where it restores the size and mtime).

    Raises OSError for a file that cannot be stat'ed."""
    h = hashlib.sha256(f"v{POSES_VERSION}|{_SOURCE_DIGEST}|{ground_truth}|{max_gap_s!r}|{max_extrapolation_s!r}\n"
                       .encode())
    for f in (seq_dir / "stereo.timestamps", seq_dir / "gps" / "ins.csv"):
        st = f.stat()
        h.update(f"{f.resolve()}|{st.st_size}|{st.st_mtime_ns}|{st.st_ctime_ns}\n".encode())
    return h.hexdigest()[:24]


def sequence_poses(seq_dir: Path, ground_truth: str = "sdk", max_gap_s: float = MAX_GAP_S,
                   max_extrapolation_s: float = MAX_EXTRAPOLATION_S) -> tuple[np.ndarray, np.ndarray, int]:
    """(kept image timestamps (K,) int64, their poses (K, 4, 4) float64, how many were dropped) of a sequence.

    Computed from its files once, then read from the cache (``<cache>/poses``, keyed by ``poses_key``;
    pandas and scipy are imported only to compute). Bad files raise their DatasetError each time: only a
    result is cached. A cache that cannot be read is recomputed, one that cannot be written is skipped.
    """
    try:
        cached = default_cache_dir() / "poses" / \
            f"{seq_dir.name}-{poses_key(seq_dir, ground_truth, max_gap_s, max_extrapolation_s)}.npz"
    except OSError:  # a missing file: computing says which, in its own words
        cached = None
    if cached is not None and cached.is_file():
        try:
            with np.load(cached) as z:
                return z["ids"], z["poses"], int(z["dropped"])
        except (OSError, ValueError, KeyError) as exc:
            log.debug("%s: unreadable (%s), recomputed", cached, first_line(exc))
    ids, poses, dropped = compute_sequence_poses(seq_dir, ground_truth, max_gap_s, max_extrapolation_s)
    if cached is not None:
        try:
            with atomic_path(cached) as tmp:
                np.savez(tmp, ids=ids, poses=poses, dropped=dropped)
        except OSError as exc:
            log.debug("%s: not cached (%s)", cached, first_line(exc))
    return ids, poses, dropped


def compute_sequence_poses(seq_dir: Path, ground_truth: str = "sdk", max_gap_s: float = MAX_GAP_S,
                           max_extrapolation_s: float = MAX_EXTRAPOLATION_S) -> tuple[np.ndarray, np.ndarray, int]:
    """``sequence_poses`` from the files (module docstring), without the cache."""
    stamps = read_timestamps(seq_dir / "stereo.timestamps")
    ins = read_ins(seq_dir / "gps" / "ins.csv", ROWS_OF[ground_truth])
    if ground_truth == "release":
        poses, keep = release_ins_poses(ins, stamps), np.ones(len(stamps), dtype=bool)
    else:
        poses, keep = interpolate_ins(ins, stamps, max_gap_s, max_extrapolation_s)
    dropped = int((~keep).sum())
    if dropped == len(stamps):
        raise DatasetError(
            f"no image timestamp lies within the INS coverage ({ins.timestamps[0]}..{ins.timestamps[-1]}, "
            f"ground truth {ground_truth})",
            seq_dir / "stereo.timestamps",
        )
    return stamps[keep], poses[keep], dropped


def read_robotcar(
    root: Path,
    scene: str,
    split: str = "train",
    sequences: list[str] | None = None,
    require_images: bool = True,
    max_gap_s: float = MAX_GAP_S,
    max_extrapolation_s: float = MAX_EXTRAPOLATION_S,
    ground_truth: str = "sdk",
) -> DatasetIndex:
    """Index of one split (or of the named ``sequences``) of a RobotCar scene.

    Args:
        root: the folder holding the scene folders.
        scene: scene folder name (``loop``, ``full`` or a generated scene).
        split: ``train`` or ``test``.
        sequences: folder names or aliases (LOOP1, ...) to read instead of the split.
        require_images: check that every kept frame's PNG exists.
        max_gap_s, max_extrapolation_s: the coverage policy of ``sdk`` and ``sdk-good`` (module docstring);
            ``release`` has none, and refuses other values than the defaults.
        ground_truth: ``"sdk"`` (every INS row, the SDK's protocol), ``"sdk-good"`` (INS_SOLUTION_GOOD rows
            only) or ``"release"`` (what the AtLoc release computed), module docstring.

    Returns:
        A ``DatasetIndex`` whose frame ids are the image timestamps (int64 us).
    """
    root = Path(root)
    check_ground_truth(ground_truth, max_gap_s, max_extrapolation_s)
    scene_dir, meta = check_scene_folder(root, scene, split, "robotcar")
    declared = dict(meta.aliases) if meta else {}
    paper = PAPER_SPLITS[scene][split] if scene in PAPER_SPLITS else None
    wanted = wanted_sequences(sequences, scene_dir / SPLIT_FILES[split], read_split, paper,
                              f"{scene!r} has no paper split")
    folders = resolve_sequences([w[0] for w in wanted], declared)
    seqs = [read_sequence(d, require_images, max_gap_s, max_extrapolation_s, ground_truth)
            for d in sequence_dirs(scene_dir, wanted, folders,
                                   named_missing="split names sequence {shown}, which does not exist in {scene_dir}",
                                   missing="sequence {shown} not found")]
    return DatasetIndex(
        kind="robotcar", root=root, scene=scene, split=split, sequences=seqs,
        intrinsics=meta.intrinsics_or(DEFAULT_INTRINSICS) if meta else DEFAULT_INTRINSICS,
        aliases=merged_aliases(declared), metadata=asdict(meta) if meta else {},
    )


def load_image(path: Path) -> np.ndarray:
    """A centre-camera PNG (raw Bayer GBRG) as (H, W, 3) uint8 RGB.

    16-bit PNGs are demosaiced at 16 bits, then scaled to 8 (65535 -> 255).
    """
    rgb = demosaic_gbrg(read_bayer(path))
    if rgb.dtype == np.uint16:
        rgb = np.round(rgb / 257.0).astype(np.uint8)
    return rgb


def read_bayer(path: Path) -> np.ndarray:
    """A centre-camera PNG's raw mosaic, (H, W) uint8 or uint16; DatasetError naming the file otherwise."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError("image file not found", path)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise DatasetError("cannot decode image", path)
    if raw.ndim != 2:
        raise DatasetError(f"expected a single-channel Bayer image, got shape {raw.shape}", path)
    if raw.dtype not in (np.uint8, np.uint16):
        raise DatasetError(f"unsupported pixel type {raw.dtype}", path)
    return raw


class RobotCarImageLoader:
    """``load_image``, then undistortion with the SDK's camera model when one is given.

    ``cache_name`` names what the pixels depend on, for the image store's key:
    the loader, and the look-up table's content hash when undistorting.
    """

    def __init__(self, camera: CameraModel | None = None):
        self.camera = camera

    @property
    def cache_name(self) -> str:
        base = f"{load_image.__module__}.{load_image.__qualname__}"
        return base if self.camera is None else f"{base}+undistort:{self.camera.name}:{self.camera.digest}"

    def __call__(self, path: Path) -> np.ndarray:
        rgb = load_image(path)
        if self.camera is None:
            return rgb
        try:
            return self.camera.undistort(rgb)
        except DatasetError as exc:
            raise DatasetError(f"{exc} (image {path})") from None


# ---------------------------------------------------------------- the format


def robotcar_image_loader(camera_models: Path | None = None, preprocess: str = "atloc"):
    """The image loader of a RobotCar scene: ``load_image``, undistorted with the SDK's ``models/`` folder
    ``camera_models`` when given (``atloc.data.undistort``); ``preprocess`` ``release``: demosaiced and cast as
    the original release prepared them (``atloc.data.release.ReleaseRobotCarLoader``)."""
    camera = CameraModel.read(camera_models) if camera_models is not None else None
    if preprocess == "release":
        from atloc.data.release import ReleaseRobotCarLoader

        return ReleaseRobotCarLoader(camera)
    return RobotCarImageLoader(camera)


def looks_like_scene(path: Path) -> bool:
    """A RobotCar scene folder: a split file, or a sequence folder with ``stereo.timestamps`` inside."""
    return (path / SPLIT_FILES["train"]).is_file() or any(path.glob("*/stereo.timestamps"))


def is_sequence_folder(path: Path) -> bool:
    """A RobotCar sequence folder holds ``stereo.timestamps``."""
    return (path / "stereo.timestamps").is_file()


#: North-east-down -> east-north-up, a proper rotation (det +1): the display world of RobotCar poses.
NED_TO_ENU = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
#: (northing, easting, altitude) -> (east, north, up): a swap, det -1 (the stored triple is left-handed).
NEA_TO_ENU = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
#: Columns: the optical x (right), y (down), z (forward) axes in body coordinates (x forward, y right, z down).
OPTICAL_TO_BODY = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))

ROBOTCAR = DatasetFormat(
    name="robotcar", title="Oxford RobotCar", read=read_robotcar, image_loader=robotcar_image_loader,
    looks_like_scene=looks_like_scene, is_sequence_folder=is_sequence_folder, paper_aliases=PAPER_ALIASES,
    frame_id_name="timestamp", frame_ids_are_timestamps=True, normalises_translation=True, jitter_default=True,
    ground_truths=GROUND_TRUTHS, undistorts=True, ships_split_files=False,
    display=DisplayFrame(rotation=NED_TO_ENU, position=NEA_TO_ENU, camera=OPTICAL_TO_BODY, up=(0.0, 0.0, 1.0),
                         origin_at_first=True, top_view=(1, 0, "easting (m)", "northing (m)"),
                         axis_names=("east", "north", "up")),
    tables=StandardTables(HLOC_OUTDOOR, "AtLoc (AAAI 2020) Table 2, Oxford RobotCar: mean and median errors per route",
                          ("mean", "median"), {"loop": "LOOP", "full": "FULL"}),
)
FORMAT = ROBOTCAR
