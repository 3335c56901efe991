"""Whether a server can bind its port: checked before a viewer or the app starts, so a taken port is one line."""

from __future__ import annotations

import errno
import socket

from atloc.errors import AtLocError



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
