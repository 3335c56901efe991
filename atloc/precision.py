"""Where the model runs and in which precision.

bf16 autocast is fast on CPUs with AMX or AVX512-BF16 and on CUDA GPUs of
compute capability 8.0 and newer; elsewhere bf16 is emulated and slower than
fp32 (the figures: docs/benchmarks.md). Flag names do not settle it (a
hypervisor may hide or fake them), so on the CPU ``--precision auto`` times
a small ResNet34 forward pass in both precisions once per machine (CPU,
flags, threads, torch version), caches the result in
``<cache>/precision.json`` and logs the choice.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import time
from pathlib import Path
from typing import Literal

import torch

from atloc.cpu import cpu_bf16_native, cpu_model, cpu_speed_flags
from atloc.fileio import default_cache_dir, write_json_atomic
from atloc.models.resnet import resnet34

Precision = Literal["auto", "bf16", "fp32"]

log = logging.getLogger(__name__)

#: ``auto`` picks bf16 on the CPU only when the timed convolution runs at least this much faster in it.
BF16_MIN_SPEEDUP = 1.2
#: Where the timing is cached, under the atloc cache folder.
PRECISION_CACHE = "precision.json"



def default_device() -> torch.device:
    return torch.device("cuda") if torch.cuda.is_available() else torch.device("cpu")


def bf16_is_fast(device: torch.device | str) -> bool:
    """Whether bf16 autocast should beat fp32 on ``device`` from its hardware features alone (no timing)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.get_device_capability(device)[0] >= 8
    if device.type == "cpu":
        return cpu_bf16_native()
    return False


def resolve_precision(precision: Precision, device: torch.device | str) -> Literal["bf16", "fp32"]:
    """``auto`` -> bf16 where it runs fast on ``device`` (CPU: by measurement, ``cpu_precision_timing``), else fp32."""
    if precision == "auto":
        device = torch.device(device)
        if device.type == "cpu":
            return "bf16" if cpu_precision_timing()["speedup"] >= BF16_MIN_SPEEDUP else "fp32"
        return "bf16" if bf16_is_fast(device) else "fp32"
    if precision not in ("bf16", "fp32"):
        raise ValueError(f"precision must be auto, bf16 or fp32, got {precision!r}")
    return precision


def time_resnet(dtype: torch.dtype, repeats: int = 5) -> float:
    """Best-of-``repeats`` seconds of a ResNet34 forward pass (batch 8, 64x64, channels-last, inference mode) on
    the CPU, under bf16 autocast for ``torch.bfloat16``: the model's own layers, not a proxy. The best, not the
    median: on a shared machine other work only ever adds time (its cost: docs/benchmarks.md)."""
    torch.manual_seed(0)
    net = resnet34().eval().to(memory_format=torch.channels_last)
    x = torch.randn(8, 3, 64, 64).contiguous(memory_format=torch.channels_last)
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if dtype == torch.bfloat16 else contextlib.nullcontext()
    times = []
    with torch.inference_mode(), ctx:
        for i in range(repeats + 1):  # one warm-up: oneDNN picks and builds its kernels
            t0 = time.perf_counter()
            net(x)
            if i >= 1:
                times.append(time.perf_counter() - t0)
    return min(times)


#: Names what ``time_resnet`` measures; a cache written by another probe is measured again.
TIMING_PROBE = "resnet34 forward, batch 8, 64x64, channels-last, best of 5"


def _timing_key() -> dict:
    return {"probe": TIMING_PROBE, "cpu": cpu_model(), "flags": cpu_speed_flags(), "threads": torch.get_num_threads(),
            "torch": torch.__version__}


@functools.lru_cache(maxsize=1)
def cpu_precision_timing(cache_dir: Path | None = None) -> dict:
    """fp32 and bf16 times of ``time_resnet`` on this machine and their ratio, measured once and cached.

    Returns {"fp32_ms", "bf16_ms", "speedup", "choice", "measured", "key"}. The cache
    (``<cache>/precision.json``) is reused while its key (the probe, CPU, flags,
    threads, torch version) matches; a damaged or stale file is measured again.
    """
    path = Path(cache_dir if cache_dir is not None else default_cache_dir()) / PRECISION_CACHE
    key = _timing_key()
    try:
        found = json.loads(path.read_text())
        if found.get("key") == key and found.get("speedup", 0) > 0:
            log.debug("precision auto: %s from %s", found["choice"], path)
            return found
    except (OSError, ValueError, AttributeError):
        pass
    fp32, bf16 = time_resnet(torch.float32), time_resnet(torch.bfloat16)
    speedup = fp32 / bf16
    choice = "bf16" if speedup >= BF16_MIN_SPEEDUP else "fp32"
    result = {"fp32_ms": round(fp32 * 1e3, 3), "bf16_ms": round(bf16 * 1e3, 3), "speedup": round(speedup, 3),
              "choice": choice, "measured": time.strftime("%Y-%m-%d %H:%M:%S"), "key": key}
    try:
        write_json_atomic(path, result)
    except OSError as exc:  # a read-only cache folder: the choice still holds for this process
        log.debug("precision auto: cannot cache the timing in %s (%s)", path, exc)
    log.info("precision auto: %s (a ResNet34 forward pass takes %.1f ms in fp32, %.1f ms in bf16 on %s: %.2fx; "
             "bf16 needs %.1fx)", choice, fp32 * 1e3, bf16 * 1e3, cpu_model(), speedup, BF16_MIN_SPEEDUP)
    return result


def autocast(precision: Literal["bf16", "fp32"], device: torch.device | str):
    """A context running the forward pass in ``precision`` on ``device``."""
    device = torch.device(device)
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def time_matmul(dtype: torch.dtype, n: int = 1024, repeats: int = 10, budget_s: float = 1.0) -> float:
    """Seconds per n x n matmul under CPU autocast to ``dtype`` (fp32 for float32): the mean of up to
    ``repeats`` after a small warm-up product, stopping once ``budget_s`` has passed (where bf16 is emulated one product
    takes seconds, and ``atloc info`` should not)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if dtype == torch.bfloat16 else contextlib.nullcontext()
    with ctx:
        warm = torch.randn(128, 128)
        warm @ warm  # the library's first-call setup, without a full product (seconds where bf16 is emulated)
        start = time.perf_counter()
        done = 0
        while done < repeats:
            a @ b
            done += 1
            if time.perf_counter() - start >= budget_s:
                break
    return (time.perf_counter() - start) / done
