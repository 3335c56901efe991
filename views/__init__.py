"""3D trajectory views of runs and datasets: a Rerun recording and a viser scene (DESIGN §8).

- ``views.frames``: the world and camera conventions (RobotCar body and
  optical frames, the left-handed (northing, easting, altitude) triple shown
  as east-north-up), frustum geometry. Pure and batched.
- ``views.trajectory``: what both viewers show, loaded once per sequence
  (``SequenceView``): from a run (ground truth, the prediction and errors of
  its predictions CSV, images, cached saliency and attention summaries) or
  from a dataset alone.
- ``views.rerun_view``: ``atloc view rerun`` / ``python -m views.rerun_view``.
- ``views.viser_view``: ``atloc view viser`` / ``python -m views.viser_view``.

Dependencies point one way: views -> explain -> atloc (``atloc.cli`` imports
views lazily, as the entry layer).
"""

from __future__ import annotations

import errno
import socket
from pathlib import Path

from atloc.errors import AtLocError

#: The runs ``atloc demo`` trains, whose recordings ``build_demo_views`` writes.
DEMO_MODELS = ("atloc", "atloc-basic")


def port_free(host: str, port: int) -> bool:
    """Whether a TCP server could bind ``host:port`` now.

    With SO_REUSEADDR, as the servers themselves bind (asyncio, Rerun's): a
    port held only by connections in TIME_WAIT is free, one with a listener is not.
    """
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, errno.EACCES):
                return False
            raise AtLocError(f"cannot bind {host}:{port} ({exc.strerror})") from None
    return True


def check_port(host: str, port: int, flag: str = "--port") -> None:
    """Raise a one-line AtLocError when ``host:port`` is taken, suggesting ``flag``."""
    if not 0 < port < 65536:
        raise AtLocError(f"{flag} {port}: not a TCP port (1..65535)")
    if not port_free(host, port):
        raise AtLocError(f"port {port} on {host} is in use; choose another with {flag} (e.g. {flag} {port + 1})")


def build_demo_views(out: Path = Path("runs/demo"), progress: bool = True) -> dict[str, list[Path]]:
    """The Rerun recordings of the demo's runs (``<out>/<model>/views/<seq>.rrd``), for ``atloc demo``.

    One file per run and evaluated sequence; returns them under a name that
    says how to open them (``rerun FILE ...``; ``atloc view viser RUN`` for the viser scene).
    """
    from views import rerun_view
    from views.trajectory import open_run_view, predicted_sequences
    from atloc.runs import open_run

    written: list[Path] = []
    runs = [Path(out) / m for m in DEMO_MODELS if (Path(out) / m).is_dir()]
    if not runs:
        raise AtLocError(f"{out}: no demo runs ({', '.join(DEMO_MODELS)}); run `atloc demo --out {out}` first")
    for path in runs:
        opened = open_run(path, "last", load_model=False)
        for name in predicted_sequences(opened):
            view = open_run_view(opened, name)
            written.append(rerun_view.write_recording(view, opened.dir.path / "views" / f"{view.stem}.rrd",
                                                      progress=progress))
    key = f"rerun recordings (open: rerun FILE.rrd; the 3D scene: atloc view viser {runs[0]})"
    return {key: written}
