"""``atloc view``: its flags mirror the viewers' ``main()`` one to one, and it never imports views until used."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import atloc
from atloc.cli import build_parser


def _subparser(*names):
    parser = build_parser()
    for name in names:
        action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        parser = action.choices[name]
    return parser


def _dests(parser) -> set[str]:
    return {a.dest for a in parser._actions if a.dest not in ("help",)}


def test_flags_mirror_main():
    from views import rerun_view, viser_view

    assert _dests(_subparser("view", "rerun")) == set(inspect.signature(rerun_view.main).parameters)
    # block is the Python caller's choice (tests, notebooks); the command always serves until Ctrl-C
    assert _dests(_subparser("view", "viser")) == set(inspect.signature(viser_view.main).parameters) - {"block"}
    # and the modules' own argparse blocks (python -m views.*) hold the same names
    assert _dests(rerun_view.build_parser()) == set(inspect.signature(rerun_view.main).parameters)
    assert _dests(viser_view.build_parser()) == set(inspect.signature(viser_view.main).parameters) - {"block"}


def test_atloc_imports_views_only_inside_cli_functions():
    """docs/design.md §1: views -> explain -> atloc. Only the entry layer (atloc/cli) reaches views, and lazily."""
    root = Path(atloc.__file__).parent
    found = []
    for path in root.rglob("*.py"):
        tree = ast.parse(path.read_text())
        inside = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                  for n in ast.walk(f)}
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(n == "views" or n.startswith("views.") for n in names):
                found.append((path.relative_to(root).as_posix(), id(node) in inside))
    assert found and all(where.startswith("cli/") and lazy for where, lazy in found), found


def test_help_lists_view():
    assert "view" in _subparser().format_help()
    assert "--dataset" in _subparser("view", "viser").format_help()
