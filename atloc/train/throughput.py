"""How many training images per second this machine runs, measured with a few timed steps.

Anything with a time budget (the demo) plans from this rather than from a
guess: machines of the same kind differ widely (AMX or AVX512-BF16 against
AVX2 only, where bf16 is emulated and slower than fp32; docs/benchmarks.md).
"""

from __future__ import annotations

import time

import torch

from atloc.memory import reuse_freed_memory
from atloc.precision import autocast
from atloc.losses import build_criterion
from atloc.models import build_model
from atloc.train.loop import make_optimizer


def measure_train_throughput(model_name: str, crop_size: int, batch_size: int, precision: str,
                             device: torch.device | str = "cpu", steps: int = 4, warmup: int = 2,
                             threads: int | None = None) -> float:
    """Images per second of full training steps (forward, loss, backward, Adam) on random images.

    The model, optimiser and allocator setting are those training uses (random
    init, channels-last, fused Adam); the first ``warmup`` steps (allocation,
    kernel selection) are not timed. ``threads``: CPU threads to measure with
    (a run trained beside others gets its share of the cores), restored after.
    """
    device = torch.device(device)
    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        return _measure(model_name, crop_size, batch_size, precision, device, steps, warmup)
    finally:
        torch.set_num_threads(before)


def _measure(model_name: str, crop_size: int, batch_size: int, precision: str, device: torch.device, steps: int,
             warmup: int) -> float:
    if device.type == "cpu":
        reuse_freed_memory()
    torch.manual_seed(0)
    model = build_model(model_name, pretrained=False).to(device).to(memory_format=torch.channels_last).train()
    criterion = build_criterion(model_name).to(device)
    optimizer = make_optimizer([{"params": list(model.parameters()) + list(criterion.parameters())}], 1e-4, device)
    shape = (batch_size, 3, 3, crop_size, crop_size) if model_name == "atloc-plus" else (batch_size, 3, crop_size,
                                                                                         crop_size)
    x = torch.randn(shape, device=device)
    if x.ndim == 4:
        x = x.contiguous(memory_format=torch.channels_last)
    y = torch.randn(*shape[:-3], 6, device=device)
    per_step = batch_size * (3 if model_name == "atloc-plus" else 1)

    def step() -> None:
        with autocast(precision, device):
            pred = model(x)
        loss = criterion(pred.float(), y).total
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    for _ in range(warmup):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    for _ in range(steps):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return steps * per_step / (time.perf_counter() - start)
