"""The ground-truth poses of a RobotCar sequence's images, computed from its files once and then cached
(docs/data.md; ``GROUND_TRUTHS``). Image ``i`` gets a pose at its own timestamp (no one-frame lag,
docs/design.md §9), in the INS log's convention (``atloc.data.robotcar_ins``: the INS pose is the camera pose).

- ``"sdk"`` (default, the official protocol): **every** row of ``ins.csv``,
  whatever its ``ins_status``, as the dataset SDK's ``interpolate_ins_poses``
  reads them; position interpolated linearly, rotation by slerp, under the coverage policy of
  ``atloc.data.robotcar_ins``. The papers' LOOP and FULL test sets are over all images.
- ``"sdk-good"``: the same over ``INS_SOLUTION_GOOD`` rows only; images in the
  stretches between them are interpolated across short gaps and dropped in long ones.
- ``"release"``: what the AtLoc release computed (``atloc.data.robotcar_release_poses``): the
  pose of the last GOOD row at or before the image (a zero-order hold), nothing
  dropped, no coverage policy.

Dropped frames are counted (the reader reports them by one warning per sequence). Nothing wraps around or
shifts by an index, except where ``release`` reproduces the release's own wrap.

The cache (``sequence_poses``, ``<cache>/poses``) is keyed by ``poses_key``: the policy, ``POSES_VERSION``, the
source of every module that computes the poses (``POSES_SOURCES``) and the files read.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np

from atloc.data import rigid, robotcar_ins, robotcar_release_poses
from atloc.data.robotcar_ins import INS_FILE, MAX_EXTRAPOLATION_S, MAX_GAP_S, interpolate_ins, read_ins
from atloc.data.robotcar_release_poses import release_ins_poses
from atloc.data.scene import read_text
from atloc.errors import DatasetError, first_line
from atloc.fileio import atomic_path, default_cache_dir

log = logging.getLogger(__name__)

#: Where a sequence folder lists its image timestamps, one ``<microseconds> <chunk>`` a line.
TIMESTAMPS_FILE = "stereo.timestamps"
#: The ground truths (module docstring): the SDK's interpolation over every row or over GOOD rows, or the release's.
GROUND_TRUTHS: tuple[str, ...] = ("sdk", "sdk-good", "release")
#: The INS rows each ground truth reads.
ROWS_OF: dict[str, str] = {"sdk": "all", "sdk-good": "good", "release": "good"}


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


# ---------------------------------------------------------------- the poses of a sequence, cached

#: The poses cache's format; bump it when what ``sequence_poses`` computes from the same files changes
#: (the key also holds the source of the modules that compute them, so an edit there never reads an older entry).
POSES_VERSION = 1


def source_digest(paths: tuple[Path, ...]) -> str:
    """The first 16 hex digits of the SHA-256 over the bytes of ``paths``, in order."""
    h = hashlib.sha256()
    for path in paths:
        h.update(Path(path).read_bytes())
    return h.hexdigest()[:16]


#: The modules whose code computes a sequence's poses: this one (the policies), the INS log's reading and
#: interpolation, the release's poses, and the rotation and pose conventions.
POSES_SOURCES: tuple[Path, ...] = (Path(__file__),) + tuple(
    Path(module.__file__) for module in (robotcar_ins, robotcar_release_poses, rigid))
_SOURCE_DIGEST = source_digest(POSES_SOURCES)


def poses_key(seq_dir: Path, ground_truth: str, max_gap_s: float, max_extrapolation_s: float) -> str:
    """What identifies a sequence's kept frames and poses: the ground-truth policy, the format version and the
    source of ``POSES_SOURCES``, and each file read (``stereo.timestamps``, ``gps/ins.csv``) by path, size, mtime
    and ctime (as the image store's key: a rewrite changes the ctime even where it restores the size and mtime).

    Raises OSError for a file that cannot be stat'ed."""
    h = hashlib.sha256(f"v{POSES_VERSION}|{_SOURCE_DIGEST}|{ground_truth}|{max_gap_s!r}|{max_extrapolation_s!r}\n"
                       .encode())
    for f in (seq_dir / TIMESTAMPS_FILE, seq_dir / INS_FILE):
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
    stamps = read_timestamps(seq_dir / TIMESTAMPS_FILE)
    ins = read_ins(seq_dir / INS_FILE, ROWS_OF[ground_truth])
    if ground_truth == "release":
        poses, keep = release_ins_poses(ins, stamps), np.ones(len(stamps), dtype=bool)
    else:
        poses, keep = interpolate_ins(ins, stamps, max_gap_s, max_extrapolation_s)
    dropped = int((~keep).sum())
    if dropped == len(stamps):
        raise DatasetError(
            f"no image timestamp lies within the INS coverage ({ins.timestamps[0]}..{ins.timestamps[-1]}, "
            f"ground truth {ground_truth})",
            seq_dir / TIMESTAMPS_FILE,
        )
    return stamps[keep], poses[keep], dropped
