"""``atloc import CHECKPOINT``: open a model the original AtLoc release trained as a run of this workbench.

It mirrors ``atloc.runs.release_import.import_release``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def run(args: argparse.Namespace) -> int:
    from atloc.runs.release_import import import_release

    done = import_release(args.checkpoint, args.dataset, args.root, args.scene, args.out, stats=args.stats,
                          model=args.model, camera_models=args.camera_models)
    weights = ", ".join(f"{k} {v:.4f}" for k, v in done.loss_weights.items()) or "none in the checkpoint"
    split = f"{', '.join(done.test_split)} ({done.splits_source})" if done.test_split else done.splits_source
    print(f"imported {done.model} (epoch {done.epoch}) into {done.run}\n"
          f"  learned loss weights: {weights}\n"
          f"  image statistics: {done.image_stats_source}\n"
          f"  translation statistics: {done.pose_stats_source}\n"
          f"  test split: {split}\n"
          f"evaluate it as the release did: atloc eval {done.run}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    import typing

    from atloc.runs.config import TrainConfig  # not atloc.models: the parsers are built without torch

    models = typing.get_args(typing.get_type_hints(TrainConfig)["model"])
    p = subparsers.add_parser("import", help="a run folder from a checkpoint of the original AtLoc release",
                              description="Write a run folder for a checkpoint the original AtLoc release's "
                                          "train.py saved (epoch_*.pth.tar), with the release's normalisation "
                                          "and test-time preprocessing, so that atloc eval, explain, view and "
                                          "app open it.")
    p.add_argument("checkpoint", type=Path, help="the release's checkpoint (.pth.tar)")
    p.add_argument("--dataset", required=True, choices=("robotcar", "7scenes"))
    p.add_argument("--root", required=True, type=Path, help="folder holding the scene folders")
    p.add_argument("--scene", required=True, help="scene folder (loop, full, chess, ...)")
    p.add_argument("--out", required=True, type=Path, help="the run folder to write (must not hold a run)")
    p.add_argument("--stats", type=Path, default=None, metavar="DIR",
                   help="the release's data/<Dataset>/<scene>/ folder (stats.txt, RobotCar pose_stats.txt, "
                        "train_split.txt and test_split.txt); default: the release's files recorded for loop, full "
                        "and the seven 7-Scenes scenes")
    p.add_argument("--model", choices=models, default=None,
                   help="the variant the checkpoint must hold (default: inferred from its keys)")
    p.add_argument("--camera-models", type=Path, default=None, metavar="DIR",
                   help="RobotCar: the dataset SDK's models/ folder, to undistort as the release did")
    p.set_defaults(func=run)
