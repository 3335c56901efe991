"""``atloc view rerun|viser``: 3D trajectory views of a run (or of a dataset's ground truth alone).

The flags are ``views.flags``' (shared with ``python -m views.*``), mirroring
``views.rerun_view.main`` and ``views.viser_view.main`` one to one; the viewers
themselves are imported only when a view runs: the CLI is the entry layer,
the one place ``atloc`` reaches the viewers (docs/design.md §1: views -> explain -> atloc).
"""

from __future__ import annotations

import argparse
import importlib
import os
from functools import partial

from atloc.command import call_main


#: What the ``atloc`` parser adds to the namespace besides the viewer's own flags.
DISPATCH = ("func", "command", "view_command", "verbose")


def run_viewer(module: str, args: argparse.Namespace) -> int:
    """``views.<module>.main`` with the parsed flags by keyword, the viewer imported only now."""
    os.environ.setdefault("RERUN_ANALYTICS", "off")  # rerun-sdk's telemetry, read when it is imported
    call_main(importlib.import_module(f"views.{module}").main, args, ignore=DISPATCH)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    from views.flags import add_rerun_arguments, add_viser_arguments  # argparse only: --help stays light

    parser = subparsers.add_parser("view", help="3D trajectory views: a Rerun recording, a viser scene",
                                   description="3D trajectory views of a run, or of a dataset's ground truth alone.")
    sub = parser.add_subparsers(dest="view_command", metavar="VIEWER")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    p = sub.add_parser("rerun", help="write RUN/views/<seq>.rrd (and open or serve it)",
                       description="A Rerun recording per sequence: ground-truth and predicted paths (coloured by "
                                   "error), the camera per frame with its image and saliency overlay, the errors "
                                   "and attention summaries over time, a default blueprint.")
    add_rerun_arguments(p, positional_run=True)
    p.set_defaults(func=partial(run_viewer, "rerun_view"))

    p = sub.add_parser("viser", help="serve a viser 3D scene with a frame slider (http://127.0.0.1:8080)",
                       description="A local viser scene: both paths, strided camera frustums with thumbnails, a "
                                   "frame slider moving a highlighted camera, colour by error, controls to switch "
                                   "run and sequence and to show a second run beside the first.")
    add_viser_arguments(p, positional_runs=True)
    p.set_defaults(func=partial(run_viewer, "viser_view"))
