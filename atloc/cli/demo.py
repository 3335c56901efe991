"""``atloc demo``: generate the embedded scenes, train AtLoc and atloc-basic, compare them on LOOP1/LOOP2."""

from __future__ import annotations

import argparse
import os
from functools import partial
from pathlib import Path

import atloc.demo as demo_module
from atloc.cli.dataclass_args import add_dataclass_arguments, dataclass_from_args
from atloc.command import Command
from atloc.demo.config import DemoConfig


def build_outputs(out: Path, progress: bool) -> dict[str, list[Path]]:
    """What the demo builds after training: the explain outputs, then the Rerun recordings of both runs."""
    os.environ.setdefault("RERUN_ANALYTICS", "off")  # rerun-sdk's telemetry, read when it is imported
    # the dispatcher reaches explain and views only when the demo has trained (`atloc demo --help` stays light)
    from explain.demo import build
    from views.demo import build_demo_views

    built = dict(build(out, progress))
    built.update(build_demo_views(out, progress))
    return built


def demo_from_flags(**flags) -> int:
    """Run the demo of the ``DemoConfig`` the flags give."""
    from atloc.demo.run import main  # torch and the trainer: not for `atloc demo --help`

    main(dataclass_from_args(DemoConfig, argparse.Namespace(**flags)), build_explain=build_outputs)
    return 0


COMMAND = Command(demo_from_flags, partial(add_dataclass_arguments, cls=DemoConfig),
                  description=demo_module.__doc__.split("\n\n")[0])
