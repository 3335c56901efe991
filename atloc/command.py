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
from dataclasses import dataclass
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
    """Parse ``argv`` with ``parser`` and call ``main`` by keyword (``call_main``); the exit status: 0 (or
    ``main``'s own, when it returns an int), or 2 with one line on stderr for bad input (a refused flag, an
    AtLocError, an OSError).

    ``parser`` should be a ``OneLineErrorParser`` (argparse's own errors print the usage too).
    """
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    def call() -> int:
        result = call_main(main, args)
        return result if isinstance(result, int) and not isinstance(result, bool) else 0

    return run_reporting_errors(parser.prog, call)


@dataclass(frozen=True)
class Command:
    """A command, declared once: the flags ``add_flags(parser)`` adds, passed by keyword to ``main``.

    Every spelling of a command parses with ``parser(prog)``: ``python -m <module>`` (``prog`` defaults to it)
    and the ``atloc`` dispatcher, which hands the words after the command's name to ``cli(argv, prog)``; so a
    flag cannot exist in one spelling and not the other. ``main`` returns what it wrote (or an exit status,
    when it returns an int). A module ends with::

        COMMAND = Command(main, add_flags)

        if __name__ == "__main__":
            COMMAND.run_as_main()

    ``description`` defaults to the first line of ``main``'s module docstring.
    """

    main: Callable[..., Any]
    add_flags: Callable[[argparse.ArgumentParser], None]
    description: str | None = None
    epilog: str | None = None

    @property
    def module(self) -> str:
        """The module ``main`` is defined in, by its import name (``__main__`` when it runs as ``python -m``)."""
        name = self.main.__module__
        spec = getattr(sys.modules.get(name), "__spec__", None) if name == "__main__" else None
        return spec.name if spec is not None else name

    @property
    def prog(self) -> str:
        """How the command is spelled when its module runs on its own."""
        return f"python -m {self.module}"

    def parser(self, prog: str | None = None) -> OneLineErrorParser:
        """The command's parser: one-line errors, its flags, ``prog`` in its usage and messages."""
        description = self.description
        if description is None:
            module = sys.modules.get(self.main.__module__)
            doc = module.__doc__ if module is not None else None
            description = (doc or "").strip().splitlines()[0] if doc else None
        parser = OneLineErrorParser(prog=prog or self.prog, description=description, epilog=self.epilog,
                                    formatter_class=argparse.RawDescriptionHelpFormatter if self.epilog else
                                    argparse.HelpFormatter)
        self.add_flags(parser)
        return parser

    def cli(self, argv: list[str] | None = None, prog: str | None = None) -> int:
        """The command line ``argv`` (default ``sys.argv[1:]``): exit status 0, or 2 with a one-line error."""
        return run_cli(self.main, self.parser(prog), argv)

    def run_as_main(self) -> NoReturn:
        """``python -m <module>``: ``cli()``, then ``exit_process``."""
        exit_process(self.cli())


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


def add_seq_argument(parser: argparse.ArgumentParser, many: bool = False, required: bool = False,
                     default: str = "the test split's first", what: str = "sequence") -> None:
    """``--seq``: one sequence (``many=False``: a str) or several (a list), by folder name or alias; destination
    ``seq`` always. ``default`` says in the help what is read without it; ``what`` names the thing."""
    plural = f"{what}s" if many else what
    help_ = f"{plural} or alias{'es' if many else ''}" + ("" if required else f" (default: {default})")
    parser.add_argument("--seq", nargs="+" if many else None, required=required, default=None, metavar="NAME",
                        help=help_)


def add_out_argument(parser: argparse.ArgumentParser, default: str | Path | None = None, required: bool = False,
                     what: str = "output folder") -> None:
    """``--out``: where the command writes; ``default`` is a ``Path`` (the default itself) or a string saying
    where it writes without the flag (``RUN/explain/saliency/...``: the default is None)."""
    value = default if isinstance(default, Path) else None
    help_ = what + ("" if required or default is None else f" (default {default})")
    parser.add_argument("--out", type=Path, required=required, default=value, help=help_)


def add_progress_argument(parser: argparse.ArgumentParser) -> None:
    """``--progress/--no-progress`` (default on): the same switch in every command."""
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True, help="progress bars")
