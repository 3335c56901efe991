"""How this process keeps the memory it frees: glibc's ``mallopt`` tuned so training steps reuse their buffers."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import platform


#: glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_MAX = -1, -2, -4


@functools.lru_cache(maxsize=1)
def reuse_freed_memory(trim_threshold: int = 1 << 30, top_pad: int = 64 << 20) -> bool:
    """Keep freed memory in this process for reuse (glibc only); returns whether the setting took.

    By default glibc serves every large block (a layer's activations or
    gradients, megabytes each) with a fresh ``mmap`` and unmaps it when freed,
    so each training step faults in and zeroes the same memory again. Heap
    blocks that are kept (not trimmed back to the kernel below
    ``trim_threshold`` bytes free) are reused as they are: the process's peak
    memory stays what the step needs, and it is not handed back while the
    process lives. Measured by ``benchmarks/train_levers.py``.
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):
        mallopt = None
    if mallopt is None or platform.libc_ver()[0] != "glibc":
        return False
    return all(mallopt(param, value) == 1 for param, value in
               ((_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, trim_threshold), (_M_TOP_PAD, top_pad)))
