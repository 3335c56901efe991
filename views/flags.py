"""The viewers' flags, defined once for ``python -m views.rerun_view|viser_view`` and ``atloc view rerun|viser``.

Light on purpose (argparse only): ``atloc --help`` builds these parsers
without importing the viewers themselves. The two spellings differ only in
how the run is given: ``--run`` for the modules, positionally for ``atloc view``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from atloc.command import add_progress_argument, positive_int, tcp_port
from atloc.data.formats import FORMAT_NAMES

#: At most this many images are logged per sequence by default (``--image-every`` overrides).
MAX_IMAGES = 1000
#: Ground-truth frustums along the path in the viser scene by default.
DEFAULT_CAMERAS = 100
#: The dataset formats (``atloc.data.formats.FORMAT_NAMES``).
DATASETS = FORMAT_NAMES


def _ground_truth(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", choices=DATASETS, default=None,
                        help="ground truth alone from a dataset on disk, no run (with --root and --seq)")
    parser.add_argument("--root", type=Path, default=None, help="the dataset's folder (with --dataset)")
    parser.add_argument("--scene", default=None, help="scene folder under --root (default: the only one)")
    parser.add_argument("--checkpoint", default="auto",
                        help="which checkpoint's explain outputs (saliency, attention) to read: auto, best, last or "
                             "a file")


def add_rerun_arguments(parser: argparse.ArgumentParser, positional_run: bool = False) -> None:
    """The flags of ``views.rerun_view.main``, one to one."""
    if positional_run:
        parser.add_argument("run", type=Path, nargs="?", default=None, help="run directory (omit with --dataset)")
    else:
        parser.add_argument("--run", type=Path, default=None, help="run directory (omit with --dataset)")
    parser.add_argument("--seq", nargs="+", default=None, metavar="NAME",
                        help="sequences or aliases (default: every sequence the run has predictions for)")
    out = parser.add_mutually_exclusive_group()
    out.add_argument("--spawn", action="store_true", help="also open the native Rerun viewer on the files")
    out.add_argument("--serve", action="store_true", help="also serve them to a browser (rerun --serve-web)")
    parser.add_argument("--save", type=Path, default=None, metavar="FILE.rrd",
                        help="the file to write, for one sequence (default RUN/views/<seq>.rrd)")
    _ground_truth(parser)
    parser.add_argument("--image-every", type=positive_int, default=None, metavar="K",
                        help=f"log every K-th image (default: at most {MAX_IMAGES} per sequence)")
    parser.add_argument("--host", default="127.0.0.1", help="address --serve binds (default 127.0.0.1)")
    parser.add_argument("--port", type=tcp_port, default=9876, help="gRPC port of --serve (default 9876)")
    parser.add_argument("--web-port", type=tcp_port, default=9090,
                        help="HTTP port of --serve's web viewer (default 9090)")
    add_progress_argument(parser)


def add_viser_arguments(parser: argparse.ArgumentParser, positional_runs: bool = False) -> None:
    """The flags of ``views.viser_view.main``, one to one."""
    if positional_runs:
        parser.add_argument("runs", type=Path, nargs="*", default=None, metavar="RUN",
                            help="run directories (the first is shown; with one, the runs beside it with "
                                 "predictions are offered too); omit with --dataset")
    else:
        parser.add_argument("--run", dest="runs", type=Path, action="append", default=None,
                            help="a run directory; repeat to offer several (omit with --dataset)")
    parser.add_argument("--seq", default=None, help="sequence or alias (default: the run's first with predictions)")
    _ground_truth(parser)
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=tcp_port, default=8080, help="port to listen on (default 8080)")
    parser.add_argument("--compare", type=Path, default=None, metavar="RUN",
                        help="show this run's prediction beside the first from the start")
    parser.add_argument("--cameras", type=positive_int, default=DEFAULT_CAMERAS,
                        help=f"ground-truth frustums along the path (default {DEFAULT_CAMERAS})")
