"""Measure a source tree by reading it (AST and text only; nothing of the tree is imported).

``python scripts/code_metrics.py [--root DIR] [--json FILE] [--no-duplicates]`` (root: by default this script's
repository) prints a Markdown report; ``--json`` also writes the numbers (atomically: a temp file in the same
folder, then ``os.replace``). Files: every ``*.py`` below ``ROOT/<package>`` (``__pycache__``, hidden and
``*.egg-info`` folders skipped); 2-5 read atloc, explain, views, app; 1 also benchmarks, scripts, tests.
A file that does not parse counts for lines only (listed as unparsed).

1. ``lines``: physical lines of a package's .py files; ``code``: those neither blank nor a ``#`` comment.
2. ``longest_files`` / ``longest_functions``: the 12 files with most lines, the 12 ``def``s (methods and nested
   ones too: ``path:Class.func``, ``path:outer.inner``) with most lines from ``def`` to ``end_lineno``.
3. ``in_function_imports``: ``import`` / ``from ... import`` statements (one per statement) with a
   FunctionDef/AsyncFunctionDef anywhere above them; ``outside_cli``: those in no file under atloc/cli/;
   ``own``: of those, the ones naming a module whose first part is atloc, explain, views or app, or relative;
   ``dynamic_imports``: calls anywhere of ``importlib.import_module``, ``import_module``, ``__import__``, ``runpy.*``.
4. ``strings``: Compare nodes with an ``==``/``!=``/``in``/``not in`` one of whose operands is a str constant, or a
   tuple/list/set of str constants only, that is a format name (``format``) or saliency method name (``method``;
   ``method_release_only``: those whose only such name is ``"release"``, also the name of the release's ground
   truth, preprocessing and pairing); a node in both counts in each, once in ``total``. ``dict_keys``: the
   str-constant keys of dict displays that are such names.
5. ``seq``: ``<x>.add_argument(...)`` calls with a positional ``"--seq"``; arity: ``nargs`` (``1`` when absent),
   `` required`` added for ``required=True``; dest: ``dest=`` or ``seq``. ``triplet_modules``: modules with a
   top-level ``def build_parser``, ``def cli`` and ``if __name__ == "__main__":``.
6. ``duplicates``: the first line of ``duplicates --repo ROOT --most 200 --seconds 120`` (pairs of places that
   share six or more lines) and its ``incomplete:`` lines, if any; or why there is none.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any, Iterator

CODE_PACKAGES = ("atloc", "explain", "views", "app")
LINE_PACKAGES = CODE_PACKAGES + ("benchmarks", "scripts", "tests")
FORMATS = frozenset({"7scenes", "robotcar", "cambridge", "embedded"})
# explain/saliency.py's METHODS (gradxinput, saliency, integrated_gradients, smoothgrad, gradcam, release)
# and the other spellings the issue named.
METHODS = frozenset({"gradient", "saliency", "gradxinput", "integrated_gradients", "integrated-gradients",
                     "smoothgrad", "gradcam", "grad-cam", "occlusion", "release"})
TOP = 12
FUNCS = (ast.FunctionDef, ast.AsyncFunctionDef)


def py_files(root: Path, package: str) -> list[Path]:
    """The package's .py files, sorted, skipping caches, hidden folders and egg-info."""
    def skipped(part: str) -> bool:
        return part == "__pycache__" or part.startswith(".") or part.endswith(".egg-info")
    base = root / package
    files = base.rglob("*.py") if base.is_dir() else []
    return sorted(p for p in files if not any(map(skipped, p.relative_to(root).parts[:-1])))


def line_counts(text: str) -> tuple[int, int]:
    """(physical lines, lines neither blank nor a comment)."""
    lines = [x.strip() for x in text.splitlines()]
    return len(lines), sum(1 for x in lines if x and not x.startswith("#"))


def functions(tree: ast.AST, prefix: str = "") -> Iterator[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    """Every def in the tree with its qualified name (classes and enclosing functions joined by dots)."""
    for node in ast.iter_child_nodes(tree):
        scope = isinstance(node, FUNCS + (ast.ClassDef,))
        if isinstance(node, FUNCS):
            yield prefix + node.name, node
        yield from functions(node, f"{prefix}{node.name}." if scope else prefix)


def in_function_imports(tree: ast.AST, inside: bool = False) -> Iterator[ast.Import | ast.ImportFrom]:
    """Import statements with a function somewhere above them."""
    for node in ast.iter_child_nodes(tree):
        if inside and isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        yield from in_function_imports(node, inside or isinstance(node, FUNCS))


def is_own(node: ast.Import | ast.ImportFrom) -> bool:
    """Whether an import statement names one of the project's packages (or is relative)."""
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] in CODE_PACKAGES
    return any(a.name.split(".")[0] in CODE_PACKAGES for a in node.names)


def is_dynamic_import(node: ast.AST) -> bool:
    """importlib.import_module / import_module / __import__ / runpy.* calls."""
    f = node.func if isinstance(node, ast.Call) else None
    if isinstance(f, ast.Name):
        return f.id in ("__import__", "import_module")
    return isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and (
        f.value.id == "runpy" or (f.value.id == "importlib" and f.attr == "import_module"))


def str_constants(node: ast.AST | None) -> set[str]:
    """The strings of a str constant, or of a tuple/list/set made only of str constants; else none."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value}
    parts = [str_constants(e) for e in node.elts] if isinstance(node, (ast.Tuple, ast.List, ast.Set)) else []
    return set().union(*parts) if parts and all(parts) else set()


def categories(names: set[str]) -> list[str]:
    """format / method / method_release_only, as the names call for."""
    found = [c for c, pool in (("format", FORMATS), ("method", METHODS)) if names & pool]
    return found + ["method_release_only"] * (names & METHODS == {"release"})


def compare_categories(node: ast.Compare) -> list[str]:
    """The categories of a ==/!=/in/not in comparison against format or method names."""
    if any(isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) for op in node.ops):
        return categories(set().union(*(str_constants(x) for x in [node.left, *node.comparators])))
    return []


def kwarg(call: ast.Call, name: str) -> Any:
    """A keyword argument's constant value (its source text when not a constant), or None."""
    value = next((k.value for k in call.keywords if k.arg == name), None)
    return value.value if isinstance(value, ast.Constant) else value and ast.unparse(value)


def seq_flag(node: ast.AST) -> tuple[str, str] | None:
    """(arity, dest) of an add_argument("--seq", ...) call, else None."""
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
            and node.func.attr == "add_argument"
            and any(isinstance(a, ast.Constant) and a.value == "--seq" for a in node.args)):
        return None
    nargs = kwarg(node, "nargs")
    arity = ("1" if nargs is None else str(nargs)) + (" required" if kwarg(node, "required") is True else "")
    return arity, kwarg(node, "dest") or "seq"


def has_triplet(tree: ast.Module) -> bool:
    """Top-level build_parser and cli defs and an ``if __name__ == "__main__":`` block."""
    defs = {n.name for n in tree.body if isinstance(n, FUNCS)}
    tests = {ast.unparse(n.test) for n in tree.body if isinstance(n, ast.If)}
    return {"build_parser", "cli"} <= defs and bool(tests & {"__name__ == '__main__'", "'__main__' == __name__"})


def measure_tree(m: dict[str, Any], rel: str, tree: ast.Module) -> None:
    """Add one parsed file's AST counts to the metrics."""
    m["functions"].update({f"{rel}:{name}": fn.end_lineno - fn.lineno + 1 for name, fn in functions(tree)})
    imp, s, seq = m["imports"], m["strings"], m["seq"]
    found = list(in_function_imports(tree))
    imp["in_function_imports"] += len(found)
    imp["per_file"][rel] += len(found)
    if not rel.startswith("atloc/cli/"):
        imp["outside_cli"] += len(found)
        imp["own"] += sum(map(is_own, found))
    for node in ast.walk(tree):
        imp["dynamic_imports"] += is_dynamic_import(node)
        cats = compare_categories(node) if isinstance(node, ast.Compare) else []
        s["compares"].update(cats + ["total"] * bool(cats))
        s["per_file"][rel] += bool(cats)
        for key in node.keys if isinstance(node, ast.Dict) else []:
            s["dict_keys"].update(categories(str_constants(key) if isinstance(key, ast.Constant) else set()))
        flag = seq_flag(node)
        for key, value in zip(("per_package", "arities", "dests"), (rel.split("/")[0], *flag) if flag else ()):
            seq[key][value] += 1
    if has_triplet(tree):
        m["triplet_modules"].append(rel)


def measure(root: Path) -> dict[str, Any]:
    """Every number but the duplicates line."""
    m: dict[str, Any] = {"lines": {}, "files": {}, "functions": {}, "unparsed": [], "triplet_modules": [],
                         "imports": {"in_function_imports": 0, "outside_cli": 0, "own": 0, "dynamic_imports": 0,
                                     "per_file": Counter()},
                         "strings": {k: Counter() for k in ("compares", "dict_keys", "per_file")},
                         "seq": {k: Counter() for k in ("per_package", "arities", "dests")}}
    for package in LINE_PACKAGES:
        counts: Counter[str] = Counter()
        for path in py_files(root, package):
            rel, text = path.relative_to(root).as_posix(), path.read_text(encoding="utf-8", errors="replace")
            physical, code = line_counts(text)
            counts.update(files=1, lines=physical, code=code)
            if package in CODE_PACKAGES:
                m["files"][rel] = physical
                try:
                    measure_tree(m, rel, ast.parse(text, filename=rel))
                except SyntaxError:
                    m["unparsed"].append(rel)
        m["lines"][package] = {k: counts[k] for k in ("files", "lines", "code")}
    return finish(m)


def top(counts: dict[str, int]) -> list[list[Any]]:
    """The TOP largest non-zero rows, largest first, ties by name."""
    return [[k, v] for k, v in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[:TOP] if v]


def finish(m: dict[str, Any]) -> dict[str, Any]:
    """The per-file tables cut to their top rows, the totals filled in, Counters as plain dicts."""
    m["longest_files"], m["longest_functions"] = top(m.pop("files")), top(m.pop("functions"))
    for section in (m["imports"], m["strings"]):
        section["per_file"] = top(section["per_file"])
    s, cats = m["strings"], ("format", "method", "method_release_only")
    s.update({k: s["compares"][k] for k in cats + ("total",)}, dict_keys={k: s["dict_keys"][k] for k in cats})
    del s["compares"]
    seq = {k: dict(sorted(v.items())) for k, v in m["seq"].items()}
    m["seq"] = {"count": sum(seq["per_package"].values()), **seq}
    return m


def duplicates_line(root: Path) -> str:
    """The duplicates command's first line, or why there is none."""
    if shutil.which("duplicates") is None:
        return "not measured: the duplicates command is not on PATH"
    try:
        out = subprocess.run(["duplicates", "--repo", str(root), "--most", "200", "--seconds", "120"],
                             capture_output=True, text=True, timeout=300).stdout
    except (OSError, subprocess.SubprocessError) as e:
        return f"not measured: {e}"
    lines = out.splitlines() or ["not measured: duplicates printed nothing"]
    return "; ".join(lines[:1] + [x for x in lines[1:] if x.startswith("incomplete:")])


def table(head: str, rows: list[list[Any]]) -> list[str]:
    """A Markdown table, its first column as code."""
    cols = head.split("|")
    return ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)] + \
        ["| " + " | ".join([f"`{r[0]}`", *map(str, r[1:])]) + " |" for r in rows]


def report(m: dict[str, Any], root: Path) -> str:
    """The Markdown report of the metrics."""
    def listing(counts: dict[str, int], sep: str = " ") -> str:
        return ", ".join(f"{k}{sep}{v}" for k, v in counts.items()) or "none"
    imp, s, seq, triplets = m["imports"], m["strings"], m["seq"], m["triplet_modules"]
    out = [f"# Code metrics of `{root}`", "", "## Lines per package", ""]
    out += table("package|files|lines|code", [[p, *v.values()] for p, v in m["lines"].items()])
    out += ["", f"## {TOP} longest files", ""] + table("file|lines", m["longest_files"])
    out += ["", f"## {TOP} longest functions", ""] + table("function|lines", m["longest_functions"])
    out += ["", "## Imports inside function bodies", "",
            f"- in-function imports: {imp['in_function_imports']}",
            f"- outside atloc/cli: {imp['outside_cli']}, of which of the project's own packages: {imp['own']}",
            f"- importlib.import_module / __import__ / runpy calls: {imp['dynamic_imports']}", ""]
    out += table("file|in-function imports", imp["per_file"])
    out += ["", "## String comparisons of formats and saliency methods", "",
            f"- comparisons: format {s['format']}, method {s['method']} (of which only \"release\": "
            f"{s['method_release_only']}), total {s['total']}",
            f"- dict keys: {listing(s['dict_keys'])}", ""]
    out += table("file|comparisons", s["per_file"])
    out += ["", "## Command plumbing", "",
            f"- `--seq` declared {seq['count']} times ({listing(seq['per_package'])})",
            f"- arities ({len(seq['arities'])}): {listing(seq['arities'], ' x')}",
            f"- destinations ({len(seq['dests'])}): {listing(seq['dests'], ' x')}",
            f"- modules with build_parser + cli + __main__: {len(triplets)}: {', '.join(triplets)}",
            "", "## Duplicated code", "", f"- {m.get('duplicates', 'not measured (--no-duplicates)')}"]
    out += ["", "Unparsed (lines only): " + ", ".join(m["unparsed"])] if m["unparsed"] else []
    return "\n".join(out) + "\n"


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically: a temp file beside the target, then os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(data, indent=2) + "\n"
    with tempfile.NamedTemporaryFile("w", encoding="utf-8", dir=path.parent, suffix=".tmp", delete=False) as f:
        f.write(text)
    os.chmod(f.name, 0o644)
    os.replace(f.name, path)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parent.parent,
                        help="the tree to measure (default: this script's repository)")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers as JSON here")
    parser.add_argument("--no-duplicates", action="store_true", help="skip the duplicates command")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    root = args.root.resolve()
    if not root.is_dir():
        parser.error(f"no such folder: {root}")
    metrics = measure(root) | ({} if args.no_duplicates else {"duplicates": duplicates_line(root)})
    sys.stdout.write(report(metrics, root))
    if args.json:
        write_json(args.json, {"root": str(root), **metrics})
    return 0


if __name__ == "__main__":
    sys.exit(main())
