"""The maps a saliency claim is checked against: the model's own, its randomised copies and the input alone.

- ``model_maps``: a method's absolute and signed maps of a sequence's frames
  from the run's model or from a copy with stages re-initialised
  (``explain.randomise``), cached in the run (``RUN/explain/<digest>/<seq>/sanity/``)
  under a key holding the frames, the method and its options, and the
  randomisation's mode, depth, seed and stages;
- ``input_maps``: the input alone, no model (|normalised input| maximised over
  the colour channels, what gradient x input gives for a constant gradient).

``explain.sanity`` compares them; ``explain.distractors`` puts every claim
about where a model looks beside the fully randomised copy's and the input's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from explain.cache import SequenceRef, frame_batches, read_cached, sequence_dir, write_cached
from explain.cache_key import cache_key
from explain.randomise import Randomisation, model_stages, randomised_copy
from explain.map_normalisation import normalise_maps, signed_maps
from explain.method_options import MethodOptions
from explain.saliency_methods import SaliencyMethod, saliency_method


@dataclass(frozen=True)
class Maps:
    """One model's maps of a sequence's frames: absolute (N, S, S) in [0, 1], signed (N, S, S) in [-1, 1] or None."""

    absolute: np.ndarray
    signed: np.ndarray | None


def input_alone_maps(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The maps of the input alone, no model: (B, 3, H, W) normalised -> (|x| max over channels, divided by its
    maximum, (B, H, W) in [0, 1]; the channel sum of x divided by its largest |.|, (B, H, W) in [-1, 1])."""
    # x itself as the attributions: the |.| max and channel-sum maps every method's are made with
    return normalise_maps(x.abs().amax(dim=1)), signed_maps(x)


def variant_name(randomisation: Randomisation | None) -> str:
    """``trained``, ``cascade3_seed0``, ``independent5_seed0``: the file stem of one model's maps."""
    if randomisation is None:
        return "trained"
    return f"{randomisation.mode}{randomisation.depth}_seed{randomisation.seed}"


def sanity_key(ref: SequenceRef, method: str | SaliencyMethod, target: str, rows: np.ndarray,
               randomisation: Randomisation | None, options: MethodOptions = MethodOptions()) -> dict:
    """The cache key of one model's maps: the sequence's, the method's, the frames and the randomisation
    (mode, depth, seed and the stages it re-initialises), so another stage or seed is never read for this one."""
    method = saliency_method(method)
    model = ref.run.model
    where = None if randomisation is None else {**asdict(randomisation),
                                                "stages": randomisation.stages(model_stages(model))}
    return cache_key(ref, kind="sanity", method=method.name, target=target, rows=[int(r) for r in rows],
                     options=method.key_options(options, ref.run, ref.run.config.data.crop_size), randomisation=where)


def compute_maps(ref: SequenceRef, model: nn.Module, method: SaliencyMethod, target: str, rows: np.ndarray,
                 options: MethodOptions, batch_size: int) -> dict[str, np.ndarray]:
    """One model's absolute and signed maps of ``rows`` (signed only for a method with a sign:
    ``SaliencyMethod.signed``), from one ``attribute`` call per batch, fp16 to store."""
    truth = ref.dataset.targets
    absolute, signed = [], []
    for chunk, _, x in frame_batches(ref, batch_size, rows):
        attr = method.attribute(model, x, target, truth[chunk], options, rows=chunk)
        absolute.append(method.absolute_maps(attr).half().numpy())
        s = method.signed_maps(attr)
        if s is not None:
            signed.append(s.half().numpy())
    out = {"absolute": np.concatenate(absolute)}
    if signed:
        out["signed"] = np.concatenate(signed)
    return out


def model_maps(ref: SequenceRef, method: str | SaliencyMethod, target: str, rows: np.ndarray,
               randomisation: Randomisation | None = None, options: MethodOptions = MethodOptions(),
               batch_size: int = 16, overwrite: bool = False) -> Maps:
    """The maps of the run's model, or of its randomised copy, cached per frames, method, target and randomisation."""
    method = saliency_method(method)
    path = sequence_dir(ref) / "sanity" / f"{method.name}_{target}_{variant_name(randomisation)}.npz"
    key = sanity_key(ref, method, target, rows, randomisation, options)
    held = None if overwrite else read_cached(path, key)
    if held is None:
        model = ref.run.model if randomisation is None else randomised_copy(ref.run.model, randomisation)
        held = compute_maps(ref, model, method, target, rows, options, batch_size)
        write_cached(path, key, held)
    signed = held.get("signed")
    return Maps(held["absolute"].astype(np.float32), None if signed is None else signed.astype(np.float32))


def input_maps(ref: SequenceRef, rows: np.ndarray, batch_size: int = 64) -> Maps:
    """The input-alone maps of ``rows`` (cheap: no model, not cached)."""
    absolute, signed = [], []
    for _, _, x in frame_batches(ref, batch_size, rows):
        a, s = input_alone_maps(x)
        absolute.append(a.numpy())
        signed.append(s.numpy())
    return Maps(np.concatenate(absolute), np.concatenate(signed))


def fully_random(model: nn.Module, seed: int = 0) -> Randomisation:
    """The last step of the cascade: every stage re-initialised, a network that learnt nothing."""
    return Randomisation("cascade", len(model_stages(model)), seed)
