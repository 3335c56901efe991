"""One entry point for the dataset readers: ``open_index(kind, root, scene, ...)``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from atloc.data.index import DATASET_KINDS, METADATA_FILE, DatasetIndex
from atloc.errors import DatasetError


def looks_like_scene(kind: str, path: Path) -> bool:
    """Whether ``path`` is itself a scene folder of dataset ``kind``."""
    path = Path(path)
    if not path.is_dir():
        return False
    if (path / METADATA_FILE).is_file():
        return True
    if kind == "7scenes":
        return (path / "TrainSplit.txt").is_file() or (path / "TestSplit.txt").is_file() or any(path.glob("seq-*/"))
    return (path / "train_split.txt").is_file() or any(path.glob("*/stereo.timestamps"))


def find_scene(kind: str, root: Path, scene: str | None) -> tuple[Path, str]:
    """(root, scene) to read: ``scene`` as given, else the only scene folder under ``root``.

    ``root`` may also be a scene folder itself (``.../robotcar/loop``).
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError("dataset root is not a directory", root)
    if scene is not None:
        if not (root / scene).is_dir():
            here = ", ".join(_subdirs(root)) or "none"
            raise DatasetError(f"scene folder not found (scenes here: {here})", root / scene)
        return root, scene
    if looks_like_scene(kind, root) and not any(looks_like_scene(kind, root / d) for d in _subdirs(root)):
        return root.parent, root.name
    found = _subdirs(root)
    if len(found) == 1:
        return root, found[0]
    listing = ", ".join(found) if found else "none"
    raise DatasetError(f"give a scene (scene folders found: {listing})", root)


def open_index(
    kind: str,
    root: Path,
    scene: str | None,
    split: str = "train",
    sequences: list[str] | None = None,
    require_images: bool = True,
    **options: Any,
) -> DatasetIndex:
    """Read one split of one scene with the reader for ``kind`` (``7scenes`` or ``robotcar``).

    ``options`` go to the reader: ``focal`` for 7-Scenes; ``max_gap_s``,
    ``max_extrapolation_s``, ``ins_rows`` for RobotCar.
    """
    if kind not in DATASET_KINDS:
        raise DatasetError(f"unknown dataset kind {kind!r}; valid kinds: {', '.join(DATASET_KINDS)}")
    root, scene = find_scene(kind, root, scene)
    if kind == "7scenes":
        from atloc.data.sevenscenes import read_sevenscenes

        return read_sevenscenes(root, scene, split, sequences, require_images, **options)
    from atloc.data.robotcar import read_robotcar

    return read_robotcar(root, scene, split, sequences, require_images, **options)


def _subdirs(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith((".", "_")))
