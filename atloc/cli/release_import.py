"""``atloc import CHECKPOINT``: open a model the original AtLoc release, NVlabs/geomapnet or MS-Transformer's
authors trained as a run of this workbench.

``--model`` picks the importer (``atloc.runs.importers``): the AtLoc release's variants and no ``--model``
``atloc.runs.release_import.import_release``; ``posenet`` and ``mapnet``
``atloc.runs.geomapnet_import.import_geomapnet``; ``ms-transformer``
``atloc.runs.ms_transformer_import.import_ms_transformer``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from atloc.command import Command, add_out_argument
from atloc.data.formats import FORMAT_NAMES
from atloc.runs.importers import IMPORTERS, import_checkpoint

#: How ``atloc import`` says where each protocol's models come from.
PROTOCOL_SOURCES = {"release": "the release", "geomapnet": "geomapnet's eval.py",
                    "ms-transformer": "MS-Transformer's main.py test"}


def import_run(checkpoint: Path, dataset: str, root: Path, scene: str, out: Path, stats: Path | None = None,
               model: str | None = None, camera_models: Path | None = None, labels: Path | None = None,
               ms_scene: str | None = None) -> int:
    """Write the run folder ``out`` for ``checkpoint`` (``atloc.runs.importers.import_checkpoint``) and say what
    it holds and how to evaluate it."""
    done = import_checkpoint(checkpoint, dataset, root, scene, out, stats=stats, model=model,
                             camera_models=camera_models, labels=labels, ms_scene=ms_scene)
    weights = ", ".join(f"{k} {v:.4f}" for k, v in done.loss_weights.items()) or "none in the checkpoint"
    split = f"{', '.join(done.test_split)} ({done.splits_source})" if done.test_split else done.splits_source
    print(f"imported {done.model} (epoch {done.epoch}) into {done.run}\n"
          f"  learned loss weights: {weights}\n"
          f"  image statistics: {done.image_stats_source}\n"
          f"  translation statistics: {done.pose_stats_source}\n"
          f"  test split: {split}\n"
          + (f"  licence: {done.licence}\n" if done.licence else "")
          + f"evaluate it as {PROTOCOL_SOURCES.get(done.protocol, done.protocol)} did: atloc eval {done.run}")
    if done.model == "atloc-basic" and model is None:
        print("  (these keys are also geomapnet's PoseNet's: --model posenet imports it with geomapnet's statistics "
              "and protocol)")
    return 0


def add_flags(p: argparse.ArgumentParser) -> None:
    """The flags of ``import_run``, one to one."""
    p.add_argument("checkpoint", type=Path, help="the checkpoint (.pth.tar)")
    p.add_argument("--dataset", required=True, choices=FORMAT_NAMES,
                   help="the dataset format (the importers read robotcar and 7scenes scenes)")
    p.add_argument("--root", required=True, type=Path, help="folder holding the scene folders")
    p.add_argument("--scene", required=True, help="scene folder (loop, full, chess, ...)")
    add_out_argument(p, required=True, what="the run folder to write (must not hold a run)")
    p.add_argument("--stats", type=Path, default=None, metavar="DIR",
                   help="the source's data/<Dataset>/<scene>/ folder (stats.txt; pose_stats.txt: RobotCar, and "
                        "7-Scenes for geomapnet; train_split.txt and test_split.txt when it holds them); default: "
                        "the source's files recorded for loop, full and the seven 7-Scenes scenes")
    p.add_argument("--model", choices=tuple(IMPORTERS), default=None,
                   help="the family the checkpoint holds: an AtLoc release variant (default: inferred from its "
                        "keys), posenet / mapnet for geomapnet's (MapNet++ is mapnet) or ms-transformer")
    p.add_argument("--camera-models", type=Path, default=None, metavar="DIR",
                   help="RobotCar: the dataset SDK's models/ folder, to undistort as the source did")
    p.add_argument("--labels", type=Path, default=None, metavar="CSV",
                   help="ms-transformer: one of its label files (scene, split, seq, img_path, t1..t3, q1..q4), "
                        "checked against the scene's poses; its test sequences are the protocol's test split")
    p.add_argument("--ms-scene", default=None, metavar="NAME",
                   help="ms-transformer: the scene of the multi-scene checkpoint to predict for (default: "
                        "--scene; 7-Scenes: chess, fire, heads, office, pumpkin, redkitchen, stairs)")


COMMAND = Command(import_run, add_flags,
                  description="Write a run folder for a checkpoint the original AtLoc release's "
                  "train.py saved (epoch_*.pth.tar), or with --model posenet|mapnet one "
                  "NVlabs/geomapnet's train.py saved (PoseNet, MapNet, MapNet++; "
                  "CC BY-NC-SA 4.0, the weights keep their licence), or with --model "
                  "ms-transformer the state dict yolish/multi-scene-pose-transformer's "
                  "main.py saved (no licence file: the weights' terms are the authors'), "
                  "with its source's normalisation and test-time preprocessing, so that atloc eval, "
                  "explain, view and app open it.")
