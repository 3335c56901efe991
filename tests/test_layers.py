"""The layers, read from the source (docs/design.md §1): app -> views -> explain -> atloc, and nothing upward.

Every import counts, lazy ones inside functions included, and so do
``importlib.import_module`` / ``find_spec`` calls whose module name is written
out (an f-string counts by its literal prefix). ``atloc.cli`` is the ``atloc``
command's dispatcher, on top of everything: the only place under ``atloc``
that may import explain, views or app, and nothing but itself imports it.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("atloc", "explain", "views", "app")
#: What each layer may import of the project (besides itself and, for the dispatcher, everything).
ALLOWED = {"atloc": {"atloc"}, "explain": {"atloc", "explain"}, "views": {"atloc", "explain", "views"},
           "app": {"atloc", "explain", "views", "app"}}
DISPATCHER = "atloc.cli"
#: The dispatcher and ``python -m atloc``, which only calls it.
TOP = (DISPATCHER, "atloc.__main__")


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _literal_prefix(node: ast.expr) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr) and node.values and isinstance(node.values[0], ast.Constant):
        return str(node.values[0].value)
    return None


def imports_of(source: str, module: str) -> set[str]:
    """Every module name ``source`` (the module ``module``) imports, at any depth of the code."""
    found: set[str] = set()
    package = module if module.count(".") == 0 else module.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.add(name)
            found.update(f"{name}.{a.name}" for a in node.names)  # `from explain import saliency`
        elif isinstance(node, ast.Call) and node.args:
            fn = node.func
            called = fn.attr if isinstance(fn, ast.Attribute) else fn.id if isinstance(fn, ast.Name) else ""
            if called in ("import_module", "find_spec", "__import__"):
                prefix = _literal_prefix(node.args[0])
                if prefix:
                    found.add(prefix.rstrip("."))
    return found


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """module -> the project modules it imports, for every module of the four packages under ``root``."""
    graph = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            name = module_name(path, root)
            graph[name] = {m for m in imports_of(path.read_text(encoding="utf-8"), name)
                           if m.split(".")[0] in PACKAGES}
    return graph


def _is(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def upward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """The (importer, imported) pairs that break the layers, sorted."""
    bad = []
    for module, imported in graph.items():
        if any(_is(module, top) for top in TOP):
            continue  # the dispatcher sits on top of everything
        layer = module.split(".")[0]
        for target in imported:
            if target.split(".")[0] not in ALLOWED[layer] or _is(target, DISPATCHER):
                bad.append((module, target))
    return sorted(bad)


def test_no_import_runs_upward():
    bad = upward_imports(import_graph())
    assert not bad, "imports against the layers (docs/design.md §1):\n" + "\n".join(f"  {a} -> {b}" for a, b in bad)


def test_the_command_layer_imports_only_the_bottom():
    graph = import_graph()
    assert all(any(_is(m, ok) for ok in ("atloc.errors", "atloc.demo.defaults")) for m in graph["atloc.command"]), \
        graph["atloc.command"]
    for user in ("explain.cache", "explain.saliency", "views.rerun_view", "views.viser_view", "atloc.cli"):
        assert any(_is(m, "atloc.command") for m in graph[user]), user


def test_the_checker_sees_lazy_imports_and_import_module(tmp_path):
    """The graph must catch what a plain top-of-file scan misses (else the test above proves nothing)."""
    for package in PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
    (tmp_path / "explain" / "a.py").write_text("def f():\n    from views import trajectory\n")
    (tmp_path / "atloc" / "b.py").write_text("import importlib\nimportlib.import_module(f'app.{x}')\n")
    (tmp_path / "views" / "c.py").write_text("from atloc.cli import main\n")
    (tmp_path / "atloc" / "cli.py").write_text("import explain.a\n")  # the dispatcher may
    (tmp_path / "app" / "d.py").write_text("from . import e\nfrom ..explain import a\n")
    bad = upward_imports(import_graph(tmp_path))
    assert bad == [("atloc.b", "app"), ("explain.a", "views"), ("explain.a", "views.trajectory"),
                   ("views.c", "atloc.cli"), ("views.c", "atloc.cli.main")], bad


def test_every_analysis_with_a_cli_is_an_atloc_explain_command():
    from atloc.cli.explain import ANALYSES

    with_cli = sorted(p.stem for p in (ROOT / "explain").glob("*.py")
                      if any(isinstance(n, ast.FunctionDef) and n.name == "cli"
                             for n in ast.parse(p.read_text(encoding="utf-8")).body))
    assert sorted(ANALYSES) == with_cli


@pytest.mark.parametrize("package", ["explain", "views", "app", "atloc/demo"])
def test_init_files_hold_no_logic(package):
    """A package's ``__init__`` is its docstring: code lives in the modules it lists."""
    for init in (ROOT / package).rglob("__init__.py"):
        body = [n for n in ast.parse(init.read_text(encoding="utf-8")).body
                if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))
                and not (isinstance(n, ast.ImportFrom) and n.module == "__future__")]
        assert not body, f"{init.relative_to(ROOT)}: {[type(n).__name__ for n in body]}"


def test_atloc_help_imports_no_analysis_or_viewer():
    """``atloc --help`` builds every parser (explain's and the viewers' included) without importing them
    (the viewers' flags are ``views.flags``, argparse only; the packages' ``__init__`` are docstrings)."""
    code = ("import sys, contextlib, io\nfrom atloc.cli import build_parser\n"
            "with contextlib.redirect_stdout(io.StringIO()): build_parser().format_help()\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('explain', 'views', 'app', 'torch')\n"
            "             and m not in ('explain', 'views', 'views.flags')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]", out.stdout
