"""What identifying an image costs: ``os.stat`` (the image store's key) against hashing the file's bytes.

Writes ``--files`` 1280x960 greyscale PNGs like RobotCar's raw Bayer frames
(smooth structure plus noise, about 1 MB each) into ``--folder``, reads them
once so the page cache holds them, then times a ``stat`` of each against a
SHA-256 of each file's bytes. The image store keys each frame by its stat
(size, mtime, ctime, inode: ``atloc.data.image_store.store_key``); hashing
would catch the same in-place rewrites at the second cost, per frame, every
time a key is made.

    python benchmarks/store_key_cost.py
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def write_pngs(folder: Path, count: int, seed: int = 0) -> list[Path]:
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.integers(0, 255, (120, 160), dtype=np.uint8), (1280, 960), interpolation=cv2.INTER_CUBIC)
    paths = []
    for i in range(count):
        image = (base.astype(np.int16) + rng.integers(-20, 20, base.shape)).clip(0, 255).astype(np.uint8)
        path = folder / f"{i:05d}.png"
        cv2.imwrite(str(path), image)
        paths.append(path)
    return paths


def per_file_seconds(fn, paths: list[Path], repeats: int = 3) -> float:
    """The best of ``repeats`` passes over ``paths``, per file."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for p in paths:
            fn(p)
        best = min(best, (time.perf_counter() - start) / len(paths))
    return best


def main(files: int = 200, folder: Path | None = None) -> dict[str, float]:
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        paths = write_pngs(Path(tmp), files)
        for p in paths:
            p.read_bytes()  # into the page cache: the hash is timed at its cheapest
        mb = float(np.mean([p.stat().st_size for p in paths])) / 1e6
        stat_s = per_file_seconds(os.stat, paths)
        hash_s = per_file_seconds(lambda p: hashlib.sha256(p.read_bytes()).digest(), paths)
    print(f"{files} PNGs of 1280x960, {mb:.2f} MB each: stat {stat_s * 1e6:.1f} us per file, SHA-256 of the bytes "
          f"{hash_s * 1e3:.2f} ms per file ({hash_s / stat_s:.0f}x); for 3,000 frames {3000 * stat_s * 1e3:.0f} ms "
          f"against {3000 * hash_s:.1f} s")
    return {"stat_s": stat_s, "hash_s": hash_s, "mb": mb}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=200)
    parser.add_argument("--folder", type=Path, default=None, help="where the scratch PNGs go (default: /tmp)")
    args = parser.parse_args()
    main(args.files, args.folder)
