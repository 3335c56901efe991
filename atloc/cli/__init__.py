"""The ``atloc`` command.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a
callable taking the parsed namespace and returning an exit code. The modules
mirror a ``main()`` in the library one to one, hloc-style, so everything the
CLI does is callable from Python too.

Errors caused by bad input (``AtLocError``, flags argparse refuses, and an
``OSError`` such as a folder that cannot be written) are printed as one line
and exit with status 2, without a traceback (``-v`` logs it).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Callable

from atloc import __version__
from atloc.errors import AtLocError, os_error_line

#: Subcommand modules, in the order ``atloc --help`` lists them.
SUBCOMMANDS = ("info", "synth", "data", "train", "eval", "demo", "view", "app")


class UsageError(Exception):
    """A command line argparse refuses; ``main`` prints it as one line and returns 2."""


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (``atloc train: error: ...``), exit status 2."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="atloc",
        description="AtLoc workbench: attention-guided camera pose regression, training and analysis.",
    )
    parser.add_argument("--version", action="version", version=f"atloc {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"atloc.cli.{name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2
    return run_reporting_errors(f"atloc {args.command}", lambda: args.func(args))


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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
