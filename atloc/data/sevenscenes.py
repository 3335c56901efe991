"""Reader for Microsoft 7-Scenes in its on-disk format (docs/design.md §4).

Layout::

    <root>/<scene>/TrainSplit.txt, TestSplit.txt   lines "sequence1" -> folder seq-01
    <root>/<scene>/seq-01/frame-000000.pose.txt    4x4 camera-to-world, whitespace text, metres
    <root>/<scene>/seq-01/frame-000000.color.png   640x480 RGB
    <root>/<scene>/atloc_dataset.json              only in generated datasets

When a split file is absent the official split (``SEVENSCENES_SPLITS``) is
used for the seven published scenes. ``ground_truth`` (``GROUND_TRUTHS``) picks the poses: ``dataset``, the
``frame-*.pose.txt`` files, or one of Brachmann et al.'s pseudo ground truths (``dslam``, ``sfm``) read from
the folder ``pseudo_gt`` names (``atloc.data.pseudo_gt``). The pose files carry no RGB intrinsics:
the principal point is the image centre and the focal length a parameter
(525 px at 640x480 in the relocalisation literature), unless the scene's
``atloc_dataset.json`` declares intrinsics.

Everything is validated while the index is built, so a bad dataset fails at
once with a one-line ``DatasetError`` naming the file and line.
"""

from __future__ import annotations

import re
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from atloc.data.aliases import SEVENSCENES_SPLITS, resolve_sequences
from atloc.data.formats import DatasetFormat, plain_image_loader
from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.data.pseudo_gt import PSEUDO_GROUND_TRUTHS, check_sequences_exist, read_pseudo_gt, with_pseudo_gt
from atloc.data.scene import check_scene_folder, read_image, read_text, sequence_dirs, split_lines, wanted_sequences
from atloc.errors import DatasetError
from atloc.data.rigid import rotation_deviation
from atloc.standard_tables import SEVEN_SCENES_5CM_5DEG, StandardTables

SPLIT_FILES = {"train": "TrainSplit.txt", "test": "TestSplit.txt"}
#: The poses a scene is read with: its own pose files (the default), or a pseudo ground truth from ``pseudo_gt``.
GROUND_TRUTHS: tuple[str, ...] = ("dataset", *PSEUDO_GROUND_TRUTHS)
ROTATION_ATOL = 1e-3

_SPLIT_LINE = re.compile(r"^sequence(\d+)$", re.IGNORECASE)
# "seq-03", "seq3", "sequence3" or a bare "3" all name folder seq-03
_SEQ_NAME = re.compile(r"^(?:sequence|seq-?)?(\d+)$", re.IGNORECASE)
_POSE_FILE = re.compile(r"^frame-(\d+)\.pose\.txt$")
_COLOR_FILE = re.compile(r"^frame-(\d+)\.color\.png$")


def default_intrinsics(focal: float = 525.0) -> Intrinsics:
    """Kinect RGB camera at 640x480, principal point at the centre."""
    return Intrinsics(fx=focal, fy=focal, cx=320.0, cy=240.0, width=640, height=480)


def sequence_folder(name: str) -> str:
    """``"3"``, ``"sequence3"``, ``"seq3"`` -> ``"seq-03"``; other names unchanged."""
    m = _SEQ_NAME.match(name.strip())
    return f"seq-{int(m.group(1)):02d}" if m else name.strip()


def read_split_file(path: Path) -> list[tuple[str, int]]:
    """(folder, line number) for each ``sequenceN`` line; blank lines skipped."""
    out = []
    for line, lineno in split_lines(path):
        m = _SPLIT_LINE.match(line)
        if not m:
            raise DatasetError(f"expected a line like 'sequence1', got {line[:60]!r}", path, lineno)
        out.append((f"seq-{int(m.group(1)):02d}", lineno))
    return out


def read_pose_file(path: Path) -> np.ndarray:
    """One ``frame-*.pose.txt``: (4, 4) float64 camera-to-world, validated."""
    T = _parse_pose_file(path)
    check_poses(T[None], [path])
    return T


def check_poses(T: np.ndarray, paths: list[Path]) -> None:
    """Raise ``DatasetError`` naming the first file whose pose is not rigid. ``T``: (N, 4, 4)."""
    finite = np.isfinite(T).all(axis=(1, 2))
    for i in np.flatnonzero(~finite)[:1]:
        raise DatasetError("NaN or inf in the pose", paths[i])
    last = np.abs(T[:, 3] - [0, 0, 0, 1]).max(axis=1) > ROTATION_ATOL
    for i in np.flatnonzero(last)[:1]:
        raise DatasetError(f"last row is {T[i, 3].tolist()}, not [0, 0, 0, 1]", paths[i])
    dev, det = rotation_deviation(T[:, :3, :3])  # batched: one call for the whole sequence
    for i in np.flatnonzero(det < 0)[:1]:
        raise DatasetError(f"rotation has determinant {det[i]:.4f} (a reflection)", paths[i])
    bad = (dev > ROTATION_ATOL) | (np.abs(det - 1) > ROTATION_ATOL)
    for i in np.flatnonzero(bad)[:1]:
        raise DatasetError(f"rotation is not orthonormal (max |R^T R - I| = {dev[i]:.2g}, det {det[i]:.4f})", paths[i])


def _parse_pose_file(path: Path) -> np.ndarray:
    text = read_text(path)
    rows = [r.split() for r in text.splitlines() if r.strip()]
    if len(rows) != 4:
        raise DatasetError(f"expected 4 rows of a 4x4 matrix, got {len(rows)}", path)
    for i, r in enumerate(rows):
        if len(r) != 4:
            raise DatasetError(f"expected 4 numbers, got {len(r)}", path, _line_of(text, i))
    try:
        return np.array(rows, dtype=np.float64)
    except ValueError:
        bad = next(i for i, r in enumerate(rows) if not _all_float(r))
        raise DatasetError("not a number in the pose matrix", path, _line_of(text, bad)) from None


def read_sequence(seq_dir: Path, require_images: bool = True, read_poses: bool = True) -> Sequence:
    """All frames of one ``seq-NN`` folder, sorted by frame number (``read_poses`` False: the pose files name
    the frames, their poses are left NaN for another ground truth to fill)."""
    if not seq_dir.is_dir():
        raise DatasetError("sequence folder not found", seq_dir)
    poses: dict[int, Path] = {}
    colors: dict[int, Path] = {}
    for p in seq_dir.iterdir():
        if m := _POSE_FILE.match(p.name):
            poses[int(m.group(1))] = p
        elif m := _COLOR_FILE.match(p.name):
            colors[int(m.group(1))] = p
    orphans = sorted(set(colors) - set(poses))
    if orphans:
        raise DatasetError("missing pose file for an existing colour image", seq_dir / f"frame-{orphans[0]:06d}.pose.txt")
    if not poses:
        raise DatasetError("no frame-*.pose.txt files in the sequence folder", seq_dir)
    ids = np.array(sorted(poses), dtype=np.int64)
    image_paths = [colors.get(n, seq_dir / f"frame-{n:06d}.color.png") for n in ids]
    if require_images:
        for n, img in zip(ids, image_paths):
            if n not in colors:
                raise DatasetError("missing colour image", img)
    pose_paths = [poses[n] for n in ids]
    if not read_poses:
        return Sequence(name=seq_dir.name, frame_ids=ids, image_paths=image_paths,
                        poses=np.full((len(ids), 4, 4), np.nan))
    T = np.stack([_parse_pose_file(p) for p in pose_paths])
    check_poses(T, pose_paths)
    return Sequence(name=seq_dir.name, frame_ids=ids, image_paths=image_paths, poses=T)


def read_sevenscenes(
    root: Path,
    scene: str,
    split: str = "train",
    sequences: list[str] | None = None,
    require_images: bool = True,
    focal: float = 525.0,
    ground_truth: str = "dataset",
    pseudo_gt: Path | None = None,
) -> DatasetIndex:
    """Index of one split (or of the named ``sequences``) of a 7-Scenes scene.

    Args:
        root: the folder holding the scene folders.
        scene: scene folder name (``chess``).
        split: ``train`` or ``test``; which split file to read.
        sequences: folder names (``seq-03``), numbers or aliases to read
            instead of the split file.
        require_images: check that every frame's colour image exists.
        focal: focal length in pixels at 640x480 when the scene declares no
            intrinsics.
        ground_truth: ``dataset`` (the ``frame-*.pose.txt`` files) or a pseudo ground truth, ``dslam`` or
            ``sfm``, read from ``pseudo_gt``: frames it does not list are dropped (counted, warned once per
            sequence).
        pseudo_gt: the folder holding ``<scene>_train.txt`` and ``<scene>_test.txt`` (the repository's
            ``pgt/<ground_truth>/7scenes``).

    Returns:
        A ``DatasetIndex`` whose frame ids are the frame numbers.
    """
    root = Path(root)
    if ground_truth not in GROUND_TRUTHS:
        raise DatasetError(f"ground truth must be one of {', '.join(GROUND_TRUTHS)}, got {ground_truth!r}")
    if (ground_truth in PSEUDO_GROUND_TRUTHS) != (pseudo_gt is not None):
        raise DatasetError(f"ground truth {ground_truth} needs the folder of its files (--pseudo-gt)"
                           if pseudo_gt is None else f"--pseudo-gt {pseudo_gt}: applies to ground truth dslam or sfm, "
                           f"not {ground_truth}")
    scene_dir, meta = check_scene_folder(root, scene, split, "7scenes")
    pgt = read_pseudo_gt(pseudo_gt, scene, ground_truth) if pseudo_gt is not None else None
    aliases = dict(meta.aliases) if meta else {}
    # aliases and numbers given as --seq become folder names here; split files and published splits name folders
    named = [sequence_folder(n) for n in resolve_sequences(sequences, aliases, paper={})] if sequences else None
    published = ([f"seq-{n:02d}" for n in SEVENSCENES_SPLITS[scene][split]] if scene in SEVENSCENES_SPLITS
                 else None)
    wanted = wanted_sequences(named, scene_dir / SPLIT_FILES[split], read_split_file, published,
                              f"{scene!r} is not a published 7-Scenes scene")
    seqs = [read_sequence(d, require_images, read_poses=pgt is None)
            for d in sequence_dirs(scene_dir, wanted, [w[0] for w in wanted],
                                   named_missing="split names sequence folder {shown}, which does not exist",
                                   missing="sequence folder not found")]
    if pgt is not None:
        check_sequences_exist(pgt, scene_dir)
        rows = pgt.rows()
        seqs = [with_pseudo_gt(s, pgt, rows) for s in seqs]
    intrinsics = meta.intrinsics_or(default_intrinsics(focal)) if meta else default_intrinsics(focal)
    return DatasetIndex(
        kind="7scenes", root=root, scene=scene, split=split, sequences=seqs, intrinsics=intrinsics,
        aliases=aliases, metadata=asdict(meta) if meta else {},
    )


def load_image(path: Path) -> np.ndarray:
    """A colour image as (H, W, 3) uint8 RGB."""
    return cv2.cvtColor(read_image(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


# ---------------------------------------------------------------- helpers


def _all_float(fields: list[str]) -> bool:
    try:
        [float(f) for f in fields]
    except ValueError:
        return False
    return True


def _line_of(text: str, row: int) -> int:
    """1-based line number of the ``row``-th non-blank line."""
    seen = -1
    for lineno, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            seen += 1
            if seen == row:
                return lineno
    return row + 1


# ---------------------------------------------------------------- the format


def looks_like_scene(path: Path) -> bool:
    """A 7-Scenes scene folder: a split file, or a ``seq-*`` folder."""
    return any((path / name).is_file() for name in SPLIT_FILES.values()) or any(path.glob("seq-*/"))


def is_sequence_folder(path: Path) -> bool:
    """A 7-Scenes sequence folder holds ``frame-*.pose.txt`` files."""
    return any(path.glob("frame-*.pose.txt"))


#: Poses are the optical camera's in the scene's own right-handed world: shown as they are (``DisplayFrame()``).
SEVEN_SCENES = DatasetFormat(
    name="7scenes", title="7-Scenes", read=read_sevenscenes, image_loader=plain_image_loader(load_image, "7-Scenes"),
    looks_like_scene=looks_like_scene, is_sequence_folder=is_sequence_folder, ground_truths=GROUND_TRUTHS,
    # the names and order of the AtLoc paper's Table 1 (redkitchen is its Kitchen)
    tables=StandardTables(
        SEVEN_SCENES_5CM_5DEG, "AtLoc (AAAI 2020) Table 1, 7-Scenes: median errors per scene", ("median",),
        {"chess": "Chess", "fire": "Fire", "heads": "Heads", "office": "Office", "pumpkin": "Pumpkin",
         "redkitchen": "Kitchen", "stairs": "Stairs"}),
)
FORMAT = SEVEN_SCENES
