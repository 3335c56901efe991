"""The ``atloc`` command.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a
callable taking the parsed namespace and returning an exit code. The modules
mirror a ``main()`` in the library one to one, hloc-style, so everything the
CLI does is callable from Python too.

Errors caused by bad input (``AtLocError``, flags argparse refuses, and an
``OSError`` such as a folder that cannot be written) are printed as one line
and exit with status 2, without a traceback (``-v`` logs it): the runner and
the parser are ``atloc.command``'s, shared with ``python -m explain.*`` and
``python -m views.*``. This package is the top of the layers, the one place
under ``atloc`` that imports ``explain``, ``views`` and ``app`` (lazily, when a
subcommand runs; docs/design.md §1).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from atloc import __version__
from atloc.command import OneLineErrorParser, UsageError, exit_process, run_reporting_errors

#: Subcommand modules, in the order ``atloc --help`` lists them.
SUBCOMMANDS = ("info", "synth", "data", "train", "eval", "release_import", "demo", "explain", "view", "app")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``atloc`` parser; with ``command`` (one of ``SUBCOMMANDS``' names) only that subcommand's parser is
    built, so ``atloc eval`` does not import the scene generators ``atloc synth`` reads its defaults from.
    Without it, or with a word that is no subcommand, all of them (``atloc --help``, argparse's own error)."""
    parser = OneLineErrorParser(
        prog="atloc",
        description="AtLoc workbench: attention-guided camera pose regression, training and analysis.",
    )
    parser.add_argument("--version", action="version", version=f"atloc {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    names = [module_name(command)] if module_name(command) in SUBCOMMANDS else SUBCOMMANDS
    for name in names:
        importlib.import_module(f"atloc.cli.{name}").register(subparsers)
    return parser


def module_name(command: str | None) -> str | None:
    """The module of the subcommand ``command`` (``import`` lives in ``release_import``)."""
    return "release_import" if command == "import" else command


def command_index(argv: list[str]) -> int | None:
    """Where the subcommand of ``argv`` is: its first word that is no flag (``atloc``'s own flags take no values)."""
    return next((i for i, word in enumerate(argv) if not word.startswith("-")), None)


def command_word(argv: list[str]) -> str | None:
    """The subcommand of ``argv`` (``command_index``), or None."""
    i = command_index(argv)
    return None if i is None else argv[i]


def split_analysis_flags(argv: list[str]) -> tuple[list[str], list[str] | None]:
    """``[flags] explain NAME REST`` -> (the words up to NAME, REST); REST is the analysis's own to parse.

    The other commands' words are all ``atloc``'s (the second item is None).
    """
    i = command_index(argv)
    if i is not None and argv[i] == "explain" and i + 1 < len(argv) and not argv[i + 1].startswith("-"):
        return argv[:i + 2], argv[i + 2:]
    return argv, None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(command_word(argv))
    ours, analysis_flags = split_analysis_flags(argv)
    try:
        args = parser.parse_args(ours)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    if analysis_flags is not None:
        args.analysis_flags = analysis_flags
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2
    return run_reporting_errors(f"atloc {args.command}", lambda: args.func(args))


def entry_point() -> None:
    """The ``atloc`` console script: ``main()``, then ``exit_process`` (no garbage collection at exit)."""
    exit_process(main())


if __name__ == "__main__":  # pragma: no cover
    entry_point()
