"""Models: ``build_model(name)`` for AtLoc and the paper's ablations, and the original-checkpoint loader."""

from __future__ import annotations

from atloc.models.attention import ATTENTION_INITS
from atloc.models.atloc import AtLoc, AtLocPlus, check_image_batch
from atloc.models.backbone import imagenet_weights_path
from atloc.models.build import (ATTENTION_MODELS, MODEL_NAMES, TRAINABLE_MODELS, build_model, family_layer_sizes,
                                model_name_of)
from atloc.models.release_checkpoint import OriginalCheckpoint, infer_model_name, load_original_checkpoint
from atloc.models.protocol import Features, PoseRegressor, describe_family

__all__ = [
    "ATTENTION_INITS", "ATTENTION_MODELS", "AtLoc", "AtLocPlus", "Features", "MODEL_NAMES", "OriginalCheckpoint",
    "PoseRegressor", "TRAINABLE_MODELS", "build_model", "check_image_batch", "describe_family", "family_layer_sizes",
    "imagenet_weights_path", "infer_model_name", "load_original_checkpoint", "model_name_of",
]
