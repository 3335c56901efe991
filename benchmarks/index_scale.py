"""Indexing a RobotCar-format drive from its pose files: time and peak memory at 5,000 to 35,000 frames.

A generated drive (``view_scale.write_sequence``: INS at 50 Hz, images at
16 Hz, pose files only) is indexed in a fresh process per measurement, so
the peak resident memory (``VmHWM``) is that of indexing beside the imports
(printed apart). Two readers, same files:

- ``sdk-style``: the dataset SDK's way (``interpolate_ins_poses``): the CSV
  read row by row, a 4x4 transform built per INS row, then per image a
  search for the two rows around it, linear position and slerped rotation;
- ``atloc``: ``atloc.data.robotcar.read_robotcar`` (vectorised NumPy and
  SciPy's ``Slerp``), as ``atloc data inspect`` and training use it.

Both give the same poses (checked, at the largest size). Medians of ``--repeats``.

    python benchmarks/index_scale.py --frames 5000 17500 35000
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

SEQ = "2014-12-09-13-21-02"


def sdk_style_poses(seq_dir: Path):
    """Poses (M, 4, 4) of every image timestamp, computed row by row and frame by frame like the SDK."""
    import bisect
    import csv
    import math

    import numpy as np
    from scipy.spatial.transform import Rotation

    stamps = [int(line.split()[0]) for line in (seq_dir / "stereo.timestamps").read_text().splitlines() if line]
    times, transforms = [], []
    with open(seq_dir / "gps" / "ins.csv") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        col = {name: i for i, name in enumerate(header)}
        for row in reader:
            times.append(int(row[col["timestamp"]]))
            r, p, y = (float(row[col[k]]) for k in ("roll", "pitch", "yaw"))
            cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
            T = np.eye(4)
            T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                         [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                         [-sp, cp * sr, cp * cr]]
            # (altitude, as atloc reads it, so the two agree; the SDK takes -down: docs/data.md)
            T[:3, 3] = [float(row[col["northing"]]), float(row[col["easting"]]), float(row[col["altitude"]])]
            transforms.append(T)
    poses = []
    for t in stamps:
        i = min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 2)
        a = (t - times[i]) / (times[i + 1] - times[i])
        q = Rotation.from_matrix(np.stack([transforms[i][:3, :3], transforms[i + 1][:3, :3]])).as_quat()
        if np.dot(q[0], q[1]) < 0:
            q[1] = -q[1]
        angle = math.acos(min(1.0, abs(float(np.dot(q[0], q[1])))))
        if angle < 1e-9:
            qi = q[0]
        else:
            qi = (math.sin((1 - a) * angle) * q[0] + math.sin(a * angle) * q[1]) / math.sin(angle)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(qi).as_matrix()
        T[:3, 3] = (1 - a) * transforms[i][:3, 3] + a * transforms[i + 1][:3, 3]
        poses.append(T)
    return np.stack(poses)


def peak_rss_mib() -> float:
    """This process's peak resident memory (VmHWM: ``ru_maxrss`` would carry the parent's peak over exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def worker(reader: str, root: Path, out: Path | None) -> dict:
    """Index once in this process; imports timed apart from the work."""
    import time

    t0 = time.perf_counter()
    import numpy as np  # noqa: F401

    from atloc.data.robotcar import read_robotcar
    imports_s = time.perf_counter() - t0
    rss_imports = peak_rss_mib()
    t0 = time.perf_counter()
    if reader == "atloc":
        index = read_robotcar(root, "full", sequences=[SEQ], require_images=False)
        poses, frames = index.poses, len(index)
    else:
        poses = sdk_style_poses(root / "full" / SEQ)
        frames = len(poses)
    work_s = time.perf_counter() - t0
    if out is not None:
        np.save(out, poses)
    return {"frames": frames, "imports_s": imports_s, "work_s": work_s, "rss_imports_mib": rss_imports,
            "peak_rss_mib": peak_rss_mib()}


def run_worker(reader: str, root: Path, out: Path | None = None) -> dict:
    cmd = [sys.executable, __file__, "--worker", reader, "--root", str(root)] + (["--save", str(out)] if out else [])
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(frame_counts: list[int], repeats: int = 5, readers: tuple[str, ...] = ("sdk-style", "atloc")) -> dict:
    import numpy as np

    from atloc.cpu import cpu_model, cpu_speed_flags  # (not in the workers: it imports torch)
    from view_scale import write_sequence

    print(f"CPU: {cpu_model()}; flags: {' '.join(cpu_speed_flags()) or 'none of avx2 avx512f avx512_bf16 amx'}")
    print(f"{'frames':>7s} {'reader':10s} {'index s':>8s} {'imports s':>9s} {'peak MiB':>9s} {'of it imports':>13s}")
    result: dict = {"cpu": cpu_model(), "sizes": {}}
    for n in frame_counts:
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp)
            write_sequence(root, n)
            for reader in readers:
                runs = [run_worker(reader, root) for _ in range(repeats)]
                cell = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
                result["sizes"].setdefault(str(n), {})[reader] = cell
                print(f"{n:7d} {reader:10s} {cell['work_s']:8.2f} {cell['imports_s']:9.2f} "
                      f"{cell['peak_rss_mib']:9.0f} {cell['rss_imports_mib']:13.0f}", flush=True)
            if n == max(frame_counts) and len(readers) == 2:
                a, b = root / "a.npy", root / "b.npy"
                run_worker(readers[0], root, a)
                run_worker(readers[1], root, b)
                diff = np.abs(np.load(a) - np.load(b))
                result["max_position_diff_m"] = float(diff[:, :3, 3].max())
                result["max_rotation_diff"] = float(diff[:, :3, :3].max())
                print(f"the readers agree: positions within {result['max_position_diff_m']:.2e} m, rotation "
                      f"entries within {result['max_rotation_diff']:.2e}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[5000, 17500, 35000])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--worker", choices=["atloc", "sdk-style"], help=argparse.SUPPRESS)
    parser.add_argument("--root", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--save", type=Path, help=argparse.SUPPRESS)
    a = parser.parse_args()
    if a.worker:
        print(json.dumps(worker(a.worker, a.root, a.save)))
    else:
        main(a.frames, a.repeats)
