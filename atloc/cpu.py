"""What this CPU is: its model name and the feature flags that decide how fast ResNet34 runs.

Read from ``/proc/cpuinfo`` (empty elsewhere); no torch, so a benchmark or the
environment report can name its CPU without importing it. Every figure in the
docs names its CPU by ``cpu_model()``.
"""

from __future__ import annotations

import functools
import platform
from pathlib import Path


@functools.lru_cache(maxsize=1)
def cpu_flags() -> frozenset[str]:
    """The CPU feature flags Linux reports (empty elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


@functools.lru_cache(maxsize=1)
def cpu_model() -> str:
    """``model name`` of /proc/cpuinfo with its family and model numbers (a hypervisor may shorten the name)."""
    fields: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "cpu family", "model") and key not in fields:
                fields[key] = value.strip()
            if not line.strip() and fields:
                break
    except OSError:
        pass
    name = fields.get("model name") or platform.processor() or platform.machine()
    if "cpu family" in fields and "model" in fields:
        name += f" (family {fields['cpu family']}, model {fields['model']})"
    return name


#: CPU features that decide how fast ResNet34 runs (fp32 vector width, bf16 matrix instructions).
SPEED_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")


def cpu_speed_flags() -> list[str]:
    """The ``SPEED_FLAGS`` this CPU has."""
    return [f for f in SPEED_FLAGS if f in cpu_flags()]


def cpu_bf16_native() -> bool:
    """Whether the CPU has bf16 matrix instructions (AMX or AVX512-BF16)."""
    return bool({"amx_bf16", "avx512_bf16"} & cpu_flags())
