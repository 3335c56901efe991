"""``atloc demo``: generate the embedded scenes, train AtLoc and atloc-basic, compare them on LOOP1/LOOP2."""

from __future__ import annotations

import argparse

from atloc.cli.dataclass_args import add_dataclass_arguments, dataclass_from_args
import atloc.demo as demo_module
from atloc.demo import DemoConfig


def run(args: argparse.Namespace) -> int:
    from atloc.demo import main
    from explain.demo import build  # the CLI is the entry layer: the one place atloc reaches explain

    main(dataclass_from_args(DemoConfig, args), build_explain=build)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo", help="the main job: embedded scenes, AtLoc vs atloc-basic trained and evaluated (about 8 min on 2 cores)",
        description=demo_module.__doc__.split("\n\n")[0])
    add_dataclass_arguments(p, DemoConfig)
    p.set_defaults(func=run)
