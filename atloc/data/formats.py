"""The dataset formats: one ``DatasetFormat`` per on-disk format, defined beside its reader; the registry.

A format object says everything the rest of the workbench decides by a dataset's format: how a scene folder
and a sequence folder are recognised, which aliases the papers give its sequences, the reader and its options
with their defaults, the image loader, what a frame id is, whether the pose statistics normalise positions,
the colour-jitter default, the ground truths it can be read with, and how its poses are drawn
(``DisplayFrame``, applied by ``views.frames``). Code outside the format modules asks the registry
(``dataset_format(kind).frame_id_name``) and never compares a format's name (``tests/test_format_registry.py``).

Each format lives in its reader's module as ``FORMAT`` (``atloc.data.sevenscenes.SEVEN_SCENES``,
``atloc.data.robotcar.ROBOTCAR``, ``atloc.data.cambridge.CAMBRIDGE``); ``FORMAT_MODULES`` names those modules,
so this module stays light and imports a reader only when its format is asked for. docs/design.md §1 says how a
format is added.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from atloc.errors import DatasetError

if TYPE_CHECKING:
    import numpy as np

    from atloc.data.index import DatasetIndex

#: Format name -> the module that defines it (as ``FORMAT``), in the order the names are listed. A reader imports
#: this module for ``DatasetFormat``, so this one imports a reader only when its format is asked for (which also
#: keeps cv2 out of ``FORMAT_NAMES``' users: tests/test_layers.py ``DYNAMIC_IMPORTS`` lists the cost).
FORMAT_MODULES: dict[str, str] = {
    "7scenes": "atloc.data.sevenscenes",
    "robotcar": "atloc.data.robotcar",
    "cambridge": "atloc.data.cambridge",
}
#: Every format's name (``--dataset`` takes these).
FORMAT_NAMES: tuple[str, ...] = tuple(FORMAT_MODULES)
#: The format of the embedded street scene, what a run without ``--dataset`` reads (``atloc synth street``'s own).
EMBEDDED_FORMAT = "robotcar"
#: The reader arguments that choose which frames are read, not how they are read (not reader options).
FRAME_CHOICE = ("root", "scene", "split", "sequences", "require_images")

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
IDENTITY: Matrix3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class DisplayFrame:
    """How the viewers show a format's poses (``views.frames.camera_poses``): a camera drawn at
    ``R_display = rotation @ R_stored @ camera`` and ``t_display = position @ t_stored``.

    Attributes:
        rotation: the world frame the stored rotations map into -> the display world (3x3, a rotation).
        position: the stored position triple -> display coordinates (3x3; a triple stored in a left-handed
            order is swapped here, so this one may have determinant -1).
        camera: columns: the optical camera's x (right), y (down), z (forward) axes in the stored sensor frame
            (the identity when the stored pose is already the optical camera's).
        up: the display world's up, or None to estimate it from the cameras (``views.frames.up_vector``).
        origin_at_first: the display origin is the first ground-truth position rounded to metres (coordinates
            too large for float32 viewers), else 0.
        top_view: for plots of stored positions (``atloc.plots.top_view_axes``): (axis right, axis up, their
            labels), or None for the two axes the path spreads over most.
        axis_names: what the display axes are, for axis titles.
    """

    rotation: Matrix3 = IDENTITY
    position: Matrix3 = IDENTITY
    camera: Matrix3 = IDENTITY
    up: tuple[float, float, float] | None = None
    origin_at_first: bool = False
    top_view: tuple[int, int, str, str] | None = None
    axis_names: tuple[str, str, str] = ("x", "y", "z")

    @property
    def identity(self) -> bool:
        """Whether stored poses are shown unchanged."""
        return self.rotation == IDENTITY and self.position == IDENTITY and self.camera == IDENTITY


@dataclass(frozen=True)
class DatasetFormat:
    """One on-disk dataset format (module docstring).

    Attributes:
        name: what ``--dataset`` and ``DatasetIndex.kind`` call it.
        title: its name in prose (``7-Scenes``).
        read: ``read(root, scene, split, sequences, require_images, **options) -> DatasetIndex``; its keyword
            parameters after those are the reader options (``options``).
        image_loader: ``image_loader(camera_models, preprocess) -> (path -> (H, W, 3) uint8 RGB)``.
        looks_like_scene: whether a folder is itself a scene folder of the format.
        is_sequence_folder: whether a folder inside a scene folder is one of its sequences.
        paper_aliases: sequence aliases the papers use (alias -> folder), under a scene's own.
        frame_id_name: the predictions CSV's frame id column: ``frame`` (a number) or ``timestamp``.
        frame_ids_are_timestamps: frame ids are microseconds since the epoch (speeds in m/s).
        normalises_translation: the pose statistics normalise positions by the training frames' mean and
            std; else mean 0, std 1 (metres as they are).
        jitter_default: colour jitter in training when ``--jitter`` is not given.
        ground_truths: the ground truths ``--ground-truth`` picks among, the default first; () when the
            format has only its own poses.
        undistorts: ``--camera-models`` applies (the loader undistorts with them).
        ships_split_files: the dataset itself holds its train/test split files (else they come from the
            papers' releases).
        display: how its poses are drawn.
        tables: the standard tables its results are reported in (``atloc.standard_tables.StandardTables``:
            the default recall thresholds and the paper's layout), None for the generic ones.
    """

    name: str
    title: str
    read: Callable[..., "DatasetIndex"]
    image_loader: Callable[[Path | None, str], Callable[[Path], "np.ndarray"]]
    looks_like_scene: Callable[[Path], bool]
    is_sequence_folder: Callable[[Path], bool]
    paper_aliases: Mapping[str, str] = field(default_factory=dict)
    frame_id_name: str = "frame"
    frame_ids_are_timestamps: bool = False
    normalises_translation: bool = False
    jitter_default: bool = False
    ground_truths: tuple[str, ...] = ()
    undistorts: bool = False
    ships_split_files: bool = True
    display: DisplayFrame = DisplayFrame()
    tables: Any = None

    @property
    def options(self) -> dict[str, Any]:
        """The reader's options and their defaults (every keyword parameter past ``FRAME_CHOICE``)."""
        return {name: p.default for name, p in inspect.signature(self.read).parameters.items()
                if name not in FRAME_CHOICE and p.default is not inspect.Parameter.empty}


def plain_image_loader(load_image: Callable[[Path], "np.ndarray"], title: str
                       ) -> Callable[[Path | None, str], Callable[[Path], "np.ndarray"]]:
    """``DatasetFormat.image_loader`` of a format whose images are read as they are: ``load_image`` whatever the
    preprocess, and camera models refused."""
    def image_loader(camera_models: Path | None = None, preprocess: str = "atloc") -> Callable[[Path], "np.ndarray"]:
        if camera_models is not None:
            raise DatasetError(f"camera models (undistortion) do not apply to {title} images")
        return load_image

    return image_loader


def dataset_format(name: str) -> DatasetFormat:
    """The format called ``name``; ``DatasetError`` listing the valid names for any other."""
    module = FORMAT_MODULES.get(name) if isinstance(name, str) else None
    if module is None:
        raise DatasetError(f"unknown dataset format {name!r}; valid formats: {', '.join(FORMAT_NAMES)}")
    return importlib.import_module(module).FORMAT


def __getattr__(name: str) -> Any:
    """``FORMATS``: name -> ``DatasetFormat`` of every format, built (importing every reader) when first asked."""
    if name == "FORMATS":
        return {n: dataset_format(n) for n in FORMAT_NAMES}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
