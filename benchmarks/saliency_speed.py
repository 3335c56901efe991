"""Batched gradient x input against the original release's loop, same model, same frames, same threads.

The baseline is built the way the original release's saliency script works:
one frame at a time (batch 1), fp32, a full backward pass per frame (weight
gradients included), the map taken from the input's gradient. Ours:
``explain.saliency.saliency_maps`` on batches, weights frozen so backward
computes input gradients only. Both give the same maps (checked here).
Also times IntegratedGradients (32 steps) on one frame. Medians of
``--repeats`` runs; prints the CPU, its flags that matter and the threads.

    python benchmarks/saliency_speed.py --run runs/demo/atloc --seq LOOP1
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from atloc.cpu import cpu_model, cpu_speed_flags
from atloc.runs import open_run
from explain.cache import frame_batches, open_sequence
from explain.map_normalisation import normalise_maps
from explain.method_options import MethodOptions
from explain.saliency_methods import saliency_maps
from explain.saliency_targets import target_values


def baseline_maps(model: torch.nn.Module, images: torch.Tensor, target: str) -> torch.Tensor:
    """The original loop: per frame, forward, backward through everything, |grad * x| max over channels."""
    maps = []
    for i in range(len(images)):
        x = images[i:i + 1].clone().requires_grad_(True)
        model.zero_grad()
        target_values(model(x), target).sum().backward()
        maps.append((x.grad * x).abs().amax(dim=1))
    return normalise_maps(torch.cat(maps).detach())


def timed(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(run: Path, seq: str = "LOOP1", frames: int = 64, batch_size: int = 64, target: str = "t_norm",
         repeats: int = 5) -> dict[str, float]:
    opened = open_run(run)
    ref = open_sequence(opened, seq)
    _, _, images = next(frame_batches(ref, frames))
    model = opened.model.eval()
    print(f"CPU: {cpu_model()}; flags: {' '.join(cpu_speed_flags()) or 'none of avx2 avx512f avx512_bf16 amx'}")
    print(f"threads {torch.get_num_threads()}, torch {torch.__version__}, fp32, {len(images)} frames of "
          f"{tuple(images.shape[-2:])}, {opened.model_name}, target {target}, medians of {repeats}")
    saliency_maps(model, images[:8], "gradxinput", target)  # warm-up: oneDNN builds its kernels once
    base_s, base = timed(lambda: baseline_maps(model, images, target), repeats)
    ours_s, ours = timed(lambda: torch.cat([saliency_maps(model, images[i:i + batch_size], "gradxinput", target)
                                            for i in range(0, len(images), batch_size)]), repeats)
    diff = (ours - base).abs().max().item()
    ig_s, _ = timed(lambda: saliency_maps(model, images[:1], "integrated_gradients", target,
                                          options=MethodOptions(ig_steps=32)), repeats)
    n = len(images)
    print(f"original loop (batch 1, full backward): {1000 * base_s / n:7.2f} ms/frame")
    print(f"batched, input gradients only (b{batch_size}): {1000 * ours_s / n:7.2f} ms/frame")
    print(f"speed-up: {base_s / ours_s:.2f}x   (largest map difference {diff:.1e})")
    print(f"IntegratedGradients, 32 steps, one frame: {ig_s:.3f} s")
    return {"baseline_ms": 1000 * base_s / n, "ours_ms": 1000 * ours_s / n, "speedup": base_s / ours_s,
            "ig_s": ig_s, "max_diff": diff}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--seq", default="LOOP1")
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--target", default="t_norm")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    main(args.run, args.seq, args.frames, args.batch_size, args.target, args.repeats)
