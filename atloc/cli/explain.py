"""``atloc explain NAME ...``: every analysis of ``explain/``, with exactly the flags of ``python -m explain.NAME``.

Both spellings parse with the analysis's own ``build_parser(prog)``: the
``atloc`` command hands the words after NAME to ``explain.NAME.cli``
(``atloc.cli.split_analysis_flags``), so a flag cannot exist in one and not
the other. The analyses are imported only when one runs
(``atloc --help`` stays light); their one-line summaries are read from the
modules' source.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
from functools import partial

#: The analyses, in the order ``atloc explain --help`` lists them: each a module ``explain.<name>`` with
#: ``build_parser(prog)`` and ``cli(argv, prog)`` (tests/test_layers.py checks no module with a CLI is missing).
ANALYSES = ("cache", "saliency", "sanity", "faithfulness", "attention", "distractors", "feature_distance",
            "embeddings", "neighbours", "retrieval", "robustness", "demo")


def command_name(module: str) -> str:
    """``feature_distance`` -> ``feature-distance``: the spelling ``atloc explain`` lists (both are accepted)."""
    return module.replace("_", "-")


def summary(module: str) -> str:
    """The first line of ``explain.<module>``'s docstring, read from its source without importing it."""
    spec = importlib.util.find_spec(f"explain.{module}")
    if spec is None or spec.origin is None:
        return ""
    with open(spec.origin, encoding="utf-8") as f:
        doc = ast.get_docstring(ast.parse(f.read())) or ""
    return doc.splitlines()[0] if doc else ""


def run(module: str, args: argparse.Namespace) -> int:
    flags = getattr(args, "analysis_flags", [])
    return importlib.import_module(f"explain.{module}").cli(flags, prog=f"atloc explain {command_name(module)}")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "explain", help="the analyses: saliency, attention, feature distance, embeddings, ...",
        description="Analyses of a trained run (each also runs as python -m explain.NAME, with the same flags; "
                    "`atloc explain NAME --help` lists them).")
    sub = parser.add_subparsers(dest="analysis", metavar="ANALYSIS")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
    for module in ANALYSES:
        name = command_name(module)
        # the words after NAME never reach this parser (atloc.cli.split_analysis_flags): explain.NAME parses them
        p = sub.add_parser(name, aliases=[module] if module != name else [], help=summary(module), add_help=False)
        p.set_defaults(func=partial(run, module))
