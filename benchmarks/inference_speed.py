"""Inference ms/image of AtLoc: the original release's way against our fast paths, and the FLOP-bound time.

Same model (random init, or a run's weights with ``--run``), same images, same
threads, one process. Paths, each at batch 1 and 8:

- ``original``: fp32, NCHW, ``torch.no_grad`` (the release's eval loop);
- ``channels_last``: fp32, channels-last memory, ``torch.inference_mode``;
- ``folded``: the same with each batch norm folded into its convolution
  (``atloc.models.resnet.fold_batch_norm``): what ``atloc eval`` runs in fp32;
- ``jit_freeze``: channels-last, traced and ``torch.jit.freeze``-d;
- ``bf16``: channels-last under bf16 autocast (the heads stay fp32);
- ``int8``: the encoder quantised with PyTorch's x86 backend (FX graph mode,
  per-channel weights, calibrated on the images), attention and heads fp32.

The FLOP-bound time is the forward pass's FLOPs (``torch.utils.flop_counter``)
over this CPU's measured fp32 peak (the best of a few 2048x2048 matmuls,
2 n^3 FLOPs each, at these threads); a path "within 1.3x" of it takes at most
1.3 times that. Each path's largest output difference from ``original`` is
printed beside its speed (relative to the largest output); with ``--run`` and ``--seq``, the median position
error of every path on that sequence too. Medians of ``--repeats`` runs.

    python benchmarks/inference_speed.py --crop 256
    python benchmarks/inference_speed.py --run runs/demo/atloc --seq LOOP1
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from atloc.cpu import cpu_model, cpu_speed_flags
from atloc.models import build_model
from atloc.models.resnet import fold_batch_norm

PATHS = ("original", "channels_last", "folded", "jit_freeze", "bf16", "int8")


def peak_fp32_gflops(n: int = 2048, repeats: int = 5) -> float:
    """The best GFLOP/s of fp32 n x n matmuls (2 n^3 FLOPs each) at the current threads."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = min(_timed(lambda: a @ b) for _ in range(repeats))
    return 2 * n ** 3 / best / 1e9


def forward_flops(model: torch.nn.Module, x: torch.Tensor) -> int:
    """FLOPs of one forward pass on ``x`` (a multiply-add counts 2)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        model(x)
    return int(counter.get_total_flops())


def _timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def quantise_encoder(model: torch.nn.Module, calibration: torch.Tensor) -> torch.nn.Module:
    """A copy of ``model`` whose ResNet encoder is int8 (x86 backend, FX graph mode), calibrated on the images."""
    from torch.ao.quantization import QConfigMapping, get_default_qconfig
    from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx

    torch.backends.quantized.engine = "x86"
    q = copy.deepcopy(model).eval()
    mapping = QConfigMapping().set_global(get_default_qconfig("x86"))
    prepared = prepare_fx(q.feature_extractor, mapping, example_inputs=(calibration[:1],))
    with torch.no_grad():
        for i in range(0, len(calibration), 8):
            prepared(calibration[i:i + 8])
    q.feature_extractor = convert_fx(prepared)
    return q


def build_paths(model: torch.nn.Module, example: torch.Tensor, calibration: torch.Tensor,
                names: tuple[str, ...] = PATHS) -> dict[str, Callable[[torch.Tensor], torch.Tensor]]:
    """Each path of ``names`` (and ``original``, the reference) as a function images (B, 3, H, W) -> outputs
    (B, 6) float32; only those are built (the int8 one calibrates, the frozen one traces)."""
    model = model.eval()

    def cl(x):
        return x.contiguous(memory_format=torch.channels_last)

    def run_in(mode, net, layout=cl, autocast=False):
        def fn(x):
            with mode():
                if autocast:
                    with torch.autocast("cpu", dtype=torch.bfloat16):
                        return net(layout(x)).float()
                return net(layout(x))
        return fn

    def fast():
        return copy.deepcopy(model).to(memory_format=torch.channels_last).eval()

    def frozen():
        with torch.no_grad():
            return torch.jit.freeze(torch.jit.trace(fast(), cl(example), check_trace=False))

    builders = {
        "original": lambda: run_in(torch.no_grad, model, layout=lambda x: x),
        "channels_last": lambda: run_in(torch.inference_mode, fast()),
        # what atloc eval runs in fp32
        "folded": lambda: run_in(torch.inference_mode,
                                 fold_batch_norm(copy.deepcopy(model).eval()).to(memory_format=torch.channels_last)),
        "jit_freeze": lambda: run_in(torch.inference_mode, frozen()),
        "bf16": lambda: run_in(torch.inference_mode, fast(), autocast=True),
        "int8": lambda: run_in(torch.inference_mode, quantise_encoder(model, calibration), layout=lambda x: x),
    }
    return {name: build() for name, build in builders.items() if name == "original" or name in names}


def ms_per_image(fn: Callable[[torch.Tensor], torch.Tensor], images: torch.Tensor, batch: int, repeats: int
                 ) -> float:
    """Median over ``repeats`` of the ms/image of running every image through ``fn`` in batches of ``batch``."""
    fn(images[:batch])  # warm-up: oneDNN selects and builds kernels per shape
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(0, len(images), batch):
            fn(images[i:i + batch])
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / len(images) * 1e3


def main(crop: int = 256, images: int = 16, repeats: int = 5, run: Path | None = None, seq: str | None = None,
         paths: tuple[str, ...] = PATHS, batches: tuple[int, ...] = (1, 8)) -> dict:
    torch.manual_seed(0)
    error_of: dict[str, float] = {}
    if run is not None:
        from atloc.runs import open_run
        from explain.cache import frame_batches, open_sequence

        opened = open_run(run)
        model = opened.model.eval()
        ref = open_sequence(opened, seq or "LOOP1")
        x = torch.cat([b for _, _, b in frame_batches(ref, 64)])
        crop = x.shape[-1]
    else:
        model = build_model("atloc", pretrained=False).eval()
        x = torch.randn(max(images, 8, *batches), 3, crop, crop)
    timed_images = x[:max(images, *batches)] if run is None else x[:max(images, 8, *batches)]
    fns = build_paths(model, x[:8], x[:64], tuple(paths))
    flops = forward_flops(model, x[:1])
    peak = peak_fp32_gflops()
    bound_ms = flops / (peak * 1e9) * 1e3
    print(f"CPU: {cpu_model()}; flags: {' '.join(cpu_speed_flags()) or 'none of avx2 avx512f avx512_bf16 amx'}; "
          f"threads {torch.get_num_threads()}; torch {torch.__version__}")
    print(f"AtLoc at {crop}x{crop}: {flops / 1e9:.2f} GFLOP per image; fp32 matmul peak {peak:.0f} GFLOP/s -> "
          f"FLOP-bound {bound_ms:.2f} ms/image; {len(timed_images)} images, medians of {repeats}")
    with torch.no_grad():
        reference = fns["original"](x[:8]).float()
    result: dict = {"cpu": cpu_model(), "flags": cpu_speed_flags(), "threads": torch.get_num_threads(),
                    "torch": torch.__version__, "crop": crop, "gflop": flops / 1e9, "peak_gflops": peak,
                    "bound_ms": bound_ms, "paths": {}}
    base = {}
    print(f"{'path':14s} {'batch':>5s} {'ms/image':>9s} {'vs original':>11s} {'/ FLOP-bound':>12s} {'max|dy|/max|y|':>14s}")
    for name in dict.fromkeys(("original", *paths)):  # the baseline first, for the ratios
        fn = fns[name]
        with torch.no_grad():
            diff = float((fn(x[:8]).float() - reference).abs().max() / reference.abs().max())
        if run is not None:
            from atloc.pose_metrics import FramePoses

            with torch.no_grad():
                out = torch.cat([fn(x[i:i + 64]).float() for i in range(0, len(x), 64)]).numpy()
            error_of[name] = float(np.median(FramePoses.from_outputs(out, ref.index, opened.stats.pose).t_error_m))
        for batch in batches:
            ms = ms_per_image(fn, timed_images, batch, repeats)
            if name == "original":
                base[batch] = ms
            result["paths"][f"{name}/b{batch}"] = {"ms": ms, "speedup": base[batch] / ms, "over_bound": ms / bound_ms,
                                                   "max_rel_diff": diff, "median_t_m": error_of.get(name)}
            print(f"{name:14s} {batch:5d} {ms:9.2f} {base[batch] / ms:10.2f}x {ms / bound_ms:11.2f}x {diff:14.2e}"
                  + (f"  median error {error_of[name]:.3f} m" if name in error_of else ""), flush=True)
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crop", type=int, default=256, help="image side without --run")
    parser.add_argument("--images", type=int, default=16, help="images timed per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--run", type=Path, default=None, help="a run: its weights and a sequence's frames")
    parser.add_argument("--seq", default=None, help="with --run: the sequence (default LOOP1)")
    parser.add_argument("--paths", nargs="+", default=list(PATHS), choices=PATHS)
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 8], help="batch sizes timed (atloc eval: 32)")
    a = parser.parse_args()
    main(a.crop, a.images, a.repeats, a.run, a.seq, tuple(a.paths), tuple(a.batches))
