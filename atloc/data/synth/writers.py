"""Writing generated scenes in the real on-disk formats, safely and in parallel.

- ``staging``: a scene is built in ``<out>/.<scene>.partial`` and renamed to
  ``<out>/<scene>`` only when complete (its ``atloc_dataset.json`` written
  last), so an interrupted run never leaves a folder that looks like a
  dataset.
- RobotCar files: ``stereo.timestamps``, ``gps/ins.csv`` (the real header),
  ``vo/vo.csv``, Bayer GBRG PNGs.
- 7-Scenes files: ``frame-NNNNNN.pose.txt`` in the original text layout,
  colour and depth PNGs, split files.
- Cambridge Landmarks files (either scene, ``--format cambridge``):
  ``dataset_train.txt`` / ``dataset_test.txt`` with the real header and
  ``seqN/frameNNNNN.png x y z w p q r`` lines, RGB PNGs; the probes'
  poses in ``dataset_probe.txt`` (which ``--seq`` reads, ``atloc.data.cambridge``).
- ``run_frames``, ``render_sequences``: render frames in worker processes
  (fork), in order, so the output does not depend on the number of workers.
- ``generator_record``: what ``atloc_dataset.json`` says about the run that
  wrote a scene; ``check_size``: the image size and frame count both generators accept.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any, Iterator, Protocol, Sequence

import cv2
import numpy as np
from tqdm import tqdm

from atloc import __version__
from atloc.data.bayer import mosaic_gbrg
from atloc.data.index import METADATA_FILE, DatasetMetadata, Intrinsics
from atloc.data.robotcar_ins import INS_HEADER
from atloc.errors import AtLocError

log = logging.getLogger(__name__)

VO_HEADER = "source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw"


# ---------------------------------------------------------------- output folder


@contextlib.contextmanager
def staging(out: Path, scene: str, overwrite: bool) -> Iterator[Path]:
    """Yield a fresh folder to build ``<out>/<scene>`` in; move it into place on success.

    An existing non-empty ``<out>/<scene>`` is an error unless ``overwrite``,
    and even then only a generated dataset (one with ``atloc_dataset.json``)
    is replaced: a folder the project did not write is never deleted.
    """
    out = Path(out)
    target = out / scene
    if not scene or "/" in scene or scene.startswith("."):
        raise AtLocError(f"--scene {scene!r}: expected a plain folder name")
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        if not overwrite:
            raise AtLocError(f"{target} already exists and is not empty; pass --overwrite to replace it")
        if not (target / METADATA_FILE).is_file():
            raise AtLocError(f"{target} is not a generated dataset (no {METADATA_FILE}); refusing to replace it")
    tmp = out / f".{scene}.partial"
    if tmp.exists():
        shutil.rmtree(tmp)  # left by an interrupted run; the name is ours
    tmp.mkdir(parents=True)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if target.exists():
        old = out / f".{scene}.old"
        if old.exists():
            shutil.rmtree(old)
        target.rename(old)
        tmp.rename(target)
        shutil.rmtree(old)
        log.info("replaced the existing %s", target)
    else:
        tmp.rename(target)


def generator_record(kind: str, out: Path, scene: str, seed: int, frames: int, width: int, height: int,
                     fmt: str | None = None, **more: Any) -> dict[str, Any]:
    """``DatasetMetadata.generator`` of a scene written by ``atloc synth <kind>``.

    The command that writes it again, its settings, the package version, the
    kind (as ``scene``), the format when it is not the scene's own (``fmt``) and what the scene adds (``more``).
    """
    fmt_flag = f" --format {fmt}" if fmt else ""
    extra = {"format": fmt} if fmt else {}
    return dict(command=f"atloc synth {kind} --out {out} --seed {seed} --frames {frames} "
                        f"--width {width} --height {height} --scene {scene}{fmt_flag}",
                seed=seed, frames=frames, width=width, height=height, version=__version__, scene=kind, **extra,
                **more)


def write_lines(path: Path, lines: Sequence[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{line}\n" for line in lines))


def write_scene_files(scene_dir: Path, fmt: str, intrinsics: Intrinsics, specs: Sequence[Any],
                      splits: dict[str, list[str]], generator: dict[str, Any],
                      folders: Sequence[str] | None = None) -> str:
    """The split files (file name -> sequence names) and ``atloc_dataset.json`` of a generated scene.

    ``specs`` are the sequence specs (``.name``, ``.alias``); the aliases go
    into the metadata, naming ``folders`` (one per spec; default the specs' names).
    Returns them as ``ALIAS=name, ...`` for the log line.
    """
    for name, lines in splits.items():
        write_lines(scene_dir / name, lines)
    aliases = {s.alias: f for s, f in zip(specs, folders or [s.name for s in specs]) if s.alias}
    DatasetMetadata(format=fmt, intrinsics=asdict(intrinsics), aliases=aliases, generator=generator).write(scene_dir)
    return ", ".join(f"{alias}={name}" for alias, name in aliases.items())


# ---------------------------------------------------------------- RobotCar


def write_bayer_png(path: Path, rgb: np.ndarray) -> None:
    """An RGB frame as the single-channel GBRG mosaic RobotCar stores. (H, W, 3) uint8."""
    if not cv2.imwrite(str(path), mosaic_gbrg(rgb)):
        raise AtLocError(f"{path}: could not write the image")


def check_size(width: int, height: int, frames: int) -> None:
    """Even sides of at least 16 pixels (the Bayer mosaic tiles 2x2) and at least 5 frames per training
    sequence, or an AtLocError naming the value."""
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise AtLocError(f"image size {width}x{height}: width and height must be even and at least 16")
    if frames < 5:
        raise AtLocError(f"--frames {frames}: at least 5 frames per training sequence")


def write_stereo_timestamps(path: Path, timestamps: np.ndarray) -> None:
    write_lines(path, [f"{int(t)} 1" for t in timestamps])


def write_ins_csv(path: Path, timestamps: np.ndarray, status: Sequence[str], lat: np.ndarray, lon: np.ndarray,
                  northing: np.ndarray, easting: np.ndarray, altitude: np.ndarray, velocity_ned: np.ndarray,
                  rpy: np.ndarray, utm_zone: str) -> None:
    """``gps/ins.csv`` with the real header; one row per timestamp (M,), velocities (M, 3), roll/pitch/yaw (M, 3)."""
    rows = [",".join(INS_HEADER)]
    for i in range(len(timestamps)):
        v, a = velocity_ned[i], rpy[i]
        rows.append(
            f"{int(timestamps[i])},{status[i]},{lat[i]:.6f},{lon[i]:.6f},{altitude[i]:.6f},{northing[i]:.6f},"
            f"{easting[i]:.6f},{-altitude[i]:.6f},{utm_zone},{v[0]:.6f},{v[1]:.6f},{v[2]:.6f},"
            f"{a[0]:.6f},{a[1]:.6f},{a[2]:.6f}"
        )
    write_lines(path, rows)


def write_vo_csv(path: Path, src: np.ndarray, dst: np.ndarray, xyz: np.ndarray, rpy: np.ndarray) -> None:
    """``vo/vo.csv``: relative poses between consecutive images, (M,) timestamps and (M, 3) values."""
    rows = [VO_HEADER]
    for i in range(len(src)):
        rows.append(f"{int(src[i])},{int(dst[i])}," + ",".join(f"{x:.6e}" for x in (*xyz[i], *rpy[i])))
    write_lines(path, rows)


# ---------------------------------------------------------------- 7-Scenes


def _e3(x: float) -> str:
    """``% .7e`` with a three-digit exponent, as the 7-Scenes pose files are printed."""
    mant, exp = f"{x: .7e}".split("e")
    return f"{mant}e{int(exp):+04d}"


def format_pose_txt(T: np.ndarray) -> str:
    """A 4x4 camera-to-world matrix in the 7-Scenes text layout (tab separated, trailing tab)."""
    return "".join("\t".join(_e3(float(x)) for x in row) + "\t\n" for row in np.asarray(T, np.float64))


def write_color_png(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise AtLocError(f"{path}: could not write the image")


def write_depth_png(path: Path, depth_m: np.ndarray) -> None:
    """z-depth in metres (H, W) -> uint16 millimetres, 0 where unknown (like 7-Scenes' Kinect maps)."""
    mm = np.where(np.isfinite(depth_m), np.round(depth_m * 1000.0), 0).clip(0, 65535).astype(np.uint16)
    if not cv2.imwrite(str(path), mm):
        raise AtLocError(f"{path}: could not write the image")


# ---------------------------------------------------------------- Cambridge Landmarks

#: The header of a Cambridge Landmarks pose file, as the dataset's files begin.
CAMBRIDGE_HEADER = ("Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]", "")
#: The pose file of each role of a generated sequence (the probes' only for ``--seq``).
CAMBRIDGE_POSE_FILES = {"train": "dataset_train.txt", "test": "dataset_test.txt", "probe": "dataset_probe.txt"}


def cambridge_folder(index: int) -> str:
    """The sequence folder of the ``index``-th (0-based) sequence: ``seq1``, ``seq2``, ..."""
    return f"seq{index + 1}"


def cambridge_image(frame: int) -> str:
    """The image of the ``frame``-th (0-based) frame of a sequence: ``frame00001.png``, ... (the frame id is 1 more)."""
    return f"frame{frame + 1:05d}.png"


def rotation_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (3, 3) (Shepperd's method: the largest of the
    four squares first, so no division by a small number)."""
    R = np.asarray(R, np.float64)
    t = np.trace(R)
    squares = np.array([1 + t, 1 + 2 * R[0, 0] - t, 1 + 2 * R[1, 1] - t, 1 + 2 * R[2, 2] - t])
    k = int(np.argmax(squares))
    q = np.empty(4)
    q[k] = np.sqrt(squares[k]) / 2
    d = 4 * q[k]
    if k == 0:
        q[1:] = (R[2, 1] - R[1, 2]) / d, (R[0, 2] - R[2, 0]) / d, (R[1, 0] - R[0, 1]) / d
    elif k == 1:
        q[0], q[2], q[3] = (R[2, 1] - R[1, 2]) / d, (R[0, 1] + R[1, 0]) / d, (R[0, 2] + R[2, 0]) / d
    elif k == 2:
        q[0], q[1], q[3] = (R[0, 2] - R[2, 0]) / d, (R[0, 1] + R[1, 0]) / d, (R[1, 2] + R[2, 1]) / d
    else:
        q[0], q[1], q[2] = (R[1, 0] - R[0, 1]) / d, (R[0, 2] + R[2, 0]) / d, (R[1, 2] + R[2, 1]) / d
    return q if q[0] >= 0 else -q


def cambridge_pose_line(image: str, cam_to_world: np.ndarray) -> str:
    """``image x y z w p q r`` of a camera-to-world pose (4, 4): the camera centre and the quaternion of the
    world-to-camera rotation, as the dataset's files hold them (``atloc.data.cambridge``), 6 decimals."""
    T = np.asarray(cam_to_world, np.float64)
    q = rotation_quaternion(T[:3, :3].T)
    return f"{image} " + " ".join(f"{v:.6f}" for v in (*T[:3, 3], *q))


def write_cambridge_poses(path: Path, lines: Sequence[str]) -> None:
    """A pose file: the header, then the frame lines."""
    write_lines(path, [*CAMBRIDGE_HEADER, *lines])


def write_cambridge_scene(scene_dir: Path, intrinsics: Intrinsics, specs: Sequence[Any],
                          lines: Sequence[Sequence[str]], generator: dict[str, Any], folders: Sequence[str]) -> str:
    """A generated scene's Cambridge files: one pose file per role (``CAMBRIDGE_POSE_FILES``) of its sequences'
    frame lines (``lines[i]``: sequence ``specs[i]``'s), and ``atloc_dataset.json``; returns the aliases
    (``write_scene_files``)."""
    for role, name in CAMBRIDGE_POSE_FILES.items():
        write_cambridge_poses(scene_dir / name, [ln for s, ls in zip(specs, lines) if s.role == role for ln in ls])
    return write_scene_files(scene_dir, "cambridge", intrinsics, specs, {}, generator, folders=folders)


# ---------------------------------------------------------------- parallel rendering


class FrameJob(Protocol):
    def render_frame(self, seq: int, frame: int) -> Any: ...


_JOB: FrameJob | None = None


def _run_task(task: tuple[int, int]) -> Any:
    assert _JOB is not None
    return _JOB.render_frame(*task)


def default_workers() -> int:
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return max(1, min(n, 8))


def run_frames(job: FrameJob, tasks: list[tuple[int, int]], workers: int | None, desc: str) -> list[Any]:
    """``job.render_frame(seq, frame)`` for every task, in order, with a progress bar.

    Workers are forked so they inherit the scene (textures, layout) without
    pickling it; each frame's randomness is seeded by (seed, sequence, frame)
    inside ``render_frame``, so results do not depend on ``workers``.
    """
    global _JOB
    workers = default_workers() if workers is None else max(1, workers)
    if "fork" not in multiprocessing.get_all_start_methods():
        workers = 1
    bar = dict(total=len(tasks), desc=desc, unit="frame", disable=None, leave=False)
    _JOB = job
    try:
        if workers == 1 or len(tasks) < 8:
            return [job.render_frame(*t) for t in tqdm(tasks, **bar)]
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            return list(tqdm(pool.imap(_run_task, tasks, chunksize=4), **bar))
    finally:
        _JOB = None


def render_sequences(job: FrameJob, frames: Sequence[int], workers: int | None, desc: str) -> list[list[Any]]:
    """``run_frames`` over all frames of all sequences (``frames[i]`` of sequence ``i``); the results by sequence."""
    tasks = [(i, k) for i, n in enumerate(frames) for k in range(n)]
    results = run_frames(job, tasks, workers, desc)
    return [[r for (s, _), r in zip(tasks, results) if s == i] for i in range(len(frames))]
