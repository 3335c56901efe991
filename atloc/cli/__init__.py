"""The ``atloc`` command: a table of commands, each a ``Command`` of the module that holds its ``main``.

Every command is declared once, in its module, as ``COMMAND = Command(main, add_flags)`` (``atloc.command``):
``atloc eval``, ``atloc import``, ``atloc train`` in this package; ``atloc explain NAME`` in ``explain.NAME``;
``atloc view rerun|viser`` in ``views.rerun_view`` / ``views.viser_view``. The dispatcher finds the command
from the words of the command line (``COMMANDS``) and hands the words after them to its ``cli``, so
``atloc explain saliency --seq X`` and ``python -m explain.saliency --seq X`` parse with the same parser.
Nothing here imports a command's module until that command runs: ``atloc --help`` lists them from this table.

Errors caused by bad input (``AtLocError``, flags argparse refuses, and an ``OSError`` such as a folder that
cannot be written) are printed as one line and exit with status 2, without a traceback (``-v`` logs it). This
package is the top of the layers, the one place under ``atloc`` that reaches ``explain``, ``views`` and ``app``
(docs/design.md §1).
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import logging
import sys

from atloc import __version__
from atloc.command import Command, OneLineErrorParser, UsageError, exit_process, run_reporting_errors

#: The analyses of ``atloc explain``, in the order its ``--help`` lists them: each a module ``explain.<name>``
#: with a ``COMMAND`` (tests/test_layers.py checks no module with one is missing).
ANALYSES = ("cache", "saliency", "sanity", "faithfulness", "attention", "distractors", "feature_distance",
            "embeddings", "neighbours", "retrieval", "robustness", "demo")


def command_name(module: str) -> str:
    """``feature_distance`` -> ``feature-distance``: the spelling ``atloc explain`` lists (both are accepted)."""
    return module.replace("_", "-")


#: ``atloc``'s commands, in the order ``atloc --help`` lists them: a word -> (what it does, the command), where
#: the command is ``"module"`` (its ``COMMAND``), ``"module:NAME"`` (its Command ``NAME``) or a group: a dict of
#: the next word -> (what it does or None: the module docstring's first line, the command).
COMMANDS: dict[str, tuple[str, str | dict[str, tuple[str | None, str]]]] = {
    "info": ("versions, torch threads, bf16 speed on this CPU, GPUs", "atloc.cli.info"),
    "synth": ("generate the embedded default scenes (indoor, street)", {
        "street": ("a street loop in the Oxford RobotCar format (4 training traversals, LOOP1/LOOP2, 2 probes)",
                   "atloc.cli.synth:STREET"),
        "indoor": ("a furnished room in the 7-Scenes format (2 training and 2 test sequences, 2 probes)",
                   "atloc.cli.synth:INDOOR"),
    }),
    "data": ("inspect datasets on disk", {
        "inspect": ("frames, coverage and translation statistics of one split", "atloc.cli.data"),
    }),
    "train": ("train a pose regressor into a run directory", "atloc.cli.train"),
    "eval": ("evaluate a trained run: metrics.json, predictions/, trajectory plots", "atloc.cli.eval"),
    "import": ("a run folder from a checkpoint of the original AtLoc release or of geomapnet (PoseNet, MapNet) or "
               "MS-Transformer", "atloc.cli.release_import"),
    "demo": ("the main job: embedded scenes, AtLoc vs atloc-basic trained and evaluated (about 8 min on 2 cores)",
             "atloc.cli.demo"),
    "explain": ("the analyses: saliency, attention, feature distance, embeddings, ...",
                {command_name(m): (None, f"explain.{m}") for m in ANALYSES}),
    "view": ("3D trajectory views: a Rerun recording, a viser scene", {
        "rerun": ("write RUN/views/<seq>.rrd (and open or serve it)", "views.rerun_view:ATLOC_VIEW_COMMAND"),
        "viser": ("serve a viser 3D scene with a frame slider (http://127.0.0.1:8080)",
                  "views.viser_view:ATLOC_VIEW_COMMAND"),
    }),
    "app": ("the workbench app in a browser (streamlit, on 127.0.0.1)", "atloc.cli.app"),
}
#: What a group's ``--help`` says below its list.
GROUP_NOTES = {
    "explain": "Each analysis also runs as `python -m explain.NAME`, with the same flags; "
               "`atloc explain NAME --help` lists them.",
    "view": "Each viewer also runs as `python -m views.rerun_view` / `views.viser_view`, the run given as --run.",
}
#: Other spellings of a group's words: ``atloc explain feature_distance`` is ``feature-distance``.
ALIASES = {"explain": {m: command_name(m) for m in ANALYSES if command_name(m) != m}}


def summary(target: str) -> str:
    """The first line of the docstring of ``target``'s module, read from its source without importing it."""
    spec = importlib.util.find_spec(target.split(":")[0])
    if spec is None or spec.origin is None:
        return ""
    with open(spec.origin, encoding="utf-8") as f:
        doc = ast.get_docstring(ast.parse(f.read())) or ""
    return doc.splitlines()[0] if doc else ""


def load_command(target: str) -> Command:
    """The ``Command`` a ``COMMANDS`` target names, its module imported now."""
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name or "COMMAND")


def leaves() -> dict[tuple[str, ...], str]:
    """Every command's words -> its target: ``("explain", "saliency") -> "explain.saliency"``."""
    out: dict[tuple[str, ...], str] = {}
    for word, (_, target) in COMMANDS.items():
        if isinstance(target, dict):
            out.update({(word, sub): t for sub, (_, t) in target.items()})
        else:
            out[(word,)] = target
    return out


def command_for(words: list[str] | tuple[str, ...]) -> Command:
    """The ``Command`` of ``atloc WORDS`` (``["view", "rerun"]``), by its words or their aliases."""
    words = tuple(words)
    if len(words) == 2:
        words = (words[0], ALIASES.get(words[0], {}).get(words[1], words[1]))
    return load_command(leaves()[words])


def build_parser() -> argparse.ArgumentParser:
    """The ``atloc`` parser down to the command's words: its own flags, the commands and their groups. A
    command's own flags are its ``Command``'s (the words after its name never reach this parser)."""
    parser = OneLineErrorParser(
        prog="atloc",
        description="AtLoc workbench: attention-guided camera pose regression, training and analysis.",
        epilog="`atloc COMMAND --help` lists a command's flags.")
    parser.add_argument("--version", action="version", version=f"atloc {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    for word, (help_, target) in COMMANDS.items():
        if not isinstance(target, dict):
            commands.add_parser(word, help=help_, add_help=False)
            continue
        group = commands.add_parser(word, help=help_, description=help_[:1].upper() + help_[1:] + ("" if help_.endswith(".") else "."),
                                    epilog=GROUP_NOTES.get(word))
        sub = group.add_subparsers(dest="subcommand", metavar="NAME")
        aliases = {new: old for old, new in ALIASES.get(word, {}).items()}
        for name, (sub_help, sub_target) in target.items():
            sub.add_parser(name, aliases=[aliases[name]] if name in aliases else [],
                           help=sub_help if sub_help is not None else summary(sub_target), add_help=False)
    return parser


def split_command_words(argv: list[str]) -> tuple[list[str], list[str] | None]:
    """``[flags] WORD [NAME] REST`` -> (the words up to the command's name, REST); REST is the command's own to
    parse. None for REST when the words name no command (``atloc``, ``atloc explain``, an unknown word)."""
    i = next((k for k, word in enumerate(argv) if not word.startswith("-")), None)  # atloc's flags take no values
    if i is None or argv[i] not in COMMANDS:
        return argv, None
    if not isinstance(COMMANDS[argv[i]][1], dict):
        return argv[:i + 1], argv[i + 1:]
    if i + 1 < len(argv) and not argv[i + 1].startswith("-"):
        return argv[:i + 2], argv[i + 2:]
    return argv, None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    ours, rest = split_command_words(argv)
    try:
        args = parser.parse_args(ours)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    words = [args.command] + ([args.subcommand] if getattr(args, "subcommand", None) else [])
    if rest is None or args.command is None:
        group = parser._subparsers._group_actions[0].choices.get(args.command) if args.command else parser
        group.print_help()
        return 0 if args.command is None else 2
    prog = "atloc " + " ".join(ours[len(ours) - len(words):])
    return run_reporting_errors(prog, lambda: command_for(words).cli(rest, prog=prog))


def entry_point() -> None:
    """The ``atloc`` console script: ``main()``, then ``exit_process`` (no garbage collection at exit)."""
    exit_process(main())


if __name__ == "__main__":  # pragma: no cover
    entry_point()
