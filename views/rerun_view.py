"""A Rerun recording of one sequence: ground-truth and predicted paths, the camera per frame, the errors.

    python -m views.rerun_view --run runs/demo/atloc --seq LOOP1          # -> runs/demo/atloc/views/LOOP1_....rrd
    python -m views.rerun_view --dataset robotcar --root ../shared/data/robotcar/loop --seq 2014-06-26-08-53-56
    rerun runs/demo/atloc/views/LOOP1_....rrd                              # open it (or pass --spawn / --serve)

Entity paths (timeline ``frame``: the row of the frame in the sequence; RobotCar
also ``time``, the image timestamp)::

    world                          ViewCoordinates: the display frame (east-north-up for RobotCar)
    world/truth                    LineStrips3D, static: the ground-truth path, one strip
    world/prediction               LineStrips3D, static: the predicted path, coloured by position error
                                   (one strip per run of frames of one colour level)
    world/prediction/frames        Points3D, static: each predicted position, coloured by its error
    world/camera                   Transform3D per frame: the ground-truth camera (optical camera-to-world)
    world/camera/image             Pinhole (static; the dataset's intrinsics, of the crop shown) + the
                                   image, every ``image_every``-th frame
    world/camera_pred              Transform3D per frame: the predicted camera
    world/camera_pred/frustum      LineStrips3D, static: its frustum, in camera coordinates
    world/error                    LineStrips3D per frame: the segment from the true to the predicted position
    errors/position_m              Scalars per frame
    errors/rotation_deg            Scalars per frame
    attention/<summary>            Scalars per frame (row_entropy, row_max, branch_ratio) when cached
    legend, legend/colorbar        TextDocument and colour bar of the error colours
    saliency                       the saliency of the frame's image, when the explain cache holds it: an image
                                   of its own 2D space (drawn larger than the crop, by
                                   ``explain.render.saliency_panels`` as the app and the PNGs draw it, with its
                                   colour bar), so not under the crop's pinhole

Camera convention: the Pinhole's ``camera_xyz`` is RDF (x right, y down, z
forward), and the Transform3D of ``world/camera`` maps those optical axes
into the world (``views.frames``); a world point p is seen at pixel
``K R^T (p - t)`` over its depth. The viewer does not draw the history of a
moving transform, so the paths are logged as static strips. Large sequences
stay light: transforms and scalars go in as columns (``send_columns``), and
images only every k-th frame (default: about 1,000 images per sequence).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import shutil
import subprocess
from functools import partial
from pathlib import Path
from urllib.parse import quote

import cv2
import numpy as np
from tqdm import tqdm

os.environ.setdefault("RERUN_ANALYTICS", "off")  # rerun-sdk's telemetry switch, read when it is imported
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402

from atloc.command import Command, add_progress_argument, add_seq_argument, positive_int, tcp_port
from atloc.errors import AtLocError
from atloc.fileio import atomic_path
from atloc.ports import check_port
from atloc.runs import open_run
from atloc.servers import run_until_stopped
from views import frames as fr
from views.flags import add_ground_truth_arguments
from views.trajectory import SequenceView, open_dataset_view, open_run_view, predicted_sequences

log = logging.getLogger(__name__)

#: At most this many images are logged per sequence by default (``--image-every`` overrides).
MAX_IMAGES = 1000

APP_ID = "atloc-view"
TRUTH_COLOR = (40, 200, 80)
PRED_CAMERA_COLOR = (255, 140, 0)
ERROR_COLOR = (230, 40, 40)
LEVELS = 24

_VIEW_COORDINATES = {"+x": "RIGHT_HAND_X_UP", "-x": "RIGHT_HAND_X_DOWN", "+y": "RIGHT_HAND_Y_UP",
                     "-y": "RIGHT_HAND_Y_DOWN", "+z": "RIGHT_HAND_Z_UP", "-z": "RIGHT_HAND_Z_DOWN"}


def default_image_every(n: int, max_images: int = MAX_IMAGES) -> int:
    """The stride that logs at most ``max_images`` of ``n`` images."""
    return max(1, math.ceil(n / max(1, max_images)))


def colour_runs(points: np.ndarray, levels: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """Split a polyline (N, 3) into strips of one colour level each, joined end to end. -> [(points (M, 3), level)].

    Segment i (from point i to i+1) takes the level of point i + 1's error
    rounded with point i's (the larger), so a jump to a large error shows
    where it starts.
    """
    n = len(points)
    if n < 2:
        return [(points, int(levels[0]))] if n else []
    seg = np.maximum(levels[:-1], levels[1:])
    cuts = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [n - 1]])
    return [(points[s:e + 1], int(seg[s])) for s, e in zip(starts, ends)]


def _encode_jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover
        raise AtLocError("could not encode an image as JPEG")
    return buf.tobytes()


def blueprint(view: SequenceView):
    """The default layout: the 3D scene, the camera's image (and saliency), the error plots, the legend."""
    side = [rrb.Spatial2DView(name="camera image", origin="world/camera/image", contents=["$origin"])]
    if view.saliency_name:
        side.append(rrb.Spatial2DView(name=f"saliency ({view.saliency_name})", origin="saliency"))
    images = rrb.Horizontal(*side) if len(side) > 1 else side[0]
    plots = []
    if view.has_prediction:
        plots += [rrb.TimeSeriesView(name="position error (m)", origin="errors/position_m"),
                  rrb.TimeSeriesView(name="rotation error (deg)", origin="errors/rotation_deg")]
    if view.attention:
        plots.append(rrb.TimeSeriesView(name="attention summaries", origin="attention"))
    right = [images, *plots]
    if view.has_prediction:
        right.append(rrb.Horizontal(rrb.TextDocumentView(name="legend", origin="legend", contents=["$origin"]),
                                    rrb.Spatial2DView(name="colour bar", origin="legend/colorbar")))
    scene = rrb.Spatial3DView(name=f"{view.label}: trajectory", origin="world", contents=["+ $origin/**"])
    return rrb.Blueprint(rrb.Horizontal(scene, rrb.Vertical(*right), column_shares=[3, 2]),
                         rrb.TimePanel(state="expanded"), collapse_panels=False)


def log_sequence(rec, view: SequenceView, image_every: int | None = None, progress: bool = True) -> dict:
    """Log ``view`` to the recording stream ``rec`` (module docstring); returns what was logged (counts)."""
    n = len(view)
    rows = np.arange(n, dtype=np.int64)
    indexes = [rr.TimeColumn("frame", sequence=rows)]
    if view.timestamps_us is not None:
        indexes.append(rr.TimeColumn("time", timestamp=view.timestamps_us.astype("datetime64[us]")))
    counts = {"frames": n}

    up = fr.up_name(view.up)
    rec.log("world", getattr(rr.ViewCoordinates, _VIEW_COORDINATES[up]), static=True)
    truth_t = view.truth[:, :3, 3].astype(np.float32)
    rec.log("world/truth", rr.LineStrips3D([truth_t], colors=[TRUTH_COLOR], radii=rr.Radius.ui_points(2.0),
                                           labels=["ground truth"]), static=True)

    # the ground-truth camera: one Transform3D per frame, a static pinhole below it
    K, w, h = view.intrinsics.matrix(), view.intrinsics.width, view.intrinsics.height
    depth = view.frustum_depth()
    rec.send_columns("world/camera", indexes=indexes, columns=rr.Transform3D.columns(
        translation=truth_t, mat3x3=view.truth[:, :3, :3].astype(np.float32)))
    rec.log("world/camera/image", rr.Pinhole(image_from_camera=K, resolution=[w, h], camera_xyz=rr.ViewCoordinates.RDF,
                                             image_plane_distance=depth, color=TRUTH_COLOR), static=True)

    if view.has_prediction:
        scale = view.error_scale()
        pred_t = view.prediction[:, :3, 3].astype(np.float32)
        levels = scale.levels(view.t_error_m, LEVELS)
        palette = scale.level_colors(LEVELS)
        runs = colour_runs(pred_t, levels)
        rec.log("world/prediction", rr.LineStrips3D([p for p, _ in runs], colors=[palette[k] for _, k in runs],
                                                    radii=rr.Radius.ui_points(2.0)), static=True)
        rec.log("world/prediction/frames", rr.Points3D(pred_t, colors=scale.colors(view.t_error_m),
                                                       radii=rr.Radius.ui_points(2.5)), static=True)
        counts["prediction_strips"] = len(runs)
        rec.send_columns("world/camera_pred", indexes=indexes, columns=rr.Transform3D.columns(
            translation=pred_t, mat3x3=view.prediction[:, :3, :3].astype(np.float32)))
        frustum = fr.frustum_segments(K, w, h, depth).astype(np.float32)
        rec.log("world/camera_pred/frustum", rr.LineStrips3D(list(frustum), colors=[PRED_CAMERA_COLOR],
                                                             radii=rr.Radius.ui_points(1.5)), static=True)
        segments = np.stack([truth_t, pred_t], axis=1)  # (N, 2, 3)
        rec.log("world/error", rr.LineStrips3D([], colors=[ERROR_COLOR], radii=rr.Radius.ui_points(1.0)), static=True)
        rec.send_columns("world/error", indexes=indexes,
                         columns=rr.LineStrips3D.columns(strips=segments).partition(np.ones(n, np.int64)))
        for name, values, colour, label in (("position_m", view.t_error_m, (230, 90, 40), "position error (m)"),
                                            ("rotation_deg", view.r_error_deg, (60, 110, 230), "rotation error (deg)")):
            rec.log(f"errors/{name}", rr.SeriesLines(colors=[colour], names=[label]), static=True)
            rec.send_columns(f"errors/{name}", indexes=indexes,
                             columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)))
        rec.log("legend", rr.TextDocument(
            scale.legend_markdown("predicted path") + "\n\nGreen: ground truth; orange frustum: predicted camera; "
            "red segment: the current frame's position error.", media_type=rr.MediaType.MARKDOWN), static=True)
        rec.log("legend/colorbar", rr.Image(scale.legend_image(title="position error")), static=True)
    for name, values in view.attention.items():
        rec.log(f"attention/{name}", rr.SeriesLines(names=[name]), static=True)
        rec.send_columns(f"attention/{name}", indexes=indexes, columns=rr.Scalars.columns(scalars=values))
    counts["attention"] = sorted(view.attention)

    counts["images"] = counts["saliency"] = 0
    if view.has_images:
        every = image_every or default_image_every(n)
        shown = rows[::every]
        batch = 64
        bar = tqdm(total=len(shown), disable=not progress, desc=f"images {view.label}", unit="image", leave=False)
        for start in range(0, len(shown), batch):
            chunk = shown[start:start + batch]
            imgs = view.images(chunk)
            over, held = view.saliency(chunk)
            over_iter = iter(over)
            for k, i in enumerate(chunk):
                rec.set_time("frame", sequence=int(i))
                if view.timestamps_us is not None:
                    rec.set_time("time", timestamp=np.datetime64(int(view.timestamps_us[i]), "us"))
                rec.log("world/camera/image", rr.EncodedImage(contents=_encode_jpeg(imgs[k]), media_type="image/jpeg"))
                counts["images"] += 1
                if held[k]:
                    rec.log("saliency",
                            rr.EncodedImage(contents=_encode_jpeg(next(over_iter)), media_type="image/jpeg"))
                    counts["saliency"] += 1
            bar.update(len(chunk))
        bar.close()
        counts["image_every"] = every
    return counts


def write_recording(view: SequenceView, path: Path, image_every: int | None = None, progress: bool = True) -> Path:
    """Write ``view`` as a .rrd file with its default blueprint, atomically; returns the path."""
    path = Path(path)
    if path.suffix != ".rrd":
        raise AtLocError(f"--save {path}: expected a .rrd file name")
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(APP_ID, recording_id=f"{view.stem}-{view.model or 'truth'}", send_properties=True)
        rec.save(tmp, default_blueprint=blueprint(view))
        rec.send_recording_name(f"{view.model or 'ground truth'}: {view.label}")
        counts = log_sequence(rec, view, image_every, progress)
        rec.flush()
        rec.disconnect()
    log.debug("%s: %s", path, counts)
    return path


# ---------------------------------------------------------------- opening it


def rerun_command() -> str:
    """The ``rerun`` viewer executable (installed with rerun-sdk)."""
    exe = shutil.which("rerun")
    if exe is None:
        raise AtLocError("the `rerun` command is not on PATH (it comes with `pip install rerun-sdk`)")
    return exe


def open_command(paths: list[Path]) -> str:
    """The command line that opens recordings in the native viewer."""
    return "rerun " + " ".join(str(p) for p in paths)


def spawn_viewer(paths: list[Path], host: str = "127.0.0.1") -> subprocess.Popen:
    """Open the recordings in the native Rerun viewer (a detached process; its server binds ``host``)."""
    return subprocess.Popen([rerun_command(), "--bind", host, *map(str, paths)], start_new_session=True)


def serve_web(paths: list[Path], host: str, port: int, web_port: int) -> int:
    """Serve the recordings to a browser (``rerun --serve-web``) until interrupted; returns its exit status."""
    cmd = [rerun_command(), "--serve-web", "--bind", host, "--port", str(port), "--web-viewer-port", str(web_port),
           *map(str, paths)]

    url = f"http://{host}:{web_port}/?url={quote(f'rerun+http://{host}:{port}/proxy', safe='')}"
    print(f"serving {len(paths)} recording(s): open {url} (Ctrl-C stops)", flush=True)
    # `rerun` is a wrapper that starts the viewer binary as its child: stopping the wrapper alone left the
    # server running, busy, for good; run_until_stopped stops both
    return run_until_stopped(cmd)


# ---------------------------------------------------------------- main


def main(run: Path | None = None, seq: list[str] | None = None, save: Path | None = None, spawn: bool = False,
         serve: bool = False, dataset: str | None = None, root: Path | None = None, scene: str | None = None,
         checkpoint: str = "auto", image_every: int | None = None, host: str = "127.0.0.1", port: int = 9876,
         web_port: int = 9090, progress: bool = True) -> list[Path]:
    """Write a recording per sequence (default ``RUN/views/<seq>.rrd``), and open or serve them on request.

    Args:
        run: a run directory (predictions from ``atloc eval``); or give ``dataset`` and ``root`` for ground truth alone.
        seq: sequences or aliases (default: every sequence of the run with predictions; one is needed with ``dataset``).
        save: the .rrd file to write (one sequence only).
        spawn: open the native viewer on the files; serve: serve them to a browser (blocks until Ctrl-C).
        dataset, root, scene: a dataset format (``robotcar``, ``7scenes``, ``cambridge``) and its folder, for a
            ground-truth-only recording (written to ``runs/views/<scene>/<seq>.rrd`` unless ``save``).
        checkpoint: which checkpoint's explain outputs to read (auto, best, last or a file).
        image_every: log every k-th image (default: at most 1,000 images per sequence).
        host, port, web_port: where ``serve`` listens (127.0.0.1 unless told otherwise).
    Returns the files written.
    """
    if (run is None) == (dataset is None):
        raise AtLocError("give a run directory, or --dataset and --root for ground truth alone (not both)")
    if spawn and serve:
        raise AtLocError("--spawn and --serve: choose one")
    if image_every is not None and image_every < 1:
        raise AtLocError(f"--image-every {image_every}: must be at least 1")
    if serve:
        check_port(host, port, "--port")
        check_port(host, web_port, "--web-port")
    if spawn or serve:
        rerun_command()
    if dataset is not None:
        if root is None or not seq:
            raise AtLocError("--dataset needs --root and --seq")
        if save is not None and len(seq) != 1:
            raise AtLocError(f"--save names one file: give one --seq, not {len(seq)}")
        views = [open_dataset_view(dataset, root, s, scene) for s in seq]
        targets = [Path(save) if save else Path("runs/views") / (scene or Path(root).name) / f"{v.stem}.rrd"
                   for v in views]
    else:
        opened = open_run(Path(run), checkpoint, load_model=False)
        names = list(seq) if seq else predicted_sequences(opened)
        if not names:
            raise AtLocError(f"{opened.dir.path}: no predictions (no {opened.dir.predictions}/*.csv); run "
                             f"`atloc eval {opened.dir.path} --seq SEQ` first")
        if save is not None and len(names) != 1:
            raise AtLocError(f"--save names one file: give one --seq, not {len(names)}")
        views = [open_run_view(opened, s) for s in names]
        targets = [Path(save) if save else opened.dir.path / "views" / f"{v.stem}.rrd" for v in views]
    written = []
    for view, target in zip(views, targets):
        written.append(write_recording(view, target, image_every, progress))
        print(f"{view.label}: {len(view)} frames -> {target}")
    print(f"open with: {open_command(written)}")
    if spawn:
        spawn_viewer(written, host)
    if serve:
        serve_web(written, host, port, web_port)
    return written


def add_flags(parser: argparse.ArgumentParser, positional_run: bool = False) -> None:
    """The flags of ``main``, one to one; ``positional_run``: the run as ``atloc view rerun`` takes it."""
    if positional_run:
        parser.add_argument("run", type=Path, nargs="?", default=None, help="run directory (omit with --dataset)")
    else:
        parser.add_argument("--run", type=Path, default=None, help="run directory (omit with --dataset)")
    add_seq_argument(parser, many=True, default="every sequence the run has predictions for")
    out = parser.add_mutually_exclusive_group()
    out.add_argument("--spawn", action="store_true", help="also open the native Rerun viewer on the files")
    out.add_argument("--serve", action="store_true", help="also serve them to a browser (rerun --serve-web)")
    parser.add_argument("--save", type=Path, default=None, metavar="FILE.rrd",
                        help="the file to write, for one sequence (default RUN/views/<seq>.rrd)")
    add_ground_truth_arguments(parser)
    parser.add_argument("--image-every", type=positive_int, default=None, metavar="K",
                        help=f"log every K-th image (default: at most {MAX_IMAGES} per sequence)")
    parser.add_argument("--host", default="127.0.0.1", help="address --serve binds (default 127.0.0.1)")
    parser.add_argument("--port", type=tcp_port, default=9876, help="gRPC port of --serve (default 9876)")
    parser.add_argument("--web-port", type=tcp_port, default=9090,
                        help="HTTP port of --serve's web viewer (default 9090)")
    add_progress_argument(parser)


COMMAND = Command(main, add_flags)
#: ``atloc view rerun``: the same flags, the run given positionally.
ATLOC_VIEW_COMMAND = Command(main, partial(add_flags, positional_run=True))

if __name__ == "__main__":
    COMMAND.run_as_main()
