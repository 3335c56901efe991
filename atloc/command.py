"""What every command shares: one-line errors, flag validators, the shared flags, calling ``main`` by keyword.

The bottom of the layers (docs/design.md §1): the ``atloc`` command,
``python -m explain.*`` and ``python -m views.*`` all import this module, and
it imports nothing of the project but ``atloc.errors`` and the demo's
layout (the runs the analyses open by default), so no library module
needs the ``atloc`` command (which sits on top and dispatches to them all).
Light on purpose (argparse and the standard library only): ``atloc --help``
builds every parser through it.
"""

from __future__ import annotations

import argparse
import gc
import inspect
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from atloc.demo.defaults import demo_runs
from atloc.errors import AtLocError, os_error_line

# ------------------------------------------------------------------------------------------------- one-line errors


class UsageError(Exception):
    """A command line argparse refuses; the runner prints it as one line and returns 2."""


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (``atloc train: error: ...``), exit status 2."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def run_reporting_errors(prog: str, fn: Callable[[], int | None]) -> int:
    """``fn()``'s exit status; bad input (an AtLocError, an OSError) is one line ``<prog>: error: ...`` on
    stderr and status 2 (the OSError's traceback is logged at debug level), Ctrl-C status 130."""
    try:
        return int(fn() or 0)
    except AtLocError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a path the user gave that cannot be read or written
        logging.getLogger("atloc").debug("details", exc_info=True)
        print(f"{prog}: error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def call_main(main: Callable[..., Any], args: argparse.Namespace, ignore: tuple[str, ...] = ()) -> Any:
    """``main(**flags)``: each parsed flag passed by keyword to the parameter of the same name.

    A flag whose destination names no parameter of ``main`` is a programming error (the parser and
    the signature have drifted), raised as TypeError rather than silently dropped; ``ignore`` names
    the destinations a dispatcher adds (``func``, ``command``, ...).
    """
    params = inspect.signature(main).parameters
    given = {k: v for k, v in vars(args).items() if k not in ignore}
    unknown = sorted(k for k in given if k not in params)
    if unknown and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        raise TypeError(f"{main.__module__}.{main.__qualname__} has no parameter for flag destination(s) "
                        f"{', '.join(unknown)}")
    return main(**given)


def run_cli(main: Callable[..., Any], parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse ``argv`` with ``parser`` and call ``main`` by keyword (``call_main``); exit status 0, or 2 with
    one line on stderr for bad input (a refused flag, an AtLocError, an OSError).

    ``parser`` should be a ``OneLineErrorParser`` (argparse's own errors print the usage too). ``main``
    returns what it wrote, not an exit status.
    """
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    def call() -> int:
        call_main(main, args)
        return 0

    return run_reporting_errors(parser.prog, call)


def exit_process(code: int) -> NoReturn:
    """End a command-line process with exit status ``code``, without the garbage collection at exit.

    At exit the interpreter collects every object still alive: after ``import torch`` a walk over all of
    torch's objects (docs/benchmarks.md), whose memory the operating system takes back anyway.
    ``gc.freeze()`` sets them aside first; atexit handlers, ``weakref.finalize`` and buffered output still
    run as usual (objects still alive at exit are not promised their ``__del__`` either way). For a
    process's ``__main__`` only.
    """
    gc.freeze()
    sys.exit(code)


# -------------------------------------------------------------------------------------------------- validators


def _bounded_int(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"{value} is below {low}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _bounded_int(text, 1)


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _bounded_int(text, 0)


def tcp_port(text: str) -> int:
    """argparse type: a TCP port, 0..65535 (0: any free port)."""
    value = _bounded_int(text, 0)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"{value} is not a TCP port (0..65535)")
    return value


# ---------------------------------------------------------------------------------------------- shared flags

def add_run_arguments(parser: argparse.ArgumentParser, many: bool = False) -> None:
    """``--run --checkpoint --root``: how every analysis opens a run.

    ``many``: ``--run`` may repeat (destination ``runs``) and defaults to the demo's two runs.
    """
    if many:
        parser.add_argument("--run", dest="runs", type=Path, action="append", default=None,
                            help="a run directory; repeat to compare (default: "
                                 + " and ".join(str(p) for p in demo_runs()) + ")")
    else:
        parser.add_argument("--run", type=Path, required=True, help="a run directory (atloc train / atloc demo)")
    parser.add_argument("--checkpoint", default="auto", help="auto, best, last or a checkpoint file")
    parser.add_argument("--root", type=Path, default=None, help="the dataset's new place, if it has moved")


def add_progress_argument(parser: argparse.ArgumentParser) -> None:
    """``--progress/--no-progress`` (default on): the same switch in every command."""
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True, help="progress bars")
