"""The key of every cached explain result: all it was computed from, so nothing stale is read (docs/design.md §7).

A cached file (``features.npz``, ``saliency_*.npz``, ``attention_matrices.npz``,
the embeddings and their metrics) holds its key and is recomputed when the key
differs (``explain.cache.cached``). ``cache_key(ref, kind=..., **options)``,
the key of a result over one sequence, holds:

- ``version`` (``CACHE_VERSION``, the key's format) and ``code``: a digest of
  the source of the modules the computation runs (``COMPUTED_BY[kind]``) and
  of the versions of the libraries that compute with it (``LIBRARIES``,
  OpenCV), read once per process, so a changed computation recomputes without
  anyone bumping a number;
- ``digest``: the content hash of the checkpoint bytes the model was loaded
  from (``atloc.runs.open_run`` hashes them as it loads), and ``stats``: the
  normalisation statistics the frames and poses are normalised with;
- the frames: ``sequence``, ``frames``, ``first_frame``; ``images``, the image
  store's key of the sequence's frames (each file's path, size, mtime, ctime
  and inode, the resize, the loader with its undistortion table: a file
  rewritten in place with its old size and mtime has a new ctime);
  ``poses``, a digest of the frame ids and poses the reader gave;
  ``annotations``, a digest of the sequence's ``atloc_annotations.npz`` (None
  without one);
- ``data``: every field of the run's ``DataConfig`` that can change what the
  frames are (all but ``DATA_NOT_IN_KEY``: dataset, root, scene, ``ground_truth``,
  ``pseudo_gt``, ``camera_models``, resize, crop), and ``reader``: every option of the
  dataset's reader with its defaults (``atloc.runs.data.reader_settings``:
  RobotCar's coverage policy and ground truth, 7-Scenes' focal length and ground truth);
- ``precision``, ``kind`` and the computation's own options (method, target,
  method options, rows, ...).

``result_key(kind, **options)`` is the same without a sequence, for results
over several (the embeddings, which list their sequences' ``cache_key`` among
the options). Keys are returned as a file gives them back (JSON: lists, not
tuples; paths as strings), so a key read from a file compares equal.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import json
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from atloc.data.index import ANNOTATIONS_FILE
from atloc.errors import AtLocError
from atloc.fileio import content_digest
from atloc.runs.config import DataConfig
from atloc.runs.data import image_store_key, reader_settings

if TYPE_CHECKING:
    from explain.cache import SequenceRef

#: The format of the key itself; what a result holds is versioned by ``code``.
CACHE_VERSION = 2
#: Explain works in fp32: saliency needs exact gradients and a 64x64 forward pass is cheap.
PRECISION = "fp32"

#: The modules of the forward pass: the model, reading and preparing the frames, the poses and their errors
#: (a package stands for its modules, not its subpackages: ``atloc.data`` without the scene generator).
FORWARD_PASS = ("explain.cache", "explain.cache_key", "atloc.models", "atloc.data", "atloc.geometry",
                "atloc.pose_metrics", "atloc.runs.checkpoint", "atloc.runs.data", "atloc.runs.run_dir", "atloc.runs.open")
#: The modules of the saliency methods: the classes and their registry, the targets, the options, Grad-CAM's layer
#: and the maps' scaling.
SALIENCY_METHOD_MODULES = ("explain.saliency_methods", "explain.saliency_targets", "explain.method_options",
                           "explain.gradcam_layer", "explain.map_normalisation")
#: The modules each kind of result is computed by, whose source is its ``code`` version. None: the frames of a
#: sequence as the forward pass sees them (``SplitFeatures.key``). A new kind of cached result is added here.
COMPUTED_BY: dict[str | None, tuple[str, ...]] = {
    None: FORWARD_PASS,
    "features": FORWARD_PASS,
    "saliency": FORWARD_PASS + ("explain.saliency",) + SALIENCY_METHOD_MODULES,
    "attention": FORWARD_PASS + ("explain.attention",),
    "sanity": FORWARD_PASS + SALIENCY_METHOD_MODULES + ("explain.randomise", "explain.controls"),
    "embedding": FORWARD_PASS + ("explain.split_features", "explain.embedding_maps", "explain.embedding_metrics"),
    "embedding-metrics": FORWARD_PASS + ("explain.split_features", "explain.embedding_maps", "explain.embedding_metrics",
                                         "explain.knn"),
}
#: The DataConfig fields left out of ``data``, and why: none changes the test-time frames.
DATA_NOT_IN_KEY = {
    "val_seqs": "which frames validate: it picks the checkpoint, whose digest is in the key",
    "val_fraction": "which frames validate: it picks the checkpoint, whose digest is in the key",
    "random_crop": "training only: explain reads the centre crop",
    "permute_poses": "training only: the labels it trained on, which make the checkpoint, whose digest is in the key",
    "jitter": "training only", "jitter_brightness": "training only", "jitter_contrast": "training only",
    "jitter_saturation": "training only", "jitter_hue": "training only",
    "workers": "how fast, not what",
    "cache_dir": "where the image store lies; what it holds is in ``images``",
}


def source_files(kind: str | None) -> list[tuple[str, Path]]:
    """(module name, source file) of the modules ``kind`` is computed by, sorted by name."""
    if kind not in COMPUTED_BY:
        raise AtLocError(f"no cache kind {kind!r}: add the modules that compute it to "
                         f"explain.cache_key.COMPUTED_BY (kinds: {', '.join(k for k in COMPUTED_BY if k)})")
    files: dict[str, Path] = {}
    for name in COMPUTED_BY[kind]:
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise AtLocError(f"explain.cache_key.COMPUTED_BY names {name!r}, which is not a module here")
        if spec.submodule_search_locations:  # a package: its modules
            for folder in spec.submodule_search_locations:
                files.update((f"{name}.{p.stem}", p) for p in Path(folder).glob("*.py"))
        else:
            files[name] = Path(spec.origin)
    return sorted(files.items())


def source_digest(files: list[tuple[str, Path]]) -> str:
    """Digest of the names and bytes of source files (the place of the checkout plays no part)."""
    h = hashlib.sha256()
    for name, path in files:
        data = Path(path).read_bytes()
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()[:16]


#: The libraries whose versions are part of every result's ``code`` (distribution names): each computes part of a
#: result (torch the passes, captum the attributions, scikit-learn and umap-learn the embeddings and their
#: metrics, OpenCV the images, scikit-image the similarities, numpy and scipy everywhere).
LIBRARIES = ("torch", "torchvision", "captum", "scikit-learn", "umap-learn", "scikit-image", "numpy", "scipy")


@functools.cache
def library_versions() -> dict[str, str | None]:
    """The installed version of each of ``LIBRARIES`` (None: not installed) and OpenCV's (``cv2.__version__``:
    its wheels go by several names, headless or not)."""
    versions: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    versions["opencv"] = cv2.__version__
    return versions


@functools.cache
def code_version(kind: str | None) -> str:
    """The version of the code that computes ``kind``: the digest of its modules' source and of the libraries'
    versions (``library_versions``), once per process."""
    h = hashlib.sha256(source_digest(source_files(kind)).encode())
    h.update(json.dumps(library_versions(), sort_keys=True).encode())
    return h.hexdigest()[:16]


def frames_identity(ref: SequenceRef) -> str:
    """The image store key of the frames ``ref`` reads: its opened store's, else the one opening would give."""
    opened = ref.__dict__.get("dataset")  # SequenceRef.dataset (a cached_property) once opened
    if opened is not None:
        return opened.store.key  # what this ref reads, even if the files changed since
    return image_store_key(ref.index, ref.run.config.data)


def poses_digest(ref: SequenceRef) -> str:
    """Digest of the frame ids and 4x4 poses the reader gave for the sequence (the ground truth)."""
    seq = ref.index.sequences[0]
    h = hashlib.sha256(np.ascontiguousarray(seq.frame_ids, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(seq.poses, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def annotations_digest(ref: SequenceRef) -> str | None:
    """Content digest of the sequence's ``atloc_annotations.npz``; None when it has none (real data)."""
    path = ref.index.scene_dir / ref.name / ANNOTATIONS_FILE
    try:
        return content_digest(path)
    except FileNotFoundError:
        return None


def data_options(data: DataConfig) -> dict:
    """The DataConfig fields that can change the frames (all but ``DATA_NOT_IN_KEY``)."""
    return {f.name: getattr(data, f.name) for f in dataclasses.fields(data) if f.name not in DATA_NOT_IN_KEY}


def result_key(kind: str | None, **options) -> dict:
    """The key of a result of ``kind``: the key's version, the code's and ``options``, as a file gives it back."""
    key = {"version": CACHE_VERSION, "code": code_version(kind), "kind": kind, **options}
    return json.loads(json.dumps(key, default=str))


def cache_key(ref: SequenceRef, kind: str | None = None, **more) -> dict:
    """The key of a result of ``kind`` over the sequence ``ref`` (module docstring); ``more``: its options."""
    data = ref.run.config.data
    return result_key(kind, digest=ref.run.digest, stats=ref.run.stats.to_dict(), sequence=ref.name,
                      frames=len(ref), first_frame=int(ref.index.sequences[0].frame_ids[0]),
                      images=frames_identity(ref), poses=poses_digest(ref), annotations=annotations_digest(ref), data=data_options(data),
                      reader=reader_settings(data, ref.run.kind), precision=PRECISION, **more)
