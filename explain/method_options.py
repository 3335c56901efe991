"""The settings of the costlier saliency methods, how many images go through one pass, and their seeding.

``MethodOptions`` holds integrated gradients' steps, SmoothGrad's samples and
noise, the pass size and the seed; every field but the pass size is part of
a map's cache key (``explain.saliency_methods``). Random draws are seeded per
frame (``torch_seed``: the seed, the frame's row in its sequence, a stream),
so a frame's map depends on the frame and the seed alone, not on the batch it
came in, and torch's global random state is left as it was (``seeded``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from atloc.errors import AtLocError

#: Pixels in one forward+backward pass of IntegratedGradients and SmoothGrad when ``internal_batch_size`` is None:
#: 16 images at 256x256 (256 at 64x64). At 256x256, weights frozen, a pass of 16 costs per image within about 5%
#: of the best batch measured (32 on two threads; on one, 8 and 16 alike), and integrated gradients then peak
#: 0.9 GB above the model, against 1.6 GB at 32 and 2.9 GB (3.6 GB resident) for the captum call with 64 before
#: (benchmarks/explain_cost.py, a 2-core Xeon under load).
PASS_PIXELS = 16 * 256 * 256
#: ``torch_seed``'s stream of SmoothGrad's noise; explain.faithfulness draws streams 0 and 1 of its own seed, which
#: may equal ``MethodOptions.seed``: another stream keeps its perturbations from repeating SmoothGrad's noise.
SMOOTHGRAD_STREAM = 2


@dataclass(frozen=True)
class MethodOptions:
    """Settings of the costlier methods (part of the cache key, but for ``internal_batch_size``:
    ``SaliencyMethod.key_options``)."""

    ig_steps: int = 32
    smoothgrad_samples: int = 16
    smoothgrad_stdev: float = 0.5  # in normalised input units (about 0.12 of a channel's range)
    internal_batch_size: int | None = None  # images per forward+backward pass; None: ``PASS_PIXELS`` (``pass_images``)
    seed: int = 0  # SmoothGrad's noise: each frame's draws start from (seed, its row), so a call gives the same maps


def pass_images(options: MethodOptions, height: int, width: int) -> int:
    """Images in one forward+backward pass of IntegratedGradients and SmoothGrad at height x width: the options'
    ``internal_batch_size``, or as many as hold ``PASS_PIXELS`` (at least one).

    Examples:
        >>> pass_images(MethodOptions(), 256, 256), pass_images(MethodOptions(), 64, 64)
        (16, 256)
        >>> pass_images(MethodOptions(internal_batch_size=3), 256, 256)
        3
    """
    if options.internal_batch_size is not None:
        if options.internal_batch_size < 1:
            raise AtLocError(f"internal batch size {options.internal_batch_size}: must be at least 1")
        return options.internal_batch_size
    return max(1, PASS_PIXELS // (height * width))


@contextlib.contextmanager
def seeded(seed: int, device: torch.device) -> Iterator[None]:
    """torch's random numbers start from ``seed`` inside the block; torch's global state is as before after it."""
    devices = [device.index if device.index is not None else torch.cuda.current_device()] \
        if device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        yield


def torch_seed(seed: int, row: int, stream: int) -> int:
    """torch's seed for one frame (its row in its sequence) and one use of it: the same seed, row and stream give
    the same draws whatever else is computed, two rows or streams other draws (``explain.faithfulness_curves.
    frame_rng``'s counterpart).

    Examples:
        >>> torch_seed(0, 3, SMOOTHGRAD_STREAM) == torch_seed(0, 3, SMOOTHGRAD_STREAM) != torch_seed(0, 4, 2)
        True
    """
    return int(np.random.SeedSequence([seed, int(row), stream]).generate_state(1)[0])
