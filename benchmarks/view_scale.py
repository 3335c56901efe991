"""Scale of the viewers: a 35,000-frame RobotCar sequence (a FULL drive) logged to Rerun, and shown in viser.

Generates a drive of ``--frames`` images at 16 Hz in the RobotCar on-disk
format (``stereo.timestamps`` and a 50 Hz ``gps/ins.csv`` with the real
header, written with ``atloc.data.synth.writers``) in a temporary folder, then
times, each with its peak resident memory (sampled every 5 ms) and the
recording's size:

1. reading the ground truth (``views.trajectory.open_dataset_view``, the real reader);
2. a ground-truth-only recording (``views.rerun_view.write_recording``);
3. a recording with a prediction (the truth plus a drifting error) and its
   per-frame errors, and ``--image-size`` synthetic images, every k-th logged
   by default (``rerun_view.default_image_every``);
4. building the viser scene of it (100 strided frustums, one segment set per path)
   and moving its frame slider.

    python benchmarks/view_scale.py                      # 35,000 frames
    python benchmarks/view_scale.py --frames 3000 --keep /tmp/vs
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import psutil

os.environ.setdefault("RERUN_ANALYTICS", "off")

IMAGE_HZ, INS_HZ = 16, 50
START_US = 1_418_127_662_000_000  # 2014-12-09 12:21 UTC, about when FULL1 was driven
UTM0 = np.array([5_735_000.0, 619_000.0, 70.0])


@contextmanager
def peak_rss(result: dict, key: str):
    """Sample this process's resident memory while the block runs; store the peak (MiB) and the time (s)."""
    proc = psutil.Process()
    peak = [proc.memory_info().rss]
    start_rss = peak[0]
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.005):
            peak[0] = max(peak[0], proc.memory_info().rss)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    t0 = time.perf_counter()
    try:
        yield
    finally:
        result[f"{key}_s"] = time.perf_counter() - t0
        done.set()
        thread.join()
        peak[0] = max(peak[0], proc.memory_info().rss)
        result[f"{key}_peak_mib"] = peak[0] / 2**20
        result[f"{key}_rise_mib"] = (peak[0] - start_rss) / 2**20


def drive(frames: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A smooth drive: INS timestamps (M,), positions (M, 3) (northing, easting, altitude), NED velocities (M, 3),
    roll/pitch/yaw (M, 3), at 50 Hz covering ``frames`` images at 16 Hz."""
    rng = np.random.default_rng(seed)
    duration_s = frames / IMAGE_HZ + 2.0
    t = np.arange(0.0, duration_s, 1.0 / INS_HZ)
    # heading: a slow random walk with turns; speed 5..12 m/s
    turn = np.convolve(rng.normal(0, 0.02, len(t)), np.ones(250) / 250, mode="same")
    yaw = np.cumsum(turn) + 0.3
    speed = 8.5 + 3.5 * np.sin(2 * np.pi * t / 180.0)
    vn, ve = speed * np.cos(yaw), speed * np.sin(yaw)
    north = UTM0[0] + np.cumsum(vn) / INS_HZ
    east = UTM0[1] + np.cumsum(ve) / INS_HZ
    alt = UTM0[2] + 5.0 * np.sin(2 * np.pi * t / 600.0)
    vd = -np.gradient(alt, 1.0 / INS_HZ)
    roll = 0.01 * np.sin(t / 7.0)
    pitch = np.arctan2(-vd, speed) + 0.005 * np.sin(t / 5.0)
    ts = START_US + np.round(t * 1e6).astype(np.int64)
    yaw_wrapped = (yaw + np.pi) % (2 * np.pi) - np.pi
    return ts, np.stack([north, east, alt], 1), np.stack([vn, ve, vd], 1), np.stack([roll, pitch, yaw_wrapped], 1)


def write_sequence(root: Path, frames: int, name: str = "2014-12-09-13-21-02") -> Path:
    """One RobotCar sequence folder under ``root/full``; returns the scene folder."""
    from atloc.data.synth.street import UTM_ZONE
    from atloc.data.synth.writers import write_ins_csv, write_stereo_timestamps

    ts, nea, vel, rpy = drive(frames)
    seq = root / "full" / name
    (seq / "gps").mkdir(parents=True)
    image_ts = START_US + 500_000 + np.arange(frames, dtype=np.int64) * (1_000_000 // IMAGE_HZ)
    write_stereo_timestamps(seq / "stereo.timestamps", image_ts)
    status = ["INS_SOLUTION_GOOD"] * len(ts)
    zeros = np.zeros(len(ts))
    write_ins_csv(seq / "gps" / "ins.csv", ts, status, zeros + 51.76, zeros - 1.26, nea[:, 0], nea[:, 1], nea[:, 2],
                  vel, rpy, UTM_ZONE)
    return root / "full"


def with_prediction(view, image_size: int, seed: int = 1):
    """The view with a prediction: the truth plus a slowly drifting position error and a small rotation error."""
    from scipy.spatial.transform import Rotation

    from views.trajectory import SequenceView

    rng = np.random.default_rng(seed)
    n = len(view)
    drift = np.cumsum(rng.normal(0, 0.4, (n, 3)), axis=0)  # a random walk, bounded to about 15 m
    drift = 15.0 * np.tanh(drift / 15.0) * np.array([1.0, 1.0, 0.1])
    jitter = Rotation.from_rotvec(rng.normal(0, 0.05, (n, 3)))
    pred = view.truth.copy()
    pred[:, :3, 3] += drift
    pred[:, :3, :3] = (jitter * Rotation.from_matrix(view.truth[:, :3, :3])).as_matrix()
    t_err = np.linalg.norm(drift, axis=1)
    r_err = np.degrees(jitter.magnitude())
    out: SequenceView = replace(view, prediction=pred, t_error_m=t_err, r_error_deg=r_err, model="synthetic")
    if image_size:
        from atloc.data.index import Intrinsics

        native = view.intrinsics
        out.intrinsics = native.scaled(image_size, round(image_size * native.height / native.width))
        h, w = out.intrinsics.height, out.intrinsics.width
        yy, xx = np.mgrid[0:h, 0:w]

        def images(rows: np.ndarray) -> np.ndarray:
            base = np.stack([xx * 255 // max(w - 1, 1), yy * 255 // max(h - 1, 1), np.zeros_like(xx)], -1)
            return np.stack([(base + int(r) % 256) % 256 for r in rows]).astype(np.uint8)

        out._images = images
        assert isinstance(out.intrinsics, Intrinsics)
    return out


def viser_scene(view, result: dict) -> None:
    import socket

    from views.viser_scene import DEFAULT_CAMERAS, Source, ViserScene
    from views.viser_view import start_server

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = start_server("127.0.0.1", port)
    try:
        src = Source("benchmark", dataset="robotcar", root=Path("."))
        src.view = lambda seq: view  # type: ignore[method-assign]
        src.sequences = lambda: {view.label: view.name}  # type: ignore[method-assign]
        scene = ViserScene(server, [src], DEFAULT_CAMERAS)
        with peak_rss(result, "viser_build"):
            scene.show("benchmark", view.name)
        t0 = time.perf_counter()
        for k in np.linspace(0, len(view) - 1, 50).astype(int):
            scene.slider.value = int(k)
        result["viser_slider_ms"] = 1000 * (time.perf_counter() - t0) / 50
    finally:
        server.stop()


def main(frames: int = 35_000, image_size: int = 64, keep: Path | None = None) -> dict:
    from atloc.cpu import cpu_model
    from views import rerun_view
    from views.trajectory import open_dataset_view

    result: dict = {"frames": frames}
    import pandas  # noqa: F401  (imports are not what is measured)
    import rerun  # noqa: F401
    import scipy.spatial.transform  # noqa: F401
    import viser  # noqa: F401
    tmp = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="view-scale-"))
    try:
        t0 = time.perf_counter()
        scene = write_sequence(tmp / "data", frames)
        result["generate_s"] = time.perf_counter() - t0
        seq = next(p.name for p in scene.iterdir())
        with peak_rss(result, "read"):
            view = open_dataset_view("robotcar", scene.parent, seq, scene="full")
        assert len(view) == frames, (len(view), frames)
        truth_file = tmp / "truth.rrd"
        with peak_rss(result, "log_truth"):
            rerun_view.write_recording(view, truth_file, progress=False)
        result["truth_mib"] = truth_file.stat().st_size / 2**20
        full = with_prediction(view, image_size)
        full_file = tmp / "prediction.rrd"
        with peak_rss(result, "log_prediction"):
            rerun_view.write_recording(full, full_file, progress=False)
        result["prediction_mib"] = full_file.stat().st_size / 2**20
        result["image_every"] = rerun_view.default_image_every(frames)
        result["images"] = len(range(0, frames, result["image_every"])) if image_size else 0
        result["strips"] = len(rerun_view.colour_runs(full.prediction[:, :3, 3],
                                                      full.error_scale().levels(full.t_error_m, rerun_view.LEVELS)))
        viser_scene(full, result)
    finally:
        if keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
    result["process_peak_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; {frames} frames "
          f"(generated RobotCar pose files in {result['generate_s']:.1f} s)")
    print(f"read ground truth (stereo.timestamps + 50 Hz ins.csv): {result['read_s']:6.2f} s, "
          f"peak RSS {result['read_peak_mib']:.0f} MiB")
    print(f"log ground truth only:       {result['log_truth_s']:6.2f} s, {result['truth_mib']:6.1f} MiB .rrd, "
          f"peak RSS {result['log_truth_peak_mib']:.0f} MiB (+{result['log_truth_rise_mib']:.0f})")
    print(f"log with prediction, errors, {result['images']} images ({image_size} px, 1 frame in "
          f"{result['image_every']}), {result['strips']} coloured strips: {result['log_prediction_s']:6.2f} s, "
          f"{result['prediction_mib']:6.1f} MiB .rrd, peak RSS {result['log_prediction_peak_mib']:.0f} MiB "
          f"(+{result['log_prediction_rise_mib']:.0f})")
    print(f"viser scene (100 frustums, both paths): built in {result['viser_build_s']:.2f} s "
          f"(+{result['viser_build_rise_mib']:.0f} MiB); slider step {result['viser_slider_ms']:.1f} ms")
    print(f"process peak RSS {result['process_peak_mib']:.0f} MiB")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=35_000)
    parser.add_argument("--image-size", type=int, default=64, help="width of the synthetic images (0: none)")
    parser.add_argument("--keep", type=Path, default=None, help="write the data and recordings here and keep them")
    args = parser.parse_args()
    main(args.frames, args.image_size, args.keep)
