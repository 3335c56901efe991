"""One entry point for the dataset readers: ``open_index(kind, root, scene, ...)``, and what a scene holds.

``scene_aliases``, ``sequence_folders`` and ``sequence_names`` answer "which
sequences are there, and by which names" the way the readers resolve them, for
everything that lists or looks up sequences (the explain layer, the viewers,
the app), so none of them keeps its own rule.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from atloc.data.aliases import alias_of, merged_aliases
from atloc.data.formats import EMBEDDED_FORMAT, dataset_format
from atloc.data.index import METADATA_FILE, DatasetIndex, DatasetMetadata
from atloc.errors import AtLocError, DatasetError


def looks_like_scene(kind: str, path: Path) -> bool:
    """Whether ``path`` is itself a scene folder of dataset ``kind``."""
    path = Path(path)
    if not path.is_dir():
        return False
    if (path / METADATA_FILE).is_file():
        return True
    return dataset_format(kind).looks_like_scene(path)


def choose_scene(kind: str, root: Path, scene: str | None) -> tuple[Path, str]:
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
    """Read one split of one scene with the reader of format ``kind`` (``atloc.data.formats``).

    ``options`` go to the reader (``DatasetFormat.options``): ``focal``, ``ground_truth``, ``pseudo_gt`` for
    7-Scenes; ``max_gap_s``, ``max_extrapolation_s``, ``ground_truth`` for RobotCar; ``max_distance_m``,
    ``focal`` for Cambridge Landmarks.
    """
    fmt = dataset_format(kind)
    root, scene = choose_scene(kind, root, scene)
    return fmt.read(root, scene, split, sequences, require_images, **options)


def ground_truth_choices(kind: str | None) -> tuple[str, ...]:
    """The ground truths the reader of ``kind`` reads (``--ground-truth``; ``DatasetFormat.ground_truths``), its
    default first; ``None``: the embedded street scene's format, RobotCar."""
    return dataset_format(kind if kind is not None else EMBEDDED_FORMAT).ground_truths


def scene_aliases(kind: str, scene_dir: Path) -> dict[str, str]:
    """The alias table (alias -> folder) the reader of ``kind`` applies in ``scene_dir``.

    The scene's own aliases (``atloc_dataset.json``) over the papers' of its format (RobotCar's LOOP1, ...;
    ``DatasetFormat.paper_aliases``). A damaged metadata file raises its one-line DatasetError.
    """
    meta = DatasetMetadata.read(scene_dir)
    declared = dict(meta.aliases) if meta else {}
    return merged_aliases(declared, dataset_format(kind).paper_aliases)


def is_sequence_folder(kind: str, path: Path) -> bool:
    """Whether ``path`` is a sequence folder of ``kind`` (``DatasetFormat.is_sequence_folder``: RobotCar's holds
    ``stereo.timestamps``, 7-Scenes' poses, Cambridge Landmarks' images)."""
    path = Path(path)
    if not path.is_dir() or path.name.startswith((".", "_")):
        return False
    return dataset_format(kind).is_sequence_folder(path)


def sequence_folders(kind: str, scene_dir: Path) -> list[str]:
    """The sequence folders of a scene on disk, sorted."""
    return sorted(p.name for p in Path(scene_dir).iterdir() if is_sequence_folder(kind, p))


def sequence_names(kind: str, scene_dir: Path) -> list[str]:
    """Every name a user may give for a sequence of the scene: the aliases of its folders, then the folders."""
    folders = sequence_folders(kind, scene_dir)
    aliases = scene_aliases(kind, scene_dir)
    return [a for f in folders if (a := alias_of(f, aliases))] + folders


def unknown_sequence(kind: str, scene_dir: Path, seq: str) -> AtLocError:
    """The one-line error for a sequence name the scene does not hold, listing the names it does."""
    there = ", ".join(sequence_names(kind, scene_dir)) or "none"
    return AtLocError(f"sequence {seq!r} is not in {scene_dir}: sequences there: {there}")


def _subdirs(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith((".", "_")))
