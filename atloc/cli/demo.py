"""``atloc demo``: generate the embedded scenes, train AtLoc and atloc-basic, compare them on LOOP1/LOOP2."""

from __future__ import annotations

import argparse
from pathlib import Path

from atloc.cli.dataclass_args import add_dataclass_arguments, dataclass_from_args
import atloc.demo as demo_module
from atloc.demo.run import DemoConfig


def build_outputs(out: Path, progress: bool) -> dict[str, list[Path]]:
    """What the demo builds after training: the explain outputs, then the Rerun recordings of both runs."""
    import os

    os.environ.setdefault("RERUN_ANALYTICS", "off")
    # the CLI is the entry layer: the one place atloc reaches explain and views
    from explain.demo import build
    from views.demo import build_demo_views

    built = dict(build(out, progress))
    built.update(build_demo_views(out, progress))
    return built


def run(args: argparse.Namespace) -> int:
    from atloc.demo.run import main

    main(dataclass_from_args(DemoConfig, args), build_explain=build_outputs)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo", help="the main job: embedded scenes, AtLoc vs atloc-basic trained and evaluated (about 8 min on 2 cores)",
        description=demo_module.__doc__.split("\n\n")[0])
    add_dataclass_arguments(p, DemoConfig)
    p.set_defaults(func=run)
