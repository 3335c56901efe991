"""``atloc train``: flags generated one to one from ``atloc.runs.config.TrainConfig``."""

from __future__ import annotations

import argparse

from atloc.cli.dataclass_args import add_dataclass_arguments, add_retired_flag, dataclass_from_args
from atloc.runs.config import TrainConfig


def run(args: argparse.Namespace) -> int:
    from atloc.runs import RunDir
    from atloc.train.loop import train

    base = None
    if getattr(args, "resume", False):
        out = getattr(args, "out", TrainConfig().out)
        # a resumed run keeps its configuration; flags given now override it (e.g. more --epochs)
        base = TrainConfig.load(RunDir(out).config)
    cfg = dataclass_from_args(TrainConfig, args, base)
    train(cfg)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train", help="train a pose regressor into a run directory",
        description="Train AtLoc or an ablation. Defaults are the paper's hyperparameters; without --dataset it "
                    "trains on the embedded street scene (generated into data/embedded if absent). Run on "
                    "several processes with: torchrun --nproc_per_node N -m atloc train ...")
    add_dataclass_arguments(p, TrainConfig)
    from atloc.cli.data import INS_ROWS_HINT

    add_retired_flag(p, "--ins-rows", INS_ROWS_HINT)
    p.set_defaults(func=run)
