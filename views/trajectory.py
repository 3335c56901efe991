"""What both viewers show, loaded once: one sequence's cameras, paths, errors, images and explain outputs.

Two sources:

- **a run** (``open_run_view``): the run is opened with ``atloc.runs.open_run``
  (without its weights), the sequence with ``explain.cache.open_sequence``
  (an unknown name lists those there are). Ground truth comes from the
  dataset's own pose files, the prediction and the per-frame errors from the
  predictions CSV ``atloc eval`` writes (``RUN/predictions/<stem>.csv``; a run
  without it is told to run ``atloc eval RUN --seq S``). Images are the
  test-time crops the network saw, with the intrinsics of that crop; the
  saliency overlay and the attention summaries are read from the explain
  cache when it holds them (never computed here).
- **a dataset** (``open_dataset_view``): ground truth alone, from
  ``--dataset --root [--scene] --seq``; images (thumbnails of the native
  frames) when the files are there.

Poses are converted once (``views.frames``): optical camera-to-world in the
display frame (east-north-up for RobotCar, the dataset's own for 7-Scenes),
in metres from ``origin`` (the first ground-truth frame, whole metres).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from atloc.data.aliases import sequence_label, sequence_of_stem, sequence_stem
from atloc.data.formats import FORMAT_NAMES, dataset_format
from atloc.data.image_store import image_loader, resize_short_side, resized_shape, resized_shape_of
from atloc.data.index import DatasetIndex, Intrinsics
from atloc.data.readers import choose_scene, open_index, scene_aliases, sequence_folders, unknown_sequence
from atloc.errors import AtLocError, NoSuchSequence
from atloc.runs import Run, open_run
from atloc.runs.predictions import id_column, missing_column, predicted_pose, read_predictions_csv
from explain.cache import features_key, open_sequence, read_cached, sequence_dir
from explain.render import Display, saliency_panels
from explain.saliency import saliency_key
from views import frames as fr
from views.error_scale import ErrorScale

log = logging.getLogger(__name__)

#: The saliency map the viewers overlay when the explain cache holds it (what ``atloc demo`` computes).
DEFAULT_SALIENCY = ("gradxinput", "t_norm")
#: The attention summaries of the explain features cache, by their name there.
ATTENTION_KEYS = ("row_entropy", "row_max", "branch_ratio")
#: Short side of the thumbnails made from native dataset images (ground-truth-only views).
THUMBNAIL_SHORT_SIDE = 120


# ---------------------------------------------------------------- the sequence


@dataclass
class SequenceView:
    """One sequence as the viewers show it. N frames; poses optical camera-to-world, display frame, metres.

    Attributes:
        kind: the dataset format (``atloc.data.formats.FORMAT_NAMES``).
        name: the sequence folder.
        label, stem: ``LOOP1 (2026-...)`` for titles, ``LOOP1_2026-...`` for file names.
        source: the run directory, or the dataset root for a ground-truth-only view.
        model: the run's model name (None without a run).
        frame_ids: (N,) int64 RobotCar timestamps (microseconds) or 7-Scenes frame numbers.
        truth: (N, 4, 4) ground-truth cameras.
        prediction: (N, 4, 4) predicted cameras, or None.
        t_error_m, r_error_deg: (N,) per-frame errors from the predictions CSV, or None.
        intrinsics: of the images shown (the network's crop, or a thumbnail), else the dataset's native ones.
        origin: (3,) what was subtracted from the display positions (display frame, metres).
        up: (3,) the display world's up axis.
        attention: name -> (N,) attention summaries from the explain cache ({} when absent).
        saliency_name: ``gradxinput_t_norm`` when overlays are available, else None.
    """

    kind: str
    name: str
    label: str
    stem: str
    source: Path
    model: str | None
    frame_ids: np.ndarray
    truth: np.ndarray
    prediction: np.ndarray | None
    t_error_m: np.ndarray | None
    r_error_deg: np.ndarray | None
    intrinsics: Intrinsics
    origin: np.ndarray
    up: np.ndarray
    attention: dict[str, np.ndarray] = field(default_factory=dict)
    saliency_name: str | None = None
    _images: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False)
    _saliency: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def has_prediction(self) -> bool:
        return self.prediction is not None

    @property
    def has_images(self) -> bool:
        return self._images is not None

    @property
    def timestamps_us(self) -> np.ndarray | None:
        """(N,) int64 microseconds since the epoch (RobotCar), else None."""
        return self.frame_ids.astype(np.int64) if dataset_format(self.kind).frame_ids_are_timestamps else None

    def images(self, rows: np.ndarray) -> np.ndarray:
        """The images of frame rows (M,) -> (M, H, W, 3) uint8 RGB (``intrinsics`` gives their camera)."""
        if self._images is None:
            raise AtLocError(f"{self.label}: no images")
        return self._images(np.asarray(rows, np.int64))

    def saliency(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Saliency of the rows the cache holds, drawn by ``explain.render.saliency_panels`` (the map over the
        dimmed crop at the display size, over its colour bar): (panels (K, H, W, 3) uint8, held (M,) bool)."""
        rows = np.asarray(rows, np.int64)
        if self._saliency is None:
            return np.zeros((0, 1, 1, 3), np.uint8), np.zeros(len(rows), bool)
        return self._saliency(rows)

    @property
    def extent(self) -> float:
        """Diagonal of the ground-truth path's bounding box, metres (at least 1 mm)."""
        p = self.truth[:, :3, 3]
        return float(max(np.linalg.norm(p.max(0) - p.min(0)), 1e-3)) if len(p) else 1.0

    def frustum_depth(self) -> float:
        """A frustum size that reads well at the path's scale: 2% of the extent."""
        return 0.02 * self.extent

    def error_scale(self) -> ErrorScale | None:
        return ErrorScale.for_errors(self.t_error_m) if self.t_error_m is not None else None


def default_origin(kind: str, truth_display: np.ndarray) -> np.ndarray:
    """The origin of a display frame: the first ground-truth position, rounded to whole metres (where the format
    says so, ``DisplayFrame.origin_at_first``: RobotCar's UTM) or 0."""
    if fr.display_frame(kind).origin_at_first and len(truth_display):
        return np.round(truth_display[0, :3, 3])
    return np.zeros(3)


def strided_rows(n: int, count: int) -> np.ndarray:
    """At most ``count`` rows of ``n`` frames, evenly spread, first and last included. -> (K,) int64."""
    if n <= 0 or count <= 0:
        return np.zeros(0, np.int64)
    if count >= n:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, count).round().astype(np.int64))


# ---------------------------------------------------------------- from a run


def predicted_sequences(run) -> list[str]:
    """Sequence folders of ``run`` that have a predictions CSV (``atloc eval``), sorted by file name."""
    folder = run.dir.predictions
    if not folder.is_dir():
        return []
    aliases = run.aliases()
    return [sequence_of_stem(csv_path.stem, aliases) for csv_path in sorted(folder.glob("*.csv"))]


def sequence_labels(run) -> dict[str, str]:
    """``{label: folder}`` of the sequences of ``run`` with predictions (labels as ``LOOP1 (<folder>)``)."""
    aliases = run.aliases()
    return {sequence_label(name, aliases): name for name in predicted_sequences(run)}


def _open(run, checkpoint: str, root: Path | None):
    return run if isinstance(run, Run) else open_run(Path(run), checkpoint, root=root, load_model=False)


def read_predictions(path: Path, index_frame_ids: np.ndarray, eval_hint: str) -> dict[str, np.ndarray]:
    """The columns of a predictions CSV, checked to hold the sequence's frames in order."""
    try:
        cols = read_predictions_csv(path)
    except (OSError, ValueError, IndexError) as exc:
        raise AtLocError(f"{path}: not a predictions CSV ({' '.join(str(exc).split())[:120]}); "
                         f"write it again with `{eval_hint}`") from None
    missing = missing_column(cols)
    if missing:
        raise AtLocError(f"{path}: no column {missing}; write it again with `{eval_hint}`")
    ids = id_column(cols)
    if len(ids) != len(index_frame_ids) or not np.array_equal(ids, index_frame_ids):
        got = len(ids)
        raise AtLocError(f"{path}: its {got} frames are not the {len(index_frame_ids)} frames of the sequence in the "
                         f"data; write it again with `{eval_hint}`")
    return cols


def open_run_view(run, seq: str, checkpoint: str = "auto", root: Path | None = None, images: bool = True,
                  saliency: tuple[str, str] | None = DEFAULT_SALIENCY) -> SequenceView:
    """The sequence ``seq`` (folder or alias) of a run: ground truth, prediction, errors, images, explain outputs.

    ``run``: a run directory or an opened ``atloc.runs.Run``. ``images``:
    also serve the test-time crops (and the saliency overlays of ``saliency``
    = (method, target) when cached). Raises AtLocError (one line) for an
    unknown sequence (listing those there are) or a missing predictions CSV.
    """
    opened = _open(run, checkpoint, root)
    ref = open_sequence(opened, seq)
    index: DatasetIndex = ref.index
    hint = f"atloc eval {opened.dir.path} --seq {seq}"
    csv_path = opened.dir.predictions_csv(ref.stem)
    if not csv_path.is_file():
        have = predicted_sequences(opened)
        there = f" (it has predictions for {', '.join(have)})" if have else ""
        raise AtLocError(f"{opened.dir.path}: no predictions for {ref.label} ({csv_path} does not exist){there}; "
                         f"run `{hint}` first")
    frame_ids = index.sequences[0].frame_ids.astype(np.int64)
    cols = read_predictions(csv_path, frame_ids, hint)
    kind = index.kind
    truth = fr.camera_poses(kind, index.poses)
    pred = fr.camera_poses_tq(kind, *predicted_pose(cols))
    origin = default_origin(kind, truth)
    truth, pred = fr.shift_origin(truth, origin), fr.shift_origin(pred, origin)
    view = SequenceView(kind=kind, name=ref.name, label=ref.label, stem=ref.stem, source=opened.dir.path,
                        model=opened.model_name, frame_ids=frame_ids, truth=truth, prediction=pred,
                        t_error_m=cols["t_error_m"], r_error_deg=cols["r_error_deg"], intrinsics=index.intrinsics,
                        origin=origin, up=fr.up_vector(kind, truth))
    _check_metrics_checkpoint(opened, csv_path, hint)

    # the explain cache, keyed by all it was computed from (explain.cache_key): read it only if it is there
    explain_dir = opened.dir.path / "explain"
    if explain_dir.is_dir():
        feats = read_cached(sequence_dir(ref) / "features.npz", features_key(ref))
        if feats is not None:
            view.attention = {k: np.asarray(feats[k], np.float64) for k in ATTENTION_KEYS
                              if k in feats and np.isfinite(feats[k]).all()}
    if images:
        _attach_run_images(view, ref, saliency if explain_dir.is_dir() else None)
    return view


def _check_metrics_checkpoint(opened, csv_path: Path, hint: str) -> None:
    """Warn when the run's metrics say its predictions came from another checkpoint than the one opened, or
    when this sequence's CSV is not the one the metrics were computed with."""
    try:
        metrics = opened.dir.read_eval_metrics()
    except AtLocError:
        return
    if csv_path in opened.dir.predictions_not_in_metrics(metrics):
        log.warning("%s is not the file %s was computed with (an interrupted or later atloc eval?); `%s` writes "
                    "both again", csv_path, opened.dir.metrics.name, hint)
    written = (metrics or {}).get("checkpoint")
    if written and Path(written).name != opened.checkpoint_path.name:
        log.warning("%s: the predictions were written from %s, the explain outputs are read for %s",
                    opened.dir.path, Path(written).name, opened.checkpoint_path.name)


def _attach_run_images(view: SequenceView, ref, saliency: tuple[str, str] | None) -> None:
    run = ref.run
    paths = ref.index.image_paths
    if not paths or not Path(paths[0]).is_file():
        return
    native = ref.index.intrinsics
    data = run.config.data
    shape = resized_shape_of(data.preprocess)(native.height, native.width, data.resize)
    view.intrinsics = fr.crop_intrinsics(native, shape, data.crop_size, data.preprocess)
    def images(rows: np.ndarray) -> np.ndarray:
        ds = ref.dataset  # opened on first use, once
        return np.stack([ds[int(i)]["image"].numpy() for i in rows]) if len(rows) else \
            np.zeros((0, data.crop_size, data.crop_size, 3), np.uint8)

    view._images = images
    if saliency is None:
        return

    method, target = saliency
    key = saliency_key(ref, method, target)  # the key explain writes the maps of the default options under
    held = read_cached(sequence_dir(ref) / f"saliency_{method}_{target}.npz", key)
    if held is None:
        return
    where = {int(r): i for i, r in enumerate(held["rows"])}

    def overlays(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mask = np.array([int(r) in where for r in rows], bool)
        kept = rows[mask]
        if not len(kept):
            return np.zeros((0, 1, 1, 3), np.uint8), mask
        maps = held["maps"][[where[int(r)] for r in kept]].astype(np.float32)
        # drawn as the app and explain.saliency draw it: the map over the dimmed crop at display size, its colour bar
        return saliency_panels(images(kept), maps, Display(), with_image=False), mask

    view._saliency = overlays
    view.saliency_name = f"{method}_{target}"


# ---------------------------------------------------------------- from a dataset alone


def open_dataset_view(dataset: str, root: Path, seq: str, scene: str | None = None,
                      images: bool = True) -> SequenceView:
    """Ground truth of one sequence of a dataset on disk (no run): the route, and thumbnails when images exist."""
    if dataset not in FORMAT_NAMES:
        raise AtLocError(f"--dataset {dataset!r}: expected one of {', '.join(FORMAT_NAMES)}")
    root = Path(root)
    base, scene_name = choose_scene(dataset, root, scene)
    try:
        index = open_index(dataset, base, scene_name, "test", [seq], require_images=False)
    except NoSuchSequence:
        raise unknown_sequence(dataset, base / scene_name, seq) from None
    s = index.sequences[0]
    truth = fr.camera_poses(dataset, s.poses)
    origin = default_origin(dataset, truth)
    truth = fr.shift_origin(truth, origin)

    view = SequenceView(kind=dataset, name=s.name, label=sequence_label(s.name, index.aliases),
                        stem=sequence_stem(s.name, index.aliases), source=base / scene_name, model=None,
                        frame_ids=s.frame_ids.astype(np.int64), truth=truth, prediction=None, t_error_m=None,
                        r_error_deg=None, intrinsics=index.intrinsics, origin=origin, up=fr.up_vector(dataset, truth))
    if images and s.image_paths and Path(s.image_paths[0]).is_file():
        _attach_thumbnails(view, dataset, s.image_paths)
    return view


def dataset_labels(kind: str, scene_dir: Path) -> dict[str, str]:
    """``{label: folder}`` of the sequences of a scene on disk."""
    aliases = scene_aliases(kind, scene_dir)
    return {sequence_label(f, aliases): f for f in sequence_folders(kind, scene_dir)}


def _attach_thumbnails(view: SequenceView, kind: str, paths: list[Path]) -> None:
    loader = image_loader(kind)
    native = view.intrinsics
    h, w = resized_shape(native.height, native.width, THUMBNAIL_SHORT_SIDE)
    view.intrinsics = native.scaled(w, h)

    def images(rows: np.ndarray) -> np.ndarray:
        out = np.zeros((len(rows), h, w, 3), np.uint8)
        for k, i in enumerate(rows):
            img = resize_short_side(loader(paths[int(i)]), THUMBNAIL_SHORT_SIDE)
            out[k] = img if img.shape[:2] == (h, w) else cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        return out

    view._images = images


# ---------------------------------------------------------------- several


def same_frames(a: SequenceView, b: SequenceView) -> bool:
    """Whether two views show the same frames (so one's prediction can be drawn beside the other's)."""
    return a.kind == b.kind and np.array_equal(a.frame_ids, b.frame_ids) and np.allclose(a.origin, b.origin)

