"""The environment report of ``atloc info``: versions, threads, the CPU and its precision, GPUs, the weights."""

from __future__ import annotations

import platform

import torch
import torchvision

from atloc import __version__
from atloc.cpu import cpu_bf16_native, cpu_model, cpu_speed_flags
from atloc.models.backbone import imagenet_weights_path
from atloc.precision import bf16_is_fast, cpu_precision_timing, default_device, resolve_precision, time_matmul



def environment_info(measure: bool = True) -> dict:
    """Versions, threads, bf16 support, GPUs; with ``measure`` a short bf16-vs-fp32 matmul timing."""
    weights = imagenet_weights_path()
    info = {
        "atloc": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "cpu_flags": cpu_speed_flags(),
        "torch": torch.__version__,
        "torchvision": torchvision.__version__,
        "torch_threads": torch.get_num_threads(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu_bf16_native": cpu_bf16_native(),
        "bf16_fast_cpu": bf16_is_fast("cpu"),
        "cuda_available": torch.cuda.is_available(),
        "gpus": [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())],
        "default_device": str(default_device()),
        # --no-measure: what the flags suggest; auto itself decides by the timing (measured once, then cached)
        "precision_auto": resolve_precision("auto", default_device()) if measure else
        ("bf16" if bf16_is_fast(default_device()) else "fp32"),
        "precision_auto_basis": "timed ResNet34 forward pass" if measure else "CPU flags only (--no-measure)",
        "imagenet_weights": str(weights) if weights.is_file() else f"absent (expected {weights})",
    }
    if measure:
        timing = cpu_precision_timing()
        info["resnet34_forward_ms"] = {"fp32": timing["fp32_ms"], "bf16": timing["bf16_ms"],
                                       "bf16_speedup": timing["speedup"], "measured": timing["measured"]}
        fp32, bf16 = time_matmul(torch.float32), time_matmul(torch.bfloat16)
        info["matmul_1024_ms"] = {"fp32": round(fp32 * 1e3, 2), "bf16": round(bf16 * 1e3, 2),
                                  "bf16_speedup": round(fp32 / bf16, 2)}
    return info
