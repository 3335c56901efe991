"""``atloc app``: the workbench app (``app/main.py``) in a browser, answering on this machine only.

``streamlit run app/main.py`` binds 127.0.0.1 only when started from the
repository (its ``.streamlit/config.toml``); this command passes the address
itself, so it holds from any folder, and checks the port first.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import app
from app.runs import reachable_from_other_machines
from atloc.command import Command, tcp_port
from atloc.ports import check_port
from atloc.servers import run_until_stopped

log = logging.getLogger(__name__)


def streamlit_command(runs: Path, host: str, port: int, browser: bool) -> list[str]:
    """The ``streamlit run`` command line of the app on ``runs`` at ``host:port``."""
    main = Path(app.__file__).resolve().parent / "main.py"
    return [sys.executable, "-m", "streamlit", "run", str(main), "--server.address", host, "--server.port", str(port),
            "--server.headless", "false" if browser else "true", "--browser.gatherUsageStats", "false",
            "--", "--runs", str(runs)]


def serve(runs: Path = Path("runs"), host: str = "127.0.0.1", port: int = 8501, browser: bool = True) -> int:
    """Serve the app on ``runs`` at ``host:port`` until Ctrl-C; returns streamlit's exit status."""
    check_port(host, port, "--port")
    if reachable_from_other_machines(host):
        log.warning("--host %s: other machines can reach the app and read the runs under %s", host, runs.resolve())
    print(f"the app on {runs.resolve()}: http://{host}:{port} (Ctrl-C stops)", flush=True)
    return run_until_stopped(streamlit_command(runs, host, port, browser))


def add_flags(p: argparse.ArgumentParser) -> None:
    """The flags of ``serve``, one to one."""
    p.add_argument("--runs", type=Path, default=Path("runs"), help="the runs folder the app shows (default runs)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; 0.0.0.0 lets other machines read the runs)")
    p.add_argument("--port", type=tcp_port, default=8501, help="port (default 8501)")
    p.add_argument("--browser", action=argparse.BooleanOptionalAction, default=True,
                   help="open a browser tab (default on; --no-browser on a machine without one)")


COMMAND = Command(serve, add_flags, description="Serve the workbench app on RUNS (default runs/, where atloc demo "
                                                "writes) at http://127.0.0.1:8501 until Ctrl-C.")
