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

from atloc.command import tcp_port

log = logging.getLogger(__name__)


def streamlit_command(runs: Path, host: str, port: int, browser: bool) -> list[str]:
    """The ``streamlit run`` command line of the app on ``runs`` at ``host:port``."""
    import app

    main = Path(app.__file__).resolve().parent / "main.py"
    return [sys.executable, "-m", "streamlit", "run", str(main), "--server.address", host, "--server.port", str(port),
            "--server.headless", "false" if browser else "true", "--browser.gatherUsageStats", "false",
            "--", "--runs", str(runs)]


def run(args: argparse.Namespace) -> int:
    from app.runs import reachable_from_other_machines
    from atloc.servers import run_until_stopped
    from atloc.ports import check_port

    check_port(args.host, args.port, "--port")
    if reachable_from_other_machines(args.host):
        log.warning("--host %s: other machines can reach the app and read the runs under %s", args.host,
                    args.runs.resolve())
    print(f"the app on {args.runs.resolve()}: http://{args.host}:{args.port} (Ctrl-C stops)", flush=True)
    return run_until_stopped(streamlit_command(args.runs, args.host, args.port, args.browser))


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("app", help="the workbench app in a browser (streamlit, on 127.0.0.1)",
                              description="Serve the workbench app on RUNS (default runs/, where atloc demo "
                                          "writes) at http://127.0.0.1:8501 until Ctrl-C.")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="the runs folder the app shows (default runs)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; 0.0.0.0 lets other machines read the runs)")
    p.add_argument("--port", type=tcp_port, default=8501, help="port (default 8501)")
    p.add_argument("--browser", action=argparse.BooleanOptionalAction, default=True,
                   help="open a browser tab (default on; --no-browser on a machine without one)")
    p.set_defaults(func=run)
