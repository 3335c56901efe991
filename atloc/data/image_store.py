"""A cached store of pre-resized uint8 images, memory-mapped, one file per dataset split.

Decoding PNGs (and demosaicing RobotCar's Bayer images) and resizing them
costs milliseconds per frame; on 2 cores shared with the model that would be
the bottleneck. So every image of an index is decoded once, resized so its
short side is ``resize`` pixels, and kept in one ``(N, H, W, 3)`` uint8
``.npy`` file that training reads with a memory map.

The file name is a hash of everything the content depends on: the image
paths with their sizes, modification times, status-change times and inode
numbers, the resize, the image loader and a format version. A changed
dataset therefore gets a new key and is never served stale, even one
rewritten in place with the old names, sizes and modification times (``cp``
then ``os.utime``, as re-processing a dataset may): the rewrite sets the
status-change time, which no call can set back, or makes a new inode.
A ``stat`` rather than a hash of the bytes, which would cost a thousandfold
more per frame each time a key is made (docs/benchmarks.md).

Files are written to a temporary name and renamed, so an interrupted build
leaves no half-written store behind (and the next build removes a killed
builder's temporary); two processes building the same store each write
their own and both end with the whole file. Building decodes
every image, so a corrupt PNG fails here, at dataset construction.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
from tqdm import tqdm

from atloc.data.formats import dataset_format
from atloc.data.index import DatasetIndex
from atloc.data.release import release_resize, release_resized_shape
from atloc.errors import DatasetError, first_line
from atloc.fileio import atomic_path, default_cache_dir, write_json_atomic

log = logging.getLogger(__name__)

#: Bump when the stored content for the same inputs changes.
STORE_VERSION = 1

ImageLoader = Callable[[Path], np.ndarray]


def image_loader(kind: str, camera_models: Path | None = None, preprocess: str = "atloc") -> ImageLoader:
    """The reader's image loader for a dataset format (``DatasetFormat.image_loader``): RGB uint8 (H, W, 3).

    ``camera_models``: RobotCar only, the SDK's ``models/`` folder; the images
    are then undistorted with its look-up table (``atloc.data.undistort``).
    ``preprocess`` ``release``: RobotCar images demosaiced and cast as the
    original release prepared them (``atloc.data.release_images.ReleaseRobotCarLoader``).
    """
    return dataset_format(kind).image_loader(camera_models, preprocess)


def loader_cache_name(loader: ImageLoader) -> str:
    """What identifies a loader in the store key: its ``cache_name``, else its qualified name."""
    name = getattr(loader, "cache_name", None)
    if name:
        return name
    return f"{getattr(loader, '__module__', '')}.{getattr(loader, '__qualname__', repr(loader))}"


def resized_shape(height: int, width: int, short_side: int) -> tuple[int, int]:
    """(H, W) after scaling so that the shorter side is ``short_side``, keeping the aspect ratio."""
    scale = short_side / min(height, width)
    return max(short_side, round(height * scale)), max(short_side, round(width * scale))


def resize_short_side(image: np.ndarray, short_side: int) -> np.ndarray:
    """Resize (H, W, 3) so its short side is ``short_side``; INTER_AREA when shrinking."""
    return resize_to_shape(image, *resized_shape(*image.shape[:2], short_side))


def resize_to_shape(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W[, C]) -> (height, width[, C]) with OpenCV: INTER_AREA when shrinking, linear when growing."""
    h, w = image.shape[:2]
    if (height, width) == (h, w):
        return image
    interp = cv2.INTER_AREA if height < h else cv2.INTER_LINEAR
    return cv2.resize(image, (width, height), interpolation=interp)


#: How a store resizes: this project's (OpenCV, area when shrinking, the long side rounded) or the original
#: release's (PIL bilinear, the long side truncated: ``atloc.data.release``); ``torchvision``, today's
#: torchvision ``Resize`` on a PIL image (MS-Transformer's), resizes as the release's did (its PIL path kept
#: the bilinear filter and the truncated long side) and differs in the crop only.
RESIZE_METHODS = ("atloc", "release", "torchvision")


def resizer(method: str) -> Callable[[np.ndarray, int], np.ndarray]:
    """The resize function of a ``RESIZE_METHODS`` name."""
    if method == "atloc":
        return resize_short_side
    if method in ("release", "torchvision"):
        return release_resize
    raise DatasetError(f"unknown resize method {method!r}; valid: {', '.join(RESIZE_METHODS)}")


def resized_shape_of(method: str) -> Callable[[int, int, int], tuple[int, int]]:
    """The (H, W) rule of a ``RESIZE_METHODS`` name."""
    if method in ("release", "torchvision"):
        return release_resized_shape
    resizer(method)  # the name check
    return resized_shape


def store_key(paths: list[Path], short_side: int, loader_name: str, resize_method: str = "atloc") -> str:
    """Hash of the inputs the stored pixels depend on. Raises DatasetError for a missing image.

    Each file is known by its path, size, mtime, ctime and inode (module docstring): a rewrite in place
    changes the ctime even when it restores the size and mtime. The resize method is in the key when it is
    not the default (so the default's keys stay those of stores built before there was a choice).
    """
    h = hashlib.sha256()
    method = "" if resize_method == "atloc" else f"|resize={resize_method}"
    h.update(f"v{STORE_VERSION}|{short_side}|{loader_name}|{len(paths)}{method}\n".encode())
    for p in paths:
        try:
            st = os.stat(p)
        except FileNotFoundError:
            raise DatasetError("image file missing", p) from None
        h.update(f"{os.path.abspath(p)}|{st.st_size}|{st.st_mtime_ns}|{st.st_ctime_ns}|{st.st_ino}\n".encode())
    return h.hexdigest()[:24]


class ImageStore:
    """Resized uint8 images of one index: ``store[i]`` is (H, W, 3) RGB, a memory-mapped view."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.images = np.load(self.path, mmap_mode="r")
        meta_path = self.path.with_suffix(".json")
        self.meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}

    def __len__(self) -> int:
        return self.images.shape[0]

    @property
    def key(self) -> str:
        """The store's ``store_key``: the identity of the images it holds (the last part of its file name)."""
        return self.path.stem.rsplit("-", 1)[-1]

    def __getitem__(self, i: int) -> np.ndarray:
        return self.images[i]

    @property
    def image_shape(self) -> tuple[int, int]:
        """(H, W) of every stored image."""
        return tuple(self.images.shape[1:3])

    @classmethod
    def for_index(cls, index: DatasetIndex, short_side: int, cache_dir: Path | None = None,
                  loader: ImageLoader | None = None, threads: int = 2, progress: bool = True,
                  resize_method: str = "atloc") -> "ImageStore":
        """Open the store of ``index`` at ``short_side``, building it first if it is absent or stale.

        ``resize_method``: ``RESIZE_METHODS``."""
        loader = loader or image_loader(index.kind)
        loader_name = loader_cache_name(loader)
        paths = index.image_paths
        if not paths:
            raise DatasetError("no frames to store", index.scene_dir)
        key = store_key(paths, short_side, loader_name, resize_method)
        cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        path = cache_dir / f"{index.kind}-{index.scene}-{index.split}-{short_side}-{key}.npy"
        meta = {"kind": index.kind, "root": str(index.root), "scene": index.scene, "split": index.split,
                "short_side": short_side, "frames": len(paths), "loader": loader_name, "version": STORE_VERSION,
                "resize": resize_method}
        if path.is_file():
            try:
                store = cls(path)
                if len(store) == len(paths) and store.images.ndim == 4:
                    log.debug("image store hit: %s", path)
                    if not store.meta:  # the builder was killed between the store and its description
                        store.meta = {**meta, "shape": list(store.images.shape)}
                        write_json_atomic(path.with_suffix(".json"), store.meta)
                    return store
                problem = f"holds {len(store)} images, the index has {len(paths)}"
            except (ValueError, OSError, EOFError) as exc:  # truncated, overwritten, not a .npy
                problem = f"unreadable ({first_line(exc)})"
            log.warning("image store %s is damaged (%s): rebuilding it", path, problem)
        build_store(path, paths, short_side, loader, threads=threads, progress=progress, meta=meta,
                    resize_method=resize_method)
        return cls(path)


def build_store(path: Path, paths: list[Path], short_side: int, loader: ImageLoader, threads: int = 2,
                progress: bool = True, meta: dict | None = None, resize_method: str = "atloc") -> None:
    """Decode, resize and write all images to ``path`` (.npy) atomically, with a .json beside it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    resize = resizer(resize_method)
    first = loader(paths[0])
    h, w = resized_shape_of(resize_method)(*first.shape[:2], short_side)
    native = first.shape[:2]
    with atomic_path(path) as tmp:
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.uint8, shape=(len(paths), h, w, 3))

        def work(i: int, out: np.ndarray = out) -> None:
            image = first if i == 0 else loader(paths[i])
            if image.shape[:2] != native or image.ndim != 3 or image.shape[2] != 3:
                raise DatasetError(f"image is {image.shape}, the first image of the split is {native + (3,)}",
                                   paths[i])
            out[i] = resize(image, short_side)

        # cv2 decoding and resizing release the GIL, so threads overlap
        with ThreadPoolExecutor(max(1, threads)) as pool:
            list(tqdm(pool.map(work, range(len(paths))), total=len(paths), disable=not progress,
                      desc=f"caching images at {short_side}px", unit="img", leave=False))
        out.flush()
        del out
    write_json_atomic(path.with_suffix(".json"), {**(meta or {}), "shape": [len(paths), h, w, 3]})
    log.info("cached %d images (%dx%d) in %s", len(paths), w, h, path)
