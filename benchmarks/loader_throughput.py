"""Training-loader throughput: random 256x256 crops/s with one DataLoader worker, no model.

Compares, in the same run and on the same frames:

- baseline: what the original pipeline does per sample — decode the PNG,
  resize the short side to 256, random crop, (RobotCar) torchvision
  ColorJitter, to a float tensor;
- store: crops from the cached, pre-resized uint8 store (``ImageStore``),
  uint8 batches, normalised afterwards in one vectorised op;
- store + jitter: the same with the OpenCV colour jitter.

Frames are 640x480 PNGs made from scikit-image's sample photographs.

    python benchmarks/loader_throughput.py [--frames 400] [--batches 12]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torchvision.transforms.v2 as T
from torch.utils.data import DataLoader, Dataset

from atloc.data.datasets import PoseDataset
from atloc.data.image_store import ImageStore, resize_short_side
from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.data.stats import PoseStats
from atloc.data.transforms import ColorJitter, ImageNormalizer, ImageStats

CROP = 256


def load_rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def make_frames(folder: Path, n: int) -> DatasetIndex:
    from skimage import data

    photos = [data.astronaut(), data.chelsea(), data.coffee(), data.rocket(), data.immunohistochemistry()]
    rng = np.random.default_rng(0)
    paths = []
    for i in range(n):
        photo = cv2.resize(photos[i % len(photos)], (640, 480))
        noisy = np.clip(photo.astype(np.int16) + rng.integers(-8, 9, photo.shape), 0, 255).astype(np.uint8)
        p = folder / f"frame-{i:06d}.color.png"
        cv2.imwrite(str(p), cv2.cvtColor(noisy, cv2.COLOR_RGB2BGR))
        paths.append(p)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.arange(n)
    seq = Sequence("seq-01", np.arange(n), paths, poses)
    return DatasetIndex("7scenes", folder, "bench", "train", [seq], Intrinsics(525, 525, 320, 240, 640, 480))


class BaselineDataset(Dataset):
    """Decode + resize + crop (+ torchvision ColorJitter) per sample, as the original loader."""

    def __init__(self, paths: list[Path], jitter: bool, size: int = CROP):
        self.paths, self.size = paths, size
        self.jitter = T.ColorJitter(0.7, 0.7, 0.7, 0.5) if jitter else None

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int):
        size = self.size
        image = resize_short_side(load_rgb(self.paths[i]), size)
        r = np.random.randint(0, image.shape[0] - size + 1)
        c = np.random.randint(0, image.shape[1] - size + 1)
        x = torch.from_numpy(np.ascontiguousarray(image[r:r + size, c:c + size])).permute(2, 0, 1)
        if self.jitter is not None:
            x = self.jitter(x)
        return {"image": x.float() / 255}


def crops_per_second(dataset: Dataset, batches: int, batch_size: int, normalizer=None) -> float:
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=True, num_workers=1, persistent_workers=False,
                        generator=torch.Generator().manual_seed(0))
    it = iter(loader)
    next(it)  # worker start-up is not throughput
    start = time.perf_counter()
    n = 0
    for _ in range(batches):
        batch = next(it)
        x = batch["image"]
        if normalizer is not None:
            x = normalizer(x)
        n += x.shape[0]
    return n / (time.perf_counter() - start)


def main(frames: int = 400, batches: int = 12, batch_size: int = 32) -> dict[str, float]:
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        index = make_frames(Path(tmp), frames)
        t0 = time.perf_counter()
        store = ImageStore.for_index(index, 256, cache_dir=Path(tmp) / "cache", loader=load_rgb)
        build_s = time.perf_counter() - t0
        stats = PoseStats.from_index(index)
        norm = ImageNormalizer(ImageStats.from_images(store.images))
        results = {
            "baseline": crops_per_second(BaselineDataset(index.image_paths, False), batches, batch_size),
            "store": crops_per_second(PoseDataset(index, store, stats, CROP, True), batches, batch_size, norm),
            "baseline+jitter": crops_per_second(BaselineDataset(index.image_paths, True), batches, batch_size),
            "store+jitter": crops_per_second(PoseDataset(index, store, stats, CROP, True, jitter=ColorJitter()),
                                             batches, batch_size, norm),
        }
    print(f"store build: {frames} frames 640x480 -> 341x256 in {build_s:.1f} s ({frames / build_s:.0f} frames/s)")
    print(f"{'loader (1 worker, crop 256)':30s} {'crops/s':>9s} {'vs baseline':>12s}")
    for name in ("baseline", "store", "baseline+jitter", "store+jitter"):
        base = results["baseline+jitter" if "jitter" in name else "baseline"]
        print(f"{name:30s} {results[name]:9.0f} {results[name] / base:11.1f}x")
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--batches", type=int, default=12)
    parser.add_argument("--batch-size", type=int, default=32)
    args = parser.parse_args()
    main(args.frames, args.batches, args.batch_size)
