"""``atloc view rerun|viser``: 3D trajectory views of a run (or of a dataset's ground truth alone).

The flags mirror ``views.rerun_view.main`` and ``views.viser_view.main`` one to
one. ``views`` is imported only when a view runs: the CLI is the entry layer,
the one place ``atloc`` reaches the viewers (DESIGN §1: views -> explain -> atloc).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from atloc.cli.dataclass_args import positive_int, tcp_port

DATASETS = ("robotcar", "7scenes")


def _rerun(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("RERUN_ANALYTICS", "off")
    from views.rerun_view import main

    main(run=args.run, seq=args.seq, save=args.save, spawn=args.spawn, serve=args.serve, dataset=args.dataset,
         root=args.root, scene=args.scene, checkpoint=args.checkpoint, image_every=args.image_every, host=args.host,
         port=args.port, web_port=args.web_port, progress=args.progress)
    return 0


def _viser(args: argparse.Namespace) -> int:
    from views.viser_view import main

    main(runs=args.runs or None, seq=args.seq, dataset=args.dataset, root=args.root, scene=args.scene, host=args.host,
         port=args.port, checkpoint=args.checkpoint, compare=args.compare, cameras=args.cameras)
    return 0


def _ground_truth_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", choices=DATASETS, default=None,
                   help="ground truth alone from a dataset on disk, no run (with --root and --seq)")
    p.add_argument("--root", type=Path, default=None, help="the dataset's folder (with --dataset)")
    p.add_argument("--scene", default=None, help="scene folder under --root (default: the only one)")
    p.add_argument("--checkpoint", default="auto",
                   help="which checkpoint's explain outputs (saliency, attention) to read: auto, best, last or a file")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("view", help="3D trajectory views: a Rerun recording, a viser scene",
                                   description="3D trajectory views of a run, or of a dataset's ground truth alone.")
    sub = parser.add_subparsers(dest="view_command", metavar="VIEWER")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    p = sub.add_parser("rerun", help="write RUN/views/<seq>.rrd (and open or serve it)",
                       description="A Rerun recording per sequence: ground-truth and predicted paths (coloured by "
                                   "error), the camera per frame with its image and saliency overlay, the errors "
                                   "and attention summaries over time, a default blueprint.")
    p.add_argument("run", type=Path, nargs="?", default=None, help="run directory (omit with --dataset)")
    p.add_argument("--seq", nargs="+", default=None, metavar="NAME",
                   help="sequences or aliases (default: every sequence the run has predictions for)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--spawn", action="store_true", help="also open the native Rerun viewer on the files")
    out.add_argument("--serve", action="store_true", help="also serve them to a browser (rerun --serve-web)")
    p.add_argument("--save", type=Path, default=None, metavar="FILE.rrd",
                   help="the file to write, for one sequence (default RUN/views/<seq>.rrd)")
    _ground_truth_flags(p)
    p.add_argument("--image-every", type=positive_int, default=None, metavar="K",
                   help="log every K-th image (default: at most 1000 per sequence)")
    p.add_argument("--host", default="127.0.0.1", help="address --serve binds (default 127.0.0.1)")
    p.add_argument("--port", type=tcp_port, default=9876, help="gRPC port of --serve (default 9876)")
    p.add_argument("--web-port", type=tcp_port, default=9090, help="HTTP port of --serve's web viewer (default 9090)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True, help="progress bar")
    p.set_defaults(func=_rerun)

    p = sub.add_parser("viser", help="serve a viser 3D scene with a frame slider (http://127.0.0.1:8080)",
                       description="A local viser scene: both paths, strided camera frustums with thumbnails, a "
                                   "frame slider moving a highlighted camera, colour by error, controls to switch "
                                   "run and sequence and to show a second run beside the first.")
    p.add_argument("runs", type=Path, nargs="*", default=None, metavar="RUN",
                   help="run directories (the first is shown; with one, the runs beside it with predictions are "
                        "offered too); omit with --dataset")
    p.add_argument("--seq", default=None, help="sequence or alias (default: the run's first with predictions)")
    _ground_truth_flags(p)
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=tcp_port, default=8080, help="port to listen on (default 8080)")
    p.add_argument("--compare", type=Path, default=None, metavar="RUN",
                   help="show this run's prediction beside the first from the start")
    p.add_argument("--cameras", type=int, default=100, help="ground-truth frustums along the path (default 100)")
    p.set_defaults(func=_viser)
