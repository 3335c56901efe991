"""``atloc view``: its flags mirror the viewers' ``main()`` one to one, and it never imports views until used."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import atloc
from atloc.cli import COMMANDS, build_parser, command_for


def _dests(parser) -> set[str]:
    return {a.dest for a in parser._actions if a.dest not in ("help",)}


def test_flags_mirror_main():
    from views import rerun_view, viser_view

    assert _dests(command_for(["view", "rerun"]).parser()) == set(inspect.signature(rerun_view.main).parameters)
    # block is the Python caller's choice (tests, notebooks); the command always serves until Ctrl-C
    assert _dests(command_for(["view", "viser"]).parser()) == \
        set(inspect.signature(viser_view.main).parameters) - {"block"}
    # and the modules' own spelling (python -m views.*) holds the same names
    assert _dests(rerun_view.COMMAND.parser()) == set(inspect.signature(rerun_view.main).parameters)
    assert _dests(viser_view.COMMAND.parser()) == set(inspect.signature(viser_view.main).parameters) - {"block"}


def test_atloc_view_and_python_m_views_differ_only_in_how_the_run_is_given():
    from views import rerun_view, viser_view

    for module, positional in ((rerun_view, "run"), (viser_view, "runs")):
        atloc_view = {a.dest: a.option_strings for a in module.ATLOC_VIEW_COMMAND.parser()._actions}
        python_m = {a.dest: a.option_strings for a in module.COMMAND.parser()._actions}
        assert atloc_view[positional] == [] and python_m[positional] == ["--run"]
        del atloc_view[positional], python_m[positional]
        assert atloc_view == python_m


def test_atloc_imports_views_only_inside_cli_functions():
    """docs/design.md §1: views -> explain -> atloc. Only the entry layer (atloc/cli) reaches views: through its
    table of commands (imported when one runs), or inside a function (the demo's views, after training)."""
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
    assert all(where.startswith("cli/") and lazy for where, lazy in found), found
    assert {t.split(":")[0] for _, t in COMMANDS["view"][1].values()} == {"views.rerun_view", "views.viser_view"}


def test_help_lists_view(capsys):
    assert "view" in build_parser().format_help()
    assert "--dataset" in command_for(["view", "viser"]).parser().format_help()
