"""Reader for Cambridge Landmarks (Kendall et al., PoseNet, ICCV 2015) in its on-disk format (docs/design.md §4).

Layout::

    <root>/<scene>/dataset_train.txt, dataset_test.txt   the frames of each split and their poses
    <root>/<scene>/seq1/frame00001.png                    RGB, 1920x1080 (Street: img_east/image_east_0001.png, ...)
    <root>/<scene>/reconstruction.nvm                     the SfM model; only its cameras' focal lengths are read
    <root>/<scene>/atloc_dataset.json                     only in generated datasets

A pose file has three header lines (the second ``ImageFile, Camera Position [X Y Z W P Q R]``), then one line per
frame, ``seq1/frame00001.png x y z w p q r``: the camera centre ``c = (x, y, z)`` in the reconstruction's world
(about metres) and a quaternion ``q = (w, p, q, r)`` of the world-to-camera rotation ``R`` of an optical camera
(x right, y down, z forward), so a world point ``X`` is at ``R (X - c)`` in the camera. The reader returns the
camera-to-world pose ``[R^T | c]``, this project's convention (``atloc.data.index``).

The direction is the one maintained readers of these files use: vislearn/dsacstar 308775f,
``datasets/setup_cambridge.py`` lines 110-128 turns a line's ``w p q r`` into ``R`` and ``x y z`` into
``t = -R c``, and projects the reconstruction's points with ``[R | t]`` (line 193), world to camera.
(cvg/Hierarchical-Localization's Cambridge pipeline, c13273bd ``hloc/pipelines/Cambridge/``, reads COLMAP
models of the scenes instead of these files.) Checked on the poses as MS-Transformer's label files copy them
(yolish/multi-scene-pose-transformer 56ca699, ``datasets/CambridgeLandmarks/``): read so, Street's training
folders ``img_north``, ``img_south``, ``img_east``, ``img_west`` look along four directions at right angles to
each other and the cameras' image-down axis of every scene lies close to one world direction (the cameras are
held upright), while read the other way round Street's four folders all look one way; and the positions are
centres, 0.64 m apart from frame to frame in King's College's seq1 (median, 1.3 m at most), where read as the
translation ``-R c`` the centres would jump up to 21.9 m.

Real files' quirks (docs/data.md):

- Quaternions are not all of unit norm (0.945 to 2.013 in Street, up to 1.045 in St Mary's Church, each agreeing
  with its neighbours once normalised): they are normalised. A norm outside ``QUATERNION_NORM`` is a broken
  line.
- A few frames have no sensible pose: Great Court's ``seq5/frame00297.png`` lies 3.4e9 m away. A camera centre
  farther than ``max_distance_m`` (default 10 km, DSAC*'s outlier limit on the translation, ``setup_cambridge.py``
  line 130) from the median of the file's centres is skipped with a warning naming its line and counted as
  dropped; ``max_distance_m=None`` keeps every frame.
- An image listed but not on disk is an error naming the line (with ``require_images``).

Frame ids are the digits of the image's file name read as one number (``frame00042.png`` 42, Street's
``image2_000001.png`` 2000001, so that its two runs in ``img/`` stay apart); a sequence is the folder, its frames
in frame-id order. ``--seq`` names a sequence folder or a generated scene's alias; its frames come from the
split's file, else from the other split's, else from another ``dataset_*.txt`` of the scene (the generated
scenes keep their probe sequences in ``dataset_probe.txt``). The pose files carry no intrinsics: the
principal point is the image centre and the focal length the median of ``reconstruction.nvm``'s cameras, in
pixels of the dataset's 1920-wide PNGs (DSAC*'s setup scales it by its own resize of those PNGs, lines 139, 163
and 172) and scaled to the images' width, else ``focal`` (when not given, a nominal 60 degree horizontal field
of view); the image size is read from the first image's header.
"""

from __future__ import annotations

import logging
import math
import re
import struct
from dataclasses import asdict
from pathlib import Path

import numpy as np

from atloc.data.aliases import resolve_sequences
from atloc.data.formats import DatasetFormat, plain_image_loader
from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.data.rigid import make_pose, quat_to_matrix
from atloc.data.scene import check_scene_folder, read_text
from atloc.data.sevenscenes import load_image as load_rgb
from atloc.errors import DatasetError, NoSuchSequence
from atloc.standard_tables import HLOC_OUTDOOR, StandardTables

log = logging.getLogger(__name__)

POSE_FILES = {"train": "dataset_train.txt", "test": "dataset_test.txt"}
#: The poses a scene is read with: the pose files' own, no other.
GROUND_TRUTHS: tuple[str, ...] = ("dataset",)
#: The three header lines of a pose file, as the dataset writes them (the first names the scene).
HEADER = ("Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]", "")
HEADER_LINES = len(HEADER)
#: The quaternion norms a line may have; it is normalised (module docstring).
QUATERNION_NORM = (0.5, 2.5)
#: Farther than this from the median camera centre of its file, a frame is skipped (module docstring), metres.
MAX_DISTANCE_M = 10_000.0
#: The images the dataset ships and its reconstruction's focal lengths refer to.
NATIVE_SIZE = (1920, 1080)
#: Without a reconstruction: a nominal 60 degree horizontal field of view (focal = width / (2 tan 30°)).
NOMINAL_HFOV_DEG = 60.0
NVM_FILE = "reconstruction.nvm"

_DIGITS = re.compile(r"\d+")


def pose_file(scene_dir: Path, split: str) -> Path:
    return Path(scene_dir) / POSE_FILES[split]


def other_pose_files(scene_dir: Path, split: str) -> list[Path]:
    """The pose files ``--seq`` looks in after the split's: the other split's, then any other ``dataset_*.txt``
    (a generated scene's ``dataset_probe.txt``), sorted; those that exist."""
    other = pose_file(scene_dir, "test" if split == "train" else "train")
    rest = sorted(p for p in Path(scene_dir).glob("dataset_*.txt") if p.name not in POSE_FILES.values())
    return [p for p in (other, *rest) if p.is_file()]


def frame_id(image: str) -> int | None:
    """The digits of an image's file name as one number (``seq1/frame00042.png`` -> 42); None without digits."""
    digits = "".join(_DIGITS.findall(Path(image).stem))
    return int(digits) if digits else None


def read_pose_file(path: Path) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
    """Every frame line of a pose file: (image ``SEQ/FILE``, line number, centre (3,), unit quaternion (4,) wxyz).

    ``DatasetError`` naming the file and line for a line without an image and seven numbers, a number that is
    not one or not finite, a quaternion whose norm is outside ``QUATERNION_NORM``, an image not of the form
    ``SEQUENCE/FILE`` or listed twice, a frame line among the three header lines, and for a file without a
    frame line.
    """
    text = read_text(path)
    out = []
    seen: dict[str, int] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        if lineno <= HEADER_LINES:
            if _looks_like_frame(line):  # a file without the header would lose its first frames
                raise DatasetError(f"a frame line among the {HEADER_LINES} header lines ({HEADER[1]!r} is the "
                                   f"second): the header is missing or short", path, lineno)
            continue
        if not line.strip():
            continue
        fields = line.split()
        if len(fields) != 8:
            raise DatasetError(f"expected an image and 7 numbers (x y z w p q r), got {len(fields)} fields",
                               path, lineno)
        image = fields[0]
        if image.count("/") != 1 or image.startswith("/") or image.endswith("/"):
            raise DatasetError(f"expected an image SEQUENCE/FILE, got {image[:60]!r}", path, lineno)
        try:
            values = np.array([float(v) for v in fields[1:]], dtype=np.float64)
        except ValueError:
            bad = next(v for v in fields[1:] if not _is_float(v))
            raise DatasetError(f"not a number: {bad[:30]!r}", path, lineno) from None
        if not np.isfinite(values).all():
            raise DatasetError("NaN or inf in the pose", path, lineno)
        norm = float(np.linalg.norm(values[3:]))
        if not QUATERNION_NORM[0] <= norm <= QUATERNION_NORM[1]:
            raise DatasetError(f"the quaternion (w p q r) has norm {norm:.4g}, not a rotation's (1; "
                               f"{QUATERNION_NORM[0]:g} to {QUATERNION_NORM[1]:g} is normalised)", path, lineno)
        if image in seen:
            raise DatasetError(f"{image} listed twice (first on line {seen[image]})", path, lineno)
        seen[image] = lineno
        out.append((image, lineno, values[:3], values[3:] / norm))
    if not out:
        raise DatasetError("lists no frame (three header lines, then 'SEQUENCE/FILE x y z w p q r' lines)", path)
    return out


def camera_to_world(centres: np.ndarray, q_world_to_camera: np.ndarray) -> np.ndarray:
    """Camera-to-world poses ``[R^T | c]`` of camera centres ``c`` (N, 3) and the quaternions (w, x, y, z) of the
    world-to-camera rotations ``R`` (N, 4) -> (N, 4, 4)."""
    return make_pose(np.swapaxes(quat_to_matrix(q_world_to_camera), -1, -2), centres)


def far_frames(path: Path, entries: list, max_distance_m: float | None) -> set[int]:
    """The entries (indices) whose centre lies over ``max_distance_m`` from the file's median centre, warned about."""
    if max_distance_m is None or not entries:
        return set()
    centres = np.stack([e[2] for e in entries])
    dist = np.linalg.norm(centres - np.median(centres, axis=0), axis=1)
    far = np.flatnonzero(dist > max_distance_m)
    if len(far):
        shown = ", ".join(f"line {entries[i][1]} {entries[i][0]} ({dist[i]:.3g} m)" for i in far[:3])
        more = f" and {len(far) - 3} more" if len(far) > 3 else ""
        log.warning("%s: skipped %d frame(s) whose camera centre lies over %g m from the others: %s%s (a pose the "
                    "reconstruction got wrong; max_distance_m=None keeps them)", path, len(far), max_distance_m,
                    shown, more)
    return {int(i) for i in far}


def read_cambridge(
    root: Path,
    scene: str,
    split: str = "train",
    sequences: list[str] | None = None,
    require_images: bool = True,
    max_distance_m: float | None = MAX_DISTANCE_M,
    focal: float | None = None,
    ground_truth: str = GROUND_TRUTHS[0],
) -> DatasetIndex:
    """Index of one split (or of the named ``sequences``) of a Cambridge Landmarks scene.

    Args:
        root: the folder holding the scene folders.
        scene: scene folder name (``KingsCollege``).
        split: ``train`` or ``test``: which pose file to read.
        sequences: sequence folders (``seq2``) or aliases to read instead of the whole file: their frames
            from the split's file, else from another pose file of the scene (``other_pose_files``).
        require_images: check that every frame's image exists.
        max_distance_m: skip frames whose centre lies farther than this from the file's median (None: none).
        focal: focal length in pixels at the images' size when the scene has no ``reconstruction.nvm`` and
            declares no intrinsics (default: a 60 degree horizontal field of view).
        ground_truth: ``dataset``, the pose files' poses (the only ground truth there is).

    Returns:
        A ``DatasetIndex`` whose frame ids are the file names' numbers.
    """
    root = Path(root)
    if ground_truth not in GROUND_TRUTHS:
        raise DatasetError(f"ground truth must be one of {', '.join(GROUND_TRUTHS)}, got {ground_truth!r}")
    scene_dir, meta = check_scene_folder(root, scene, split, "cambridge")
    aliases = dict(meta.aliases) if meta else {}
    path = pose_file(scene_dir, split)
    entries = read_pose_file(path)
    by_seq = _group(entries, far_frames(path, entries, max_distance_m))
    if sequences:
        wanted = resolve_sequences(sequences, aliases, paper={})
        seen_twice = [s for i, s in enumerate(wanted) if s in wanted[:i]]
        if seen_twice:
            raise DatasetError(f"sequence {seen_twice[0]} named twice")
        files = {path: by_seq}  # the split's own file first, then the others, each read when first needed
        others = iter(other_pose_files(scene_dir, split))
        chosen = {}
        for name in wanted:
            while not any(name in seqs for seqs in files.values()):
                other = next(others, None)
                if other is None:
                    there = ", ".join(dict.fromkeys(s for seqs in files.values() for s in seqs)) or "none"
                    raise NoSuchSequence(f"sequence {name!r} is not listed in {', '.join(p.name for p in files)} "
                                       f"(sequences there: {there})", scene_dir)
                entries_there = read_pose_file(other)
                files[other] = _group(entries_there, far_frames(other, entries_there, max_distance_m))
            src = next(p for p, seqs in files.items() if name in seqs)
            chosen[name] = (src, files[src][name])
    else:
        chosen = {name: (path, rows) for name, rows in by_seq.items()}
    seqs = [_sequence(scene_dir, name, src, rows, require_images) for name, (src, rows) in chosen.items()]
    intrinsics = (meta.intrinsics_or(default_intrinsics(scene_dir, seqs, focal)) if meta
                  else default_intrinsics(scene_dir, seqs, focal))
    return DatasetIndex(kind="cambridge", root=root, scene=scene, split=split, sequences=seqs,
                        intrinsics=intrinsics, aliases=aliases, metadata=asdict(meta) if meta else {})


def _group(entries: list, skipped: set[int]) -> dict[str, list]:
    """Entries by sequence folder, in the order the sequences first appear; the skipped ones counted apart."""
    out: dict[str, list] = {}
    for i, e in enumerate(entries):
        out.setdefault(e[0].split("/")[0], []).append((e, i in skipped))
    return out


def _sequence(scene_dir: Path, name: str, src: Path, rows: list, require_images: bool) -> Sequence:
    kept = [e for e, skip in rows if not skip]
    ids: dict[int, tuple[str, int]] = {}
    for image, lineno, _, _ in kept:
        n = frame_id(image)
        if n is None:
            raise DatasetError(f"{image}: the file name holds no frame number", src, lineno)
        if n in ids:
            raise DatasetError(f"{image} has the frame number of {ids[n][0]} (line {ids[n][1]})", src, lineno)
        ids[n] = (image, lineno)
    order = sorted(range(len(kept)), key=lambda k: frame_id(kept[k][0]))
    kept = [kept[k] for k in order]
    paths = [scene_dir / e[0] for e in kept]
    if require_images:
        for (image, lineno, _, _), p in zip(kept, paths):
            if not p.is_file():
                raise DatasetError(f"lists image {image}, which is not in {scene_dir}", src, lineno)
    poses = (camera_to_world(np.stack([e[2] for e in kept]), np.stack([e[3] for e in kept])) if kept
             else np.zeros((0, 4, 4)))
    return Sequence(name=name, frame_ids=np.array([frame_id(e[0]) for e in kept], dtype=np.int64),
                    image_paths=paths, poses=poses, dropped=len(rows) - len(kept))


def default_intrinsics(scene_dir: Path, seqs: list[Sequence], focal: float | None = None) -> Intrinsics:
    """Principal point at the centre; the focal length of ``reconstruction.nvm``, else ``focal``, else nominal."""
    width, height = NATIVE_SIZE
    first = next((p for s in seqs for p in s.image_paths if p.is_file()), None)
    if first is not None:
        width, height = png_size(first) or (width, height)
    if focal is None:
        nvm = nvm_focal(scene_dir / NVM_FILE)
        focal = (nvm * width / NATIVE_SIZE[0] if nvm is not None
                 else width / (2 * math.tan(math.radians(NOMINAL_HFOV_DEG / 2))))
    return Intrinsics(fx=focal, fy=focal, cx=width / 2, cy=height / 2, width=width, height=height)


def nvm_focal(path: Path) -> float | None:
    """The median focal length of the cameras of an NVM_V3 file (``<image> <focal> <qw qx qy qz> <cx cy cz>
    <radial> 0`` after the camera count), reading only the camera lines; None when there is no file.
    ``DatasetError`` naming the line when it is not such a file."""
    path = Path(path)
    if not path.is_file():
        return None
    focals: list[float] = []
    count = None
    with open(path, errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            fields = line.split()
            if lineno == 1:
                if not line.startswith("NVM_V3"):
                    raise DatasetError("not an NVM_V3 file (its first line does not start with NVM_V3)", path, 1)
                continue
            if not fields:
                continue
            try:
                if count is None:
                    count = int(fields[0])
                    continue
                focals.append(float(fields[1]))
            except (ValueError, IndexError):
                raise DatasetError("expected the camera count, then '<image> <focal> ...' lines", path,
                                   lineno) from None
            if len(focals) == count:
                break
    if not focals or not all(math.isfinite(f) and f > 0 for f in focals):
        raise DatasetError("no camera with a positive focal length", path)
    return float(np.median(focals))


def png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG's header, None when the file is not a PNG."""
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", head[16:24])


def load_image(path: Path) -> np.ndarray:
    """A frame's image as (H, W, 3) uint8 RGB (PNGs, as 7-Scenes' colour images are read)."""
    return load_rgb(path)


def looks_like_scene(path: Path) -> bool:
    """A Cambridge Landmarks scene folder holds ``dataset_train.txt`` or ``dataset_test.txt``."""
    return any((path / name).is_file() for name in POSE_FILES.values())


def is_sequence_folder(path: Path) -> bool:
    """A Cambridge Landmarks sequence folder holds the frames' PNGs."""
    return any(path.glob("*.png"))


def _looks_like_frame(line: str) -> bool:
    fields = line.split()
    return len(fields) == 8 and "/" in fields[0] and all(_is_float(v) for v in fields[1:])


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


#: Outdoor scenes tens to hundreds of metres across: positions normalised as RobotCar's are. Poses are the
#: optical camera's in the reconstruction's world, shown as they are (its up estimated from the cameras).
CAMBRIDGE = DatasetFormat(
    name="cambridge", title="Cambridge Landmarks", read=read_cambridge,
    image_loader=plain_image_loader(load_image, "Cambridge Landmarks"), looks_like_scene=looks_like_scene,
    is_sequence_folder=is_sequence_folder, normalises_translation=True, ground_truths=GROUND_TRUTHS,
    # the AtLoc paper has no Cambridge table: median per scene, as 7-Scenes'
    tables=StandardTables(HLOC_OUTDOOR, "no AtLoc table for Cambridge Landmarks: median errors per scene", ("median",),
                          {"KingsCollege": "King's College", "OldHospital": "Old Hospital",
                           "ShopFacade": "Shop Façade", "StMarysChurch": "St Mary's Church",
                           "GreatCourt": "Great Court", "Street": "Street"}),
)
FORMAT = CAMBRIDGE
