"""Which importer writes the run of each family's checkpoints (``atloc import --model``).

Each importer takes ``(checkpoint, dataset, root, scene, out, stats=None, model=None, camera_models=None)``
(and the options only its family has, ``FAMILY_OPTIONS``) and returns an
``atloc.runs.release_import.ImportResult``; a new family adds one entry to ``IMPORTERS``.
Importers are named as strings, so the command line is parsed without importing them (tests/test_layers.py
``DYNAMIC_IMPORTS`` lists what that saves and checks the modules named here against the layers).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Callable

from atloc.errors import AtLocError, CheckpointError

#: The AtLoc release's variants (``atloc.runs.release_import``).
ATLOC_RELEASE_MODELS = ("atloc", "atloc-basic", "atloc-lstm", "atloc-plus")
#: ``--model`` -> ``module:function`` of its importer; no ``--model``: the AtLoc release's, variant from the keys.
IMPORTERS: dict[str, str] = {
    **{m: "atloc.runs.release_import:import_release" for m in ATLOC_RELEASE_MODELS},
    "posenet": "atloc.runs.geomapnet_import:import_geomapnet",
    "mapnet": "atloc.runs.geomapnet_import:import_geomapnet",
    "ms-transformer": "atloc.runs.ms_transformer_import:import_ms_transformer",
}
#: The options of one family's importer (``atloc import`` flags that apply to it alone).
FAMILY_OPTIONS = {"ms-transformer": ("labels", "ms_scene")}
DEFAULT_IMPORTER = IMPORTERS["atloc"]
#: Where each importer's checkpoints come from (the command's help and messages).
SOURCES = {"atloc.runs.release_import:import_release": "the original AtLoc release (BingCS/AtLoc)",
           "atloc.runs.geomapnet_import:import_geomapnet": "NVlabs/geomapnet (PoseNet, MapNet, MapNet++)",
           "atloc.runs.ms_transformer_import:import_ms_transformer":
               "yolish/multi-scene-pose-transformer (MS-Transformer)"}


def importer(model: str | None) -> Callable:
    """The import function for ``--model`` (None: the AtLoc release's)."""
    target = IMPORTERS[model] if model is not None else DEFAULT_IMPORTER
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)


def import_checkpoint(checkpoint: Path, dataset: str, root: Path, scene: str, out: Path, stats: Path | None = None,
                      model: str | None = None, camera_models: Path | None = None, **options):
    """Import ``checkpoint`` with the importer of ``model``. Without ``model``, a checkpoint the AtLoc release's
    importer finds no AtLoc weights in but whose keys are geomapnet's MapNet's is refused with that said."""
    given = {k: v for k, v in options.items() if v is not None}
    takes = FAMILY_OPTIONS.get(model or "", ())
    for name in given:
        if name not in takes:
            owners = [m for m, names in FAMILY_OPTIONS.items() if name in names]
            raise AtLocError(f"--{name.replace('_', '-')}: applies to --model {' or '.join(owners)} only")
    try:
        return importer(model)(checkpoint, dataset, root, scene, out, stats=stats, model=model,
                               camera_models=camera_models, **given)
    except CheckpointError as exc:
        if model is not None or "no AtLoc weights" not in str(exc):
            raise
        from atloc.runs.geomapnet_import import looks_like_mapnet  # the importers' module: see importer()

        if not looks_like_mapnet(checkpoint):
            raise
        raise CheckpointError(f"{exc}; its keys are geomapnet's MapNet's (mapnet.*): import it with --model "
                              f"mapnet") from None
