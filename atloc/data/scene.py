"""What the dataset readers share: opening a scene folder and choosing its sequences.

A reader (``robotcar``, ``sevenscenes``) opens a scene the same way:

1. ``check_scene_folder``: the split is valid, the scene folder exists, its
   ``atloc_dataset.json`` (if any) declares the reader's format;
2. ``wanted_sequences``: the sequences named by ``--seq``, else by the split
   file, else by the published split, each with where it was named;
3. ``sequence_dirs``: each folder exactly once, a missing one blamed on the
   split file line that names it (or on the folder itself).

Only the names, the split-file syntax and the wording of the messages are
the reader's own.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

from atloc.data.aliases import SPLITS
from atloc.data.index import METADATA_FILE, DatasetMetadata
from atloc.errors import DatasetError, NoSuchSequence

#: A sequence to read and where it was named: (name, split file, line), or (name, None, None) for
#: a name from ``--seq`` or a published split.
Wanted = tuple[str, Path | None, int | None]


def read_text(path: Path) -> str:
    """The text of a file; ``DatasetError`` naming it when it is missing or unreadable."""
    if not path.is_file():
        raise DatasetError("file not found", path)
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read ({type(exc).__name__})", path) from None


def read_image(path: Path, flags: int) -> np.ndarray:
    """``cv2.imread(path, flags)``; ``DatasetError`` naming the file when it is missing or does not decode."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError("image file not found", path)
    image = cv2.imread(str(path), flags)
    if image is None:
        raise DatasetError("cannot decode image", path)
    return image


def check_scene_folder(root: Path, scene: str, split: str, kind: str) -> tuple[Path, DatasetMetadata | None]:
    """The scene folder and its metadata (None when it has none), checked for a reader of format ``kind``."""
    scene_dir = Path(root) / scene
    if split not in SPLITS:
        raise DatasetError(f"split must be one of {SPLITS}, got {split!r}")
    if not scene_dir.is_dir():
        raise DatasetError("scene folder not found", scene_dir)
    meta = DatasetMetadata.read(scene_dir)
    if meta and meta.format != kind:
        raise DatasetError(f"declares format {meta.format!r}; read it as that kind", scene_dir / METADATA_FILE)
    return scene_dir, meta


def split_lines(path: Path, comments: bool = False) -> list[tuple[str, int]]:
    """(line, line number) of each non-blank line of a split file, stripped.

    With ``comments``, lines starting with ``#`` are skipped too. Raises
    ``DatasetError`` when no line is left.
    """
    out = []
    for lineno, line in enumerate(read_text(path).splitlines(), start=1):
        line = line.strip()
        if line and not (comments and line.startswith("#")):
            out.append((line, lineno))
    if not out:
        raise DatasetError("split file lists no sequence", path)
    return out


def wanted_sequences(
    sequences: Sequence[str] | None,
    split_path: Path,
    read_split: Callable[[Path], list[tuple[str, int]]],
    published: Sequence[str] | None,
    no_published: str,
) -> list[Wanted]:
    """The sequences to read, each with where it was named (so a missing folder is blamed on its source).

    ``sequences`` when given (``--seq``), else the entries ``read_split``
    finds in ``split_path`` when that file exists, else the ``published``
    split; with none of these a ``DatasetError`` on ``split_path`` saying
    ``split file not found (and <no_published>)``.
    """
    if sequences:
        return [(name, None, None) for name in sequences]
    if split_path.is_file():
        return [(name, split_path, ln) for name, ln in read_split(split_path)]
    if published is not None:  # named by the split file's absence: a missing folder says so
        return [(name, split_path, None) for name in published]
    raise DatasetError(f"split file not found (and {no_published})", split_path)


def sequence_dirs(
    scene_dir: Path,
    wanted: Sequence[Wanted],
    folders: Sequence[str],
    named_missing: str,
    missing: str,
) -> Iterator[Path]:
    """The folder of each wanted sequence, in order, each checked as it is reached.

    ``folders`` are the wanted names resolved to folder names (aliases looked
    up). A folder named twice is an error; so is a missing one, with the
    message ``named_missing`` on the split file line that names it, or
    ``missing`` on the folder when ``--seq`` or a published split named it
    (then saying that the split file was absent).
    Both messages are format strings that may use ``{shown}`` (the name,
    with its folder in brackets when that differs) and ``{scene_dir}``.
    A generator, so a reader that reads each folder as it comes reports a
    broken sequence before a problem with a later one.
    """
    seen = set()
    for (name, src, line), folder in zip(wanted, folders):
        shown = name if folder == name else f"{name} ({folder})"
        if folder in seen:
            raise DatasetError(f"sequence {shown} listed twice", src, line)
        seen.add(folder)
        if not (scene_dir / folder).is_dir():
            if src is not None and line is not None:
                raise DatasetError(named_missing.format(shown=shown, scene_dir=scene_dir), src, line)
            why = f" (there is no {src.name}, so the published split was read, and it names it)" if src else ""
            raise NoSuchSequence(missing.format(shown=shown, scene_dir=scene_dir) + why, scene_dir / folder)
        yield scene_dir / folder
