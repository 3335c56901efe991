"""Training images/s: the original release's pipeline against ours, same model, images, batch and threads.

- ``original``: per sample, decode the PNG, resize the short side, random
  crop, torchvision ``ColorJitter(0.7, 0.7, 0.7, 0.5)``, to float; fp32,
  NCHW (``loader_throughput.BaselineDataset``);
- ``ours``: what ``atloc train`` does: crops of the decoded, resized uint8
  store (built once before training, its time printed apart), the OpenCV
  colour jitter, one batched normalisation, channels-last, fused Adam, and the
  precision ``--precision auto`` picks on this machine (``atloc.precision``; or
  ``--precision``). The allocator setting and the two-runs-at-once split are
  per process and measured apart, by ``train_levers.py``.

Both train AtLoc from the same random init with Adam and the learned-weight
loss, one DataLoader worker each. ``--steps`` timed steps after two warm-up
steps, medians of ``--repeats``. Frames are 640x480 PNGs made from
scikit-image's sample photographs.

    python benchmarks/train_speed.py --crop 256 --batch-size 8
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
import torchvision.transforms as T
from torch.utils.data import DataLoader

from atloc.data.datasets import PoseDataset
from atloc.data.image_store import ImageStore
from atloc.data.stats import PoseStats
from atloc.data.transforms import ColorJitter, ImageNormalizer, ImageStats
from atloc.cpu import cpu_model, cpu_speed_flags
from atloc.precision import autocast, resolve_precision
from atloc.losses import build_criterion
from atloc.models import build_model
from loader_throughput import BaselineDataset, load_rgb, make_frames


def images_per_second(loader: DataLoader, prepare, precision: str, channels_last: bool, steps: int,
                      fused: bool = False) -> float:
    """Full training steps (load, forward, loss, backward, Adam; ``fused``: the fused Adam ``atloc train`` uses)
    of AtLoc from a fixed init; images/s."""
    torch.manual_seed(0)
    model = build_model("atloc", pretrained=False).train()
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    criterion = build_criterion("atloc")
    optimizer = torch.optim.Adam(list(model.parameters()) + list(criterion.parameters()), lr=1e-4,
                                 fused=fused or None)
    it = iter(loader)
    n, start = 0, None
    for step in range(steps + 2):
        if step == 2:  # two warm-up steps: worker start, oneDNN kernel selection
            start, n = time.perf_counter(), 0
        batch = next(it)
        x = prepare(batch["image"])
        with autocast(precision, "cpu"):
            pred = model(x)
        loss = criterion(pred.float(), batch["target"].float()).total
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        n += x.shape[0]
    return n / (time.perf_counter() - start)


def main(crop: int = 256, batch_size: int = 8, steps: int = 3, repeats: int = 5, frames: int = 120,
         precision: str = "auto") -> dict:
    chosen = resolve_precision(precision, "cpu")
    with tempfile.TemporaryDirectory() as tmp:
        index = make_frames(Path(tmp), frames)
        t0 = time.perf_counter()
        store = ImageStore.for_index(index, crop, cache_dir=Path(tmp) / "cache", loader=load_rgb)
        build_s = time.perf_counter() - t0
        stats = PoseStats.from_index(index)
        image_stats = ImageStats.from_images(store.images)
        norm = ImageNormalizer(image_stats)
        per_sample = T.Normalize(image_stats.mean, image_stats.std)

        class Original(BaselineDataset):  # the same samples, normalised one by one, with a pose target
            def __getitem__(self, i):
                return {"image": per_sample(super().__getitem__(i)["image"]), "target": torch.zeros(6)}

        def loader(dataset):
            return DataLoader(dataset, batch_size=batch_size, shuffle=True, num_workers=1, drop_last=True,
                              generator=torch.Generator().manual_seed(0))

        ours_set = PoseDataset(index, store, stats, crop, True, jitter=ColorJitter())
        runs: dict[str, list[float]] = {"original": [], "ours": []}
        for _ in range(repeats):
            runs["original"].append(images_per_second(
                loader(Original(index.image_paths, True, crop)), lambda x: x, "fp32", False, steps))
            runs["ours"].append(images_per_second(
                loader(ours_set), lambda x: norm(x).contiguous(memory_format=torch.channels_last), chosen, True,
                steps, fused=True))
    print(f"CPU: {cpu_model()}; flags: {' '.join(cpu_speed_flags()) or 'none of avx2 avx512f avx512_bf16 amx'}; "
          f"threads {torch.get_num_threads()}; torch {torch.__version__}")
    print(f"AtLoc training, crop {crop}, batch {batch_size}, {steps} timed steps, medians of {repeats}; ours in "
          f"{chosen} (--precision {precision}); store build {build_s:.1f} s for {frames} frames")
    base = statistics.median(runs["original"])
    result = {"cpu": cpu_model(), "crop": crop, "batch": batch_size, "precision": chosen, "store_build_s": build_s}
    for name, values in runs.items():
        v = statistics.median(values)
        result[name] = v
        print(f"{name:10s} {v:7.2f} images/s  {v / base:5.2f}x  ({', '.join(f'{x:.2f}' for x in values)})")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crop", type=int, default=256)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--precision", default="auto", choices=["auto", "bf16", "fp32"])
    a = parser.parse_args()
    main(a.crop, a.batch_size, a.steps, a.repeats, a.frames, a.precision)
