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
``atloc_dataset.json`` declares intrinsics and aliases (LOOP1, ...); other scenes get the centre camera's
(``atloc.data.robotcar_camera``).

What the reader puts together:

- the ground truth of each image (``ground_truth``: ``sdk``, ``sdk-good`` or ``release``) and the coverage policy
  that drops frames: ``atloc.data.robotcar_poses``, over the INS log of ``atloc.data.robotcar_ins`` (the
  release's poses: ``atloc.data.robotcar_release_poses``); dropped frames are counted in ``Sequence.dropped`` and
  reported by one warning per sequence;
- the images: ``atloc.data.robotcar_images``;
- the format (``ROBOTCAR``): how its scenes are recognised and its poses drawn.
"""

from __future__ import annotations

import logging
import os
from dataclasses import asdict
from pathlib import Path

from atloc.data.aliases import PAPER_ALIASES, PAPER_SPLITS, merged_aliases, resolve_sequences
from atloc.data.formats import DatasetFormat, DisplayFrame
from atloc.data.index import DatasetIndex, Sequence
from atloc.data.robotcar_camera import CENTRE_INTRINSICS, OPTICAL_TO_BODY
from atloc.data.robotcar_images import IMAGE_FOLDER, robotcar_image_loader
from atloc.data.robotcar_ins import MAX_EXTRAPOLATION_S, MAX_GAP_S
from atloc.data.robotcar_poses import GROUND_TRUTHS, TIMESTAMPS_FILE, check_ground_truth, sequence_poses
from atloc.data.scene import check_scene_folder, sequence_dirs, split_lines, wanted_sequences
from atloc.errors import DatasetError
from atloc.standard_tables import HLOC_OUTDOOR, StandardTables

log = logging.getLogger(__name__)

SPLIT_FILES = {"train": "train_split.txt", "test": "test_split.txt"}


def read_split(path: Path) -> list[tuple[str, int]]:
    """(sequence name, line number) of each entry of a MapNet-style split file."""
    entries = split_lines(path, comments=True)
    for line, lineno in entries:
        if len(line.split()) != 1:
            raise DatasetError(f"expected one sequence name per line, got {line[:60]!r}", path, lineno)
    return entries


def read_sequence(
    seq_dir: Path,
    require_images: bool = True,
    max_gap_s: float = MAX_GAP_S,
    max_extrapolation_s: float = MAX_EXTRAPOLATION_S,
    ground_truth: str = "sdk",
) -> Sequence:
    """One sequence folder: image timestamps with their ground-truth INS poses (``atloc.data.robotcar_poses``)."""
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
    centre = seq_dir / IMAGE_FOLDER
    paths = [centre / f"{ts}.png" for ts in ids]
    if require_images:
        present = set(os.listdir(centre)) if centre.is_dir() else set()  # one listing, not 3000 stats
        for p in paths:
            if p.name not in present:
                raise DatasetError("missing image file", p)
    return Sequence(name=seq_dir.name, frame_ids=ids, image_paths=paths, poses=poses, dropped=dropped)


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
        max_gap_s, max_extrapolation_s: the coverage policy of ``sdk`` and ``sdk-good``
            (``atloc.data.robotcar_ins``); ``release`` has none, and refuses other values than the defaults.
        ground_truth: ``"sdk"`` (every INS row, the SDK's protocol), ``"sdk-good"`` (INS_SOLUTION_GOOD rows
            only) or ``"release"`` (what the AtLoc release computed), ``atloc.data.robotcar_poses``.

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
        intrinsics=meta.intrinsics_or(CENTRE_INTRINSICS) if meta else CENTRE_INTRINSICS,
        aliases=merged_aliases(declared), metadata=asdict(meta) if meta else {},
    )


# ---------------------------------------------------------------- the format


def looks_like_scene(path: Path) -> bool:
    """A RobotCar scene folder: a split file, or a sequence folder with ``stereo.timestamps`` inside."""
    return (path / SPLIT_FILES["train"]).is_file() or any(path.glob(f"*/{TIMESTAMPS_FILE}"))


def is_sequence_folder(path: Path) -> bool:
    """A RobotCar sequence folder holds ``stereo.timestamps``."""
    return (path / TIMESTAMPS_FILE).is_file()


#: North-east-down -> east-north-up, a proper rotation (det +1): the display world of RobotCar poses.
NED_TO_ENU = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
#: (northing, easting, altitude) -> (east, north, up): a swap, det -1 (the stored triple is left-handed).
NEA_TO_ENU = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))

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
