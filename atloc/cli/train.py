"""``atloc train``: flags generated one to one from ``atloc.runs.config.TrainConfig``."""

from __future__ import annotations

import argparse

from atloc.cli.data import INS_ROWS_HINT
from atloc.cli.dataclass_args import add_dataclass_arguments, add_retired_flag, dataclass_from_args
from atloc.command import Command
from atloc.runs import RunDir
from atloc.runs.config import TrainConfig


def train_from_flags(**flags) -> int:
    """Train the ``TrainConfig`` the flags give (by their dotted destinations, ``optim.lr``); with ``--resume``
    over the run's saved configuration, so a resumed run keeps it and the flags given now override it (e.g. more
    ``--epochs``)."""
    from atloc.train.loop import train  # torch and the trainer: not for `atloc train --help`

    given = argparse.Namespace(**flags)
    base = TrainConfig.load(RunDir(flags.get("out", TrainConfig().out)).config) if flags.get("resume") else None
    train(dataclass_from_args(TrainConfig, given, base))
    return 0


def add_flags(parser: argparse.ArgumentParser) -> None:
    """A flag per field of ``TrainConfig`` (``atloc.cli.dataclass_args``), and the retired ``--ins-rows``."""
    add_dataclass_arguments(parser, TrainConfig)
    add_retired_flag(parser, "--ins-rows", INS_ROWS_HINT)


COMMAND = Command(train_from_flags, add_flags, description=(
    "Train AtLoc or an ablation. Defaults are the paper's hyperparameters; without --dataset it trains on the "
    "embedded street scene (generated into data/embedded if absent). Run on several processes with: "
    "torchrun --nproc_per_node N -m atloc train ..."))
