"""A viser scene of a sequence: both paths, strided camera frustums with thumbnails, a frame slider.

    python -m views.viser_view --run runs/demo/atloc --seq LOOP1        # http://127.0.0.1:8080
    python -m views.viser_view --dataset robotcar --root ../shared/data/robotcar/loop --seq 2014-06-26-08-53-56

What it shows (scene node names)::

    /truth/path          the ground-truth path (green line segments)
    /prediction/path     the predicted path, each segment coloured by its position error
    /compare/path        a second run's prediction (e.g. the ablation), same colour scale, when switched on
    /cameras/<k>         ground-truth frustums every few frames, with the frame's image as a thumbnail
    /current/truth       the highlighted ground-truth camera of the slider's frame (with its image)
    /current/prediction  the predicted camera of that frame (orange); /current/compare the second run's (violet)
    /current/error       the segment from the true to the predicted position

GUI: the run and the sequence (runs: those named, and when one is named,
the runs beside it in its folder that have predictions, e.g. the demo's
ablation), a switch and a choice for the second run, the frame slider, the
frame's image and saliency overlay, its errors, the colour legend. Frustums
follow the OpenCV convention (x right, y down, z forward) in the display
frame of ``views.frames`` (east-north-up for RobotCar). The server binds
127.0.0.1 unless told otherwise; a port in use is an error (viser itself
would silently move to the next port).
"""

from __future__ import annotations

import argparse
import logging
import time
from functools import partial
from pathlib import Path

import viser

from atloc.command import Command, add_seq_argument, positive_int, tcp_port
from atloc.errors import AtLocError
from atloc.ports import check_port
from atloc.runs import open_run
from views.flags import add_ground_truth_arguments
from views.viser_scene import DEFAULT_CAMERAS, Source, ViserScene

log = logging.getLogger(__name__)


def run_sources(paths: list[Path], checkpoint: str = "auto", siblings: bool = True) -> list[Source]:
    """The runs to offer: ``paths``, plus (for one path) the runs beside it with predictions (the demo's ablation)."""
    paths = [Path(p) for p in paths]
    if siblings and len(paths) == 1:
        parent = paths[0].absolute().parent
        more = sorted(p for p in parent.iterdir() if p.is_dir() and p.absolute() != paths[0].absolute()
                      and (p / "config.json").is_file() and any((p / "predictions").glob("*.csv")))
        paths += more
    sources, names = [], set()
    for i, p in enumerate(paths):
        try:
            opened = open_run(p, checkpoint, load_model=False)
        except AtLocError:
            if i == 0:
                raise
            log.warning("%s: not offered (it does not open as a run)", p)
            continue
        name = opened.name if opened.name not in names else str(opened.dir.path)
        names.add(name)
        sources.append(Source(name, run=opened))
    return sources


def start_server(host: str, port: int):
    """A viser server on exactly ``host:port`` (viser would move to the next free port; we refuse instead)."""

    if port != 0:
        check_port(host, port, "--port")
    server = viser.ViserServer(host=host, port=port, verbose=False)
    if port != 0 and server.get_port() != port:  # lost a race for the port
        server.stop()
        raise AtLocError(f"port {port} on {host} is in use; choose another with --port")
    return server


def main(runs: list[Path] | None = None, seq: str | None = None, dataset: str | None = None,
         root: Path | None = None, scene: str | None = None, host: str = "127.0.0.1", port: int = 8080,
         checkpoint: str = "auto", compare: Path | None = None, cameras: int = DEFAULT_CAMERAS,
         block: bool = True) -> ViserScene:
    """Serve the scene of ``seq`` of the first run (or of a dataset's ground truth) at http://host:port.

    Args:
        runs: run directories to offer (the first is shown); with one, the runs beside it with predictions too.
        seq: the sequence or alias (default: the first the run has predictions for; needed with ``dataset``).
        dataset, root, scene: ground truth alone from a dataset on disk instead of runs.
        host, port: where the server listens (127.0.0.1 unless told otherwise; 0 picks a free port).
        checkpoint: which checkpoint's explain outputs to read.
        compare: a run whose prediction is shown beside the first from the start.
        cameras: how many ground-truth frustums to draw along the path.
        block: serve until Ctrl-C, then stop (False: return the running scene; call ``stop()``).
    """
    if bool(runs) == (dataset is not None):
        raise AtLocError("give run directories, or --dataset and --root for ground truth alone (not both)")
    if cameras < 0:
        raise AtLocError(f"--cameras {cameras}: must be at least 0")
    if dataset is not None:
        if root is None or seq is None:
            raise AtLocError("--dataset needs --root and --seq")
        sources = [Source(f"{dataset}: {Path(root).name}", dataset=dataset, root=Path(root), scene=scene)]
    else:
        listed = list(runs) + ([Path(compare)] if compare is not None and Path(compare) not in runs else [])
        sources = run_sources(listed, checkpoint, siblings=compare is None)
    first = sources[0]
    if seq is None:
        seqs = first.sequences()
        if not seqs:
            raise AtLocError(f"{first.run.dir.path}: no predictions (no {first.run.dir.predictions}/*.csv); run "
                             f"`atloc eval {first.run.dir.path} --seq SEQ` first")
        seq = next(iter(seqs.values()))
    view = first.view(seq)  # bad input fails here, before a server starts
    server = start_server(host, port)
    try:
        scene_ = ViserScene(server, sources, cameras)
        scene_._views[(first.name, seq)] = view
        scene_.show(first.name, seq)
        if compare is not None:
            other = next(s.name for s in sources[1:] if s.run is not None and
                         s.run.dir.path.absolute() == Path(compare).absolute())
            scene_._set_quietly(scene_.compare_choice, value=other)
            scene_._set_quietly(scene_.compare_toggle, value=True)
            scene_.set_compare(other)
    except BaseException:
        server.stop()
        raise
    print(f"viser scene of {view.label} ({view.model or 'ground truth'}): {scene_.url}", flush=True)
    if block:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            scene_.stop()
    return scene_


def add_flags(parser: argparse.ArgumentParser, positional_runs: bool = False) -> None:
    """The flags of ``main``, one to one; ``positional_runs``: the runs as ``atloc view viser`` takes them."""
    if positional_runs:
        parser.add_argument("runs", type=Path, nargs="*", default=None, metavar="RUN",
                            help="run directories (the first is shown; with one, the runs beside it with "
                                 "predictions are offered too); omit with --dataset")
    else:
        parser.add_argument("--run", dest="runs", type=Path, action="append", default=None,
                            help="a run directory; repeat to offer several (omit with --dataset)")
    add_seq_argument(parser, default="the run's first with predictions")
    add_ground_truth_arguments(parser)
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=tcp_port, default=8080, help="port to listen on (default 8080)")
    parser.add_argument("--compare", type=Path, default=None, metavar="RUN",
                        help="show this run's prediction beside the first from the start")
    parser.add_argument("--cameras", type=positive_int, default=DEFAULT_CAMERAS,
                        help=f"ground-truth frustums along the path (default {DEFAULT_CAMERAS})")


COMMAND = Command(main, add_flags)
#: ``atloc view viser``: the same flags, the runs given positionally.
ATLOC_VIEW_COMMAND = Command(main, partial(add_flags, positional_runs=True))

if __name__ == "__main__":
    COMMAND.run_as_main()
